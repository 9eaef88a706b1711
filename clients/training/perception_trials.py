"""Grasp-point labels from simulated grasp trials: does a point lead to a held grasp?

The label of a point is the perception-precision benchmark's own test (``clients/bench/perception_precision.py``
calls ``point_outcomes`` too): the search expands the point (mode ``full``, with the other points of its scene in
one call, as the search service does), the selection model scores its candidates on the perceived cloud, and
the point is *held* (1) when one of its best ``tries`` candidates by score holds in a fast trial after a reset
to the same scene and seed (candidates whose pre-grasp is unreachable are skipped without counting, at most
``max_attempts`` per point); otherwise, a point without any candidate included, it is 0.

Scenes: one object per scene on the ``table_box`` table (``catalogue.stream_scene``, the seed-sequence branch
``TRIAL_STREAM``), of the classes ``PERCEPTION_TRIAL_CLASSES``: plates, bowls and blocks of the selection
training ranges (``catalogue.SIZE_RANGES``), plus solid upright cylinders and flat bars, all of random size,
density and friction; none is a class of the perception-precision benchmark (cup, L, U, capsule, ellipsoid,
sphere). Per scene, ``points_per_scene`` points are drawn uniformly (seeded by the scene's world seed) from the
scoring grid of the largest segment (``core.query_mask``: the points ``perceive`` scores), and described by
``grasp_point_features`` on the same frame. Scenes run in ``jobs`` spawned workers and are merged in scene order:
a seed gives the same dataset for any ``jobs``.
"""

from __future__ import annotations

import logging
import multiprocessing
from dataclasses import dataclass
from typing import Any

import numpy as np

from stairgrasp.clients.catalogue import SIZE_RANGES, TRAINING_CLASSES, ObjectClass, class_named, stream_scene
from stairgrasp.services.perception.errors import ConfigError

__all__ = [
    "PERCEPTION_TRIAL_CLASSES",
    "TRIAL_STREAM",
    "PointOutcomes",
    "TrialDataset",
    "TrialLabelConfig",
    "generate_trial_dataset",
    "point_outcomes",
    "scene_point_samples",
]

log = logging.getLogger(__name__)

TRIAL_STREAM = 3
"""Seed-sequence branch of these scenes (selection training 0, its held-out set 1, perception-precision 7)."""


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 4)


def _common(rng: np.random.Generator, density: tuple[float, float]) -> dict[str, Any]:
    return {"density": _u(rng, *density), "friction": _u(rng, *SIZE_RANGES["all"]["friction"])}


def _cylinder(rng: np.random.Generator) -> dict[str, Any]:  # a solid upright cylinder (tin, bottle, log)
    shape = {"type": "cylinder", "radius": _u(rng, 0.025, 0.06), "height": _u(rng, 0.05, 0.18)}
    return {"shape": shape, **_common(rng, (300.0, 1200.0))}


def _bar(rng: np.random.Generator) -> dict[str, Any]:  # a flat bar lying on the table (ruler, batten, book)
    shape = {"type": "box", "size": [_u(rng, 0.025, 0.06), _u(rng, 0.12, 0.24), _u(rng, 0.02, 0.05)]}
    return {"shape": shape, **_common(rng, (400.0, 900.0))}


def _wide_block(rng: np.random.Generator) -> dict[str, Any]:  # a block up to 2x the hand
    shape = {"type": "box", "size": [_u(rng, 0.08, 0.2), _u(rng, 0.08, 0.25), _u(rng, 0.03, 0.15)]}
    return {"shape": shape, **_common(rng, (150.0, 600.0))}


PERCEPTION_TRIAL_CLASSES: tuple[ObjectClass, ...] = (
    class_named(TRAINING_CLASSES, "block"),
    ObjectClass("cylinder", "-", _cylinder),
    class_named(TRAINING_CLASSES, "plate"),
    ObjectClass("bar", "-", _bar),
    class_named(TRAINING_CLASSES, "bowl"),
    ObjectClass("wide_block", "-", _wide_block),
)
"""The trial scenes' classes, cycled by scene index; none is a perception-precision test class."""


