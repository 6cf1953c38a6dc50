#!/usr/bin/env bash
# Regenerates the committed example report (reports/example/) from datasets/demo.mcap: the HTML and
# PDF reports, summary.json, a picture of the report's summary page (headless chromium) and the
# main plots (the SVGs the report embeds). residuals.parquet is written but not committed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
rm -rf reports/example
ftaudit analyze datasets/demo.mcap -o reports/example --pdf --quiet
"$PY" - <<'PYEOF'
import base64, re
from pathlib import Path
out = Path("reports/example")
html = (out / "report.html").read_text(encoding="utf-8")
wanted = {
    "minimum detectable force": "mdf.svg",
    "Base F/T sensor: filtered external effect": "events-base.svg",
    "Joint torque sensors: measured vs expected": "fit-joints.svg",
    "detectability versus noise": "detectability-vs-noise.svg",
    "Joint torque sensors: Allan deviation": "allan-joints.svg",
}
for alt, name in wanted.items():
    m = re.search(r'<img alt="' + re.escape(alt) + r'" src="data:image/svg\+xml;base64,([^"]+)"', html)
    if m is None:
        raise SystemExit(f"figure '{alt}' not in the report")
    (out / name).write_bytes(base64.b64decode(m.group(1)))
m = re.search(r'<img alt="event \d+: where the contact was" src="data:image/svg\+xml;base64,([^"]+)"', html)
if m is None:
    raise SystemExit("no picture of where a contact was in the report")
(out / "contact.svg").write_bytes(base64.b64decode(m.group(1)))  # the largest event's
PYEOF
profile=$(mktemp -d)
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --hide-scrollbars --window-size=1200,1350 \
    --screenshot="$PWD/reports/example/summary-page.png" "file://$PWD/reports/example/report.html" \
    2>/dev/null
rm -rf "$profile"
ls -la reports/example
