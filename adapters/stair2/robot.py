"""STAIR 2's description: the Barrett WAM 7-DOF with a BarrettHand BH8-280, as a registry entry and a hand model.

The geometry lives in ``robot.xml`` (see its header for every number's source); this module restates the few
numbers the services need as data. Tests check each against the MJCF.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from stairgrasp.services.robot_model.hand import HandModel, Sphere
from stairgrasp.services.robot_model.entry import RobotEntry

__all__ = [
    "BARRETT_HAND",
    "FINGERTIP_EXTENSION_MAX",
    "FINGERTIP_EXTENSION_TABLE",
    "FINGER_GEOMETRY",
    "MJCF_PATH",
    "OUTER_COUPLING",
    "STAIR2",
    "STAIR2_HAND_LIMITS",
    "FingerGeometry",
    "fingertip_extension_exact",
]

MJCF_PATH: pathlib.Path = (pathlib.Path(__file__).parent / "robot.xml").resolve()

INNER_MAX = math.radians(140.0)  # BH8-280 inner joint range 0..140 deg
OUTER_MAX = math.radians(48.0)  # outer joint range 0..48 deg
OUTER_COUPLING = 1.0 / 3.0  # engaged TorqueSwitch: outer = inner / 3

# (lo, hi) [rad] per hand joint, in BARRETT_HAND.joint_names order (= the MJCF's)
STAIR2_HAND_LIMITS: tuple[tuple[float, float], ...] = (
    (0.0, math.pi),  # f1_spread
    (0.0, INNER_MAX),  # f1_inner
    (0.0, OUTER_MAX),  # f1_outer
    (0.0, math.pi),  # f2_spread
    (0.0, INNER_MAX),  # f2_inner
    (0.0, OUTER_MAX),  # f2_outer
    (0.0, INNER_MAX),  # f3_inner
    (0.0, OUTER_MAX),  # f3_outer
)


class FingerGeometry:
    """A BarrettHand finger in its own plane (BH8 manual Table 9), the numbers ``robot.xml`` uses [m, rad]."""

    plane_height = 0.012  # inner-joint axes above the palm surface
    knuckle = 0.050  # A1: spread axis (F3: its fixed base) to inner joint, radially
    inner_length = 0.070  # A2: inner joint to outer joint
    outer_length = 0.050  # A3: outer joint to fingertip
    outer_offset = math.radians(42.0)  # Phi3: the outer link's fixed bend at outer = 0


FINGER_GEOMETRY = FingerGeometry()


def fingertip_extension_exact(opening: float | np.ndarray) -> float | np.ndarray:
    """Fingertip height above the palm surface along out [m] at an opening in [0, 1] (any spread).

    At opening 0 the inner links lie flat in the palm plane (the real hand's open position), so the
    fingertips are only the outer links' 42 deg bend above the palm; the reach peaks near 0.10 m about half
    closed (fingers pointing out, seed 001's "full extent outwards") and falls again as the fingers wrap.
    """
    o = np.asarray(opening, dtype=float)
    g = FINGER_GEOMETRY
    inner = o * INNER_MAX
    outer = OUTER_COUPLING * inner
    z = g.plane_height + g.inner_length * np.sin(inner) + g.outer_length * np.sin(inner + g.outer_offset + outer)
    return float(z) if z.ndim == 0 else z


# the fingertip extension at the search's openings (1.0 .. 0.0 by 0.1, seed 000 section 4.3) and its maximum
# over all openings (about 0.115 m at opening 0.43, fingers pointing out): HandModel interpolates linearly
# between the two ends, which under-states the reach in mid-range; these give the exact values
FINGERTIP_EXTENSION_TABLE: tuple[tuple[float, float], ...] = tuple(
    (round(1.0 - 0.1 * i, 10), round(float(fingertip_extension_exact(1.0 - 0.1 * i)), 4)) for i in range(11)
)
FINGERTIP_EXTENSION_MAX: float = round(float(np.max(fingertip_extension_exact(np.linspace(0.0, 1.0, 1001)))), 4)

BARRETT_HAND = HandModel(
    name="barretthand_bh8_280",
    joint_names=("f1_spread", "f1_inner", "f1_outer", "f2_spread", "f2_inner", "f2_outer", "f3_inner", "f3_outer"),
    # seed 000 section 4.3: the power grasp (spread fully open: F1/F2 side by side opposite F3, closing like a
    # parallel plate) and the balanced spread (120 deg between adjacent fingers). Spread 0 = power here.
    spreads=(("power", 0.0), ("balanced", math.pi / 3.0)),
    spread_gain=(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
    q_open=(0.0,) * 8,
    q_closed=(0.0, INNER_MAX, OUTER_COUPLING * INNER_MAX) * 2 + (INNER_MAX, OUTER_COUPLING * INNER_MAX),
    fingertip_extension_open=round(float(fingertip_extension_exact(0.0)), 4),
    fingertip_extension_closed=round(float(fingertip_extension_exact(1.0)), 4),
    # seed 000 section 5.2: grasp sphere r = 5 cm at extension 5 cm, region sphere r = 10 cm at 10 cm
    grasp_sphere=Sphere(0.05, 0.05),
    region_sphere=Sphere(0.10, 0.10),
    palm_site="palm",
    flange_site="flange",
    extension_table=FINGERTIP_EXTENSION_TABLE,
)

STAIR2 = RobotEntry(
    name="stair2",
    mjcf_path=MJCF_PATH,
    hand=BARRETT_HAND,
    arm_joints=("j1", "j2", "j3", "j4", "j5", "j6", "j7"),
    home_q=(0.0, -2.0, 0.0, 3.13, 0.0, 0.0, 0.0),
    # IK seed: shoulder forward, elbow bent, palm 0.6 m in front of the base pointing down
    ready_q=(0.0, 0.6, 0.0, 1.8, 0.0, 0.6, 0.0),
    # no per-joint velocity limit is published; 2 rad/s is the common model value (ROBOT_FACTS.md)
    velocity_limits=(2.0,) * 7,
    # chosen: 6 rad/s^2 for the shoulder/elbow (J2 needs < 15 N m of its 60 N m for that at full reach),
    # 12 rad/s^2 for the wrist (< 1 N m of 10 N m); gravity is compensated separately
    acceleration_limits=(6.0, 6.0, 6.0, 6.0, 12.0, 12.0, 12.0),
    description=(
        "STAIR 2: Barrett WAM 7-DOF (WAM User Manual DH table, Spong convention, d7 = 0.06 m; manual joint "
        "limits; libbarrett link masses; effort limits 60/60/45/30/10/10/10 N m) with a BarrettHand BH8-280 "
        "(8 joints: F1/F2 spread coupled, inner 0..140 deg, outer 0..48 deg coupled at 1/3 with TorqueSwitch "
        "breakaway), on a pedestal with the DH base frame 1.05 m above the floor (table top expected at "
        "0.75 m, front edge 0.30 m in front). Collision: primitives; drop adjacent-body and hand-hand pairs."
    ),
    base_body="base",
)
