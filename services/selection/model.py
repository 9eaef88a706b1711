"""The grasp-selection model: standardisation + logistic regression (seed 000 section 5.4, seed 001 section 3).

``train`` fits a scikit-learn ``Pipeline(StandardScaler, LogisticRegression)`` and freezes it into a
:class:`SelectionModel` (plain arrays); ``score`` is then pure numpy: the sigmoid of the linear model is the
probability that the grasp is good (seed 000 section 5, seed 001 section 3). ``cross_validate`` reports what
seed 001 section 4 reports for 10-fold cross-validation. Models are stored as a small versioned JSON file with a
sha256 of its canonical content; never pickle.

Rates: the false-positive rate is FP / (labelled bad) and the false-negative rate FN / (labelled good), each
averaged over the test folds.

Calibration (``TrainConfig.calibrate``): the inverse L2 strength ``C`` is chosen from ``Cs`` by the out-of-fold
log loss of an inner stratified k-fold, then a Platt map ``sigmoid(a z + b)`` is fitted to the out-of-fold
decision values ``z`` and folded into the weights (``coef * a``, ``intercept * a + b``), so ``score`` stays one
sigmoid. The file records the chosen ``C`` and ``(a, b)``. ``cross_validate`` with ``calibrate`` runs that whole
procedure inside every outer training fold (nested), so its Brier score is out of sample.

File format 2 adds ``feature_set`` (a name of ``features.FEATURE_SETS``), ``calibration`` and free ``metadata``;
format 1 files (no feature set) are read as ``seed``.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import log_loss
from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from .calibration import brier_score
from .errors import SelectionError
from .features import FEATURE_NAMES, FEATURE_SETS, FeatureConfig, feature_set_config
from .trees import TREES_FORMAT, TreeModel, save_tree_model, score_trees, tree_model_from_dict

__all__ = [
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "CrossValidation",
    "SelectionModel",
    "TrainConfig",
    "cross_validate",
    "feature_names_of",
    "load_model",
    "max_folds",
    "save_model",
    "score",
    "train",
]

log = logging.getLogger(__name__)

MODEL_FORMAT = "stairgrasp.selection.logistic"
MODEL_VERSION = 2
_READABLE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class TrainConfig:
    """Logistic-regression settings: inverse L2 strength ``C`` and the solver's iteration cap; with
    ``calibrate``, ``C`` is chosen from ``Cs`` by ``inner_folds``-fold out-of-fold log loss and a Platt map is
    fitted on the out-of-fold decision values (module docstring)."""

    C: float = 1.0
    max_iter: int = 1000
    calibrate: bool = False
    Cs: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0)
    inner_folds: int = 5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.C) and self.C > 0):
            raise SelectionError(f"C must be a positive finite number, got {self.C}")
        if not self.Cs or not all(np.isfinite(c) and c > 0 for c in self.Cs) or self.inner_folds < 2:
            raise SelectionError(f"Cs must be positive finite numbers and inner_folds >= 2, got {self.Cs}, "
                                 f"{self.inner_folds}")
        if self.max_iter < 1:
            raise SelectionError(f"max_iter must be >= 1, got {self.max_iter}")


@dataclass(frozen=True)
class SelectionModel:
    """A frozen standardised logistic model.

    Attributes:
        feature_names: (F,) the feature columns the model expects, in order.
        mean, scale: (F,) standardisation ``(x - mean) / scale``.
        coef: (F,) logistic weights on the standardised features; ``intercept`` the bias (a Platt map, if
            any, already folded in).
        feature_set: the name of the feature set (``features.FEATURE_SETS``) whose names are ``feature_names``.
        calibration: how P(good) was calibrated (``{"method": "platt", "C": .., "a": .., "b": ..}``) or None.
        metadata: free JSON data (training summary, CV numbers), part of the checksum.
    """

    feature_names: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: float
    feature_set: str = "seed"
    calibration: dict | None = None
    metadata: dict | None = None

    def __post_init__(self) -> None:
        f = len(self.feature_names)
        for label in ("mean", "scale", "coef"):
            arr = np.array(getattr(self, label), dtype=float)
            if arr.shape != (f,) or not np.all(np.isfinite(arr)):
                raise SelectionError(f"model {label} must be {f} finite numbers, got shape {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, label, arr)
        if not np.all(self.scale > 0):
            raise SelectionError("model scale entries must be positive")
        if not np.isfinite(self.intercept):
            raise SelectionError("model intercept must be finite")
        object.__setattr__(self, "intercept", float(self.intercept))
        expected = feature_names_of(self.feature_set)
        if tuple(self.feature_names) != expected:
            raise SelectionError(f"feature set {self.feature_set!r} has features {expected}, "
                                 f"the model names {tuple(self.feature_names)}")

    def to_dict(self) -> dict:
        """Plain data without the checksum."""
        return {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "feature_set": self.feature_set,
            "feature_names": list(self.feature_names),
            "scaler_mean": self.mean.tolist(),
            "scaler_scale": self.scale.tolist(),
            "coef": self.coef.tolist(),
            "intercept": self.intercept,
            "calibration": self.calibration,
            "metadata": self.metadata,
        }


def feature_names_of(feature_set: str) -> tuple[str, ...]:
    """The column names of a named feature set. Raises ``SelectionError`` on an unknown one."""
    from .features import feature_names

    return feature_names(feature_set_config(feature_set, FeatureConfig()))


@dataclass(frozen=True)
class CrossValidation:
    """k-fold results (seed 001 section 4: 85% test, 90% train, 14% FP, 16% FN over 10 folds).

    Scalars are means over folds; ``fold_test_accuracy`` (k,) is kept for spread.
    """

    folds: int
    test_accuracy: float
    train_accuracy: float
    false_positive_rate: float
    false_negative_rate: float
    fold_test_accuracy: np.ndarray
    brier: float = float("nan")
    balanced_accuracy: float = float("nan")
    oof_p_good: np.ndarray | None = None


def _check_xy(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=float)
    y = np.asarray(y)
    if X.ndim != 2 or y.shape != (len(X),):
        raise SelectionError(f"need X (n, F) and y (n,), got {X.shape} and {y.shape}")
    if not np.all(np.isfinite(X)):
        raise SelectionError("features must be finite")
    if not np.all((y == 0) | (y == 1)):
        raise SelectionError("labels must be 0 (bad grasp) or 1 (good grasp)")
    y = y.astype(int)
    if len(np.unique(y)) < 2:
        raise SelectionError("training needs both good (1) and bad (0) examples")
    return X, y


def _pipeline(seed: int, config: TrainConfig, C: float | None = None) -> Pipeline:
    return Pipeline([
        ("scale", StandardScaler()),
        ("logistic", LogisticRegression(C=config.C if C is None else C, max_iter=config.max_iter,
                                        random_state=seed)),
    ])


def _splits(X: np.ndarray, y: np.ndarray, folds: int, seed: int, groups: np.ndarray | None):
    """Stratified k-fold splits; with ``groups`` (n,) every group's samples fall in one fold (a scene's
    candidates share its object and cloud: split apart, a fold would be tested on near copies of its training
    samples)."""
    if groups is None:
        return StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed).split(X, y)
    return StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed).split(X, y, groups)


def max_folds(y: np.ndarray, groups: np.ndarray | None, wanted: int) -> int:
    """At most ``wanted`` folds, no more than the rarer label's samples (or groups holding it)."""
    if groups is None:
        return int(min(wanted, np.bincount(y).min()))
    return int(min(wanted, *(len(np.unique(groups[y == label])) for label in (0, 1))))


