"""``stairgrasp train selection``: the shipped selection model, trained on simulated grasp trials.

Seed 000 section 5.4 (300 samples, 10 good + 10 bad per object, logistic regression) and section 6.2 / seed
001 section 4 (10-fold cross-validation: 85% test, 90% train accuracy, 14% false positives, 16% false
negatives). ``train_selection``:

1. generates the labelled candidates of ``n_scenes`` training scenes of the procedural training distribution
   (``selection_data.generate_selection_dataset``, ``shapes.TRAINING_SHAPES``), every labelled trial kept (no
   balancing: the labels are the search's candidates as they come, so P(good) can mean their frequency), and
   ``n_holdout`` scenes of an independent stream (never trained on);
2. for the ``seed`` (19 features) and ``full`` (36) models: calibrated logistic regression
   (``TrainConfig(calibrate=True)``: C chosen by inner-CV log loss, Platt map on out-of-fold values), nested
   10-fold CV with folds grouped by scene (a scene's candidates share its object and cloud; split across folds
   they would test on near copies of the training samples) (accuracy, balanced accuracy, Brier), the final
   model on all the data, and its held-out accuracy, balanced accuracy, Brier, AUC, reliability and
   within-scene top-1 (``scene_top1``: what selection does); prints the table;
3. saves the ``--model`` one (``full`` by default, docs/training.md says why), with its CV and held-out numbers
   as the file's metadata, to ``services/selection/model/selection.json`` by default;
4. writes the held-out features (of that model's set) and labels beside it (``selection_holdout.json``, used
   by the tests).

With ``records`` (``--from-records DIR``) the robot's real outcomes join the simulated samples
(``records_dataset``): every record a client reported an outcome for (``report_outcome``; the latest report
counts) gives its chosen candidate's features, as the selection service computed them for that request (the
record's Scores), labelled by the report; each real sample counts ``records_weight`` times (it is repeated, in
its own group, so cross-validation keeps its copies in one fold): one real trial is worth more than one
simulated trial, being the robot itself, and there are far fewer. Records scored with a feature set that lacks
the model's features are skipped and counted; a larger set gives the model's columns (the ranking model's
``rank`` set holds the ``full`` 36). The model file's metadata names the records (directory,
count, and the sha256 of the sorted (request id, held) pairs), so its hash says which records it came from.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from .selection_data import Dataset, DatasetConfig, generate_selection_dataset

__all__ = [
    "DEFAULT_N_HOLDOUT",
    "DEFAULT_MODEL",
    "DEFAULT_N_SCENES",
    "HOLDOUT_STREAM",
    "MODELS",
    "evaluate_models",
    "fit_and_save",
    "holdout_metrics",
    "report_table",
    "scene_top1",
    "SEED_CV",
    "cv_table",
    "dataset",
    "dataset_path",
    "default_holdout_path",
    "default_model_path",
    "load_holdout",
    "save_holdout",
    "train_selection",
]

log = logging.getLogger(__name__)

DEFAULT_N_SCENES = 200
"""Training scenes by default (docs/training.md: about 4000 labelled trials)."""
DEFAULT_N_HOLDOUT = 40
DEFAULT_MODEL = "full"
"""The model ``train selection`` ships by default (docs/training.md: chosen by the held-out results)."""
HOLDOUT_STREAM = 1
SEED_CV = {"test_accuracy": 0.85, "train_accuracy": 0.90, "false_positive_rate": 0.14, "false_negative_rate": 0.16}
"""Seed 001 section 4's 10-fold cross-validation."""
HOLDOUT_FORMAT = "stairgrasp.selection.holdout"


def default_holdout_path(model_path: Path) -> Path:
    """Where the held-out set of a model file goes: ``<stem>_holdout.json`` beside it."""
    return model_path.with_name(model_path.stem + "_holdout.json")


