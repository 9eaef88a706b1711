"""The Cartesian parts of a grasp motion: full-pose IK, the approach chain and the lift chain.

``robot_model.solve_ik`` constrains position + out and leaves the roll free; the pre-grasp and every approach
and lift step must keep the grasp's whole palm orientation (the same roll), so this module adds a full-pose
damped-least-squares IK (pinocchio ``log6`` error and the palm frame Jacobian in the LOCAL frame, on the
robot model's arm-only IK model).

Chains are solved from the grasp outwards, each node seeded by the previous one: the approach chain from the
grasp back to the pre-grasp (so it ends exactly at the candidate's q_arm and stays on its IK branch), the lift
chain from the grasp up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model import RobotModel

__all__ = ["PoseIKConfig", "approach_chain", "cartesian_chain", "solve_pose_ik"]

_EYE6 = np.eye(6)
_EYE6.setflags(write=False)


@dataclass(frozen=True)
class PoseIKConfig:
    """Full-pose IK settings: tolerances [m, rad], iterations, damping [m^2], step clamp [rad]."""

    position_tolerance: float = 1e-4
    angle_tolerance: float = 1e-3
    max_iterations: int = 50
    damping: float = 1e-6
    max_step: float = 0.2


def solve_pose_ik(model: RobotModel, T_world_palm: np.ndarray, q_seed: np.ndarray,
                  config: PoseIKConfig = PoseIKConfig()) -> np.ndarray | None:
    """q_arm (n_arm,) [rad] putting the palm at the full pose (4, 4), from a seed; None when it does not
    converge inside the joint limits (this is a search step: the caller records the failure)."""
    m, d, fid = model.ik_model, model.ik_data, model.ik_palm_frame_id
    target = pin.SE3(np.asarray(T_world_palm, dtype=np.float64))
    lo, hi = model.arm_lower, model.arm_upper
    q = np.minimum(np.maximum(np.asarray(q_seed, dtype=np.float64), lo), hi)
    tol_p, tol_w, max_step = config.position_tolerance, config.angle_tolerance, config.max_step
    for _ in range(config.max_iterations):
        pin.framesForwardKinematics(m, d, q)
        M = d.oMf[fid].actInv(target)
        err = pin.log6(M).vector  # (6,) in the palm frame: [v, w]
        v, w = err[:3], err[3:]
        if math.sqrt(v.dot(v)) < tol_p and math.sqrt(w.dot(w)) < tol_w:  # = np.linalg.norm, cheaper
            return q
        J = pin.Jlog6(M) @ pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL)
        dq = J.T @ np.linalg.solve(J @ J.T + (config.damping + 0.5 * float(err @ err) * 1e-2) * _EYE6, err)
        n = math.sqrt(dq.dot(dq))
        if n > max_step:
            dq *= max_step / n
        q = np.minimum(np.maximum(q + dq, lo), hi)
    return None


def cartesian_chain(model: RobotModel, q_start: np.ndarray, direction_world: np.ndarray, distance: float,
                    step: float, max_jump: float) -> np.ndarray | None:
    """Arm states (K + 1, n_arm) moving the palm from its pose at ``q_start`` by ``distance`` [m] along a
    world direction (3,), orientation held, nodes ``step`` [m] apart (K = ceil(distance / step)); row 0 is
    q_start. None when a node's IK fails or jumps more than ``max_jump`` [rad] in a joint."""
    u = np.asarray(direction_world, dtype=np.float64)
    u = u / np.linalg.norm(u)
    T0 = model.fk_arm(q_start)
    k = max(1, int(np.ceil(distance / step - 1e-9)))
    nodes = [np.asarray(q_start, dtype=np.float64)]
    for i in range(1, k + 1):
        T = T0.copy()
        T[:3, 3] += u * distance * i / k
        q = solve_pose_ik(model, T, nodes[-1])
        if q is None or np.max(np.abs(q - nodes[-1])) > max_jump:
            return None
        nodes.append(q)
    return np.stack(nodes)


def approach_chain(model: RobotModel, q_close: np.ndarray, pregrasp_distance: float = 0.10, step: float = 0.01,
                   max_jump: float = 0.25) -> np.ndarray | None:
    """The approach waypoints (K + 1, n_arm) [rad] of a candidate, as ``GraspPlanner`` plans them: from the
    pre-grasp (row 0: the close pose at ``q_close`` moved ``pregrasp_distance`` [m] back along -out) to the
    close pose (row K = q_close), nodes ``step`` [m] apart, orientation held; None when no continuous chain
    exists. For trials that start at the pre-grasp without a planned path (the fast trials)."""
    out = model.fk_arm(np.asarray(q_close, dtype=np.float64))[:3, 2]
    chain = cartesian_chain(model, q_close, -out, pregrasp_distance, step, max_jump)
    return None if chain is None else chain[::-1].copy()
