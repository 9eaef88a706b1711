"""Rankings: the order in which candidates are tried, best first.

- ``model``: by P(good) of the logistic model (seed 001), highest first, ties in candidate order;
- ``random``: the random baseline (DESIGN.md strategies; seed 001 section 4: about 50% success when the grasp
  is chosen at random from the candidate set), a uniform, seeded permutation of the feasible candidates.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .errors import SelectionError

__all__ = ["RANKERS", "RankerName", "random_ranking", "ranking_by_score"]

RankerName = Literal["model", "random"]
RANKERS: tuple[str, ...] = ("model", "random")


def ranking_by_score(p_good: np.ndarray) -> np.ndarray:
    """Indices (M,) of (M,) scores, highest first; equal scores keep their candidate order (a stable sort)."""
    p = np.asarray(p_good, dtype=np.float64)
    if p.ndim != 1:
        raise SelectionError(f"scores must be a 1-D array, got shape {p.shape}")
    return np.argsort(-p, kind="stable")


def _feasible_indices(feasible: np.ndarray) -> np.ndarray:
    mask = np.asarray(feasible)
    if mask.ndim != 1 or mask.dtype != bool:
        raise SelectionError(f"feasible must be a 1-D bool mask over the candidates, got {mask.dtype} {mask.shape}")
    return np.flatnonzero(mask)


def random_ranking(feasible: np.ndarray, seed: int = 0) -> np.ndarray:
    """Indices (K,) of the K feasible candidates of a (M,) bool mask, in a uniformly random order. With every
    candidate feasible this is ``np.random.default_rng(seed).permutation(M)``."""
    idx = _feasible_indices(feasible)
    return np.random.default_rng(seed).permutation(idx)
