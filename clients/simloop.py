"""The offline tools' one simulation loop: candidates for a simulated world, and trials of them there.

The selection training data (``clients/training/selection_data.py``), the ablation benchmark
(``clients/bench/runner.py``) and the perception-precision benchmark (``clients/bench/perception_precision.py``)
all run it, without the services' network round trips but exactly as the services compute:

1. ``capture(world)``: the world's time-of-flight frame (the adapter's camera, ``SimWorld.capture``) ->
   ``perceive`` (the shipped grasp-point model, the default configuration: what the perception service runs)
   -> the occupancy the search service builds from the scene's cloud as it travels on the wire (float32 points,
   a coal octree, ``obstacle_from_points``);
2. ``candidates(view, robot, mode)``: ``expand`` on the grasp points as they travel on the wire (float32) with
   their segment ids, the search service's configuration with the request's mode, and no target, approach cone
   or workspace (a request's defaults); other points (e.g. drawn uniformly on a segment) may be given instead;
   ``world_candidates(world, robot, mode)`` is 1 then 2;
3. ``try_candidates(world, world_seed, grasps, order)``: each grasp (a candidate or a ``Grasp``) as a trial
   (``adapters/stair2/trials.py``: fast from the pre-grasp, or full) after ``world.reset`` to the same scene and
   seed, lazily in ``order``: a caller stops the trials by leaving its loop; ``stratified_order`` spreads the
   first trials over the grasp points. A candidate's trial is given its pre-grasp and approach as planning
   computes them (``services/planning/approach.approach_chain`` from the candidate's close pose), so no trial
   re-solves IK (the grasp contract, docs/architecture.md);
4. ``wire_features``: the selection features of candidates as the selection service computes them from the wire;
   ``score_candidates``: P(good) of candidates under a selection model, with the feature set the model names
   (the segment labels of the frame included), as the selection service scores them.

A trial's outcome depends only on the world's scene, the seed and the grasp, never on what ran before.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["WorldView", "as_grasp", "candidates", "capture", "score_candidates", "spread_shares", "stair2_robot",
           "stratified_order", "try_candidates", "wire_features", "world_candidates"]


@functools.lru_cache(maxsize=1)
def stair2_robot() -> Any:
    """This process's STAIR 2 robot as the services load it (description -> ``RobotModel``, hand)."""
    from stairgrasp.clients.wiring import builtin_robots
    from stairgrasp.services.robots import RobotCache

    return RobotCache(builtin=builtin_robots).get("stair2")


@dataclass(frozen=True, eq=False)
class WorldView:
    """What the services make of one frame of a simulated world.

    Attributes:
        perception: perception's result (cloud, plane, segments, scored grasp points).
        cloud: (N, 3) float32 world points [m]: the scene's cloud as it travels on the wire.
        obstacle: the search service's collision world, a coal octree of ``cloud``.
    """

    perception: Any
    cloud: np.ndarray
    obstacle: Any


def capture(world: Any) -> WorldView:
    """Capture a frame of ``world`` (a ``SimWorld``) and perceive it as the perception service does; the cloud
    and its octree as the search service receives and builds them. Raises ``PerceptionError`` (e.g. no support
    plane) as the service would refuse the frame."""
    from stairgrasp.services.perception import perceive
    from stairgrasp.services.robot_model import obstacle_from_points

    result = perceive(world.capture())
    cloud = np.asarray(result.cloud.points_world, np.float32)
    return WorldView(result, cloud, obstacle_from_points(cloud.astype(np.float64)))


def candidates(view: WorldView, robot: Any, mode: str = "full", points: np.ndarray | None = None,
               segment_ids: np.ndarray | None = None) -> tuple[Any, ...]:
    """The search service's candidates for ``view``'s grasp points (or for ``points`` (K, 3) [m] with their
    optional ``segment_ids`` (K,)), in search ``mode``, for ``robot`` (``stair2_robot()``); in the search's
    order (point, direction, roll, spread)."""
    from stairgrasp.services.search import SearchConfig, expand

    if points is None:
        gp = view.perception.grasp_points
        points, segment_ids = gp.points_world, np.asarray(gp.segment_ids)
    labels = np.asarray(view.perception.point_segment, np.int32)  # the wire scene's labels
    return tuple(expand(np.asarray(points, np.float32).astype(np.float64), view.obstacle, robot.model,
                        config=SearchConfig(mode=mode), segment_ids=segment_ids,
                        cloud=view.cloud.astype(np.float64), labels=labels).candidates)


def world_candidates(world: Any, robot: Any, mode: str = "full") -> tuple[WorldView, tuple[Any, ...]]:
    """``capture`` then ``candidates``: what perception and search make of the world's next frame."""
    view = capture(world)
    return view, candidates(view, robot, mode)


