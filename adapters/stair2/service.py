"""The ``adapter`` service of the simulated STAIR 2 (instance = robot name ``stair2``).

Verbs: ``capture`` (a ToF depth frame + the robot's state), ``state``, ``execute`` (follow a planned trajectory
to the grasp, close, lift 15 cm, hold, shake; report lifted/held), ``describe`` (the ``RobotDescription`` with
its hash), ``reset`` (load a scene by name or as a JSON document), ``rehearse`` (try grasps on a simulated copy
of the perceived object, ``rehearsal.py``; a private world, never the robot's own). The simulator is not
thread-safe: one lock serialises the verbs that touch it, another the rehearsals; ``describe`` and ``health``
never wait for them.
"""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass, field

import numpy as np

from stairgrasp import protocol as p
from stairgrasp.services.robots import describe_entry
from stairgrasp.services.runtime import BuildContext, CallContext, Service, Verb

from ..adapter_service import AdapterService, SensingVerbs, preshape_index

from .rehearsal import Rehearsal, RehearsalConfig, RehearsalError
from .robot import STAIR2
from .scene import SceneError, list_scenes, load_scene, scene_from_dict
from .trials import Grasp, JointTrajectory, TrialConfig, TrialError, run_trial
from .world import SimWorld

__all__ = ["CONFIG", "SimAdapter", "SimAdapterConfig", "build", "DEFAULT_SCENE"]

log = logging.getLogger(__name__)
DEFAULT_SCENE = "table_box"


@dataclass(frozen=True)
class SimAdapterConfig:
    """The simulated robot's component config: the scene it starts in (a name or a scene file), the
    placement / camera-noise seed, and how a trial runs."""

    scene: str = DEFAULT_SCENE
    seed: int = 0
    trial: TrialConfig = field(default_factory=TrialConfig)
    rehearsal: RehearsalConfig = field(default_factory=RehearsalConfig)


CONFIG = SimAdapterConfig


