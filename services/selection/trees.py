"""A gradient-boosted tree ensemble as plain data: the ranking model (issue #28, docs/training.md "The ranking
model").

The trees are fitted by scikit-learn's ``HistGradientBoostingClassifier`` (binary log loss) and frozen here into
flat arrays, so that a model file is JSON that this module reads and evaluates without scikit-learn and without
unpickling anything: per node its feature (-1 = a leaf), threshold, children and value; per tree the index of
its root. A numerical split sends a sample left when ``x <= threshold`` (scikit-learn's rule; the features are
finite, so its missing-value branch never applies). The raw score is the baseline plus one leaf value per tree;
P(good) is the sigmoid of ``a * raw + b`` (the Platt map the file records, (1, 0) when uncalibrated).

Evaluation is one compiled pass over candidates x trees. For it the trees are laid out again once a model
(``TreeModel.lockstep``): each tree's nodes in breadth-first order with the two children of a node side by side,
so that a step is ``node = child + (x > threshold)`` without a branch, and a leaf steps to itself (threshold
+inf); eight candidates then walk each tree together for its depth's steps, their loads overlapping (half the
time of walking one candidate at a time, the same sums in the same order; ``stairgrasp bench features``
reports it beside the features).
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from stairgrasp.services.robot_model.threads import split_rows

from .errors import SelectionError

__all__ = ["TREES_FORMAT", "TREES_VERSION", "TreeModel", "average_models", "from_sklearn", "raw_scores", "score_trees",
           "tree_model_from_dict"]

TREES_FORMAT = "stairgrasp.selection.trees"
TREES_VERSION = 1
_MAX_NODES = 2_000_000  # a file's nodes at most (a model is a few hundred trees of at most a few hundred nodes)


@dataclass(frozen=True)
class TreeModel:
    """A frozen tree ensemble (module docstring).

    Attributes:
        feature_names: (F,) the columns the model expects; feature_set: the set that computes them.
        feature: (K,) int32 per node its feature index, -1 for a leaf; threshold: (K,) float64;
        left, right: (K,) int32 child node indices (leaves: -1); value: (K,) float64 leaf values (raw score).
        roots: (T,) int32 each tree's root node; baseline: the raw score before any tree.
        platt: (a, b) of P(good) = sigmoid(a * raw + b).
        calibration, metadata: free JSON data (how it was calibrated, the training summary), part of the checksum.
    """

    feature_names: tuple[str, ...]
    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    roots: np.ndarray
    baseline: float
    feature_set: str = "rank"
    platt: tuple[float, float] = (1.0, 0.0)
    calibration: dict | None = None
    metadata: dict | None = None

    def __post_init__(self) -> None:
        k = len(self.feature)
        arrays = {"feature": np.int32, "threshold": np.float64, "left": np.int32, "right": np.int32,
                  "value": np.float64, "roots": np.int32}
        for name, dtype in arrays.items():
            raw = np.asarray(getattr(self, name))
            if raw.ndim != 1 or (name != "roots" and len(raw) != k):
                raise SelectionError(f"tree model {name} must be a flat array of {k} entries, got shape {raw.shape}")
            if not np.all(np.isfinite(raw)) or (dtype is np.int32 and not np.all(raw == np.round(raw))):
                raise SelectionError(f"tree model {name} must hold finite {np.dtype(dtype).name} values")
            arr = np.ascontiguousarray(raw, dtype=dtype)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        f = len(self.feature_names)
        if not 0 < k <= _MAX_NODES or len(self.roots) == 0:
            raise SelectionError(f"a tree model needs 1..{_MAX_NODES} nodes and at least one tree")
        leaf = self.feature < 0
        if np.any(self.feature >= f) or np.any(self.feature[leaf] != -1):
            raise SelectionError(f"tree model features must index the {f} feature names (-1 for a leaf)")
        inner = np.nonzero(~leaf)[0]
        kids = np.concatenate([self.left[inner], self.right[inner]])
        # children come after their parent: every path ends at a leaf (no cycle) and stays inside the arrays
        if np.any(kids <= np.concatenate([inner, inner])) or np.any(kids >= k) or \
                np.any((self.roots < 0) | (self.roots >= k)):
            raise SelectionError("tree model children must be later nodes of the arrays, roots within them")
        if np.bincount(np.concatenate([kids, self.roots]), minlength=k).max() > 1:
            raise SelectionError("tree model nodes must each have one parent (or be one tree's root)")
        if not (np.isfinite(self.baseline) and all(np.isfinite(v) for v in self.platt)):
            raise SelectionError("tree model baseline and Platt map must be finite")
        object.__setattr__(self, "baseline", float(self.baseline))
        object.__setattr__(self, "platt", (float(self.platt[0]), float(self.platt[1])))
        from .model import feature_names_of

        if tuple(self.feature_names) != feature_names_of(self.feature_set):
            raise SelectionError(f"feature set {self.feature_set!r} has features {feature_names_of(self.feature_set)}, "
                                 f"the model names {tuple(self.feature_names)}")

    @property
    def n_trees(self) -> int:
        return len(self.roots)

    @functools.cached_property
    def lockstep(self) -> tuple[np.ndarray, ...]:
        """The trees laid out for the lockstep pass (module docstring): per new node its feature (0 at a leaf),
        threshold (+inf at a leaf), first child (itself at a leaf) and value; per tree its root and depth."""
        n = len(self.feature)
        feature, threshold = np.zeros(n, np.int32), np.full(n, np.inf)
        child, value = np.zeros(n, np.int32), np.zeros(n)
        roots, depths = np.zeros(len(self.roots), np.int32), np.zeros(len(self.roots), np.int32)
        old_feature, old_left, old_right = self.feature.tolist(), self.left.tolist(), self.right.tolist()
        free = 0
        for t, root in enumerate(self.roots.tolist()):
            roots[t] = free
            level, placed = [root], free
            free += 1
            while level:
                nxt = []
                for old in level:  # the nodes of one depth, placed in order at placed, placed + 1, ...
                    if old_feature[old] < 0:
                        child[placed], value[placed] = placed, self.value[old]
                    else:
                        feature[placed], threshold[placed], child[placed] = old_feature[old], self.threshold[old], free
                        nxt += (old_left[old], old_right[old])
                        free += 2
                    placed += 1
                if nxt:
                    depths[t] += 1
                level = nxt
        for a in (feature, threshold, child, value, roots, depths):
            a.setflags(write=False)
        return feature, threshold, child, value, roots, depths

    def to_dict(self) -> dict[str, Any]:
        """Plain data without the checksum."""
        return {
            "format": TREES_FORMAT,
            "version": TREES_VERSION,
            "feature_set": self.feature_set,
            "feature_names": list(self.feature_names),
            "feature": self.feature.tolist(),
            "threshold": self.threshold.tolist(),
            "left": self.left.tolist(),
            "right": self.right.tolist(),
            "value": self.value.tolist(),
            "roots": self.roots.tolist(),
            "baseline": self.baseline,
            "platt": list(self.platt),
            "calibration": self.calibration,
            "metadata": self.metadata,
        }


def tree_model_from_dict(data: dict[str, Any], where: str) -> TreeModel:
    """A ``TreeModel`` from a file's plain data (checksum already checked); ``SelectionError`` if malformed."""
    if data.get("version") != TREES_VERSION:
        raise SelectionError(f"{where}: tree model version {data.get('version')!r}; this code reads {TREES_VERSION}")
    try:
        platt = data.get("platt", [1.0, 0.0])
        if not isinstance(platt, list) or len(platt) != 2:
            raise ValueError("platt must be [a, b]")
        return TreeModel(
            feature_names=tuple(str(n) for n in data["feature_names"]),
            feature=np.asarray(data["feature"], dtype=np.float64),
            threshold=np.asarray(data["threshold"], dtype=np.float64),
            left=np.asarray(data["left"], dtype=np.float64),
            right=np.asarray(data["right"], dtype=np.float64),
            value=np.asarray(data["value"], dtype=np.float64),
            roots=np.asarray(data["roots"], dtype=np.float64),
            baseline=float(data["baseline"]),
            feature_set=str(data.get("feature_set", "rank")),
            platt=(float(platt[0]), float(platt[1])),
            calibration=data.get("calibration"),
            metadata=data.get("metadata"),
        )
    except (KeyError, TypeError, ValueError, OverflowError) as e:
        raise SelectionError(f"{where}: malformed tree model: {e}") from e


