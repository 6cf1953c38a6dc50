"""Planned motions for the engine's controller: q, v, a at every engine step.

SINES: every joint a sum of two sinusoids (0.05-0.4 Hz) about a random centre, faded in from
rest over the first second; MOVES: quintic point-to-point moves between random poses with
random dwells; STATIC: one pose held. Velocities stay within ``vmax`` and positions within the
middle of each joint's range.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

FADE_S = 1.0


class Kind(enum.Enum):
    SINES = "sines"
    MOVES = "moves"
    STATIC = "static"


@dataclass(frozen=True)
class Plan:
    dt: float
    q: np.ndarray  # (K, n) rad
    v: np.ndarray  # rad/s
    a: np.ndarray  # rad/s^2


def _span(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.maximum(lo, -2.5), np.minimum(hi, 2.5)
    return (lo + hi) / 2, (hi - lo) / 2


def _fade(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.clip(t / FADE_S, 0.0, 1.0)
    inside = (t > 0) & (t < FADE_S)
    e = 10 * x**3 - 15 * x**4 + 6 * x**5
    de = np.where(inside, (30 * x**2 - 60 * x**3 + 30 * x**4) / FADE_S, 0.0)
    dde = np.where(inside, (60 * x - 180 * x**2 + 120 * x**3) / FADE_S**2, 0.0)
    return e, de, dde


def plan(
    kind: Kind, K: int, dt: float, lo: np.ndarray, hi: np.ndarray, vmax: np.ndarray, seed: int
) -> Plan:
    rng = np.random.default_rng([seed, 11])
    mid, half = _span(lo, hi)
    n = mid.size
    t = np.arange(K) * dt
    centre = mid + rng.uniform(-0.3, 0.3, n) * half
    if kind is Kind.STATIC:
        q = np.broadcast_to(centre, (K, n)).copy()
        return Plan(dt, q, np.zeros((K, n)), np.zeros((K, n)))
    if kind is Kind.SINES:
        q = np.broadcast_to(centre, (K, n)).copy()
        v = np.zeros((K, n))
        a = np.zeros((K, n))
        e, de, dde = _fade(t)
        for _ in range(2):
            f = rng.uniform(0.05, 0.4, n)
            w = 2 * np.pi * f
            amp = np.minimum(0.25 * half, 0.25 * vmax / w) * rng.uniform(0.5, 1.0, n)
            ph = rng.uniform(0, 2 * np.pi, n)
            arg = np.outer(t, w) + ph
            s, ds, dds = amp * np.sin(arg), amp * w * np.cos(arg), -amp * w**2 * np.sin(arg)
            s0 = amp * np.sin(ph)  # so that q starts at the centre
            q += e[:, None] * (s - s0)
            v += de[:, None] * (s - s0) + e[:, None] * ds
            a += dde[:, None] * (s - s0) + 2 * de[:, None] * ds + e[:, None] * dds
        return Plan(dt, q, v, a)
    # MOVES: quintic segments with dwells
    q = np.empty((K, n))
    v = np.zeros((K, n))
    a = np.zeros((K, n))
    k, here = 0, centre
    while k < K:
        dwell = int(rng.uniform(0.2, 1.0) / dt)
        q[k : k + dwell] = here
        k += dwell
        if k >= K:
            break
        goal = mid + rng.uniform(-0.6, 0.6, n) * half
        d = goal - here
        T = max(0.5, float(np.max(1.875 * np.abs(d) / vmax)))
        steps = int(T / dt)
        x = np.arange(steps) * dt / T
        s = 10 * x**3 - 15 * x**4 + 6 * x**5
        ds = (30 * x**2 - 60 * x**3 + 30 * x**4) / T
        dds = (60 * x - 180 * x**2 + 120 * x**3) / T**2
        stop = min(K, k + steps)
        m = stop - k
        q[k:stop] = here + np.outer(s[:m], d)
        v[k:stop] = np.outer(ds[:m], d)
        a[k:stop] = np.outer(dds[:m], d)
        k, here = stop, goal
    return Plan(dt, q, v, a)
