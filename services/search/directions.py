"""Wrist directions (seed 000 section 4.2; docs/architecture.md "Frames and conventions").

Yaw is about world z, 0 in the vertical plane through the arm base and the grasp point (the approach pointing
away from the robot); pitch 0 is a horizontal approach, pi/2 straight down:
``out = (cos p cos y', cos p sin y', -sin p)`` with ``y' = yaw + azimuth`` of the point seen from the base.
"""

from __future__ import annotations

import numpy as np

from stairgrasp.services.robot_model import IKConfig

__all__ = ["approach_direction", "azimuth", "palm_matches", "yaw_pitch"]


def azimuth(p_world: np.ndarray, p_world_base: np.ndarray) -> float:
    """Azimuth [rad] of a point (3,) seen from the arm base (3,), about world z."""
    d = np.asarray(p_world, dtype=np.float64) - np.asarray(p_world_base, dtype=np.float64)
    return float(np.arctan2(d[1], d[0]))


def approach_direction(yaw: float, pitch: float, point_azimuth: float) -> np.ndarray:
    """Unit out direction (3,) for a yaw and pitch [rad] relative to the point's azimuth [rad]."""
    y = yaw + point_azimuth
    return np.array([np.cos(pitch) * np.cos(y), np.cos(pitch) * np.sin(y), -np.sin(pitch)])


def yaw_pitch(out: np.ndarray, point_azimuth: float) -> tuple[float, float]:
    """(yaw, pitch) [rad] of a unit out direction (3,); yaw wrapped to (-pi, pi]."""
    o = np.asarray(out, dtype=np.float64)
    pitch = float(np.arcsin(np.clip(-o[2], -1.0, 1.0)))
    yaw = float(np.arctan2(o[1], o[0])) - point_azimuth
    yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
    return yaw, pitch


def palm_matches(T_world_palm: np.ndarray, p_world: np.ndarray, out: np.ndarray, ik: IKConfig) -> bool:
    """Whether a palm pose (4, 4) is at the point (3,) [m] with its out axis along the unit ``out`` (3,),
    within the IK's position [m] and angle [rad] tolerances."""
    return bool(np.linalg.norm(T_world_palm[:3, 3] - p_world) <= ik.position_tolerance
                and float(T_world_palm[:3, 2] @ out) >= np.cos(ik.angle_tolerance))
