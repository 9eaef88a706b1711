"""The ranking model: gradient-boosted trees fitted on the ranking data's shards, judged as a ranker.

Issue #28 item 4 (docs/training.md "The ranking model"). The server ranks candidates within one request, so the
model is judged per scene: of the candidates a scene's trials tried, does the model's best one hold (top-1), does
one of its best five (top-5), how well it orders them (the per-scene AUC); and, as a classifier, accuracy, Brier
score and the reliability of P(good). Folds are grouped by scene (a scene's candidates share its object and
cloud). The logistic models (``seed``, seed 001's 19 features, and ``full``) are fitted on the same data and
judged the same way beside it.

Features are recomputed from the shards as the selection service computes them from the wire (the cloud and the
openings and standoffs through float32, ``simloop.wire_features``), so the features of a model file are those
the service will compute for it. The model is scikit-learn's ``HistGradientBoostingClassifier`` (log loss)
frozen into plain data (``services/selection/trees.py``); a Platt map fitted on its out-of-fold raw scores is
folded in when ``calibrate``.
"""

from __future__ import annotations

import hashlib
import logging
import multiprocessing
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from collections.abc import Sequence
from typing import Any, TextIO

import numpy as np

from stairgrasp.clients.training.ranking_data import RANKING_STREAM, Shard, load_shard
from stairgrasp.clients.training.selection import default_holdout_path

__all__ = ["RankerConfig", "RankingSet", "evaluate_rankings", "fit_ranker", "load_ranking_set", "ranking_metrics",
           "split_scenes", "train_ranker"]

log = logging.getLogger(__name__)
LABELS = ("held", "robust")


@dataclass(frozen=True)
class RankerConfig:
    """The tree ensemble's settings (scikit-learn's names) and what it learns.

    Attributes:
        label: ``held`` (held at robot.xml's pad friction) or ``robust`` (held at it and at the lower one).
        max_iter, learning_rate, max_leaf_nodes, min_samples_leaf, l2_regularization, max_depth: scikit-learn's
            ``HistGradientBoostingClassifier``'s (log loss over every candidate). A per-scene ranking objective
            (LightGBM's LambdaRank) was measured against it and ranked no better (docs/training.md), so the
            project keeps to scikit-learn.
        calibrate: fold a Platt map fitted on out-of-fold raw scores (``folds`` grouped folds) into the file.
    """

    label: str = "robust"
    max_iter: int = 200
    learning_rate: float = 0.05
    max_leaf_nodes: int = 15
    min_samples_leaf: int = 100
    l2_regularization: float = 1.0
    max_depth: int | None = 8
    calibrate: bool = True
    folds: int = 5

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise ValueError(f"label must be one of {LABELS}, got {self.label!r}")
        if self.max_iter < 1 or self.folds < 2 or not 0 < self.learning_rate <= 1:
            raise ValueError(f"need max_iter >= 1, folds >= 2, learning_rate in (0, 1]: {self}")


@dataclass(frozen=True, eq=False)
class RankingSet:
    """Labelled candidates of many scenes, features recomputed (module docstring).

    Attributes:
        X: (n, F) features of ``feature_set``; held, robust: (n,) 0/1 labels; scene: (n,) the scene index;
        cls: (n,) the scene's class (``clutter`` for several objects); feature_names: the F columns.
        summaries: per scene the shard's summary.
    """

    X: np.ndarray
    held: np.ndarray
    robust: np.ndarray
    scene: np.ndarray
    cls: np.ndarray
    feature_names: tuple[str, ...]
    feature_set: str
    summaries: list[dict[str, Any]] = field(default_factory=list)

    def label(self, name: str) -> np.ndarray:
        return self.held if name == "held" else self.robust

    def subset(self, rows: np.ndarray) -> RankingSet:
        return RankingSet(self.X[rows], self.held[rows], self.robust[rows], self.scene[rows], self.cls[rows],
                          self.feature_names, self.feature_set, self.summaries)


def shard_features(shard: Shard, feature_set: str = "rank") -> np.ndarray:
    """The ``feature_set`` features of a shard's candidates as the selection service computes them (module
    docstring). Shape (k, F)."""
    from stairgrasp.clients.simloop import spread_shares, stair2_robot, wire_features

    hand = stair2_robot().hand
    return wire_features(shard.cloud, shard.T_world_palm, shard.opening, hand, feature_set=feature_set,
                         labels=shard.point_segment, standoffs=shard.standoff,
                         spread_share=spread_shares(hand, [str(s) for s in shard.spread]))


