"""Self-tuning spectral clustering (Zelnik-Manor & Perona, NIPS 2004), used by seed 002 section III to clean
the points of the best line model.

* Local scaling: ``A_ij = exp(-d_ij^2 / (sigma_i sigma_j))`` with ``sigma_i`` the distance from point i to its
  ``k_scale``-th neighbour (the paper's K = 7), ``A_ii = 0``.
* ``L = D^-1/2 A D^-1/2``; its top ``max_groups`` eigenvectors ``X``.
* The number of groups C in 2..max_groups is chosen by the paper's rotation cost: the rotation R (Givens
  angles) minimising ``J = sum_ij Z_ij^2 / max_j Z_ij^2`` over ``Z = X_C R``; quality ``1 - (J / n - 1) / C``;
  the best quality wins, ties (within ``quality_tol``) go to the larger C as in the authors' code. Each point
  joins the group of its largest ``Z_ij^2``.

Dense affinities cost O(n^2): above ``max_points`` a seeded subsample is clustered and every other point takes
the label of its nearest sampled point. The eigen-decomposition is numpy's; the rotation search is scipy's
L-BFGS-B (scipy ships with scikit-learn).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from sklearn.neighbors import KDTree

from .errors import SearchError

__all__ = ["SpectralConfig", "SpectralResult", "self_tuning_spectral"]


@dataclass(frozen=True)
class SpectralConfig:
    """Settings: ``k_scale`` (local-scale neighbour, paper: 7), ``max_groups`` (largest C tried),
    ``max_points`` (subsample size), ``quality_tol`` (tie tolerance on the rotation quality)."""

    k_scale: int = 7
    max_groups: int = 5
    max_points: int = 600
    quality_tol: float = 1e-3

    def __post_init__(self) -> None:
        if self.k_scale < 1 or self.max_groups < 2 or self.max_points < 2 * self.max_groups:
            raise SearchError("need k_scale >= 1, max_groups >= 2 and max_points >= 2 * max_groups")
        if not self.quality_tol >= 0.0:
            raise SearchError("quality_tol must be >= 0")


@dataclass(frozen=True)
class SpectralResult:
    """``labels`` (N,) group of each point (0..n_groups-1), ``n_groups``, ``quality`` per tried C (dict)."""

    labels: np.ndarray
    n_groups: int
    quality: dict[int, float]


def _givens(theta: np.ndarray, c: int) -> np.ndarray:
    R = np.eye(c)
    k = 0
    for i in range(c - 1):
        for j in range(i + 1, c):
            G = np.eye(c)
            cs, sn = np.cos(theta[k]), np.sin(theta[k])
            G[i, i], G[j, j], G[i, j], G[j, i] = cs, cs, -sn, sn
            R = R @ G
            k += 1
    return R


def _rotation_cost(theta: np.ndarray, X: np.ndarray) -> float:
    Z2 = (X @ _givens(theta, X.shape[1])) ** 2
    return float(np.sum(Z2 / np.maximum(Z2.max(axis=1, keepdims=True), 1e-300)))


def _best_rotation(X: np.ndarray) -> tuple[np.ndarray, float]:
    c = X.shape[1]
    res = minimize(_rotation_cost, np.zeros(c * (c - 1) // 2), args=(X,), method="L-BFGS-B")
    return X @ _givens(res.x, c), float(res.fun)


def _cluster(points: np.ndarray, config: SpectralConfig) -> SpectralResult:
    n = len(points)
    d2 = np.sum((points[:, None, :] - points[None, :, :]) ** 2, axis=-1)
    k = min(config.k_scale, n - 1)
    sigma = np.sqrt(np.partition(d2, k, axis=1)[:, k])
    sigma = np.maximum(sigma, max(float(sigma.max()), 1e-12) * 1e-6)  # duplicates: keep sigma positive
    A = np.exp(-d2 / (sigma[:, None] * sigma[None, :]))
    np.fill_diagonal(A, 0.0)
    deg = np.maximum(A.sum(axis=1), 1e-300)
    inv_sqrt = 1.0 / np.sqrt(deg)
    Lsym = A * inv_sqrt[:, None] * inv_sqrt[None, :]
    cmax = min(config.max_groups, n - 1)
    _, vecs = np.linalg.eigh(Lsym)
    top = vecs[:, ::-1][:, :cmax]
    quality: dict[int, float] = {}
    best: tuple[float, int, np.ndarray] | None = None
    for c in range(2, cmax + 1):
        Z, J = _best_rotation(top[:, :c])
        q = 1.0 - (J / n - 1.0) / c
        quality[c] = q
        if best is None or q >= best[0] - config.quality_tol:
            best = (max(q, best[0]) if best else q, c, np.argmax(Z**2, axis=1))
    if best is None:
        return SpectralResult(labels=np.zeros(n, dtype=int), n_groups=1, quality=quality)
    _, c, labels = best
    # Renumber to 0..C'-1 by first appearance (a group may end up empty).
    _, labels = np.unique(labels, return_inverse=True)
    return SpectralResult(labels=labels, n_groups=int(labels.max()) + 1, quality=quality)


def self_tuning_spectral(points: np.ndarray, config: SpectralConfig = SpectralConfig(), seed: int = 0
                         ) -> SpectralResult:
    """Cluster (N, d) points; seeded and deterministic. N < 3 gives one group."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or not np.all(np.isfinite(p)):
        raise SearchError(f"spectral clustering needs finite (N, d) points, got shape {p.shape}")
    n = len(p)
    if n < 3:
        return SpectralResult(labels=np.zeros(n, dtype=int), n_groups=1, quality={})
    if n <= config.max_points:
        return _cluster(p, config)
    rng = np.random.default_rng(seed)
    sample = np.sort(rng.choice(n, size=config.max_points, replace=False))
    res = _cluster(p[sample], config)
    nearest = KDTree(p[sample]).query(p, k=1, return_distance=False)[:, 0]
    return SpectralResult(labels=res.labels[nearest], n_groups=res.n_groups, quality=res.quality)