def _oof_decision(X: np.ndarray, y: np.ndarray, seed: int, config: TrainConfig, C: float,
                  groups: np.ndarray | None = None) -> np.ndarray:
    """Out-of-fold decision values (n,) of an inner stratified (and grouped, with ``groups``) k-fold."""
    folds = max_folds(y, groups, config.inner_folds)
    z = np.zeros(len(y))
    for tr, te in _splits(X, y, folds, seed, groups):
        z[te] = _pipeline(seed, config, C).fit(X[tr], y[tr]).decision_function(X[te])
    return z


def _fit(X: np.ndarray, y: np.ndarray, seed: int, config: TrainConfig, groups: np.ndarray | None = None
         ) -> tuple[Pipeline, float, float, dict | None]:
    """The fitted pipeline and its Platt map (a, b) (1, 0 without calibration), and the calibration record."""
    if not config.calibrate or np.bincount(y).min() < 2 or max_folds(y, groups, config.inner_folds) < 2:
        return _pipeline(seed, config).fit(X, y), 1.0, 0.0, None
    losses = []
    for C in config.Cs:
        z = _oof_decision(X, y, seed, config, C, groups)
        losses.append(log_loss(y, 0.5 * (1.0 + np.tanh(0.5 * z)), labels=[0, 1]))
    C = float(config.Cs[int(np.argmin(losses))])
    z = _oof_decision(X, y, seed, config, C, groups)
    platt = LogisticRegression(C=1e6, max_iter=config.max_iter).fit(z[:, None], y)
    a, b = float(platt.coef_[0, 0]), float(platt.intercept_[0])
    record = {"method": "platt on out-of-fold decision values", "C": C, "a": a, "b": b,
              "inner_folds": int(config.inner_folds), "grouped": groups is not None,
              "Cs": [float(c) for c in config.Cs],
              "oof_log_loss": [float(v) for v in losses]}
    return _pipeline(seed, config, C).fit(X, y), a, b, record


