"""Grasp trials in the simulated STAIR 2 world: approach, close, lift, hold, shake; did it hold?

A trial (DESIGN.md "Simulation and how a grasp is judged"; seed 000 section 3.2: "a grasp is defined as
successful if the object can then be lifted up into the air (with no support underneath) without its falling
out of the hand"):

1. reach the pre-grasp: in the full mode, follow a joint trajectory (waypoints and times, from the planner)
   with the arm's position servos (robot.xml: PD with the WAM's effort limits); in the fast mode place the
   arm there kinematically. The pre-grasp is the first of the grasp's approach waypoints (``Grasp.approach``:
   the planner's approach chain, the close pose moved back along -out); the trial solves no IK for it. The
   hand is preshaped to the grasp's spread and opening (``BARRETT_HAND.joint_values``).
2. approach, a guarded move (docs/architecture.md "The grasp contract"): the servos follow the approach
   waypoints to the close pose (``Grasp.q_arm``, the candidate's checked pose), the palm at
   ``approach_speed``, and stop at the first contact of the palm or a knuckle with anything; the trial
   reports where the palm was when the hand closed (``TrialResult.T_world_palm_close``) and what stopped it;
3. close: ``HandController`` closes the fingers with their torque limits and TorqueSwitch breakaway;
4. lift: the palm moves straight up 15 cm and, while the object in the hand still touches the table or its
   lowest point is less than ``min_clearance`` (5 cm) above it, goes on up in ``lift_step`` (5 cm) steps to at
   most ``max_lift_height`` (45 cm) ("lifted up into the air, with no support underneath": a ring held by its
   rim, or a long object held at one end, hangs below the hand); hold 2 s (fast mode: ``fast_hold_s``) ->
   ``lifted``;
5. shake: the wrist rolls +-0.3 rad about out while the palm sways +-3 cm sideways at 2 Hz for 1 s, then a
   short settle -> ``held``.

An object counts as lifted/held when a hand geom touches it, the table does not, and its lowest point is at
least ``min_clearance`` (5 cm) above the table top. In clutter any one object held counts (seed 000 6.4).

That is the default test, ``TrialConfig(test="lift_shake")``. ``test="raise_lower"`` is seed 002's instead
(section II-C step 8: "the object was raised up and lowered down over the course of ten seconds"; "if the
object fell or was not successfully grasped, the trial was deemed a failure"), the same in both modes: after
the close the palm rises ``lift_height`` (15 cm) in ``raise_s`` (5 s) from where it is when the hand has closed
(step 4's lift starts from the servos' reference, which is below the palm when fingertips on the table stopped
the approach), and on until the object is clear as in step 4, at the same pace; after a short settle the
object must be in the hand and clear of the table (``lifted``, judged as above); then the palm comes down
``lower_height`` (10 cm) in ``lower_s`` (5 s) and, after a short settle, the object must still be in the hand
and off the table (``held``: a hand geom touches it, the table does not, its lowest point is above the table
top). The palm ends 5 cm above where it was when the hand had closed, so an object that rested on the table
when grasped and has neither slipped nor turned in the hand hangs 5 cm clear: one still off the table is held
by the hand, not put down. No hold, no shake.

The lift and shake are resolved-rate control on a kinematic reference: each control tick a damped
least-squares step (MuJoCo's site Jacobian) moves the reference joint vector towards the moving palm target,
with a null-space pull towards the current configuration, clipped to the joint limits; the servos track the
reference. The arm configuration at the grasp and the approach are inputs: the trial does not care how they
were found. (A ``Grasp`` given without an approach -- hand-written tests, the trials micro-benchmark -- gets
one solved here by DLS from the grasp back along -out; the planned path never takes that branch.)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from stairgrasp.services.validation import require_at_least, require_non_negative, require_positive

from .hand_control import HandController, HandControlConfig, set_hand
from .robot import BARRETT_HAND
from .world import SimWorld

__all__ = [
    "ArmKinematics",
    "Grasp",
    "JointTrajectory",
    "TRIAL_TESTS",
    "TrialConfig",
    "TrialError",
    "TrialResult",
    "run_trial",
]

log = logging.getLogger(__name__)


class TrialError(ValueError):
    """A trial's inputs are malformed (shapes, limits, times)."""


