"""The ``adapter`` service of the real WAM and BarrettHand over CAN (``stairgrasp serve adapter:wam``): the same
verbs as the simulated STAIR 2's, so a lab swaps one for the other and runs the same requests.

Verbs: ``capture`` (a depth frame from the configured camera source and the arm's state), ``state``,
``execute`` (the planned grasp through the driver and the 500 Hz loop: ``execute.execute_grasp``), ``describe``
(the robot's description: STAIR 2's, the WAM 7-DOF with a BarrettHand BH8-280, unless configured) and
``estop`` (the loop to idle at once). The instance key is the robot's name, as for every adapter: this adapter
and the simulated one serve the same robot, so a deployment runs one of them.

Configuration (``WamAdapterConfig``): the bus (``socketcan`` and its channel for a real arm; ``virtual`` for the
simulated puck bus, ``puck_bus.py``, backed by a MuJoCo world of ``scene`` in this process), the camera source
(``sim``: the virtual bus's world's time-of-flight camera; ``file``: one frame from an ``.npz`` with ``depth``
(H, W) [m], ``K`` (3, 3) and ``T_world_camera`` (4, 4), validated when the adapter starts), and the approach's
guard (PD effort [N m] that stops it at contact).

What an execution reports: ``lifted`` and ``held`` from the fingers (held when two or more finger pucks stopped
short of 90% of their travel after the lift and the hold: a guess, which a real cell checks with its camera); on
the virtual bus the simulated world's verdict is the report's (an object 10 cm up), the fingers' in the message.
A fault of the arm (a silent puck, bus-off, a safety fault, limits) is the typed error ``execution_failed``
naming it; ``state`` keeps answering with the last positions read; the next ``execute`` enables the arm again
(the safety puck checked first).
The pre-shape: the spread moves to the plan's (``M``) and the fingers open fully (``O``) before the transit (the
fingers' position command to the plan's opening is not built).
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

from ..adapter_service import AdapterService, preshape_index, require_robot_joints
from ..registry import get_robot
from .can_protocol import FINGER_COUNTS_CLOSED, SPREAD_COUNTS_FULL

__all__ = ["CONFIG", "WamAdapter", "WamAdapterConfig", "build"]

log = logging.getLogger(__name__)
FINGER_COUNTS_PER_RAD = FINGER_COUNTS_CLOSED / np.radians(140.0)
SPREAD_COUNTS_PER_RAD = SPREAD_COUNTS_FULL / np.pi
ON_OBJECT = 0.9  # a finger stopped below this share of its travel is on something
LIFT_MIN = 0.10  # [m] on the virtual bus: an object this far up after the lift and hold is held


@dataclass(frozen=True)
class WamAdapterConfig:
    """The WAM adapter's component config (module docstring)."""

    bus: str = "virtual"
    channel: str = "wam0"
    scene: str = "table_box"
    seed: int = 0
    camera: str = "sim"
    camera_file: str | None = None
    guard_torque: float = 30.0
    robot: str = "stair2"

    def __post_init__(self) -> None:
        if self.bus not in ("virtual", "socketcan"):
            raise ValueError(f"bus must be 'virtual' or 'socketcan', got {self.bus!r}")
        if self.camera not in ("sim", "file"):
            raise ValueError(f"camera must be 'sim' or 'file', got {self.camera!r}")
        if self.camera == "sim" and self.bus != "virtual":
            raise ValueError("camera 'sim' is the simulated world's: only with bus 'virtual' (use camera 'file')")
        if self.camera == "file" and not self.camera_file:
            raise ValueError("camera 'file' needs camera_file (an .npz with depth, K, T_world_camera)")
        if self.camera == "file":
            _load_frame(self.camera_file)  # a bad file is the config's error, before any bus is opened
        if not 0 < self.guard_torque <= 200:
            raise ValueError(f"guard_torque must be in (0, 200] N m, got {self.guard_torque}")


CONFIG = WamAdapterConfig


def _load_frame(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            depth, K, T = (np.asarray(z[k], np.float64) for k in ("depth", "K", "T_world_camera"))
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"camera_file {path}: not a frame (.npz with depth, K, T_world_camera): {e}") from None
    if depth.ndim != 2 or K.shape != (3, 3) or T.shape != (4, 4) or not (np.all(np.isfinite(K))
                                                                         and np.all(np.isfinite(T))):
        raise ValueError(f"camera_file {path}: depth must be (H, W), K (3, 3), T_world_camera (4, 4), finite")
    return depth, K, T


