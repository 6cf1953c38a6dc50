"""Fuzzing the readers and the alignment with hypothesis: mutated bytes of small valid MCAP
files and ROS 1 bags, and arbitrary stamps and values, either read/align or raise an
FtauditError; never another exception, never a hang (each example's work is bounded by the
file size and the chunk limit).

Runs for about 60 s in the suite (marked slow); ``FTAUDIT_FUZZ_SECONDS=600`` runs it longer by
hand. The number of examples tried and any crash are printed.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftaudit.config import AlignmentConfig
from ftaudit.errors import FtauditError
from ftaudit.ingest import inspect_log, load_log
from ftaudit.records import JointStream, LogFormat

from . import corpus

pytestmark = pytest.mark.slow

SECONDS = float(os.environ.get("FTAUDIT_FUZZ_SECONDS", "60"))
_TRIED: dict[str, int] = {}


def _small_log(folder: Path, kind: str) -> bytes:
    """A 0.5 s, 50 Hz simulated log in small chunks, as bytes."""
    from dataclasses import replace

    from ftaudit import simulate as sim

    cfg = replace(corpus.config(), duration_s=0.5, rate_hz=50.0)
    res = sim.simulate(cfg)
    tmp = folder / f"src-{kind}.{'bag' if kind.startswith('bag') else 'mcap'}"
    fmt = LogFormat.ROS1_BAG if kind.startswith("bag") else LogFormat.ROS2_MCAP
    from ftaudit import ingest

    assert res.base is not None
    ingest.write_log(tmp, fmt, joints=[res.joints], wrenches=[res.base])
    if kind == "mcap":
        out = corpus.rechunk(tmp, folder / "small.mcap", "lz4", chunk_size=1024)
    elif kind == "mcap-none":
        out = corpus.rechunk(tmp, folder / "small-none.mcap", "", chunk_size=1024)
    else:
        out = tmp
    return out.read_bytes()


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("fuzz")
    return {k: _small_log(folder, k) for k in ("mcap", "mcap-none", "bag")}


@pytest.fixture(scope="module", autouse=True)
def _report(request: pytest.FixtureRequest):
    yield
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(f"\nfuzz: examples tried {_TRIED}, budget {SECONDS:.0f} s over the four targets")


mutation = st.lists(
    st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255), st.sampled_from("xsic")),
    min_size=1,
    max_size=8,
)


def _mutate(data: bytes, edits: list[tuple[float, int, str]]) -> bytes:
    """Apply edits: x = xor a byte, s = set it, i = insert one, c = cut the file there."""
    buf = bytearray(data)
    for where, value, kind in edits:
        at = int(where * len(buf)) if buf else 0
        if kind == "x" and buf:
            buf[at] ^= value or 1
        elif kind == "s" and buf:
            buf[at] = value
        elif kind == "i":
            buf[at:at] = bytes([value])
        elif kind == "c":
            del buf[at:]
    return bytes(buf)


def _read(path: Path) -> None:
    for call in (inspect_log, lambda p: load_log(p), lambda p: load_log(p, fast=False)):
        with contextlib.suppress(FtauditError):
            call(path)


@pytest.mark.parametrize("kind", ["mcap", "mcap-none", "bag"])
def test_fuzz_reader(kind: str, seeds: dict[str, bytes], tmp_path: Path) -> None:
    data = seeds[kind]
    path = tmp_path / ("f.bag" if kind == "bag" else "f.mcap")
    stop = time.monotonic() + SECONDS / 4

    @settings(
        max_examples=10, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    @given(mutation)
    def one(edits: list[tuple[float, int, str]]) -> None:
        path.write_bytes(_mutate(data, edits))
        t = time.monotonic()
        _read(path)
        assert time.monotonic() - t < 300, "a read took more than 300 s (a hang)"
        _TRIED[kind] = _TRIED.get(kind, 0) + 1

    while time.monotonic() < stop:
        one()


stamps = st.lists(st.integers(-(2**40), 2**40), min_size=0, max_size=60)
values = st.floats(allow_nan=True, allow_infinity=True, width=64)


def test_fuzz_align() -> None:
    """Arbitrary stamps (duplicates, reversals, jumps) and values (NaN, Inf, huge) into the
    joint alignment: a grid or an FtauditError."""
    from ftaudit.align import align_joints

    stop = time.monotonic() + SECONDS / 4

    @settings(
        max_examples=10, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    @given(stamps, st.data())
    def one(deltas: list[int], data: st.DataObject) -> None:
        n = len(deltas)
        header = 1_700_000_000 * 10**9 + np.cumsum(np.asarray(deltas, dtype=np.int64) // 1000)
        log = header + data.draw(st.integers(0, 10**6))
        arr = data.draw(st.lists(values, min_size=3 * n * 2, max_size=3 * n * 2))
        a = np.asarray(arr, dtype=np.float64).reshape(3, n, 2) if n else np.zeros((3, 0, 2))
        js = JointStream("/j", ("a", "b"), log.astype(np.int64), header.astype(np.int64), *a)
        # broken stamps (4 stamps 1 ns apart and one 100 s later) are an AnalysisError, not a
        # grid of 1e11 samples; huge readings (1e158 rad) give inf, not a RuntimeWarning (an
        # error under this suite's filterwarnings)
        with contextlib.suppress(FtauditError):
            align_joints(js, np.array([0, 1]), AlignmentConfig())
        _TRIED["align"] = _TRIED.get("align", 0) + 1

    while time.monotonic() < stop:
        one()


table_times = st.lists(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True, width=64),
        st.floats(0.0, 1e10),
        st.sampled_from([9.3e9, 9.2233720368e9, -0.0, 1e-9]),  # seconds near 2^63 ns, zero
    ),
    min_size=1,
    max_size=40,
)


@settings(max_examples=40, deadline=None, database=None)
@given(table_times)
def test_fuzz_table_times(tmp_path_factory: pytest.TempPathFactory, seconds: list[float]) -> None:
    """Any float seconds in a CSV time column: the rows whose time is finite and in 0 to 2^63 ns
    are read (in time order), the others dropped with ingest.time_out_of_range; none usable is
    one InputError."""
    from ftaudit.errors import InputError

    path = tmp_path_factory.mktemp("table") / "t.csv"
    rows = "".join(f"{s!r},{k}\n" for k, s in enumerate(seconds))
    path.write_text("time,a_pos\n" + rows, encoding="utf-8")
    with np.errstate(over="ignore", invalid="ignore"):  # seconds near the float's limit
        ns = np.array(seconds) * 1e9 if seconds else np.empty(0)
        ok = np.isfinite(ns) & (ns >= 0) & (ns < 2.0**63)
    if not ok.any():
        with pytest.raises(InputError, match="no row has a usable time"):
            load_log(path)
        return
    log = load_log(path)
    stream = log.joints["/joint_states"]
    assert sorted(stream.position[:, 0].tolist()) == np.flatnonzero(ok).tolist()
    assert bool(np.all(stream.log_ns >= 0))
    found = [f.id for f in log.index.findings]
    assert found == ([] if ok.all() else ["ingest.time_out_of_range"])


@settings(max_examples=25, deadline=None, database=None)
@given(st.lists(st.integers(0, 2**64 - 1), min_size=1, max_size=30), st.sampled_from(["", "lz4"]))
def test_fuzz_mcap_log_times(
    tmp_path_factory: pytest.TempPathFactory, times: list[int], compression: str
) -> None:
    """Any uint64 MCAP log times: the fast reader equals the reference, messages past 2^63 ns
    dropped and counted, the rest read, or both refuse with the same InputError."""
    from ftaudit.errors import InputError

    from .test_fast_read import Make, assert_same, uniform_topics, write_messages

    make = Make(False)
    (joints,) = [t for t in uniform_topics(make, len(times)) if t[0] == "/joint_states"]
    msgs = [(t, msg) for t, (_, msg) in zip(times, joints[2], strict=True)]
    path = tmp_path_factory.mktemp("times") / "cdr.mcap"
    write_messages(path, [(joints[0], joints[1], msgs)], chunk_size=400, compression=compression)
    late = sum(t >= 2**63 for t in times)
    try:
        fast = load_log(path)
    except InputError as err:
        assert late == len(times)
        with pytest.raises(InputError) as ref:
            load_log(path, fast=False)
        assert str(ref.value) == str(err)
        return
    assert_same(fast, load_log(path, fast=False))
    assert len(fast.joints["/joint_states"]) == len(times) - late
    assert [f.id for f in fast.findings].count("ingest.time_out_of_range") == (1 if late else 0)
