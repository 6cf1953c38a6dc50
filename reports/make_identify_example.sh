#!/usr/bin/env bash
# Regenerates the committed example of 'ftaudit identify' (reports/example-identify/): a 20 s
# simulated log of the LWA 4D whose links are 20 % heavier or lighter and whose COMs are 2 cm off
# the recorded URDF's, carrying an unknown 1.5 kg load (seed 2, two contacts, realistic noise);
# the identified model, identify.json, report.html, and its two figures as SVG for the README.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
ftaudit simulate "$tmp/perturbed.mcap" --robot lwa4d --duration 20 --seed 2 --noise realistic \
    --clock-offset-ms 2.0 --perturb-mass 0.2 --perturb-com 0.02 --payload 1.5:0.01,-0.02,0.05 \
    --quiet
rm -rf reports/example-identify
ftaudit identify "$tmp/perturbed.mcap" -o reports/example-identify --quiet
"$PY" - <<'PYEOF'
import base64, re
from pathlib import Path
out = Path("reports/example-identify")
html = (out / "report.html").read_text(encoding="utf-8")
for alt, name in {"held-out RMS before and after": "fit.svg",
                  "held-out residuals before and after": "heldout.svg"}.items():
    m = re.search(r'<img alt="' + re.escape(alt) + r'" src="data:image/svg\+xml;base64,([^"]+)"', html)
    if m is None:
        raise SystemExit(f"figure '{alt}' not in the report")
    (out / name).write_bytes(base64.b64decode(m.group(1)))
PYEOF
ls -la reports/example-identify
