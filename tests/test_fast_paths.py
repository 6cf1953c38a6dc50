"""Fast paths equal their plain references: the compiled kernels operation for operation,
the compact filter runs sample for sample, and the whole analysis summary.json for summary.json.

Tolerances: most fast paths repeat numpy's arithmetic in numpy's order and are compared for
equality; where the order of a sum differs (the detection statistic, the clock-offset normal
equations, the partition's GLR, the compiled RNEA against pinocchio) the results agree to
rounding (1e-9 relative is allowed; what is seen is about 1e-12; 1e-6 for detectability, whose
worst poses are ill-conditioned), and the decisions made on them (events, their extents) are
identical.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ftaudit import align, detect, dynamics, kalman, kernels, pipeline, residuals
from ftaudit import simulate as sim
from ftaudit import summary as summaries
from ftaudit.analysis import Analysis
from ftaudit.config import AlignmentConfig, CellConfig, pose_matrix
from ftaudit.detect import glr
from ftaudit.outputs import _FollowingDigest, arrow_column, write_residuals
from ftaudit.records import LogFormat

from .conftest import noisy_config

RTOL = 1e-9
# the minimum detectable force at a near-singular pose goes as 1 / sqrt(lambda_min) of a nearly
# singular information matrix: rounding-level differences of the expected torques (the compiled
# RNEA against pin.rnea, ~1e-16) come out of it at ~1e-8
RTOL_WORST_POSE = 1e-6
# a contact candidate's probability and spread are exp(-(chi2 - best) / 2 s^2) of misfits summed
# over the event's samples (~1e5 at a strong push): rounding-level differences of the filters'
# outputs move their differences by ~0.1, and a probability of 0.9996 by ~1e-5
RTOL_CONTACT = 1e-4


# ------------------------------------------------------------------------------------------
# the whole analysis


@pytest.fixture(scope="module")
def analyses(tmp_path_factory) -> tuple[Analysis, Analysis, Path]:
    path = tmp_path_factory.mktemp("fast") / "log.mcap"
    cfg = noisy_config(seed=11, duration_s=12.0, rest_s=2.0)
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    fast = pipeline.analyze(path, CellConfig())
    ref = pipeline.analyze(path, CellConfig(), reference=True)
    return fast, ref, path


def _compare(x: Any, y: Any, where: str, out: list[str]) -> None:
    if isinstance(x, dict):
        assert set(x) == set(y), where
        for k in x:
            if k not in ("stage_seconds", "command"):
                _compare(x[k], y[k], f"{where}.{k}", out)
    elif isinstance(x, list):
        assert len(x) == len(y), where
        for i, (a, b) in enumerate(zip(x, y, strict=True)):
            _compare(a, b, f"{where}[{i}]", out)
    elif isinstance(x, float) and isinstance(y, float):
        tol = RTOL_WORST_POSE if where.startswith("summary.detectability") else RTOL
        if ".contact." in where and where.endswith(("probability", "point_uncertainty_m")):
            tol = RTOL_CONTACT
        if not math.isclose(x, y, rel_tol=tol, abs_tol=1e-300):
            out.append(f"{where}: {x!r} != {y!r}")
    elif x != y:
        out.append(f"{where}: {x!r} != {y!r}")


def test_summary_of_the_fast_path_equals_the_reference(analyses):
    fast, ref, _ = analyses
    assert fast.events.events, "the log must have events for the comparison to mean much"
    a = json.loads(json.dumps(summaries.summary(fast)))
    b = json.loads(json.dumps(summaries.summary(ref)))
    diffs: list[str] = []
    _compare(a, b, "summary", diffs)
    assert not diffs, "\n".join(diffs[:20])
    assert np.array_equal(fast.events.mask, ref.events.mask)
    for name in fast.events.statistic:
        np.testing.assert_allclose(
            fast.events.statistic[name], ref.events.statistic[name], rtol=RTOL, atol=1e-12
        )


def _same_forces(got: np.ndarray, want: np.ndarray) -> None:
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got, want, rtol=RTOL_WORST_POSE)


def test_pose_studies_of_the_fast_path_equal_the_reference(analyses):
    """The observability, the minimum detectable forces and the noise sweep, array for array
    (the summary holds their percentiles): from the shared Jacobians and the compiled
    decompositions against each study's own Jacobians and LAPACK. Singular values to 8 eps of
    the largest map's (a structural zero may be LAPACK's 0 and the kernel's 1e-18), directions
    where the smallest singular value is 1e-6 clear of the next."""
    fast, ref, _ = analyses
    o, r = fast.observability, ref.observability
    assert o.links == r.links and np.array_equal(o.idx, r.idx)
    np.testing.assert_allclose(o.sigma_min, r.sigma_min, rtol=RTOL, atol=8 * np.finfo(float).eps)
    np.testing.assert_allclose(o.base_sigma_min, r.base_sigma_min, rtol=1e-14)
    seen = r.sigma_min > 1e-3
    np.testing.assert_allclose(o.blind_dir[seen], r.blind_dir[seen], atol=1e-9)
    assert fast.blind and len(fast.blind) == len(ref.blind)
    for a, b in zip(fast.blind, ref.blind, strict=True):
        assert (a.link, a.t_start_s, a.t_end_s, a.q) == (b.link, b.t_start_s, b.t_end_s, b.q)
        assert math.isclose(a.sigma_min_m, b.sigma_min_m, rel_tol=RTOL)
        np.testing.assert_allclose(a.direction, b.direction, atol=1e-9)
    d, e = fast.detectability, ref.detectability
    for name in e.mdf:
        _same_forces(d.mdf[name], e.mdf[name])
        for axis in "xyz":
            _same_forces(d.ee_axes[name][axis], e.ee_axes[name][axis])
    for link, per in e.links.items():
        for name, x in per.items():
            _same_forces(d.links[link][name], x)
    assert set(fast.sweep) == set(ref.sweep) == {"joints", "base"}
    for name, sw in ref.sweep.items():
        got = fast.sweep[name]
        for field in ("sensor_median", "sensor_p95", "model_median", "model_p95"):
            _same_forces(getattr(got, field), getattr(sw, field))
        assert got.required_factor == sw.required_factor
        assert math.isclose(got.floor_N, sw.floor_N, rel_tol=RTOL_WORST_POSE)
    assert any(sw.required_factor is not None for sw in ref.sweep.values())  # a target is met


def test_residuals_parquet_equals_the_pandas_reference(analyses, tmp_path):
    """The row-group writer gives the table DataFrame.to_parquet(index=False) gives, with the
    filter outputs of a full run_filter, and the same schema (pandas metadata included); the
    digest it returns is the file's."""
    fast, _, _ = analyses
    path = tmp_path / "fast.parquet"
    extra = summaries.sample_columns(fast)
    digest = write_residuals(path, fast.residuals, fast.events, extra)
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()  # taken as it was written
    cols = residuals.residual_columns(fast.residuals)
    for f in fast.events.filters.values():
        r = f.run
        full = kalman.run_filter(r.z, r.event, r.valid, r.dt, r.params)
        for k, ch in enumerate(f.layout.channels):
            cols[f"{ch}_ext"] = full.e[:, k]
            cols[f"{ch}_bias"] = full.b[:, k]
    cols["event"] = fast.events.mask
    cols.update({name: col[:] for name, col in extra.items()})
    pd.DataFrame(cols).to_parquet(tmp_path / "ref.parquet", index=False)
    got, want = pq.read_table(path), pq.read_table(tmp_path / "ref.parquet")
    assert got.schema.equals(want.schema, check_metadata=True)
    assert got.equals(want)
    group = pq.ParquetFile(path).metadata.row_group(0)  # min/max kept for the clock and events
    columns = [group.column(i) for i in range(group.num_columns)]
    stats = {c.path_in_schema: c.is_stats_set for c in columns}
    assert stats["t_ns"] and stats["event"] and sum(stats.values()) == 2
    codecs = {c.path_in_schema: c.compression for c in columns}  # plain: the model's noise
    assert {n for n, c in codecs.items() if c == "UNCOMPRESSED"} == {
        n for n in got.column_names if n.endswith(("_pred", "_res", "_bias"))
    }
    assert set(codecs.values()) == {"UNCOMPRESSED", "SNAPPY"} and codecs["t_ns"] == "SNAPPY"


