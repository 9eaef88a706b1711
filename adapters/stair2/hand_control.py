"""BarrettHand BH8-280 control in MuJoCo: kinematic placement and torque-limited closing with breakaway.

The MJCF (``robot.xml``) gives each finger an inner and an outer position servo with the real torque limits
and an equality ``fK_couple`` (outer = inner / 3, the engaged TorqueSwitch). This module is the finger
controller that the real hand's puck runs, one step per physics step:

- closing (clutch engaged): the inner target advances at ``close_speed``; only the inner motor pushes, the
  outer link is dragged through the coupling (its servo idles at its own position);
- breakaway: when the inner link is stopped (its servo lags the target by more than ``stall_lag`` for
  ``stall_steps`` steps, i.e. the torque limit is reached), the coupling equality is switched off (clutch
  released), the inner servo holds where the link stopped (the worm gear is not back-drivable) and the outer
  servo closes on its own until it is stopped too or reaches 48 deg;
- stopped: the targets freeze; a stalled servo keeps pushing at its torque limit (the squeeze);
- opening: both targets return to 0 and the clutch re-engages once the outer is back at 1/3 of the inner.

Everything MuJoCo simulates here is physical (servo torques within limits, contacts, an equality switched
on and off); the controller only decides targets and the clutch state. Joints, actuators and equalities are
looked up by name with an optional prefix, so the robot may be attached into a larger scene.

Usage, once per physics step::

    ctl = HandController(model, prefix="")
    ctl.close(data)
    while not ctl.closed():
        ctl.step(model, data)
        mujoco.mj_step(model, data)
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from stairgrasp.adapters.stair2.robot import BARRETT_HAND, OUTER_COUPLING, STAIR2_HAND_LIMITS
from stairgrasp.services.validation import require_at_least, require_positive

__all__ = [
    "FINGERS",
    "FingerMode",
    "FingerState",
    "HandControlConfig",
    "HandControlError",
    "HandController",
    "set_hand",
]

log = logging.getLogger(__name__)

FINGERS: tuple[str, ...] = ("f1", "f2", "f3")


class HandControlError(ValueError):
    """The model does not hold the BarrettHand elements this controller drives, or an argument is malformed."""


class FingerMode(enum.Enum):
    IDLE = "idle"  # holding whatever it was last told
    CLOSING = "closing"  # clutch engaged, inner motor closing both links
    BREAKAWAY = "breakaway"  # inner stopped by contact, clutch released, outer closing alone
    STOPPED = "stopped"  # closing is over (stalled on contact or at the joint limits); servos hold/squeeze
    OPENING = "opening"
    OPEN = "open"


class FingerState(NamedTuple):
    """One finger's controller mode, joint values [rad] and whether its links touch something not the hand."""

    finger: str
    mode: FingerMode
    q_inner: float
    q_outer: float
    inner_contact: bool
    outer_contact: bool


@dataclass(frozen=True)
class HandControlConfig:
    """Finger controller settings.

    Attributes:
        close_speed: inner-joint target speed while closing [rad/s] (140 deg in about 1.2 s).
        outer_speed: outer-joint target speed after breakaway [rad/s].
        open_speed: target speed while opening [rad/s].
        stall_lag: servo lag that means a link is stopped [rad]; must exceed torque limit / kp (0.07 rad
            for the inner servo, 0.08 rad for the outer), so a stall means the motor is at its limit.
        stall_steps: consecutive physics steps the lag must persist.
        couple_tol: |outer - inner/3| under which the clutch re-engages after opening [rad].
    """

    close_speed: float = 2.0
    outer_speed: float = 1.0
    open_speed: float = 2.0
    stall_lag: float = 0.10
    stall_steps: int = 10
    couple_tol: float = 0.02

    def __post_init__(self) -> None:
        require_positive(self, ("close_speed", "outer_speed", "open_speed", "stall_lag", "couple_tol"),
                         HandControlError)
        require_at_least(self, ("stall_steps",), 1, HandControlError)


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise HandControlError(
            f"the model has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}; "
            "is the STAIR 2 robot in it, and is the name prefix right?"
        )
    return int(i)


@dataclass(frozen=True)
class _FingerIds:
    qpos_inner: int
    qpos_outer: int
    dof_inner: int
    dof_outer: int
    act_inner: int
    act_outer: int
    eq_couple: int
    geoms_inner: frozenset[int]
    geoms_outer: frozenset[int]


@dataclass(frozen=True)
class _HandIds:
    fingers: tuple[_FingerIds, ...]
    act_spread: int
    eq_spread: int
    qpos_hand: tuple[int, ...]  # in BARRETT_HAND.joint_names order
    dof_hand: tuple[int, ...]
    hand_geoms: frozenset[int]