def save_holdout(path: Path, data: Dataset, model_sha256: str, feature_set: str = "seed") -> None:
    """Write held-out features (the model's feature set, 6 significant digits), labels, classes and scenes as
    JSON (small)."""
    from stairgrasp.services.selection import feature_names_of

    doc = {"format": HOLDOUT_FORMAT, "version": 2, "model_sha256": model_sha256, "feature_set": feature_set,
           "seed": data.meta["seed"], "stream": data.meta["stream"], "n_scenes": data.meta["n_scenes"],
           "feature_names": list(feature_names_of(feature_set)),
           "X": [[float(f"{v:.6g}") for v in row] for row in data.features(feature_set)], "y": data.y.tolist(),
           "classes": data.object_classes.tolist(), "scenes": data.scene_ids.tolist()}
    Path(path).write_text(json.dumps(doc, separators=(",", ":")) + "\n")


def load_holdout(path: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(X (n, F), y (n,), the document) from ``save_holdout``'s file."""
    doc = json.loads(Path(path).read_text())
    if doc.get("format") != HOLDOUT_FORMAT:
        raise ValueError(f"{path} is not a selection held-out file (format {doc.get('format')!r})")
    return np.asarray(doc["X"], dtype=float), np.asarray(doc["y"], dtype=np.int64), doc


def cv_table(rows: dict[str, object]) -> str:
    """A fixed-width table of ``CrossValidation`` results (name -> result) beside the seed's numbers."""
    head = f"{'features':<28}{'test acc':>10}{'train acc':>11}{'FP rate':>9}{'FN rate':>9}"
    lines = [head, "-" * len(head)]
    for name, cv in rows.items():
        lines.append(f"{name:<28}{cv.test_accuracy:>10.1%}{cv.train_accuracy:>11.1%}"  # type: ignore[attr-defined]
                     f"{cv.false_positive_rate:>9.1%}{cv.false_negative_rate:>9.1%}")  # type: ignore[attr-defined]
    s = SEED_CV
    lines.append(f"{'seed 001 (19 features)':<28}{s['test_accuracy']:>10.0%}{s['train_accuracy']:>11.0%}"
                 f"{s['false_positive_rate']:>9.0%}{s['false_negative_rate']:>9.0%}")
    return "\n".join(lines)


def _summary(name: str, full: Dataset, balanced: Dataset | None = None) -> str:
    scenes = full.meta["scenes"]
    lines = [f"{name}: {full.meta['n_scenes']} scenes (seed {full.meta['seed']}, stream {full.meta['stream']}), "
             f"{sum(s['trials'] for s in scenes)} simulated trials "
             f"({sum(s['unreachable_pregrasp'] for s in scenes)} candidates with an unreachable pre-grasp skipped); "
             f"labelled {len(full)} ({int(full.y.sum())} good)"
             + (f", balanced {len(balanced)} ({int(balanced.y.sum())} good)" if balanced is not None else "")]
    for c, (g, b) in full.class_counts().items():
        n = sum(1 for s in scenes if s["class"] == c)
        lines.append(f"  {c:<9} {n:>3} objects: {g:>3} good {b:>3} bad labelled")
    return "\n".join(lines)


MODELS: tuple[str, ...] = ("seed", "full")
"""The models ``train selection --model`` builds: ``seed`` = seed 001's 19 features, ``full`` = 22 + the object
features (``services/selection/object_features.py``); both calibrated (``TrainConfig(calibrate=True)``)."""

def _calibrated() -> object:
    from stairgrasp.services.selection import TrainConfig

    return TrainConfig(calibrate=True)


def scene_top1(p_good: np.ndarray, y: np.ndarray, groups: np.ndarray) -> tuple[float, float, int]:
    """How the model ranks within a scene, which is what selection does: over the scenes with both a good and
    a bad label, the share whose highest-P(good) labelled candidate held, the share a random pick would hold
    (the scenes' mean good rate), and the number of such scenes."""
    hit, chance = [], []
    for g in np.unique(groups):
        mine = groups == g
        if 0 < y[mine].sum() < mine.sum():
            hit.append(float(y[mine][np.argmax(p_good[mine])]))
            chance.append(float(y[mine].mean()))
    return (float(np.mean(hit)) if hit else float("nan"), float(np.mean(chance)) if chance else float("nan"),
            len(hit))


def holdout_metrics(p_good: np.ndarray, y: np.ndarray, bins: int = 10,
                    groups: np.ndarray | None = None) -> dict[str, object]:
    """Accuracy (threshold 0.5), balanced accuracy, Brier score, ROC AUC and the reliability table of
    probabilities (n,) on labels (n,); with ``groups`` (n,) (the scenes) also ``scene_top1`` as ``top1``,
    ``top1_chance`` and ``top1_scenes``."""
    from stairgrasp.services.selection import brier_score, reliability

    p_good, y = np.asarray(p_good, float), np.asarray(y, int)
    top1 = scene_top1(p_good, y, np.asarray(groups)) if groups is not None else (float("nan"),) * 2 + (0,)
    pred = p_good >= 0.5
    tpr = float(np.mean(pred[y == 1])) if np.any(y == 1) else float("nan")
    tnr = float(np.mean(~pred[y == 0])) if np.any(y == 0) else float("nan")
    rel = reliability(p_good, y, bins)
    pos, neg = p_good[y == 1], p_good[y == 0]
    auc = float(np.mean((pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :]))) \
        if len(pos) and len(neg) else float("nan")
    return {"samples": int(len(y)), "good": int(y.sum()), "accuracy": float(np.mean(pred == y)),
            "balanced_accuracy": 0.5 * (tpr + tnr), "majority_rate": float(max(y.mean(), 1 - y.mean())),
            "brier": brier_score(p_good, y), "brier_constant": float(y.mean() * (1 - y.mean())),
            "auc": auc, "mean_p_good": float(p_good.mean()), "good_rate": float(y.mean()),
            "top1": top1[0], "top1_chance": top1[1], "top1_scenes": int(top1[2]),
            "reliability": {"edges": rel.edges.tolist(), "count": rel.count.tolist(),
                            "mean_predicted": [None if np.isnan(v) else float(v) for v in rel.mean_predicted],
                            "observed": [None if np.isnan(v) else float(v) for v in rel.observed],
                            "ece": rel.ece}}


