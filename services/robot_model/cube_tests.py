"""Exact tests of placed primitives against a grid's occupied cubes, compiled with numba.

What the sphere covers of ``distance_field`` leave open (a shape within a few millimetres of the scene) is
decided here cube by cube, before coal is asked: for every occupied cell of the grid that the shape's world
AABB meets,

- a box against the cube: the separating-axis test on the 15 axes (the box's 3, the cube's 3 and their 9
  cross products). The largest separation over the axes is a lower bound on the distance when > 0, and when
  < 0 its negation is the penetration depth (for convex polyhedra the minimum translation is along one of
  these axes);
- a capsule (a sphere: a capsule of zero length) against the cube: the exact distance from its segment to the
  cube (a convex function along the segment, minimised by ternary search to far below the margins) against its
  radius.

A shape is FREE when every cube is farther than ``margin`` from it (and no part of it leaves a region grid
through a face the region cut), HIT when one cube is penetrated deeper than ``depth``, else UNKNOWN (coal
decides). The margins are those of ``distance_field`` (0.1 mm free, 0.5 mm deep), far above coal's
tolerances, so a verdict never differs from coal's (``tests/test_distance_field.py`` checks it on random
poses). Other shapes (cylinders, meshes) are left UNKNOWN.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["BOX", "CAPSULE", "OTHER", "cube_verdicts"]

BOX, CAPSULE, OTHER = 0, 1, 2  # shape kinds; a sphere is a capsule of half length 0
_FREE, _HIT, _UNKNOWN = 0, 1, 2  # as voxels.FREE / HIT / UNKNOWN
_TERNARY_STEPS = 60  # (2/3)^60 ~ 3e-11 of the segment's length


@numba.njit(cache=True, nogil=True)
def _point_cube(px: float, py: float, pz: float, cx: float, cy: float, cz: float, half: float) -> float:
    dx = max(abs(px - cx) - half, 0.0)
    dy = max(abs(py - cy) - half, 0.0)
    dz = max(abs(pz - cz) - half, 0.0)
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True, nogil=True)
def _segment_cube(t: np.ndarray, a: np.ndarray, length: float, cx: float, cy: float, cz: float,
                  half: float) -> float:
    """Distance from the segment t + s a, |s| <= length, to the cube (centre c, half side)."""
    lo, hi = -length, length
    for _ in range(_TERNARY_STEPS):
        if hi - lo <= 1e-12:
            break
        m1 = lo + (hi - lo) / 3.0
        m2 = hi - (hi - lo) / 3.0
        f1 = _point_cube(t[0] + m1 * a[0], t[1] + m1 * a[1], t[2] + m1 * a[2], cx, cy, cz, half)
        f2 = _point_cube(t[0] + m2 * a[0], t[1] + m2 * a[1], t[2] + m2 * a[2], cx, cy, cz, half)
        if f1 <= f2:
            hi = m2
        else:
            lo = m1
    s = 0.5 * (lo + hi)
    return _point_cube(t[0] + s * a[0], t[1] + s * a[1], t[2] + s * a[2], cx, cy, cz, half)


@numba.njit(cache=True, nogil=True)
def _box_cube_separation(R: np.ndarray, t: np.ndarray, h: np.ndarray, cx: float, cy: float, cz: float,
                         half: float, enough: float) -> float:
    """The largest separation [m] over the 15 separating axes of the box (R, t, half sides h) and the cube, or
    the first separation found above ``enough`` (the pair is then apart)."""
    d = np.empty(3)
    d[0], d[1], d[2] = cx - t[0], cy - t[1], cz - t[2]
    n = np.empty(3)
    best = -np.inf
    for k in range(15):
        if k < 3:  # the box's axes
            n[0], n[1], n[2] = R[0, k], R[1, k], R[2, k]
        elif k < 6:  # the cube's axes
            n[0], n[1], n[2] = 0.0, 0.0, 0.0
            n[k - 3] = 1.0
        else:  # box axis i x world axis j
            i, j = (k - 6) // 3, (k - 6) % 3
            u0, u1, u2 = R[0, i], R[1, i], R[2, i]
            if j == 0:
                n[0], n[1], n[2] = 0.0, u2, -u1
            elif j == 1:
                n[0], n[1], n[2] = -u2, 0.0, u0
            else:
                n[0], n[1], n[2] = u1, -u0, 0.0
        norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        if norm < 1e-9:  # parallel edges: the face axes cover it
            continue
        n0, n1, n2 = n[0] / norm, n[1] / norm, n[2] / norm
        box = 0.0
        for i in range(3):
            box += h[i] * abs(R[0, i] * n0 + R[1, i] * n1 + R[2, i] * n2)
        cube = half * (abs(n0) + abs(n1) + abs(n2))
        sep = abs(d[0] * n0 + d[1] * n1 + d[2] * n2) - box - cube
        if sep > enough:
            return sep
        if sep > best:
            best = sep
    return best


@numba.njit(cache=True, nogil=True)
def cube_verdicts(kind: np.ndarray, half: np.ndarray, radius: np.ndarray, R: np.ndarray, t: np.ndarray,
                  occupied: np.ndarray, index_min: np.ndarray, resolution: float, unknown: np.ndarray,
                  margin: float, depth: float) -> np.ndarray:  # pragma: no cover (compiled)
    """FREE / HIT / UNKNOWN (M,) int8 of shapes (M,) of ``kind`` (BOX: half sides ``half``; CAPSULE: radius
    ``radius`` around the segment of half length ``half[:, 2]`` along local z; OTHER: UNKNOWN) at world
    rotations R (M, 3, 3), translations t (M, 3) [m], against the occupied cells (nx, ny, nz) of a grid whose
    first cell has world index ``index_min`` (3,), cell size ``resolution`` [m]; ``unknown`` (2, 3): the faces
    beyond which the grid's outside may hold occupied cells (a region grid)."""
    n_shapes = kind.shape[0]
    out = np.full(n_shapes, _UNKNOWN, dtype=np.int8)
    nx, ny, nz = occupied.shape
    size = np.array([nx, ny, nz])
    res = resolution
    cube_half = 0.5 * res
    cube_diag = np.sqrt(3.0) * cube_half
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for m in range(n_shapes):
        if kind[m] == OTHER:
            continue
        Rm, tm = R[m], t[m]
        can_free = True
        for ax in range(3):  # the world AABB, grown by the margin, in grid cells (inclusive)
            if kind[m] == BOX:
                ext = (abs(Rm[ax, 0]) * half[m, 0] + abs(Rm[ax, 1]) * half[m, 1]
                       + abs(Rm[ax, 2]) * half[m, 2])
            else:
                ext = abs(Rm[ax, 2]) * half[m, 2] + radius[m]
            ext += margin
            i0 = int(np.floor((tm[ax] - ext) / res)) - index_min[ax]
            i1 = int(np.floor((tm[ax] + ext) / res)) - index_min[ax]
            if (i0 < 0 and unknown[0, ax]) or (i1 >= size[ax] and unknown[1, ax]):
                can_free = False
            lo[ax], hi[ax] = max(i0, 0), min(i1, size[ax] - 1)
        a = np.empty(3)
        a[0], a[1], a[2] = Rm[0, 2], Rm[1, 2], Rm[2, 2]
        verdict = _FREE
        for i in range(lo[0], hi[0] + 1):
            cx = (index_min[0] + i + 0.5) * res
            for j in range(lo[1], hi[1] + 1):
                cy = (index_min[1] + j + 0.5) * res
                for k in range(lo[2], hi[2] + 1):
                    if not occupied[i, j, k]:
                        continue
                    cz = (index_min[2] + k + 0.5) * res
                    if kind[m] == BOX:
                        sep = _box_cube_separation(Rm, tm, half[m], cx, cy, cz, cube_half, margin)
                        if sep > margin:
                            continue
                        if sep < -depth:
                            verdict = _HIT
                        else:
                            verdict = _UNKNOWN
                    else:
                        # the cube's centre against the segment first: farther than the radius and the cube's
                        # half diagonal, apart; nearer than the radius less the depth, a hit
                        s = (cx - tm[0]) * a[0] + (cy - tm[1]) * a[1] + (cz - tm[2]) * a[2]
                        s = min(max(s, -half[m, 2]), half[m, 2])
                        ex, ey, ez = cx - tm[0] - s * a[0], cy - tm[1] - s * a[1], cz - tm[2] - s * a[2]
                        e = np.sqrt(ex * ex + ey * ey + ez * ez)
                        if e > radius[m] + cube_diag + margin:
                            continue
                        if e < radius[m] - depth:
                            verdict = _HIT
                            break
                        d = _segment_cube(tm, a, half[m, 2], cx, cy, cz, cube_half)
                        if d > radius[m] + margin:
                            continue
                        if d < radius[m] - depth:
                            verdict = _HIT
                        else:
                            verdict = _UNKNOWN
                    if verdict == _HIT:
                        break
                if verdict == _HIT:
                    break
            if verdict == _HIT:
                break
        if verdict == _FREE and not can_free:
            verdict = _UNKNOWN
        out[m] = verdict
    return out
