"""The random baseline (DESIGN.md strategies; seed 001 section 4: about 50% success when the grasp is chosen at
random from the candidate set): a uniform, seeded choice among the feasible candidates."""

from __future__ import annotations

import numpy as np

from .errors import SelectionError

__all__ = ["random_choice", "random_ranking"]


def _feasible_indices(feasible: np.ndarray) -> np.ndarray:
    mask = np.asarray(feasible)
    if mask.ndim != 1 or mask.dtype != bool:
        raise SelectionError(f"feasible must be a 1-D bool mask over the candidates, got {mask.dtype} {mask.shape}")
    return np.flatnonzero(mask)


def random_ranking(feasible: np.ndarray, seed: int = 0) -> np.ndarray:
    """Indices (K,) of the K feasible candidates of a (M,) bool mask, in a uniformly random order."""
    idx = _feasible_indices(feasible)
    return np.random.default_rng(seed).permutation(idx)


def random_choice(feasible: np.ndarray, seed: int = 0) -> int:
    """Index of one feasible candidate, uniformly at random; raises when none is feasible."""
    idx = _feasible_indices(feasible)
    if len(idx) == 0:
        raise SelectionError("no feasible candidate to choose from")
    return int(np.random.default_rng(seed).choice(idx))