@dataclass(frozen=True)
class TrialLabelConfig:
    """How a point is labelled (module docstring) and how many points a scene gives.

    Attributes:
        tries: simulated trials of a point's best candidates (by selection score) at most.
        max_attempts: candidates sent to a trial per point at most, unreachable pre-grasps included.
        points_per_scene: points drawn per scene.
        search_mode: the search mode (``full``, as the service runs by default).
    """

    tries: int = 3
    max_attempts: int = 10
    points_per_scene: int = 24
    search_mode: str = "full"

    def __post_init__(self) -> None:
        if self.tries < 1 or self.max_attempts < self.tries or self.points_per_scene < 1:
            raise ConfigError(f"need tries >= 1, max_attempts >= tries and points_per_scene >= 1, got {self}")
        if self.search_mode not in ("naive", "roll", "full"):
            raise ConfigError(f"search_mode must be 'naive', 'roll' or 'full', got {self.search_mode!r}")


@dataclass(frozen=True, eq=False)
class PointOutcomes:
    """Per point: ``held`` (n,) bool and ``with_candidates`` (n,) bool; the scene's simulated ``trials`` and the
    ``unreachable`` pre-grasps skipped."""

    held: np.ndarray
    with_candidates: np.ndarray
    trials: int
    unreachable: int


def point_outcomes(world: Any, world_seed: int, view: Any, points: np.ndarray, selection_model: Any,
                   tries: int = 3, max_attempts: int = 10, mode: str = "full") -> PointOutcomes:
    """Does each of ``points`` (n, 3) [m] lead to a held grasp in ``world`` (a ``SimWorld`` whose frame
    ``view`` came from ``simloop.capture``)? The module docstring's rule, through ``simloop``'s public functions."""
    from stairgrasp.clients.simloop import candidates, score_candidates, stair2_robot, try_candidates

    n = len(points)
    held, searched = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    if n == 0:
        return PointOutcomes(held, searched, 0, 0)
    robot = stair2_robot()
    cands = candidates(view, robot, mode, points=np.asarray(points, dtype=np.float64))
    if not cands:
        return PointOutcomes(held, searched, 0, 0)
    p_good = score_candidates(view, cands, robot, selection_model)
    source = np.array([c.point_index for c in cands])
    searched[np.unique(source)] = True
    trials = unreachable = 0
    for i in range(n):
        mine = np.nonzero(source == i)[0]
        mine = mine[np.argsort(-p_good[mine], kind="stable")]
        tried = 0
        for _, r in try_candidates(world, world_seed, cands, mine[:max_attempts]):
            if r.failure == "pregrasp":
                unreachable += 1
                continue
            tried += 1
            trials += 1
            if r.held:
                held[i] = True
                break
            if tried >= tries:
                break
    return PointOutcomes(held, searched, trials, unreachable)


@dataclass(frozen=True, eq=False)
class TrialDataset:
    """Merged point samples of all scenes, in scene order.

    Attributes:
        X: (M, F) features (``feature_names``); y: (M,) 1 = the point leads to a held grasp;
        with_candidates: (M,) bool; scene_ids: (M,); classes: (M,) class names;
        meta: seed, configuration and per-scene summaries.
    """

    X: np.ndarray
    y: np.ndarray
    with_candidates: np.ndarray
    scene_ids: np.ndarray
    classes: np.ndarray
    feature_names: tuple[str, ...]
    meta: dict[str, Any]

    def __len__(self) -> int:
        return len(self.y)