def _cv_dict(cv: object) -> dict[str, object]:
    return {k: float(getattr(cv, k)) for k in ("test_accuracy", "train_accuracy", "false_positive_rate",
                                               "false_negative_rate", "brier", "balanced_accuracy")} | {
        "folds": int(cv.folds), "fold_test_accuracy": [float(a) for a in cv.fold_test_accuracy]}  # type: ignore


def evaluate_models(data: Dataset, held: Dataset | None, seed: int = 0, folds: int = 10,
                    models: tuple[str, ...] = MODELS) -> dict[str, dict[str, object]]:
    """For each feature set of ``models``: calibrated 10-fold CV on ``data`` (nested: every fold picks its C and
    Platt map), the final model on all of ``data``, and its metrics on ``held`` (None: skipped). Returns name ->
    {"cv", "cv_oof" (out-of-fold metrics incl. reliability), "model" (SelectionModel), "holdout",
    "holdout_p_good"}."""
    from stairgrasp.services.selection import cross_validate, feature_names_of, score, train
    from stairgrasp.services.selection.model import max_folds

    out: dict[str, dict[str, object]] = {}
    config = _calibrated()
    groups = data.scene_ids  # folds by scene: a fold is tested on objects it never saw
    k = max_folds(data.y, groups, folds)
    for name in models:
        X = data.features(name)
        entry: dict[str, object] = {}
        if k >= 2:
            cv = cross_validate(X, data.y, folds=k, seed=seed, config=config, groups=groups)  # type: ignore
            entry["cv"] = _cv_dict(cv)
            entry["cv_oof"] = holdout_metrics(cv.oof_p_good, data.y, groups=groups)
        model = train(X, data.y, seed=seed, feature_names=feature_names_of(name), config=config,  # type: ignore
                      feature_set=name, groups=groups)
        entry["model"] = model
        if held is not None and len(held):
            p = score(model, held.features(name))
            entry["holdout"] = holdout_metrics(p, held.y, groups=held.scene_ids)
            entry["holdout_p_good"] = p
        out[name] = entry
    return out