def _lookup(model: mujoco.MjModel, prefix: str) -> _HandIds:
    obj = mujoco.mjtObj
    J, A, E, B = obj.mjOBJ_JOINT, obj.mjOBJ_ACTUATOR, obj.mjOBJ_EQUALITY, obj.mjOBJ_BODY

    def body_geoms(body: str) -> frozenset[int]:
        b = _id(model, B, prefix + body)
        start, n = int(model.body_geomadr[b]), int(model.body_geomnum[b])
        return frozenset(range(start, start + n)) if start >= 0 else frozenset()

    fingers = []
    for f in FINGERS:
        ji, jo = _id(model, J, f"{prefix}{f}_inner"), _id(model, J, f"{prefix}{f}_outer")
        fingers.append(
            _FingerIds(
                qpos_inner=int(model.jnt_qposadr[ji]),
                qpos_outer=int(model.jnt_qposadr[jo]),
                dof_inner=int(model.jnt_dofadr[ji]),
                dof_outer=int(model.jnt_dofadr[jo]),
                act_inner=_id(model, A, f"{prefix}{f}_inner_motor"),
                act_outer=_id(model, A, f"{prefix}{f}_outer_motor"),
                eq_couple=_id(model, E, f"{prefix}{f}_couple"),
                geoms_inner=body_geoms(f"{f}_inner"),
                geoms_outer=body_geoms(f"{f}_outer"),
            )
        )
    joints = [_id(model, J, prefix + n) for n in BARRETT_HAND.joint_names]
    hand_bodies = ["bh_palm", "f1_spread", "f2_spread"] + [f"{f}_{k}" for f in FINGERS for k in ("inner", "outer")]
    hand_geoms = frozenset().union(*(body_geoms(b) for b in hand_bodies))
    return _HandIds(
        fingers=tuple(fingers),
        act_spread=_id(model, A, f"{prefix}spread_motor"),
        eq_spread=_id(model, E, f"{prefix}spread_couple"),
        qpos_hand=tuple(int(model.jnt_qposadr[j]) for j in joints),
        dof_hand=tuple(int(model.jnt_dofadr[j]) for j in joints),
        hand_geoms=hand_geoms,
    )


def set_hand(model: mujoco.MjModel, data: mujoco.MjData, hand_q: np.ndarray, prefix: str = "") -> None:
    """Place the hand kinematically and make the servos hold it there.

    Args:
        hand_q: (8,) joint values [rad] in ``BARRETT_HAND.joint_names`` order (e.g. from
            ``BARRETT_HAND.joint_values(spread, opening)``), within the joint ranges.
        prefix: name prefix of the robot inside ``model`` ("" when the robot file is loaded alone).

    Sets qpos, zeroes the hand's qvel, sets the hand servos' ctrl to the same values, engages each finger's
    coupling when its outer joint is at 1/3 of its inner (releases it otherwise), then runs ``mj_forward``.
    """
    ids = _lookup(model, prefix)
    q = np.asarray(hand_q, dtype=float)
    lo, hi = np.asarray(STAIR2_HAND_LIMITS).T
    if q.shape != (len(ids.qpos_hand),) or not np.all(np.isfinite(q)):
        raise HandControlError(f"hand_q must be {len(ids.qpos_hand)} finite values [rad], got shape {q.shape}")
    if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
        raise HandControlError(
            f"hand_q {np.round(q, 4).tolist()} outside the joint ranges "
            f"{np.round(lo, 4).tolist()} .. {np.round(hi, 4).tolist()}"
        )
    data.qpos[list(ids.qpos_hand)] = q
    data.qvel[list(ids.dof_hand)] = 0.0
    by_name = dict(zip(BARRETT_HAND.joint_names, q))
    data.ctrl[ids.act_spread] = by_name["f1_spread"]
    data.eq_active[ids.eq_spread] = 1
    for f, fid in zip(FINGERS, ids.fingers):
        qi, qo = by_name[f"{f}_inner"], by_name[f"{f}_outer"]
        data.ctrl[fid.act_inner] = qi
        data.ctrl[fid.act_outer] = qo
        data.eq_active[fid.eq_couple] = int(abs(qo - OUTER_COUPLING * qi) < 1e-6)
    mujoco.mj_forward(model, data)


