"""The ``search`` service: verbs ``expand`` (Scene + options -> Candidates with the funnel, seed 000) and
``propose`` (Scene + a seed 002 strategy -> Candidates in the strategy's order of preference)."""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np

from stairgrasp import protocol as p

from ..convert import candidates_to_wire, funnel_to_wire
from ..robot_model import Obstacle, RobotModel, obstacle_from_points
from ..robot_model.compiled import warm_up
from ..robots import RobotCache
from ..runtime import BuildContext, CallContext, Caller, Service, Verb
from ..targets import proposal_segment, resolve_target
from .config import SearchConfig, SearchConstraints
from .errors import SearchError
from .expand import expand
from .propose import propose
from .result import SearchResult
from .support import FingertipSupport, fingertip_support

__all__ = ["CONFIG", "SearchHandler", "build"]

log = logging.getLogger(__name__)

CONFIG = SearchConfig


def _obstacle(scene: p.Scene, config: SearchConfig,
              proposal: bool = False) -> tuple[Obstacle, FingertipSupport | None, float]:
    """The scene's coal octree, the support the fingertips may rest on (with a plane in the scene and
    ``config.fingertips_on_support``, or for a seed 002 ``proposal`` ``config.fingertips_land``; else None) and
    the milliseconds they took to build."""
    t0 = time.perf_counter()
    points = np.asarray(scene.cloud.points, np.float64)
    obstacle = obstacle_from_points(points)
    support = None
    if scene.plane is not None and (config.fingertips_on_support or (proposal and config.fingertips_land)):
        support = fingertip_support(points, np.asarray(scene.labels), np.asarray(scene.plane.normal, np.float64),
                                    float(scene.plane.offset), config.support_band, config.support_tolerance)
    return obstacle, support, (time.perf_counter() - t0) * 1e3


def _to_wire(robot: str, model: RobotModel, result: SearchResult, ms_occupancy: float) -> p.Candidates:
    funnel = funnel_to_wire(result.funnel, len(model.hand.spread_names), ms_occupancy)
    return candidates_to_wire(robot, model, result.candidates, funnel)


class SearchHandler:
    def __init__(self, robots: RobotCache, config: SearchConfig = SearchConfig()) -> None:
        self.robots = robots
        self.config = config

    def expand(self, request: p.ExpandRequest, ctx: CallContext) -> p.Candidates:
        robot = self.robots.get(request.robot)
        obstacle, support, ms_occupancy = _obstacle(request.scene, self.config)
        cone = request.approach_cone
        ws = request.workspace
        try:
            constraints = SearchConstraints(
                approach_axis=None if cone is None else cone.axis,
                approach_half_angle=float(np.pi) if cone is None else cone.half_angle,
                workspace_min=None if ws is None else ws.lo, workspace_max=None if ws is None else ws.hi,
                target_segment=resolve_target(request.scene, request.target))
            config = replace(self.config, mode=request.mode.value)
            result = expand(np.asarray(request.scene.grasp_points, np.float64), obstacle, robot.model,
                            config=config, constraints=constraints,
                            segment_ids=np.asarray(request.scene.grasp_segments),
                            cloud=np.asarray(request.scene.cloud.points, np.float64),
                            labels=np.asarray(request.scene.labels),
                            only=None if request.points is None else (request.points.start, request.points.stop),
                            support=support)
        except SearchError as e:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, str(e), stage="search") from None
        wire = _to_wire(request.robot, robot.model, result, ms_occupancy)
        self._log(ctx, wire)
        return wire

    def propose(self, request: p.ProposeRequest, ctx: CallContext) -> p.Candidates:
        robot = self.robots.get(request.robot)
        scene = request.scene
        segment = proposal_segment(scene, request.target)
        points = np.asarray(scene.cloud.points, np.float64)[np.asarray(scene.labels) == segment]
        obstacle, fingertips, ms_occupancy = _obstacle(scene, self.config, proposal=True)
        try:
            support = None if scene.plane is None else (np.asarray(scene.plane.normal, np.float64),
                                                        float(scene.plane.offset))
            proposal = propose(points, obstacle, robot.model, request.strategy, self.config, seed=request.seed,
                               support=support, fingertips=fingertips)
        except SearchError as e:
            raise p.ProtocolError(p.ErrorCode.NO_CANDIDATES, f"{request.strategy} planner: {e}",
                                  stage="propose") from None
        if proposal.component is not None:
            ctx.log.points("world/component", proposal.component.points, colors=[255, 120, 0], radii=0.004)
        T = proposal.poses
        if T.shape[0]:
            ctx.log.arrows("world/proposals/out", T[:, :3, 3], 0.08 * T[:, :3, 2], colors=[255, 0, 200])
        return _to_wire(request.robot, robot.model, proposal.result, ms_occupancy)

    def _log(self, ctx: CallContext, c: p.Candidates) -> None:
        if not ctx.log.enabled or len(c) == 0:
            return
        T = c.T_world_palm
        ctx.log.arrows("world/candidates/out", T[:, :3, 3], 0.05 * T[:, :3, 2], colors=[80, 160, 255])
        ctx.log.arrows("world/candidates/closing", T[:, :3, 3], 0.03 * T[:, :3, 0], colors=[255, 160, 40])
        for stage in c.funnel.stages:
            ctx.log.scalar(f"timings/search/{stage.name}", stage.ms)


def build(ctx: BuildContext, config: SearchConfig = SearchConfig()) -> Service:
    log.debug("search: compiled kernels warmed in %.0f ms", warm_up())  # not on the first request
    caller = Caller(ctx.session)
    handler = SearchHandler(RobotCache(caller, ctx.builtin_robots), config)
    return Service(ctx.session, "search", ctx.instance,
                   [Verb("expand", p.ExpandRequest, handler.expand), Verb("propose", p.ProposeRequest, handler.propose)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   closers=[caller.close])
