"""The checker's clear-space tests, compiled with numba: which (state, geom) and (state, self pair) coal must see.

Both tests only ever set aside what certainly touches nothing; everything else goes to coal, which decides every
contact (``checker``):

- ``scene_pending``: a placed geom is clear of a scene when the box around its bounding sphere meets no
  occupied cell of the scene's grid (``occupancy.Occupancy``: a superset of the octree's cells, as a 3-D
  prefix sum), else when the box around every sphere of its outer cover does (the cover's union contains the
  geom). A box reaching out of the grid through a face where the grid's region cut the scene is never clear.
  The box test is ``VoxelGrid.count``'s (closed boxes, grown by ``margin``).
- ``self_pending``: a self pair is apart when its bounding spheres are, else when every sphere of one geom's
  cover is farther than its radius (+ ``_APART``) from the other geom, a box, sphere, capsule or cylinder,
  measured exactly; a pair of two other shapes always goes to coal once its bounding spheres meet.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["BOX", "CAPSULE", "CYLINDER", "SPHERE", "scene_pending", "self_pending", "shape_distance"]

BOX, SPHERE, CAPSULE, CYLINDER = 0, 1, 2, 3
_APART = 1e-4  # [m] sphere-to-shape clearance below which a self pair goes to coal
_BOUNDING_SLACK = 1e-6  # [m] bounding spheres this close count as meeting


@numba.njit(cache=True, nogil=True)
def shape_distance(kind: int, params: np.ndarray, x: float, y: float, z: float) -> float:  # pragma: no cover
    """Exact distance [m] from a point (x, y, z) in a primitive's frame to the primitive (0 inside): box
    (params = half sides), sphere (radius), capsule and cylinder (radius, half length along z)."""
    if kind == BOX:
        gx = max(abs(x) - params[0], 0.0)
        gy = max(abs(y) - params[1], 0.0)
        gz = max(abs(z) - params[2], 0.0)
        return math.sqrt(gx * gx + gy * gy + gz * gz)
    r = params[0]
    if kind == SPHERE:
        return max(math.sqrt(x * x + y * y + z * z) - r, 0.0)
    hl = params[1]
    if kind == CAPSULE:
        dz = z - min(max(z, -hl), hl)
        return max(math.sqrt(x * x + y * y + dz * dz) - r, 0.0)
    radial = max(math.sqrt(x * x + y * y) - r, 0.0)
    axial = max(abs(z) - hl, 0.0)
    return math.sqrt(radial * radial + axial * axial)


@numba.njit(cache=True, nogil=True)
def _span(c: float, half: float, res: float, first: int, n: int) -> tuple[int, int]:  # pragma: no cover
    """The cell range [j0, j1) (grid indices, unclipped) that the closed interval c +- half [m] meets."""
    j0 = np.int64(math.floor((c - half) / res)) - first
    j1 = np.int64(math.floor((c + half) / res)) - first + 1
    return j0, j1


@numba.njit(cache=True, nogil=True)
def _blocked(P: np.ndarray, res: float, index_min: np.ndarray, shape: np.ndarray, unknown: np.ndarray,
             complete: bool, cx: float, cy: float, cz: float, half: float) -> bool:  # pragma: no cover
    """Whether the closed box centre +- half [m] meets an occupied cell of the prefix-summed grid P (or leaves
    the grid through a face the region cut): ``VoxelGrid.count(...) > 0``."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    a0, a1 = _span(cx, half, res, index_min[0], nx)
    b0, b1 = _span(cy, half, res, index_min[1], ny)
    c0, c1 = _span(cz, half, res, index_min[2], nz)
    if not complete:
        if (a0 < 0 and unknown[0, 0]) or (a1 > nx and unknown[1, 0]):
            return True
        if (b0 < 0 and unknown[0, 1]) or (b1 > ny and unknown[1, 1]):
            return True
        if (c0 < 0 and unknown[0, 2]) or (c1 > nz and unknown[1, 2]):
            return True
    x0, x1 = min(max(a0, 0), nx), min(max(a1, 0), nx)
    y0, y1 = min(max(b0, 0), ny), min(max(b1, 0), ny)
    z0, z1 = min(max(c0, 0), nz), min(max(c1, 0), nz)
    n = (P[x1, y1, z1] - P[x0, y1, z1] - P[x1, y0, z1] - P[x1, y1, z0]
         + P[x0, y0, z1] + P[x0, y1, z0] + P[x1, y0, z0] - P[x0, y0, z0])
    return n > 0


