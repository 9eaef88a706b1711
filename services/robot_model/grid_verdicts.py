"""``ShapeTable``'s grid tests compiled with numba: one pass per placed shape instead of numpy's passes per test.

The same tests as ``voxels.ShapeTable.classify`` followed by ``refine`` on a grid with its distance field, in
one loop per shape (``shape_verdicts``):

1. FREE when the shape's world AABB (grown by 1e-5 m) meets no occupied cell (the grid's prefix sums; on a
   region grid, an AABB leaving it through a face the region cut meets one);
2. HIT when an inner sphere's centre is nearer an occupied cube than its radius less ``hit_depth``
   (``DistanceField.upper``, exact);
3. FREE when every outer sphere's centre is farther than its radius plus ``free_margin`` from every occupied
   cube (``DistanceField.lower``);
4. HIT when an interior sample lies in an occupied cell;
5. else UNKNOWN.

Each test is exact where it answers (``distance_field``, ``voxels``), so the verdicts never differ from coal's
and the order only decides how much is answered cheaply (``tests/test_distance_field.py`` compares them with
coal and with the numpy tests).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["shape_verdicts"]

_FREE, _HIT, _UNKNOWN = 0, 1, 2  # as voxels.FREE / HIT / UNKNOWN
_AABB_GROWTH = 1e-5  # [m] as voxels._AABB_GROWTH
_SQRT3_2 = np.sqrt(3.0) / 2


@numba.njit(cache=True, nogil=True)
def _field_cell(px: float, py: float, pz: float, inv_res: float, f_min: np.ndarray, f_shape: np.ndarray
                ) -> tuple[int, int, int, bool]:
    """The field cell holding the point (the nearest cell when outside) and whether it is inside."""
    i = int(np.floor(px * inv_res)) - f_min[0]
    j = int(np.floor(py * inv_res)) - f_min[1]
    k = int(np.floor(pz * inv_res)) - f_min[2]
    inside = 0 <= i < f_shape[0] and 0 <= j < f_shape[1] and 0 <= k < f_shape[2]
    i = min(max(i, 0), f_shape[0] - 1)
    j = min(max(j, 0), f_shape[1] - 1)
    k = min(max(k, 0), f_shape[2] - 1)
    return i, j, k, inside


@numba.njit(cache=True, nogil=True)
def _lower(px: float, py: float, pz: float, res: float, f_min: np.ndarray, f_shape: np.ndarray,
           centre: np.ndarray, occ_lo: np.ndarray, occ_hi: np.ndarray, cut_lo: np.ndarray, cut_hi: np.ndarray,
           complete: bool) -> float:
    """``DistanceField.lower`` of one point (the field not empty)."""
    cut = min(min(px - cut_lo[0], cut_hi[0] - px), min(py - cut_lo[1], cut_hi[1] - py),
              min(pz - cut_lo[2], cut_hi[2] - pz))
    i, j, k, inside = _field_cell(px, py, pz, 1.0 / res, f_min, f_shape)
    cx = (i + f_min[0] + 0.5) * res
    cy = (j + f_min[1] + 0.5) * res
    cz = (k + f_min[2] + 0.5) * res
    dx, dy, dz = px - cx, py - cy, pz - cz
    lb = centre[i, j, k] - np.sqrt(dx * dx + dy * dy + dz * dz) - res * _SQRT3_2
    if complete and not inside:
        ox = max(0.0, max(occ_lo[0] - px, px - occ_hi[0]))
        oy = max(0.0, max(occ_lo[1] - py, py - occ_hi[1]))
        oz = max(0.0, max(occ_lo[2] - pz, pz - occ_hi[2]))
        lb = max(lb, np.sqrt(ox * ox + oy * oy + oz * oz))
    return max(min(lb, cut), 0.0)


@numba.njit(cache=True, nogil=True)
def _upper(px: float, py: float, pz: float, res: float, f_min: np.ndarray, f_shape: np.ndarray,
           nearest: np.ndarray) -> float:
    """``DistanceField.upper`` (exact) of one point (the field not empty)."""
    i, j, k, _ = _field_cell(px, py, pz, 1.0 / res, f_min, f_shape)
    half = res / 2
    dx = max(0.0, abs(px - (nearest[i, j, k, 0] + 0.5) * res) - half)
    dy = max(0.0, abs(py - (nearest[i, j, k, 1] + 0.5) * res) - half)
    dz = max(0.0, abs(pz - (nearest[i, j, k, 2] + 0.5) * res) - half)
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True, nogil=True)
def _box_count(P: np.ndarray, j0: np.ndarray, j1: np.ndarray, shape: np.ndarray) -> int:
    i0 = np.empty(3, dtype=np.int64)
    i1 = np.empty(3, dtype=np.int64)
    for a in range(3):
        i0[a] = min(max(j0[a], 0), shape[a])
        i1[a] = min(max(j1[a], 0), shape[a])
    x0, y0, z0 = i0[0], i0[1], i0[2]
    x1, y1, z1 = i1[0], i1[1], i1[2]
    return (P[x1, y1, z1] - P[x0, y1, z1] - P[x1, y0, z1] - P[x1, y1, z0]
            + P[x0, y0, z1] + P[x0, y1, z0] + P[x1, y0, z0] - P[x0, y0, z0])


@numba.njit(cache=True, nogil=True)
def shape_verdicts(shape_ids: np.ndarray, rows: np.ndarray, R_base: np.ndarray, t_base: np.ndarray,
                   R_local: np.ndarray, t_local: np.ndarray,
                   centre: np.ndarray, core: np.ndarray, rounding: np.ndarray,
                   outer_c: np.ndarray, outer_r: np.ndarray, outer_at: np.ndarray,
                   inner_c: np.ndarray, inner_r: np.ndarray, inner_at: np.ndarray,
                   samples: np.ndarray, samples_at: np.ndarray,
                   occupied: np.ndarray, prefix: np.ndarray, g_min: np.ndarray, res: float, unknown: np.ndarray,
                   complete_grid: bool,
                   f_centre: np.ndarray, f_nearest: np.ndarray, f_min: np.ndarray, occ_lo: np.ndarray,
                   occ_hi: np.ndarray, cut_lo: np.ndarray, cut_hi: np.ndarray, f_complete: bool,
                   free_margin: float, hit_depth: float) -> np.ndarray:  # pragma: no cover (compiled)
    """FREE / HIT / UNKNOWN (M,) int8 of shapes ``shape_ids`` (M,) placed at ``R_base[rows[m]] @ R_local``,
    ``R_base[rows[m]] @ t_local + t_base[rows[m]]`` (world rotations (M, 3, 3) and translations (M, 3): a frame
    (B, 3, 3), (B, 3) per row, the shape's placement (3, 3), (3,) in it; see the module docstring). Per shape g: local AABB ``centre[g]``, ``core[g]``,
    ``rounding[g]``; outer spheres ``outer_c/r[outer_at[g]:outer_at[g + 1]]``, inner spheres and interior samples
    likewise. The grid: ``occupied`` (nx, ny, nz), ``prefix`` (nx+1, ny+1, nz+1), first cell ``g_min`` (3,),
    cell size ``res`` [m], faces ``unknown`` (2, 3); its field (not empty): ``f_centre`` (field cells),
    ``f_nearest`` (.., 3), first cell ``f_min``, occupied box ``occ_lo``/``occ_hi``, cut faces
    ``cut_lo``/``cut_hi``, ``f_complete``."""
    n = shape_ids.shape[0]
    out = np.empty(n, dtype=np.int8)
    shape = np.array(occupied.shape, dtype=np.int64)
    f_shape = np.array(f_centre.shape, dtype=np.int64)
    j0 = np.empty(3, dtype=np.int64)
    j1 = np.empty(3, dtype=np.int64)
    inv_res = 1.0 / res
    Rm = np.empty((3, 3))
    tm = np.empty(3)
    for m in range(n):
        g = shape_ids[m]
        Rb, tb = R_base[rows[m]], t_base[rows[m]]
        for a in range(3):
            for c in range(3):
                Rm[a, c] = Rb[a, 0] * R_local[0, c] + Rb[a, 1] * R_local[1, c] + Rb[a, 2] * R_local[2, c]
            tm[a] = Rb[a, 0] * t_local[0] + Rb[a, 1] * t_local[1] + Rb[a, 2] * t_local[2] + tb[a]
        # 1. the AABB against the prefix sums
        outside = False
        for a in range(3):
            c = tm[a] + Rm[a, 0] * centre[g, 0] + Rm[a, 1] * centre[g, 1] + Rm[a, 2] * centre[g, 2]
            h = (abs(Rm[a, 0]) * core[g, 0] + abs(Rm[a, 1]) * core[g, 1] + abs(Rm[a, 2]) * core[g, 2]
                 + rounding[g] + _AABB_GROWTH)
            j0[a] = int(np.floor((c - h) / res)) - g_min[a]
            j1[a] = int(np.floor((c + h) / res)) - g_min[a] + 1
            if not complete_grid and ((j0[a] < 0 and unknown[0, a]) or (j1[a] > shape[a] and unknown[1, a])):
                outside = True
        if not outside and _box_count(prefix, j0, j1, shape) == 0:
            out[m] = _FREE
            continue
        verdict = _UNKNOWN
        # 2. an inner sphere reaching into a cube
        for s in range(inner_at[g], inner_at[g + 1]):
            px = tm[0] + Rm[0, 0] * inner_c[s, 0] + Rm[0, 1] * inner_c[s, 1] + Rm[0, 2] * inner_c[s, 2]
            py = tm[1] + Rm[1, 0] * inner_c[s, 0] + Rm[1, 1] * inner_c[s, 1] + Rm[1, 2] * inner_c[s, 2]
            pz = tm[2] + Rm[2, 0] * inner_c[s, 0] + Rm[2, 1] * inner_c[s, 1] + Rm[2, 2] * inner_c[s, 2]
            if _upper(px, py, pz, res, f_min, f_shape, f_nearest) < inner_r[s] - hit_depth:
                verdict = _HIT
                break
        if verdict == _UNKNOWN:
            # 3. every outer sphere clear of the cubes
            free = True
            for s in range(outer_at[g], outer_at[g + 1]):
                px = tm[0] + Rm[0, 0] * outer_c[s, 0] + Rm[0, 1] * outer_c[s, 1] + Rm[0, 2] * outer_c[s, 2]
                py = tm[1] + Rm[1, 0] * outer_c[s, 0] + Rm[1, 1] * outer_c[s, 1] + Rm[1, 2] * outer_c[s, 2]
                pz = tm[2] + Rm[2, 0] * outer_c[s, 0] + Rm[2, 1] * outer_c[s, 1] + Rm[2, 2] * outer_c[s, 2]
                if not _lower(px, py, pz, res, f_min, f_shape, f_centre, occ_lo, occ_hi, cut_lo, cut_hi,
                              f_complete) > outer_r[s] + free_margin:
                    free = False
                    break
            if free:
                verdict = _FREE
        if verdict == _UNKNOWN:
            # 4. an interior sample in an occupied cell
            for s in range(samples_at[g], samples_at[g + 1]):
                px = tm[0] + Rm[0, 0] * samples[s, 0] + Rm[0, 1] * samples[s, 1] + Rm[0, 2] * samples[s, 2]
                py = tm[1] + Rm[1, 0] * samples[s, 0] + Rm[1, 1] * samples[s, 1] + Rm[1, 2] * samples[s, 2]
                pz = tm[2] + Rm[2, 0] * samples[s, 0] + Rm[2, 1] * samples[s, 1] + Rm[2, 2] * samples[s, 2]
                i = int(np.floor(px * inv_res)) - g_min[0]
                j = int(np.floor(py * inv_res)) - g_min[1]
                k = int(np.floor(pz * inv_res)) - g_min[2]
                if 0 <= i < shape[0] and 0 <= j < shape[1] and 0 <= k < shape[2] and occupied[i, j, k]:
                    verdict = _HIT
                    break
        out[m] = verdict
    return out
