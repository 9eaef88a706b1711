"""``stairgrasp train selection``: the shipped selection model, trained on simulated grasp trials.

Seed 000 section 5.4 (300 samples, 10 good + 10 bad per object, logistic regression) and section 6.2 / seed
001 section 4 (10-fold cross-validation: 85% test, 90% train accuracy, 14% false positives, 16% false
negatives). ``train_selection``:

1. generates the labelled candidates of ``n_scenes`` training scenes (``selection_data.generate_selection_dataset``)
   and balances good and bad globally (``Dataset.balanced``: the seed's set was balanced);
2. cross-validates (10 folds) the 19 features and the 22 with contact normals, and prints the table beside
   the seed's numbers;
3. trains the final model on all the balanced data with the 19 features (the seed left the contact normals
   out, seed 000 section 6.2) and saves it (``services/selection/model/selection.json`` by default);
4. generates ``n_holdout`` scenes of an independent stream (never trained on), balanced the same way, reports
   the model's accuracy on them and writes their features and labels beside the model
   (``selection_holdout.json``, used by the tests).

The model file has no metadata field (``services.selection.model.save_model``), so the CV numbers and the data
summary are in docs/training.md and in the printed report.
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
    "DEFAULT_N_SCENES",
    "HOLDOUT_STREAM",
    "SEED_CV",
    "cv_table",
    "default_holdout_path",
    "load_holdout",
    "save_holdout",
    "train_selection",
]

log = logging.getLogger(__name__)

DEFAULT_N_SCENES = 48
"""Training scenes by default: about 300 balanced samples (docs/training.md), a few minutes on 2 cores."""
DEFAULT_N_HOLDOUT = 8
HOLDOUT_STREAM = 1
SEED_CV = {"test_accuracy": 0.85, "train_accuracy": 0.90, "false_positive_rate": 0.14, "false_negative_rate": 0.16}
"""Seed 001 section 4's 10-fold cross-validation."""
HOLDOUT_FORMAT = "stairgrasp.selection.holdout"


def default_holdout_path(model_path: Path) -> Path:
    """Where the held-out set of a model file goes: ``<stem>_holdout.json`` beside it."""
    return model_path.with_name(model_path.stem + "_holdout.json")


def save_holdout(path: Path, data: Dataset, model_sha256: str) -> None:
    """Write held-out features (19 columns), labels and classes as JSON (small: about 50 samples)."""
    doc = {"format": HOLDOUT_FORMAT, "version": 1, "model_sha256": model_sha256,
           "seed": data.meta["seed"], "stream": data.meta["stream"], "n_scenes": data.meta["n_scenes"],
           "feature_names": data.meta["feature_names"],
           "X": np.round(data.X, 9).tolist(), "y": data.y.tolist(), "classes": data.object_classes.tolist()}
    Path(path).write_text(json.dumps(doc, separators=(",", ":")) + "\n")


def load_holdout(path: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(X (n, 19), y (n,), the document) from ``save_holdout``'s file."""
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


def _summary(name: str, full: Dataset, balanced: Dataset) -> str:
    scenes = full.meta["scenes"]
    lines = [f"{name}: {full.meta['n_scenes']} scenes (seed {full.meta['seed']}, stream {full.meta['stream']}), "
             f"{sum(s['trials'] for s in scenes)} simulated trials "
             f"({sum(s['unreachable_pregrasp'] for s in scenes)} candidates with an unreachable pre-grasp skipped); "
             f"labelled {len(full)} ({int(full.y.sum())} good), balanced {len(balanced)} "
             f"({int(balanced.y.sum())} good)"]
    for c, (g, b) in full.class_counts().items():
        gb, bb = balanced.class_counts()[c]
        n = sum(1 for s in scenes if s["class"] == c)
        lines.append(f"  {c:<6} {n:>3} objects: {g:>3} good {b:>3} bad labelled -> {gb:>3} good {bb:>3} bad kept")
    return "\n".join(lines)


def train_selection(out: Path | None = None, seed: int = 0, n_scenes: int | None = None, jobs: int = 1,
                    report: TextIO = sys.stdout, *, n_holdout: int = DEFAULT_N_HOLDOUT,
                    holdout_out: Path | None = None, config: DatasetConfig = DatasetConfig()) -> Path:
    """Generate, cross-validate, train and save the selection model (module docstring). Returns the model
    path. ``report`` receives the CV table, the data summary and the held-out accuracy; ``n_holdout = 0``
    skips the held-out set."""
    from stairgrasp.services.selection import FEATURE_NAMES, cross_validate, save_model, score, train
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    out = Path(out) if out is not None else SHIPPED_MODEL_PATH
    n_scenes = DEFAULT_N_SCENES if n_scenes is None else int(n_scenes)
    t0 = time.perf_counter()
    full = generate_selection_dataset(seed, n_scenes, jobs, config)
    data = full.balanced(seed)
    t_gen = time.perf_counter() - t0
    print(_summary("training data", full, data), file=report)
    print(f"generated in {t_gen:.0f} s with {jobs} job(s)", file=report)
    cv = {"19 features": cross_validate(data.X, data.y, folds=10, seed=seed),
          "22 (with contact normals)": cross_validate(data.X_cn, data.y, folds=10, seed=seed)}
    print("\n10-fold cross-validation (balanced data):", file=report)
    print(cv_table(cv), file=report)
    model = train(data.X, data.y, seed=seed, feature_names=FEATURE_NAMES)
    out.parent.mkdir(parents=True, exist_ok=True)
    digest = save_model(model, out)
    print(f"\nfinal model: 19 features, trained on all {len(data)} balanced samples -> {out}", file=report)
    if n_holdout > 0:
        t1 = time.perf_counter()
        held_full = generate_selection_dataset(seed, n_holdout, jobs, config, stream=HOLDOUT_STREAM)
        held = held_full.balanced(seed)
        print("\n" + _summary("held-out data", held_full, held), file=report)
        if len(held):
            acc = float(np.mean((score(model, held.X) >= 0.5) == held.y))
            print(f"held-out accuracy of the final model: {acc:.1%} on {len(held)} samples "
                  f"(chance {max(held.y.mean(), 1 - held.y.mean()):.1%}), {time.perf_counter() - t1:.0f} s",
                  file=report)
        path = holdout_out if holdout_out is not None else default_holdout_path(out)
        save_holdout(path, held, digest)
        print(f"held-out features and labels -> {path}", file=report)
    log.info("selection model written to %s in %.0f s", out, time.perf_counter() - t0)
    return out
