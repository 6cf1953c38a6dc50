"""The noise study and the F/T clock offset against the independent engine's truth.

Noise: static engine logs (panda, joints at 1 kHz, F/T at 500 Hz, 1 kHz and 2 kHz) analysed
with the default configuration; per channel the study's white noise (its white density times
the square root of the rate its figures describe, a per-sample sigma) and random walk against
the noise the engine drew. Two noise settings: the engine's default (whose random walk crosses
the white noise near 0.15-0.25 Hz, so a log of ``--static-s`` seconds resolves it only to
roughly ``1 / sqrt(seconds x crossover)``) and one whose random walk is strong enough for the
log to resolve it to about 1.5 % (the setting tests/test_engine_ft.py checks at 5 %).

Clock offset: moving engine runs (panda, lwa4d, ur5; SINES and MOVES; F/T at 500/1000/2000
Hz; known offsets drawn from -20..+20 ms), each with several noise realisations (the same
motion, other sensor noise), through the pipeline's call of ``align.estimate_clock_offset``;
an estimate counts as claimed when the pipeline would apply it (observable, standard error
below half a period), after the joint velocities' lag behind the efforts (the engine's
semi-implicit Euler step: half a step) is compensated as the analysis does. The coverage:
claimed estimates within 2 standard errors of the nominal offset, and beside it of the mean of
their run's other realisations. Static logs: how many claim an offset at all (true 0, nothing
observable).

    python benchmarks/engine_noise_offset.py [--logs 24] [--realisations 4] [--static-s 120]

Noise logs are cached in ``--cache`` (default /tmp/ft-logs). Run against another checkout of
ftaudit (PYTHONPATH) for a before/after comparison: only what both have is read.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit import align, dynamics, model
from ftaudit.config import AlignmentConfig, CellConfig
from ftaudit.pipeline import Analysis, analyze
from ftaudit.records import JointStream, WrenchStream
from tests.engine import motion, record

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


def noise_errors(
    a: Analysis, sc: record.Scenario
) -> dict[str, list[tuple[str, float, float, float, float, float]]]:
    """Per layout: (channel, white-density error, random-walk error, std error, the random
    walk's stated standard error, its Cramer-Rao bound), relative to the engine's truth:
    density sigma / sqrt(sensor rate), random walk, sigma, random walk, random walk
    (:func:`random_walk_bound`)."""
    ft = sc.ft_rate_hz or sc.joint_rate_hz
    truth = {
        "joints": ([sc.joint_noise] * len(a.noise["joints"].channels), sc.joint_rate_hz),
        "base": ([sc.force_noise] * 3 + [sc.moment_noise] * 3, ft),
    }
    out: dict[str, list[tuple[str, float, float, float, float, float]]] = {}
    for layout, study in a.noise.items():
        noises, rate = truth[layout]
        rows = []
        for ch, n in zip(study.channels, noises, strict=True):
            white = math.sqrt(n.white**2 + n.quantum**2 / 12)  # quantisation is white too
            rows.append(
                (
                    ch.channel,
                    ch.white_density * math.sqrt(rate) / white - 1,
                    ch.random_walk / n.drift - 1,
                    ch.std / white - 1,
                    getattr(ch, "random_walk_stderr", float("nan")) / n.drift,
                    random_walk_bound(white, n.drift, rate, sc.duration_s),
                )
            )
        out[layout] = rows
    return out


def run_noise(
    cache: Path, seconds: float, seeds: int, strong: bool, rates: Sequence[float] = RATES
) -> None:
    label = "strong random walk" if strong else "default noise"
    print(f"\nnoise study, static panda logs of {seconds:g} s, {label}, {seeds} seed(s)")
    print("  error = estimate / truth - 1: white density (truth sigma / sqrt(sensor rate)),")
    print("  random walk, std (truth sigma); the rate the layout's figures say they describe")
    resolved = covered = unresolved = below = 0
    for rate in rates:
        errs: dict[str, list[np.ndarray]] = {}
        names: dict[str, list[str]] = {}
        described = {}
        for seed in range(seeds):
            sc = static_scenario(rate, seconds, seed, strong)
            a = analyze(cached(sc, cache), CellConfig())
            for ch, drift in random_walk_truth(a, sc):
                se = getattr(ch, "random_walk_stderr", float("nan"))
                if math.isfinite(se):
                    resolved += 1
                    covered += abs(ch.random_walk - drift) <= 2 * se
                elif se == float("inf"):
                    unresolved += 1
                    below += drift <= ch.random_walk_upper
            for layout, rows in noise_errors(a, sc).items():
                errs.setdefault(layout, []).append(np.array([r[1:] for r in rows]))
                names[layout] = [r[0] for r in rows]
                described[layout] = study_rate(a, layout)
        for layout, e in errs.items():
            arr = np.array(e)  # (seeds, channels, 4)
            worst = np.abs(arr).max(axis=0)
            print(f"  F/T {rate:6g} Hz  {layout:6s} figures at {described[layout]:g} Hz")
            for c, name in enumerate(names[layout]):
                print(
                    f"    {name:12s} white {_pct(arr[:, c, 0])}  random walk {_pct(arr[:, c, 1])}"
                    f" (stated se {_pct(arr[:, c, 3], sign=False)}, bound"
                    f" {_pct(arr[:, c, 4], sign=False)})  std {_pct(arr[:, c, 2])}"
                    f"  (worst |white| {worst[c, 0]:.1%}, |random walk| {worst[c, 1]:.1%})"
                )
            rms = float(np.sqrt(np.mean(arr[:, :, 1] ** 2)))
            bound = float(np.sqrt(np.mean(arr[:, :, 4] ** 2)))
            print(f"    random walk error rms {rms:.1%}, its Cramer-Rao bound rms {bound:.1%}")
    print(
        f"  random walk resolved on {resolved} channels, the truth within 2 standard errors on"
        f" {covered}; not resolved on {unresolved}, the truth below the bound on {below}"
    )


def random_walk_bound(white: float, drift: float, rate_hz: float, seconds: float) -> float:
    """The Cramer-Rao bound on the relative standard error of a random walk's coefficient K
    estimated from ``seconds`` of white noise (``white`` per sample) plus that random walk
    (``drift`` per sqrt(s)) at ``rate_hz``, by the Whittle approximation: the spectrum per
    sample is ``S = white^2 + q^2 / (4 sin^2(w / 2))`` (``q^2 = drift^2 / rate``), the Fisher
    information of ``ln K^2`` is ``sum_k (S_rw / S)^2 / 2`` over the Fourier frequencies, and
    ``se(K) / K = se(ln K^2) / 2``. The information lies below the crossover of the two
    spectra: no estimator of the drift from one log does better."""
    n = int(seconds * rate_hz)
    w = 2 * np.pi * np.arange(1, n // 2) / n
    rw = drift**2 / rate_hz / (4 * np.sin(w / 2) ** 2)
    info = 0.5 * float(np.sum((rw / (white**2 + rw)) ** 2))
    return 0.5 / math.sqrt(info)


def random_walk_truth(a: Analysis, sc: record.Scenario) -> list[tuple[Any, float]]:
    """Every channel of the study with the random walk the engine drew for it."""
    drifts = {
        "joints": [sc.joint_noise.drift] * len(a.noise["joints"].channels),
        "base": [sc.force_noise.drift] * 3 + [sc.moment_noise.drift] * 3,
    }
    return [
        (ch, d)
        for layout, study in a.noise.items()
        for ch, d in zip(study.channels, drifts[layout], strict=True)
    ]


def _pct(x: np.ndarray, sign: bool = True) -> str:
    return " ".join(f"{v:+6.1%}" if sign else f"{v:5.1%}" for v in x)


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


def offset_fit(js: JointStream, ws: WrenchStream, robot: model.RobotModel) -> tuple[float, float]:
    """The pipeline's clock-offset call on one log's streams: (offset s, standard error s)."""
    cfg = AlignmentConfig()
    grid, _ = align.align_joints(js, model.map_joints(robot, js.names), cfg)
    assert grid.v is not None and grid.a is not None
    e = dynamics.expected_wrenches(robot, grid.q, grid.v, grid.a)
    lag = None
    try:
        from ftaudit import velocity_lag
    except ImportError:  # a checkout from before the velocities' lag
        pass
    else:
        grid, e = velocity_lag.compensate(robot, grid, e)
        lag = velocity_lag.offset_term(robot, grid)
    fit = align.estimate_clock_offset(
        grid,
        e.base,
        ws,
        cfg,
        ee_position=lambda i: dynamics.frame_positions(robot, grid.q[i], robot.ee_frame),
        sensor_pose=robot.sensor_pose,
        **({"lag_term": lag} if lag is not None else {}),
    )
    return float(fit[0]), float(fit[1])


def claimed(se: float, rate_hz: float) -> bool:
    """Whether the pipeline applies the estimate (observable, error below half a period)."""
    return math.isfinite(se) and se < 0.5 / rate_hz


def run_offsets(n: int, realisations: int, statics: int, seconds: float, substeps: int) -> None:
    print(f"\nclock offset, {n} moving logs ({seconds:g} s; offsets -20..+20 ms), {realisations}")
    print("  noise realisations of each engine run; each estimate against the nominal offset and")
    print("  against the mean of the run's other realisations")
    loo, nominal, claims, total = [], [], 0, 0
    for sc in offset_scenarios(n):
        sc = dataclasses.replace(sc, duration_s=seconds, substeps=substeps)
        run = record.simulate(sc)
        robot = model.load_robot(model.RobotSpec(name=sc.robot))
        fits = []
        for i in range(realisations):
            js, ws = record.streams(dataclasses.replace(sc, seed=sc.seed * 100 + i), run)
            assert ws is not None
            fits.append(offset_fit(js, ws, robot))
        total += realisations
        ok = [k for k, (_, se) in enumerate(fits) if claimed(se, sc.joint_rate_hz)]
        claims += len(ok)
        e = np.array([f[0] for f in fits])
        se = np.array([f[1] for f in fits])
        row = []
        for k in ok:
            others = [j for j in ok if j != k]
            nominal.append((e[k] - sc.clock_offset_s) / se[k])
            if others:
                sd = math.sqrt(se[k] ** 2 + float(np.sum(se[others] ** 2)) / len(others) ** 2)
                loo.append((e[k] - e[others].mean()) / sd)
                row.append(loo[-1])
        print(
            f"  {sc.robot:5s} {sc.motion.value:6s} {sc.ft_rate_hz:6g} Hz true "
            f"{sc.clock_offset_s * 1e3:+7.3f} ms, claimed {len(ok)}/{realisations}: mean "
            f"{e[ok].mean() * 1e3 if ok else float('nan'):+8.3f} ms, sd "
            f"{e[ok].std(ddof=1) * 1e3 if len(ok) > 1 else float('nan'):.4f}, mean se "
            f"{se[ok].mean() * 1e3 if ok else float('nan'):.4f} ms; err/sd "
            + " ".join(f"{x:+.2f}" for x in row)
        )
    a, b = np.array(loo), np.array(nominal)
    print(
        f"  coverage: {np.sum(np.abs(a) <= 2)}/{a.size} estimates within 2 SE of their run's other"
        f" realisations ({np.mean(np.abs(a) <= 2):.1%}; rms err/sd {np.sqrt(np.mean(a**2)):.2f});"
        f" of the nominal offset {np.sum(np.abs(b) <= 2)}/{b.size} ({np.mean(np.abs(b) <= 2):.1%});"
        f" claimed {claims}/{total}"
    )
    false = 0
    for i in range(statics):
        sc = record.Scenario(
            robot=ROBOTS[i % 3],
            duration_s=30.0,
            seed=300 + i,
            motion=motion.Kind.STATIC,
            ft_rate_hz=RATES[i % 3],
        )
        js, ws = record.streams(sc, record.simulate(sc))
        assert ws is not None
        est, se = offset_fit(js, ws, model.load_robot(model.RobotSpec(name=sc.robot)))
        if claimed(se, sc.joint_rate_hz):
            false += 1
            print(
                f"  static {sc.robot} {sc.ft_rate_hz:g} Hz: claimed {est * 1e3:+.3f} +- "
                f"{se * 1e3:.3f} ms"
            )
    print(f"  static logs (true offset 0, nothing observable): {false}/{statics} claimed an offset")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--logs", type=int, default=24, help="moving engine runs for the coverage")
    p.add_argument("--realisations", type=int, default=4, help="noise realisations per run")
    p.add_argument("--statics", type=int, default=6, help="static logs for false claims")
    p.add_argument("--static-s", type=float, default=120.0, help="length of the noise logs")
    p.add_argument("--seeds", type=int, default=2, help="noise logs per rate and setting")
    p.add_argument("--cache", type=Path, default=Path("/tmp/ft-logs"))
    p.add_argument("--only", choices=("noise", "offset"), default=None)
    p.add_argument(
        "--engine-substeps", type=int, default=1, help="engine steps per fastest sensor sample"
    )
    p.add_argument("--offset-s", type=float, default=12.0, help="length of the offset logs")
    p.add_argument(
        "--drift", choices=("default", "strong", "both"), default="both",
        help="noise logs at the engine's default random walk, the strong one, or both",
    )  # fmt: skip
    p.add_argument(
        "--rates", type=float, nargs="+", default=list(RATES), help="F/T rates of the noise logs"
    )
    args = p.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    if args.only != "offset":
        for strong in {"default": (False,), "strong": (True,), "both": (False, True)}[args.drift]:
            run_noise(args.cache, args.static_s, args.seeds, strong, args.rates)
    if args.only != "noise":
        if args.engine_substeps > 1:
            print(f"\nengine at {args.engine_substeps} steps per sample of the fastest sensor")
        run_offsets(args.logs, args.realisations, args.statics, args.offset_s, args.engine_substeps)


if __name__ == "__main__":
    main()
