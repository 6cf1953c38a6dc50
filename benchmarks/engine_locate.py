"""Contact localisation on the independent engine: the link and the point of every push.

The suite (``tests/engine_locate.py``: panda and ur5 logs from MuJoCo, pushes of 20-150 N at
points the engine finds on the links' own collision surfaces, forces within 20 degrees of
the inward normal) is analysed with ``pipeline.analyze``; each push is matched to the event
that overlaps it, and each layout's estimate (joints, base, fused) is judged: whether it
isolates the contact (a point placed on a link it gives at least 0.9), whether that link is
the push's, and the point's distance from the push's in the link's frame.

    python benchmarks/engine_locate.py            # the table, per layout and robot
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.engine_locate import SUITE, Located, localisation, log_for


def table(rows: list[Located], label: str) -> None:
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
        within = f"{100 * np.mean(err <= 2 * unc):.0f} %" if err.size else "-"
        print(f"{label:<6} {layout:<7} {len(rs):>6} {len(found):>6} {len(iso):>9} {share:>11} "
              f"{errs}   {within:>14}")  # fmt: skip


def main() -> None:
    t = time.perf_counter()
    rows: list[Located] = []
    for case in SUITE:
        rows += localisation(case, log_for(case))
    print(f"{len(SUITE)} logs analysed in {time.perf_counter() - t:.0f} s")
    print("robot  layout  pushes events isolated link right  point error cm   error <= 2x")
    print("                                          (of isolated) median p95  max   uncertainty")
    for robot in sorted({r.robot for r in rows}):
        table([r for r in rows if r.robot == robot], robot)
    table(rows, "all")
    wrong = [f"{r.log}: {r.layout} {r.link}" for r in rows if r.isolated and not r.link_right]
    print("isolated on the wrong link:", ", ".join(wrong) or "none")


if __name__ == "__main__":
    main()