def scene_point_samples(seed: int, index: int, feature_config: Any, config: TrialLabelConfig = TrialLabelConfig(),
                        selection_model_path: str | None = None,
                        stream: int = TRIAL_STREAM) -> tuple[np.ndarray, PointOutcomes, dict[str, Any]]:
    """The features (n, F), outcomes and summary of one trial scene's drawn points."""
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import capture
    from stairgrasp.services.perception import PerceptionError, grasp_point_features, perceive
    from stairgrasp.services.perception.core import query_mask
    from stairgrasp.services.selection import load_model
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    n_feat = len(feature_config.names)
    selection_model = load_model(selection_model_path or SHIPPED_MODEL_PATH)
    scene, world_seed = stream_scene(seed, stream, index, PERCEPTION_TRIAL_CLASSES, f"ptrial_{seed}_{index}")
    kind = PERCEPTION_TRIAL_CLASSES[index % len(PERCEPTION_TRIAL_CLASSES)].name
    summary: dict[str, Any] = {"scene": index, "class": kind, "world_seed": world_seed}
    empty = (np.zeros((0, n_feat)), PointOutcomes(np.zeros(0, bool), np.zeros(0, bool), 0, 0), summary)
    with SimWorld(scene, seed=world_seed) as world:
        try:
            view = capture(world)
        except PerceptionError as e:
            log.warning("trial scene %d: perception failed: %s", index, e)
            summary["error"] = f"perception: {e}"
            return empty
        # the same frame again (the reset re-seeds the camera noise) for its depth image and intrinsics
        world.reset(seed=world_seed)
        frame = world.capture()
        result = view.perception
        if not result.segments or not np.array_equal(perceive(frame).cloud.points_world, result.cloud.points_world):
            summary["error"] = "no segment" if not result.segments else "frame not reproduced"
            return empty
        target = max(result.segments, key=lambda s: s.n_points)
        grid = query_mask(result.cloud, 2)  # PerceptionConfig().score_stride: the points perceive scores
        pool = target.indices[grid[target.indices]]
        rng = np.random.default_rng(world_seed)
        pick = np.sort(rng.choice(pool, min(config.points_per_scene, len(pool)), replace=False))
        query = np.zeros(len(result.cloud), dtype=bool)
        query[pick] = True
        idx, X = grasp_point_features(result.cloud, result.point_segment, result.heights, result.segments,
                                      np.asarray(frame.depth), np.asarray(frame.K, dtype=np.float64),
                                      feature_config, query)
        order = np.argsort(idx)
        idx, X = idx[order], X[order]
        points = np.asarray(view.cloud[idx], dtype=np.float64)
        outcomes = point_outcomes(world, world_seed, view, points, selection_model, config.tries,
                                  config.max_attempts, config.search_mode)
    summary.update(points=len(idx), held=int(outcomes.held.sum()), with_candidates=int(outcomes.with_candidates.sum()),
                   trials=outcomes.trials, unreachable=outcomes.unreachable)
    log.info("trial scene %d (%s): %d points, %d held, %d trials", index, kind, len(idx), summary["held"],
             outcomes.trials)
    return X, outcomes, summary


def _scene_job(args: tuple[int, int, Any, TrialLabelConfig, str | None, int]):
    return scene_point_samples(*args)


def generate_trial_dataset(seed: int = 0, n_scenes: int = 120, jobs: int = 1, feature_config: Any = None,
                           config: TrialLabelConfig = TrialLabelConfig(), selection_model_path: str | None = None,
                           stream: int = TRIAL_STREAM) -> TrialDataset:
    """The trial-labelled point dataset of ``n_scenes`` scenes (module docstring); the same arguments give the
    same dataset for any ``jobs``."""
    from stairgrasp.services.perception import FeatureConfig

    feature_config = FeatureConfig() if feature_config is None else feature_config
    if n_scenes < 1 or jobs < 1:
        raise ConfigError(f"need n_scenes >= 1 and jobs >= 1, got {n_scenes} and {jobs}")
    tasks = [(int(seed), i, feature_config, config, selection_model_path, int(stream)) for i in range(n_scenes)]
    if jobs == 1 or n_scenes == 1:
        parts = [_scene_job(t) for t in tasks]
    else:
        with multiprocessing.get_context("spawn").Pool(min(jobs, n_scenes)) as pool:
            parts = list(pool.imap(_scene_job, tasks, chunksize=1))  # imap keeps the task order
    sizes = [len(o.held) for _, o, _ in parts]
    names = tuple(feature_config.names)
    meta = {"seed": int(seed), "stream": int(stream), "n_scenes": n_scenes,
            "config": {"tries": config.tries, "max_attempts": config.max_attempts,
                       "points_per_scene": config.points_per_scene, "search_mode": config.search_mode},
            "classes": [c.name for c in PERCEPTION_TRIAL_CLASSES], "scenes": [s for _, _, s in parts]}
    return TrialDataset(
        X=np.concatenate([X for X, _, _ in parts]).reshape(-1, len(names)),
        y=np.concatenate([o.held for _, o, _ in parts]).astype(np.int64),
        with_candidates=np.concatenate([o.with_candidates for _, o, _ in parts]),
        scene_ids=np.repeat(np.arange(n_scenes), sizes),
        classes=np.repeat(np.array([s["class"] for _, _, s in parts]), sizes),
        feature_names=names, meta=meta)
