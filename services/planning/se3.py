"""The logarithm of SE(3) and its Jacobian, compiled with numba: pinocchio's ``log3``, ``log6``, ``Jlog3`` and
``Jlog6`` (``pinocchio/src/spatial/log.hxx``, the same formulas, Taylor thresholds and branches), for the
full-pose IK (``approach.solve_pose_ik``) to run its whole iteration compiled. They agree with pinocchio's to
rounding (``tests/test_planning.py`` compares them on random poses, near-identity and near-pi rotations
included).

Conventions as pinocchio's: a twist is (linear, angular); rotations are (3, 3) arrays acting on columns.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["jlog6", "log3", "log6"]

_EPS = float(np.finfo(np.float64).eps)
_PREC2 = _EPS ** (1.0 / 3.0)  # TaylorSeriesExpansion<double>::precision<2>()
_PREC3 = _EPS ** (1.0 / 4.0)  # precision<3>()


@numba.njit(cache=True, nogil=True)
def _theta_axis(i0: int, val: float, R: np.ndarray) -> tuple[float, np.ndarray]:  # pragma: no cover
    """pinocchio's ``internal::compute_theta_axis<i0>``: angle and unit axis of a rotation near pi."""
    i1, i2 = (i0 + 1) % 3, (i0 + 2) % 3
    s = math.sqrt(val + _EPS + _EPS * _EPS) * (1.0 if R[i2, i1] >= R[i1, i2] else -1.0)
    axis = np.empty(3)
    axis[i0] = s / 2.0
    axis[i1] = 1.0 / (2.0 * s) * (R[i1, i0] + R[i0, i1])
    axis[i2] = 1.0 / (2.0 * s) * (R[i2, i0] + R[i0, i2])
    w = 1.0 / (2.0 * s) * (R[i2, i1] - R[i1, i2])
    norm = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    angle = 2.0 * math.atan2(norm, w)
    return angle, axis / norm


@numba.njit(cache=True, nogil=True)
def log3(R: np.ndarray) -> tuple[np.ndarray, float]:  # pragma: no cover (compiled)
    """Angle-axis vector (3,) [rad] and angle theta in [0, pi] of a rotation (3, 3)."""
    Rn = np.empty((3, 3))  # renormalize_rotation_matrix
    c0 = R[:, 0] / math.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2 + R[2, 0] ** 2)
    c1 = R[:, 1] / math.sqrt(R[0, 1] ** 2 + R[1, 1] ** 2 + R[2, 1] ** 2)
    c2 = np.array([c0[1] * c1[2] - c0[2] * c1[1], c0[2] * c1[0] - c0[0] * c1[2], c0[0] * c1[1] - c0[1] * c1[0]])
    c0 = np.array([c1[1] * c2[2] - c1[2] * c2[1], c1[2] * c2[0] - c1[0] * c2[2], c1[0] * c2[1] - c1[1] * c2[0]])
    for r in range(3):
        Rn[r, 0], Rn[r, 1], Rn[r, 2] = c0[r], c1[r], c2[r]
    tr = Rn[0, 0] + Rn[1, 1] + Rn[2, 2]
    cos_value = (tr - 1.0) / 2.0
    out = np.empty(3)
    if cos_value >= -1.0 + _PREC2:
        acos_expansion = math.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
        if tr <= 3.0 - _PREC2:
            theta = math.acos(cos_value) if tr >= -1.0 + _PREC2 else math.pi - acos_expansion
        else:
            theta = acos_expansion
        a0 = 0.5 * (Rn[2, 1] - Rn[1, 2])
        a1 = 0.5 * (Rn[0, 2] - Rn[2, 0])
        a2 = 0.5 * (Rn[1, 0] - Rn[0, 1])
        n2 = a0 * a0 + a1 * a1 + a2 * a2
        t = theta / math.sin(theta) if theta >= _PREC2 else 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
        out[0], out[1], out[2] = t * a0, t * a1, t * a2
        return out, theta
    v0 = 2.0 * Rn[0, 0] - tr + 1.0
    v1 = 2.0 * Rn[1, 1] - tr + 1.0
    v2 = 2.0 * Rn[2, 2] - tr + 1.0
    if v0 >= v1:
        i0, val = (0, v0) if v0 >= v2 else (2, v2)
    else:
        i0, val = (1, v1) if v1 >= v2 else (2, v2)
    theta, axis = _theta_axis(i0, val, Rn)
    return theta * axis, theta