def _shard_job(args: tuple[str, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    path, feature_set = args
    shard = load_shard(Path(path))
    keep = shard.labelled
    X = shard_features(shard, feature_set)[keep] if keep.any() else np.zeros((0, 0))
    robust = np.where(shard.robust[keep] < 0, 0, shard.robust[keep])  # not held: no robustness trial, not robust
    return X, shard.held[keep].astype(np.int64), robust.astype(np.int64), shard.summary


SCENE_BLOCK = 1_000_000
"""Scene ids of the k-th data folder of several start at ``k * SCENE_BLOCK`` (their groups never meet)."""


def _data_dirs(directory: Path | Sequence[Path]) -> list[Path]:
    dirs = [Path(directory)] if isinstance(directory, (str, Path)) else [Path(d) for d in directory]
    if not dirs or len(set(d.resolve() for d in dirs)) != len(dirs):
        raise ValueError(f"need one or more distinct data folders, got {[str(d) for d in dirs]}")
    return dirs


def load_ranking_set(directory: Path | Sequence[Path], feature_set: str = "rank", jobs: int = 1,
                     scenes: range | None = None) -> RankingSet:
    """The labelled candidates of the shards in ``directory`` (a folder, or several: the k-th folder's scenes
    numbered from ``k * SCENE_BLOCK``), those of ``scenes`` when given, features recomputed (``jobs``
    processes)."""
    from stairgrasp.services.selection import feature_names, feature_set_config

    tasks, block = [], []
    for k, d in enumerate(_data_dirs(directory)):
        paths = sorted(d.glob("shard_*.npz"))
        if scenes is not None:
            wanted = {f"shard_{i:05d}.npz" for i in scenes}
            paths = [p for p in paths if p.name in wanted]
        if not paths:
            raise ValueError(f"{d}: no ranking shards")
        tasks += [(str(p), feature_set) for p in paths]
        block += [k] * len(paths)
    if jobs == 1:
        parts = [_shard_job(t) for t in tasks]
    else:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            parts = pool.map(_shard_job, tasks, chunksize=8)
    parts = [(X, h, r, {**s, "scene_id": int(s["scene"]) + b * SCENE_BLOCK}) for (X, h, r, s), b in zip(parts, block)]
    names = feature_names(feature_set_config(feature_set))
    rows = [p for p in parts if len(p[1])]
    sizes = [len(p[1]) for p in rows]
    return RankingSet(
        X=np.concatenate([p[0] for p in rows]).reshape(-1, len(names)),
        held=np.concatenate([p[1] for p in rows]), robust=np.concatenate([p[2] for p in rows]),
        scene=np.repeat([p[3]["scene_id"] for p in rows], sizes),
        cls=np.repeat([str(p[3].get("class", "?")) for p in rows], sizes),
        feature_names=tuple(names), feature_set=feature_set, summaries=[p[3] for p in parts])


def _fit(config: RankerConfig, seed: int, X: np.ndarray, y: np.ndarray) -> Any:
    """The fitted booster on rows X (n, F) and labels y (n,)."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    return HistGradientBoostingClassifier(
        max_iter=config.max_iter, learning_rate=config.learning_rate, max_leaf_nodes=config.max_leaf_nodes,
        min_samples_leaf=config.min_samples_leaf, l2_regularization=config.l2_regularization,
        max_depth=config.max_depth, early_stopping=False, random_state=seed).fit(X, y)


def _folds(y: np.ndarray, groups: np.ndarray, folds: int, seed: int):
    from sklearn.model_selection import StratifiedGroupKFold

    return StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed).split(np.zeros(len(y)), y, groups)


def fit_ranker(data: RankingSet, config: RankerConfig = RankerConfig(), seed: int = 0,
               metadata: dict | None = None) -> Any:
    """Fit the ensemble on ``data`` and freeze it (``trees.TreeModel``), with its Platt map when ``calibrate``."""
    from sklearn.linear_model import LogisticRegression

    from stairgrasp.services.selection import from_sklearn

    y = data.label(config.label)
    platt, record = (1.0, 0.0), None
    if config.calibrate:
        z = np.zeros(len(y))
        for tr, te in _folds(y, data.scene, config.folds, seed):
            z[te] = _fit(config, seed, data.X[tr], y[tr]).decision_function(data.X[te])
        fit = LogisticRegression(C=1e6, max_iter=1000).fit(z[:, None], y)
        platt = (float(fit.coef_[0, 0]), float(fit.intercept_[0]))
        record = {"method": "platt on out-of-fold raw scores", "folds": config.folds, "grouped": True,
                  "a": platt[0], "b": platt[1]}
    return from_sklearn(_fit(config, seed, data.X, y), data.feature_names, data.feature_set, platt, record, metadata)


def ranking_metrics(p: np.ndarray, y: np.ndarray, scene: np.ndarray) -> dict[str, Any]:
    """Per-scene ranking figures and classification figures of scores ``p`` (n,) against labels ``y`` (n,)
    over scenes ``scene`` (n,): top-1 and top-5 held on scenes with a held candidate (``scenes_with_held``),
    the mean per-scene AUC (scenes with both labels), the chance top-1 (the held share of those scenes), and
    accuracy, balanced accuracy, Brier, ECE and the reliability table over all candidates."""
    from sklearn.metrics import roc_auc_score

    from stairgrasp.services.selection import reliability

    top1, top5, chance, aucs = [], [], [], []
    for s in np.unique(scene):
        rows = np.nonzero(scene == s)[0]
        ys, ps = y[rows], p[rows]
        if ys.max() == 0:
            continue
        order = np.argsort(-ps, kind="stable")
        top1.append(int(ys[order[0]]))
        top5.append(int(ys[order[:5]].max()))
        chance.append(float(ys.mean()))
        if ys.min() == 0:
            aucs.append(float(roc_auc_score(ys, ps)))
    pred = p >= 0.5
    rel = reliability(p, y)
    tpr = float(pred[y == 1].mean()) if (y == 1).any() else float("nan")
    tnr = float((~pred[y == 0]).mean()) if (y == 0).any() else float("nan")
    return {
        "scenes": int(len(np.unique(scene))), "scenes_with_held": len(top1),
        "top1": float(np.mean(top1)) if top1 else float("nan"),
        "top5": float(np.mean(top5)) if top5 else float("nan"),
        "top1_chance": float(np.mean(chance)) if chance else float("nan"),
        "scene_auc": float(np.mean(aucs)) if aucs else float("nan"),
        "accuracy": float(np.mean(pred == (y == 1))), "balanced_accuracy": 0.5 * (tpr + tnr),
        "brier": float(np.mean((p - y) ** 2)), "ece": float(rel.ece),
        "reliability": {"p_mean": [float(v) for v in rel.mean_predicted],
                        "observed": [float(v) for v in rel.observed], "counts": [int(v) for v in rel.count]},
    }


def _logistic_scores(train: RankingSet, test: RankingSet, label: str, feature_set: str, seed: int) -> np.ndarray:
    from stairgrasp.services.selection import TrainConfig, feature_names_of, score, train as fit

    cols = [train.feature_names.index(n) for n in feature_names_of(feature_set)]
    model = fit(train.X[:, cols], train.label(label), seed=seed, feature_names=feature_names_of(feature_set),
                config=TrainConfig(calibrate=True), feature_set=feature_set, groups=train.scene)
    return score(model, test.X[:, cols])


def evaluate_rankings(data: RankingSet, config: RankerConfig = RankerConfig(), seed: int = 0, folds: int = 10,
                      holdout: RankingSet | None = None, logistic: tuple[str, ...] = ("seed", "full")
                      ) -> dict[str, Any]:
    """Grouped ``folds``-fold cross-validation of the ranker (and the ``logistic`` models) on ``data``, and each
    fitted on all of ``data`` judged on ``holdout``; figures per model: ``ranking_metrics`` against ``held``
    (what the bench counts) and against the model's own label, and per class top-1."""
    from stairgrasp.services.selection import score

    y = data.label(config.label)
    oof = {"trees": np.zeros(len(y)), **{k: np.zeros(len(y)) for k in logistic}}
    for tr, te in _folds(y, data.scene, folds, seed):
        train, test = data.subset(tr), data.subset(te)
        inner = RankerConfig(**{**asdict(config), "calibrate": False})
        oof["trees"][te] = score(fit_ranker(train, inner, seed), test.X)
        for k in logistic:
            oof[k][te] = _logistic_scores(train, test, config.label, k, seed)
    report: dict[str, Any] = {"folds": folds, "label": config.label, "cv": {}, "holdout": {}}
    for name, p in oof.items():
        report["cv"][name] = {"held": ranking_metrics(p, data.held, data.scene),
                              config.label: ranking_metrics(p, y, data.scene),
                              "per_class_top1": _per_class(p, data)}
    if holdout is not None and len(holdout.held):
        scores = {"trees": score(fit_ranker(data, config, seed), holdout.X),
                  **{k: _logistic_scores(data, holdout, config.label, k, seed) for k in logistic}}
        for name, p in scores.items():
            report["holdout"][name] = {"held": ranking_metrics(p, holdout.held, holdout.scene),
                                       config.label: ranking_metrics(p, holdout.label(config.label), holdout.scene),
                                       "per_class_top1": _per_class(p, holdout)}
    return report


def _per_class(p: np.ndarray, data: RankingSet) -> dict[str, dict[str, float]]:
    out = {}
    for c in np.unique(data.cls):
        rows = data.cls == c
        m = ranking_metrics(p[rows], data.held[rows], data.scene[rows])
        out[str(c)] = {"top1": m["top1"], "scenes_with_held": m["scenes_with_held"], "scenes": m["scenes"]}
    return out


def _data_digest(data: RankingSet) -> str:
    h = hashlib.sha256()
    for a in (data.X.astype(np.float32), data.held, data.robust, data.scene):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def train_ranker(data_dir: Path | Sequence[Path], out: Path, seed: int = 0, jobs: int = 1,
                 config: RankerConfig = RankerConfig(),
                 holdout_share: float = 0.15, folds: int = 10, report: TextIO | None = None,
                 evaluate: bool = True, seed_model: Path | None = None,
                 holdout_scenes: int = 24, records: Path | None = None,
                 records_weight: int = 5, ensemble_with: Sequence[Path] = ()) -> tuple[Path, dict[str, Any]]:
    """Fit the ranking model on the shards of ``data_dir`` (a folder or several) and write it to ``out``. The last
    ``holdout_share`` of each folder's scenes (by index) are held out: never fitted on, they judge the model
    (``evaluate_rankings``, beside the logistic models), and the first ``holdout_scenes`` of them are written beside the model
    (``selection.default_holdout_path``: features, labels, scenes) for the tests. With ``seed_model``, seed 001's
    19-feature logistic model fitted on the same scenes is written there too. With ``records`` (a coordinator's
    records directory) the robot's reported outcomes join the final fit (``selection.record_samples``: each
    reported request's chosen candidate, its recorded features, the latest report's label, counted
    ``records_weight`` times), not the evaluation; the file's metadata names them. With ``ensemble_with`` (tree
    model files of the same feature set, fitted on other data), the file written is the average of the model
    fitted here and those (``trees.average_models``), judged on the held-out scenes beside the model fitted here
    (``evaluation["holdout"]["ensemble"]``), its members named in the metadata with their sha256 and how they
    were made. Returns (the file, the evaluation)."""
    from stairgrasp.services.selection import TrainConfig, feature_names_of, save_model, train

    members = [_ensemble_member(Path(p)) for p in ensemble_with]
    data = load_ranking_set(data_dir, jobs=jobs)
    fit_set, held_set, cut = split_scenes(data, holdout_share, folds)
    evaluation = evaluate_rankings(fit_set, config, seed, folds, held_set) if evaluate else {}
    meta = {
        "robot": "stair2", "hand": _stair2_hand(),
        "trained_on": {"data": ",".join(d.name for d in _data_dirs(data_dir)),
                       "scenes": int(len(np.unique(fit_set.scene))),
                       "candidates": int(len(fit_set.held)), "held": int(fit_set.held.sum()),
                       "robust": int(fit_set.robust.sum()), "digest": _data_digest(fit_set), "seed": int(seed),
                       "holdout_from_scene": int(cut), "holdout_scenes": int(len(np.unique(held_set.scene)))},
        "config": asdict(config),
        "evaluation": _compact(evaluation),
        "rebuild": _rebuild(data, config),
    }
    if records is not None:
        fit_set, meta["records"] = _with_records(fit_set, records, records_weight)
    model = fit_ranker(fit_set, config, seed, meta)
    if members:
        model = _ensemble(model, members, held_set, evaluation, config.label)
    out.parent.mkdir(parents=True, exist_ok=True)
    digest = save_model(model, out)
    if len(held_set.held):
        _save_holdout(default_holdout_path(out), held_set, holdout_scenes, digest, config.label)
    if seed_model is not None:
        cols = [fit_set.feature_names.index(n) for n in feature_names_of("seed")]
        seed_meta = {**meta, "evaluation": None, "config": {"label": config.label, "logistic": "calibrated"}}
        save_model(train(fit_set.X[:, cols], fit_set.label(config.label), seed=seed,
                         feature_names=feature_names_of("seed"), config=TrainConfig(calibrate=True),
                         feature_set="seed", metadata=seed_meta, groups=fit_set.scene), seed_model)
    if report is not None:
        _print_report(evaluation, data, report)
    return out, evaluation


def _rebuild(data: RankingSet, ranker: RankerConfig = RankerConfig()) -> str:
    """The commands that make ``data`` and fit the model on it with ``ranker``'s settings (of several folders,
    the first's)."""
    config = (data.summaries[0].get("config") or {}) if data.summaries else {}
    seed = data.summaries[0].get("seed", 0) if data.summaries else 0
    extra = f" --classes {config['classes']}" if config.get("classes", "broad") != "broad" else ""
    default = RankerConfig()
    fit = "".join([f" --label {ranker.label}" if ranker.label != default.label else "",
                   f" --trees {ranker.max_iter}" if ranker.max_iter != default.max_iter else "",
                   f" --learning-rate {ranker.learning_rate:g}" if ranker.learning_rate != default.learning_rate
                   else ""])
    return (f"stairgrasp train data --out DIR --jobs 2 --scenes {len(data.summaries)} --seed {seed}{extra} && "
            f"stairgrasp train ranker --data DIR --jobs 2{fit}")


def _ensemble_member(path: Path) -> tuple[Any, dict[str, Any]]:
    """A tree model file to average with (``train_ranker``'s ``ensemble_with``) and what its metadata says of it."""
    import json

    from stairgrasp.services.selection import SelectionError, TreeModel, load_model

    try:
        model = load_model(path)
    except SelectionError as e:
        raise ValueError(f"ensemble member: {e}") from None
    if not isinstance(model, TreeModel):
        raise ValueError(f"ensemble member {path} is not a tree model (a logistic model cannot be averaged in)")
    meta = model.metadata or {}
    return model, {"file": path.name, "sha256": json.loads(path.read_text())["sha256"],
                   "trained_on": meta.get("trained_on"), **({"members": meta["members"]} if "members" in meta else {}),
                   "rebuild": meta.get("rebuild"), "evaluation_holdout": (meta.get("evaluation") or {}).get("holdout")}


def _ensemble(model: Any, members: list[tuple[Any, dict[str, Any]]], held_set: RankingSet,
              evaluation: dict[str, Any], label: str) -> Any:
    """``model`` averaged with ``members``; the held-out figures of the ensemble join ``evaluation``."""
    from stairgrasp.services.selection import average_models, score

    meta = {**(model.metadata or {}),
            "members": [{"file": "fitted here", "trained_on": (model.metadata or {}).get("trained_on")},
                        *[m[1] for m in members]]}
    meta["rebuild"] = (f"{meta['rebuild']} --ensemble-with {','.join(m[1]['file'] for m in members)} (each member "
                       "rebuilt by its own command, below)")
    ensemble = average_models([model, *[m[0] for m in members]], model.calibration, meta)
    if len(held_set.held) and evaluation:
        p = score(ensemble, held_set.X)
        evaluation.setdefault("holdout", {})["ensemble"] = {
            "held": ranking_metrics(p, held_set.held, held_set.scene),
            label: ranking_metrics(p, held_set.label(label), held_set.scene),
            "per_class_top1": _per_class(p, held_set)}
        ensemble = replace(ensemble, metadata={**meta, "evaluation": _compact(evaluation)})
    return ensemble


def split_scenes(data: RankingSet, holdout_share: float, folds: int) -> tuple[RankingSet, RankingSet, int]:
    """(the scenes fitted on, the last ``holdout_share`` of each data folder's scenes by index, the first
    held-out scene of the first folder). ``ValueError`` when the fitted scenes are too few for ``folds`` grouped
    folds of both labels."""
    held = np.zeros(len(data.scene), bool)
    first_cut = None
    for b in np.unique(data.scene // SCENE_BLOCK):
        scenes = np.unique(data.scene[data.scene // SCENE_BLOCK == b])
        n_held = int(round(len(scenes) * holdout_share))
        cut = int(scenes[len(scenes) - n_held]) if n_held else int(scenes[-1]) + 1
        held |= (data.scene // SCENE_BLOCK == b) & (data.scene >= cut)
        first_cut = cut if first_cut is None else first_cut
    fit_set = data.subset(np.nonzero(~held)[0])
    for label in LABELS:
        y = fit_set.label(label)
        for value in (0, 1):
            with_it = len(np.unique(fit_set.scene[y == value]))
            if with_it < folds:
                raise ValueError(f"{len(np.unique(data.scene))} scenes of data: {with_it} fitted scenes have a "
                                 f"{label}={value} candidate, {folds} grouped folds need at least {folds}; "
                                 f"generate more scenes")
    return fit_set, data.subset(np.nonzero(held)[0]), int(first_cut)


def _with_records(data: RankingSet, records: Path, weight: int) -> tuple[RankingSet, dict[str, Any]]:
    """``data`` and the real outcomes of ``records`` (``train_ranker``), each repeated ``weight`` times in a group
    of its own (negative scene ids); and what was used (directory, count, skipped, weight, sha256 of the sorted
    (request id, held) pairs)."""
    import json

    from stairgrasp.clients.training.selection import record_samples

    if weight < 1:
        raise ValueError(f"the records' weight must be >= 1, got {weight}")
    rows, labels, used, skipped = record_samples(records, data.feature_names)
    info = {"dir": str(records), "used": len(used), "skipped": skipped, "weight": int(weight),
            "sha256": hashlib.sha256(json.dumps(sorted(used)).encode()).hexdigest()}
    if not rows:
        return data, info
    y = np.repeat(np.array(labels, np.int64), weight)
    real = RankingSet(np.repeat(np.array(rows), weight, axis=0), y, y.copy(),
                      -1 - np.repeat(np.arange(len(rows)), weight), np.array(["real"] * len(y)), data.feature_names,
                      data.feature_set, data.summaries)
    return RankingSet(np.vstack([data.X, real.X]), np.concatenate([data.held, real.held]),
                      np.concatenate([data.robust, real.robust]), np.concatenate([data.scene, real.scene]),
                      np.concatenate([data.cls, real.cls]), data.feature_names, data.feature_set,
                      data.summaries), info


def _stair2_hand() -> str:
    from stairgrasp.clients.simloop import stair2_robot

    return str(stair2_robot().hand.name)


def _save_holdout(path: Path, held: RankingSet, n_scenes: int, model_sha256: str, label: str) -> None:
    """The first ``n_scenes`` held-out scenes' features (6 significant digits), labels (``label``; ``held``
    too), classes and scenes as JSON, in ``selection.save_holdout``'s format."""
    import json

    from stairgrasp.clients.training.selection import HOLDOUT_FORMAT

    keep = np.isin(held.scene, np.unique(held.scene)[:n_scenes])
    part = held.subset(np.nonzero(keep)[0])
    doc = {"format": HOLDOUT_FORMAT, "version": 2, "model_sha256": model_sha256, "feature_set": part.feature_set,
           "seed": int(held.summaries[0].get("seed", 0)) if held.summaries else 0, "stream": RANKING_STREAM,
           "n_scenes": int(len(np.unique(part.scene))), "feature_names": list(part.feature_names), "label": label,
           "X": [[float(f"{v:.6g}") for v in row] for row in part.X], "y": part.label(label).tolist(),
           "held": part.held.tolist(), "classes": part.cls.tolist(), "scenes": part.scene.tolist()}
    Path(path).write_text(json.dumps(doc, separators=(",", ":")) + "\n")


def _compact(evaluation: dict[str, Any]) -> dict[str, Any]:
    """The evaluation without the reliability tables (for a model file's metadata)."""
    def strip(d: Any) -> Any:
        if isinstance(d, dict):
            return {k: strip(v) for k, v in d.items() if k != "reliability"}
        if isinstance(d, float):
            return round(d, 4) if np.isfinite(d) else None
        return d
    return strip(evaluation)


def _print_report(evaluation: dict[str, Any], data: RankingSet, out: TextIO) -> None:
    print(f"ranking data: {len(np.unique(data.scene))} scenes, {len(data.held)} labelled trials, "
          f"{int(data.held.sum())} held, {int(data.robust.sum())} robust", file=out)
    if not evaluation:
        return
    print("| model | where | top-1 held | top-5 held | chance | scene AUC | accuracy | balanced | Brier | ECE |",
          file=out)
    print("|---|---|---|---|---|---|---|---|---|---|", file=out)
    for where in ("cv", "holdout"):
        for name, m in evaluation.get(where, {}).items():
            h = m["held"]
            print(f"| {name} | {where} | {h['top1']:.1%} | {h['top5']:.1%} | {h['top1_chance']:.1%} | "
                  f"{h['scene_auc']:.3f} | {h['accuracy']:.1%} | {h['balanced_accuracy']:.1%} | {h['brier']:.3f} | "
                  f"{h['ece']:.3f} |", file=out)
