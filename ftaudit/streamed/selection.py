"""Exact order statistics of values that come block by block and are not held: the median and
the median absolute deviation of a log's values in a few passes over its blocks, in memory
bounded by a histogram and a block.

Each value's float64 bits are made an unsigned key in the values' order (the sign bit set for
positive values, every bit flipped for negative ones). A pass counts the values in 65 536 bins
of the key range that holds the wanted rank; the bin that holds it becomes the range of the next
pass. Once the range holds at most ``CAP`` values, a last pass collects them and the rank is
read off them: the same value as sorting all of them. Two passes are typical (a bin of the top
16 bits is a sign, an exponent and 4 mantissa bits); five at most.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np

BINS_BITS = 16
CAP = 1 << 20  # values collected in the last pass
_SIGN = np.uint64(1 << 63)

Passes = Callable[[], Iterator[np.ndarray]]  # a fresh pass over the values, block by block


def keys(x: np.ndarray) -> np.ndarray:
    """Unsigned keys (uint64) in the order of the float64 values x (finite, or +-inf)."""
    bits = np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)
    negative = (bits & _SIGN) != 0
    return np.where(negative, ~bits, bits | _SIGN)


def _values(k: np.ndarray) -> np.ndarray:
    """The float64 values of keys."""
    positive = (k & _SIGN) != 0
    bits = np.where(positive, k & ~_SIGN, ~k)
    return bits.view(np.float64)


def kth(passes: Passes, ranks: Iterable[int]) -> dict[int, float]:
    """The values of the given ranks (0-based, in sorted order) among every value of the
    passes (each yields the log's values, block by block, the same every time)."""
    out: dict[int, float] = {}
    for rank in sorted(set(ranks)):
        out[rank] = _kth(passes, rank)
    return out


def _kth(passes: Passes, rank: int) -> float:
    lo, hi = 0, (1 << 64) - 1  # the key range that holds the rank (inclusive)
    below = 0  # values with keys under lo
    while True:
        span = hi - lo + 1
        shift = max(0, span.bit_length() - BINS_BITS)
        if span <= CAP or shift == 0:
            break
        hist = np.zeros((span >> shift) + 1, dtype=np.int64)
        lo_k, hi_k = np.uint64(lo), np.uint64(hi)
        total = 0
        for x in passes():
            k = keys(x)
            total += k.size
            k = k[(k >= lo_k) & (k <= hi_k)]
            hist += np.bincount(((k - lo_k) >> np.uint64(shift)).astype(np.int64),
                                minlength=hist.size)  # fmt: skip
        if lo == 0 and hi == (1 << 64) - 1 and not 0 <= rank < total:
            raise ValueError(f"rank {rank} of {total} values")
        cum = np.cumsum(hist)
        b = int(np.searchsorted(cum, rank - below, side="right"))
        before = int(cum[b - 1]) if b else 0
        new_lo = lo + (b << shift)
        hi = min(hi, new_lo + (1 << shift) - 1)
        lo, below = new_lo, below + before
        if int(hist[b]) <= CAP:
            break
    lo_k, hi_k = np.uint64(lo), np.uint64(hi)
    held = [k[(k >= lo_k) & (k <= hi_k)] for k in (keys(x) for x in passes())]
    inside = np.concatenate(held) if held else np.zeros(0, dtype=np.uint64)
    j = rank - below
    if not 0 <= j < inside.size:
        raise ValueError(f"rank {rank} not among the values the passes gave")
    return float(_values(np.partition(inside, j)[j : j + 1])[0])


def count(passes: Passes) -> int:
    """How many values the passes give."""
    return sum(int(np.asarray(x).size) for x in passes())


def median(passes: Passes, n: int | None = None) -> float:
    """``np.median`` of every value of the passes (NaN when there are none): the middle one,
    or the float64 mean of the two middle ones. ``n``: their count, when known."""
    n = count(passes) if n is None else n
    if n == 0:
        return float("nan")
    if n % 2:
        return kth(passes, [n // 2])[n // 2]
    got = kth(passes, [n // 2 - 1, n // 2])
    return float(np.mean(np.array([got[n // 2 - 1], got[n // 2]])))


def mad_sigma(passes: Passes) -> float:
    """``detect.filter_noise.mad_sigma`` of every value of the passes (finite values only):
    1.4826 times the median absolute deviation from their median."""

    def finite() -> Iterator[np.ndarray]:
        for x in passes():
            x = np.asarray(x, dtype=np.float64)
            yield x[np.isfinite(x)]

    n = count(finite)
    if n == 0:
        return float("nan")
    centre = median(finite, n)

    def deviations() -> Iterator[np.ndarray]:
        for x in finite():
            yield np.abs(x - centre)

    return float(1.4826 * median(deviations, n))
