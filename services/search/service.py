"""The ``search`` service: verb ``expand`` (Scene + options -> Candidates with the funnel)."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Any

import numpy as np

from stairgrasp import protocol as p

from ..robot_model import obstacle_from_points
from ..robots import RobotCache
from ..runtime import BuildContext, CallContext, Caller, Service, Verb
from ..targets import candidates_to_wire, resolve_target
from .config import SearchConfig, SearchConstraints
from .errors import SearchError
from .expand import expand
from .result import Funnel, SearchResult

__all__ = ["CONFIG", "SearchHandler", "build", "funnel_to_wire", "result_to_wire"]

log = logging.getLogger(__name__)


def funnel_to_wire(f: Funnel, n_spreads: int, ms_occupancy: float = 0.0) -> p.Funnel:
    arm_ok = f.arm_configs - f.out_of_limits - f.arm_in_collision
    targets_ok = f.targets - f.outside_workspace - f.other_segment
    stages = [
        p.FunnelStage(name="targets", count_in=f.targets, count_out=targets_ok,
                      reasons={"outside_workspace": f.outside_workspace, "other_segment": f.other_segment},
                      ms=ms_occupancy),
        p.FunnelStage(name="directions", count_in=f.directions,
                      count_out=max(0, f.directions - f.outside_approach_cone - f.ik_failed),
                      reasons={"outside_approach_cone": f.outside_approach_cone, "ik_failed": f.ik_failed},
                      ms=f.ms_ik),
        p.FunnelStage(name="arm", count_in=f.arm_configs, count_out=max(0, arm_ok),
                      reasons={"out_of_limits": f.out_of_limits, "arm_in_collision": f.arm_in_collision},
                      ms=f.ms_arm_collision),
        p.FunnelStage(name="hand", count_in=max(0, arm_ok) * n_spreads, count_out=f.kept,
                      reasons={"no_free_opening": f.no_free_opening}, ms=f.ms_hand_collision),
        p.FunnelStage(name="kept", count_in=f.kept, count_out=f.kept, ms=f.ms_total + ms_occupancy),
    ]
    return p.Funnel(stages=stages)


def result_to_wire(robot: str, model: Any, result: SearchResult, ms_occupancy: float = 0.0) -> p.Candidates:
    hand = model.hand
    spreads = list(hand.spread_names)
    joint_names = list(model.arm_joints) + list(hand.joint_names)
    c = result.candidates
    n = len(c)
    q = np.array([np.r_[x.q_arm, x.q_hand] for x in c]).reshape(n, len(joint_names))
    T = np.array([x.T_world_palm for x in c]).reshape(n, 4, 4)
    return candidates_to_wire(robot, joint_names, spreads, q, T, [spreads.index(x.spread) for x in c],
                              [x.opening for x in c], [x.point_index for x in c],
                              funnel_to_wire(result.funnel, len(spreads), ms_occupancy))


CONFIG = SearchConfig


class SearchHandler:
    def __init__(self, robots: RobotCache, config: SearchConfig = SearchConfig()) -> None:
        self.robots = robots
        self.config = config

    def expand(self, request: p.ExpandRequest, ctx: CallContext) -> p.Candidates:
        robot = self.robots.get(request.robot)
        t0 = time.perf_counter()
        obstacle = obstacle_from_points(np.asarray(request.scene.cloud.points, np.float64))
        ms_occupancy = (time.perf_counter() - t0) * 1e3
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
                            segment_ids=np.asarray(request.scene.grasp_segments))
        except SearchError as e:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, str(e), stage="search") from None
        wire = result_to_wire(request.robot, robot.model, result, ms_occupancy)
        self._log(ctx, wire)
        return wire

    def _log(self, ctx: CallContext, c: p.Candidates) -> None:
        if not ctx.log.enabled or len(c) == 0:
            return
        T = c.T_world_palm
        ctx.log.arrows("world/candidates/out", T[:, :3, 3], 0.05 * T[:, :3, 2], colors=[80, 160, 255])
        ctx.log.arrows("world/candidates/closing", T[:, :3, 3], 0.03 * T[:, :3, 0], colors=[255, 160, 40])
        for stage in c.funnel.stages:
            ctx.log.scalar(f"timings/search/{stage.name}", stage.ms)


def build(ctx: BuildContext, config: SearchConfig = SearchConfig()) -> Service:
    caller = Caller(ctx.session)
    handler = SearchHandler(RobotCache(caller, ctx.builtin_robots), config)
    return Service(ctx.session, "search", ctx.instance, [Verb("expand", p.ExpandRequest, handler.expand)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   closers=[caller.close])
