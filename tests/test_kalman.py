"""Residual Kalman filter: fast path == filterpy reference, known answers, consistency."""

from __future__ import annotations

import itertools
from dataclasses import fields, replace

import numpy as np
import pytest
from scipy import stats

from ftaudit.errors import AnalysisError
from ftaudit.kalman import (
    FilterParams,
    FilterRun,
    FilterStream,
    run_filter,
    run_filter_reference,
    track_filter,
)

DT = 1e-3
OUTPUTS = [f.name for f in fields(FilterRun)]


def params(m: int, **kw: float | list[float] | np.ndarray) -> FilterParams:
    """Uniform parameters for ``m`` channels; keyword arguments override a field."""
    base: dict[str, float | list[float] | np.ndarray] = dict(
        R=0.04, q_b=1e-2, q_d=1e-3, q_e=10.0, p0_b=1.0, p0_d=0.01, p0_e=1.0, b0=0.0
    )
    base.update(kw)
    return FilterParams(
        **{k: np.broadcast_to(np.asarray(v, float), (m,)).copy() for k, v in base.items()}
    )


def simulate_bias(
    rng: np.random.Generator, n: int, p: FilterParams
) -> tuple[np.ndarray, np.ndarray]:
    """Draw one channel of the filter's own quiet model: ``(z, true b)``, shape (n,) each.

    Initial ``b ~ N(b0, p0_b)``, ``d ~ N(0, p0_d)``; process noise with the exact discrete ``Q`` of
    the module docstring; white measurement noise of variance ``R``.
    """
    R, q_b, q_d = float(p.R[0]), float(p.q_b[0]), float(p.q_d[0])
    Q = np.array([[q_b * DT + q_d * DT**3 / 3, q_d * DT**2 / 2], [q_d * DT**2 / 2, q_d * DT]])
    w = rng.standard_normal((n, 2)) @ np.linalg.cholesky(Q).T
    b = np.empty(n)
    bk = float(p.b0[0]) + np.sqrt(float(p.p0_b[0])) * rng.standard_normal()
    dk = np.sqrt(float(p.p0_d[0])) * rng.standard_normal()
    for k in range(n):
        if k > 0:
            bk, dk = bk + DT * dk + w[k, 0], dk + w[k, 1]
        b[k] = bk
    return b + np.sqrt(R) * rng.standard_normal(n), b


@pytest.fixture(scope="module")
def mixed() -> tuple[np.ndarray, np.ndarray, np.ndarray, FilterParams]:
    """m = 6 channels with different R/q's, M = 3000, events at k = 0, inside and to the end,
    invalid samples inside and outside events, a NaN and an inf z."""
    rng = np.random.default_rng(20240611)
    M, m = 3000, 6
    event = np.zeros(M, bool)
    for a, b in [(0, 150), (600, 900), (1400, 1403), (2000, 2300), (2750, M)]:
        event[a:b] = True
    valid = rng.random(M) > 0.03
    valid[[0, 1, 620, 1401, 2999]] = False
    p = FilterParams(
        R=np.array([0.01, 0.04, 1.0, 2.5e-3, 0.09, 0.3]),
        q_b=np.array([1e-3, 1e-2, 0.0, 5e-2, 1e-4, 0.2]),
        q_d=np.array([1e-4, 1e-3, 1e-2, 0.0, 1e-5, 1e-1]),
        q_e=np.array([10.0, 100.0, 1.0, 50.0, 0.0, 5.0]),
        p0_b=np.array([1.0, 0.5, 4.0, 0.1, 0.0, 2.0]),
        p0_d=np.array([0.01, 0.1, 0.0, 1.0, 1e-3, 0.05]),
        p0_e=np.array([1.0, 10.0, 0.5, 4.0, 1.0, 0.0]),
        b0=np.array([0.0, 1.0, -2.0, 0.5, 3.0, 0.0]),
    )
    t = np.arange(M) * DT
    z = (
        np.array([0.3, 1.2, -2.5, 0.4, 3.1, -0.7])
        + 0.2 * t[:, None]
        + np.sqrt(p.R) * rng.standard_normal((M, m))
    )
    z[event] += 5.0 * np.sin(7.0 * t[event])[:, None] + 2.0
    z[2100:2300] += np.linspace(0.0, 8.0, 200)[:, None]  # a slowly building clamp
    z[1000, 2] = np.nan
    z[2200, 4] = np.inf
    return z, event, valid, p


