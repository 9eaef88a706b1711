"""The ``selection`` service: ``score`` (Candidates -> features + P(good), seed 001) and ``propose``
(the orthogonal and componentwise planners of seed 002 -> Candidates)."""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from stairgrasp import protocol as p

from ..robot_model import obstacle_from_points
from ..robots import RobotCache
from ..runtime import BuildContext, CallContext, Caller, Service, Verb
from ..search.pose import configure_poses
from ..search.service import result_to_wire
from ..targets import resolve_target
from .componentwise import ComponentwiseConfig, componentwise_grasps
from .errors import SelectionError
from .features import CloudIndex, FeatureConfig, compute_features, feature_names
from .geometry import HandGeometry
from .model import load_model, score
from .orthogonal import OrthogonalConfig, orthogonal_grasps, stack_poses

__all__ = ["CONFIG", "SHIPPED_MODEL_PATH", "SelectionHandler", "SelectionServiceConfig", "build"]

log = logging.getLogger(__name__)
SHIPPED_MODEL_PATH = Path(__file__).parent / "model" / "selection.json"


@dataclass(frozen=True)
class SelectionServiceConfig:
    """The selection service's component config: the model file (None = the shipped one, rebuilt by
    ``stairgrasp train selection``) and the feature settings it was trained with."""

    model: Path | None = None
    features: FeatureConfig = field(default_factory=FeatureConfig)


CONFIG = SelectionServiceConfig


class SelectionHandler:
    def __init__(self, robots: RobotCache, model_path: Path = SHIPPED_MODEL_PATH,
                 features: FeatureConfig = FeatureConfig()) -> None:
        self.robots = robots
        self.model = load_model(model_path)
        self.model_hash = hashlib.sha256(Path(model_path).read_bytes()).hexdigest()
        self.features = features
        if tuple(self.model.feature_names) != tuple(feature_names(features)):
            raise SelectionError(f"the model at {model_path} expects features {self.model.feature_names}, "
                                 f"the service computes {feature_names(features)}")

    def score(self, request: p.ScoreRequest, ctx: CallContext) -> p.Scores:
        robot = self.robots.get(request.robot)
        c = request.candidates
        names = list(feature_names(self.features))
        if len(c) == 0:
            return p.Scores(feature_names=names, features=np.zeros((0, len(names)), np.float32),
                            p_good=np.zeros(0, np.float32), model_hash=self.model_hash)
        t0 = time.perf_counter()
        geom = HandGeometry.from_hand(robot.hand)
        X = compute_features(CloudIndex(np.asarray(request.cloud.points, np.float64)), np.asarray(c.T_world_palm),
                             geom, self.features, openings=np.asarray(c.opening, np.float64))
        p_good = np.clip(score(self.model, X), 0.0, 1.0)
        ms = (time.perf_counter() - t0) * 1e3
        ctx.log.scalar("timings/score", ms)
        if ctx.log.enabled:
            colors = np.stack([255 * (1 - p_good), 255 * p_good, np.full_like(p_good, 60)], 1).astype(np.uint8)
            ctx.log.points("world/candidates/scored", c.T_world_palm[:, :3, 3], colors=colors, radii=0.006)
            best = int(np.argmax(p_good))
            ctx.log.text("best candidate features: " + ", ".join(f"{n}={v:.3g}" for n, v in zip(names, X[best])))
        return p.Scores(feature_names=names, features=X.astype(np.float32), p_good=p_good.astype(np.float32),
                        model_hash=self.model_hash)

    def propose(self, request: p.ProposeRequest, ctx: CallContext) -> p.Candidates:
        robot = self.robots.get(request.robot)
        scene = request.scene
        segment = resolve_target(scene, request.target)
        labels = np.asarray(scene.labels)
        if segment is None:  # the segment of the best grasp point, else the largest
            if scene.grasp_segments.shape[0] and int(scene.grasp_segments[0]) >= 0:
                segment = int(scene.grasp_segments[0])
            elif scene.segments:
                segment = max(scene.segments, key=lambda s: s.n_points).id
            else:
                raise p.ProtocolError(p.ErrorCode.NO_GRASP_POINTS, "the scene has no object segment",
                                      stage="propose")
        points = np.asarray(scene.cloud.points, np.float64)[labels == segment]
        geom = HandGeometry.from_hand(robot.hand)
        base = tuple(map(float, robot.model.T_world_base[:3, 3]))
        ortho = OrthogonalConfig(base_position_world=base)
        try:
            if request.strategy == "orthogonal":
                targets = orthogonal_grasps(points, geom, ortho)
            else:
                component, targets = componentwise_grasps(
                    points, geom, replace(ComponentwiseConfig(), orthogonal=ortho), seed=request.seed)
                ctx.log.points("world/component", component.points, colors=[255, 120, 0], radii=0.004)
        except SelectionError as e:
            raise p.ProtocolError(p.ErrorCode.NO_CANDIDATES, f"{request.strategy} planner: {e}",
                                  stage="propose") from None
        t0 = time.perf_counter()
        obstacle = obstacle_from_points(np.asarray(scene.cloud.points, np.float64))
        ms_occupancy = (time.perf_counter() - t0) * 1e3
        T = stack_poses(targets) if targets else np.zeros((0, 4, 4))
        result = configure_poses(T, obstacle, robot.model)
        if T.shape[0]:
            ctx.log.arrows("world/proposals/out", T[:, :3, 3], 0.08 * T[:, :3, 2], colors=[255, 0, 200])
        return result_to_wire(request.robot, robot.model, result, ms_occupancy)


def build(ctx: BuildContext, config: SelectionServiceConfig = SelectionServiceConfig()) -> Service:
    caller = Caller(ctx.session)
    handler = SelectionHandler(RobotCache(caller, ctx.builtin_robots),
                               SHIPPED_MODEL_PATH if config.model is None else Path(config.model), config.features)
    return Service(ctx.session, "selection", ctx.instance,
                   [Verb("score", p.ScoreRequest, handler.score), Verb("propose", p.ProposeRequest, handler.propose)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   model_hashes={"selection": handler.model_hash}, closers=[caller.close])
