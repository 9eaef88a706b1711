"""``bench selection-cv``: the 10-fold cross-validation of the selection model (seed 000 section 6.2; seed 001
section 4) exactly as ``stairgrasp train selection`` runs it (``clients/training/selection.py``): the training
data generator (``clients/training/selection_data.py``), balanced (``Dataset.balanced``), then ``services/selection/model
.cross_validate``, for the 19 features and for the 22 with contact normals. ``--trials N`` = N training scenes
(default: training's ``DEFAULT_N_SCENES``); fewer than 8 scenes use a shorter trial budget per object (20
trials) for CI.

Beside the seed's protocol (balanced data, the legacy ``cv`` / ``cv_contact_normals`` keys and table), the two
calibrated models of ``train selection`` (``seed``: 19 features, ``full``: 36) on every labelled sample, as
``clients/training/selection.evaluate_models`` computes them: nested 10-fold CV (accuracy, balanced accuracy,
Brier; folds grouped by scene) and, on held-out scenes of another seed stream (``HOLDOUT_STREAM``; 40 scenes, 2
below 8 training scenes), accuracy, balanced accuracy, Brier, AUC, within-scene top-1 and the reliability table
(``models`` in the JSON), and
``<out>/selection-cv-reliability.png``: predicted against observed P(good) on the held-out scenes. ``--data DIR``
keeps and reuses the generated datasets (``train selection --data``: the same files)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from .common import BenchOptions, SuiteOption
from .report import pct, write_outputs

__all__ = ["OPTIONS", "run", "SEED_CV"]

OPTIONS = (SuiteOption("--data", str, "", "keep the generated datasets in this folder and reuse them (as "
                                          "`train selection --data`); empty: generate every time"),
           SuiteOption("--ranking-data", str, "", "judge the ranking model instead, on the shards of "
                                                  "`stairgrasp train data` in this folder (or several, comma-separated; as `train ranker`)"),
           SuiteOption("--label", str, "robust", "with --ranking-data: the label the models learn (held, robust)"))

log = logging.getLogger(__name__)

FOLDS = 10  # seed 000 section 6.2
# seed 001 section 4: 85% test, 90% train, 14% false positives, 16% false negatives; seed 000 section 6.2: 85% test
SEED_CV = {"test_accuracy": 0.85, "train_accuracy": 0.90, "false_positive_rate": 0.14, "false_negative_rate": 0.16}


def _shipped_cv() -> dict[str, Any] | None:
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    try:
        data = json.loads(Path(SHIPPED_MODEL_PATH).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    meta = data.get("metadata") or {}
    return meta.get("cv") or meta.get("cross_validation") if isinstance(meta, dict) else None


def _cv_dict(r: Any) -> dict[str, Any]:
    return {"folds": r.folds, "test_accuracy": r.test_accuracy, "train_accuracy": r.train_accuracy,
            "false_positive_rate": r.false_positive_rate, "false_negative_rate": r.false_negative_rate,
            "fold_test_accuracy": [float(a) for a in r.fold_test_accuracy]}


def run(options: BenchOptions) -> dict[str, Any]:
    import io

    if options.param("ranking_data"):
        return _run_ranking(options, [Path(d) for d in str(options.param("ranking_data")).split(",")])
    from stairgrasp.clients.training.selection import (DEFAULT_N_HOLDOUT, DEFAULT_N_SCENES, HOLDOUT_STREAM,
                                                       dataset, evaluate_models)
    from stairgrasp.clients.training.selection_data import DatasetConfig
    from stairgrasp.services.selection.model import SelectionError, cross_validate

    n = options.trials or DEFAULT_N_SCENES
    config = DatasetConfig() if n >= 8 else DatasetConfig(max_trials=20, max_attempts=80)
    data_dir = Path(options.param("data")) if options.param("data") else None
    full = dataset(options.seed, n, options.jobs, config, 0, data_dir, io.StringIO())
    held = dataset(options.seed, DEFAULT_N_HOLDOUT if n >= 8 else 2, options.jobs, config, HOLDOUT_STREAM,
                   data_dir, io.StringIO())
    models: dict[str, Any] = {}
    if np.bincount(full.y, minlength=2).min() >= 2:
        for name, r in evaluate_models(full, held, seed=options.seed).items():
            models[name] = {k: v for k, v in r.items() if k not in ("model", "holdout_p_good")}
            models[name]["calibration"] = r["model"].calibration
    ds = full.balanced(options.seed)
    counts = np.bincount(ds.y, minlength=2)
    folds = int(min(FOLDS, counts.min()))
    cv: dict[str, Any] | None = None
    cv_cn: dict[str, Any] | None = None
    reason = ""
    if folds >= 2:
        try:
            cv = _cv_dict(cross_validate(ds.X, ds.y, folds=folds, seed=options.seed))
            cv_cn = _cv_dict(cross_validate(ds.X_cn, ds.y, folds=folds, seed=options.seed))
        except SelectionError as e:
            reason = str(e)
    else:
        reason = f"{int(counts[1])} good and {int(counts[0])} bad samples: too few for 2 folds"
    per_class = {c: {"good": g, "bad": b, "success_rate": g / (g + b) if g + b else None}
                 for c, (g, b) in full.class_counts().items()}
    rows = ["| | 19 features | 22 with contact normals | seed 001 section 4 |", "|---|---|---|---|"]
    for k, label in (("test_accuracy", "test accuracy"), ("train_accuracy", "train accuracy"),
                     ("false_positive_rate", "false positives (of bad)"),
                     ("false_negative_rate", "false negatives (of good)")):
        rows.append(f"| {label} | {pct(cv[k]) if cv else '-'} | {pct(cv_cn[k]) if cv_cn else '-'} | "
                    f"{pct(SEED_CV[k])} |")
    shipped = _shipped_cv()
    md = (f"## selection-cv ({cv['folds'] if cv else folds}-fold, {n} scenes, {len(ds)} balanced samples: "
          f"{int(counts[1])} good / {int(counts[0])} bad, seed {options.seed})\n\n" + "\n".join(rows)
          + "\n\nLabelled samples by class before balancing (good / bad): "
          + ", ".join(f"{c} {v['good']} / {v['bad']}" for c, v in per_class.items())
          + (f".\n\nNo CV: {reason}.\n" if cv is None else ".\n")
          + (f"The shipped model's own CV (its metadata): {shipped}.\n" if shipped else "")
          + "Goal on this simulator: test accuracy >= 90%.\n"
          + _models_markdown(models, len(full), int(full.y.sum()), len(held), int(held.y.sum())))
    result = {"trials": n, "samples": len(ds), "cv": cv, "cv_contact_normals": cv_cn,
              "success_rate": cv["test_accuracy"] if cv else None,
              "lift_rate": None, "per_object": per_class, "per_class": per_class,
              "latency_ms": {"p50": None, "p90": None}, "shipped_model_cv": shipped,
              "scenes": ds.meta["scenes"], "markdown": md, "strategy": "comparative",
              "models": models, "brier": {k: (v.get("holdout") or {}).get("brier") for k, v in models.items()},
              "holdout_scenes": held.meta["n_scenes"]}
    write_outputs(options, result, per_class, "selection data: share of good labels by class")
    out = Path(options.out_dir) if options.out_dir else Path("bench-results") / options.suite
    png = plot_reliability(models, out / "selection-cv-reliability.png")
    result["files"]["reliability_plot"] = str(png) if png else None
    return result


def _run_ranking(options: BenchOptions, directory: list[Path]) -> dict[str, Any]:
    """The ranking model on the shards of ``directory`` (one folder or several): the scenes split as ``train
    ranker`` splits them (the last 15% of each folder held out), grouped 10-fold CV of the trees and of the logistic ``seed`` and ``full`` models on the
    rest, each then fitted on it and judged on the held-out scenes (``ranker.evaluate_rankings``): top-1 and
    top-5 held on scenes with a held candidate, per-scene AUC, accuracy, Brier, ECE, reliability."""
    from stairgrasp.clients.training.ranker import RankerConfig, evaluate_rankings, load_ranking_set, split_scenes

    data = load_ranking_set(directory, jobs=options.jobs)
    scenes = np.unique(data.scene)
    fit_set, held, cut = split_scenes(data, 0.15, FOLDS)
    config = RankerConfig(label=str(options.param("label")))
    ev = evaluate_rankings(fit_set, config, seed=options.seed, folds=FOLDS, holdout=held)
    rows = ["| model | where | top-1 held (scenes with one) | top-5 held | chance | scene AUC | accuracy | "
            "balanced | Brier | ECE |", "|---|---|---|---|---|---|---|---|---|---|"]
    for where in ("cv", "holdout"):
        for name, m in ev[where].items():
            h = m["held"]
            rows.append(f"| {name} | {where} | {pct(h['top1'])} ({h['scenes_with_held']}) | {pct(h['top5'])} | "
                        f"{pct(h['top1_chance'])} | {h['scene_auc']:.3f} | {pct(h['accuracy'])} | "
                        f"{pct(h['balanced_accuracy'])} | {h['brier']:.3f} | {h['ece']:.3f} |")
    trees = ev["holdout"].get("trees", ev["cv"]["trees"])
    per_class = {c: {"success_rate": v["top1"], "scenes": v["scenes"], "scenes_with_held": v["scenes_with_held"]}
                 for c, v in trees["per_class_top1"].items()}
    where = ",".join(d.name for d in directory)
    md = (f"## selection-cv: the ranking model ({len(scenes)} scenes of {where}, {len(data.held)} labelled "
          f"trials, {int(data.held.sum())} held, {int(data.robust.sum())} robust; learns '{config.label}'; scenes "
          f"from {int(cut)} held out)\n\n" + "\n".join(rows)
          + "\n\nTop-1: of the candidates a scene's trials tried, the model's best one held (over the scenes where one "
            "did); judged against `held` (what the benchmarks count). CV folds are grouped by scene.\n")
    models = {name: {"holdout": {"brier": m["held"]["brier"],
                                 "reliability": {"mean_predicted": m["held"]["reliability"]["p_mean"],
                                                 "observed": m["held"]["reliability"]["observed"],
                                                 "count": m["held"]["reliability"]["counts"]}}}
              for name, m in ev["holdout"].items()}
    result = {"trials": int(len(scenes)), "samples": int(len(data.held)), "success_rate": trees["held"]["top1"],
              "lift_rate": None, "per_object": per_class, "per_class": per_class,
              "latency_ms": {"p50": None, "p90": None}, "markdown": md, "strategy": "comparative",
              "ranking": ev, "holdout_from_scene": int(cut)}
    write_outputs(options, result, per_class, "ranking model: held-out top-1 held by class")
    out = Path(options.out_dir) if options.out_dir else Path("bench-results") / options.suite
    png = plot_reliability(models, out / "selection-cv-reliability.png")
    result["files"]["reliability_plot"] = str(png) if png else None
    return result


def _models_markdown(models: dict[str, Any], n: int, good: int, n_held: int, good_held: int) -> str:
    if not models:
        return "\nNo calibrated models: too few good or bad labels.\n"
    rows = [f"\n### calibrated models on every labelled sample ({n} samples, {good} good; held out: {n_held}, "
            f"{good_held} good)\n",
            "| model | CV acc | CV balanced | CV Brier | held-out acc | held-out balanced | held-out Brier | "
            "held-out AUC | held-out ECE | held-out top-1 (chance) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in models.items():
        cv, h = r.get("cv") or {}, r.get("holdout") or {}
        brier = f"{h['brier']:.3f}" if h.get("brier") is not None else "-"
        rows.append(f"| {name} | {pct(cv.get('test_accuracy'))} | {pct(cv.get('balanced_accuracy'))} | "
                    f"{cv.get('brier', float('nan')):.3f} | {pct(h.get('accuracy'))} | "
                    f"{pct(h.get('balanced_accuracy'))} | {brier} | {h.get('auc', float('nan')):.3f} | "
                    f"{(h.get('reliability') or {}).get('ece', float('nan')):.3f} | "
                    f"{pct(h.get('top1'))} ({pct(h.get('top1_chance'))}) |")
    return ("\n".join(rows) + "\n\nCV folds are grouped by scene (every scene's candidates in one fold). "
            "Top-1: over the held-out scenes with both labels, the share whose best-scored labelled candidate "
            "held (chance: a random pick). The balanced table above follows the seed's protocol (folds not grouped).\n")


def plot_reliability(models: dict[str, Any], path: Path) -> Path | None:
    """Predicted against observed P(good) on the held-out scenes, one line per model (bins with samples), and
    the diagonal; None when matplotlib is missing or no model has held-out results."""
    series = {k: v["holdout"]["reliability"] for k, v in models.items() if v.get("holdout")}
    if not series:
        return None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib is not installed: no reliability plot (pip install matplotlib)")
        return None
    fig, ax = plt.subplots(figsize=(5.0, 5.0))
    ax.plot([0, 1], [0, 1], color="0.6", linestyle="--", label="calibrated")
    for name, rel in series.items():
        pts = [(p, o, c) for p, o, c in zip(rel["mean_predicted"], rel["observed"], rel["count"]) if c]
        ax.plot([p for p, _, _ in pts], [o for _, o, _ in pts], marker="o",
                label=f"{name} (Brier {models[name]['holdout']['brier']:.3f})")
        for p_, o, c in pts:
            ax.annotate(str(c), (p_, o), textcoords="offset points", xytext=(3, -10), fontsize=7)
    ax.set_xlabel("predicted P(good) (bin mean)")
    ax.set_ylabel("observed share held")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title("selection: reliability on held-out scenes")
    ax.legend(loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