def test_fast_equals_filterpy_reference(
    mixed: tuple[np.ndarray, np.ndarray, np.ndarray, FilterParams],
) -> None:
    z, event, valid, p = mixed
    z_before = z.copy()
    fast = run_filter(z, event, valid, DT, p)
    ref = run_filter_reference(z, event, valid, DT, p)
    assert np.array_equal(z, z_before, equal_nan=True)
    for name in OUTPUTS:
        a, r = getattr(fast, name), getattr(ref, name)
        assert a.shape == r.shape == z.shape and a.dtype == np.float64
        finite = np.isfinite(r)
        assert np.array_equal(a[~finite], r[~finite], equal_nan=True), name  # NaN, inf from z
        scale = max(float(np.max(np.abs(r[finite]))), 1e-300)
        err = float(np.max(np.abs(a[finite] - r[finite]))) / scale
        assert err < 1e-9, f"{name}: relative difference {err:.3g}"
    skipped = ~valid[:, None] | ~np.isfinite(z)
    assert np.all(np.isnan(fast.nu[skipped])) and np.all(np.isfinite(fast.nu[~skipped]))
    assert np.all(np.isfinite(fast.nu_q[np.isfinite(z)]))


@pytest.mark.parametrize("runner", [run_filter, run_filter_reference])
def test_bias_frozen_during_events_and_e_pinned_outside(
    mixed: tuple[np.ndarray, np.ndarray, np.ndarray, FilterParams], runner: object
) -> None:
    """During an event b_k = b_{k-1} + dt d_{k-1} and d_k = d_{k-1} (predict only, the update's
    gain on b, d is zero); outside events e and var_e are exactly 0."""
    z, event, valid, p = mixed
    run = runner(z, event, valid, DT, p)  # type: ignore[operator]
    k = np.flatnonzero(event[1:]) + 1
    np.testing.assert_allclose(run.b[k], run.b[k - 1] + DT * run.d[k - 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.d[k], run.d[k - 1], rtol=0, atol=1e-15)
    P_pred = run.var_b[k - 1] + 2 * DT * run.cov_bd[k - 1] + DT**2 * run.var_d[k - 1]
    np.testing.assert_allclose(run.var_b[k], P_pred + p.q_b * DT + p.q_d * DT**3 / 3, rtol=1e-12)
    assert np.all(run.e[~event] == 0.0) and np.all(run.var_e[~event] == 0.0)
    if runner is run_filter:
        assert np.array_equal(run.d[k], run.d[k - 1])
    # the clamp at 2100..2300 was taken by e, not by the bias
    assert np.all(np.abs(run.b[2299] - run.b[2000]) < 0.1)
    fast_e = p.q_e >= 10.0
    lag = np.mean(z[2290:2300] - run.b[2290:2300] - run.e[2290:2300], axis=0)
    assert np.all(np.abs(lag[fast_e]) < 0.5), lag


def test_recursive_mean_without_process_noise() -> None:
    """q_b = q_d = p0_d = 0, no events: the filter is the recursive weighted mean,
    b_k = (b0/p0 + sum_{i<=k} z_i/R) / (1/p0 + (k+1)/R), var_b = 1/(1/p0 + (k+1)/R)."""
    rng = np.random.default_rng(3)
    M = 5000
    R = np.array([0.01, 2.0])
    p = params(2, R=R, q_b=0.0, q_d=0.0, p0_d=0.0, p0_b=np.array([0.5, 3.0]), b0=[1.0, -1.0])
    z = np.array([1.3, -0.2]) + np.sqrt(R) * rng.standard_normal((M, 2))
    run = run_filter(z, np.zeros(M, bool), np.ones(M, bool), DT, p)
    n = np.arange(1, M + 1)[:, None]
    info = 1 / p.p0_b + n / R
    np.testing.assert_allclose(run.b, (p.b0 / p.p0_b + np.cumsum(z, axis=0) / R) / info, rtol=1e-12)
    np.testing.assert_allclose(run.var_b, 1 / info, rtol=1e-12)
    assert np.all(run.d == 0.0) and np.all(run.var_d == 0.0)


def test_large_q_e_tracks_z_minus_b0() -> None:
    """Event everywhere, q_e dt = 1e9 >> R: the gain is 1 - O(1e-11), so e_k = z_k - b0."""
    rng = np.random.default_rng(4)
    M = 2000
    p = params(
        3, R=0.01, q_b=0.0, q_d=0.0, p0_b=0.0, p0_d=0.0, q_e=1e12, p0_e=1e9, b0=[0.0, 2.0, -5.0]
    )
    z = rng.normal(0.0, 3.0, (M, 3)) + np.cumsum(rng.normal(0, 0.5, (M, 3)), axis=0)
    run = run_filter(z, np.ones(M, bool), np.ones(M, bool), DT, p)
    np.testing.assert_allclose(run.e, z - p.b0, rtol=0, atol=1e-7)
    assert np.all(run.b == p.b0)


def test_steady_state_event_gain_is_riccati_fixed_point() -> None:
    """Long event, q_b = q_d = p0_d = 0 so the bias variance P_bb = p0_b stays constant and e sees
    a scalar random walk (variance q = q_e dt per step) measured with R' = R + p0_b.

    Riccati: P^- = P^+ + q and P^+ = (1 - K) P^- with K = P^- / (P^- + R'). Using P^+ = K R' gives
    K R' + q = K (K R' + q + R'), i.e. R' K^2 + q K - q = 0, so
    K = (-q + sqrt(q^2 + 4 q R')) / (2 R'), posterior variance K R', innovation variance
    S = P^- + R' = R' / (1 - K).
    """
    M = 20000
    q_e = np.array([1.0, 10.0, 1000.0])
    R, p0_b = np.array([0.01, 0.5, 0.02]), np.array([0.01, 0.0, 0.3])
    p = params(3, R=R, q_b=0.0, q_d=0.0, p0_d=0.0, p0_b=p0_b, q_e=q_e, p0_e=0.0)
    z = np.zeros((M, 3))
    run = run_filter(z, np.ones(M, bool), np.ones(M, bool), DT, p)
    q, Rp = q_e * DT, R + p0_b
    K = (-q + np.sqrt(q * q + 4 * q * Rp)) / (2 * Rp)
    np.testing.assert_allclose((run.S[-1] - Rp) / run.S[-1], K, rtol=1e-9)
    np.testing.assert_allclose(run.var_e[-1], K * Rp, rtol=1e-9)
    np.testing.assert_allclose(run.S[-1], Rp / (1 - K), rtol=1e-9)


def test_nis_of_contact_free_noise_inside_chi2_bounds() -> None:
    """Data drawn from the filter's own quiet model (true R, q's, initial state from the prior):
    the innovations nu_k / sqrt(S_k) are independent N(0, 1), so sum nu^2/S ~ chi2(N). The mean
    NIS must lie within the two-sided 99.9 % bounds chi2.ppf(0.0005 | 0.9995, N) / N."""
    rng = np.random.default_rng(11)
    N = 20000
    p = params(1, R=0.04, q_b=1e-2, q_d=1e-3, p0_b=1.0, p0_d=0.01)
    z, _ = simulate_bias(rng, N, p)
    run = run_filter(z[:, None], np.zeros(N, bool), np.ones(N, bool), DT, p)
    nis = float(np.mean(run.nu[:, 0] ** 2 / run.S[:, 0]))
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], N) / N
    assert lo < nis < hi, f"mean NIS {nis:.4f} outside [{lo:.4f}, {hi:.4f}]"
    np.testing.assert_array_equal(run.nu, run.nu_q)  # quiet: the update's innovation is nu_q


