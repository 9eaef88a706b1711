"""``SphericalWristIK``'s solve compiled with numba: one loop per target instead of numpy's passes over every
branch of every target.

The same arithmetic as ``srs_ik.SphericalWristIK._solve`` (the numpy form, kept as the reference and for
reading): per target, joint 4 from the wrist centre's distance to the shoulder (2 branches), per q3 value
joints 1-2 (2 branches) and joints 5-6 (2 branches), each angle wrapped by 2 pi into its limits nearest the
seed, the valid branch nearest the seed (weighted joint-space distance over joints 1-6; the first of equal
ones, in the numpy form's order: q4 branch, q3 value, q1 branch, q5 branch). The q3 grid is tried only for the
targets whose seed q3 gives no solution while the wrist centre is in reach, as in ``solve``.
``tests/test_wam_ik.py`` compares the two forms.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["solve_rows"]


@numba.njit(cache=True, nogil=True, inline="always")
def _dot(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    return a0 * b0 + a1 * b1 + a2 * b2


@numba.njit(cache=True, nogil=True)
def _rotate(a: np.ndarray, angle: float, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """v rotated about the unit axis a (3,) by angle [rad] (Rodrigues, as ``srs_ik._rotate``)."""
    c, s = math.cos(angle), math.sin(angle)
    cx = a[1] * v2 - a[2] * v1
    cy = a[2] * v0 - a[0] * v2
    cz = a[0] * v1 - a[1] * v0
    k = (v0 * a[0] + v1 * a[1] + v2 * a[2]) * (1.0 - c)
    return v0 * c + cx * s + k * a[0], v1 * c + cy * s + k * a[1], v2 * c + cz * s + k * a[2]


@numba.njit(cache=True, nogil=True)
def _angle_about(a: np.ndarray, x0: float, x1: float, x2: float, y0: float, y1: float, y2: float) -> float:
    """Angle [rad] of the rotation about the unit axis a (3,) taking x to y (as ``srs_ik._angle_about``)."""
    kx = x0 * a[0] + x1 * a[1] + x2 * a[2]
    xp0, xp1, xp2 = x0 - kx * a[0], x1 - kx * a[1], x2 - kx * a[2]
    ky = y0 * a[0] + y1 * a[1] + y2 * a[2]
    yp0, yp1, yp2 = y0 - ky * a[0], y1 - ky * a[1], y2 - ky * a[2]
    c0 = a[1] * xp2 - a[2] * xp1
    c1 = a[2] * xp0 - a[0] * xp2
    c2 = a[0] * xp1 - a[1] * xp0
    return math.atan2(c0 * yp0 + c1 * yp1 + c2 * yp2, xp0 * yp0 + xp1 * yp1 + xp2 * yp2)


@numba.njit(cache=True, nogil=True)
def _two_axes(a: np.ndarray, b: np.ndarray, x0: float, x1: float, x2: float, d0: float, d1: float, d2: float,
              out: np.ndarray) -> bool:
    """Paden-Kahan subproblem 2 (as ``srs_ik._two_axes``): ``out`` (2, 2) gets (t1, t2) of the two branches
    (g, -g); returns whether they are valid."""
    c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    ab0 = a[1] * b[2] - a[2] * b[1]
    ab1 = a[2] * b[0] - a[0] * b[2]
    ab2 = a[0] * b[1] - a[1] * b[0]
    n2 = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
    ad = d0 * a[0] + d1 * a[1] + d2 * a[2]
    bx = x0 * b[0] + x1 * b[1] + x2 * b[2]
    alpha = (ad - c * bx) / (1.0 - c * c)
    beta = (bx - c * ad) / (1.0 - c * c)
    g2 = (x0 * x0 + x1 * x1 + x2 * x2 - alpha ** 2 - beta ** 2 - 2 * alpha * beta * c) / n2
    g = math.sqrt(max(g2, 0.0))
    for h in range(2):
        gs = g if h == 0 else -g
        z0 = alpha * a[0] + beta * b[0] + gs * ab0
        z1 = alpha * a[1] + beta * b[1] + gs * ab1
        z2 = alpha * a[2] + beta * b[2] + gs * ab2
        out[h, 1] = _angle_about(b, x0, x1, x2, z0, z1, z2)
        out[h, 0] = _angle_about(a, z0, z1, z2, d0, d1, d2)
    return g2 >= -1e-12


@numba.njit(cache=True, nogil=True)
def _best(P: np.ndarray, O: np.ndarray, seed: np.ndarray, q3s: np.ndarray, axes: np.ndarray, origin3: np.ndarray,
          shoulder: np.ndarray, wrist: np.ndarray, z0: np.ndarray, L: float, lower: np.ndarray, upper: np.ndarray,
          wraps: np.ndarray, n_wraps: np.ndarray, weights: np.ndarray, q_out: np.ndarray) -> tuple[bool, bool]:
    """One target over the q3 values ``q3s``: writes the best q (6,) into ``q_out``; returns (ok, in reach)."""
    a4 = axes[3]
    d0 = P[0] - L * O[0] - shoulder[0]
    d1 = P[1] - L * O[1] - shoulder[1]
    d2 = P[2] - L * O[2] - shoulder[2]
    D2 = d0 * d0 + d1 * d1 + d2 * d2
    u0, u1, u2 = shoulder[0] - origin3[0], shoulder[1] - origin3[1], shoulder[2] - origin3[2]
    w0, w1, w2 = wrist[0] - origin3[0], wrist[1] - origin3[1], wrist[2] - origin3[2]
    au = _dot(a4[0], a4[1], a4[2], u0, u1, u2)
    aw = _dot(a4[0], a4[1], a4[2], w0, w1, w2)
    A_ = _dot(u0, u1, u2, w0, w1, w2) - au * aw
    B_ = _dot(u0, u1, u2, a4[1] * w2 - a4[2] * w1, a4[2] * w0 - a4[0] * w2, a4[0] * w1 - a4[1] * w0)
    C_ = 0.5 * (_dot(w0, w1, w2, w0, w1, w2) + _dot(u0, u1, u2, u0, u1, u2) - D2) - au * aw
    R_ = math.hypot(A_, B_)
    ratio = C_ / max(R_, 1e-12)
    ok4 = abs(ratio) <= 1.0 + 1e-12
    if not ok4:
        return False, False
    phi = math.atan2(B_, A_)
    delta = math.acos(min(max(ratio, -1.0), 1.0))
    best = np.inf
    Q = np.empty(6)
    t12 = np.empty((2, 2))
    t56 = np.empty((2, 2))
    for e in range(2):
        q4 = phi + delta if e == 0 else phi - delta
        q4 = math.atan2(math.sin(q4), math.cos(q4))
        r0, r1, r2 = _rotate(a4, q4, w0, w1, w2)
        x0 = origin3[0] + r0 - shoulder[0]
        x1 = origin3[1] + r1 - shoulder[1]
        x2 = origin3[2] + r2 - shoulder[2]
        for g in range(q3s.size):
            q3 = q3s[g]
            y0, y1, y2 = _rotate(axes[2], q3, x0, x1, x2)
            ok12 = _two_axes(axes[0], axes[1], y0, y1, y2, d0, d1, d2, t12)
            if not ok12:
                continue
            for h in range(2):
                q1, q2 = t12[h, 0], t12[h, 1]
                v0, v1, v2 = _rotate(axes[0], -q1, O[0], O[1], O[2])
                v0, v1, v2 = _rotate(axes[1], -q2, v0, v1, v2)
                v0, v1, v2 = _rotate(axes[2], -q3, v0, v1, v2)
                v0, v1, v2 = _rotate(a4, -q4, v0, v1, v2)
                ok56 = _two_axes(axes[4], axes[5], z0[0], z0[1], z0[2], v0, v1, v2, t56)
                if not ok56:
                    continue
                for k in range(2):
                    Q[0], Q[1], Q[2], Q[3], Q[4], Q[5] = q1, q2, q3, q4, t56[k, 0], t56[k, 1]
                    valid = True
                    for j in range(6):
                        qj = Q[j]
                        if n_wraps[j] == 1:
                            if not (qj >= lower[j] - 1e-12 and qj <= upper[j] + 1e-12):
                                valid = False
                                break
                            continue
                        gap, pick = np.inf, 0.0
                        for m in range(n_wraps[j]):
                            cand = qj + wraps[j, m]
                            if cand >= lower[j] - 1e-12 and cand <= upper[j] + 1e-12:
                                if abs(cand - seed[j]) < gap:
                                    gap, pick = abs(cand - seed[j]), cand
                        if gap == np.inf:
                            valid = False
                            break
                        Q[j] = pick
                    if not valid:
                        continue
                    cost = 0.0
                    for j in range(6):
                        cost += (Q[j] - seed[j]) ** 2 * weights[j]
                    if cost < best:
                        best = cost
                        for j in range(6):
                            q_out[j] = min(max(Q[j], lower[j]), upper[j])
    return best < np.inf, True


@numba.njit(cache=True, nogil=True)
def solve_rows(P: np.ndarray, O: np.ndarray, seeds: np.ndarray, grid: np.ndarray, axes: np.ndarray,
               origin3: np.ndarray, shoulder: np.ndarray, wrist: np.ndarray, z0: np.ndarray, L: float,
               lower: np.ndarray, upper: np.ndarray, wraps: np.ndarray, n_wraps: np.ndarray, weights: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover (compiled)
    """Per target (B,): palm points P (B, 3), unit outs O (B, 3), seeds (B, 7) inside the limits; the q3 grid
    (G,) for targets the seed's q3 does not reach. Returns q (B, 7) (the seed where not ok) and ok (B,).
    ``wraps`` (6, 5) and ``n_wraps`` (6,): per joint 1-6 the 2 pi multiples that can bring an angle into its
    limits (``SphericalWristIK._wraps``)."""
    B = P.shape[0]
    q = seeds.copy()
    ok = np.zeros(B, dtype=np.bool_)
    one = np.empty(1)
    q6 = np.empty(6)
    for b in range(B):
        one[0] = seeds[b, 2]
        good, reach = _best(P[b], O[b], seeds[b], one, axes, origin3, shoulder, wrist, z0, L, lower, upper,
                            wraps, n_wraps, weights, q6)
        if not good and reach:
            good, reach = _best(P[b], O[b], seeds[b], grid, axes, origin3, shoulder, wrist, z0, L, lower, upper,
                                wraps, n_wraps, weights, q6)
        if good:
            ok[b] = True
            for j in range(6):
                q[b, j] = q6[j]
    return q, ok


@numba.njit(cache=True, nogil=True)
def palm_rows(q: np.ndarray, axes: np.ndarray, origins: np.ndarray, p0: np.ndarray, z0: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover (compiled)
    """Palm origin (B, 3) and z axis (B, 3) at q (B, 7) by the product of exponentials of the zero
    configuration (joint j turns about the line through ``origins[j]`` along ``axes[j]``; palm at ``p0``, z
    along ``z0`` at q = 0), last joint first."""
    B, J = q.shape
    p = np.empty((B, 3))
    z = np.empty((B, 3))
    for b in range(B):
        p0_, p1_, p2_ = p0[0], p0[1], p0[2]
        z0_, z1_, z2_ = z0[0], z0[1], z0[2]
        for j in range(J - 1, -1, -1):
            o = origins[j]
            r0, r1, r2 = _rotate(axes[j], q[b, j], p0_ - o[0], p1_ - o[1], p2_ - o[2])
            p0_, p1_, p2_ = r0 + o[0], r1 + o[1], r2 + o[2]
            z0_, z1_, z2_ = _rotate(axes[j], q[b, j], z0_, z1_, z2_)
        p[b, 0], p[b, 1], p[b, 2] = p0_, p1_, p2_
        z[b, 0], z[b, 1], z[b, 2] = z0_, z1_, z2_
    return p, z


@numba.njit(cache=True, nogil=True)
def palm_poses(q: np.ndarray, axes: np.ndarray, origins: np.ndarray, T0: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Palm poses (B, 4, 4) at q (B, 7) by the product of exponentials of the zero configuration (palm pose
    ``T0`` (4, 4) at q = 0; as ``palm_rows``, the rotation's three columns turned with the origin)."""
    B, J = q.shape
    out = np.zeros((B, 4, 4))
    for b in range(B):
        p0_, p1_, p2_ = T0[0, 3], T0[1, 3], T0[2, 3]
        for j in range(J - 1, -1, -1):
            o = origins[j]
            r0, r1, r2 = _rotate(axes[j], q[b, j], p0_ - o[0], p1_ - o[1], p2_ - o[2])
            p0_, p1_, p2_ = r0 + o[0], r1 + o[1], r2 + o[2]
        out[b, 0, 3], out[b, 1, 3], out[b, 2, 3] = p0_, p1_, p2_
        for c in range(3):
            v0, v1, v2 = T0[0, c], T0[1, c], T0[2, c]
            for j in range(J - 1, -1, -1):
                v0, v1, v2 = _rotate(axes[j], q[b, j], v0, v1, v2)
            out[b, 0, c], out[b, 1, c], out[b, 2, c] = v0, v1, v2
        out[b, 3, 3] = 1.0
    return out
