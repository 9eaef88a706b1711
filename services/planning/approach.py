"""The Cartesian parts of a grasp motion: full-pose IK, the approach chain and the lift chain.

``robot_model.solve_ik`` constrains position + out and leaves the roll free; the pre-grasp and every approach
and lift step must keep the grasp's whole palm orientation (the same roll), so this module adds a full-pose
damped-least-squares IK (the ``log6`` error and the palm frame Jacobian in the LOCAL frame, on the robot
model's arm-only IK model). For an arm of revolute joints the whole iteration runs compiled (numba): forward
kinematics by ``robot_model.chain_fk``, pinocchio's ``log6`` / ``Jlog6`` (``se3``), the step's 6 x 6 solve by
Cholesky where numpy called LAPACK's LU; the same iterates as pinocchio's to rounding (``tests/test_planning.py``
compares the two), at a few microseconds an iteration instead of about a hundred. Other arms iterate in Python
on pinocchio.

Chains are solved from the grasp outwards, each node seeded by the previous one: the approach chain from the
grasp back to the pre-grasp (so it ends exactly at the candidate's q_arm and stays on its IK branch), the lift
chain from the grasp up.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numba
import numpy as np
import pinocchio as pin

from stairgrasp.services.planning.se3 import jlog6, log6
from stairgrasp.services.robot_model import RobotModel
from stairgrasp.services.robot_model.srs_ik import joint_axis

__all__ = ["PoseIKConfig", "approach_chain", "cartesian_chain", "solve_pose_ik"]

_packed: "weakref.WeakKeyDictionary[RobotModel, tuple[np.ndarray, ...] | None]" = weakref.WeakKeyDictionary()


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


def _ik_chain(model: RobotModel) -> tuple[np.ndarray, ...] | None:
    """The arm-only IK model as arrays for ``_solve``: the serial chain (parents, joint placements, the axes'
    cross-product matrices K and K^2), the palm frame's placement on the last joint, the axes (n, 3) in their
    joints' frames; None unless every joint is a one-degree-of-freedom revolute joint of one serial chain ending
    at the palm (then pinocchio runs the iteration)."""
    if model in _packed:
        return _packed[model]
    m = model.ik_model
    joints = list(range(1, m.njoints))
    axes = [joint_axis(m.joints[j]) for j in joints]
    packed = None
    chain = [m.parents[j] == j - 1 for j in joints]  # a serial chain, joint j at index j - 1
    frame = m.frames[model.ik_palm_frame_id]
    if all(a is not None for a in axes) and all(m.joints[j].nq == 1 for j in joints) and all(chain) \
            and [m.joints[j].idx_q for j in joints] == list(range(len(joints))) and frame.parentJoint == joints[-1]:
        cross = np.array([[[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]] for a in axes])
        packed = (np.array([m.parents[j] - 1 for j in joints], dtype=np.int64),
                  np.array([np.asarray(m.jointPlacements[j].rotation) for j in joints]).reshape(-1, 3, 3),
                  np.array([np.asarray(m.jointPlacements[j].translation) for j in joints]).reshape(-1, 3),
                  cross, cross @ cross,
                  np.array(frame.placement.rotation), np.array(frame.placement.translation),
                  np.array(axes, dtype=np.float64).reshape(-1, 3))
    _packed[model] = packed
    return packed


@numba.njit(cache=True, nogil=True)
def _solve(R_target: np.ndarray, p_target: np.ndarray, q_seed: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           parent: np.ndarray, R_place: np.ndarray, t_place: np.ndarray, K: np.ndarray, K2: np.ndarray,
           R_frame: np.ndarray, t_frame: np.ndarray, axes: np.ndarray, tol_p: float, tol_w: float,
           max_iterations: int, damping: float, max_step: float) -> tuple[np.ndarray, bool]:  # pragma: no cover
    """``solve_pose_ik``'s iteration, compiled: the chain's forward kinematics (``R_j = R_parent R_place
    rot(axis, q_j)``, Rodrigues with the axis's cross-product matrix K and K^2, as ``chain_fk``), the palm frame
    (placement ``R_frame``, ``t_frame`` in the last joint's frame), the error ``log6(oMf^-1 target)`` and the
    palm frame's LOCAL Jacobian times ``Jlog6`` as pinocchio's, the damped least-squares step. Small products
    are written out (numba hands ``@`` to BLAS, whose call costs more than a 3 x 3 product). Returns
    (q, converged)."""
    n = q_seed.shape[0]
    q = np.empty(n)
    for k in range(n):
        q[k] = min(max(q_seed[k], lo[k]), hi[k])
    Rj = np.empty((n + 1, 3, 3))  # slot n: the world
    tj = np.empty((n + 1, 3))
    R0 = np.empty((3, 3))
    Rf = np.empty((3, 3))
    pf = np.empty(3)
    RM = np.empty((3, 3))
    pM = np.empty(3)
    J_local = np.empty((6, n))
    J = np.empty((6, n))
    for _ in range(max_iterations):
        for r in range(3):
            for c in range(3):
                Rj[n, r, c] = 1.0 if r == c else 0.0
            tj[n, r] = 0.0
        for j in range(n):
            pj = parent[j] if parent[j] >= 0 else n
            s, v = math.sin(q[j]), 1.0 - math.cos(q[j])
            for r in range(3):
                for c in range(3):
                    R0[r, c] = Rj[pj, r, 0] * R_place[j, 0, c] + Rj[pj, r, 1] * R_place[j, 1, c] \
                        + Rj[pj, r, 2] * R_place[j, 2, c]
                tj[j, r] = tj[pj, r] + Rj[pj, r, 0] * t_place[j, 0] + Rj[pj, r, 1] * t_place[j, 1] \
                    + Rj[pj, r, 2] * t_place[j, 2]
            for r in range(3):
                for c in range(3):
                    RK = R0[r, 0] * K[j, 0, c] + R0[r, 1] * K[j, 1, c] + R0[r, 2] * K[j, 2, c]
                    RK2 = R0[r, 0] * K2[j, 0, c] + R0[r, 1] * K2[j, 1, c] + R0[r, 2] * K2[j, 2, c]
                    Rj[j, r, c] = R0[r, c] + s * RK + v * RK2
        last = n - 1
        for r in range(3):
            for c in range(3):
                Rf[r, c] = Rj[last, r, 0] * R_frame[0, c] + Rj[last, r, 1] * R_frame[1, c] \
                    + Rj[last, r, 2] * R_frame[2, c]
            pf[r] = tj[last, r] + Rj[last, r, 0] * t_frame[0] + Rj[last, r, 1] * t_frame[1] \
                + Rj[last, r, 2] * t_frame[2]
        for r in range(3):  # oMf^-1 target = (Rf^T R_target, Rf^T (p_target - pf))
            for c in range(3):
                RM[r, c] = Rf[0, r] * R_target[0, c] + Rf[1, r] * R_target[1, c] + Rf[2, r] * R_target[2, c]
            pM[r] = Rf[0, r] * (p_target[0] - pf[0]) + Rf[1, r] * (p_target[1] - pf[1]) \
                + Rf[2, r] * (p_target[2] - pf[2])
        err = log6(RM, pM)  # (6,) in the palm frame: [v, w]
        if math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2) < tol_p \
                and math.sqrt(err[3] ** 2 + err[4] ** 2 + err[5] ** 2) < tol_w:
            return q, True
        for i in range(n):  # joint i's motion in the palm frame: w = Rf^T a, v = Rf^T ((p_i - p_f) x a)
            a0 = Rj[i, 0, 0] * axes[i, 0] + Rj[i, 0, 1] * axes[i, 1] + Rj[i, 0, 2] * axes[i, 2]
            a1 = Rj[i, 1, 0] * axes[i, 0] + Rj[i, 1, 1] * axes[i, 1] + Rj[i, 1, 2] * axes[i, 2]
            a2 = Rj[i, 2, 0] * axes[i, 0] + Rj[i, 2, 1] * axes[i, 1] + Rj[i, 2, 2] * axes[i, 2]
            r0, r1, r2 = tj[i, 0] - pf[0], tj[i, 1] - pf[1], tj[i, 2] - pf[2]
            c0, c1, c2 = r1 * a2 - r2 * a1, r2 * a0 - r0 * a2, r0 * a1 - r1 * a0
            for r in range(3):
                J_local[r, i] = Rf[0, r] * c0 + Rf[1, r] * c1 + Rf[2, r] * c2
                J_local[3 + r, i] = Rf[0, r] * a0 + Rf[1, r] * a1 + Rf[2, r] * a2
        Jl = jlog6(RM, pM)
        for r in range(6):
            for i in range(n):
                acc = 0.0
                for k in range(6):
                    acc += Jl[r, k] * J_local[k, i]
                J[r, i] = acc
        q = _dls_step(J, err, q, lo, hi, damping, max_step)
    return q, False


def solve_pose_ik(model: RobotModel, T_world_palm: np.ndarray, q_seed: np.ndarray,
                  config: PoseIKConfig = PoseIKConfig()) -> np.ndarray | None:
    """q_arm (n_arm,) [rad] putting the palm at the full pose (4, 4), from a seed; None when it does not
    converge inside the joint limits (this is a search step: the caller records the failure)."""
    T = np.asarray(T_world_palm, dtype=np.float64)
    lo, hi = model.arm_lower, model.arm_upper
    max_step = float(config.max_step)
    packed = _ik_chain(model)
    if packed is not None:
        q, ok = _solve(np.array(T[:3, :3]), np.array(T[:3, 3]), np.array(q_seed, dtype=np.float64), lo, hi,
                       *packed, float(config.position_tolerance),
                       float(config.angle_tolerance), int(config.max_iterations), float(config.damping), max_step)
        return q if ok else None
    m, d, fid = model.ik_model, model.ik_data, model.ik_palm_frame_id
    target = pin.SE3(T)
    q = np.minimum(np.maximum(np.asarray(q_seed, dtype=np.float64), lo), hi)
    tol_p, tol_w = config.position_tolerance, config.angle_tolerance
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
