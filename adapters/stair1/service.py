"""The ``adapter`` service of the simulated STAIR 1 at the dishwasher (instance = robot name ``stair1``;
``stairgrasp serve adapter:stair1``).

Verbs: ``capture`` (a ToF depth frame + the robot's state), ``state``, ``execute`` (a trial along the planned
waypoints, ``world.DishwasherWorld.execute``), ``describe`` (the ``RobotDescription``), ``reset`` (scene
``dishwasher``: a new rack of plates from the request's seed). One lock serialises the verbs that touch the
simulator; ``describe`` never waits for it.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import numpy as np

from stairgrasp import protocol as p
from stairgrasp.services.convert import frame_to_wire
from stairgrasp.services.robots import describe_entry
from stairgrasp.services.runtime import BuildContext, CallContext, Service, Verb

from .robot import STAIR1
from .world import DishwasherWorld, WorldError

__all__ = ["CONFIG", "DishwasherAdapter", "DishwasherAdapterConfig", "SCENES", "build"]

log = logging.getLogger(__name__)
SCENES = ("dishwasher",)


@dataclass(frozen=True)
class DishwasherAdapterConfig:
    """The simulated STAIR 1's component config: the plates' seed and how many stand in the rack."""

    seed: int = 0
    plates: int = 3

    def __post_init__(self) -> None:
        if not 1 <= self.plates <= 6:
            raise ValueError(f"plates must be 1..6, got {self.plates}")


CONFIG = DishwasherAdapterConfig


class DishwasherAdapter:
    """The simulated STAIR 1 behind the adapter verbs."""

    def __init__(self, config: DishwasherAdapterConfig = DishwasherAdapterConfig()) -> None:
        self.entry = STAIR1
        self.description = describe_entry(STAIR1)
        self.world = DishwasherWorld(seed=config.seed, n_plates=config.plates)
        self.lock = threading.Lock()
        self.n_arm = len(STAIR1.arm_joints)

    def close(self) -> None:
        pass

    def _state(self) -> p.RobotState:
        return p.RobotState(joint_names=list(self.entry.joint_names), q=self.world.state())

    def capture(self, _: p.CaptureRequest, ctx: CallContext) -> p.Capture:
        with self.lock:
            frame = self.world.capture()
            state = self._state()
        ctx.log.depth("camera/depth", frame.depth, frame.K)
        return p.Capture(frame=frame_to_wire(frame.depth, frame.K, frame.T_world_camera, frame.stamp, "tof"),
                         state=state)

    def state(self, _: p.CaptureRequest, ctx: CallContext) -> p.RobotState:
        with self.lock:
            return self._state()

    def describe(self, _: p.DescribeRequest, ctx: CallContext) -> p.RobotDescription:
        return self.description

    def reset(self, request: p.ResetRequest, ctx: CallContext) -> p.Ack:
        if request.scene.strip() not in SCENES:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"unknown scene {request.scene.strip()[:60]!r}; this "
                                  f"adapter has {list(SCENES)}", stage="reset")
        with self.lock:
            self.world.reset(request.seed)
        return p.Ack(ok=True, message=f"dishwasher: {len(self.world.plates)} plates, a bowl and a mug (seed "
                                      f"{request.seed})")

    def execute(self, request: p.ExecuteRequest, ctx: CallContext) -> p.ExecutionReport:
        traj = request.trajectory
        names = list(traj.joint_names)
        if names != list(self.entry.joint_names):
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"trajectory joints must be {list(self.entry.joint_names)}"
                                  f", got {names}", stage="execute")
        times = np.asarray(traj.times, np.float64) - float(traj.times[0])
        try:
            with self.lock:
                result = self.world.execute(np.asarray(traj.positions, np.float64), times, request.approach_at,
                                            request.close_at)
        except WorldError as e:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"cannot execute: {e}", stage="execute") from None
        return p.ExecutionReport(executed=result.executed, lifted=result.lifted, held=result.held,
                                 message=result.message)


class _AdapterService(Service):
    """The adapter's Service, which also answers the robot-description key (DESIGN.md "Zenoh")."""

    def __init__(self, adapter: DishwasherAdapter, *args, **kw) -> None:
        super().__init__(*args, **kw)
        self.adapter = adapter
        self._payload = p.encode(adapter.description, "description")
        self._queryable = None

    def start(self) -> None:
        super().start()
        key = p.robot_description_key(self.adapter.entry.name)
        payload = self._payload
        self._queryable = self.session.declare_queryable(key, lambda q: q.reply(key, payload), complete=True)

    def close(self, grace_s: float = 1.5) -> None:
        if self._queryable is not None:
            self._queryable.undeclare()
            self._queryable = None
        super().close(grace_s)
        self.adapter.close()


def build(ctx: BuildContext, config: DishwasherAdapterConfig = DishwasherAdapterConfig()) -> Service:
    """The adapter service; its instance key is the robot's name."""
    adapter = DishwasherAdapter(config)
    verbs = [Verb("capture", p.CaptureRequest, adapter.capture), Verb("state", p.CaptureRequest, adapter.state),
             Verb("execute", p.ExecuteRequest, adapter.execute), Verb("describe", p.DescribeRequest,
                                                                      adapter.describe),
             Verb("reset", p.ResetRequest, adapter.reset)]
    return _AdapterService(adapter, ctx.session, "adapter", adapter.entry.name, verbs,
                           workers=max(2, ctx.node.workers), max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                           model_hashes={"robot": adapter.description.hash[:16]})
