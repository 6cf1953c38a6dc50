"""Contacts on the independent engine and how ftaudit's events time them.

Scenarios with pushes (rise 1-3 ms) and obstacle impacts on several robots, links and forces;
each true contact is matched to the event that overlaps it, and the onset and release errors
are the event's start and end minus the truth's. An event that overlaps no contact and starts
within ``TAIL_S`` after a contact's release is a tail event.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ftaudit import model, pipeline
from ftaudit.config import CellConfig
from tests.engine import motion, record

TAIL_S = 0.5  # an unmatched event this soon after a release is the contact's tail
APART_S = 0.3  # a contact is isolated when no other one comes this close to it
ROBOTS = ("panda", "lwa4d", "ur5")


@dataclass(frozen=True)
class Timing:
    """One true contact and the event matched to it (None when missed); errors in s."""

    log: str
    kind: str
    link: str
    peak_N: float
    start_error_s: float | None
    end_error_s: float | None
    start_uncertainty_s: float | None
    isolated: bool  # no other contact within APART_S (else its release may be the next onset)


def scenario(
    robot: str, seed: int, duration_s: float = 8.0, v_noise: float = 1e-4
) -> record.Scenario:
    """A log with two pushes and one obstacle impact at random times, links and forces."""
    rng = np.random.default_rng([seed, 2026, ROBOTS.index(robot)])
    rob = model.load_robot(model.RobotSpec(name=robot))
    links = [*model.link_frames(rob)[2:], rob.ee_frame]
    times = rng.permutation([2.0, 4.0, 6.0])[:3] + rng.uniform(-0.3, 0.3, 3)
    pushes = []
    for t in times[:2]:
        u = rng.normal(size=3)
        force = math.exp(rng.uniform(math.log(10.0), math.log(300.0))) * u / np.linalg.norm(u)
        pushes.append(
            record.Push(
                link=str(rng.choice(links)),
                start_s=float(t),
                duration_s=float(rng.uniform(0.1, 0.6)),
                force=tuple(float(x) for x in force),  # type: ignore[arg-type]
                point=tuple(float(x) for x in rng.uniform(-0.03, 0.03, 3)),  # type: ignore[arg-type]
                rise_s=float(rng.uniform(0.001, 0.003)),
            )
        )
    ob = record.Obstacle(
        link=rob.ee_frame,
        at_s=float(times[2]),
        depth=float(rng.uniform(0.005, 0.03)),
        probe=(0.0, 0.0, 0.05),
        timeconst_s=float(rng.uniform(0.005, 0.03)),
    )
    # SINES: the probe moves at every time (a MOVES dwell would leave the obstacle no path)
    return record.Scenario(
        robot=robot,
        duration_s=duration_s,
        seed=seed,
        motion=motion.Kind.SINES,
        speed=float(rng.uniform(0.5, 1.0)),
        pushes=tuple(pushes),
        obstacles=(ob,),
        v_noise=v_noise,
    )


def log_for(sc: record.Scenario, folder: Path) -> Path:
    """The scenario's log in ``folder`` (written once; reused while the scenario is the same)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{sc.robot}-{sc.seed}-{sc.duration_s:g}-{sc.v_noise:g}.mcap"
    truth = Path(str(path) + ".truth.json")
    if truth.is_file() and path.is_file():
        got = json.loads(truth.read_text(encoding="utf-8"))["scenario"]
        if got == json.loads(json.dumps(asdict(sc), default=str)):
            return path
    path.unlink(missing_ok=True)
    truth.unlink(missing_ok=True)
    record.write(sc, path)
    return path


def timings(path: Path, cfg: CellConfig | None = None) -> tuple[list[Timing], int, int]:
    """Every true contact of the log with its matched event; the tail and other unmatched
    events' counts."""
    truth = json.loads(Path(str(path) + ".truth.json").read_text(encoding="utf-8"))
    a = pipeline.analyze(path, cfg or CellConfig())
    shift = float(a.grid.t_ns[0] - truth["t0_ns"]) * 1e-9  # event times are from the grid start
    evs = [(e.t_start_s + shift, e.t_end_s + shift, e) for e in a.events.events]
    used: set[int] = set()
    out = []
    spans = [(float(c["start_s"]), float(c["end_s"])) for c in truth["events"]]
    for c in truth["events"]:
        s, e = float(c["start_s"]), float(c["end_s"])
        alone = all(b < s - APART_S or a > e + APART_S for a, b in spans if (a, b) != (s, e))
        hit = [i for i, (a0, a1, _) in enumerate(evs) if a0 <= e + 0.05 and a1 >= s - 0.05]
        if not hit:
            out.append(
                Timing(path.name, c["kind"], c["link"], c["peak_N"], None, None, None, alone)
            )
            continue
        i = min(hit, key=lambda i: abs(evs[i][0] - s))
        used.update(hit)
        ev = evs[i][2]
        unc = getattr(ev, "start_uncertainty_s", None)
        out.append(
            Timing(
                path.name,
                c["kind"],
                c["link"],
                c["peak_N"],
                evs[i][0] - s,
                evs[i][1] - e,
                unc,
                alone,
            )
        )
    ends = [float(c["end_s"]) for c in truth["events"]]
    tails = other = 0
    for i, (a0, _, _) in enumerate(evs):
        if i in used:
            continue
        if any(0 <= a0 - e <= TAIL_S for e in ends):
            tails += 1
        else:
            other += 1
    return out, tails, other