def report_table(results: dict[str, dict[str, object]]) -> str:
    """The CV / held-out table of ``evaluate_models``'s results."""
    head = (f"{'model':<8}{'CV acc':>8}{'CV bal':>8}{'CV Brier':>9}{'held acc':>9}{'held bal':>9}"
            f"{'held Brier':>11}{'held AUC':>9}{'held ECE':>9}{'held top-1 (chance)':>21}")
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        cv, h = r.get("cv") or {}, r.get("holdout") or {}

        def f(d: dict, key: str, fmt: str) -> str:
            v = d.get(key)
            return format(v, fmt) if isinstance(v, float) and np.isfinite(v) else "-"
        lines.append(f"{name:<8}{f(cv, 'test_accuracy', '.1%'):>8}{f(cv, 'balanced_accuracy', '.1%'):>8}"
                     f"{f(cv, 'brier', '.3f'):>9}{f(h, 'accuracy', '.1%'):>9}{f(h, 'balanced_accuracy', '.1%'):>9}"
                     f"{f(h, 'brier', '.3f'):>11}{f(h, 'auc', '.3f'):>9}"
                     f"{f(h.get('reliability', {}), 'ece', '.3f'):>9}"  # type: ignore[arg-type]
                     f"{f(h, 'top1', '.0%') + ' (' + f(h, 'top1_chance', '.0%') + ')':>21}")
    return "\n".join(lines)


def _finite_or_none(v: object) -> object:
    """A metric as JSON takes it: NaN (e.g. a top-1 with no scene to rank) -> None."""
    return None if isinstance(v, float) and not np.isfinite(v) else v


def record_samples(records: Path, names: tuple[str, ...]) -> tuple[list[np.ndarray], list[int], list[tuple[str, bool]],
                                                                    dict[str, int]]:
    """Every record of ``records`` with a reported outcome: its chosen candidate's features in the columns
    ``names`` (as the selection service computed them for the request), the latest report's label, the (id,
    held) pairs used, and the count of records skipped by reason (no scored choice; a feature set without
    ``names``)."""
    from stairgrasp.services.records import RecordStore

    rows, labels, used, skipped = [], [], [], {}
    with RecordStore(records, readonly=True) as store:
        for rid in store.with_outcomes():
            record = store.get(rid)
            scores, chosen = record.part("score"), record.summary.chosen
            reason = None
            if scores is None or chosen is None:
                reason = "no scored choice"
            elif not set(names) <= set(scores.feature_names):
                reason = "another feature set"
            if reason is not None:
                skipped[reason] = skipped.get(reason, 0) + 1
                continue
            cols = [list(scores.feature_names).index(n) for n in names]  # a larger set holds them
            rows.append(np.asarray(scores.features[chosen], np.float64)[cols])
            labels.append(int(record.outcomes[-1].held))
            used.append((rid, bool(record.outcomes[-1].held)))
    return rows, labels, used, skipped


def records_dataset(records: Path, feature_set: str = DEFAULT_MODEL, weight: int = 5
                    ) -> tuple[Dataset | None, dict[str, object]]:
    """The real samples of a records directory (module docstring) and what was used: (dataset or None when no
    record has a usable outcome, {"dir", "used", "skipped", "weight", "sha256"})."""
    import hashlib

    from stairgrasp.services.selection.model import feature_names_of

    if weight < 1:
        raise ValueError(f"the records' weight must be >= 1, got {weight}")
    names = {k: feature_names_of(k) for k in MODELS + ("seed+cn",)}
    rows, labels, used, skipped = record_samples(records, names[feature_set])
    info: dict[str, object] = {"dir": str(records), "used": len(used), "skipped": skipped, "weight": int(weight),
                               "sha256": hashlib.sha256(json.dumps(sorted(used)).encode()).hexdigest()}
    if not rows:
        return None, info
    X_full = np.repeat(np.array(rows), weight, axis=0)
    columns = {n: i for i, n in enumerate(names[feature_set])}
    pick = lambda k: X_full[:, [columns[n] for n in names[k]]] if set(names[k]) <= set(columns) else None  # noqa
    ids = -1 - np.repeat(np.arange(len(rows)), weight)  # negative: apart from every simulated scene
    y = np.repeat(np.array(labels, np.int64), weight)
    X, X_cn = pick("seed"), pick("seed+cn")
    if X is None or X_cn is None:
        raise ValueError(f"feature set {feature_set!r} does not contain the seed features")
    data = Dataset(X, X_cn, y, ids, ids.copy(), np.array(["real"] * len(y)), {"records": info},
                   X_full if feature_set == "full" else None)
    return data, info