def test_following_digest_is_the_files_sha256(tmp_path):
    """The digest taken on a thread while a writer appends (sometimes faster, sometimes slower
    than the thread reads, ending on an empty write) is the sha256 of the whole file."""
    rng = np.random.default_rng(4)
    path = tmp_path / "grown.bin"
    with path.open("wb") as fh:
        digest = _FollowingDigest(path)
        for k in range(40):
            fh.write(rng.bytes(int(rng.integers(0, 300_000))))
            fh.flush()
            if k % 7 == 0:
                time.sleep(0.01)  # the thread catches up and waits
    assert digest.finish() == hashlib.sha256(path.read_bytes()).hexdigest()


def test_arrow_column_is_pa_array():
    """The columns made from their buffers (no pandas import) equal pa.array's: NaN as null,
    bools packed, integers and floats as they are, strided input, empty and all-NaN columns."""
    rng = np.random.default_rng(3)
    xs = [
        rng.standard_normal(1001),
        np.where(rng.random(1003) < 0.1, np.nan, 1.5),
        rng.random(999) < 0.5,
        np.arange(17, dtype=np.int64) * 10**15,
        np.arange(5, dtype=np.int32),
        rng.standard_normal(20)[::2],
        np.full(9, np.nan),
        np.zeros(0),
        np.zeros(0, dtype=bool),
    ]
    for x in xs:
        got = arrow_column(x)
        got.validate(full=True)
        want = pa.array(x, mask=np.isnan(x)) if x.dtype.kind == "f" else pa.array(x)
        assert got.type == want.type and got.null_count == want.null_count
        assert got.equals(want)
    with pytest.raises(TypeError):
        arrow_column(np.zeros((2, 2)))


