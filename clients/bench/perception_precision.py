"""``bench perception-precision``: do the top-20 grasp points lead to held grasps more often than uniform points?

On held-out scenes of the simulated STAIR 2 (scene seeds of their own stream, never used for training; objects
of classes the grasp-point classifier never saw, the catalogue's ``NOVEL_CLASSES``: its training scenes,
``clients/training/perception.py``, hold boxes, solid cylinders, plates and bowls), for each scene:

- ``perceive``'s top-20 grasp points, against 20 points drawn uniformly (seeded, without replacement) from the
  object's segment as the camera sees it (the largest segment's points);
- each point set is searched (``expand``, mode ``full``, all 20 points in one call as the search service
  does: ``clients/simloop.py``); each candidate is scored with the selection model (the shipped one, or
  ``--selection-model``) on the perceived cloud (as the selection service does);
- a point *leads to a held grasp* when one of its best 3 candidates by score is held in a fast trial (reset to
  the same scene and seed before each trial). Candidates whose pre-grasp the trial cannot reach are skipped
  without counting (a planner would fall back past them), at most 10 attempts per point; a point without any
  candidate counts as not held (``clients/training/perception_trials.point_outcomes``, the rule that labels the
grasp-point model's training data). ``--perception-model F`` scores the same frames with another grasp-point
model file (its feature set taken from its feature names) instead of the shipped one; ``--nms-radius R`` [m]
spaces the grasp points R apart instead of perception's 2.5 cm.

Precision = held points / points, over all scenes. Numbers only; nothing is asserted.

    stairgrasp bench perception-precision [--scenes 12] [--jobs 2] [--seed 0] [--tries 3] [--selection-model F]
        [--perception-model F] [--nms-radius R]
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..catalogue import NOVEL_CLASSES, stream_scene
from .common import BenchOptions, SuiteOption

__all__ = ["BENCH_STREAM", "OPTIONS", "PrecisionConfig", "bench_scene", "run", "run_scene", "wilson"]

log = logging.getLogger(__name__)

BENCH_STREAM = 7  # seed-sequence branch of these scenes (training uses 0, the selection held-out set 1)
OPTIONS = (SuiteOption("--scenes", int, 12, "held-out scenes"),
           SuiteOption("--tries", int, 3, "simulated trials per point (best by score)"),
           SuiteOption("--perception-model", str, "", "grasp-point model file (default: the shipped one)"),
           SuiteOption("--nms-radius", float, 0.0, "grasp points' NMS radius [m] (0: perception's default)"))


@dataclass(frozen=True)
class PrecisionConfig:
    """Per point: up to ``tries`` simulated trials of its best candidates, at most ``max_attempts`` candidates
    sent to a trial (unreachable pre-grasps included); ``n_points`` points per set."""

    tries: int = 3
    max_attempts: int = 10
    n_points: int = 20

    def __post_init__(self) -> None:
        if self.tries < 1 or self.max_attempts < 1 or self.n_points < 1:
            raise ValueError(f"tries, max_attempts and n_points must be >= 1, got {self}")


def bench_scene(seed: int, index: int) -> tuple[Any, int, str]:
    """(Scene, world seed, class) of held-out scene ``index``: one novel object on the ``table_box`` table."""
    scene, world_seed = stream_scene(seed, BENCH_STREAM, index, NOVEL_CLASSES, f"heldout_{seed}_{index}")
    return scene, world_seed, NOVEL_CLASSES[index % len(NOVEL_CLASSES)].name


def run_scene(args: tuple[int, int, str, str, float, PrecisionConfig]) -> dict[str, Any]:
    """Both point sets of one held-out scene."""
    seed, index, model_path, perception_model_path, nms_radius, config = args
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import capture
    from stairgrasp.clients.training.perception_trials import point_outcomes
    from stairgrasp.services.perception import ClassifierConfig, FeatureConfig, PerceptionConfig, default_model, perceive
    from stairgrasp.services.perception import load_model as load_point_model
    from stairgrasp.services.selection import load_model

    model = load_model(model_path)
    scene, world_seed, kind = bench_scene(seed, index)
    with SimWorld(scene, seed=world_seed) as world:
        view = capture(world)
        result = view.perception
        grasp_points = result.grasp_points
        if perception_model_path or nms_radius > 0.0:  # another model or NMS radius on the same frame (the reset
            # re-seeds the camera noise)
            point_model = load_point_model(perception_model_path) if perception_model_path else default_model()
            world.reset(seed=world_seed)
            classifier = ClassifierConfig(nms_radius=nms_radius) if nms_radius > 0.0 else ClassifierConfig()
            config_p = PerceptionConfig(features=FeatureConfig.for_names(point_model.feature_names),
                                        classifier=classifier)
            grasp_points = perceive(world.capture(), config_p, model=point_model).grasp_points
        top = np.asarray(grasp_points.points_world)[: config.n_points]
        labels = np.asarray(result.point_segment)
        out: dict[str, Any] = {"scene": index, "class": kind}
        if not result.segments:
            uniform = np.zeros((0, 3))
        else:
            target = max(result.segments, key=lambda s: s.n_points).id
            on_object = np.nonzero(labels == target)[0]
            pick = np.random.default_rng(world_seed).choice(on_object, min(config.n_points, len(on_object)),
                                                            replace=False)
            uniform = view.cloud[pick].astype(np.float64)
        for name, pts in (("perceive", top), ("uniform", uniform)):
            o = point_outcomes(world, world_seed, view, pts, model, config.tries, config.max_attempts)
            out[name] = {"points": len(pts), "held": int(o.held.sum()), "with_candidates": int(o.with_candidates.sum()),
                         "trials": o.trials, "unreachable": o.unreachable}
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson interval of a proportion k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (c - h, c + h)


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    n_scenes, jobs, seed = options.param("scenes"), options.jobs, options.seed
    if n_scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {n_scenes}")
    config = PrecisionConfig(tries=options.param("tries"))
    model_path = options.selection_model or str(SHIPPED_MODEL_PATH)
    t0 = time.perf_counter()
    perception_model = options.param("perception_model")
    nms_radius = float(options.param("nms_radius"))
    tasks = [(seed, i, model_path, perception_model, nms_radius, config) for i in range(n_scenes)]
    if jobs <= 1:
        rows = [run_scene(t) for t in tasks]
    else:
        with multiprocessing.get_context("spawn").Pool(min(jobs, n_scenes)) as pool:
            rows = list(pool.imap(run_scene, tasks, chunksize=1))
    wall = time.perf_counter() - t0
    classes = [c.name for c in NOVEL_CLASSES]
    lines = [f"command: stairgrasp bench perception-precision --scenes {n_scenes} --jobs {jobs} --seed {seed} "
             f"--tries {config.tries}" + (f" --perception-model {perception_model}" if perception_model else "")
             + (f" --nms-radius {nms_radius}" if nms_radius > 0.0 else ""),
             f"{n_scenes} held-out scenes ({', '.join(classes)} cycled), {wall:.0f} s wall with {jobs} job(s)"]
    sets: dict[str, Any] = {}
    for name in ("perceive", "uniform"):
        k = sum(r[name]["held"] for r in rows)
        n = sum(r[name]["points"] for r in rows)
        trials = sum(r[name]["trials"] for r in rows)
        skipped = sum(r[name]["unreachable"] for r in rows)
        searched = sum(r[name]["with_candidates"] for r in rows)
        lo, hi = wilson(k, n)
        sets[name] = {"points": n, "held": k, "precision": k / n if n else None, "ci95": [lo, hi],
                      "with_candidates": searched, "trials": trials, "unreachable": skipped}
        label = "top-20 grasp points" if name == "perceive" else "uniform on the segment"
        lines.append(f"  {label:<24} precision {k / max(n, 1):6.1%}  ({k}/{n} points held; 95% CI {lo:.0%}-{hi:.0%}; "
                     f"{searched} points had candidates; {trials} trials, {skipped} unreachable pre-grasps skipped)")
    lines.append("per class (perceive held/points vs uniform held/points):")
    per_class: dict[str, Any] = {}
    for kind in classes:
        mine = [r for r in rows if r["class"] == kind]
        if mine:
            pk = sum(r["perceive"]["held"] for r in mine), sum(r["perceive"]["points"] for r in mine)
            uk = sum(r["uniform"]["held"] for r in mine), sum(r["uniform"]["points"] for r in mine)
            per_class[kind] = {"scenes": len(mine), "perceive": list(pk), "uniform": list(uk),
                               "success_rate": pk[0] / pk[1] if pk[1] else None}
            lines.append(f"  {kind:<10} {len(mine)} scenes: {pk[0]:>3}/{pk[1]:<4} vs {uk[0]:>3}/{uk[1]}")
    md = (f"## perception-precision ({n_scenes} scenes, seed {seed})\n\n```\n" + "\n".join(lines) + "\n```\n")
    return {"trials": n_scenes, "success_rate": sets["perceive"]["precision"], "lift_rate": None,
            "per_object": per_class, "per_class": per_class, "sets": sets, "scenes": rows,
            "latency_ms": {"p50": None, "p90": None}, "markdown": md}