def test_bias_error_within_its_covariance() -> None:
    """Bias random walk + drift + white noise from the filter's own model: the normalised error
    (b_k - b_true) / sqrt(var_b) has unit variance at every k, so its RMS over N = 20000 samples is
    near 1. The errors are correlated over the filter's time constant, 1/K ~ sqrt(R/(q_b dt)) = 63
    samples, leaving ~300 independent values: sd(RMS) ~ sqrt(2/300)/2 = 0.04, so [0.8, 1.25] is a
    > 4 sigma band."""
    rng = np.random.default_rng(12)
    N = 20000
    p = params(1, R=0.04, q_b=1e-2, q_d=1e-3, p0_b=1.0, p0_d=0.01)
    z, b_true = simulate_bias(rng, N, p)
    run = run_filter(z[:, None], np.zeros(N, bool), np.ones(N, bool), DT, p)
    rms = float(np.sqrt(np.mean((run.b[:, 0] - b_true) ** 2 / run.var_b[:, 0])))
    assert 0.8 < rms < 1.25, f"RMS normalised bias error {rms:.3f}"


def test_empty_input() -> None:
    for runner in (run_filter, run_filter_reference):
        run = runner(np.zeros((0, 4)), np.zeros(0, bool), np.zeros(0, bool), DT, params(4))
        assert all(getattr(run, n).shape == (0, 4) for n in OUTPUTS)


