"""The grasp-point classifier (seed 000 chapter 3): standardised features, a logistic model, and the top 20
3-D points spread out by non-maximum suppression.

Training goes through scikit-learn (``Pipeline(StandardScaler, LogisticRegression)``, see ``stairgrasp.clients.training.perception``); the
fitted numbers are stored as JSON (no pickle) with a version and a sha256 over the payload, and scoring is the
same affine map + sigmoid in numpy.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import ConfigError, ModelError

if TYPE_CHECKING:
    from .segment import Segment

__all__ = [
    "MODEL_FORMAT",
    "SHIPPED_MODEL_PATH",
    "ClassifierConfig",
    "GraspPointModel",
    "GraspPoints",
    "load_model",
    "nms_top_k",
    "segment_centres",
    "save_model",
]

log = logging.getLogger(__name__)

MODEL_FORMAT = "stairgrasp.perception.grasp_point_model/1"
GRASP_POINT_SELECTIONS = ("classifier", "uniform")
SHIPPED_MODEL_PATH = Path(__file__).parent / "model" / "grasp_points.json"


@dataclass(frozen=True)
class ClassifierConfig:
    """Top-k selection: the best ``top_k`` points (seed 000 sec. 3.2: "the highest 20 3-D grasping points"), no
    two closer than ``nms_radius`` [m], from points scoring at least ``min_score``.

    ``centre_points``: also one point per segment at the centre of its top face (``segment_centres``: the
    scored point of the segment within ``top_band`` [m] of its top that lies nearest, in the plane, the mean of
    those top points, if it lies within ``centre_tolerance`` [m] of it: a top face whose centre is empty (a
    ring's hole, an L's inside corner, two touching objects of one height) gives none), after the top-k and
    only where no top-k point is within ``nms_radius``. The classifier
    learned edges and rims; a palm centred over a wide object (a slab, a box from above) needs a point there,
    and the learned selection still decides whether a grasp from it is any good (docs/architecture.md "Grasp
    points").

    ``selection``: ``classifier`` (the top-k by the classifier's score, as above) or ``uniform`` (``top_k`` of
    the scored object points drawn uniformly, seeded by ``uniform_seed``, ``uniform_nms_radius`` [m] apart; the
    centre points as above; the classifier's scores are still computed and reported): ``bench
    perception-precision`` measures the classifier's top 20 against 20 uniform points (docs/training.md)."""

    top_k: int = 20
    nms_radius: float = 0.025
    min_score: float = 0.0
    centre_points: bool = True
    top_band: float = 0.02
    centre_tolerance: float = 0.015
    selection: str = "classifier"
    uniform_seed: int = 0
    uniform_nms_radius: float = 0.0

    def __post_init__(self) -> None:
        if self.top_k < 1 or not (0.0 <= self.nms_radius < 1.0) or not (0.0 <= self.min_score <= 1.0):
            raise ConfigError(f"need top_k >= 1, nms_radius in [0, 1) m, min_score in [0, 1], got {self}")
        if not (0.0 < self.top_band <= 0.2) or not (0.0 < self.centre_tolerance <= 0.2):
            raise ConfigError(f"top_band and centre_tolerance must be in (0, 0.2] m, got {self}")
        if self.selection not in GRASP_POINT_SELECTIONS:
            raise ConfigError(f"selection must be one of {GRASP_POINT_SELECTIONS}, got {self.selection!r}")
        if not (0.0 <= self.uniform_nms_radius < 1.0) or not 0 <= self.uniform_seed < 2**32:
            raise ConfigError(f"need uniform_nms_radius in [0, 1) m and uniform_seed in [0, 2^32), got {self}")


@dataclass(frozen=True)
class GraspPoints:
    """Scored 3-D grasp points: the classifier's top-k best first, then the segments' centre points (if any).

    Attributes:
        points_world: (k, 3) float64 [m]; scores: (k,) P(graspable); segment_ids: (k,) int;
        point_indices: (k,) int, into the scene cloud; pixels: (k, 2) int (u, v);
        n_top: how many of them are the classifier's top-k (the first ``n_top``; the rest are centre points).
    """

    points_world: np.ndarray
    scores: np.ndarray
    segment_ids: np.ndarray
    point_indices: np.ndarray
    pixels: np.ndarray
    n_top: int

    def __len__(self) -> int:
        return int(self.scores.shape[0])


def _canonical(payload: dict) -> bytes:
    return json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()


@dataclass(frozen=True)
class GraspPointModel:
    """A standardised logistic model: P = sigmoid(((X - mean) / scale) @ coef + intercept).

    Attributes:
        feature_names: (F,) the columns it expects, in order; mean, scale, coef: (F,) float64; intercept: float;
        version: a model version string; metadata: how it was trained (seed, scenes, samples, accuracy).
    """

    feature_names: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: float
    version: str
    metadata: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        f = len(self.feature_names)
        for label in ("mean", "scale", "coef"):
            a = np.asarray(getattr(self, label), dtype=np.float64)
            if a.shape != (f,) or not np.all(np.isfinite(a)):
                raise ModelError(f"{label} must be {f} finite numbers, got shape {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, label, a)
        if np.any(self.scale <= 0.0) or not np.isfinite(self.intercept):
            raise ModelError("scale must be positive and intercept finite")

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """(M, F) features -> (M,) logits."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(self.feature_names):
            raise ModelError(f"features must be (M, {len(self.feature_names)}), got {X.shape}")
        return ((X - self.mean) / self.scale) @ self.coef + self.intercept

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(M, F) features -> (M,) P(graspable) in [0, 1]."""
        z = self.decision_function(X)
        return 0.5 * (1.0 + np.tanh(0.5 * z))  # = sigmoid, without overflow

    def payload(self) -> dict:
        return {
            "format": MODEL_FORMAT,
            "version": self.version,
            "feature_names": list(self.feature_names),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "coef": self.coef.tolist(),
            "intercept": float(self.intercept),
            "metadata": self.metadata,
        }

    @property
    def sha256(self) -> str:
        """Hash of the canonical JSON payload (what ``save_model`` stores and ``load_model`` checks)."""
        return hashlib.sha256(_canonical(self.payload())).hexdigest()


def save_model(model: GraspPointModel, path: str | Path) -> Path:
    """Write ``model`` as JSON with its sha256; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"sha256": model.sha256, "model": model.payload()}
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    log.info("saved grasp-point model %s (sha256 %s) to %s", model.version, model.sha256[:12], path)
    return path


def load_model(path: str | Path | None = None, feature_names: tuple[str, ...] | None = None) -> GraspPointModel:
    """Load a model file (default: the shipped one), checking format, hash and, if given, the feature names."""
    path = SHIPPED_MODEL_PATH if path is None else Path(path)
    try:
        doc = json.loads(path.read_text())
        payload = doc["model"]
        stored = doc["sha256"]
    except (OSError, ValueError, RecursionError, KeyError, TypeError) as e:
        raise ModelError(f"cannot read grasp-point model {path}: {e}") from e
    if not isinstance(payload, dict):
        raise ModelError(f"{path}: the model must be a JSON object, got {type(payload).__name__}")
    if payload.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path}: format {payload.get('format')!r}, expected {MODEL_FORMAT!r}")
    actual = hashlib.sha256(_canonical(payload)).hexdigest()
    if actual != stored:
        raise ModelError(f"{path}: sha256 {actual} does not match the stored {stored}; the file was altered")
    try:
        model = GraspPointModel(
            tuple(payload["feature_names"]),
            np.asarray(payload["mean"], dtype=np.float64),
            np.asarray(payload["scale"], dtype=np.float64),
            np.asarray(payload["coef"], dtype=np.float64),
            float(payload["intercept"]),
            str(payload["version"]),
            dict(payload.get("metadata", {})),
        )
    except (KeyError, TypeError, ValueError, OverflowError) as e:  # OverflowError: an integer beyond float
        raise ModelError(f"{path}: malformed model: {e}") from e
    if feature_names is not None and tuple(feature_names) != model.feature_names:
        raise ModelError(f"{path}: model features {model.feature_names} differ from the extractor's {feature_names}")
    return model


def nms_top_k(p_world: np.ndarray, scores: np.ndarray, k: int, radius: float, min_score: float = 0.0) -> np.ndarray:
    """Greedy non-maximum suppression: indices (<= k,) of the best points, pairwise at least ``radius`` apart.

    p_world: (M, 3) [m]; scores: (M,). Ties break towards the lower index (stable).
    """
    order = np.argsort(-scores, kind="stable")
    order = order[scores[order] >= min_score]
    p = p_world[order].astype(np.float64)
    alive = np.ones(order.shape[0], dtype=bool)
    chosen: list[int] = []
    r2 = radius * radius
    start = 0
    while len(chosen) < k:
        rest = np.flatnonzero(alive[start:])
        if rest.size == 0:
            break
        i = start + int(rest[0])
        chosen.append(int(order[i]))
        d2 = np.einsum("ij,ij->i", p[i:] - p[i], p[i:] - p[i])
        alive[i:] &= d2 >= r2
        alive[i] = False
        start = i + 1
    return np.asarray(chosen, dtype=np.int64)


def segment_centres(p_world: np.ndarray, heights: np.ndarray, point_segment: np.ndarray,
                    segments: Sequence[Segment], candidates: np.ndarray, band: float,
                    tolerance: float = np.inf) -> np.ndarray:
    """Per segment (in the order of ``segments``), the index into ``candidates`` of the point at the centre of
    its top face.

    p_world: (N, 3) [m] and heights (N,) [m] above the support plane of the cloud; point_segment: (N,) segment
    id, -1 = none; candidates: (M,) indices into the cloud of the points that may be chosen (the scored ones).
    A segment's top face is its points within ``band`` of its ``Segment.top``; its centre is their mean in x, y;
    the chosen point is the candidate of the segment within the band nearest that centre in x, y, if it is
    within ``tolerance`` [m] of it. Segments without such a candidate give none. Shape (<= n_segments,).
    """
    candidates = np.asarray(candidates, dtype=np.int64)
    chosen: list[int] = []
    seg_of = point_segment[candidates]
    for seg in segments:
        members = seg.indices[heights[seg.indices] >= seg.top - band]
        mine = np.flatnonzero((seg_of == seg.id) & (heights[candidates] >= seg.top - band))
        if mine.size == 0 or members.size == 0:
            continue
        centre = p_world[members, :2].mean(axis=0)
        d2 = np.sum((p_world[candidates[mine], :2] - centre) ** 2, axis=1)
        k = int(np.argmin(d2))
        if d2[k] <= tolerance * tolerance:
            chosen.append(int(mine[k]))
    return np.asarray(chosen, dtype=np.int64)