# ------------------------------------------------------------------------------------------
# kernels against numpy and SciPy


def test_interp_columns_is_np_interp():
    rng = np.random.default_rng(1)
    ts = 10**18 + np.cumsum(rng.integers(800_000, 1_200_000, 5000)).astype(np.int64)
    values = rng.standard_normal((5000, 5))
    rows = rng.permutation(5000)  # any row order, as align's stamp order
    cols = np.array([4, 0, 2])
    grid = ts[0] - 3_000_000 + np.arange(5200, dtype=np.int64) * 1_000_000
    grid = np.sort(np.r_[grid, ts[::7]])  # points exactly on knots too
    got = align.interp_rows(ts, values, rows, cols, grid)
    want = align._interp(ts, values[rows][:, cols], grid)
    assert np.array_equal(got, want)
    # in spans (as two threads make the halves of a long grid), cut before the first knot, on a
    # knot, between knots and after the last
    on_knot = int(np.searchsorted(grid, ts[700]))
    for cuts in ([0, 1, grid.size], [0, on_knot, grid.size], [0, 2600, 4000, grid.size - 1,
                 grid.size]):  # fmt: skip
        out = np.full(want.shape, np.nan)
        for i0, i1 in itertools.pairwise(cuts):
            kernels.interp_span(ts, values, rows.astype(np.int64), cols, grid, out, i0, i1)
        assert np.array_equal(out, want), cuts


@pytest.mark.parametrize(
    ("deriv", "delta", "n"), [(1, 1e-3, 30_000), (2, 1e-3, 5000), (1, 1.0, 400)]
)
def test_savgol_is_scipys(deriv, delta, n):
    """The compiled interior (ndimage's antisymmetric or general loop, as the coefficients
    come) with SciPy's own edge fits: savgol_filter's numbers."""
    from scipy.signal import savgol_filter

    x = np.cumsum(np.random.default_rng(17).standard_normal((n, 7)), axis=0)
    got = align._savgol(x, 51, 3, deriv, delta)
    want = savgol_filter(x, 51, 3, deriv=deriv, delta=delta, axis=0, mode="interp")
    assert np.array_equal(got, want)


@pytest.mark.parametrize(("deriv", "n"), [(1, 30_000), (2, 5000), (1, 60)])
def test_acceleration_bandwidth_is_ndimages(deriv, n):
    """The compiled smoothing of the readings at the acceleration's bandwidth equals
    ndimage's correlation in the interior, and leaves the rows within half a window of the ends
    (all of a log shorter than a window and a half) as measured."""
    x = np.cumsum(np.random.default_rng(18).standard_normal((n, 7)), axis=0)
    got = align.at_acceleration_bandwidth(x, 51, 3, deriv, 1e-3)
    want = align.at_acceleration_bandwidth(x, 51, 3, deriv, 1e-3, reference=True)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    assert np.array_equal(got[:25], x[:25]) and np.array_equal(got[-25:], x[-25:])
    if n > 51:
        assert not np.array_equal(got[25:-25], x[25:-25])


