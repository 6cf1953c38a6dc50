"""Hostile corpus cases. Short logs: a few JointState messages (with and without a wrench topic,
at 100 Hz and 1 kHz), one message per stream, and a wrench stream that overlaps the joints by
a few samples only; each is exit 5 naming the lengths, or analysed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import cache
from pathlib import Path

from ftaudit import ingest
from ftaudit import simulate as sim
from ftaudit.records import JointStream, LogFormat, WrenchStream

from .corpus import Analysis, Case, Error, Outcome

SOURCE_SAMPLES = 60


@cache
def _source(rate_hz: float) -> sim.SimResult:
    """A noisy lwa4d log of SOURCE_SAMPLES samples at rate_hz, both layouts."""
    return sim.simulate(
        sim.SimConfig(
            duration_s=SOURCE_SAMPLES / rate_hz,
            rate_hz=rate_hz,
            seed=3,
            joint_noise=sim.REALISTIC_JOINT_NOISE,
            base_force_noise=sim.REALISTIC_FORCE_NOISE,
            base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        )
    )


def _joints(js: JointStream, a: int, b: int) -> JointStream:
    return replace(js, log_ns=js.log_ns[a:b], header_ns=js.header_ns[a:b],
                   position=js.position[a:b], velocity=js.velocity[a:b],
                   effort=js.effort[a:b])  # fmt: skip


def _wrenches(ws: WrenchStream, a: int, b: int) -> WrenchStream:
    return replace(ws, log_ns=ws.log_ns[a:b], header_ns=ws.header_ns[a:b], wrench=ws.wrench[a:b])


def short_log(
    n: int, rate_hz: float, base: bool, base_range: tuple[int, int] | None = None
) -> Callable[[Path], Path]:
    """A maker of the first n joint samples at rate_hz, with the base samples of the same
    range (or of base_range) when ``base``."""

    def make(folder: Path) -> Path:
        res = _source(rate_hz)
        assert res.base is not None
        a, b = base_range or (0, n)
        fmt = LogFormat.ROS1_BAG if n % 2 else LogFormat.ROS2_MCAP
        path = folder / f"short-{n}.{'bag' if fmt is LogFormat.ROS1_BAG else 'mcap'}"
        ingest.write_log(
            path,
            fmt,
            joints=[_joints(res.joints, 0, n)],
            wrenches=[_wrenches(res.base, a, b)] if base else [],
            robot_description=res.robot_description,
        )
        return path

    return make


ACCEL = "fewer than the acceleration window"
CLOCK = "cannot estimate the F/T clock offset"

# (messages, rate, wrench topic) -> outcome: under the 51 ms acceleration window at 1 kHz and
# under 5 samples at 100 Hz exit 5; at 100 Hz with a wrench topic the clock-offset search
# needs the streams to overlap beyond +-max_clock_offset_s
OUTCOMES: dict[tuple[int, float, bool], Outcome] = {
    (2, 100.0, False): Error(5, "2 grid samples, " + ACCEL),
    (2, 100.0, True): Error(5, "2 grid samples, " + ACCEL),
    (2, 1000.0, False): Error(5, "2 grid samples, " + ACCEL),
    (2, 1000.0, True): Error(5, "2 grid samples, " + ACCEL),
    (3, 100.0, False): Error(5, "3 grid samples, " + ACCEL),
    (3, 100.0, True): Error(5, "3 grid samples, " + ACCEL),
    (3, 1000.0, False): Error(5, "3 grid samples, " + ACCEL),
    (3, 1000.0, True): Error(5, "3 grid samples, " + ACCEL),
    (10, 100.0, False): Analysis(("noise.joints.no_static",)),
    (10, 100.0, True): Error(5, CLOCK + ": 0 joint grid samples"),
    (10, 1000.0, False): Error(5, "10 grid samples, " + ACCEL),
    (10, 1000.0, True): Error(5, "10 grid samples, " + ACCEL),
    (50, 100.0, False): Analysis(),
    (50, 100.0, True): Analysis(),
    (50, 1000.0, False): Error(5, "50 grid samples, " + ACCEL),
    (50, 1000.0, True): Error(5, "50 grid samples, " + ACCEL),
}


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    out = [
        Case(
            f"short-{n}-msgs-{rate:g}hz-{'with' if base else 'no'}-wrench",
            short_log(n, rate, base),
            outcome,
        )
        for (n, rate, base), outcome in OUTCOMES.items()
    ]
    return [
        *out,
        Case(
            "short-one-message-per-stream",
            short_log(1, 100.0, True),
            Error(5, "has 1 usable sample(s)"),
        ),
        Case(
            "short-wrench-overlaps-3-samples",
            short_log(50, 100.0, True, (47, 60)),
            Error(5, "F/T stream 13 samples, 0.12 s"),
        ),
    ]