def _merged(sim: Dataset, real: Dataset, info: dict[str, object]) -> Dataset:
    X_full = None if sim.X_full is None or real.X_full is None else np.vstack([sim.X_full, real.X_full])
    meta = {**sim.meta, "records": info}
    return Dataset(np.vstack([sim.X, real.X]), np.vstack([sim.X_cn, real.X_cn]), np.concatenate([sim.y, real.y]),
                   np.concatenate([sim.object_ids, real.object_ids]), np.concatenate([sim.scene_ids, real.scene_ids]),
                   np.concatenate([sim.object_classes, real.object_classes]), meta, X_full)


def fit_and_save(full: Dataset, held_full: Dataset | None, out: Path, seed: int, model: str, report: TextIO,
                 holdout_out: Path | None = None) -> dict[str, dict[str, object]]:
    """Steps 2-4 of the module docstring on generated data: evaluate both models, save ``model``'s (its file
    carries the CV and held-out numbers as metadata) and its held-out set. Returns ``evaluate_models``'s
    results."""
    from stairgrasp.services.selection import save_model, train

    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    results = evaluate_models(full, held_full, seed)
    print("\ncalibrated logistic models, 10-fold CV on the training data and the held-out scenes:", file=report)
    print(report_table(results), file=report)
    chosen = results[model]
    robot = str(full.meta["config"].get("robot", "stair2"))
    meta = {"seed": int(seed), "robot": robot, "hand": _hand_of(robot), "n_scenes": int(full.meta["n_scenes"]),
            "samples": int(len(full)),
            "good": int(full.y.sum()), "trials": int(sum(s["trials"] for s in full.meta["scenes"])),
            "classes": list(full.meta["config"]["classes"]),
            "cv": chosen.get("cv"),
            "holdout": {k: _finite_or_none(v) for k, v in (chosen.get("holdout") or {}).items()
                        if k != "reliability"} or None}
    if "records" in full.meta:
        meta["records"] = full.meta["records"]
    final = train(full.features(model), full.y, seed=seed, feature_names=chosen["model"].feature_names,  # type: ignore
                  config=_calibrated(), feature_set=model, metadata=meta, groups=full.scene_ids)  # type: ignore
    out.parent.mkdir(parents=True, exist_ok=True)
    digest = save_model(final, out)
    print(f"\nfinal model: {model} ({len(final.feature_names)} features), trained on all {len(full)} samples, "
          f"C = {final.calibration['C'] if final.calibration else '-'}, Platt (a, b) = "
          f"{(round(final.calibration['a'], 3), round(final.calibration['b'], 3)) if final.calibration else '-'}"
          f" -> {out}", file=report)
    if held_full is not None:
        path = holdout_out if holdout_out is not None else default_holdout_path(out)
        save_holdout(path, held_full, digest, model)
        print(f"held-out features and labels -> {path}", file=report)
    return results


def _hand_of(robot: str) -> str:
    """The hand model's name of a built-in robot (the selection service matches a model to a request's robot
    by it)."""
    from stairgrasp.clients.wiring import builtin_robots
    from stairgrasp.services.robots import RobotCache

    return RobotCache(builtin=builtin_robots).get(robot).hand.name