def test_finite_rows_is_numpys():
    rng = np.random.default_rng(8)
    z = rng.standard_normal((5000, 7))
    for value in (np.nan, np.inf, -np.inf):
        z[rng.integers(0, 5000, 40), rng.integers(0, 7, 40)] = value
    assert np.array_equal(kernels.finite_rows(z), np.isfinite(z).all(axis=1))
    assert kernels.finite_rows(np.zeros((0, 3))).shape == (0,)


def test_interval_valid_equals_searchsorted():
    rng = np.random.default_rng(2)
    ts = np.cumsum(rng.integers(1, 5, 3000) * 1000).astype(np.int64)
    ts = np.delete(ts, np.arange(500, 540))  # a gap
    grid = np.arange(ts[0] - 5000, ts[-1] + 5000, 700, dtype=np.int64)
    for max_dt in (1000.0, 2500.0, 3000.0):
        fast = align.interval_valid(ts, grid, max_dt)
        assert np.array_equal(fast, align.interval_valid(ts, grid, max_dt, reference=True))


@pytest.mark.parametrize(
    "x",
    [
        np.random.default_rng(3).standard_normal(300_001),
        np.random.default_rng(4).standard_normal(300_000),
        np.cumsum(np.random.default_rng(5).standard_normal(200_000)),  # drift: a biased sample
        np.round(np.random.default_rng(6).standard_normal(150_000) * 2),  # many ties
        np.sort(np.random.default_rng(7).standard_normal(100_000)),
        np.full(70_000, 3.5),
        np.random.default_rng(8).standard_normal(999),
    ],
)
def test_median_is_np_median(x):
    m = kernels.median(x)
    assert m == np.median(x)
    assert kernels.median(x, m) == np.median(np.abs(x - m))


def test_masked_cumsum_is_np_cumsum():
    rng = np.random.default_rng(9)
    z = rng.standard_normal((4000, 6))
    ok = rng.random(4000) > 0.2
    C = np.zeros((4001, 6))
    np.cumsum(np.where(ok[:, None], z, 0.0), axis=0, out=C[1:])
    assert np.array_equal(kernels.masked_cumsum(z, ok, 0, 6), C)
    assert np.array_equal(kernels.masked_cumsum(z, ok, 2, 5), C[:, 2:5])


