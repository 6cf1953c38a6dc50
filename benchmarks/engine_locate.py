"""Contact localisation on the independent engine: the link and the point of every push.

The suite (``tests/engine_locate.py``: panda and ur5 logs from MuJoCo, pushes of 20-150 N at
points the engine finds on the links' own collision surfaces, forces within 20 degrees of
the inward normal, and obstacles, compliant spheres the planned motion runs the links into)
is analysed with ``pipeline.analyze``; each true contact is matched to the event that
overlaps it, and each layout's estimate (joints, base, fused) is judged: whether it isolates
the contact (a point placed on a link it gives at least 0.9), whether that link is the
contact's, and the point's distance from the contact's in the link's frame.

    python benchmarks/engine_locate.py            # the table, per kind, robot and layout
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.engine_locate import Kind, Located, cases, located


def table(rows: list[Located], kind: str, label: str) -> None:
    for layout in ("joints", "base", "fused"):
        rs = [r for r in rows if r.layout == layout]
        found = [r for r in rs if r.found]
        iso = [r for r in found if r.isolated]
        right = [r for r in iso if r.link_right]
        err = np.array([r.point_error_m for r in right if r.point_error_m is not None])
        unc = np.array([r.point_uncertainty_m for r in right if r.point_uncertainty_m is not None])
        share = f"{100 * len(right) / len(iso):.0f} %" if iso else "-"
        errs = (
            f"{100 * np.median(err):5.1f} {100 * np.percentile(err, 95):5.1f} "
            f"{100 * err.max():5.1f}"
            if err.size
            else "    -     -     -"
        )
        within = f"{100 * np.mean(err <= unc):.0f} %" if err.size else "-"
        twice = f"{100 * np.mean(err <= 2 * unc):.0f} %" if err.size else "-"
        head = f"{kind:<8} {label:<6} {layout:<7} {len(rs):>6} {len(found):>6} {len(iso):>9}"
        print(f"{head} {share:>11} {errs}   {within:>6} {twice:>7}")


def main() -> None:
    t = time.perf_counter()
    rows = list(located())
    print(f"{len(cases())} logs analysed in {time.perf_counter() - t:.0f} s")
    print("kind     robot  layout  events  found  isolated link right  point error cm   error <=")
    print(
        "                                              (of isolated) median p95  max  stated  twice"
    )
    for kind in (*Kind, None):
        of_kind = [r for r in rows if kind is None or r.kind is kind]
        for robot in sorted({r.robot for r in of_kind}):
            table([r for r in of_kind if r.robot == robot], kind or "all", robot)
        table(of_kind, kind or "all", "all")
    wrong = [
        f"{r.log}: {r.kind} {r.layout} {r.link}" for r in rows if r.isolated and not r.link_right
    ]
    print("isolated on the wrong link:", ", ".join(wrong) or "none")


if __name__ == "__main__":
    main()