def train(
    X: np.ndarray,
    y: np.ndarray,
    seed: int = 0,
    feature_names: tuple[str, ...] = FEATURE_NAMES,
    config: TrainConfig = TrainConfig(),
    feature_set: str | None = None,
    metadata: dict | None = None,
    groups: np.ndarray | None = None,
) -> SelectionModel:
    """Fit the model on features X (n, F) and labels y (n,) in {0, 1}; names the F columns. ``feature_set``
    None = the set whose names are ``feature_names``. ``groups`` (n,): the calibration's inner folds keep each
    group (a scene) in one fold."""
    X, y = _check_xy(X, y)
    groups = _check_groups(groups, len(y))
    if X.shape[1] != len(feature_names):
        raise SelectionError(f"X has {X.shape[1]} columns but {len(feature_names)} feature names were given")
    if feature_set is None:
        matching = [k for k in FEATURE_SETS if feature_names_of(k) == tuple(feature_names)]
        if not matching:
            raise SelectionError(f"no feature set computes {tuple(feature_names)}")
        feature_set = matching[0]
    pipe, a, b, record = _fit(X, y, seed, config, groups)
    scaler, logistic = pipe.named_steps["scale"], pipe.named_steps["logistic"]
    model = SelectionModel(
        feature_names=tuple(feature_names),
        mean=scaler.mean_,
        scale=scaler.scale_,
        coef=a * logistic.coef_[0],
        intercept=a * float(logistic.intercept_[0]) + b,
        feature_set=feature_set,
        calibration=record,
        metadata=metadata,
    )
    log.info("trained selection model on %d samples (%d good)", len(y), int(y.sum()))
    return model


def _check_groups(groups: np.ndarray | None, n: int) -> np.ndarray | None:
    if groups is None:
        return None
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise SelectionError(f"groups must have shape ({n},), got {groups.shape}")
    return groups


def cross_validate(
    X: np.ndarray, y: np.ndarray, folds: int = 10, seed: int = 0, config: TrainConfig = TrainConfig(),
    groups: np.ndarray | None = None,
) -> CrossValidation:
    """Stratified k-fold cross-validation (seed 000 section 6.2: 10 folds); with ``config.calibrate`` each
    training fold chooses C and fits its Platt map on its own data (nested). ``groups`` (n,) (e.g. the scene of
    each sample): every group in one fold, so a fold is tested on scenes it never saw. ``oof_p_good`` (n,)
    holds every sample's P(good) from the fold that did not train on it."""
    X, y = _check_xy(X, y)
    groups = _check_groups(groups, len(y))
    if folds < 2 or max_folds(y, groups, folds) < folds:
        raise SelectionError(f"{folds}-fold cross-validation needs >= {folds} examples of each label"
                             + (" in distinct groups" if groups is not None else ""))
    test_acc, train_acc, fp, fn, brier = [], [], [], [], []
    oof = np.zeros(len(y))
    for train_idx, test_idx in _splits(X, y, folds, seed, groups):
        pipe, a, b, _ = _fit(X[train_idx], y[train_idx], seed, config,
                             None if groups is None else groups[train_idx])

        def p_good(rows: np.ndarray) -> np.ndarray:
            return 0.5 * (1.0 + np.tanh(0.5 * (a * pipe.decision_function(X[rows]) + b)))

        p_test = p_good(test_idx)
        oof[test_idx] = p_test
        pred = (p_test >= 0.5).astype(int)
        truth = y[test_idx]
        test_acc.append(np.mean(pred == truth))
        train_acc.append(np.mean((p_good(train_idx) >= 0.5) == y[train_idx]))
        fp.append(np.mean(pred[truth == 0] == 1) if np.any(truth == 0) else np.nan)  # a grouped fold may
        fn.append(np.mean(pred[truth == 1] == 0) if np.any(truth == 1) else np.nan)  # hold one label only
        brier.append(brier_score(p_test, truth))
    return CrossValidation(
        folds=folds,
        test_accuracy=float(np.mean(test_acc)),
        train_accuracy=float(np.mean(train_acc)),
        false_positive_rate=float(np.nanmean(fp)),
        false_negative_rate=float(np.nanmean(fn)),
        fold_test_accuracy=np.array(test_acc),
        brier=float(np.mean(brier)),
        balanced_accuracy=float(1.0 - 0.5 * (np.nanmean(fp) + np.nanmean(fn))),
        oof_p_good=oof,
    )