TRIAL_TESTS = ("lift_shake", "raise_lower")
"""How a grasp is judged: ``lift_shake`` (the default: lift, hold, shake; seed 000 section 3.2 and DESIGN.md) or
``raise_lower`` (seed 002 section II-C: raised up and lowered down over ten seconds)."""


@dataclass(frozen=True)
class TrialConfig:
    """Trial settings (DESIGN.md: lift 15 cm, hold 2 s, then shake; or seed 002's raise and lower).

    Attributes:
        test: how the grasp is judged, one of ``TRIAL_TESTS`` (module docstring): ``lift_shake`` (default) or
            ``raise_lower`` (seed 002's).
        approach_distance: pre-grasp offset back along out [m] (10 cm).
        approach_speed: palm speed on the approach [m/s].
        close_timeout_s: longest the fingers may take to stop [s].
        lift_height, lift_s: palm rise [m] and its duration [s].
        max_lift_height, lift_step: while the object in the hand is not yet clear of the table (touching it, or
            less than ``min_clearance`` above it), the lift goes on in steps of ``lift_step`` [m], at the
            lift's speed, up to ``max_lift_height`` [m] in all.
        hold_s: hold after the lift [s] (full mode); fast_hold_s the same in the fast mode.
        shake_s, shake_hz, shake_roll, shake_sway: shake duration [s], frequency [Hz], wrist roll amplitude
            about out [rad], sideways palm amplitude along world y [m].
        settle_s: still time before each judgement and after the trajectory [s].
        min_clearance: the object's lowest point must be this far above the table top [m] (after the lift;
            in ``raise_lower``, at the top of the raise).
        raise_s, lower_height, lower_s: ``raise_lower`` only: the raise of ``lift_height`` takes ``raise_s``
            [s] (the steps on until clear go at its pace); the palm then comes down ``lower_height`` [m] (at
            most ``lift_height``) in ``lower_s`` [s] (seed 002: "over the course of ten seconds": 5 s up, 5 s
            down).
        control_every: physics steps per resolved-rate tick.
        damping: damped least-squares lambda [m, rad].
        max_joint_speed: joint trajectories faster than this are refused [rad/s] (robot entry: 2 rad/s).
        hand: the finger controller's settings.
    """

    approach_distance: float = 0.10
    approach_speed: float = 0.2
    close_timeout_s: float = 2.0
    lift_height: float = 0.15
    lift_s: float = 1.0
    max_lift_height: float = 0.45
    lift_step: float = 0.05
    hold_s: float = 2.0
    fast_hold_s: float = 0.3
    shake_s: float = 1.0
    shake_hz: float = 2.0
    shake_roll: float = 0.3
    shake_sway: float = 0.03
    settle_s: float = 0.2
    min_clearance: float = 0.05
    test: str = "lift_shake"
    raise_s: float = 5.0
    lower_height: float = 0.10
    lower_s: float = 5.0
    control_every: int = 4
    damping: float = 0.02
    max_joint_speed: float = 2.0
    hand: HandControlConfig = field(default_factory=HandControlConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.test, str) or self.test not in TRIAL_TESTS:
            raise TrialError(f"test must be one of {TRIAL_TESTS}, got {self.test!r}")
        require_positive(self, ("approach_distance", "approach_speed", "close_timeout_s", "lift_height", "lift_s",
                                "shake_hz", "min_clearance", "damping", "max_joint_speed", "raise_s", "lower_s"),
                         TrialError)
        require_non_negative(self, ("hold_s", "fast_hold_s", "shake_s", "shake_roll", "shake_sway", "settle_s",
                                    "lower_height"), TrialError)
        if self.test == "raise_lower" and not self.lower_height <= self.lift_height:
            raise TrialError(f"lower_height ({self.lower_height}) must be <= lift_height ({self.lift_height}) in "
                             "the raise_lower test: the palm may not come down below where the hand closed")
        require_at_least(self, ("control_every",), 1, TrialError)
        if not self.max_lift_height >= self.lift_height:
            raise TrialError(f"max_lift_height ({self.max_lift_height}) must be >= lift_height ({self.lift_height})")
        if not self.lift_step > 0:
            raise TrialError(f"lift_step must be > 0, got {self.lift_step}")


