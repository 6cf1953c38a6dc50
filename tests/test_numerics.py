"""ftaudit.numerics against the SciPy functions it stands for: bit for bit where the module says
so (the distributions' scipy.special calls, brentq's iterates, Savitzky-Golay), to rounding where
the arithmetic differs (NNLS by supports, Welch's periodogram through numpy's FFT)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import optimize, signal, stats

from ftaudit import detectability, numerics

P = np.r_[np.logspace(-15, -1, 29), 0.005, 0.3, 0.5, 0.9, 0.99, 0.995, 0.999, 1 - 1e-9]
DOF = (1, 2, 3, 6, 7, 13, 40, 1000)


@pytest.mark.parametrize("df", DOF)
def test_chi2_is_scipy_stats(df):
    x = np.r_[0.0, np.logspace(-6, 3.5, 60)]
    assert np.array_equal(numerics.chi2_sf(x, df), stats.chi2.sf(x, df))
    assert np.array_equal(numerics.chi2_isf(P, df), stats.chi2.isf(P, df))
    assert np.array_equal(numerics.chi2_ppf(P, df), stats.chi2.ppf(P, df))
    for nc in (0.0, 1e-12, 0.4, 7.0, 300.0):
        for xi in (0.5, float(df), 3.0 * df + 10):
            assert numerics.ncx2_sf(xi, df, nc) == float(stats.ncx2.sf(xi, df, nc))


def _functions():
    yield lambda x: x**3 - 2 * x - 5, 2.0, 3.0
    yield lambda x: np.cos(x) - x, 0.0, 1.0
    yield lambda x: np.exp(x) - 1e6, 0.0, 20.0
    yield lambda x: (x - 0.3) ** 3, 0.0, 1.0  # a flat root: bisections
    yield lambda x: x, -1.0, 0.0  # the root at an end
    for gamma, m, p in ((30.0, 7, 0.9), (45.0, 13, 0.5), (12.0, 1, 0.99), (80.0, 40, 0.999)):
        yield (lambda lam, g=gamma, m=m, p=p: numerics.ncx2_sf(g, m, lam) - p), 1e-12, 500.0


def test_brentq_is_scipys():
    for f, a, b in _functions():
        assert numerics.brentq(f, a, b) == optimize.brentq(f, a, b)
        assert numerics.brentq(f, a, b, xtol=1e-6) == optimize.brentq(f, a, b, xtol=1e-6)
    with pytest.raises(ValueError):
        numerics.brentq(lambda x: x * x + 1, -1.0, 1.0)
    with pytest.raises(RuntimeError):  # as SciPy's, which fails on it too
        numerics.brentq(lambda x: (x - 0.3) ** 9, 0.0, 1.0)


def test_noncentrality_solves_the_detection_probability():
    for gamma, m, p in ((30.0, 7, 0.9), (45.0, 13, 0.5), (12.0, 1, 0.99)):
        lam = detectability.noncentrality(gamma, m, p)
        assert float(stats.ncx2.sf(gamma, m, lam)) == pytest.approx(p, abs=1e-9)


def test_nnls_is_scipys():
    rng = np.random.default_rng(5)
    for trial in range(200):
        n = (2, 3, 7)[trial % 3]
        A = rng.standard_normal((30, n)) * np.exp(rng.uniform(-3, 3, n))
        b = A @ rng.uniform(-1, 1, n) + 0.3 * rng.standard_normal(30)
        x, r = numerics.nnls(A, b)
        want_x, want_r = optimize.nnls(A, b)
        np.testing.assert_allclose(x, want_x, rtol=1e-9, atol=1e-12 * np.abs(want_x).max())
        assert r == pytest.approx(want_r, rel=1e-12)
        assert np.all(x >= 0)


@pytest.mark.parametrize(("N", "nperseg"), [(20_000, 4096), (5000, 4096), (4096, 4096), (999, 256)])
def test_welch_is_scipys(N, nperseg):
    rng = np.random.default_rng(N)
    y = np.cumsum(rng.standard_normal((N, 3)), axis=0) * 1e-3 + rng.standard_normal((N, 3))
    f, p = numerics.welch(y, 1000.0, min(N, nperseg))
    want_f, want_p = signal.welch(y, fs=1000.0, nperseg=min(N, nperseg), axis=0)
    np.testing.assert_array_equal(f, want_f)
    np.testing.assert_allclose(p, want_p, rtol=1e-10, atol=0)


def test_hann_is_scipys():
    for n in (1, 2, 5, 256, 4096, 4097):
        assert np.array_equal(numerics.hann_periodic(n), signal.get_window("hann", n))


SAVGOL = [(51, 3, 1, 1e-3), (51, 3, 2, 1e-3), (21, 2, 0, 1.0), (7, 4, 5, 0.1)]


@pytest.mark.parametrize(("w", "order", "deriv", "delta"), SAVGOL)
def test_savgol_coefficients_and_edges_are_scipys(w, order, deriv, delta):
    assert np.array_equal(
        numerics.savgol_coeffs(w, order, deriv, delta),
        signal.savgol_coeffs(w, order, deriv=deriv, delta=delta),
    )
    x = np.cumsum(np.random.default_rng(w).standard_normal((w, 4)), axis=0)
    whole = signal.savgol_filter(x, w, order, deriv=deriv, delta=delta, axis=0, mode="interp")
    half = w // 2
    assert np.array_equal(numerics.savgol_edge(x, order, deriv, delta, 0, half), whole[:half])
    assert np.array_equal(numerics.savgol_edge(x, order, deriv, delta, w - half, w), whole[-half:])


@pytest.mark.parametrize(("order", "deriv"), [(3, 1), (3, 2), (5, 1), (5, 2)])
def test_savgol_twin_is_the_smoothing_of_the_estimated_derivative(order, deriv):
    """A derivative with jumps of its own slope (the jerk of point-to-point moves): the
    Savitzky-Golay estimate misses it near every jump by up to 1.4 (deriv 1) or 2.8; the
    twin kernel applied to the true derivative gives the estimate to 1/200 of that."""
    from scipy.integrate import cumulative_trapezoid
    from scipy.ndimage import convolve1d

    w, dt, over = 51, 1e-3, 20
    rng = np.random.default_rng(3)
    jerk = np.repeat(rng.normal(0.0, 300.0, 40), 20_000 * over // 40)
    fine = [cumulative_trapezoid(jerk, dx=dt / over, initial=0.0)]
    for _ in range(2):
        fine.append(cumulative_trapezoid(fine[-1], dx=dt / over, initial=0.0))
    a, x = fine[0][::over], fine[deriv][::over]
    K = numerics.savgol_twin(w, order, deriv, dt)
    assert K.sum() == pytest.approx(1.0) and np.array_equal(K, K[::-1])
    est = convolve1d(x, numerics.savgol_coeffs(w, order, deriv, dt), mode="nearest")
    inner = slice(200, -200)
    miss = np.abs(a - est)[inner].max()
    assert miss > 0.5
    assert np.abs(convolve1d(a, K, mode="nearest") - est)[inner].max() < miss / 200


def test_an_analysis_imports_no_scipy_stats_optimize_or_signal():
    """What the module is for: the analysis stages import none of the three (0.7 s)."""
    code = (
        "import sys; from ftaudit import pipeline, outputs, report; "
        "print(sorted(m for m in sys.modules if m in ('scipy.stats', 'scipy.optimize', "
        "'scipy.signal')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