class HandController:
    """Closes and opens the BarrettHand with its torque-limited motors and TorqueSwitch breakaway.

    Call ``close(data)`` or ``open(data)`` to start, then ``step(model, data)`` before every ``mj_step``.
    ``closed()`` is true once every finger has stopped (on contact or at its limits); ``opened()`` once every
    finger is back at 0 with its clutch engaged. ``contact_state`` reports each finger.
    """

    def __init__(self, model: mujoco.MjModel, prefix: str = "", config: HandControlConfig = HandControlConfig()):
        self._ids = _lookup(model, prefix)
        self.config = config
        self.prefix = prefix
        (self._inner_max, self._outer_max) = (STAIR2_HAND_LIMITS[1][1], STAIR2_HAND_LIMITS[2][1])
        n = len(FINGERS)
        self._mode = [FingerMode.IDLE] * n
        self._target_inner = np.zeros(n)
        self._target_outer = np.zeros(n)
        self._stall = np.zeros(n, dtype=int)

    @property
    def modes(self) -> tuple[FingerMode, ...]:
        return tuple(self._mode)

    def set_spread(self, data: mujoco.MjData, spread: float) -> None:
        """Command the spread motor to ``spread`` [rad] in 0..pi (F1 and F2 move together)."""
        if not (np.isfinite(spread) and 0.0 <= spread <= np.pi):
            raise HandControlError(f"spread must be in [0, pi] rad, got {spread}")
        data.ctrl[self._ids.act_spread] = spread

    def close(self, data: mujoco.MjData) -> None:
        """Start closing all fingers from where they are (clutches engaged where the coupling holds)."""
        for k, fid in enumerate(self._ids.fingers):
            qi, qo = data.qpos[fid.qpos_inner], data.qpos[fid.qpos_outer]
            self._target_inner[k], self._target_outer[k] = qi, qo
            self._stall[k] = 0
            if abs(qo - OUTER_COUPLING * qi) < self.config.couple_tol:
                data.eq_active[fid.eq_couple] = 1
                self._mode[k] = FingerMode.CLOSING
            else:  # the outer already broke away from the inner: keep the clutch released
                data.eq_active[fid.eq_couple] = 0
                self._mode[k] = FingerMode.BREAKAWAY

    def open(self, data: mujoco.MjData) -> None:
        """Start opening all fingers to 0."""
        for k, fid in enumerate(self._ids.fingers):
            self._target_inner[k] = data.qpos[fid.qpos_inner]
            self._target_outer[k] = data.qpos[fid.qpos_outer]
            data.eq_active[fid.eq_couple] = 0
            self._mode[k] = FingerMode.OPENING

    def closed(self) -> bool:
        return all(m is FingerMode.STOPPED for m in self._mode)

    def opened(self) -> bool:
        return all(m is FingerMode.OPEN for m in self._mode)

    def step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Advance the controller by one physics step (``model.opt.timestep``): set ctrl and clutch states."""
        dt = float(model.opt.timestep)
        c = self.config
        for k, fid in enumerate(self._ids.fingers):
            qi, qo = float(data.qpos[fid.qpos_inner]), float(data.qpos[fid.qpos_outer])
            mode = self._mode[k]
            if mode is FingerMode.IDLE:
                continue  # before close()/open() the servos keep what set_hand (or the caller) gave them
            if mode is FingerMode.CLOSING:
                self._target_inner[k] = min(self._target_inner[k] + c.close_speed * dt, self._inner_max)
                self._target_outer[k] = qo  # one motor: the outer is driven through the coupling only
                if self._target_inner[k] - qi > c.stall_lag:
                    self._stall[k] += 1
                else:
                    self._stall[k] = 0
                if self._stall[k] >= c.stall_steps:
                    # TorqueSwitch breaks away: inner link stays, outer keeps closing on its own
                    data.eq_active[fid.eq_couple] = 0
                    self._target_inner[k] = qi
                    self._target_outer[k] = qo
                    self._stall[k] = 0
                    self._mode[k] = FingerMode.BREAKAWAY
                    log.debug("%s breakaway at inner %.3f rad, outer %.3f rad", FINGERS[k], qi, qo)
                elif self._target_inner[k] >= self._inner_max and self._inner_max - qi < c.stall_lag / 2:
                    self._mode[k] = FingerMode.STOPPED
            elif mode is FingerMode.BREAKAWAY:
                self._target_outer[k] = min(self._target_outer[k] + c.outer_speed * dt, self._outer_max)
                if self._target_outer[k] - qo > c.stall_lag:
                    self._stall[k] += 1
                else:
                    self._stall[k] = 0
                if self._stall[k] >= c.stall_steps or (
                    self._target_outer[k] >= self._outer_max and self._outer_max - qo < c.stall_lag / 2
                ):
                    self._mode[k] = FingerMode.STOPPED
            elif mode is FingerMode.OPENING:
                self._target_inner[k] = max(self._target_inner[k] - c.open_speed * dt, 0.0)
                self._target_outer[k] = max(self._target_outer[k] - c.open_speed * dt, 0.0)
                at_zero = self._target_inner[k] == 0.0 and self._target_outer[k] == 0.0 and qi < c.couple_tol
                if at_zero and abs(qo - OUTER_COUPLING * qi) < c.couple_tol:
                    data.eq_active[fid.eq_couple] = 1
                    self._mode[k] = FingerMode.OPEN
            data.ctrl[fid.act_inner] = self._target_inner[k]
            data.ctrl[fid.act_outer] = self._target_outer[k]

    def contact_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[FingerState, ...]:
        """Each finger's mode, joint values and whether its inner/outer link touches anything not the hand."""
        n = int(data.ncon)
        g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
        hand = np.fromiter(self._ids.hand_geoms, dtype=int)
        in1, in2 = np.isin(g1, hand), np.isin(g2, hand)
        touching = set(g1[in1 & ~in2].tolist()) | set(g2[in2 & ~in1].tolist())
        return tuple(
            FingerState(
                finger=f,
                mode=self._mode[k],
                q_inner=float(data.qpos[fid.qpos_inner]),
                q_outer=float(data.qpos[fid.qpos_outer]),
                inner_contact=bool(touching & fid.geoms_inner),
                outer_contact=bool(touching & fid.geoms_outer),
            )
            for k, (f, fid) in enumerate(zip(FINGERS, self._ids.fingers))
        )
