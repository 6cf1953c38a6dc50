"""The filter's consistency: the normalised innovation squared (NIS) of 10-ms blocks of
contact-free samples against its chi-square bounds."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ftaudit import kalman
from ftaudit.detect.filter_noise import NOISE_BLOCK_S
from ftaudit.detect.records import Consistency, LayoutFilter, Thresholds
from ftaudit.numerics import chi2_ppf

MIN_QUIET_BLOCKS = 100  # 1 s of contact-free data at least for the consistency verdict
CONSISTENCY_TOLERANCE = 0.1  # |mean NIS / m - 1| accepted beyond the chi-square bounds
CONSISTENCY_CHUNK = 1 << 18  # samples of filter outputs recomputed at a time for the NIS check


def _block_nis(run: kalman.FilterTrack, ok: np.ndarray, n: int) -> np.ndarray:
    """NIS of the blocks of n samples (from the start; a last partial block left out) whose
    samples are all ``ok`` with finite ``nu / sqrt(S)``: ``sum_c (sum_block w_c / sqrt(n))^2``.
    The filter's nu and S are recomputed CONSISTENCY_CHUNK samples (whole blocks) at a time."""
    nb = run.samples // n
    chunk = n * max(1, CONSISTENCY_CHUNK // n)
    parts = [np.zeros(0)]
    for a in range(0, nb * n, chunk):
        b = min(a + chunk, nb * n)
        out = run.outputs(("nu", "S"), a, b)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = out["nu"] / np.sqrt(out["S"])
        good = ok[a:b] & np.isfinite(w).all(axis=1)
        k = (b - a) // n
        wb = np.where(good[:, None], w, 0.0).reshape(k, n, -1).sum(axis=1)
        full = good.reshape(k, n).all(axis=1)
        parts.append(np.sum((wb / np.sqrt(n)) ** 2, axis=1)[full])
    return np.concatenate(parts)


def _block_nis_reference(run: kalman.FilterRun, ok: np.ndarray, n: int) -> np.ndarray:
    """:func:`_block_nis` on the full outputs of a filter run."""
    with np.errstate(invalid="ignore", divide="ignore"):
        w = run.nu / np.sqrt(run.S)
    good = ok & np.isfinite(w).all(axis=1)
    nb = w.shape[0] // n
    wb = np.where(good[:, None], w, 0.0)[: nb * n].reshape(nb, n, -1).sum(axis=1)
    full = good[: nb * n].reshape(nb, n).all(axis=1)
    return np.asarray(np.sum((wb / np.sqrt(n)) ** 2, axis=1)[full])


def filter_consistency(
    f: LayoutFilter, mask: np.ndarray, th: Thresholds, dt: float, reference: bool = False
) -> Consistency:
    """NIS on contact-free data against its chi-square bounds.

    The normalised innovations ``nu / sqrt(S)`` are summed over blocks of NOISE_BLOCK_S (10 ms)
    and divided by sqrt(block length): for a consistent filter each block's NIS,
    ``sum_c (block sum)^2 / n``, is chi-square(m), whether the noise is white or correlated over
    a few samples (as the noise model assumes); blocks touching an event or an invalid sample
    are left out.
    """
    n = max(1, round(NOISE_BLOCK_S / dt))
    m = f.layout.res.shape[1]
    r = f.run
    full = kalman.run_filter(r.z, r.event, r.valid, r.dt, r.params) if reference else None
    # the block sums the filter run made as it ran, when its event mask is the reported one
    made = r.block == n and r.blocks is not None and r.block_full is not None
    made = made and (r.event is mask or np.array_equal(r.event, mask))

    def block_nis(contact_free: bool) -> np.ndarray:
        ok = f.layout.valid & ~mask if contact_free else f.layout.valid
        if full is not None:
            return _block_nis_reference(full, ok, n)
        if made and r.blocks is not None and r.block_full is not None:
            row = 0 if contact_free else 1
            return nis_of_blocks(r.blocks[row], r.block_full[row], n)
        return _block_nis(r, ok, n)

    return consistency_of(block_nis, m)


def nis_of_blocks(blocks: np.ndarray, full: np.ndarray, n: int) -> np.ndarray:
    """The NIS of the whole blocks (``kalman.FilterTrack``'s or ``FilterStream``'s block sums
    (B, m) of n samples and whether each is whole (B,))."""
    return np.asarray(np.sum((blocks / np.sqrt(n)) ** 2, axis=1)[full])


def consistency_of(block_nis: Callable[[bool], np.ndarray], m: int) -> Consistency:
    """:func:`filter_consistency` from the blocks' NIS, contact-free (``block_nis(True)``) or
    all (``block_nis(False)``), of m channels."""
    nis = block_nis(True)
    basis = "contact-free"
    if nis.size < MIN_QUIET_BLOCKS:
        # events cover (nearly) the whole log: judge on every valid block instead, which is
        # itself a sign that the noise model is wrong
        nis = block_nis(False)
        basis = "all (too little contact-free data)"
    n = nis.size
    if n == 0:
        nan = float("nan")
        return Consistency(0, m, nan, (nan, nan), nan, False, "no valid data")
    lo, hi = chi2_ppf(np.array([0.005, 0.995]), n * m) / n
    mean = float(nis.mean())
    ok = bool(lo <= mean <= hi or abs(mean / m - 1) <= CONSISTENCY_TOLERANCE)
    ok = ok and basis == "contact-free"
    exceed = float(np.mean(nis > chi2_ppf(0.99, m)))
    return Consistency(n, m, mean, (float(lo), float(hi)), exceed, ok, basis)
