"""The noise study and the F/T clock offset against the independent engine's truth.

Noise: static engine logs (panda, joints at 1 kHz, F/T at 500 Hz, 1 kHz and 2 kHz) analysed
with the default configuration; per channel the study's white noise (its white density times
the square root of the rate its figures describe, a per-sample sigma) and random walk against
the noise the engine drew. Two noise settings: the engine's default (whose random walk crosses
the white noise near 0.15-0.25 Hz, so a log of ``--static-s`` seconds resolves it only to
roughly ``1 / sqrt(seconds x crossover)``) and one whose random walk is strong enough for the
log to resolve it to about 1.5 % (the setting tests/test_engine_ft.py checks at 5 %).

Clock offset: moving logs (panda, lwa4d, ur5; SINES and MOVES; F/T at 500/1000/2000 Hz; known
offsets drawn from -20..+20 ms) and static logs; per log whether an offset was claimed, and for
the claimed ones whether the truth lies within 2 standard errors (the coverage).

    python benchmarks/engine_noise_offset.py [--logs 60] [--static-s 120] [--seeds 2]

Logs are cached in ``--cache`` (default /tmp/ft-logs). Run against another checkout of ftaudit
(PYTHONPATH) for a before/after comparison: only public attributes are read.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np

from ftaudit import ingest
from ftaudit.config import CellConfig
from ftaudit.pipeline import Analysis, analyze
from ftaudit.records import LogFormat
from tests.engine import motion, record, scene

RATES = (500.0, 1000.0, 2000.0)
ROBOTS = ("panda", "lwa4d", "ur5")
STRONG_DRIFT = {"joint": 0.5, "force": 1.2, "moment": 0.07}  # unit/sqrt(s)


def cached(sc: record.Scenario, cache: Path, write: bool = True) -> Path:
    """The log of ``sc`` in ``cache`` (written once, unless not ``write``)."""
    key = hashlib.sha256(repr(sc).encode()).hexdigest()[:12]
    path = cache / f"{sc.robot}-{sc.motion.value}-{sc.seed}-{key}.mcap"
    if write and not path.exists():
        record.write(sc, path)
    return path


QUIET = 1e-3  # the quiet twin's noise, x the log's


def quiet(sc: record.Scenario) -> record.Scenario:
    """``sc`` with every sensor's noise times QUIET (the same motion: the same engine run)."""

    def scaled(n: record.Noise) -> record.Noise:
        return record.Noise(*(QUIET * x for x in dataclasses.astuple(n)))

    return dataclasses.replace(
        sc,
        joint_noise=scaled(sc.joint_noise),
        force_noise=scaled(sc.force_noise),
        moment_noise=scaled(sc.moment_noise),
        q_quantum=QUIET * sc.q_quantum,
        v_noise=QUIET * sc.v_noise,
    )


def cached_pair(sc: record.Scenario, cache: Path) -> tuple[Path, Path]:
    """The log of ``sc`` and of its quiet twin, from one engine run."""
    path, twin = cached(sc, cache, write=False), cached(quiet(sc), cache, write=False)
    if not (path.exists() and twin.exists()):
        run = record.simulate(sc)
        text, _ = scene.urdf_text(sc.robot)
        for s, p in ((sc, path), (quiet(sc), twin)):
            if p.exists():
                continue
            js, ws = record.streams(s, run)
            ingest.write_log(
                p,
                LogFormat.ROS2_MCAP,
                joints=[js],
                wrenches=[ws] if ws else [],
                robot_description=text,
            )
    return path, twin


def static_scenario(rate: float, seconds: float, seed: int, strong: bool) -> record.Scenario:
    """A static panda log, F/T at ``rate``; ``strong``: random walks the log can resolve."""
    sc = record.Scenario(
        robot="panda", duration_s=seconds, seed=seed, motion=motion.Kind.STATIC, ft_rate_hz=rate
    )
    if not strong:
        return sc
    return dataclasses.replace(
        sc,
        joint_noise=dataclasses.replace(sc.joint_noise, drift=STRONG_DRIFT["joint"]),
        force_noise=dataclasses.replace(sc.force_noise, drift=STRONG_DRIFT["force"]),
        moment_noise=dataclasses.replace(sc.moment_noise, drift=STRONG_DRIFT["moment"]),
    )


def study_rate(a: Analysis, layout: str) -> float:
    """The rate the layout's noise figures describe (the joint grid's before it was said)."""
    rate = getattr(a.noise[layout], "rate_hz", None)
    return float(rate) if rate else 1e9 / a.grid.period_ns


def noise_errors(a: Analysis, sc: record.Scenario) -> dict[str, list[tuple[str, float, float]]]:
    """Per layout: (channel, white error, random-walk error), relative to the engine's truth."""
    truth = {
        "joints": [sc.joint_noise] * len(a.noise["joints"].channels),
        "base": [sc.force_noise] * 3 + [sc.moment_noise] * 3,
    }
    out: dict[str, list[tuple[str, float, float]]] = {}
    for layout, study in a.noise.items():
        rate = study_rate(a, layout)
        rows = []
        for ch, n in zip(study.channels, truth[layout], strict=True):
            white = math.sqrt(n.white**2 + n.quantum**2 / 12)  # quantisation is white too
            rows.append(
                (
                    ch.channel,
                    ch.white_density * math.sqrt(rate) / white - 1,
                    ch.random_walk / n.drift - 1,
                )
            )
        out[layout] = rows
    return out