class WamAdapter:
    """The WAM behind the adapter verbs: the bus, the driver and the running control loop."""

    def __init__(self, config: WamAdapterConfig = WamAdapterConfig()) -> None:
        import can

        from .control import ControlLoop
        from .driver import WamDriver

        self.config = config
        self.entry = get_robot(config.robot)
        self.description = describe_entry(self.entry)
        self.lock = threading.Lock()
        self.world = self.sim = None
        self._frame = _load_frame(config.camera_file) if config.camera == "file" else None
        if config.bus == "virtual":
            from stairgrasp.adapters.stair2.world import SimWorld

            from .puck_bus import SimulatedPuckBus

            self.world = SimWorld.from_scene(config.scene, seed=config.seed)
            lo, hi = self.world.model.jnt_range[[self.world.model.joint(j).id for j in self.entry.arm_joints]].T
            # home is at J2's stop: 0.05 rad inside, since planning refuses a start outside the limits (a real
            # WAM starts on its stops too: move it off them first, docs/wam.md)
            self.world.set_arm(np.clip(np.asarray(self.entry.home_q[:7], dtype=float), lo + 0.05, hi - 0.05))
            self.sim = SimulatedPuckBus(self.world, config.channel).start()
            self.host = can.Bus(interface="virtual", channel=config.channel)
        else:
            self.host = can.Bus(interface="socketcan", channel=config.channel, bitrate=1_000_000)
        self.driver = WamDriver(self.host, timeout=0.3 if config.bus == "virtual" else 0.05)
        self._loop_class = ControlLoop
        self.loop = None
        self.fault = None  # why the arm is not enabled (a WamError), None when it is
        self._q = np.zeros(7)
        self._hand = np.zeros(len(self.entry.hand.joint_names))
        import mujoco

        robot = mujoco.MjModel.from_xml_path(str(self.entry.mjcf_path))
        self._hand_lo, self._hand_hi = robot.jnt_range[[robot.joint(n).id for n in self.entry.hand.joint_names]].T
        self._enable()

    def _enable(self) -> None:
        """Wake the pucks (once), check the safety puck and start a control loop holding the arm; a fault is kept
        in ``fault`` (the adapter keeps serving: ``state`` answers, ``execute`` says why it cannot move)."""
        from .driver import WamError

        try:
            if not self.driver.pucks:
                self.driver.wake()
            self.driver.check_safety()
            # the simulated pucks run in this process and the world steps with the loop's frames: no deadline there
            loop = self._loop_class(self.driver,
                                    deadline_tolerance=float("inf") if self.config.bus == "virtual" else 1.0)
            loop.start()
        except WamError as e:
            log.warning("wam: the arm is not enabled: %s", e)
            self.fault = e
            return
        self.loop, self.fault = loop, None

    def close(self) -> None:
        if self.loop is not None:
            self.loop.stop()
        self.host.shutdown()
        if self.sim is not None:
            self.sim.stop()
        if self.world is not None:
            self.world.close()

    # ---------------------------------------------------------------------------------------- sensing
    def _hand_values(self) -> np.ndarray:
        """The hand's joints (the description's order) from the hand pucks' positions; the last ones read when
        the bus does not answer."""
        from .driver import WamError

        try:
            f1, f2, f3, spread = (self.driver.get(n, "P") for n in (11, 12, 13, 14))
        except WamError:
            return self._hand
        s = spread / SPREAD_COUNTS_PER_RAD
        inner = [f / FINGER_COUNTS_PER_RAD for f in (f1, f2, f3)]
        values = {"f1_spread": s, "f2_spread": s, "f1_inner": inner[0], "f2_inner": inner[1], "f3_inner": inner[2],
                  "f1_outer": inner[0] / 3, "f2_outer": inner[1] / 3, "f3_outer": inner[2] / 3}
        # a finger on its stop reads a hair past it (the encoder's count, a simulated contact's penetration):
        # the state names it at the stop, so that planning takes it as a start
        hand = np.array([values.get(n, 0.0) for n in self.entry.hand.joint_names])
        self._hand = np.clip(hand, self._hand_lo, self._hand_hi)
        return self._hand

    def _arm(self) -> np.ndarray:
        """The arm's joints: the loop's (its last good positions after a fault), or read once when no loop runs;
        the last known when nothing answers."""
        from .driver import WamError

        if self.loop is not None:
            self._q = np.asarray(self.loop.q, dtype=np.float64)
        elif self.driver.pucks:
            try:
                self._q = self.driver.read_positions()
            except WamError:
                pass
        return self._q

    def _state(self) -> p.RobotState:
        return p.RobotState(joint_names=list(self.entry.joint_names),
                            q=np.concatenate([self._arm(), self._hand_values()]).astype(np.float64))

    def state(self, _: p.CaptureRequest, ctx: CallContext) -> p.RobotState:
        return self._state()

    def capture(self, _: p.CaptureRequest, ctx: CallContext) -> p.Capture:
        if self._frame is not None:
            depth, K, T = self._frame
            stamp = 0.0
        else:
            with self.sim.lock:
                frame = self.world.capture()
            depth, K, T, stamp = frame.depth, frame.K, frame.T_world_camera, frame.stamp
        ctx.log.depth("camera/depth", depth, K)
        return p.Capture(frame=frame_to_wire(depth, K, T, stamp, "tof"), state=self._state())

    def describe(self, _: p.DescribeRequest, ctx: CallContext) -> p.RobotDescription:
        return self.description

    # ---------------------------------------------------------------------------------------- motion
    def estop(self, _: p.CaptureRequest, ctx: CallContext) -> p.Ack:
        if self.loop is not None:
            self.loop.estop()
        return p.Ack(ok=True, message="estop: the arm is idle (torques off)")

    def _failed(self, e: object) -> p.ProtocolError:
        code = p.ErrorCode.BAD_REQUEST if getattr(e, "code", "") == "invalid" else p.ErrorCode.EXECUTION_FAILED
        return p.ProtocolError(code, f"{getattr(e, 'code', 'internal')}: {e}", stage="execute",
                               details={"wam": str(getattr(e, "code", "internal"))})

    def execute(self, request: p.ExecuteRequest, ctx: CallContext) -> p.ExecutionReport:
        from .driver import WamError
        from .execute import execute_grasp

        traj = request.trajectory
        require_robot_joints(self.entry, traj)
        spreads = dict(self.entry.hand.spreads)
        if request.spread not in spreads:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"unknown spread {request.spread!r}; the hand has "
                                  f"{sorted(spreads)}", stage="execute")
        q = np.asarray(traj.positions, np.float64)
        times = np.asarray(traj.times, np.float64) - float(traj.times[0])
        preshape = 0
        if 0 <= request.approach_at < len(q):  # where the hand takes its preshape (execute_grasp checks the rest)
            preshape = preshape_index(q[: request.approach_at + 1], len(self.entry.arm_joints),
                                      self.entry.hand.joint_values(request.spread, float(request.opening)))
        z0 = None if self.world is None else self.world.object_positions()[:, 2].copy()
        with self.lock:
            if self.loop is None or not self.loop.running or self.loop.state != "running":
                if self.loop is not None:  # after a fault or an estop: end that loop, enable again (safety first)
                    self.loop.stop()
                self.loop = None
                self._enable()
            if self.loop is None:
                raise self._failed(self.fault)
            try:
                self.driver.check_safety()  # before any motion: a faulted safety puck idles the arm
            except WamError as e:
                self.loop.estop()
                raise self._failed(e) from None
            try:
                run = execute_grasp(self.loop, self.driver, times, q[:, :7], request.approach_at, request.close_at,
                                    spread=spreads[request.spread], guard_torque=self.config.guard_torque,
                                    preshape_at=preshape)
            except WamError as e:
                raise self._failed(e) from None
        stopped = [c < ON_OBJECT * FINGER_COUNTS_CLOSED for c in run.finger_counts]
        on_object = sum(stopped) >= 2  # two fingers stopped on something hold it against each other
        message = (f"{'held' if on_object else 'failed'}: {sum(stopped)} of 3 fingers stopped on something (finger "
                   f"counts {list(run.finger_counts)})")
        if z0 is not None:  # the simulated world knows: its verdict is the report's (the fingers' is a guess)
            up = float((self.world.object_positions()[:, 2] - z0).max())
            on_object = up >= LIFT_MIN
            message += f"; simulated world: an object up {up:.3f} m: {'held' if on_object else 'not held'}"
        return p.ExecutionReport(executed=True, lifted=on_object, held=on_object, message=message)


def build(ctx: BuildContext, config: WamAdapterConfig = WamAdapterConfig()) -> Service:
    """The adapter service; its instance key is the robot's name."""
    adapter = WamAdapter(config)
    verbs = [Verb("capture", p.CaptureRequest, adapter.capture), Verb("state", p.CaptureRequest, adapter.state),
             Verb("execute", p.ExecuteRequest, adapter.execute),
             Verb("describe", p.DescribeRequest, adapter.describe), Verb("estop", p.CaptureRequest, adapter.estop)]
    return AdapterService(adapter, ctx.session, "adapter", adapter.entry.name, verbs,
                          workers=max(2, ctx.node.workers), max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                          model_hashes={"robot": adapter.description.hash[:16]})
