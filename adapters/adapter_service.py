"""What every simulated robot's ``adapter`` service shares: the ``Service`` that also answers the robot's
description key (DESIGN.md "Zenoh"), and the ``capture`` / ``state`` / ``describe`` verbs over a world that
has ``capture()`` (a ``DepthFrame``) and ``state()`` (the arm's then the hand's joint values)."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from stairgrasp import protocol as p
from stairgrasp.services.convert import frame_to_wire
from stairgrasp.services.robot_model.entry import RobotEntry
from stairgrasp.services.runtime import CallContext, Service

__all__ = ["AdapterService", "SensingVerbs", "preshape_index", "require_robot_joints"]


def require_robot_joints(entry: RobotEntry, trajectory: p.Trajectory) -> None:
    """Refuse (``bad_request`` at execute) a trajectory whose joints are not the robot's, in its order."""
    names = list(trajectory.joint_names)
    if names != list(entry.joint_names):
        raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"trajectory joints must be {list(entry.joint_names)}, got "
                              f"{names}", stage="execute")


def preshape_index(positions: np.ndarray, n_arm: int, preshape: np.ndarray, tol: float = 1e-6) -> int:
    """The waypoint at which a plan's hand takes its preshape: 0 when it does so in place at the start (the
    planner's first choice), else the first row whose hand joints are the preshape, once the arm has moved (the
    planner pre-shapes at the pre-grasp when the hand cannot take the preshape at the start: the WAM's home
    folds the hand beside its shoulder, where a spread finger strikes the upper arm; ``planning.plan``).
    ``positions`` (N, n_arm + n_hand): the trajectory's rows up to the approach's start; a plan whose hand never
    reaches ``preshape`` there gives 0."""
    arm, hand = positions[:, :n_arm], positions[:, n_arm:]
    if hand.shape[1] != np.shape(preshape)[0] or hand.shape[0] == 0:
        return 0
    at = np.flatnonzero(np.all(np.abs(hand - preshape) <= tol, axis=1))
    if at.size == 0 or np.abs(arm[: at[0] + 1] - arm[0]).max() <= tol:
        return 0
    return int(at[0])


class SensingVerbs:
    """``capture``, ``state`` and ``describe`` of a simulated robot: ``world`` (``capture()``, ``state()``),
    ``entry`` (its ``RobotEntry``), ``description`` (its wire description) and ``lock`` (serialises the verbs
    that touch the simulator) are set by the adapter."""

    world: Any
    entry: RobotEntry
    description: p.RobotDescription
    lock: threading.Lock

    def _state(self) -> p.RobotState:
        """The joints as the world has them, the hand's clipped to their ranges: a finger pressed on its stop
        sits a hair past it in MuJoCo (soft limits), and planning takes the state as a start within the limits."""
        q = np.array(self.world.state(), np.float64)
        lo, hi = self._hand_ranges()
        n_arm = len(self.entry.arm_joints)
        q[n_arm:] = np.clip(q[n_arm:], lo, hi)
        return p.RobotState(joint_names=list(self.entry.joint_names), q=q)

    def _hand_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        ranges = getattr(self, "_hand_range_cache", None)
        if ranges is None:
            model = self.world.model
            ids = [model.joint(name).id for name in self.entry.hand.joint_names]
            ranges = self._hand_range_cache = (model.jnt_range[ids, 0].copy(), model.jnt_range[ids, 1].copy())
        return ranges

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


class AdapterService(Service):
    """An adapter's Service, which also answers its robot's description key with the pre-encoded description
    (the callback only sends bytes); closing it closes the adapter."""

    def __init__(self, adapter: Any, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.adapter = adapter
        self._description_payload = p.encode(adapter.description, "description")
        self._description_q: Any = None

    def start(self) -> None:
        super().start()
        key = p.robot_description_key(self.adapter.entry.name)
        payload = self._description_payload
        self._description_q = self.session.declare_queryable(key, lambda q: q.reply(key, payload), complete=True)

    def close(self, grace_s: float = 1.5) -> None:
        if self._description_q is not None:
            self._description_q.undeclare()
            self._description_q = None
        super().close(grace_s)
        self.adapter.close()