def test_allan_group_increments_are_allan_increments_of_the_sums():
    """The one-pass increments of every block length equal allan_increments of the whole
    masked sums, bit for bit, for every column of a group (and the counts match)."""
    rng = np.random.default_rng(10)
    M = 20_000
    z = rng.standard_normal((M, 5)).cumsum(axis=0) * 0.01 + rng.standard_normal((M, 5))
    ok = rng.random(M) > 0.05
    ok[3000:3400] = False  # a gap longer than a block
    cv = np.zeros(M + 1)
    np.cumsum(ok, out=cv[1:])
    ns = np.array([1, 10, 200, 1000, 5000], dtype=np.int64)
    caps = np.array([(M - 2 * n) // kernels.allan_step(int(n), M) + 1 for n in ns], dtype=np.int64)
    for c0, c1 in ((0, 5), (1, 3), (4, 5)):
        out = np.full((c1 - c0) * int(caps.sum()), np.nan)
        counts = kernels.allan_group_increments(z, ok, c0, c1, ns, out, caps)
        # the same over stretches of the log, the state carried
        state = kernels.allan_state(ns, c1 - c0, M, caps)
        streamed = np.full_like(out, np.nan)
        for a, b in itertools.pairwise([0, 1, 2999, 3001, 3400, 7777, M]):
            kernels.allan_stream(z[a:b], ok[a:b], a, M, c0, c1, ns, streamed, caps, *state)
        assert np.array_equal(state[5], counts)
        assert np.array_equal(streamed, out, equal_nan=True)
        C = kernels.masked_cumsum(z, ok, c0, c1)
        off = 0
        for i, n in enumerate(ns):
            for c in range(c1 - c0):
                buf = np.empty(caps[i])
                count = kernels.allan_increments(C, cv, int(n), c, buf)
                assert counts[i] == count
                start = off + c * int(caps[i])
                assert np.array_equal(out[start : start + count], buf[:count])
            off += (c1 - c0) * int(caps[i])


def test_allan_step_caps_the_block_ends():
    """Every max(1, n // 20)-th block end while there are at most ALLAN_CAP of them; beyond,
    a step that keeps their number under the cap."""
    cap = kernels.ALLAN_CAP
    for n in (1, 10, 500, 30_000):
        for M in (4 * n, 20_000, cap + 2 * n - 1, cap + 2 * n, 3_600_000, 50_000_000):
            step = kernels.allan_step(n, M)
            count = len(range(n, M - n + 1, step))
            assert count <= max(cap, 1)
            if M - 2 * n + 1 <= cap:
                assert step == max(1, n // 20)


def test_noise_estimate_of_a_long_log_equals_the_reference():
    """Past ALLAN_CAP samples (the capped step) the compiled noise estimate is numpy's."""
    rng = np.random.default_rng(12)
    M = kernels.ALLAN_CAP + 60_000
    z = rng.standard_normal((M, 2)) * [0.1, 2.0] + rng.standard_normal((M, 2)).cumsum(0) * 1e-4
    valid = rng.random(M) > 0.01
    fast = detect.estimate_noise(z, valid, 1e-3)
    ref = detect.estimate_noise(z, valid, 1e-3, reference=True)
    for a, b in zip(fast, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12)


@pytest.mark.parametrize("share", [1.0, 0.7, 0.0])
def test_fit_statistics_equals_the_numpy_reference(share):
    rng = np.random.default_rng(10)
    M = 20_000
    pred = rng.standard_normal((M, 4)) * [1, 5, 10, 0.1]
    meas = pred * 1.03 + rng.standard_normal((M, 4)) * 0.2 + 1.5
    lay = residuals.Layout.from_prediction(
        tuple("abcd"), ("N",) * 4, meas, pred, rng.random(M) < share
    )
    a, b = residuals.fit_statistics(lay), residuals.fit_statistics_reference(lay)
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
        else:
            assert x == y, f.name


def test_to_sensor_equals_the_numpy_form():
    w = np.random.default_rng(11).standard_normal((5000, 6))
    T = pose_matrix((0.02, -0.01, 0.08), (0.1, -0.2, 0.4))
    got, want = dynamics._to_sensor(w, T), dynamics._to_sensor_reference(w, T)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    assert np.array_equal(dynamics._to_sensor(w, np.eye(4)), w)


# ------------------------------------------------------------------------------------------
# compact filter runs


def _filter_data(M: int = 30_000, m: int = 5, seed: int = 12):
    rng = np.random.default_rng(seed)
    sigma = rng.uniform(0.05, 0.5, m)
    z = np.cumsum(rng.normal(0, 1e-3, (M, m)), axis=0) + rng.normal(0, 1, (M, m)) * sigma
    event = np.zeros(M, dtype=bool)
    for a in (5000, 12_000, 20_000):
        event[a : a + 900] = True
        z[a : a + 900] += rng.normal(0, 20, m) * sigma
    valid = rng.random(M) > 0.01
    z[rng.integers(0, M, 20), rng.integers(0, m, 20)] = np.nan
    p = kalman.FilterParams(
        R=sigma**2,
        q_b=(0.05 * sigma) ** 2,
        q_d=(0.01 * sigma) ** 2,
        q_e=(20 * sigma) ** 2,
        p0_b=(10 * sigma) ** 2,
        p0_d=(0.1 * sigma) ** 2,
        p0_e=(10 * sigma) ** 2,
        b0=np.zeros(m),
    )
    return z, event, valid, 1e-3, p


def test_track_gives_the_full_runs_outputs_exactly():
    z, event, valid, dt, p = _filter_data()
    full = kalman.run_filter(z, event, valid, dt, p)
    track = kalman.track_filter(z, event, valid, dt, p, cumulative=True)
    C, _ = detect.cumulative(detect.normalised_innovations(full, valid), valid)
    assert track.cum is not None and np.array_equal(track.cum, C)
    M = z.shape[0]
    for a, b in [(0, M), (0, 1), (M - 1, M), (4095, 4097), (8192, 8192), (12_345, 23_456)]:
        part = track.rows(a, b)
        for f in fields(kalman.FilterRun):
            want = getattr(full, f.name)[a:b]
            assert np.array_equal(getattr(part, f.name), want, equal_nan=True), (f.name, a, b)
    last = track.last()
    assert all(
        np.array_equal(getattr(last, f.name), getattr(full, f.name)[-1:], equal_nan=True)
        for f in fields(kalman.FilterRun)
    )
    window = kalman.OutputWindow(track, ("nu_q", "S_q"), span=1000)
    for a, b in [(100, 150), (120, 900), (5000, 5010), (2000, 9000)]:
        got = window.get(a, b)
        assert np.array_equal(got["nu_q"], full.nu_q[a:b], equal_nan=True)
        assert np.array_equal(got["S_q"], full.S_q[a:b])


def _shifted_innovations(
    rng: np.random.Generator, M: int, mj: int, mb: int, shifts: tuple[tuple[int, int, float], ...]
) -> tuple[np.ndarray, np.ndarray]:
    """White innovations of two layouts, (M, mj) and (M, mb), with mean shifts (start, length,
    size): +size on the first layout, -size / 2 on the second."""
    wj, wb = rng.standard_normal((M, mj)), rng.standard_normal((M, mb))
    for a, n, s in shifts:
        wj[a : a + n] += s
        wb[a : a + n] -= s / 2
    return wj, wb


def test_detection_equals_the_reference_per_detector():
    """Two layouts and their fusion in one compiled pass: the same detections as
    detect_reference on each detector's stacked sums, peaks and maxima to rounding."""
    rng = np.random.default_rng(13)
    M = 40_000
    wj, wb = _shifted_innovations(rng, M, 7, 6, ((3000, 300, 1.2), (15_000, 2500, 0.25),
                                                 (30_000, 20, 4.0)))  # fmt: skip
    vj = rng.random(M) > 0.005
    vb = vj & (rng.random(M) > 0.005)
    wj[~vj], wb[~vb] = 0.0, 0.0
    Cj, cvj = detect.cumulative(wj, vj)
    Cb, cvb = detect.cumulative(wb, vb)
    Cf, cvf = detect.cumulative(np.hstack([wj, wb]), vj & vb)
    th = detect.thresholds(
        {"joints": 7, "base": 6, "fused": 13}, 1000.0, (0.005, 0.02, 0.1, 0.5, 2.0),
        CellConfig().detection,
    )  # fmt: skip
    C = {
        "joints": detect.Cumulative((Cj,), cvj),
        "base": detect.Cumulative((Cb,), cvb),
        "fused": detect.Cumulative((Cj, Cb), cvf),
    }
    found, stat = detect.detect(C, th)
    want: list[detect.Detection] = []
    for name, (Cn, cv) in {"joints": (Cj, cvj), "base": (Cb, cvb), "fused": (Cf, cvf)}.items():
        d, s = detect.detect_reference(name, Cn, cv, th)
        want += d
        np.testing.assert_allclose(stat[name], s, rtol=RTOL, atol=1e-12)
    assert len(found) == len(want) > 3
    for x, y in zip(found, want, strict=True):
        assert (x.detector, x.start, x.end, x.window) == (y.detector, y.start, y.end, y.window)
        assert math.isclose(x.peak_T, y.peak_T, rel_tol=RTOL)
    a, b = 2900, 5000
    assert detect.partition(C["fused"], a, b, 60.0) == detect.partition(Cf, a, b, 60.0, True)
    assert detect.partition(Cj, 0, M - 1, 60.0) == detect.partition(Cj, 0, M - 1, 60.0, True)


def test_detection_in_parts_equals_one_pass(monkeypatch):
    """The samples split in parts (as detect splits them over two threads), cut inside events
    and between them: the same runs and maxima as one pass over all of them."""
    rng = np.random.default_rng(21)
    M = 30_000
    wj, wb = _shifted_innovations(rng, M, 3, 2, ((3000, 300, 1.2), (15_000, 2500, 0.25),
                                                 (24_000, 20, 4.0)))  # fmt: skip
    v = rng.random(M) > 0.01
    wj[~v], wb[~v] = 0.0, 0.0
    Cj, cv = detect.cumulative(wj, v)
    Cb, _ = detect.cumulative(wb, v)
    cvs = np.stack([cv, cv, cv])
    use = np.array([[True, False], [False, True], [True, True]])
    windows = np.array([5, 20, 100, 500, 2000])
    on = np.tile([[25.0], [20.0], [35.0]], (1, 5))
    off = 0.6 * on

    def scan(bounds: list[int]) -> tuple[np.ndarray, set[tuple[Any, ...]]]:
        t_max, found = np.full((3, M), np.nan), set()
        for k0, k1 in itertools.pairwise(bounds):
            runs, peaks = np.empty((500, 5), dtype=np.int64), np.empty(500)
            n = kernels.whitened_window_alarms(
                Cj, Cb, cvs, use, windows, on, off, t_max, runs, peaks, k0, k1,
                kernels.NO_WHITENING, kernels.NO_WHITENING, 1,
            )  # fmt: skip
            assert n <= 500
            found |= {(*map(int, r), float(p)) for r, p in zip(runs[:n], peaks[:n], strict=True)}
        return t_max, found

    one_max, one = scan([0, M])
    assert len(one) > 10 and np.isfinite(one_max).all()
    for bounds in ([0, 3100, M], [0, 15_800, M], [0, 16_000, 24_010, M], [0, 1, M - 1, M]):
        t_max, found = scan(bounds)
        assert found == one, bounds
        assert np.array_equal(t_max, one_max), bounds
    # and through detect, with the split at 100 samples
    C = {"joints": detect.Cumulative((Cj,), cv)}
    th = detect.thresholds({"joints": 3}, 1000.0, (0.005, 0.02, 0.1, 0.5, 2.0),
                           CellConfig().detection)  # fmt: skip
    whole = detect.detect(C, th)
    monkeypatch.setattr(glr, "DETECT_SPLIT", 100)
    halves = detect.detect(C, th)
    assert halves[0] == whole[0] and len(whole[0]) > 2
    assert np.array_equal(halves[1]["joints"], whole[1]["joints"])


@pytest.mark.parametrize("M", [60_000, 300, 35])  # 35: too short for 10 ms blocks
def test_estimate_noise_equals_the_numpy_reference(M):
    z, _, valid, dt, _ = _filter_data(M=M, seed=14)
    z = np.where(np.isfinite(z), z, 0.0)
    fast = detect.estimate_noise(z, valid, dt)
    ref = detect.estimate_noise(z, valid, dt, reference=True)
    assert all(np.array_equal(a, b) for a, b in zip(fast, ref, strict=True))


def test_clock_offset_search_equals_the_lag_by_lag_reference():
    cfg = replace(noisy_config(seed=15, duration_s=6.0), clock_offset_s=0.0013)
    result = sim.simulate(cfg)
    acfg = AlignmentConfig()
    grid, _ = align.align_joints(
        result.joints, np.arange(len(result.joints.names)), acfg, reference=True
    )
    exp = dynamics.expected_wrenches(result.robot, grid.q, grid.v, grid.a)
    robot = result.robot

    def ee(idx: np.ndarray) -> np.ndarray:
        return dynamics.frame_positions(robot, grid.q[idx], robot.ee_frame)

    for kw in ({}, {"ee_position": ee, "sensor_pose": robot.sensor_pose}):
        fast = align.estimate_clock_offset(grid, exp.base, result.base, acfg, **kw)  # type: ignore[arg-type]
        ref = align.estimate_clock_offset(grid, exp.base, result.base, acfg, reference=True, **kw)  # type: ignore[arg-type]
        assert math.isclose(fast[0], ref[0], rel_tol=RTOL)
        assert math.isclose(fast[1], ref[1], rel_tol=1e-6)
        assert abs(fast[0] - 0.0013) < 2e-4


# ------------------------------------------------------------------------------------------
# the compiled RNEA

_URDF = """<robot name="mixed">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.01 0.02 0.1"/><mass value="2.0"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0.0" iyy="0.03" iyz="0.002" izz="0.01"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.1 0.0 0.02"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0.0" ixz="0.001" iyy="0.02" iyz="0.0" izz="0.015"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.0 0.05 0.0"/><mass value="0.8"/>
    <inertia ixx="0.004" ixy="0.0" ixz="0.0" iyy="0.003" iyz="0.0" izz="0.005"/></inertial></link>
  <link name="l4"><inertial><origin xyz="0.02 0.0 0.03"/><mass value="0.5"/>
    <inertia ixx="0.002" ixy="0.0" ixz="0.0" iyy="0.002" iyz="0.0" izz="0.001"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0.1 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.1 0.3" rpy="0 0.3 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="100" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0 0" rpy="0 0 -0.4"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <joint name="j4" type="prismatic"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.1 0.05" rpy="0.2 0.1 0"/><axis xyz="0.8 0 0.6"/>
    <limit lower="-1" upper="1" effort="100" velocity="1"/></joint>
</robot>"""


def test_compiled_rnea_equals_pinocchio_on_every_joint_kind():
    """Revolute and prismatic joints about aligned and unaligned axes, with a sensor pose:
    the compiled RNEA (split over threads) against pin.rnea per sample and pinocchio's
    batched free-flyer RNEA."""
    from ftaudit import model

    robot = model.load_robot(
        model.RobotSpec(urdf_text=_URDF, sensor_pose=pose_matrix((0.1, 0, 0.2), (0, 0.2, 0.5)))
    )
    kinds = {robot.pin_model.joints[j].shortname() for j in range(1, robot.pin_model.njoints)}
    assert {"JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"} <= kinds
    assert dynamics._chain(robot.pin_model) is not None
    rng = np.random.default_rng(16)
    n = 25_000  # two threads' worth
    q, v, a = (rng.uniform(-1.5, 1.5, (n, robot.dof)) for _ in range(3))
    fast = dynamics.expected_wrenches(robot, q, v, a, threads=2)
    batch = dynamics.expected_wrenches(robot, q, v, a, compiled=False)
    k = np.arange(0, n, 97)
    ref = dynamics.expected_wrenches_reference(robot, q[k], v[k], a[k])
    for got, want in ((fast.tau, batch.tau), (fast.base, batch.base)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(fast.tau[k], ref.tau, rtol=0, atol=1e-12 * np.abs(ref.tau).max())
    np.testing.assert_allclose(fast.base[k], ref.base, rtol=0, atol=1e-12 * np.abs(ref.base).max())


@pytest.mark.parametrize("n", [3000, 1_000_003])
def test_decimated_columns_equal_the_reduceat_reference(n):
    """The report's chunked, compiled min/max decimation (invalid samples as NaN) gives the
    points of decimate_minmax on the masked series, column by column."""
    from ftaudit import report

    rng = np.random.default_rng(21)
    y = rng.standard_normal((n, 3)).cumsum(axis=0)
    y[rng.integers(0, n, 50), rng.integers(0, 3, 50)] = np.nan
    valid = rng.random(n) > 0.001
    t = np.arange(n) * 1e-3
    tt, yy = report.decimate_columns(t, lambda a, b: y[a:b], valid, buckets=2000)
    masked = np.where(valid[:, None], y, np.nan)
    for c in range(3):
        t_ref, y_ref = report.decimate_minmax(t, masked[:, c], buckets=2000)
        assert np.array_equal(tt, t_ref)
        assert np.array_equal(yy[:, c], y_ref, equal_nan=True)
    assert np.isfinite(yy).mean() > 0.5  # most buckets hold no NaN
    # rows given as a list of column blocks: the same points
    t2, y2 = report.decimate_columns(t, lambda a, b: [y[a:b, :1], y[a:b, 1:]], valid, 2000)
    assert np.array_equal(t2, tt) and np.array_equal(y2, yy, equal_nan=True)


def test_filter_bands_is_the_numpy_expressions():
    rng = np.random.default_rng(22)
    n, m = 5000, 7
    e, b, nu = (rng.standard_normal((n, m)) for _ in range(3))
    var_b, S = rng.standard_normal((n, m)), rng.random((n, m)) + 0.1
    valid = rng.random(n) > 0.1
    e_out, lo, hi, nis = np.empty((n, m)), np.empty((n, m)), np.empty((n, m)), np.empty(n)
    kernels.filter_bands(e, b, var_b, nu, S, valid, e_out, lo, hi, nis)
    two_sd = 2 * np.sqrt(np.maximum(var_b, 0))
    assert np.array_equal(e_out, np.where(valid[:, None], e, np.nan), equal_nan=True)
    assert np.array_equal(lo, b - two_sd) and np.array_equal(hi, b + two_sd)
    assert np.array_equal(nis, np.sum(nu**2 / S, axis=1))
