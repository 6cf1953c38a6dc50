"""The information matrices of a force at many poses under many noise settings at once, and
the minimum detectable force of their worst direction: the fast twin of
``detectability.worst_direction_mdf`` (docs/method.md), which stays the reference.

The detector's information about a force at pose k in window w (n_w samples) is
``I = n_w (W_w D A H_k)^T (W_w D A H_k)`` (``detectability.worst_direction_mdf``): H_k (m, 3)
the residual per newton, A the bias filter's absorption and D the inverse noise per channel,
W_w the window's whitener. Split the noise into a setting's part sigma (m,) and the pose's
local scale rho_k (m,), ``D A = diag(d) diag(1 / rho_k)`` with ``d = a / sigma``; with the
rows e_c of ``E_k = diag(1 / rho_k) H_k`` and ``M = W_w^T W_w``,

    I = n_w sum_{c <= d} g_cd d_c d_d M_cd (e_c e_d^T + e_d e_c^T),  g_cd = 1 (c < d), 1/2 (c = d)

is linear in the pair products ``e_c e_d^T + e_d e_c^T``, which no setting changes: the
compiled ``kernels.worst_direction_forces`` makes them once per block of poses, sums every
setting's matrices from them and takes their smallest eigenvalues. M depends on the layout
only (:func:`weights`, shared by its maps); without whiteners it is the identity and only the
diagonal pairs count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaudit import kernels


@dataclass(frozen=True)
class Weights:
    """A layout's channel pairs and their whitening, shared by its maps: c, d (K,) the pairs
    (c <= d; the diagonal only without whiteners), g (K,) their weights, M (P, W, K) ``M_cd``
    of each pose's whiteners for the windows, or (1, W, K) the log's (ones without)."""

    c: np.ndarray
    d: np.ndarray
    g: np.ndarray
    M: np.ndarray


def weights(m: int, whiten: np.ndarray | None, windows: np.ndarray) -> Weights:
    """The pairs of m channels with the whiteners of the window sums at the windows' indices:
    whiten (W, m, m) the log's, (P, W, m, m) each pose's, or None (white)."""
    if whiten is None:
        c = d = np.arange(m)
        M = np.ones((1, len(windows), m))
    else:
        c, d = np.triu_indices(m)
        Wn = whiten[..., windows, :, :]  # M = W^T W per window (and pose)
        M = np.einsum("...ji,...jl->...il", Wn, Wn)[..., c, d].reshape(-1, len(windows), len(c))
    g = np.where(c == d, 0.5, 1.0)
    return Weights(c.astype(np.int64), d.astype(np.int64), g, np.ascontiguousarray(M))


def scaled(H: np.ndarray, rho: np.ndarray | None) -> np.ndarray:
    """E (P, m, 3): the map H's rows over the local noise scale rho (P, m) (None: none)."""
    return np.ascontiguousarray(H if rho is None else H / rho[:, :, None], dtype=np.float64)


def worst_direction_mdfs(
    E: np.ndarray, pairs: Weights, d: np.ndarray, n: np.ndarray, lam0: np.ndarray
) -> np.ndarray:
    """Minimum detectable force (N) in the worst direction, (S, P), of S settings at the poses
    of E (:func:`scaled`): d (S, W, m) each setting's ``a / sigma`` per window, n (W,) the
    windows' samples, lam0 (W,) their noncentralities; for each pose the minimum over the
    windows of ``sqrt(lam0_w / lambda_min(I))``, inf where I is singular (``lambda_min <=
    1e-12 lambda_max``), as ``detectability.worst_direction_mdf``."""
    coef = n[None, :, None] * pairs.g * d[:, :, pairs.c] * d[:, :, pairs.d]  # (S, W, K)
    out = np.empty((d.shape[0], E.shape[0]))
    kernels.worst_direction_forces(
        E, pairs.c, pairs.d, pairs.M, np.ascontiguousarray(coef),
        np.asarray(lam0, dtype=np.float64), out,
    )  # fmt: skip
    return out