def run_noise(cache: Path, seconds: float, seeds: int, strong: bool) -> None:
    label = "strong random walk" if strong else "default noise"
    print(f"\nnoise study, static panda logs of {seconds:g} s, {label}, {seeds} seed(s)")
    print("  error = estimate / truth - 1; white = white_density x sqrt(rate described)")
    for rate in RATES:
        errs: dict[str, list[np.ndarray]] = {}
        names: dict[str, list[str]] = {}
        described = {}
        for seed in range(seeds):
            sc = static_scenario(rate, seconds, seed, strong)
            a = analyze(cached(sc, cache), CellConfig())
            for layout, rows in noise_errors(a, sc).items():
                errs.setdefault(layout, []).append(np.array([r[1:] for r in rows]))
                names[layout] = [r[0] for r in rows]
                described[layout] = study_rate(a, layout)
        for layout, e in errs.items():
            arr = np.array(e)  # (seeds, channels, 2)
            worst = np.abs(arr).max(axis=0)
            print(f"  F/T {rate:6g} Hz  {layout:6s} figures at {described[layout]:g} Hz")
            for c, name in enumerate(names[layout]):
                print(
                    f"    {name:12s} white {_pct(arr[:, c, 0])}  random walk {_pct(arr[:, c, 1])}"
                    f"  (worst |err| {worst[c, 0]:.1%} / {worst[c, 1]:.1%})"
                )


def _pct(x: np.ndarray) -> str:
    return " ".join(f"{v:+6.1%}" for v in x)


def offset_scenarios(n: int) -> list[record.Scenario]:
    """n moving logs: robots, motions, rates and offsets in turn, offsets from -20..+20 ms."""
    rng = np.random.default_rng(20)
    out = []
    for i in range(n):
        out.append(
            record.Scenario(
                robot=ROBOTS[i % 3],
                duration_s=12.0,
                seed=100 + i,
                motion=(motion.Kind.SINES, motion.Kind.MOVES)[(i // 3) % 2],
                ft_rate_hz=RATES[(i // 6) % 3],
                clock_offset_s=round(float(rng.uniform(-0.02, 0.02)), 6),
            )
        )
    return out


def offset_of(a: Analysis) -> tuple[float | None, float | None]:
    """(claimed offset s, standard error s), or (None, None) when none was claimed."""
    off = a.base_grid.offset if a.base_grid is not None else None
    if off is None or off.estimated_s is None or "not observable" in off.method:
        return None, None
    return off.estimated_s, off.stderr_s


def run_offsets(cache: Path, n: int, statics: int) -> None:
    print(f"\nclock offset, {n} moving logs (12 s; offsets -20..+20 ms)")
    print("  the engine's semi-implicit Euler step samples the inertial wrench up to half a step")
    print("  ahead of the state: the truth is the quiet twin's estimate (the same run, noise x")
    print(f"  {QUIET:g}); the nominal offset's coverage is printed beside it")
    within, near, claimed, z = 0, 0, 0, []
    for sc in offset_scenarios(n):
        path, twin = cached_pair(sc, cache)
        est, se = offset_of(analyze(path, CellConfig()))
        ref, _ = offset_of(analyze(twin, CellConfig()))
        head = (
            f"  {sc.robot:5s} {sc.motion.value:6s} {sc.ft_rate_hz:6g} Hz true "
            f"{sc.clock_offset_s * 1e3:+7.3f} ms"
        )
        if est is None or se is None:
            print(f"{head}: not claimed")
            continue
        claimed += 1
        truth = ref if ref is not None else sc.clock_offset_s
        err = (est - truth) / se
        z.append(err)
        within += abs(err) <= 2
        near += abs(est - sc.clock_offset_s) <= 2 * se
        print(
            f"{head} twin {truth * 1e3:+8.3f} est {est * 1e3:+8.3f} +- {se * 1e3:.4f} ms "
            f"(err/se {err:+.2f}, against the nominal {(est - sc.clock_offset_s) / se:+.2f})"
        )
    frac = within / claimed if claimed else float("nan")
    print(
        f"  coverage: {within}/{claimed} claimed logs within 2 SE of the twin ({frac:.1%}), ",
        end="",
    )
    print(f"{near}/{claimed} of the nominal offset; not claimed {n - claimed}; ", end="")
    print(f"rms err/se {np.sqrt(np.mean(np.square(z))):.2f}")
    false = 0
    for i in range(statics):
        sc = record.Scenario(
            robot=ROBOTS[i % 3],
            duration_s=30.0,
            seed=300 + i,
            motion=motion.Kind.STATIC,
            ft_rate_hz=RATES[i % 3],
        )
        est, se = offset_of(analyze(cached(sc, cache), CellConfig()))
        if est is not None:
            false += 1
            print(
                f"  static {sc.robot} {sc.ft_rate_hz:g} Hz: claimed {est * 1e3:+.3f} ms +- "
                f"{(se or 0) * 1e3:.3f}"
            )
    print(f"  static logs (true offset 0, nothing observable): {false}/{statics} claimed an offset")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--logs", type=int, default=60, help="moving logs for the coverage")
    p.add_argument("--statics", type=int, default=6, help="static logs for false claims")
    p.add_argument("--static-s", type=float, default=120.0, help="length of the noise logs")
    p.add_argument("--seeds", type=int, default=2, help="noise logs per rate and setting")
    p.add_argument("--cache", type=Path, default=Path("/tmp/ft-logs"))
    p.add_argument("--only", choices=("noise", "offset"), default=None)
    args = p.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    if args.only != "offset":
        run_noise(args.cache, args.static_s, args.seeds, strong=False)
        run_noise(args.cache, args.static_s, args.seeds, strong=True)
    if args.only != "noise":
        run_offsets(args.cache, args.logs, args.statics)


if __name__ == "__main__":
    main()