@numba.njit(cache=True, nogil=True)
def log6(R: np.ndarray, p: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """The twist (6,) (linear, angular) whose exponential is the pose (R (3, 3), p (3,))."""
    a0 = 0.5 * (R[2, 1] - R[1, 2])
    a1 = 0.5 * (R[0, 2] - R[2, 0])
    a2 = 0.5 * (R[1, 0] - R[0, 1])
    t2 = a0 * a0 + a1 * a1 + a2 * a2
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    w, theta = log3(R)
    st, ct = math.sin(theta), math.cos(theta)
    if tr >= 3.0 - _PREC2:
        alpha = 1.0 - t2 / 12.0 - t2 * t2 / 720.0
        beta = 1.0 / 12.0 + t2 / 720.0
    else:
        alpha = theta * st / (2.0 * (1.0 - ct))
        beta = 1.0 / (theta * theta) - st / (2.0 * theta * (1.0 - ct))
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    cross = np.array([w[1] * p[2] - w[2] * p[1], w[2] * p[0] - w[0] * p[2], w[0] * p[1] - w[1] * p[0]])
    out = np.empty(6)
    for k in range(3):
        out[k] = alpha * p[k] - 0.5 * cross[k] + (beta * wp) * w[k]
        out[3 + k] = w[k]
    return out


@numba.njit(cache=True, nogil=True)
def _add_half_skew(M: np.ndarray, v: np.ndarray) -> None:  # pragma: no cover (compiled)
    """M += skew(v / 2) in place (pinocchio's ``addSkew`` of half the vector), for a (3, 3) M."""
    h0, h1, h2 = 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]
    M[0, 1] -= h2
    M[0, 2] += h1
    M[1, 0] += h2
    M[1, 2] -= h0
    M[2, 0] -= h1
    M[2, 1] += h0


@numba.njit(cache=True, nogil=True)
def _jlog3(theta: float, w: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    if theta < _PREC3:  # (the other branch's divisions are not evaluated: numba raises on 0 / 0)
        alpha = 1.0 / 12.0 + theta * theta / 720.0
        diag = 0.5 * (2.0 - theta * theta / 6.0)
    else:
        st_1mct = math.sin(theta) / (1.0 - math.cos(theta))
        alpha = 1.0 / (theta * theta) - st_1mct / (2.0 * theta)
        diag = 0.5 * (theta * st_1mct)
    J = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            J[r, c] = alpha * w[r] * w[c]
        J[r, r] += diag
    _add_half_skew(J, w)
    return J


@numba.njit(cache=True, nogil=True)
def jlog6(R: np.ndarray, p: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """The Jacobian (6, 6) of ``log6`` at the pose (R (3, 3), p (3,)) (pinocchio's ``Jlog6``)."""
    w, t = log3(R)
    A = _jlog3(t, w)
    t2 = t * t
    if t < _PREC3:
        beta = 1.0 / 12.0 + t2 / 720.0
        beta_dot_over_theta = 1.0 / 360.0
    else:
        tinv = 1.0 / t
        t2inv = tinv * tinv
        st, ct = math.sin(t), math.cos(t)
        inv_2_2ct = 1.0 / (2.0 * (1.0 - ct))
        beta = t2inv - st * tinv * inv_2_2ct
        beta_dot_over_theta = -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv_2_2ct
    wTp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    C = np.empty((3, 3))
    for r in range(3):
        v3 = (beta_dot_over_theta * wTp) * w[r] - (t2 * beta_dot_over_theta + 2.0 * beta) * p[r]
        for c in range(3):
            C[r, c] = v3 * w[c] + beta * w[r] * p[c]
        C[r, r] += wTp * beta
    _add_half_skew(C, p)
    out = np.zeros((6, 6))
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, c]
            out[3 + r, 3 + c] = A[r, c]
            acc = 0.0
            for k in range(3):
                acc += C[r, k] * A[k, c]
            out[r, 3 + c] = acc
    return out