@dataclass(frozen=True)
class Grasp:
    """What to execute: the arm at the grasp, the approach to it, and the hand's preshape.

    Attributes:
        q_arm: (7,) arm joints j1..j7 at the close pose [rad] (the candidate's).
        spread: a ``BARRETT_HAND`` spread name (``power``, ``balanced``).
        opening: the preshape, 0 = open .. 1 = closed.
        approach: (K, 7) arm waypoints [rad] from the pre-grasp (row 0) to the close pose (row K-1 = q_arm):
            the planner's approach chain; K = 0 means the planner found none (the trial then fails at
            ``pregrasp`` without simulating); None: the trial solves one itself (not for planned grasps).
    """

    q_arm: np.ndarray
    spread: str = "power"
    opening: float = 0.0
    approach: np.ndarray | None = None

    def __post_init__(self) -> None:
        q = np.array(self.q_arm, dtype=np.float64)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise TrialError(f"q_arm must be 7 finite joint angles [rad], got shape {q.shape}")
        q.flags.writeable = False
        object.__setattr__(self, "q_arm", q)
        if self.approach is not None:
            a = np.array(self.approach, dtype=np.float64).reshape(-1, 7)
            if not np.all(np.isfinite(a)):
                raise TrialError("approach waypoints must be finite")
            if len(a) and np.abs(a[-1] - q).max() > 1e-6:
                raise TrialError("the approach must end at the grasp's q_arm (the close pose)")
            a.flags.writeable = False
            object.__setattr__(self, "approach", a)
        try:
            BARRETT_HAND.joint_values(self.spread, self.opening)
        except ValueError as e:
            raise TrialError(str(e)) from e

    @property
    def q_hand(self) -> np.ndarray:
        """(8,) hand joint values of the preshape [rad], in ``BARRETT_HAND.joint_names`` order."""
        return BARRETT_HAND.joint_values(self.spread, self.opening)

    @classmethod
    def planned(cls, model: object, q_arm: np.ndarray, spread: str, opening: float) -> Grasp:
        """A candidate's grasp with the approach planning gives it: ``approach_chain`` on the robot ``model``
        (a ``RobotModel``) with the planning defaults; no rows when it has none (the trial then fails at
        ``pregrasp``). What the fast trials of the offline tools and the adapter's rehearsal run."""
        from stairgrasp.services.planning import PlanningConfig, approach_chain

        q = np.asarray(q_arm, dtype=np.float64)
        cfg = PlanningConfig()
        chain = approach_chain(model, q, cfg.pregrasp_distance, cfg.approach_step,  # type: ignore[arg-type]
                               cfg.max_ik_jump)
        return cls(q, spread, float(opening), approach=np.zeros((0, q.shape[0])) if chain is None else chain)


@dataclass(frozen=True)
class JointTrajectory:
    """Arm waypoints (K, 7) [rad] at times (K,) [s] from 0, strictly increasing; linear in between."""

    times: np.ndarray
    q: np.ndarray

    def __post_init__(self) -> None:
        t = np.array(self.times, dtype=np.float64)
        q = np.array(self.q, dtype=np.float64)
        if t.ndim != 1 or q.shape != (t.size, 7) or t.size < 2:
            raise TrialError(f"need times (K,) and q (K, 7) with K >= 2, got {t.shape} and {q.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise TrialError("trajectory times and waypoints must be finite")
        if abs(t[0]) > 1e-9 or np.any(np.diff(t) <= 0):
            raise TrialError("trajectory times must start at 0 and increase strictly")
        for arr in (t, q):
            arr.flags.writeable = False
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "q", q)

    def sample(self, t: float) -> np.ndarray:
        """The arm reference at time t [s] (held at the ends). Shape (7,)."""
        t = min(max(t, 0.0), float(self.times[-1]))
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.times.size - 2))
        s = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        return (1 - s) * self.q[k] + s * self.q[k + 1]

    @classmethod
    def straight(cls, q_from: np.ndarray, q_to: np.ndarray, speed: float = 1.0) -> JointTrajectory:
        """A joint-space line from q_from to q_to, its slowest joint at most ``speed`` [rad/s]."""
        q_from, q_to = np.asarray(q_from, dtype=np.float64), np.asarray(q_to, dtype=np.float64)
        duration = max(float(np.abs(q_to - q_from).max()) / speed, 0.1)
        return cls(np.array([0.0, duration]), np.stack([q_from, q_to]))


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one trial.

    Attributes:
        lifted: an object was held clear of the table after the lift and hold.
        held: it was still held after the shake.
        object: the name of the object in the hand after the lift (None if none was).
        clearance_lift, clearance_shake: that object's lowest point above the table top after the hold and
            after the shake [m] (``raise_lower``: at the top of the raise and at the end of the lowering; nan
            when there is no such object).
        fingers_in_contact: fingers touching an object when the hand had closed (0..3).
        failure: the first stage that failed (``pregrasp``, ``trajectory``, ``close``, ``lift``, then ``shake``
            or, in ``raise_lower``, ``lower``), None when held.
        mode: ``fast`` or ``full``; sim_time: simulated seconds the trial took.
        palm_path: (N, 4) rows (t [s] from the trial's start, palm x, y, z in the world [m]), the measured
            palm at every control tick from the pre-grasp on (for recording and review).
        T_world_palm_close: (4, 4) the measured palm pose when the hand began to close (nan before).
        approach_contact: the geom whose contact with the palm or a knuckle stopped the guarded approach
            (None when the approach reached the close pose untouched).
        approach_shortfall: how far the palm stopped from the close pose when the hand began to close [m]
            (nan when the approach was not run).
        test: the test that judged it (``TrialConfig.test``).
    """

    lifted: bool
    held: bool
    object: str | None
    clearance_lift: float
    clearance_shake: float
    fingers_in_contact: int
    failure: str | None
    mode: str
    sim_time: float
    palm_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    T_world_palm_close: np.ndarray = field(default_factory=lambda: np.full((4, 4), np.nan))
    approach_contact: str | None = None
    approach_shortfall: float = math.nan
    test: str = "lift_shake"


def _rot_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Small rotation taking R to R_target, world frame [rad]. Shape (3,)."""
    return 0.5 * sum(np.cross(R[:, i], R_target[:, i]) for i in range(3))


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, dtype=np.float64), angle)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


