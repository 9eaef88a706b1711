"""Conservative sphere sets of primitive shapes checked against a Euclidean distance field of the scene.

The scene is the octree's occupancy (``VoxelGrid``): a union of axis-aligned cubes of side ``resolution``.
``DistanceField`` holds, per cell of that grid (padded by a few cells on every side), an exact distance
transform (``scipy.ndimage.distance_transform_edt``) from which it bounds the distance ``d(p)`` from a world
point ``p`` to the nearest occupied cube:

- a lower bound ``lower(p) <= d(p)``: ``res * D0(c) - |p - centre(c)| - res * sqrt(3) / 2`` (D0: the distance
  in cells from the centre of ``p``'s cell ``c`` to the nearest occupied cell centre; no point of a cube is
  farther than half its diagonal from its centre; for a point outside the padded grid, ``centre(c)`` is the
  nearest cell's centre, and with every occupied cell in the grid also the distance to their bounding box; on
  a grid over a region, never more than the distance to the faces the region cut, beyond which any cell may be
  occupied);
- an upper bound ``upper(p) >= d(p)``: the exact distance from ``p`` to one occupied cube, the one whose
  centre is nearest ``p``'s cell centre (``return_indices`` of the transform).

``SphereTable`` covers each primitive shape (box, capsule, cylinder, sphere) with outer spheres (their union
contains the shape), fills it with inner spheres (each inside the shape) and classifies many placed shapes at
once (``voxels.ShapeTable.classify`` asks it for what the voxel tests leave open, on a grid that has a field):

- FREE when every outer sphere's centre is farther than its radius (+ ``_FREE_MARGIN``) from every occupied
  cube (``lower``): the shape meets no cube, so coal finds no contact;
- HIT when an inner sphere's centre is within its radius (- ``_HIT_DEPTH``) of an occupied cube (``upper``):
  shape and cube overlap by a volume, so coal finds the contact;
- neither otherwise: the caller asks coal.

So, like ``voxels.ShapeTable``, a verdict of this module never differs from coal's (tests check both on random
poses); it decides the placements well clear of the scene or deep in it that the voxel tests cannot (a rotated
box's world AABB is much larger than the box).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import coal
import numpy as np
from scipy import ndimage

from stairgrasp.services.robot_model.errors import RobotModelError

__all__ = ["DistanceField", "SphereTable", "sphere_cover"]

_FREE_MARGIN = 1e-4  # [m] an outer sphere this close to a cube is not called free (coal's tolerances are far below)
_HIT_DEPTH = 5e-4  # [m] an inner sphere must reach this far into a cube to call a hit
_PAD = 4  # cells added on every side of the grid


@dataclass(frozen=True)
class DistanceField:
    """Bounds on the distance from world points to a ``VoxelGrid``'s occupied cubes (see the module docstring).

    Attributes:
        resolution: cell size [m].
        index_min: (3,) int world cell index of the field's first cell.
        centre: (nx, ny, nz) float64 [m] ``res * D0``: cell centre to the nearest occupied cell centre.
        nearest: (nx, ny, nz, 3) int32 world cell index of the occupied cell of the grid nearest the centre.
        upper_cell: (nx, ny, nz) float64 [m] cell centre to that cell's centre: no point of the cell is
            farther from that cube (per axis the gap is at most the centres' offset).
        occ_lo, occ_hi: (3,) world corners [m] of the box holding every occupied cube of the grid.
        cut_lo, cut_hi: (3,) world coordinates [m] of the faces a region cut (below ``cut_lo``, above ``cut_hi``
            any cell may be occupied; -inf / +inf where the grid holds everything on that side).
        complete: the grid holds every occupied cell of the scene (else its outside is unknown).
        empty: no occupied cell at all (every point is infinitely far).
    """

    resolution: float
    index_min: np.ndarray
    centre: np.ndarray
    nearest: np.ndarray
    upper_cell: np.ndarray
    occ_lo: np.ndarray
    occ_hi: np.ndarray
    complete: bool
    empty: bool
    cut_lo: np.ndarray
    cut_hi: np.ndarray

    @classmethod
    def from_occupancy(cls, occupied: np.ndarray, index_min: np.ndarray, resolution: float, complete: bool = True,
                       pad: int = _PAD, unknown: np.ndarray | None = None) -> "DistanceField":
        """The field of an occupancy grid (``VoxelGrid.occupied`` (nx, ny, nz) bool, its first cell's world
        index (3,), cell size [m]), padded by ``pad`` cells on every side; a grid that is not ``complete`` (over
        a region only) may have occupied cells beyond the faces ``unknown`` ((2, 3) bool, lower / upper face
        per axis; default: every face), which bound the lower bounds."""
        if pad < 1:
            raise RobotModelError(f"pad must be >= 1 cell, got {pad}")
        if not resolution > 0:
            raise RobotModelError(f"resolution must be > 0 m, got {resolution}")
        occupied = np.asarray(occupied, dtype=bool)
        res = float(resolution)
        occ = np.pad(occupied, pad, constant_values=False)
        first = np.asarray(index_min, dtype=np.int64)
        index_min = first - pad
        faces = np.zeros((2, 3), dtype=bool)
        if not complete:
            faces = np.ones((2, 3), dtype=bool) if unknown is None else np.asarray(unknown, dtype=bool)
        cut_lo = np.where(faces[0], first * res, -np.inf)
        cut_hi = np.where(faces[1], (first + np.asarray(occupied.shape)) * res, np.inf)
        if not occ.any():
            shape = occ.shape
            return cls(res, index_min, np.full(shape, np.inf), np.zeros(shape + (3,), np.int32),
                       np.full(shape, np.inf), np.zeros(3), np.zeros(3), complete, True, cut_lo, cut_hi)
        centre, idx = ndimage.distance_transform_edt(~occ, return_indices=True)
        nearest = (np.moveaxis(idx, 0, -1) + index_min).astype(np.int32)
        cells = np.argwhere(occupied) + first
        occ_lo, occ_hi = cells.min(axis=0) * res, (cells.max(axis=0) + 1) * res
        return cls(res, index_min, centre * res, nearest, centre * res, occ_lo, occ_hi, complete, False,
                   cut_lo, cut_hi)

    def _cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat index (...) into the field's cells (of the nearest cell for a point outside it) and whether the
        point is inside the field (...)."""
        idx = np.floor(points * (1.0 / self.resolution)).astype(np.int64) - self.index_min
        nx, ny, nz = self.centre.shape
        i, j, k = idx[..., 0], idx[..., 1], idx[..., 2]
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (k >= 0) & (k < nz)
        def clip(a: np.ndarray, n: int) -> np.ndarray:
            return np.minimum(np.maximum(a, 0), n - 1)

        flat = (clip(i, nx) * ny + clip(j, ny)) * nz + clip(k, nz)
        return flat, inside

    def lower(self, points: np.ndarray) -> np.ndarray:
        """Lower bounds (...) [m] on the distance from world points (..., 3) to the nearest occupied cube."""
        points = np.asarray(points, dtype=np.float64)
        cut = np.min(np.minimum(points - self.cut_lo, self.cut_hi - points), axis=-1)  # to the faces a region cut
        if self.empty:
            return np.maximum(cut, 0.0)
        flat, inside = self._cells(points)
        res = self.resolution
        # the centre of the cell holding each point (inside the field)
        centres = (np.stack(np.unravel_index(flat, self.centre.shape), axis=-1) + self.index_min + 0.5) * res
        # a point outside the field: its nearest cell's bound less the way there (and, with every occupied cell
        # in the grid, at least its distance to their bounding box)
        lb = self.centre.reshape(-1)[flat] - _norm(points - centres) - res * (np.sqrt(3.0) / 2)
        if self.complete:
            outside = _norm(np.maximum(0.0, np.maximum(self.occ_lo - points, points - self.occ_hi)))
            lb = np.where(inside, lb, np.maximum(lb, outside))
        return np.maximum(np.minimum(lb, cut), 0.0)

    def upper(self, points: np.ndarray, exact: bool = True) -> np.ndarray:
        """Upper bounds (...) [m] on the distance from world points (..., 3) to the nearest occupied cube: the
        exact distance to one occupied cube, the one whose centre is nearest the point's cell centre; with
        ``exact=False`` the cell's bound ``res * D0`` (one look-up: no point of the cell is farther from that
        cube; infinite outside the field)."""
        points = np.asarray(points, dtype=np.float64)
        if self.empty:
            return np.full(points.shape[:-1], np.inf)
        flat, inside = self._cells(points)
        if not exact:
            return np.where(inside, self.upper_cell.reshape(-1)[flat], np.inf)
        q = self.nearest.reshape(-1, 3)[flat]  # (..., 3) world cell index
        res = self.resolution
        return _norm(np.maximum(0.0, np.abs(points - (q + 0.5) * res) - res / 2))


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norms (...) of vectors (..., 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.sqrt(x * x + y * y + z * z)


def sphere_cover(geometry: coal.CollisionGeometry, spacing: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Outer spheres (centres (S, 3), radii (S,)) whose union contains the shape, and inner spheres
    (centres (T, 3), radii (T,)) each inside it, in the shape's frame; centres at most about ``spacing`` [m]
    apart. Shapes other than boxes, capsules, cylinders and spheres get one outer sphere around their local
    AABB and no inner sphere."""
    if not spacing > 0:
        raise RobotModelError(f"spacing must be > 0 m, got {spacing}")
    if isinstance(geometry, coal.Sphere):
        c, r = np.zeros((1, 3)), np.array([float(geometry.radius)])
        return c, r, c.copy(), r.copy()
    if isinstance(geometry, (coal.Capsule, coal.Cylinder)):
        r, hl = float(geometry.radius), float(geometry.halfLength)
        n = max(2, int(np.ceil(2 * hl / spacing)) + 1)
        z = np.linspace(-hl, hl, n)
        step = 2 * hl / (n - 1)
        outer = np.c_[np.zeros((n, 2)), z]
        # a capsule's point is within r of its axis point, which is within step/2 of a sample; a cylinder's
        # likewise (its axis samples reach the end faces)
        r_out = np.full(n, np.hypot(r, step / 2))
        if isinstance(geometry, coal.Capsule):
            return outer, r_out, outer.copy(), np.full(n, r)
        r_in = min(r, hl)
        m = max(1, int(np.ceil(2 * (hl - r_in) / max(spacing, 1e-9))) + 1)
        z_in = np.linspace(-(hl - r_in), hl - r_in, m)
        return outer, r_out, np.c_[np.zeros((m, 2)), z_in], np.full(m, r_in)
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide, dtype=np.float64)
        n = np.maximum(1, np.ceil(h / (1.5 * spacing)).astype(int))  # sub-boxes per axis, half sides <= 1.5 spacing
        sub = h / n  # sub-box half sides
        axes = [(-h[a] + sub[a] * (2 * np.arange(n[a]) + 1)) for a in range(3)]
        outer = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        r_out = np.full(len(outer), float(np.linalg.norm(sub)))
        r_in = float(h.min())
        inner_half = h - r_in
        m = np.maximum(1, np.ceil(2 * inner_half / max(r_in, 1e-9)).astype(int) + 1)
        axes_in = [np.linspace(-inner_half[a], inner_half[a], m[a]) if m[a] > 1 else np.zeros(1) for a in range(3)]
        inner = np.stack(np.meshgrid(*axes_in, indexing="ij"), -1).reshape(-1, 3)
        return outer, r_out, inner, np.full(len(inner), r_in)
    geometry.computeLocalAABB()
    lo, hi = np.asarray(geometry.aabb_local.min_), np.asarray(geometry.aabb_local.max_)
    return ((lo + hi)[None] / 2, np.array([float(np.linalg.norm(hi - lo) / 2)]), np.zeros((0, 3)), np.zeros(0))


class SphereTable:
    """Sphere sets (``sphere_cover``) of primitive shapes, for ``DistanceField`` classification."""

    def __init__(self, geometries: Sequence[coal.CollisionGeometry], spacing: float) -> None:
        self.outer: list[tuple[np.ndarray, np.ndarray]] = []
        self.inner: list[tuple[np.ndarray, np.ndarray]] = []
        for geometry in geometries:
            c_out, r_out, c_in, r_in = sphere_cover(geometry, spacing)
            self.outer.append((c_out, r_out))
            self.inner.append((c_in, r_in))

    def hits(self, field: DistanceField, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray,
             exact: bool = True) -> np.ndarray:
        """(M,) True where shape (M,) placed at R (M, 3, 3), t (M, 3) certainly meets an occupied cube (an inner
        sphere reaches into one); ``exact`` as in ``DistanceField.upper``."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        hit = np.zeros(shape_ids.shape[0], dtype=bool)
        for g in np.unique(shape_ids).tolist():
            c_in, r_in = self.inner[g]
            if c_in.shape[0] == 0:
                continue
            m = np.flatnonzero(shape_ids == g)
            p = c_in @ np.swapaxes(R[m], 1, 2) + t[m, None, :]  # (m, T, 3)
            hit[m[np.any(field.upper(p, exact) < r_in - _HIT_DEPTH, axis=1)]] = True
        return hit

    def frees(self, field: DistanceField, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(M,) True where shape (M,) placed at R (M, 3, 3), t (M, 3) certainly meets no occupied cube (every
        outer sphere is clear)."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        free = np.zeros(shape_ids.shape[0], dtype=bool)
        for g in np.unique(shape_ids).tolist():
            c_out, r_out = self.outer[g]
            m = np.flatnonzero(shape_ids == g)
            p = c_out @ np.swapaxes(R[m], 1, 2) + t[m, None, :]  # (m, S, 3)
            free[m[np.all(field.lower(p) > r_out + _FREE_MARGIN, axis=1)]] = True
        return free
