"""The front end in time blocks against the whole-log analysis, on logs cut at awkward places:
the grid, the velocities' lag, the F/T clock offset, the expected wrenches and the residuals
must be the whole log's, row for row."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import shutil
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from ftaudit import (
    align,
    kalman,
    kernels,
    momentum,
    numerics,
    plausibility,
    report,
    residuals,
    summary,
    velocity_lag,
    whitening,
)
from ftaudit import simulate as sim
from ftaudit.analysis import Analysis
from ftaudit.config import CellConfig
from ftaudit.detect import analysis as detect_analysis
from ftaudit.detect import filter_noise, glr
from ftaudit.detect.confirm import frozen_segment_stands
from ftaudit.detect.filter_noise import NoiseAccumulator, estimate_noise, mad_sigma
from ftaudit.detect.timing import finalise_extents
from ftaudit.errors import AnalysisError, ConfigError, InputError
from ftaudit.ingest import load_log, write_log
from ftaudit.outputs import write_residuals
from ftaudit.pipeline import analyze, analyze_in_blocks
from ftaudit.records import LogFormat
from ftaudit.streamed import FrontBlock, FrontEnd, front_end, selection, survey
from ftaudit.streamed import detection as streamed_detection
from ftaudit.streamed import fits as streamed_fits
from ftaudit.streamed import poses as streamed_poses
from ftaudit.streamed import sanity as streamed_sanity
from ftaudit.streamed.front import DETECTION_KEYS, spill_blocks, spilled_block
from ftaudit.streamed.spill import Spill, SpilledRows
from tests.engine import motion, record

from .conftest import noisy_config


@pytest.fixture(scope="module")
def engine_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An engine log whose velocities lag the efforts by half a step, with its F/T stamped
    7 ms ahead (both fitted and applied)."""
    sc = record.Scenario(duration_s=8.0, seed=8, motion=motion.Kind.MOVES, clock_offset_s=0.007)
    path = tmp_path_factory.mktemp("engine") / "moves.mcap"
    record.write(sc, path)
    return path


def _joined(blocks: list[FrontBlock], name: str, kind: str = "layouts") -> dict[str, np.ndarray]:
    lays = [getattr(b, kind)[name] for b in blocks]
    return {
        "meas": np.concatenate([lay.meas for lay in lays]),
        "res": np.concatenate([lay.res for lay in lays]),
        "valid": np.concatenate([lay.valid for lay in lays]),
    }


def _compare(path: Path, cfg: CellConfig, block_s: float, margin_s: float) -> list[FrontBlock]:
    """The front end's blocks against the whole-log analysis: every row, valid or not."""
    whole = analyze(path, cfg, keep_motion=True)
    fe = front_end(path, cfg, block_s=block_s, margin_s=margin_s)
    blocks = list(fe.blocks())
    assert len(blocks) >= 4
    rows = [(b.rows.lo, b.rows.hi) for b in blocks]
    assert rows[0][0] == 0 and all(a[1] == b[0] for a, b in itertools.pairwise(rows))
    grid = whole.grid
    assert rows[-1][1] == grid.t_ns.size
    np.testing.assert_array_equal(np.concatenate([b.rows.t_ns for b in blocks]), grid.t_ns)
    np.testing.assert_array_equal(np.concatenate([b.rows.valid for b in blocks]), grid.valid)
    assert grid.v is not None and grid.a is not None
    for got, want in (("q", grid.q), ("v", grid.v), ("a", grid.a)):
        joined = np.concatenate([getattr(b.rows, got) for b in blocks])
        np.testing.assert_array_equal(joined, want)
    assert fe.joints.stream.timing == grid.timing
    assert fe.lag == grid.velocity_lag
    if whole.base_grid is not None:
        assert fe.ft is not None and fe.ft.timing == whole.base_grid.timing
        assert fe.offset == whole.base_grid.offset
    tested = residuals.at_acceleration_bandwidth(
        whole.residuals, grid, cfg.alignment.accel_polyorder
    ).layouts()
    for name, lay in whole.residuals.layouts().items():
        got = _joined(blocks, name)
        np.testing.assert_array_equal(got["valid"], lay.valid)
        np.testing.assert_array_equal(got["meas"], lay.meas)
        np.testing.assert_array_equal(got["res"], lay.res)
        got = _joined(blocks, name, "tested")
        np.testing.assert_array_equal(got["valid"], tested[name].valid)
        np.testing.assert_array_equal(got["res"], tested[name].res)
    front_ids = {"align.", "model.", "sensors."}
    want = [f for f in whole.findings if any(f.id.startswith(p) for p in front_ids)]
    assert [f for f in fe.findings if f.id != "sensors.no_joint_torques"] == [
        f for f in want if f.id != "sensors.no_joint_torques"
    ]
    return blocks


def test_model_fit_statistics_over_blocks(engine_log: Path) -> None:
    """The model-fit statistics accumulated block by block in two passes, outside the whole-log
    analysis's events and over every valid sample: its statistics, bit for bit."""
    cfg = CellConfig()
    whole = analyze(engine_log, cfg)
    fe = front_end(engine_log, cfg, block_s=0.83, margin_s=0.4)
    names = list(whole.residuals.layouts())
    acc = {
        (name, outside): residuals.FitAccumulator(whole.fits[name].contact_free.channels,
                                                  whole.fits[name].contact_free.units)
        for name in names for outside in (True, False)
    }  # fmt: skip
    for second in (False, True):
        for block in fe.blocks():
            mask = whole.events.mask[block.rows.lo : block.rows.hi]
            for (name, outside), a in acc.items():
                a.add(block.layouts[name], mask if outside else None)
        if not second:
            for a in acc.values():
                a.centre()
    for name in names:
        fit = whole.fits[name]
        for outside, want in ((True, fit.contact_free), (False, fit.all_samples)):
            got = acc[name, outside].result()
            assert got.samples == want.samples
            for field in ("rms", "mean", "max_abs", "meas_std", "explained", "pred_std", "gain"):
                np.testing.assert_array_equal(getattr(got, field), getattr(want, field), field)