def _bad_inputs() -> list[tuple[str, dict[str, object], str]]:
    p = params(3)
    return [
        ("z 1-D", {"z": np.zeros(10)}, "must be 2-D"),
        ("event length", {"event": np.zeros(9, bool)}, "'event' must have shape"),
        ("valid length", {"valid": np.ones(11, bool)}, "'valid' must have shape"),
        ("event not bool", {"event": np.zeros(10)}, "bool array"),
        ("dt zero", {"dt": 0.0}, "dt must be"),
        ("dt nan", {"dt": float("nan")}, "dt must be"),
        ("param shape", {"params": replace(p, q_b=np.zeros(2))}, "'q_b' must have shape (3,)"),
        ("R zero", {"params": replace(p, R=np.array([0.1, 0.0, 0.1]))}, "'R' must be > 0"),
        (
            "q negative",
            {"params": replace(p, q_d=np.array([0.0, -1.0, 0.0]))},
            "'q_d' must be >= 0",
        ),
        ("q_e negative", {"params": replace(p, q_e=-np.ones(3))}, "'q_e' must be >= 0"),
        ("p0 negative", {"params": replace(p, p0_e=-np.ones(3))}, "'p0_e' must be >= 0"),
        ("b0 nan", {"params": replace(p, b0=np.full(3, np.nan))}, "'b0' must be finite"),
    ]


@pytest.mark.parametrize(
    ("case", "override", "message"), _bad_inputs(), ids=lambda x: x if isinstance(x, str) else ""
)
def test_input_validation(case: str, override: dict[str, object], message: str) -> None:
    args: dict[str, object] = {
        "z": np.zeros((10, 3)),
        "event": np.zeros(10, bool),
        "valid": np.ones(10, bool),
        "dt": DT,
        "params": params(3),
    }
    args.update(override)
    for runner in (run_filter, run_filter_reference):
        with pytest.raises(AnalysisError, match=message.replace("(", r"\(").replace(")", r"\)")):
            runner(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize("cuts", [[600, 601, 1400, 1403, 2048], [1, 2, 3, 999, 1000, 2999], []])
def test_a_run_in_stretches_is_the_whole_runs(
    mixed: tuple[np.ndarray, np.ndarray, np.ndarray, FilterParams], cuts: list[int]
) -> None:
    """The log cut into stretches (at an event's first and last samples, inside a NIS block
    and at its edge, one sample long): every output, the cumulative sums and the NIS block
    sums are the whole run's, bit for bit (blocks of 7 samples: the log's 3000 is not a
    multiple, so its last, unfinished block is not summed)."""
    z, event, valid, p = mixed
    M = z.shape[0]
    whole = run_filter(z, event, valid, DT, p)
    track = track_filter(z, event, valid, DT, p, cumulative=True, block=7)
    stream = FilterStream(DT, p, M, OUTPUTS, cumulative=True, block=7)
    edges = [0, *cuts, M]
    steps = [stream.run(z[a:b], event[a:b], valid[a:b]) for a, b in itertools.pairwise(edges)]
    for name in OUTPUTS:
        got = np.concatenate([s.outputs[name] for s in steps])
        np.testing.assert_array_equal(got, getattr(whole, name), err_msg=name)
    assert track.cum is not None and track.blocks is not None and track.block_full is not None
    cum = np.concatenate([steps[0].cum[:1], *[s.cum[1:] for s in steps]])  # type: ignore[index]
    np.testing.assert_array_equal(cum, track.cum)
    firsts = [s.first_block for s in steps if s.blocks.shape[1]]
    assert firsts == sorted(firsts)
    np.testing.assert_array_equal(np.concatenate([s.blocks for s in steps], axis=1), track.blocks)
    np.testing.assert_array_equal(
        np.concatenate([s.block_full for s in steps], axis=1), track.block_full
    )
    with pytest.raises(AnalysisError, match="runs past"):
        stream.run(z[:1], event[:1], valid[:1])