def default_model_path(robot: str) -> Path:
    """Where ``train selection --robot ROBOT`` writes by default: STAIR 2's logistic model beside the service's
    default (``model/logistic.json``: since issue #28 the default, ``selection.json``, is the ranking model that
    ``train ranker`` writes, and a logistic run must not replace it); another robot's is its hand's model
    (``model/hands/<hand name>.json``), which the service uses for that hand."""
    from stairgrasp.services.selection.service import HAND_MODELS_DIR, SHIPPED_MODEL_PATH

    return SHIPPED_MODEL_PATH.with_name("logistic.json") if robot == "stair2" else \
        HAND_MODELS_DIR / f"{_hand_of(robot)}.json"


def dataset_path(data_dir: Path, seed: int, n_scenes: int, config: DatasetConfig, stream: int) -> Path:
    """The cache file of one generated dataset: its name carries the seed, stream, scene count and a digest of
    the configuration (a change of any gives another file)."""
    import dataclasses
    import hashlib

    digest = hashlib.sha256(json.dumps(dataclasses.asdict(config), sort_keys=True).encode()).hexdigest()[:12]
    return Path(data_dir) / f"selection_s{int(seed)}_t{int(stream)}_n{int(n_scenes)}_{digest}.npz"


def dataset(seed: int, n_scenes: int, jobs: int, config: DatasetConfig, stream: int, data_dir: Path | None,
             report: TextIO) -> Dataset:
    """The generated dataset of (seed, n_scenes, config, stream): loaded from ``data_dir`` when a run kept it
    there (``dataset_path``), else simulated (``generate_selection_dataset``) and, with ``data_dir``, kept."""
    from .selection_data import load_dataset, save_dataset

    path = None if data_dir is None else dataset_path(data_dir, seed, n_scenes, config, stream)
    if path is not None and path.is_file():
        print(f"loading {path}", file=report)
        return load_dataset(path)
    data = generate_selection_dataset(seed, n_scenes, jobs, config, stream=stream)
    if path is not None:
        save_dataset(data, path)
        print(f"dataset -> {path}", file=report)
    return data


def train_selection(out: Path | None = None, seed: int = 0, n_scenes: int | None = None, jobs: int = 1,
                    report: TextIO = sys.stdout, *, n_holdout: int = DEFAULT_N_HOLDOUT,
                    holdout_out: Path | None = None, config: DatasetConfig = DatasetConfig(),
                    model: str = DEFAULT_MODEL, data_dir: Path | None = None, records: Path | None = None,
                    records_weight: int = 5) -> Path:
    """Generate, cross-validate, train and save the selection model (module docstring). Returns the model
    path. ``report`` receives the data summary, the CV / held-out table of both models; ``n_holdout = 0``
    skips the held-out set. ``data_dir``: generated datasets are kept there (``dataset_path``) and a later run
    with the same seed, scene count, configuration and stream loads them instead of simulating again."""
    out = Path(out) if out is not None else default_model_path(config.robot)
    n_scenes = DEFAULT_N_SCENES if n_scenes is None else int(n_scenes)
    t0 = time.perf_counter()
    full = dataset(seed, n_scenes, jobs, config, 0, data_dir, report)
    print(_summary("training data", full), file=report)
    if records is not None:
        real, info = records_dataset(records, model, records_weight)
        print(f"records {records}: {info['used']} real outcomes (x{records_weight}), skipped {info['skipped']}",
              file=report)
        if real is not None:
            full = _merged(full, real, info)
    print(f"ready in {time.perf_counter() - t0:.0f} s with {jobs} job(s)", file=report)
    held_full = None
    if n_holdout > 0:
        held_full = dataset(seed, n_holdout, jobs, config, HOLDOUT_STREAM, data_dir, report)
        print("\n" + _summary("held-out data", held_full), file=report)
    fit_and_save(full, held_full, out, seed, model, report, holdout_out)
    log.info("selection model written to %s in %.0f s", out, time.perf_counter() - t0)
    return out