class ArmKinematics:
    """Palm forward kinematics and damped least-squares steps for the arm, on a private ``MjData``.

    Args:
        world: the world whose model to use (its state is not touched).
        damping: DLS lambda.
    """

    def __init__(self, world: SimWorld, damping: float = 0.02) -> None:
        m = world.model
        self.model = m
        self._data = mujoco.MjData(m)
        self._qadr = world.arm_qadr
        self._dadr = world.arm_dadr
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, BARRETT_HAND.palm_site)
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in world.arm_joints]
        self.lo, self.hi = m.jnt_range[jids].T.copy()
        self.damping = damping
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

    def _set(self, q_arm: np.ndarray) -> None:
        self._data.qpos[self._qadr] = q_arm
        mujoco.mj_kinematics(self.model, self._data)
        mujoco.mj_comPos(self.model, self._data)

    def palm_pose(self, q_arm: np.ndarray) -> np.ndarray:
        """T_world_palm (4, 4) at arm joints q_arm (7,) [rad]."""
        self._set(np.asarray(q_arm, dtype=np.float64))
        T = np.eye(4)
        T[:3, :3] = self._data.site_xmat[self._site].reshape(3, 3)
        T[:3, 3] = self._data.site_xpos[self._site]
        return T

    def step_towards(self, q_arm: np.ndarray, T_target: np.ndarray, q_posture: np.ndarray | None = None,
                     posture_gain: float = 0.05) -> tuple[np.ndarray, float]:
        """One DLS step from q_arm (7,) towards the palm pose T_target (4, 4), clipped to the joint limits.

        Returns (new q_arm (7,), the palm error before the step: position [m] + rotation [rad] norm).
        """
        T = self.palm_pose(q_arm)
        e = np.concatenate([T_target[:3, 3] - T[:3, 3], _rot_error(T_target[:3, :3], T[:3, :3])])
        mujoco.mj_jacSite(self.model, self._data, self._jacp, self._jacr, self._site)
        J = np.vstack([self._jacp[:, self._dadr], self._jacr[:, self._dadr]])  # (6, 7)
        JJt = J @ J.T + self.damping ** 2 * np.eye(6)
        dq = J.T @ np.linalg.solve(JJt, e)
        if q_posture is not None:
            N = np.eye(7) - J.T @ np.linalg.solve(JJt, J)
            dq += N @ (posture_gain * (q_posture - q_arm))
        return np.clip(q_arm + dq, self.lo, self.hi), float(np.linalg.norm(e))

    def solve(self, q_init: np.ndarray, T_target: np.ndarray, q_posture: np.ndarray | None = None,
              tol: float = 1e-4, max_iter: int = 200) -> tuple[np.ndarray, bool]:
        """Iterate DLS steps from q_init to T_target. Returns (q_arm (7,), converged within tol)."""
        q = np.asarray(q_init, dtype=np.float64).copy()
        for _ in range(max_iter):
            q_new, err = self.step_towards(q, T_target, q_posture)
            if err < tol:
                return q, True
            q = q_new
        return q, self.step_towards(q, T_target)[1] < tol