def from_sklearn(clf: Any, feature_names: tuple[str, ...], feature_set: str, platt: tuple[float, float] = (1.0, 0.0),
                 calibration: dict | None = None, metadata: dict | None = None) -> TreeModel:
    """Freeze a fitted binary ``HistGradientBoostingClassifier`` (numerical features only) into a ``TreeModel``."""
    if getattr(clf, "n_trees_per_iteration_", None) != 1:
        raise SelectionError("only a binary classifier (one tree per iteration) can be frozen")
    feature, threshold, left, right, value, roots = [], [], [], [], [], []
    offset = 0
    for (predictor,) in clf._predictors:  # scikit-learn's fitted trees (TreePredictor.nodes, a record array)
        nodes = predictor.nodes
        if np.any(nodes["is_categorical"]):
            raise SelectionError("categorical splits are not supported")
        leaf = nodes["is_leaf"].astype(bool)
        roots.append(offset)
        feature.append(np.where(leaf, -1, nodes["feature_idx"]))
        threshold.append(np.where(leaf, 0.0, nodes["num_threshold"]))
        left.append(np.where(leaf, -1, nodes["left"].astype(np.int64) + offset))
        right.append(np.where(leaf, -1, nodes["right"].astype(np.int64) + offset))
        value.append(np.where(leaf, nodes["value"], 0.0))
        offset += len(nodes)
    baseline = float(np.asarray(clf._baseline_prediction).reshape(-1)[0])
    return TreeModel(tuple(feature_names), np.concatenate(feature), np.concatenate(threshold), np.concatenate(left),
                     np.concatenate(right), np.concatenate(value), np.asarray(roots), baseline, feature_set, platt,
                     calibration, metadata)


