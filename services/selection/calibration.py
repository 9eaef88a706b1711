"""How well P(good) means a frequency: the Brier score and the reliability table (predicted against observed in
bins of the predicted probability). Pure numpy."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import SelectionError

__all__ = ["Reliability", "brier_score", "reliability"]


def _check(p: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, y = np.asarray(p, dtype=float).reshape(-1), np.asarray(y, dtype=float).reshape(-1)
    if p.shape != y.shape:
        raise SelectionError(f"need as many probabilities as labels, got {p.shape} and {y.shape}")
    if not np.all((p >= 0.0) & (p <= 1.0)):
        raise SelectionError("probabilities must lie in [0, 1]")
    if not np.all((y == 0.0) | (y == 1.0)):
        raise SelectionError("labels must be 0 or 1")
    return p, y


def brier_score(p: np.ndarray, y: np.ndarray) -> float:
    """Mean squared difference of probabilities (n,) and 0/1 outcomes (n,); 0 is perfect, 0.25 a constant 0.5.
    NaN when n = 0."""
    p, y = _check(p, y)
    return float(np.mean((p - y) ** 2)) if len(p) else float("nan")


class Reliability(NamedTuple):
    """Reliability table over ``bins`` equal-width bins of [0, 1].

    Attributes:
        edges: (bins + 1,) bin edges; a probability of exactly 1 falls in the last bin.
        count: (bins,) samples per bin.
        mean_predicted: (bins,) mean P(good) in each bin (NaN where empty).
        observed: (bins,) share of good outcomes in each bin (NaN where empty).
        ece: expected calibration error, ``sum count/n * |observed - mean_predicted|`` over non-empty bins.
    """

    edges: np.ndarray
    count: np.ndarray
    mean_predicted: np.ndarray
    observed: np.ndarray
    ece: float


def reliability(p: np.ndarray, y: np.ndarray, bins: int = 10) -> Reliability:
    """The reliability table of probabilities (n,) against 0/1 outcomes (n,)."""
    p, y = _check(p, y)
    if bins < 1:
        raise SelectionError(f"bins must be >= 1, got {bins}")
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.floor(p * bins).astype(int), 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_predicted = np.bincount(which, weights=p, minlength=bins) / count
        observed = np.bincount(which, weights=y, minlength=bins) / count
    full = count > 0
    ece = float(np.sum(count[full] * np.abs(observed[full] - mean_predicted[full])) / len(p)) if len(p) else 0.0
    return Reliability(edges, count, mean_predicted, observed, ece)
