"""A scene's octree cells as a prefix-sum grid that tells boxes certainly clear of them: the checker's FREE test.

coal builds a scene's octree (``robot_model.obstacle_from_points``, ``coal.makeOctree``) by marking, for each
point, the leaf cell octomap's ``coordToKey`` gives it: on each axis ``floor(x * (1 / resolution))`` in double
precision. This module computes the same cells from the points in
numpy (no octree traversal: ``toBoxes`` on a 25k-point octree costs more than the planning it would serve),
and, so that no rounding anywhere can leave out a cell coal has, also the neighbouring cell of any point within
``_KEY_SLACK`` of a cell face: the grid's cells are a superset of the octree's. (``tests/test_planning.py``
compares them with the octree's own cells, ``robot_model.voxels.octree_cells``, on captured scenes.)

The cells become a ``robot_model.voxels.VoxelGrid`` (a dense grid with a 3-D prefix sum, over the part of the
scene a robot can reach, coarsened until it fits a cell budget: each coarse cell occupied when any of its cells
is). ``Occupancy.clear`` answers, for closed world boxes, "no occupied cell meets this box" -- then no octree
cell meets it, and coal cannot find a contact with a shape inside the box. A box reaching out of the grid
through a face where the region cut the scene is never clear. Nothing here ever says a shape collides: coal
judges every shape this test does not clear.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from stairgrasp.services.planning.errors import PlanningError
from stairgrasp.services.robot_model.voxels import OctreeCells, VoxelGrid, octree_cells

__all__ = ["CLEAR_MARGIN", "Occupancy", "octree_keys"]

_KEY_SLACK = 1e-5  # [m] a point this close to a cell face also marks the cell beyond it
CLEAR_MARGIN = 1e-4  # [m] boxes are grown by this before the test (coal's contact tolerances are far below)
_COARSEN = (1, 2, 3, 4, 6, 8, 12, 16)


def octree_keys(points_world: np.ndarray, resolution: float) -> np.ndarray:
    """Cell indices (M, 3) int64 [cells of ``resolution``] of every octree leaf the points (N, 3) [m] mark,
    with the neighbouring cells of points within ``_KEY_SLACK`` of a face (a superset; duplicates kept)."""
    columns = _key_columns(np.asarray(points_world, dtype=np.float64), float(resolution))
    return np.vstack([np.stack(c, axis=1) for c in columns])


def _key_columns(p: np.ndarray, resolution: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``octree_keys`` as per-axis index columns: the cells of the points clear of every face, then for the
    points near one the eight combinations of the cells on either side of it."""
    inv = 1.0 / resolution
    x, y, z = (np.ascontiguousarray(p[:, i]) for i in range(3))
    lo = [np.floor((c - _KEY_SLACK) * inv).astype(np.int64) for c in (x, y, z)]
    hi = [np.floor((c + _KEY_SLACK) * inv).astype(np.int64) for c in (x, y, z)]
    near = (lo[0] != hi[0]) | (lo[1] != hi[1]) | (lo[2] != hi[2])
    if not near.any():  # lo is every point's own cell
        return [(lo[0], lo[1], lo[2])]
    far = ~near
    out = [(lo[0][far], lo[1][far], lo[2][far])]
    sides = [(lo[i][near], hi[i][near]) for i in range(3)]
    for bits in np.ndindex(2, 2, 2):
        out.append(tuple(sides[i][bits[i]] for i in range(3)))
    return out