def test_an_engine_log_with_lag_and_offset(engine_log: Path) -> None:
    """Blocks of 0.737 s (not a whole number of samples, nor of the motion's segments), with
    both fits applied: the lag's shift and the offset's windows cross the blocks' edges."""
    fe = front_end(engine_log, CellConfig(), block_s=0.737, margin_s=0.4)
    assert fe.lag is not None and fe.lag.applied_s != 0.0  # the half step, fitted and applied
    assert fe.offset is not None and fe.offset.applied_s == pytest.approx(0.007, abs=1e-3)
    _compare(engine_log, CellConfig(), 0.737, 0.4)


def test_fits_on_rows_further_apart_than_a_window(
    engine_log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With the fits' rows as sparse as in a long log (fewer rows allowed: every 16th sample
    for the lag, every 200th for the offset, further apart than the offset's window of lags),
    the gathered rows and windows are still the whole log's."""
    monkeypatch.setattr(align, "LOAD_OFFSET_SAMPLES", 40)
    monkeypatch.setattr(velocity_lag, "MAX_SAMPLES", 500)
    _compare(engine_log, CellConfig(), 0.61, 0.4)


def test_a_noisy_log_in_uneven_blocks(tmp_path: Path) -> None:
    """ftaudit's own noisy log (header stamps behind the recorder's time, a 2 ms F/T offset),
    as a ROS 1 bag, in blocks of 1.3 s; and the fixed lag and offset of a cell file."""
    cfg_sim = noisy_config(seed=11, duration_s=9.0)
    path = tmp_path / "noisy.bag"
    sim.write_simulation(sim.simulate(cfg_sim), path, LogFormat.ROS1_BAG, cfg_sim)
    _compare(path, CellConfig(), 1.3, 0.5)
    cfg = CellConfig()
    fixed = replace(cfg, alignment=replace(cfg.alignment, clock_offset_s=0.002, velocity_lag_s=0.0))
    _compare(path, fixed, 2.1, 0.5)


@pytest.mark.parametrize("chunk", [survey.CHUNK, 777])
def test_gaps_nan_and_duplicates_in_a_split_bag(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, chunk: int
) -> None:
    """The noisy log with a 0.1 s joint gap inside a block, a 1.5 s joint gap (longer than the
    margin) across a block's edge, an F/T gap, NaN rows and duplicate stamps, written as a
    rosbag2 folder split into 2-s storage files, in blocks of 0.9 s; the survey walking the
    stamps a whole log's chunk at a time and in chunks of 777 samples."""
    monkeypatch.setattr(survey, "CHUNK", chunk)
    cfg_sim = noisy_config(seed=4, duration_s=10.0)
    first = tmp_path / "first.mcap"
    sim.write_simulation(sim.simulate(cfg_sim), first, LogFormat.ROS2_MCAP, cfg_sim)
    log = load_log(first)
    (js,) = log.joints.values()
    (ws,) = log.wrenches.values()
    t = (js.log_ns - js.log_ns[0]) * 1e-9
    keep = ~(((t > 2.0) & (t < 2.1)) | ((t > 5.0) & (t < 6.5)))
    keep[[3000, 7000]] = False
    rows = np.flatnonzero(keep)
    rows = np.sort(np.concatenate([rows, rows[[100, 4000]]]))  # two duplicates
    js = replace(js, **{f: getattr(js, f)[rows] for f in _JOINT_FIELDS})
    js.position[[1500, 8000], 2] = np.nan
    tw = (ws.log_ns - ws.log_ns[0]) * 1e-9
    wrows = np.flatnonzero(~((tw > 7.3) & (tw < 7.42)))
    wrows = np.sort(np.concatenate([wrows, wrows[[2000, 5000]]]))  # two duplicates
    ws = replace(ws, **{f: getattr(ws, f)[wrows] for f in _WRENCH_FIELDS})
    ws.wrench[[900, 4100], 1] = np.nan
    path = tmp_path / "gappy"
    write_log(
        path, LogFormat.ROS2_MCAP, joints=[js], wrenches=[ws], split_ns=2 * 10**9,
        robot_description=next(iter(log.robot_descriptions.values())),
    )  # fmt: skip
    blocks = _compare(path, CellConfig(), 0.9, 0.45)
    assert not np.concatenate([b.rows.valid for b in blocks]).all()
    if chunk == survey.CHUNK:
        # the whole analysis, its noise study over the whole log at rest ([noise] static):
        # the F/T stream's own samples read again across its gap, NaN rows and duplicates
        cfg = CellConfig()
        cfg = replace(cfg, noise=replace(cfg.noise, static=True))
        want = analyze(path, cfg)
        assert want.noise["base"].samples == "own" and want.noise["base"].taus.size
        with Spill(tmp_path) as spill:
            got = analyze_in_blocks(path, cfg, spill, block_s=0.9, margin_s=0.45)
            _same_analysis(got, want, tmp_path)


_JOINT_FIELDS = ("log_ns", "header_ns", "position", "velocity", "effort")
_WRENCH_FIELDS = ("log_ns", "header_ns", "wrench")


def test_a_margin_too_short_and_the_unsupported_cases(engine_log: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="margins of at least"):
        front_end(engine_log, CellConfig(), block_s=1.0, margin_s=0.01)
    cfg_sim = replace(noisy_config(seed=2, duration_s=4.0), joints_present=False)
    path = tmp_path / "base.mcap"
    sim.write_simulation(sim.simulate(cfg_sim), path, LogFormat.ROS2_MCAP, cfg_sim)
    with pytest.raises(InputError, match="velocity_lag_s"):
        front_end(path, CellConfig(), block_s=1.0, margin_s=0.5)


@pytest.mark.parametrize("cap", [selection.CAP, 50])
@pytest.mark.parametrize("n", [1, 2, 7, 1000, 100_001])
def test_exact_median_and_mad_in_passes(monkeypatch: pytest.MonkeyPatch, cap: int, n: int) -> None:
    """The median and the robust scale of values given in blocks of uneven sizes are numpy's
    and ``mad_sigma``'s exactly: values of both signs and zero, many repeats, a tight cluster
    (several narrowing passes when few values may be collected), an infinity."""
    monkeypatch.setattr(selection, "CAP", cap)
    rng = np.random.default_rng(n)
    x = np.concatenate([rng.normal(3.0, 1e-9, n // 2), rng.integers(-3, 4, n - n // 2) * 0.5])
    rng.shuffle(x)
    if n > 2:
        x[0] = np.inf
    cuts = np.unique(np.concatenate([[0, n], rng.integers(0, n + 1, 9)]))

    def passes() -> Iterator[np.ndarray]:
        for a, b in itertools.pairwise(cuts):
            yield x[a:b]

    assert selection.median(passes) == np.median(x)
    finite = x[np.isfinite(x)]
    assert selection.mad_sigma(passes) == mad_sigma(finite)
    assert selection.mad_sigma(passes) == mad_sigma(finite, reference=True)
    ranks = [0, n // 3, n - 1]
    got = selection.kth(passes, ranks)
    assert [got[r] for r in ranks] == [float(v) for v in np.sort(x)[ranks]]


@pytest.mark.parametrize("block_s", [0.37, 1.9])
def test_noise_estimate_over_blocks(engine_log: Path, block_s: float) -> None:
    """The filter's noise estimate (Allan increments of every block length, their robust
    spread) of the residual as measured given block by block, outside the whole-log
    analysis's events: the whole log's, bit for bit; and with the blocks of 0.37 s, the
    increments of the 0.5-s and longer blocks span several of them."""
    cfg = CellConfig()
    whole = analyze(engine_log, cfg)
    fe = front_end(engine_log, cfg, block_s=block_s, margin_s=0.4)
    dt = fe.joints.period_ns * 1e-9
    blocks = list(fe.blocks())
    for name in whole.residuals.layouts():
        lays = [b.layouts[name] for b in blocks]
        acc = NoiseAccumulator(len(lays[0].channels), fe.joints.rows, dt)
        for b, lay in zip(blocks, lays, strict=True):
            acc.add(lay.res, lay.valid & ~whole.events.mask[b.rows.lo : b.rows.hi])
        z = np.concatenate([lay.res for lay in lays])
        ok = np.concatenate([lay.valid for lay in lays]) & ~whole.events.mask
        sigma, bias_rw, measured = acc.result()
        want = estimate_noise(z, ok, dt)
        np.testing.assert_array_equal(sigma, want[0])
        np.testing.assert_array_equal(bias_rw, want[1])
        assert measured == (True, True)


def test_local_noise_scale_over_blocks(engine_log: Path) -> None:
    """The detector's local noise scale (second differences summed per 0.1 s, running median
    over 11 of those blocks, against their median) of the residual as measured given in
    blocks of 0.43 s (0.1-s blocks cut by them, second differences reaching back over
    them): the whole log's, bit for bit."""
    fe = front_end(engine_log, CellConfig(), block_s=0.43, margin_s=0.4)
    dt, lag = fe.joints.period_ns * 1e-9, fe.joints.accel_window
    blocks = list(fe.blocks())
    for name in blocks[0].tested:
        acc = None
        for b in blocks:
            lay = b.tested[name]
            if acc is None:
                acc = whitening.LocalScaleAccumulator(len(lay.channels), fe.joints.rows, lag, dt)
            acc.add(lay.raw, lay.valid)
        assert acc is not None
        z = np.concatenate([b.tested[name].raw for b in blocks])
        ok = np.concatenate([b.tested[name].valid for b in blocks])
        n, rho = acc.result()
        want_n, want = whitening.local_scale(z, ok, lag, dt)
        assert n == want_n
        assert not np.all(want == 1.0)
        np.testing.assert_array_equal(rho, want)


@pytest.mark.parametrize("chunk", [filter_noise.CHUNK, 333])
def test_filter_parameters_over_blocks(
    engine_log: Path, monkeypatch: pytest.MonkeyPatch, chunk: int
) -> None:
    """The filter's parameters (the first bias from the tested residual's first valid second,
    the external effect's first variance from its strided valid rows) from the rows gathered
    block by block: the whole log's; the validity walked a whole log's chunk and 333 rows at a
    time; the rows strided by 7 (a rough scale from 20 000 rows would take every row here)."""
    monkeypatch.setattr(filter_noise, "CHUNK", chunk)
    monkeypatch.setattr(filter_noise, "SPREAD_ROWS", 1000)
    cfg = CellConfig()
    whole = analyze(engine_log, cfg)
    fe = front_end(engine_log, cfg, block_s=0.53, margin_s=0.4)
    dt = fe.joints.period_ns * 1e-9
    blocks = list(fe.blocks())
    for name in whole.residuals.layouts():
        z = np.concatenate([b.tested[name].res for b in blocks])
        valid = np.concatenate([b.tested[name].valid for b in blocks]) & ~whole.events.mask
        gather = filter_noise.ParamsGather(valid, dt)
        for b in blocks:
            gather.add(b.tested[name].res, b.rows.lo)
        noise = whole.events.filters[name].noise
        got = gather.params(z.shape[1], dt, noise, cfg.filter)
        want = filter_noise.filter_params(z, valid, dt, noise, cfg.filter)
        for field in ("R", "q_b", "q_d", "q_e", "p0_b", "p0_d", "p0_e", "b0"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), field)


def test_filter_sums_divided_by_the_local_scale_over_blocks(engine_log: Path) -> None:
    """The reported filter run with the whole-log analysis's parameters and events, block by
    block (``kalman.FilterStream``): its outputs, and its normalised quiet innovations'
    cumulative sums divided by the local noise scale stretch after stretch
    (``kernels.rescale_cumulative_from``), are the whole run's."""
    cfg = CellConfig()
    whole = analyze(engine_log, cfg)
    fe = front_end(engine_log, cfg, block_s=0.71, margin_s=0.4)
    dt, M = fe.joints.period_ns * 1e-9, fe.joints.rows
    blocks = list(fe.blocks())
    mask = whole.events.mask
    for name, flt in whole.events.filters.items():
        lays = [b.tested[name] for b in blocks]
        z = np.concatenate([lay.res for lay in lays])
        valid = np.concatenate([lay.valid for lay in lays])
        track = kalman.track_filter(z, mask, valid, dt, flt.params, cumulative=True)
        n, rho = whitening.local_scale(z, valid, fe.joints.accel_window, dt)
        want = whitening.rescaled(track.cum, n, rho)
        stream = kalman.FilterStream(dt, flt.params, M, ("b", "e"), cumulative=True)
        got, bias = [np.zeros((1, z.shape[1]))], []
        for b, lay in zip(blocks, lays, strict=True):
            step = stream.run(lay.res, mask[b.rows.lo : b.rows.hi], lay.valid)
            assert step.cum is not None
            out = np.empty_like(step.cum)
            kernels.rescale_cumulative_from(step.cum, n, rho, out, b.rows.lo, got[-1][-1])
            got.append(out[1:])
            bias.append(step.outputs["b"])
        np.testing.assert_array_equal(np.concatenate(got), want)
        np.testing.assert_array_equal(np.concatenate(bias), track.rows(0, M).b)


def test_window_covariance_over_blocks(engine_log: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The window sums' lag covariance from the blocks the estimate takes (blocks of 1000
    samples here, so that the log has several and the front end's blocks of 0.77 s cut them),
    gathered from the rescaled sums stretch by stretch: the whole log's, and a quiet mask
    that leaves some blocks out as too short."""
    monkeypatch.setattr(whitening, "COV_BLOCK", 1000)
    monkeypatch.setattr(whitening, "COV_SAMPLES", 6000)
    cfg = CellConfig()
    whole = analyze(engine_log, cfg)
    fe = front_end(engine_log, cfg, block_s=0.77, margin_s=0.4)
    dt, M, lag = fe.joints.period_ns * 1e-9, fe.joints.rows, fe.joints.accel_window
    blocks = list(fe.blocks())
    names = list(whole.events.filters)
    quiet = ~whole.events.mask
    quiet[3000:3700] = False  # the block from 3000 has too few quiet samples
    cums = []
    for name in names:
        z = np.concatenate([b.tested[name].res for b in blocks])
        valid = np.concatenate([b.tested[name].valid for b in blocks])
        params = whole.events.filters[name].params
        track = kalman.track_filter(z, whole.events.mask, valid, dt, params, cumulative=True)
        cums.append(track.cum)
        quiet &= valid
    want = whitening.autocovariance(cums, quiet, lag)
    gather = whitening.CovarianceGather(M, [c.shape[1] for c in cums])
    for b in blocks:
        lo, hi = b.rows.lo, b.rows.hi
        gather.add(lo, [c[lo : hi + 1] for c in cums], quiet[lo:hi])
    got = gather.autocovariance(lag)
    assert got[1:] == want[1:] and want[1] > 1 and want[2] >= 1
    np.testing.assert_array_equal(got[0], want[0])


def test_pose_inertia_over_blocks(engine_log: Path) -> None:
    """The inertial directions at the poses the whitening along the pose takes (one per
    0.2 s), from the poses gathered block by block: the whole log's."""
    fe = front_end(engine_log, CellConfig(), block_s=0.57, margin_s=0.4)
    dt, M = fe.joints.period_ns * 1e-9, fe.joints.rows
    blocks = list(fe.blocks())
    q = np.concatenate([b.rows.q for b in blocks])
    rows = whitening.pose_rows(M, dt)
    gathered = []
    for b in blocks:
        i0, i1 = np.searchsorted(rows, [b.rows.lo, b.rows.hi])
        gathered.append(b.rows.q[rows[i0:i1] - b.rows.lo])
    inertial = functools.partial(
        detect_analysis.layout_inertial, fe.robot, ["joints", "base"], False
    )
    acf = numerics.savgol_coeffs(fe.joints.accel_window, 3, 1, dt)
    want = whitening.pose_inertia(inertial, q, dt, acf)
    n = max(1, round(whitening.POSE_BLOCK_S / dt))
    got = whitening.pose_inertia_of(inertial, np.concatenate(gathered), n, acf)
    assert got.n == want.n and got.A.shape[0] == rows.size > 30
    np.testing.assert_array_equal(got.A, want.A)
    np.testing.assert_array_equal(got.acf, want.acf)


def test_blocks_spilled_and_read_back(engine_log: Path, tmp_path: Path) -> None:
    """The front end's blocks written to a scratch folder and read back are the blocks, array
    for array; a later block of another shape is refused; the folder is removed on closing."""
    fe = front_end(engine_log, CellConfig(), block_s=0.93, margin_s=0.4)
    blocks = list(fe.blocks())
    with Spill(tmp_path) as spill:
        index = spill_blocks(iter(blocks), spill)
        assert [i[0] for i in index] == [b.number for b in blocks]
        folder = spill.folder
        assert folder.is_dir() and spill.bytes > 0
        for (number, lo, hi), want in zip(index, blocks, strict=True):
            got = spilled_block(spill, number, lo, hi, fe.joints, blocks[0].layouts)
            for field in ("t_ns", "q", "v", "a", "tau", "valid"):
                np.testing.assert_array_equal(getattr(got.rows, field), getattr(want.rows, field))
            np.testing.assert_array_equal(got.expected.base, want.expected.base)
            np.testing.assert_array_equal(got.wrench, want.wrench)
            for kind in ("layouts", "tested"):
                for name, lay in getattr(want, kind).items():
                    other = getattr(got, kind)[name]
                    for f in ("meas", "res", "raw", "valid"):
                        np.testing.assert_array_equal(getattr(other, f), getattr(lay, f))
        # rows across blocks, clipped at the end
        np.testing.assert_array_equal(
            spill.rows("q", 500, 10**9), np.concatenate([b.rows.q for b in blocks])[500:]
        )
        with pytest.raises(AnalysisError, match="cannot follow"):
            spill.append("q", np.zeros((3, 2)))
    assert not folder.exists()


def test_a_dropped_column_is_written_over(tmp_path: Path) -> None:
    """A new column takes the largest dropped column's file and reads back only its own rows,
    shorter or longer than the file's old ones, of another dtype; two threads append at once."""
    rng = np.random.default_rng(3)
    with Spill(tmp_path) as spill:
        big, small = rng.normal(size=(1000, 7)), rng.normal(size=(300, 2))
        spill.append("big", big)
        spill.append("small", small)
        spill.drop(["big", "small"])
        assert "big" not in spill.columns and len(list(spill.folder.iterdir())) == 2
        shorter = rng.integers(0, 9, size=(200, 3)).astype(np.int32)
        spill.append("new", shorter[:150])
        spill.append("new", shorter[150:])
        assert spill.columns["new"].path.stat().st_size == big.nbytes  # the big one's file
        np.testing.assert_array_equal(spill.rows("new", 0, 10**6), shorter)
        longer = rng.normal(size=(5000, 1))
        spill.append("other", longer)  # the small one's file, grown
        np.testing.assert_array_equal(spill.rows("other", 10, 4000), longer[10:4000])
        assert (
            len(list(spill.folder.iterdir())) == 2 and spill.bytes == shorter.nbytes + longer.nbytes
        )

        def fill(name: str) -> None:
            for k in range(50):
                spill.append(name, np.full((10, 2), k, dtype=float))

        with ThreadPoolExecutor(2) as pool:
            list(pool.map(fill, ["a", "b"]))
        for name in ("a", "b"):
            np.testing.assert_array_equal(spill.rows(name, 0, 500)[::10, 0], np.arange(50.0))


def _stage_of(whole: Analysis, cfg: CellConfig) -> detect_analysis._Stage:
    """What the whole-log analysis's detection passes share (its layouts, detectors,
    thresholds, local scales and pose inertia), made again from its residuals."""
    grid, p = whole.grid, cfg.alignment.accel_polyorder
    tested = residuals.at_acceleration_bandwidth(whole.residuals, grid, p)
    return detect_analysis._stage(
        tested, grid.period_ns * 1e-9, cfg.filter, cfg.detection, grid.accel_window, False,
        whole.robot, grid.q, align.acceleration_filter(grid, p),
    )  # fmt: skip


def _whole_pass(
    whole: Analysis, s: detect_analysis._Stage
) -> tuple[dict[str, glr.Cumulative], dict[str, kalman.FilterTrack], list[tuple[int, int, list]]]:
    """The last pass of the whole-log analysis made again: each detector's rescaled sums, each
    layout's filter track (run with the reported mask and parameters), and the events' groups
    (detections, partitions, frozen segments' test)."""
    ev, M = whole.events, whole.grid.t_ns.size
    dt = whole.grid.period_ns * 1e-9
    cvs = detect_analysis._valid_counts(s, M)
    C: dict[str, glr.Cumulative] = {}
    tracks = {}
    for i, (name, lay) in enumerate(s.layouts.items()):
        track = kalman.track_filter(lay.res, ev.mask, lay.valid, dt, ev.filters[name].params,
                                    cumulative=True)  # fmt: skip
        assert track.cum is not None
        C[name] = glr.Cumulative((whitening.rescaled(track.cum, *s.scales[name]),), cvs[i])
        tracks[name] = track
    C["fused"] = glr.Cumulative((C["joints"].parts[0], C["base"].parts[0]), cvs[-1])
    quiet = {name: kalman.OutputWindow(t, ("nu_q", "S_q")) for name, t in tracks.items()}
    params = {name: f.params for name, f in ev.filters.items()}
    found, _ = glr.detect(C, s.th, ev.window_cov)
    keep = functools.partial(frozen_segment_stands, ev.mask, quiet, params, s.th)
    return C, tracks, glr.group_events(found, C, s.th, s.margin, keep)


@pytest.fixture(scope="module")
def contact_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ftaudit's noisy log with its default contacts: a bump on the EE, a slow clamp."""
    cfg_sim = noisy_config(seed=5, duration_s=10.0)
    path = tmp_path_factory.mktemp("contacts") / "contacts.mcap"
    sim.write_simulation(sim.simulate(cfg_sim), path, LogFormat.ROS2_MCAP, cfg_sim)
    return path


@pytest.mark.parametrize("part", [997, 2500])
def test_detection_in_parts(contact_log: Path, part: int) -> None:
    """The alarms' kernel given the rescaled sums a part at a time (the longest window's rows
    before each part, rows after it until the runs open at its end close; the covariance the
    whole-log analysis tested with): its detections and statistics are the whole log's."""
    cfg = CellConfig()
    whole = analyze(contact_log, cfg, keep_motion=True)
    ev = whole.events
    s = _stage_of(whole, cfg)
    C, _, _ = _whole_pass(whole, s)
    want, want_stat = glr.detect(C, s.th, ev.window_cov)
    assert len(want) >= 2 and any(d.end - d.start > 997 for d in want)  # runs cross the parts
    got, stat = glr.detect_in_parts(C, s.th, ev.window_cov, part)
    assert got == want
    for name, x in want_stat.items():
        np.testing.assert_array_equal(stat[name], x)


def test_whiteners_along_the_pose_in_ranges(contact_log: Path) -> None:
    """The whitening along the pose made for ranges of its pose blocks (as a log in blocks
    needs them) is the whole log's, block for block."""
    cfg = CellConfig()
    whole = analyze(contact_log, cfg, keep_motion=True)
    ev = whole.events
    s = _stage_of(whole, cfg)
    assert s.pose is not None
    S = np.concatenate([ev.filters[name].params.R for name in s.layouts])
    scales = [s.scales[name] for name in s.layouts]
    quiet = s.quiet_all & ~ev.mask
    dets = detect_analysis.detector_channels(s.dof)
    base = replace(ev.window_cov, local=None, local_block=0)
    want = whitening.along_the_pose(base, s.pose, S, scales, quiet, dets)
    assert want.local is not None
    pw = whitening.pose_whitening(base, s.pose, S, scales, quiet, dets)
    assert pw is not None and pw.changes(chunk=7)
    cuts = [0, 1, 8, 20, pw.blocks]
    for d, table in want.local.items():
        got = np.concatenate([pw.whiteners(a, b)[d] for a, b in itertools.pairwise(cuts)])
        np.testing.assert_array_equal(got, table)


def test_events_grouped_from_spilled_sums_and_filter(contact_log: Path, tmp_path: Path) -> None:
    """A pass's grouping (partitions of the sums about each region, the frozen segments'
    test on the filter's quiet innovations) with the rescaled sums spilled and read by rows,
    and the filter's outputs made again from the checkpoints a FilterStream kept and the
    residual read back by rows (kalman.RowTrack): the whole log's events."""
    cfg = CellConfig()
    whole = analyze(contact_log, cfg, keep_motion=True)
    ev = whole.events
    dt, M = whole.grid.period_ns * 1e-9, whole.grid.t_ns.size
    s = _stage_of(whole, cfg)
    C, tracks, want_groups = _whole_pass(whole, s)
    mask, params = ev.mask, {name: f.params for name, f in ev.filters.items()}
    cuts = [0, 777, 2500, 2501, 6000, M]
    lazy, rowq = {}, {}
    with Spill(tmp_path) as spill:
        for name, lay in s.layouts.items():
            stream = kalman.FilterStream(dt, params[name], M, (), cumulative=True, checkpoints=True)
            n_s, rho = s.scales[name]
            before = np.zeros(lay.res.shape[1])
            spill.append(f"sums.{name}", before[None])
            for a, b in itertools.pairwise(cuts):
                spill.append(f"z.{name}", lay.res[a:b])
                spill.append(f"valid.{name}", lay.valid[a:b])
                step = stream.run(lay.res[a:b], mask[a:b], lay.valid[a:b])
                assert step.cum is not None
                out = np.empty_like(step.cum)
                kernels.rescale_cumulative_from(step.cum, n_s, rho, out, a, before)
                before = out[-1].copy()
                spill.append(f"sums.{name}", out[1:])
            assert stream.checkpoints is not None
            np.testing.assert_array_equal(stream.checkpoints, tracks[name].checkpoints)
            lazy[name] = glr.Cumulative((SpilledRows(spill, f"sums.{name}"),), C[name].cv)
            rt = kalman.RowTrack(
                functools.partial(spill.rows, f"z.{name}"),
                functools.partial(spill.rows, f"valid.{name}"),
                mask, dt, params[name], stream.checkpoints,
            )  # fmt: skip
            for a, b in ((0, 5), (4000, 9000), (M - 3, M)):
                want = tracks[name].outputs(("nu_q", "S_q", "b"), a, b)
                got = rt.outputs(("nu_q", "S_q", "b"), a, b)
                for key in want:
                    np.testing.assert_array_equal(got[key], want[key])
            rowq[name] = kalman.OutputWindow(rt, ("nu_q", "S_q"))  # type: ignore[arg-type]
        lazy["fused"] = glr.Cumulative(
            (lazy["joints"].parts[0], lazy["base"].parts[0]), C["fused"].cv
        )
        found, _ = glr.detect(C, s.th, ev.window_cov)
        keep = functools.partial(frozen_segment_stands, mask, rowq, params, s.th)
        got_groups = glr.group_events(found, lazy, s.th, s.margin, keep)  # type: ignore[arg-type]
    assert want_groups and got_groups == want_groups


def test_events_timed_on_spilled_rows(contact_log: Path, tmp_path: Path) -> None:
    """The events' timing on the momentum residual (made from q, v and the readings about each
    event) and the acceleration residuals, all read back by rows from a spill: the whole
    log's extents, as a pass's held contacts and as reported."""
    cfg = CellConfig()
    whole = analyze(contact_log, cfg, keep_motion=True)
    grid, ev = whole.grid, whole.events
    dt = grid.period_ns * 1e-9
    s = _stage_of(whole, cfg)
    assert grid.v is not None
    res = whole.residuals
    _, _, groups = _whole_pass(whole, s)
    with Spill(tmp_path) as spill:
        arrays = {"q": grid.q, "v": grid.v}
        arrays |= {f"meas.{n}": lay.meas for n, lay in res.layouts().items()}
        arrays |= {f"raw.{n}": detect_analysis.as_measured(lay).res for n, lay in s.layouts.items()}
        for a, b in itertools.pairwise([0, 1234, 5000, grid.t_ns.size]):
            for key, x in arrays.items():
                spill.append(key, x[a:b])
        lazy_res = replace(
            res,
            **{
                n: replace(lay, meas=SpilledRows(spill, f"meas.{n}"))
                for n, lay in res.layouts().items()
            },
        )
        q, v = SpilledRows(spill, "q"), SpilledRows(spill, "v")
        for change_points in (False, True):
            want = finalise_extents(
                groups, momentum.window_residuals(whole.robot, grid.q, grid.v, res, dt),
                [detect_analysis.as_measured(lay).res for lay in s.layouts.values()], s.th,
                ev.mask, s.margin, dt, change_points,
            )  # fmt: skip
            got = finalise_extents(
                groups, momentum.window_residuals(whole.robot, q, v, lazy_res, dt),  # type: ignore[arg-type]
                [SpilledRows(spill, f"raw.{n}") for n in s.layouts], s.th, ev.mask,  # type: ignore[misc]
                s.margin, dt, change_points,
            )  # fmt: skip
            assert want and got == want


def _detection_in_blocks(
    fe: FrontEnd, whole: Analysis, cfg: CellConfig, spill: Spill, part: int
) -> tuple[streamed_detection.Blocks, streamed_detection.PassResult]:
    """The front end's blocks spilled, and the detection stage on them (alarms in parts of
    ``part`` samples)."""
    sv = fe.joints
    dt = sv.period_ns * 1e-9
    p = cfg.alignment.accel_polyorder
    accel = numerics.savgol_coeffs(sv.accel_window, p, 1 if sv.has_v else 2, dt)
    index = spill_blocks(fe.blocks(), spill, DETECTION_KEYS)
    rows = [(lo, hi) for _, lo, hi in index]
    blocks = streamed_detection.Blocks(
        spill, rows, whole.residuals.layouts(), sv.rows, sv.t0_ns, sv.period_ns
    )
    integrated = streamed_detection.momentum_rows(blocks, fe.robot, dt, sv.has_v)
    got = streamed_detection.detection_passes(
        blocks, fe.robot, dt, cfg.filter, cfg.detection, sv.accel_window, accel, integrated,
        part=part,
    )  # fmt: skip
    return blocks, got


@pytest.mark.parametrize("count_step", [streamed_detection.COUNT_STEP, 777])
def test_detection_passes_in_blocks(
    contact_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, count_step: int
) -> None:
    """The detection passes on the front end's blocks spilled to disk (every pass's noise,
    parameters, filter, covariance, whitening along the pose, alarms in parts, grouping and
    held contacts made block by block or from rows read back): the whole-log analysis's
    event mask, number of passes, last noise and parameters, covariance and local scales, the
    reported filter's consistency, the events (extents, forces, link hints, significance), the
    persistent load, the model fits, plausibility slopes and sensor sanity; the valid counts
    kept every 777 rows as well as every 65 536."""
    monkeypatch.setattr(streamed_detection, "COUNT_STEP", count_step)
    cfg = CellConfig()
    whole = analyze(contact_log, cfg)
    ev = whole.events
    fe = front_end(contact_log, cfg, block_s=0.79, margin_s=0.4)
    dt = fe.joints.period_ns * 1e-9
    with Spill(tmp_path) as spill:
        blocks, got = _detection_in_blocks(fe, whole, cfg, spill, 1500)
        sigma = {name: got.noise[name].sigma for name in got.noise}
        fits = streamed_fits.model_fits(blocks, got.mask, sigma)
        slopes = streamed_fits.plausibility_slopes(blocks, got.mask, sigma)
        health = {}
        for name in blocks.layouts:
            ranges = cfg.joints.range if name == "joints" else cfg.base.range
            health[name] = streamed_sanity.layout_health(
                blocks, name, got.mask, dt, ranges, cfg.noise.static_velocity
            )
    assert health == whole.health
    for name, want in whole.fits.items():
        for part in ("contact_free", "all_samples"):
            a, w = getattr(fits[name], part), getattr(want, part)
            assert a.samples == w.samples
            for field in ("rms", "mean", "max_abs", "meas_std", "explained", "pred_std", "gain"):
                np.testing.assert_array_equal(getattr(a, field), getattr(w, field), field)
        np.testing.assert_array_equal(fits[name].noise_sigma, want.noise_sigma)
        want_slopes = plausibility.channel_slopes(
            name, whole.residuals.layouts()[name], ~ev.mask, ev.filters[name].noise.sigma
        )
        assert slopes[name] == want_slopes

    assert got.passes == ev.passes and got.passes >= 2
    np.testing.assert_array_equal(got.mask, ev.mask)
    for name, f in ev.filters.items():
        np.testing.assert_array_equal(got.noise[name].sigma, f.noise.sigma)
        np.testing.assert_array_equal(got.noise[name].bias_rw, f.noise.bias_rw)
        for field in ("R", "q_b", "q_d", "q_e", "p0_b", "p0_d", "p0_e", "b0"):
            np.testing.assert_array_equal(getattr(got.params[name], field),
                                          getattr(f.params, field))  # fmt: skip
    assert ev.window_cov is not None and ev.scale is not None
    np.testing.assert_array_equal(got.cov.gamma, ev.window_cov.gamma)
    for d, w in ev.window_cov.whiten.items():
        np.testing.assert_array_equal(got.cov.whiten[d], w)
    for name, (n, rho) in ev.scale.items():
        assert got.scales[name][0] == n
        np.testing.assert_array_equal(got.scales[name][1], rho)
    assert got.consistency == ev.consistency
    assert [(x.start, x.end) for x, _ in got.extents] == [(e.start, e.end) for e in ev.events]
    assert got.events == ev.events and len(ev.events) >= 2
    assert got.static_load is not None and ev.static_load is not None
    for field in ("wrench", "cov", "chi2", "threshold", "significant", "samples", "variation"):
        np.testing.assert_array_equal(getattr(got.static_load, field),
                                      getattr(ev.static_load, field), field)  # fmt: skip


def test_a_joints_only_log_in_blocks(tmp_path: Path) -> None:
    """A log without a base sensor: the front end and the detection stage in blocks, one
    layout and no fused detector, are the whole log's."""
    cfg_sim = replace(noisy_config(seed=6, duration_s=9.0), base_present=False)
    path = tmp_path / "joints.mcap"
    sim.write_simulation(sim.simulate(cfg_sim), path, LogFormat.ROS2_MCAP, cfg_sim)
    cfg = CellConfig()
    _compare(path, cfg, 1.1, 0.4)
    whole = analyze(path, cfg)
    fe = front_end(path, cfg, block_s=1.1, margin_s=0.4)
    with Spill(tmp_path) as spill:
        blocks, got = _detection_in_blocks(fe, whole, cfg, spill, 2000)
    ev = whole.events
    assert list(blocks.layouts) == ["joints"] and ev.events
    np.testing.assert_array_equal(got.mask, ev.mask)
    assert got.passes == ev.passes and got.events == ev.events
    assert got.consistency == ev.consistency


def test_pose_studies_in_blocks(contact_log: Path, tmp_path: Path) -> None:
    """The observability, its blind intervals and the minimum detectable forces from the poses
    gathered block by block and the detection stage in blocks (the whitening along the pose
    made for the sampled poses' blocks only): the whole log's."""
    cfg = CellConfig()
    whole = analyze(contact_log, cfg)
    fe = front_end(contact_log, cfg, block_s=0.83, margin_s=0.4)
    dt = fe.joints.period_ns * 1e-9
    d = cfg.detection
    with Spill(tmp_path) as spill:
        blocks, got = _detection_in_blocks(fe, whole, cfg, spill, 3000)
        assert got.pose_whitening is not None
        obs, blind, det, _ = streamed_poses.pose_studies(
            blocks, fe.robot, got, dt, d.window_s, d.detection_probability
        )
    want = whole.observability
    for field in ("idx", "points", "sigma_min", "blind_dir", "base_sigma_min"):
        np.testing.assert_array_equal(getattr(obs, field), getattr(want, field), field)
    assert obs.links == want.links and blind == whole.blind
    wd = whole.detectability
    np.testing.assert_array_equal(det.idx, wd.idx)
    assert set(det.mdf) == set(wd.mdf)
    for name, x in wd.mdf.items():
        np.testing.assert_array_equal(det.mdf[name], x)
    for name, axes in wd.ee_axes.items():
        for axis, x in axes.items():
            np.testing.assert_array_equal(det.ee_axes[name][axis], x)
    for link, per in wd.links.items():
        for name, x in per.items():
            np.testing.assert_array_equal(det.links[link][name], x)


def _same(a: object, b: object, where: str = "") -> None:
    """a and b equal all the way down (arrays element for element, NaN equal to NaN)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert isinstance(b, (tuple, list)) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, float) and isinstance(b, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert a == b, where


def _same_analysis(got: Analysis, want: Analysis, tmp_path: Path) -> None:
    """Every result of the analysis in blocks is the whole-log analysis's, and so are the
    outputs made from it: summary.json's content (but the stages' seconds), residuals.parquet's
    columns and every figure of the report."""
    names = "fits observability blind detectability noise sweep health verdicts findings inputs"
    names += " joint_topic base_topic base_frame"
    for name in names.split():
        _same(getattr(got, name), getattr(want, name), name)
    ev, w = got.events, want.events
    for name in ("events", "mask", "thresholds", "consistency", "passes", "static_load"):
        _same(getattr(ev, name), getattr(w, name), f"events.{name}")
    for name, f in w.filters.items():
        _same(ev.filters[name].noise, f.noise, f"filters.{name}.noise")
        _same(ev.filters[name].params, f.params, f"filters.{name}.params")
    assert list(ev.statistic) == list(w.statistic)
    for name, x in w.statistic.items():
        np.testing.assert_array_equal(ev.statistic[name][0 : x.size], x)
    one, two = summary.summary(got), summary.summary(want)
    assert one.pop("stage_seconds") and two.pop("stage_seconds")
    assert one == two
    for a, where in ((got, "blocks"), (want, "whole")):
        write_residuals(tmp_path / f"{where}.parquet", a.residuals, a.events,
                        summary.sample_columns(a))  # fmt: skip
    assert pq.read_table(tmp_path / "blocks.parquet").equals(
        pq.read_table(tmp_path / "whole.parquet")
    )
    drawn, wanted = report.figures(got), report.figures(want)
    assert list(drawn) == list(wanted) and len(drawn) >= 8
    for key, svg in wanted.items():
        assert drawn[key] == svg, key


@pytest.mark.parametrize("block_s", [0.83, 2.3])
def test_the_whole_analysis_in_blocks(engine_log: Path, tmp_path: Path, block_s: float) -> None:
    """``analyze_in_blocks`` on the engine log with its lag and offset, a static segment
    across a block edge (the noise study on the joint torques' and the F/T stream's own
    samples, read again from the log): every result the whole-log ``analyze``'s, from the
    events to the verdicts and findings."""
    cfg = CellConfig()
    cfg = replace(cfg, noise=replace(cfg.noise, min_static_s=0.1))
    want = analyze(engine_log, cfg)
    assert all(s.segment is not None and s.samples == "own" for s in want.noise.values())
    with Spill(tmp_path) as spill:
        got = analyze_in_blocks(engine_log, cfg, spill, block_s=block_s, margin_s=0.4)
        _same_analysis(got, want, tmp_path)


def test_the_whole_analysis_of_a_contact_log_in_blocks(contact_log: Path, tmp_path: Path) -> None:
    """``analyze_in_blocks`` on ftaudit's log with contacts: every result the whole log's."""
    cfg = CellConfig()
    want = analyze(contact_log, cfg)
    assert want.events.events
    with Spill(tmp_path) as spill:
        got = analyze_in_blocks(contact_log, cfg, spill, block_s=1.3, margin_s=0.4)
        _same_analysis(got, want, tmp_path)


def test_a_static_log_in_blocks(tmp_path: Path) -> None:
    """An engine log at rest: the noise study's Allan deviation and density over a segment
    cut by every block edge, the verdicts withheld for want of motion: the whole log's."""
    sc = record.Scenario(duration_s=12.0, seed=3, motion=motion.Kind.STATIC)
    path = tmp_path / "static.mcap"
    record.write(sc, path)
    cfg = CellConfig()
    want = analyze(path, cfg)
    assert all(s.taus.size >= 20 for s in want.noise.values())
    with Spill(tmp_path) as spill:
        got = analyze_in_blocks(path, cfg, spill, block_s=0.7, margin_s=0.4)
        _same_analysis(got, want, tmp_path)


def test_too_little_scratch_space_is_refused_first(
    engine_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A scratch disk without room for the spill at its largest: ConfigError naming the space
    needed and free, before any block is written."""
    from ftaudit import pipeline

    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(pipeline.shutil, "disk_usage", lambda _p: usage._replace(free=10**6))
    with Spill(tmp_path) as spill:
        with pytest.raises(ConfigError, match=r"needs about .* GB of scratch space .* 0.001 GB"):
            analyze_in_blocks(engine_log, CellConfig(), spill, block_s=2.0, margin_s=0.4)
        assert spill.columns == {}