def score(model: SelectionModel | TreeModel, X: np.ndarray) -> np.ndarray:
    """P(good) (M,) for features X (M, F) in the model's column order (a logistic model or a tree ensemble,
    ``trees.py``)."""
    if isinstance(model, TreeModel):
        return score_trees(model, X)
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != len(model.feature_names):
        raise SelectionError(f"X must have shape (M, {len(model.feature_names)}), got {X.shape}")
    z = ((X - model.mean) / model.scale) @ model.coef + model.intercept
    return 0.5 * (1.0 + np.tanh(0.5 * z))  # the sigmoid, without overflow warnings


def _canonical(content: dict) -> bytes:
    return json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def save_model(model: SelectionModel | TreeModel, path: str | Path) -> str:
    """Write the model as JSON with ``sha256`` of its canonical content; returns the digest."""
    if isinstance(model, TreeModel):
        return save_tree_model(model, path)
    content = model.to_dict()
    digest = hashlib.sha256(_canonical(content)).hexdigest()
    Path(path).write_text(json.dumps({**content, "sha256": digest}, indent=2, sort_keys=True) + "\n")
    return digest


def load_model(path: str | Path) -> SelectionModel | TreeModel:
    """Read a model file (a logistic model or a tree ensemble, ``trees.py``), checking its format, version and
    checksum. Plain JSON only: nothing is unpickled."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError, RecursionError) as e:  # unreadable, not UTF-8, not JSON, nested too deeply
        raise SelectionError(f"cannot read selection model {path}: {e}") from e
    if not isinstance(data, dict):
        raise SelectionError(f"selection model {path} must hold a JSON object")
    is_trees = data.get("format") == TREES_FORMAT
    if not is_trees and (data.get("format") != MODEL_FORMAT or data.get("version") not in _READABLE_VERSIONS):
        raise SelectionError(
            f"selection model {path} is format {data.get('format')!r} version {data.get('version')!r}; "
            f"this code reads {MODEL_FORMAT!r} versions {_READABLE_VERSIONS} and {TREES_FORMAT!r}")
    stored = data.pop("sha256", None)
    try:
        digest = hashlib.sha256(_canonical(data)).hexdigest()
    except ValueError as e:  # NaN or Infinity, which save_model never writes
        raise SelectionError(f"selection model {path} is malformed: {e}") from e
    if stored != digest:
        raise SelectionError(f"selection model {path} fails its sha256 check (edited or corrupt)")
    if is_trees:
        return tree_model_from_dict(data, f"selection model {path}")
    try:
        return SelectionModel(
            feature_names=tuple(str(n) for n in data["feature_names"]),
            mean=np.asarray(data["scaler_mean"], dtype=float),
            scale=np.asarray(data["scaler_scale"], dtype=float),
            coef=np.asarray(data["coef"], dtype=float),
            intercept=float(data["intercept"]),
            feature_set=str(data.get("feature_set", "seed")),
            calibration=data.get("calibration"),
            metadata=data.get("metadata"),
        )
    except (KeyError, TypeError, ValueError, OverflowError) as e:  # OverflowError: an integer beyond float
        raise SelectionError(f"selection model {path} is malformed: {e}") from e