class _Trial:
    """One trial's running state: the world, the hand controller and the arm reference."""

    def __init__(self, world: SimWorld, config: TrialConfig) -> None:
        self.w = world
        self.m, self.d = world.model, world.data
        self.cfg = config
        self.kin = ArmKinematics(world, config.damping)
        self.hand = HandController(self.m, config=config.hand)
        self.hand_active = False  # until close(), the servos hold the preshape set_hand gave them
        self.dt = float(self.m.opt.timestep)
        self.q_ref = world.q_arm()
        self.t0 = float(self.d.time)
        act = world.arm_actuators
        if np.any(act < 0):
            raise TrialError("every arm joint needs a position actuator in robot.xml")
        self._act = act
        self._table = world.table_geom
        self._hand_mask = world.hand_geoms
        self._palm_site = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, BARRETT_HAND.palm_site)
        self.path: list[tuple[float, float, float, float]] = []
        self.recording = False
        self._obj_of_geom = world.object_of_geom
        names = [mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(self.m.ngeom)]
        self._palm_side = self._hand_mask & np.array([("palm" in n or "knuckle" in n) for n in names], dtype=bool)
        self._geom_names = names

    def record(self) -> None:
        if self.recording:
            self.path.append((float(self.d.time) - self.t0, *map(float, self.d.site_xpos[self._palm_site])))

    def physics(self, n: int) -> None:
        """n physics steps with the arm servos at q_ref and the finger controller running."""
        self.d.ctrl[self._act] = self.q_ref
        if not self.hand_active:
            mujoco.mj_step(self.m, self.d, nstep=n)
        else:
            for _ in range(n):
                self.hand.step(self.m, self.d)
                mujoco.mj_step(self.m, self.d)
        self.record()

    def hold(self, seconds: float) -> None:
        self.physics(int(round(seconds / self.dt)))

    def follow(self, traj: JointTrajectory, guarded: bool = False) -> str | None:
        """Follow ``traj`` with the servos. ``guarded``: stop at the first palm or knuckle contact, the reference
        then held where the arm is; returns the name of the geom touched, or None when the end was reached."""
        steps = int(math.ceil(float(traj.times[-1]) / self.dt))
        k = 0
        while k < steps:
            self.q_ref = np.clip(traj.sample((k + self.cfg.control_every) * self.dt), self.kin.lo, self.kin.hi)
            self.physics(self.cfg.control_every)
            k += self.cfg.control_every
            touched = self.palm_side_contact() if guarded else None
            if touched is not None:
                self.q_ref = self.w.q_arm()
                return touched
        return None

    def palm_side_contact(self) -> str | None:
        """The name of a geom (not of the hand) that the palm or a knuckle touches now, else None."""
        for c in self.d.contact[: self.d.ncon]:
            a, b = int(c.geom1), int(c.geom2)
            for mine, other in ((a, b), (b, a)):
                if self._palm_side[mine] and not self._hand_mask[other]:
                    return self._geom_names[other] or f"geom {other}"
        return None

    def move_palm(self, target_at: Callable[[float], np.ndarray], duration: float, q_posture: np.ndarray | None) -> None:
        """Track a moving palm target T(s), s = time / duration in [0, 1], with resolved-rate ticks."""
        n_ticks = max(1, int(math.ceil(duration / (self.dt * self.cfg.control_every))))
        for i in range(1, n_ticks + 1):
            T = target_at(i / n_ticks)
            self.q_ref, _ = self.kin.step_towards(self.q_ref, T, q_posture)
            self.physics(self.cfg.control_every)

    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Per object: touched by the hand (n_obj,) bool, touching the table (n_obj,) bool."""
        n = len(self.w.object_names)
        by_hand, on_table = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        if self.d.ncon:
            g = np.asarray(self.d.contact.geom[: self.d.ncon])  # (ncon, 2)
            for a, b in ((0, 1), (1, 0)):
                obj = self._obj_of_geom[g[:, a]]
                hit = obj >= 0
                by_hand[obj[hit & self._hand_mask[g[:, b]]]] = True
                on_table[obj[hit & (g[:, b] == self._table)]] = True
        return by_hand, on_table

    def in_hand(self, min_clearance: float | None = None) -> tuple[int | None, float]:
        """The object held clear of the table (index, its clearance [m]), or (None, best clearance); clear means
        touched by the hand, not by the table, and at least ``min_clearance`` [m] (default the config's) above
        it."""
        by_hand, on_table = self.contacts()
        clearance = self.w.object_lowest_z() - self.w.table_top_z
        need = self.cfg.min_clearance if min_clearance is None else min_clearance
        ok = by_hand & ~on_table & (clearance >= need)
        if ok.any():
            k = int(np.argmax(np.where(ok, clearance, -np.inf)))
            return k, float(clearance[k])
        return None, float(clearance[by_hand].max()) if by_hand.any() else math.nan

    def hanging(self) -> bool:
        """An object is in the hand and none of the objects the hand touches is clear of the table yet (each
        touches the table or hangs less than ``min_clearance`` above it): the lift should go on."""
        by_hand, on_table = self.contacts()
        if not by_hand.any():
            return False
        clearance = self.w.object_lowest_z() - self.w.table_top_z
        return not (by_hand & ~on_table & (clearance >= self.cfg.min_clearance)).any()

    def fingers_in_contact(self) -> int:
        return sum(s.inner_contact or s.outer_contact for s in self.hand.contact_state(self.m, self.d))


def _shifted(T: np.ndarray, offset_world: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, 3] = T[:3, 3] + offset_world
    return out


def _smooth(s: float) -> float:
    return s * s * (3.0 - 2.0 * s)


def _timed(kin: ArmKinematics, waypoints: np.ndarray, palm_speed: float) -> JointTrajectory:
    """Arm waypoints (K, 7) [rad] timed so that the palm moves at ``palm_speed`` [m/s] between them (at least
    10 ms a step, and no joint faster than 0.5 rad/s), started and ended smoothly."""
    P = np.array([kin.palm_pose(q)[:3, 3] for q in waypoints])
    d = np.linalg.norm(np.diff(P, axis=0), axis=1) / palm_speed
    j = np.abs(np.diff(waypoints, axis=0)).max(axis=1) / 0.5
    dt = np.maximum(np.maximum(d, j), 0.01)
    t = np.concatenate(([0.0], np.cumsum(dt)))
    return JointTrajectory(times=t, q=waypoints)


def _solve_approach(kin: ArmKinematics, q_grasp: np.ndarray, T_grasp: np.ndarray,
                    distance: float) -> tuple[np.ndarray, bool]:
    """For a grasp given without its approach: waypoints (K, 7) from the pre-grasp (the close pose moved
    ``distance`` back along -out) to q_grasp, solved here by DLS node by node (2.5 cm apart) from the grasp
    outwards; and whether every node converged. Planned grasps carry their own approach instead."""
    out = T_grasp[:3, 2]
    n = max(1, int(math.ceil(distance / 0.025 - 1e-9)))
    nodes, ok = [q_grasp], True
    for i in range(1, n + 1):
        # 2 mm / 2 mrad: the DLS stalls at a joint limit a millimetre short of 1e-4, harmlessly for a pose
        # short of the object that the approach then corrects
        q, conv = kin.solve(nodes[-1], _shifted(T_grasp, -distance * i / n * out), q_posture=q_grasp, tol=2e-3,
                            max_iter=300)
        ok = ok and conv
        nodes.append(q)
    return np.stack(nodes[::-1]), ok


def _lift_until_clear(tr: _Trial, T_low: np.ndarray, rise_s: float) -> float:
    """The palm straight up ``lift_height`` from ``T_low`` in ``rise_s`` [s], then on in ``lift_step`` steps at
    the same pace while the object in the hand is not clear of the table, to ``max_lift_height`` at most.
    Returns how far it rose [m]."""
    cfg = tr.cfg
    up = np.array([0.0, 0.0, cfg.lift_height])
    tr.move_palm(lambda s: _shifted(T_low, _smooth(s) * up), rise_s, tr.q_ref.copy())
    risen = cfg.lift_height
    while risen < cfg.max_lift_height - 1e-9 and tr.hanging():  # on up until clear of the table
        step = min(cfg.lift_step, cfg.max_lift_height - risen)
        base = _shifted(T_low, np.array([0.0, 0.0, risen]))
        tr.move_palm(lambda s, b=base, h=step: _shifted(b, np.array([0.0, 0.0, _smooth(s) * h])),
                     rise_s * step / cfg.lift_height, tr.q_ref.copy())
        risen += step
    return risen


def run_trial(world: SimWorld, grasp: Grasp, config: TrialConfig = TrialConfig(), fast: bool = True,
              trajectory: JointTrajectory | None = None, transit_hand: np.ndarray | None = None) -> TrialResult:
    """Execute one grasp in ``world`` from its current state and judge it.

    Args:
        world: a world with the robot (reset it first for a fresh scene).
        grasp: the arm at the grasp and the hand preshape.
        fast: place the arm at the pre-grasp kinematically (True) or drive it there (False).
        trajectory: full mode only: the arm path from the current configuration to the pre-grasp (e.g. the
            planner's, retimed from 0), or to the grasp itself (the approach is then already done); if None
            a joint-space line at 1 rad/s is used (it is not collision-checked). The hand preshape is
            placed kinematically at the start in both modes.
        transit_hand: full mode with a ``trajectory`` only: the hand's joints along it (the plan's shape at the
            start, when the plan pre-shapes at the pre-grasp: ``planning.plan``); the hand is placed at them at
            the start and at the preshape at the pre-grasp. None: the preshape from the start.

    Returns the ``TrialResult``; a grasp whose pre-grasp cannot be reached within the joint limits fails
    at ``pregrasp`` without simulating. Raises ``TrialError`` on malformed inputs.
    """
    if not world.arm_joints:
        raise TrialError("the world has no robot: build it with a robot_xml")
    cfg = config
    tr = _Trial(world, cfg)
    kin = tr.kin
    q_grasp = np.asarray(grasp.q_arm)
    if np.any(q_grasp < kin.lo - 1e-9) or np.any(q_grasp > kin.hi + 1e-9):
        raise TrialError(f"grasp q_arm {np.round(q_grasp, 3).tolist()} is outside the joint limits")
    T_grasp = kin.palm_pose(q_grasp)
    if grasp.approach is not None:  # the planner's pre-grasp and approach: no IK here
        approach = grasp.approach
        ok = len(approach) >= 1 and bool(np.all(approach >= kin.lo - 1e-9) and np.all(approach <= kin.hi + 1e-9))
        q_pre = approach[0] if len(approach) else q_grasp
    else:
        approach, ok = _solve_approach(kin, q_grasp, T_grasp, cfg.approach_distance)
        q_pre = approach[0]
    mode = "fast" if fast else "full"

    def result(lifted: bool, held: bool, obj: int | None, c_lift: float, c_shake: float, fingers: int,
               failure: str | None) -> TrialResult:
        name = world.object_names[obj] if obj is not None else None
        log.info("trial (%s): lifted=%s held=%s object=%s failure=%s", mode, lifted, held, name, failure)
        path = np.array(tr.path, dtype=np.float64).reshape(-1, 4)
        path.flags.writeable = False
        return TrialResult(lifted, held, name, c_lift, c_shake, fingers, failure, mode,
                           float(world.data.time) - tr.t0, path, T_close, touched, shortfall, cfg.test)

    T_close, touched, shortfall = np.full((4, 4), np.nan), None, math.nan
    traj = None
    if not fast:
        traj = trajectory or JointTrajectory.straight(world.q_arm(), q_pre if ok else q_grasp)
        if np.abs(traj.q[0] - world.q_arm()).max() > 0.05:
            raise TrialError("the trajectory must start at the arm's current configuration (within 0.05 rad)")
        speed = np.abs(np.diff(traj.q, axis=0)) / np.diff(traj.times)[:, None]
        if speed.max() > cfg.max_joint_speed + 1e-9:
            raise TrialError(f"the trajectory moves a joint at {speed.max():.2f} rad/s; the limit is "
                             f"{cfg.max_joint_speed} rad/s")
    if not ok:
        return result(False, False, None, math.nan, math.nan, 0, "pregrasp")

    preshape = grasp.q_hand
    in_transit = preshape if transit_hand is None or traj is None else np.asarray(transit_hand, np.float64)
    if in_transit.shape != preshape.shape or not np.all(np.isfinite(in_transit)):
        raise TrialError(f"transit_hand must be {preshape.shape[0]} finite hand joints, got {in_transit.shape}")
    set_hand(tr.m, tr.d, in_transit)  # the preshape (or the plan's transit shape), placed kinematically
    if traj is None:
        world.set_arm(q_pre)
        tr.q_ref = q_pre.copy()
    else:
        tr.follow(traj)
        if in_transit is not preshape:  # the plan pre-shapes here, at the end of its transit
            set_hand(tr.m, tr.d, preshape)
        tr.hold(cfg.settle_s)
        at_pre = np.abs(world.q_arm() - q_pre).max() <= 0.05
        if not at_pre and np.abs(world.q_arm() - q_grasp).max() > 0.05:
            return result(False, False, None, math.nan, math.nan, 0, "trajectory")
        if not at_pre:  # the trajectory already ended at the close pose: nothing left to approach
            approach = q_grasp[None, :]

    # the guarded approach along the approach waypoints to the close pose
    tr.recording = True
    tr.record()
    tr.q_ref = world.q_arm() if traj is not None else tr.q_ref
    waypoints = np.vstack((tr.q_ref[None, :], approach))
    touched = tr.follow(_timed(kin, waypoints, cfg.approach_speed), guarded=True)
    if touched is None:
        tr.hold(0.05)
        touched = tr.palm_side_contact()
        if touched is not None:
            tr.q_ref = world.q_arm()
    T_close = kin.palm_pose(world.q_arm())
    shortfall = float(np.linalg.norm(T_close[:3, 3] - T_grasp[:3, 3]))

    # close
    tr.hand.close(tr.d)
    tr.hand_active = True
    t_close = 0.0
    while not tr.hand.closed() and t_close < cfg.close_timeout_s:
        tr.physics(cfg.control_every)
        t_close += cfg.control_every * tr.dt
    fingers = tr.fingers_in_contact()

    # lift straight up (seed 002's raise: at its pace), on until clear; hold (seed 002: a settle)
    seed_002 = cfg.test == "raise_lower"
    if seed_002:  # the raise starts where the palm is (fingers on the table may have stopped it above q_ref)
        tr.q_ref = world.q_arm()
    T_low = kin.palm_pose(tr.q_ref)
    rise_s = cfg.raise_s if seed_002 else cfg.lift_s
    risen = _lift_until_clear(tr, T_low, rise_s)
    tr.hold(cfg.settle_s if seed_002 else cfg.fast_hold_s if fast else cfg.hold_s)
    obj, c_lift = tr.in_hand()
    if obj is None:
        return result(False, False, None, c_lift, math.nan, fingers, "close" if fingers < 2 else "lift")

    if seed_002:  # lower down, settle: still in the hand and off the table?
        T_top, q_top = _shifted(T_low, np.array([0.0, 0.0, risen])), tr.q_ref.copy()
        down = np.array([0.0, 0.0, -cfg.lower_height])
        tr.move_palm(lambda s: _shifted(T_top, _smooth(s) * down), cfg.lower_s, q_top)
        tr.move_palm(lambda s: _shifted(T_top, down), cfg.settle_s, q_top)
        obj2, c_end = tr.in_hand(0.0)  # off the table, in the hand
        return result(True, obj2 is not None, obj, c_lift, c_end, fingers, None if obj2 is not None else "lower")

    # shake: wrist roll about out and a sideways sway, under a smooth envelope
    T_high = kin.palm_pose(tr.q_ref)
    q_high = tr.q_ref.copy()
    w = 2.0 * math.pi * cfg.shake_hz

    def shaken(s: float) -> np.ndarray:
        t = s * cfg.shake_s
        env = math.sin(math.pi * s) ** 2
        T = _shifted(T_high, np.array([0.0, env * cfg.shake_sway * math.sin(w * t), 0.0]))
        T[:3, :3] = _rot_about(T_high[:3, 2], env * cfg.shake_roll * math.sin(w * t)) @ T_high[:3, :3]
        return T

    if cfg.shake_s > 0:
        tr.move_palm(shaken, cfg.shake_s, q_high)
    tr.move_palm(lambda s: T_high, cfg.settle_s, q_high)
    obj2, c_shake = tr.in_hand()
    held = obj2 is not None
    return result(True, held, obj, c_lift, c_shake, fingers, None if held else "shake")