class SimAdapter(SensingVerbs):
    """The simulated robot behind the adapter verbs."""

    def __init__(self, scene: str = DEFAULT_SCENE, seed: int = 0, trial: TrialConfig = TrialConfig(),
                 rehearsal: RehearsalConfig = RehearsalConfig()) -> None:
        from stairgrasp.services.robots import RobotCache

        self.entry = STAIR2
        self.description = describe_entry(STAIR2)
        self.trial = trial
        self.world = SimWorld.from_scene(scene, seed=seed)
        self.lock = threading.Lock()
        self.n_arm = len(STAIR2.arm_joints)
        self.rehearsal = Rehearsal(self.world.scene.table, rehearsal)
        self.rehearsal_lock = threading.Lock()
        self._robots = RobotCache(builtin=lambda r: self.description if r == self.entry.name else None)

    def close(self) -> None:
        self.world.close()
        self.rehearsal.close()

    def reset(self, request: p.ResetRequest, ctx: CallContext) -> p.Ack:
        text = request.scene.strip()
        try:
            if not text.startswith("{") and text not in list_scenes():
                # a name over the wire is a shipped scene's: never a path on this host (scene files beside the
                # adapter are its config's, ``SimAdapterConfig.scene``)
                raise SceneError(f"unknown scene name {text[:80]!r}")
            if text.startswith("{"):
                doc = json.loads(text)
                if '"mesh"' in text:
                    raise p.ProtocolError(p.ErrorCode.FORBIDDEN, "scene documents sent over the wire may not "
                                          "name mesh files; put the mesh scene on the adapter's host")
                scene = scene_from_dict(doc)
            else:
                scene = load_scene(text)
        except (SceneError, ValueError, RecursionError) as e:  # RecursionError: JSON nested deeper than the stack
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"bad scene: {str(e)[:500]}; shipped scenes: "
                                  f"{list_scenes()}", stage="reset") from None
        with self.lock:
            poses = self.world.reset(scene, seed=request.seed)
        return p.Ack(ok=True, message=f"scene {scene.name}: {len(poses)} objects")

    def execute(self, request: p.ExecuteRequest, ctx: CallContext) -> p.ExecutionReport:
        """Drive the planner's trajectory: transit to the pre-grasp (``approach_at``), then its approach
        waypoints to the close pose (``close_at``) as a guarded move, close, lift, hold, shake. Only the
        waypoints given are driven: no IK is solved here (the grasp contract, docs/architecture.md)."""
        traj = request.trajectory
        names = list(traj.joint_names)
        arm = list(self.entry.arm_joints)
        if names[: self.n_arm] != arm:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"trajectory joints must start with {arm}, got "
                                  f"{names[: self.n_arm]}", stage="execute")
        if not 0 <= request.approach_at <= request.close_at < traj.times.shape[0]:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "approach_at and close_at must be waypoint indices "
                                  "with approach_at <= close_at", stage="execute")
        a, c = request.approach_at, request.close_at
        q = np.asarray(traj.positions[: c + 1, : self.n_arm])
        t = np.asarray(traj.times[: a + 1]) - float(traj.times[0])
        try:
            grasp = Grasp(q_arm=q[c], spread=request.spread, opening=request.opening, approach=q[a:c + 1])
            path = JointTrajectory(times=t, q=q[: a + 1]) if t.size >= 2 else None
            rows = np.asarray(traj.positions[: a + 1])
            k = preshape_index(rows, self.n_arm, grasp.q_hand) \
                if list(names[self.n_arm:]) == list(self.entry.hand.joint_names) else 0
            transit_hand = rows[0, self.n_arm:] if k > 0 else None  # the plan pre-shapes at the pre-grasp
            with self.lock:
                start = self.world.q_arm()
                if np.abs(start - q[0]).max() > 0.05:
                    raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "the trajectory does not start at the robot's "
                                          f"state (off by {np.abs(start - q[0]).max():.3f} rad)", stage="execute")
                result = run_trial(self.world, grasp, self.trial, fast=path is None, trajectory=path,
                                   transit_hand=None if path is None else transit_hand)
        except TrialError as e:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"cannot execute: {e}", stage="execute") from None
        if result.palm_path.shape[0]:
            ctx.log.points("world/executed_palm_path", result.palm_path[:, 1:], radii=0.003)
        message = "held" if result.held else f"failed at {result.failure}"
        if result.approach_contact is not None:
            message = (f"approach stopped {1e3 * result.approach_shortfall:.0f} mm short at "
                       f"{result.approach_contact}; {message}")
        return p.ExecutionReport(executed=result.failure not in ("pregrasp", "trajectory"), lifted=bool(result.lifted),
                                 held=bool(result.held), message=message)


    def rehearse(self, request: p.RehearseRequest, ctx: CallContext) -> p.Rehearsal:
        """Each grasp's fast trial on a copy of the perceived target (``rehearsal.py``), from the planner's
        approach chain (``Grasp.planned``; a grasp without one fails at ``pregrasp`` as in the trials), each
        chain solved only when its grasp's turn comes."""
        q = np.asarray(request.q_arm, np.float64)
        if q.shape[1] != self.n_arm:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"q_arm must have {self.n_arm} columns (the arm "
                                  f"joints {list(self.entry.arm_joints)}), got {q.shape[1]}", stage="rehearse")
        unknown = sorted(set(request.spread) - set(self.entry.hand.spread_names))
        if unknown:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"unknown spread(s) {unknown}; this hand has "
                                  f"{list(self.entry.hand.spread_names)}", stage="rehearse")
        model = self._robots.get(self.entry.name).model
        grasps = (Grasp.planned(model, q[k], request.spread[k], float(request.opening[k])) for k in range(q.shape[0]))
        try:
            with self.rehearsal_lock:
                self.rehearsal.table = self.world.scene.table  # the workcell's table footprint (not its objects)
                run = self.rehearsal.run(np.asarray(request.points, np.float64), np.asarray(request.plane.normal),
                                         float(request.plane.offset), grasps, request.stop_at_first_held,
                                         stop=lambda: _out_of_time(ctx))
        except (TrialError, RehearsalError) as e:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"cannot rehearse: {e}", stage="rehearse") from None
        held = [bool(r.held) for r in run.results]
        ctx.log.text(f"rehearsal: {sum(held)} of {len(held)} held on a {run.mass:.3f} kg copy, {run.wall_s:.2f} s")
        return p.Rehearsal(held=held, lifted=[bool(r.lifted) for r in run.results],
                           failure=[r.failure or "" for r in run.results], mass=run.mass,
                           message=f"{len(held)} of {q.shape[0]} tried in {run.wall_s:.2f} s")


def _out_of_time(ctx: CallContext, margin_s: float = 1.5) -> bool:
    """Whether the call was cancelled or has less than one more rehearsal trial (and the reply) left."""
    left = ctx.remaining()
    return ctx.cancelled.is_set() or (left is not None and left < margin_s)


def build(ctx: BuildContext, config: SimAdapterConfig = SimAdapterConfig()) -> Service:
    """The adapter service; its instance key is the robot's name whatever ``ctx.instance`` says."""
    adapter = SimAdapter(config.scene, config.seed, config.trial, config.rehearsal)
    verbs = [Verb("capture", p.CaptureRequest, adapter.capture), Verb("state", p.CaptureRequest, adapter.state),
             Verb("execute", p.ExecuteRequest, adapter.execute), Verb("describe", p.DescribeRequest,
                                                                      adapter.describe),
             Verb("reset", p.ResetRequest, adapter.reset), Verb("rehearse", p.RehearseRequest, adapter.rehearse)]
    return AdapterService(adapter, ctx.session, "adapter", adapter.entry.name, verbs,
                           workers=max(2, ctx.node.workers), max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                           model_hashes={"robot": adapter.description.hash[:16]})