def as_grasp(c: Any, model: Any = None) -> Any:
    """A search candidate (``q_arm``, ``spread``, ``opening``) as the trial's ``Grasp``, with its pre-grasp and
    approach waypoints from planning's approach chain (``approach_chain`` with the planning defaults; no rows
    when it has none: the trial then fails at ``pregrasp``) on ``model`` (default ``stair2_robot().model``);
    a ``Grasp`` as is."""
    from stairgrasp.adapters.stair2.trials import Grasp

    if isinstance(c, Grasp):
        return c
    return Grasp.planned(stair2_robot().model if model is None else model, c.q_arm, c.spread, c.opening)


def try_candidates(world: Any, world_seed: int, grasps: Sequence[Any], order: Iterable[int] | None = None, *,
                   fast: bool = True, config: Any = None, scene: Any = None) -> Iterator[tuple[int, Any]]:
    """Try ``grasps[k]`` for each ``k`` of ``order`` (default: all, in turn), each from ``world.reset(scene,
    seed=world_seed)`` (``scene`` None: the world's own), as a fast trial (the arm placed at the pre-grasp) or a
    full one; yields ``(k, TrialResult)``. Lazy: the next trial runs only when its result is asked for.
    ``config``: the trial's ``TrialConfig`` (None: the default)."""
    from stairgrasp.adapters.stair2.trials import TrialConfig, run_trial

    trial_config = TrialConfig() if config is None else config
    for k in range(len(grasps)) if order is None else order:
        grasp = as_grasp(grasps[int(k)])
        world.reset(scene, seed=world_seed)
        yield int(k), run_trial(world, grasp, trial_config, fast=fast)


def stratified_order(point_index: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Candidate indices in a round robin over grasp points (points in a shuffled order, each point's
    candidates shuffled), so that the first trials spread over the object. Shape (n,)."""
    point_index = np.asarray(point_index)
    points = rng.permutation(np.unique(point_index))
    queues = [rng.permutation(np.nonzero(point_index == p)[0]) for p in points]
    width = max((len(q) for q in queues), default=0)
    order = [q[k] for k in range(width) for q in queues if k < len(q)]
    return np.asarray(order, dtype=np.intp)


def wire_features(cloud_world: np.ndarray, T_world_palm: np.ndarray, openings: np.ndarray, hand: Any,
                  contact_normals: bool = False, feature_set: str | None = None,
                  labels: np.ndarray | None = None, standoffs: np.ndarray | None = None,
                  spread_share: np.ndarray | None = None) -> np.ndarray:
    """Selection features as the selection service computes them from the wire messages: the cloud (N, 3)
    and the openings (M,) pass through float32, the palm poses (M, 4, 4) through float64, the segment
    ``labels`` (N,) (used by the ``full`` set's object features) through int32, the ``standoffs`` (M,) through
    float32 (the ``rank`` set's grasp features, with the spreads' ``spread_share`` (M,)). ``feature_set`` names
    the set (``seed``, ``seed+cn``, ``full``, ``rank``); None = the 19 with or without the ``contact_normals``.
    Shape (M, F)."""
    from stairgrasp.services.robot_model.hand_geometry import HandGeometry
    from stairgrasp.services.selection import CloudIndex, FeatureConfig, compute_features, feature_set_config

    config = FeatureConfig(contact_normals=contact_normals) if feature_set is None else feature_set_config(feature_set)
    cloud = np.asarray(cloud_world, np.float32).astype(np.float64)
    return compute_features(CloudIndex(cloud), np.asarray(T_world_palm, np.float64).reshape(-1, 4, 4),
                            HandGeometry.from_hand(hand), config,
                            openings=np.asarray(openings, np.float32).astype(np.float64),
                            labels=None if labels is None else np.asarray(labels, np.int32),
                            standoffs=None if standoffs is None else np.asarray(standoffs, np.float32).astype(np.float64),
                            spread_share=None if spread_share is None else np.asarray(spread_share, np.float64))


def score_candidates(view: WorldView, cands: Sequence[Any], robot: Any, model: Any) -> np.ndarray:
    """P(good) (M,) of ``cands`` (search candidates of ``view``'s frame) under the selection ``model``, with the
    feature set the model names, computed as the selection service computes it from a ``ScoreRequest``
    (``wire_features`` with the frame's per-point segment labels)."""
    from stairgrasp.services.selection import score

    if not len(cands):
        return np.zeros(0)
    T = np.array([c.T_world_palm for c in cands], dtype=np.float64).reshape(-1, 4, 4)
    X = wire_features(view.cloud, T, np.array([c.opening for c in cands]), robot.hand,
                      feature_set=model.feature_set, labels=view.perception.point_segment,
                      standoffs=np.array([c.standoff for c in cands]),
                      spread_share=spread_shares(robot.hand, [c.spread for c in cands]))
    return score(model, X)


def spread_shares(hand: Any, spreads: Sequence[str]) -> np.ndarray:
    """Each spread's index in ``hand.spread_names`` over the last index (0 for a hand with one spread), (M,):
    the ``rank`` feature set's ``spread_share``, as the selection service computes it from the wire's spread
    indices."""
    names = hand.spread_names
    index = {n: i for i, n in enumerate(names)}
    return np.array([index[s] for s in spreads], dtype=np.float64) / max(1, len(names) - 1)