def average_models(models: Sequence[TreeModel], calibration: dict | None = None,
                   metadata: dict | None = None) -> TreeModel:
    """The ensemble of tree models whose raw score is the mean of the members' raw scores: their trees side by
    side, every leaf value and the baseline divided by the number of members; its Platt map the mean of theirs
    (each member's maps its own raw score, and the mean raw score keeps their scale). Boosters fitted on other
    data rank with less variance averaged than any one of them does (docs/training.md "The model")."""
    models = list(models)
    if len(models) < 2 or not all(isinstance(m, TreeModel) for m in models):
        raise SelectionError("an ensemble averages two or more tree models")
    first = models[0]
    for m in models[1:]:
        if m.feature_set != first.feature_set or tuple(m.feature_names) != tuple(first.feature_names):
            raise SelectionError(f"ensemble members must share a feature set: {first.feature_set!r} and "
                                 f"{m.feature_set!r}")
    w = 1.0 / len(models)
    feature, threshold, left, right, value, roots = [], [], [], [], [], []
    offset = 0
    for m in models:
        inner = m.feature >= 0
        feature.append(m.feature)
        threshold.append(m.threshold)
        left.append(np.where(inner, m.left.astype(np.int64) + offset, -1))
        right.append(np.where(inner, m.right.astype(np.int64) + offset, -1))
        value.append(m.value * w)
        roots.append(m.roots.astype(np.int64) + offset)
        offset += len(m.feature)
    platt = (float(np.mean([m.platt[0] for m in models])), float(np.mean([m.platt[1] for m in models])))
    return TreeModel(tuple(first.feature_names), np.concatenate(feature), np.concatenate(threshold),
                     np.concatenate(left), np.concatenate(right), np.concatenate(value), np.concatenate(roots),
                     float(np.mean([m.baseline for m in models])), first.feature_set, platt, calibration, metadata)


def raw_scores(model: TreeModel, X: np.ndarray) -> np.ndarray:
    """The raw scores (M,) of features X (M, F), the rows split over the kernel threads
    (``robot_model.threads``; each row's sum is the same whatever the split)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    out = np.full(len(X), model.baseline)

    def run(lo: int, hi: int) -> np.ndarray:
        _lockstep_pass(X[lo:hi], *model.lockstep, out[lo:hi])
        return out[lo:hi]

    split_rows(len(X), run)
    return out


def score_trees(model: TreeModel, X: np.ndarray) -> np.ndarray:
    """P(good) (M,) for features X (M, F) in the model's column order."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != len(model.feature_names):
        raise SelectionError(f"X must have shape (M, {len(model.feature_names)}), got {X.shape}")
    if not np.all(np.isfinite(X)):  # the lockstep step (x > threshold) would send a NaN left, by accident
        raise SelectionError("tree model features must be finite")
    a, b = model.platt
    return 0.5 * (1.0 + np.tanh(0.5 * (a * raw_scores(model, X) + b)))


@numba.njit(cache=True, nogil=True)
def _lockstep_pass(X: np.ndarray, feature: np.ndarray, threshold: np.ndarray, child: np.ndarray, value: np.ndarray,
                   roots: np.ndarray, depths: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """``out[i] += sum over trees of the leaf value`` that row i of X reaches, on ``TreeModel.lockstep``'s layout,
    eight rows at a time (module docstring)."""
    rows = X.shape[0]
    node = np.zeros(8, np.int64)
    acc = np.zeros(8)
    for i0 in range(0, rows, 8):
        b = min(8, rows - i0)
        acc[:] = 0.0
        for r in range(roots.shape[0]):
            for k in range(b):
                node[k] = roots[r]
            for _ in range(depths[r]):
                for k in range(b):
                    nd = node[k]
                    node[k] = child[nd] + (X[i0 + k, feature[nd]] > threshold[nd])
            for k in range(b):
                acc[k] += value[node[k]]
        for k in range(b):
            out[i0 + k] += acc[k]


def tree_digest(content: dict[str, Any]) -> str:
    """sha256 of a model's canonical JSON (``model._canonical``)."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
                          ).hexdigest()


def save_tree_model(model: TreeModel, path: str | Path) -> str:
    """Write the model as JSON with ``sha256`` of its canonical content (compact: a few hundred kB); returns the
    digest."""
    content = model.to_dict()
    digest = tree_digest(content)
    Path(path).write_text(json.dumps({**content, "sha256": digest}, sort_keys=True, separators=(",", ":")) + "\n")
    return digest