@numba.njit(cache=True, nogil=True)
def _key_bounds(p: np.ndarray, inv: float, slack: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """The smallest and largest cell index (3,) int64 per axis that ``octree_keys`` gives the points (N, 3)."""
    kmin = np.full(3, np.iinfo(np.int64).max)
    kmax = np.full(3, np.iinfo(np.int64).min)
    for n in range(p.shape[0]):
        for a in range(3):
            lo = np.int64(math.floor((p[n, a] - slack) * inv))
            hi = np.int64(math.floor((p[n, a] + slack) * inv))
            kmin[a] = min(kmin[a], lo)
            kmax[a] = max(kmax[a], hi)
    return kmin, kmax


@numba.njit(cache=True, nogil=True)
def _mark(p: np.ndarray, inv: float, slack: float, k: int, first: np.ndarray,
          shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover (compiled)
    """The grid (nx, ny, nz) bool of ``k``-cell blocks from ``first`` (3,) holding any of ``octree_keys``'s cells
    of the points (N, 3), and its prefix sum (nx + 1, ny + 1, nz + 1) int32 (``VoxelGrid.prefix``)."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    occ = np.zeros((nx, ny, nz), dtype=np.bool_)
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for n in range(p.shape[0]):
        for a in range(3):  # the cells on either side of a face the point is within the slack of
            lo[a] = np.int64(math.floor((p[n, a] - slack) * inv)) // k - first[a]
            hi[a] = np.int64(math.floor((p[n, a] + slack) * inv)) // k - first[a]
        for i in range(max(lo[0], 0), min(hi[0], nx - 1) + 1):
            for j in range(max(lo[1], 0), min(hi[1], ny - 1) + 1):
                for m in range(max(lo[2], 0), min(hi[2], nz - 1) + 1):
                    occ[i, j, m] = True
    prefix = np.zeros((nx + 1, ny + 1, nz + 1), dtype=np.int32)
    for i in range(nx):  # three separable running sums, each along contiguous memory: z, then y, then x
        for j in range(ny):
            row = np.int32(0)
            for m in range(nz):
                row += occ[i, j, m]
                prefix[i + 1, j + 1, m + 1] = row
        for j in range(1, ny + 1):
            for m in range(1, nz + 1):
                prefix[i + 1, j, m] += prefix[i + 1, j - 1, m]
    for i in range(1, nx + 1):
        for j in range(1, ny + 1):
            for m in range(1, nz + 1):
                prefix[i, j, m] += prefix[i - 1, j, m]
    return occ, prefix


@dataclass(frozen=True)
class Occupancy:
    """Occupied cells of a scene as a (possibly coarsened) ``VoxelGrid`` over a region, for FREE tests only.

    Attributes:
        grid: the grid; each of its cells holds ``coarsen`` ** 3 octree cells and is occupied when any is.
        coarsen: octree cells per grid cell side.
    """

    grid: VoxelGrid
    coarsen: int

    @classmethod
    def from_cells(cls, cells: OctreeCells, region: tuple[np.ndarray, np.ndarray] | None = None,
                   max_cells: int = 200_000) -> "Occupancy":
        """The finest grid of the cells (over ``region``, (3,) lo and hi world corners [m], if given) with at
        most ``max_cells`` cells."""
        if max_cells < 1:
            raise PlanningError(f"max_cells must be >= 1, got {max_cells}")
        if cells.lo.shape[0] == 0:
            return cls(VoxelGrid.from_cells(cells), 1)
        lo, hi = cells.lo.min(axis=0), cells.hi.max(axis=0)  # (3,) cell indices spanned by the cells
        k = 1
        while True:  # the smallest factor whose grid fits (the extent ``VoxelGrid.from_cells`` will give it)
            first, last = lo // k, -((-hi) // k)
            if region is not None:
                res = cells.resolution * k
                first = np.maximum(first, np.floor(np.asarray(region[0], np.float64) / res).astype(np.int64))
                last = np.minimum(last, np.floor(np.asarray(region[1], np.float64) / res).astype(np.int64) + 1)
                last = np.maximum(last, first + 1)
            if int(np.prod(last - first)) <= max_cells:
                grid = VoxelGrid.from_cells(cells, region, max_cells, coarsen=k)
                if grid is not None:
                    return cls(grid, k)
            k = next((f for f in _COARSEN if f > k), 2 * k)

    @classmethod
    def from_points(cls, points_world: np.ndarray, resolution: float,
                    region: tuple[np.ndarray, np.ndarray] | None = None, max_cells: int = 200_000) -> "Occupancy":
        """The grid of the octree that ``obstacle_from_points(points_world, resolution)`` builds (a superset of
        its cells, see the module docstring), over ``region`` if given, at the finest coarsening with at most
        ``max_cells`` cells. Built straight from the cell indices (the grid's cells are single octree cells or
        blocks of them, never pruned nodes), with ``VoxelGrid.from_cells``'s extent and cut faces."""
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        if max_cells < 1:
            raise PlanningError(f"max_cells must be >= 1, got {max_cells}")
        if p.shape[0] == 0:
            return cls.from_cells(OctreeCells(float(resolution), np.zeros((0, 3), np.int64),
                                              np.zeros((0, 3), np.int64), np.zeros(0, np.int64)))
        inv = 1.0 / float(resolution)
        kmin, kmax = _key_bounds(p, inv, _KEY_SLACK)
        k = 1
        while True:
            res = float(resolution) * k
            index_min, index_max = kmin // k, kmax // k + 1
            first, last = index_min, index_max
            unknown = np.zeros((2, 3), dtype=bool)
            if region is not None:  # as VoxelGrid.from_cells clips to a region
                r_lo = np.floor(np.asarray(region[0], dtype=np.float64) / res).astype(np.int64)
                r_hi = np.floor(np.asarray(region[1], dtype=np.float64) / res).astype(np.int64) + 1
                first, clipped = np.maximum(index_min, r_lo), np.minimum(index_max, r_hi)
                unknown = np.stack((first > index_min, clipped < index_max))
                last = np.maximum(clipped, first + 1)
                unknown[1] |= last > clipped  # an empty region: everything beyond is unknown
                unknown[0] |= last > clipped
            shape = last - first
            if int(np.prod(shape)) <= max_cells:
                break
            k = next((f for f in _COARSEN if f > k), 2 * k)
        occ, prefix = _mark(p, inv, _KEY_SLACK, k, first, shape)
        grid = VoxelGrid(res, first, occ, prefix, complete=not bool(unknown.any()), unknown=unknown, exact=False)
        return cls(grid, k)

    @classmethod
    def from_obstacle(cls, obstacle: object, region: tuple[np.ndarray, np.ndarray] | None = None,
                      max_cells: int = 200_000) -> "Occupancy | None":
        """The grid of an octree obstacle's own cells (``octree_cells``); None for any other obstacle."""
        cells = octree_cells(obstacle)
        return None if cells is None else cls.from_cells(cells, region, max_cells)

    @property
    def resolution(self) -> float:
        """Grid cell size [m]."""
        return self.grid.resolution

    @functools.cached_property
    def kernel_args(self) -> tuple:
        """The grid as ``clearance.scene_pending`` takes it: prefix sum, cell size, first cell, shape, cut faces,
        complete."""
        g = self.grid
        return (g.prefix, float(g.resolution), np.asarray(g.index_min, dtype=np.int64),
                np.array(g.occupied.shape, dtype=np.int64), np.asarray(g.unknown_faces(), dtype=bool), bool(g.complete))

    def clear(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(...) bool: the closed world boxes [lo, hi] (..., 3) [m] meet no occupied cell."""
        lo = np.asarray(lo, dtype=np.float64)
        shape = lo.shape[:-1]
        n = self.grid.count(lo.reshape(-1, 3) - CLEAR_MARGIN, np.asarray(hi, np.float64).reshape(-1, 3) + CLEAR_MARGIN)
        return (n == 0).reshape(shape)

    def clear_spheres(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(...) bool: the balls (centres (..., 3) [m], radii broadcastable to (...) [m]) meet no occupied
        cell (their bounding boxes do not)."""
        r = np.asarray(radii, dtype=np.float64)[..., None]
        return self.clear(centres - r, centres + r)