@numba.njit(cache=True, nogil=True)
def scene_pending(R: np.ndarray, t: np.ndarray, shift: np.ndarray, ids: np.ndarray, centre: np.ndarray,
                  radius: np.ndarray, cover_c: np.ndarray, cover_r: np.ndarray, cover_at: np.ndarray,
                  P: np.ndarray, res: float, index_min: np.ndarray, shape: np.ndarray, unknown: np.ndarray,
                  complete: bool, margin: float) -> np.ndarray:  # pragma: no cover (compiled)
    """(S, k) bool: geoms ``ids`` (k,) placed at R (S, G, 3, 3), t (S, G, 3) [m] less ``shift`` (S, 3) [m]
    (a hand's back-off) that may meet an occupied cell; ``centre`` (G, 3), ``radius`` (G,): bounding spheres in
    the geom frames; geom g's cover spheres ``cover_c/r[cover_at[g]:cover_at[g + 1]]``; the grid: prefix sum
    P, cell size ``res``, first cell ``index_min`` (3,), ``shape`` (3,), cut faces ``unknown`` (2, 3)."""
    S, k = R.shape[0], ids.shape[0]
    out = np.zeros((S, k), dtype=np.bool_)
    for s in range(S):
        for j in range(k):
            g = ids[j]
            Rg, tg = R[s, g], t[s, g]
            ox, oy, oz = tg[0] - shift[s, 0], tg[1] - shift[s, 1], tg[2] - shift[s, 2]
            c0, c1, c2 = centre[g, 0], centre[g, 1], centre[g, 2]
            cx = ox + Rg[0, 0] * c0 + Rg[0, 1] * c1 + Rg[0, 2] * c2
            cy = oy + Rg[1, 0] * c0 + Rg[1, 1] * c1 + Rg[1, 2] * c2
            cz = oz + Rg[2, 0] * c0 + Rg[2, 1] * c1 + Rg[2, 2] * c2
            if not _blocked(P, res, index_min, shape, unknown, complete, cx, cy, cz, radius[g] + margin):
                continue
            for i in range(cover_at[g], cover_at[g + 1]):
                c0, c1, c2 = cover_c[i, 0], cover_c[i, 1], cover_c[i, 2]
                cx = ox + Rg[0, 0] * c0 + Rg[0, 1] * c1 + Rg[0, 2] * c2
                cy = oy + Rg[1, 0] * c0 + Rg[1, 1] * c1 + Rg[1, 2] * c2
                cz = oz + Rg[2, 0] * c0 + Rg[2, 1] * c1 + Rg[2, 2] * c2
                if _blocked(P, res, index_min, shape, unknown, complete, cx, cy, cz, cover_r[i] + margin):
                    out[s, j] = True
                    break
    return out


@numba.njit(cache=True, nogil=True)
def self_pending(R: np.ndarray, t: np.ndarray, pair_a: np.ndarray, pair_b: np.ndarray, pair_shape: np.ndarray,
                 pair_spheres: np.ndarray, pair_kind: np.ndarray, pair_params: np.ndarray, centre: np.ndarray,
                 radius: np.ndarray, cover_c: np.ndarray, cover_r: np.ndarray,
                 cover_at: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """(S, P) bool: self pairs (``pair_a``, ``pair_b``) (P,) of geoms placed at R (S, G, 3, 3), t (S, G, 3) [m]
    that may touch. Per pair: the geom measured exactly ``pair_shape``, of kind ``pair_kind`` (-1: none, coal
    decides) with ``pair_params`` (P, 4), and the geom whose cover spheres are measured, ``pair_spheres``."""
    S, n_pairs = R.shape[0], pair_a.shape[0]
    out = np.zeros((S, n_pairs), dtype=np.bool_)
    ca = np.empty(3)
    cb = np.empty(3)
    for s in range(S):
        for p in range(n_pairs):
            a, b = pair_a[p], pair_b[p]
            d2 = 0.0
            for r in range(3):
                ca[r] = t[s, a, r] + R[s, a, r, 0] * centre[a, 0] + R[s, a, r, 1] * centre[a, 1] \
                    + R[s, a, r, 2] * centre[a, 2]
                cb[r] = t[s, b, r] + R[s, b, r, 0] * centre[b, 0] + R[s, b, r, 1] * centre[b, 1] \
                    + R[s, b, r, 2] * centre[b, 2]
                d2 += (ca[r] - cb[r]) ** 2
            reach = radius[a] + radius[b] + _BOUNDING_SLACK
            if d2 > reach * reach:
                continue
            kind = pair_kind[p]
            if kind < 0:
                out[s, p] = True
                continue
            e, q = pair_shape[p], pair_spheres[p]
            Re, te, Rq, tq = R[s, e], t[s, e], R[s, q], t[s, q]
            for i in range(cover_at[q], cover_at[q + 1]):
                c0, c1, c2 = cover_c[i, 0], cover_c[i, 1], cover_c[i, 2]
                wx = tq[0] + Rq[0, 0] * c0 + Rq[0, 1] * c1 + Rq[0, 2] * c2 - te[0]
                wy = tq[1] + Rq[1, 0] * c0 + Rq[1, 1] * c1 + Rq[1, 2] * c2 - te[1]
                wz = tq[2] + Rq[2, 0] * c0 + Rq[2, 1] * c1 + Rq[2, 2] * c2 - te[2]
                x = Re[0, 0] * wx + Re[1, 0] * wy + Re[2, 0] * wz  # R^T (w - t): in the exact geom's frame
                y = Re[0, 1] * wx + Re[1, 1] * wy + Re[2, 1] * wz
                z = Re[0, 2] * wx + Re[1, 2] * wy + Re[2, 2] * wz
                if shape_distance(kind, pair_params[p], x, y, z) <= cover_r[i] + _APART:
                    out[s, p] = True
                    break
    return out
