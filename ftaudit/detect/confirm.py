"""Which detected segments stand: a segment frozen in the previous pass tested against the bias
error its samples share, and the event mask of the segments that stand."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ftaudit import kalman
from ftaudit.detect.records import Detection, Thresholds


class QuietInnovations(Protocol):
    """Where a test of frozen segments gets the filter's quiet innovations nu_q and S_q."""

    @property
    def samples(self) -> int: ...

    def get(self, start: int, stop: int) -> dict[str, np.ndarray]: ...


@dataclass(frozen=True)
class FullRun:
    """Quiet innovations as slices of a full FilterRun (the reference path)."""

    run: kalman.FilterRun

    @property
    def samples(self) -> int:
        return int(self.run.nu_q.shape[0])

    def get(self, start: int, stop: int) -> dict[str, np.ndarray]:
        return {"nu_q": self.run.nu_q[start:stop], "S_q": self.run.S_q[start:stop]}


def shift_statistic(run: QuietInnovations, R: np.ndarray, first: int, sel: np.ndarray) -> float:
    """GLR of a constant shift of the quiet innovations on the samples ``first + i`` where
    ``sel[i]`` that allows for the bias error common to all of them:
    ``sum_c (sum_k nu_c)^2 / (n R_c + n^2 P_c)``, P_c the predicted bias variance at ``first``.
    Within an event the bias is frozen, so its error at the freeze is the same in every sample;
    the window statistic of :func:`detect` (white innovations) would take a long frozen
    stretch's bias error for a contact. chi-square(m) without a contact. ``run``: a window on
    the filter's nu_q and S_q."""
    stop = min(first + sel.size, run.samples)
    out = run.get(first, stop)
    nu = out["nu_q"][sel[: stop - first]]
    nu = nu[np.isfinite(nu).all(axis=1)]
    n = nu.shape[0]
    if n == 0:
        return 0.0
    total = nu.sum(axis=0)
    P = np.maximum(out["S_q"][0] - R, 0.0)
    return float(np.sum(total**2 / (n * R + n**2 * P)))


def confirmed(
    first: int,
    sel: np.ndarray,
    runs: Mapping[str, QuietInnovations],
    params: dict[str, kalman.FilterParams],
    th: Thresholds,
) -> bool:
    """A frozen segment stands when its shift statistic (:func:`shift_statistic`) beats the
    alarm level of a layout, or of both together."""
    stats = {name: shift_statistic(r, params[name].R, first, sel) for name, r in runs.items()}
    if any(v > th.on[name][0] for name, v in stats.items()):
        return True
    return "fused" in th.on and sum(stats.values()) > th.on["fused"][0]


def frozen_segment_stands(
    frozen: np.ndarray,
    runs: Mapping[str, QuietInnovations],
    params: dict[str, kalman.FilterParams],
    th: Thresholds,
    s: int,
    e: int,
    seen: np.ndarray | None = None,
) -> bool:
    """Segments mostly outside the run's frozen span stand, and so do those mostly on samples
    ``seen`` (where an earlier pass found a segment with the bias tracking, outside its own
    frozen span); the others must be confirmed. A held contact near the minimum detectable
    force is found with the bias tracking and may fail the frozen test, whose bias error at the
    freeze is shared by all its samples: without ``seen`` the passes would find it, freeze it,
    lose it and find it again, and the last pass's parity would decide."""
    if not mostly(frozen, s, e) or (seen is not None and mostly(seen, s, e)):
        return True
    inside = frozen[s : e + 1]
    first = s + int(np.argmax(inside))
    return confirmed(first, inside[first - s :], runs, params, th)


def mostly(where: np.ndarray, s: int, e: int) -> bool:
    """Whether at least half of samples s..e lie where ``where`` (M,) holds."""
    return bool(where[s : e + 1].mean() >= 0.5)


def event_mask(spans: list[tuple[int, int, list[Detection]]], M: int, margin: int) -> np.ndarray:
    """Samples inside an event, widened by ``margin`` (the bias stays frozen there)."""
    mask = np.zeros(M, dtype=bool)
    for s, e, _ in spans:
        mask[max(0, s - margin) : min(M, e + margin + 1)] = True
    return mask
