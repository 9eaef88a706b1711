"""The ``planning`` service: verb ``plan`` (PlanRequest -> Plan): a path to the best reachable candidate,
falling back down the ranking (seed 000 section 3.2), with a roadmap kept per robot across requests."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from stairgrasp import protocol as p

from ..convert import candidates_from_wire
from ..robot_model import RobotModel
from ..robots import RobotCache
from ..runtime import BuildContext, CallContext, Caller, Service, Verb
from .config import PlanningConfig
from .errors import NoPathError, PlanningError
from .plan import GraspPlanner, PlanResult
from .scene import PlanningScene

__all__ = ["CONFIG", "PlanningHandler", "build"]

log = logging.getLogger(__name__)

CONFIG = PlanningConfig


class PlanningHandler:
    def __init__(self, robots: RobotCache, config: PlanningConfig = PlanningConfig()) -> None:
        self.robots = robots
        self.config = config
        self._local = threading.local()

    def _planner(self, robot: str) -> GraspPlanner:
        """This thread's planner of the robot, kept (with its roadmap) across requests."""
        loaded = self.robots.get(robot)
        planners: dict[str, GraspPlanner] = getattr(self._local, "planners", None) or {}
        self._local.planners = planners
        key = f"{loaded.description.hash}"
        kept = planners.get(key)
        if kept is None:
            kept = GraspPlanner(loaded.model, loaded.description.velocity_limits,
                                loaded.description.acceleration_limits, self.config)
            planners[key] = kept
        return kept

    def plan(self, request: p.PlanRequest, ctx: CallContext) -> p.Plan:
        t0 = time.perf_counter()
        left = ctx.remaining()
        budget = request.time_budget_s if left is None else max(0.05, min(request.time_budget_s, left - 0.1))
        planner = self._planner(request.robot)
        model = planner.model
        c = request.candidates
        names = list(planner.joint_names)
        if list(c.joint_names) != names:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"candidates' joints {c.joint_names} are not the "
                                  f"robot's {names}", stage="plan")
        order = np.asarray(request.order, np.int64)
        if order.size == 0 or order.min() < 0 or order.max() >= len(c):
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "order must index the candidates", stage="plan")
        start = dict(zip(request.start.joint_names, np.asarray(request.start.q)))
        missing = [n for n in names if n not in start]
        if missing:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"start state lacks joints {missing}", stage="plan")
        q0 = np.array([start[n] for n in names])
        labels = None if request.labels is None else np.asarray(request.labels)
        plane = None
        if request.plane is not None and self.config.fingertips_on_support:
            plane = (np.asarray(request.plane.normal, np.float64), float(request.plane.offset))
        scene = PlanningScene.from_points(np.asarray(request.cloud.points, np.float64), labels,
                                          request.target_segment, plane=plane, band=self.config.support_band)
        ranked = candidates_from_wire(c, model.n_arm, order)
        try:
            result = planner.plan(scene, q0, ranked, planner=request.planner, seed=request.seed, time_budget=budget)
        except NoPathError as e:
            reasons: dict[str, int] = {}
            for a in e.attempts:
                reasons[a.reason] = reasons.get(a.reason, 0) + 1
            code = p.ErrorCode.TIMEOUT if e.attempts and all(a.reason == "timeout" for a in e.attempts[-1:]) \
                and len(e.attempts) < len(ranked) else p.ErrorCode.NO_PATH
            raise p.ProtocolError(code, f"no path to any of {len(e.attempts)} candidates tried: {e}"[:3000],
                                  {"tried": len(e.attempts), **{k: v for k, v in list(reasons.items())[:16]}},
                                  stage="plan") from None
        except PlanningError as e:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, str(e), stage="plan") from None
        segments = {name: (int(a), int(b)) for name, a, b in result.segments}
        traj = p.Trajectory(joint_names=list(result.joint_names), positions=np.asarray(result.positions),
                            times=np.asarray(result.times), segments=segments)
        tried = [p.RankedCandidate(index=int(order[a.rank]), score=0.0 if a.reason != "ok" else 1.0,
                                   status="chosen" if a.reason == "ok" else "no_path") for a in result.attempts]
        ms = (time.perf_counter() - t0) * 1e3
        self._log(ctx, model, result, ms)
        return p.Plan(chosen=int(order[result.rank]), trajectory=traj,
                      approach_at=int(result.segment("approach")[0]), close_at=int(result.close_index),
                      tried=tried, ms=ms)

    def _log(self, ctx: CallContext, model: RobotModel, result: PlanResult, ms: float) -> None:
        """The planned motion as a robot animation on its own time line ``plan_time`` [s]: the arm as a stick
        figure through its joint origins, the palm frame, and the palm's path."""
        ctx.log.scalar("timings/plan", ms)
        if not ctx.log.enabled:
            return
        import pinocchio as pin
        import rerun as rr

        n_arm = model.n_arm
        data = model.model.createData()
        step = max(1, len(result.times) // 150)
        palm = []
        for k in range(0, len(result.times), step):
            q = result.positions[k]
            q_full = model.q_full(q[:n_arm], q[n_arm:])
            pin.forwardKinematics(model.model, data, q_full)
            T = model.fk(q_full)
            joints = np.array([data.oMi[j].translation for j in range(1, model.model.njoints)])
            palm.append(T[:3, 3])
            ctx.log.set_time("plan_time", seconds=float(result.times[k]))
            ctx.log.raw("world/robot/arm", rr.LineStrips3D([np.vstack([joints[:n_arm], T[:3, 3]])],
                                                          radii=0.01, colors=[90, 90, 110]))
            ctx.log.transform("world/robot/palm", T, axis_length=0.06)
        ctx.log.points("world/planned_palm_path", np.array(palm), colors=[0, 200, 255], radii=0.004)


def build(ctx: BuildContext, config: PlanningConfig = PlanningConfig()) -> Service:
    caller = Caller(ctx.session)
    handler = PlanningHandler(RobotCache(caller, ctx.builtin_robots), config)
    return Service(ctx.session, "planning", ctx.instance, [Verb("plan", p.PlanRequest, handler.plan)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   closers=[caller.close])
