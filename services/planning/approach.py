"""The Cartesian parts of a grasp motion: full-pose IK, the approach chain and the lift chain.

``robot_model.solve_ik`` constrains position + out and leaves the roll free; the pre-grasp and every approach
and lift step must keep the grasp's whole palm orientation (the same roll), so this module adds a full-pose
damped-least-squares IK (pinocchio ``log6`` error and the palm frame Jacobian in the LOCAL frame, on the
robot model's arm-only IK model; the 6 x 6 solve of each step compiled with numba, a Cholesky solve where numpy
called LAPACK's LU: the same step to rounding, at a tenth of the cost).

Chains are solved from the grasp outwards, each node seeded by the previous one: the approach chain from the
grasp back to the pre-grasp (so it ends exactly at the candidate's q_arm and stays on its IK branch), the lift
chain from the grasp up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model import RobotModel

__all__ = ["PoseIKConfig", "approach_chain", "cartesian_chain", "solve_pose_ik"]



@numba.njit(cache=True, nogil=True)
def _dls_step(J: np.ndarray, err: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, damping: float,
              max_step: float) -> np.ndarray:  # pragma: no cover (compiled)
    """One damped least-squares step of ``solve_pose_ik``: ``dq = J^T (J J^T + lambda I)^-1 err`` (lambda =
    damping + err.err / 200, by Cholesky: the matrix is symmetric positive definite), scaled to at most
    ``max_step`` [rad], and q + dq clipped to the limits [lo, hi]. J (m, n), err (m,), q, lo, hi (n,)."""
    m, n = J.shape
    lam = damping
    e2 = 0.0
    for i in range(m):
        e2 += err[i] * err[i]
    lam += 0.5 * e2 * 1e-2
    A = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += J[i, k] * J[j, k]
            A[i, j] = acc
        A[i, i] += lam
    L = np.zeros((m, m))  # A = L L^T
    for i in range(m):
        for j in range(i + 1):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = math.sqrt(acc) if i == j else acc / L[j, j]
    x = np.empty(m)
    for i in range(m):  # L y = err
        acc = err[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(m - 1, -1, -1):  # L^T x = y
        acc = x[i]
        for k in range(i + 1, m):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]
    dq = np.empty(n)
    norm2 = 0.0
    for k in range(n):
        acc = 0.0
        for i in range(m):
            acc += J[i, k] * x[i]
        dq[k] = acc
        norm2 += acc * acc
    norm = math.sqrt(norm2)
    scale = max_step / norm if norm > max_step else 1.0
    out = np.empty(n)
    for k in range(n):
        out[k] = min(max(q[k] + dq[k] * scale, lo[k]), hi[k])
    return out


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
    tol_p, tol_w, max_step = config.position_tolerance, config.angle_tolerance, float(config.max_step)
    for _ in range(config.max_iterations):
        pin.framesForwardKinematics(m, d, q)
        M = d.oMf[fid].actInv(target)
        err = pin.log6(M).vector  # (6,) in the palm frame: [v, w]
        v, w = err[:3], err[3:]
        if math.sqrt(v.dot(v)) < tol_p and math.sqrt(w.dot(w)) < tol_w:  # = np.linalg.norm, cheaper
            return q
        J = pin.Jlog6(M) @ pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL)
        q = _dls_step(J, err, q, lo, hi, config.damping, max_step)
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
