"""Exact pre-classification of primitive shapes against an octree obstacle, vectorised in numpy.

A coal octree built from a cloud (``obstacle_from_points``) is a union of occupied axis-aligned cells on a
grid of its resolution (pruned nodes are unions of such cells). ``VoxelGrid`` holds those cells as a dense
boolean array over their bounding box (or over a region of it, for a scene too large for a dense grid) with a
3-D prefix sum, and ``ShapeTable`` classifies many placed primitives at once into

- FREE: no occupied cell meets the shape's world AABB (grown by 1e-5 m) -- so coal cannot find a contact;
- HIT: a point at least ``depth`` (1 mm) inside the shape lies in an occupied cell -- shape and cell overlap
  by a volume, so coal finds the contact;
- UNKNOWN: neither; the caller asks coal (``coal.collide``) for the exact answer.

So a verdict of this module never differs from coal's; it only spares the coal calls whose answer is
obvious (most of them in grasp search: fingers deep in the object, or well clear of everything). A grid with
its distance field (``VoxelGrid.with_distance``) also asks the field about what these tests leave open
(``distance_field``: sphere sets against an exact Euclidean distance transform, as exact where they answer;
``ShapeTable.verdicts`` runs those tests in one compiled pass, ``grid_verdicts``), and ``ShapeTable.cubes``
decides cube by cube what is left near contact (``cube_tests``).
A grid over a region knows which of its faces the region cut (only beyond those may the octree hold cells it
does not show); a coarsened grid (``coarsen``: each cell several octree cells a side, occupied when any of
them is) tells FREE shapes only.
"""

from __future__ import annotations

import functools
import weakref
from dataclasses import dataclass, replace
from typing import Sequence

import coal
import numpy as np

from stairgrasp.services.robot_model.cube_tests import BOX, CAPSULE, OTHER, cube_verdicts
from stairgrasp.services.robot_model.distance_field import _FREE_MARGIN, _HIT_DEPTH, DistanceField, SphereTable
from stairgrasp.services.robot_model.errors import RobotModelError
from stairgrasp.services.robot_model.grid_verdicts import shape_verdicts
from stairgrasp.services.robot_model.threads import split_rows

__all__ = ["FREE", "HIT", "UNKNOWN", "OctreeCells", "ShapeTable", "VoxelGrid", "octree_cells", "cells_from_points",
           "register_source"]

FREE, HIT, UNKNOWN = 0, 1, 2
_AABB_GROWTH = 1e-5  # [m] cells this close to a shape's AABB count as touching it
_MAX_CELLS = 500_000  # a larger grid is not built (~10 ms to build at this size; callers fall back to a region)


@dataclass(frozen=True)
class VoxelGrid:
    """Occupied cells of an octree as a dense grid, over all of them or over a region.

    Attributes:
        resolution: cell size [m]; cell (i, j, k) covers ``[i, i+1) * resolution`` etc. in world coordinates.
        index_min: (3,) int world cell index of the grid's first cell.
        occupied: (nx, ny, nz) bool.
        prefix: (nx+1, ny+1, nz+1) int32 3-D prefix sum of ``occupied``.
        complete: every occupied cell of the octree is in the grid; otherwise (a region) boxes reaching out of
            the grid through a face the region cut (``unknown``) count as meeting occupied cells (so they are
            never called FREE).
        unknown: (2, 3) bool, per axis whether the region cut the octree's cells below the grid's first cell
            (row 0) or beyond its last (row 1): only there does the grid's outside hold cells it does not show
            (None: ``complete`` says it for every face).
        exact: the cells are the octree's; otherwise (``coarsen``) each holds several and is occupied when any
            of them is, so the grid only tells FREE shapes.
        distance: the grid's ``DistanceField`` (``with_distance``), or None: ``ShapeTable.classify`` then uses the
            voxel tests only.
    """

    resolution: float
    index_min: np.ndarray
    occupied: np.ndarray
    prefix: np.ndarray
    complete: bool = True
    distance: DistanceField | None = None
    unknown: np.ndarray | None = None
    exact: bool = True

    def unknown_faces(self) -> np.ndarray:
        """(2, 3) bool: the faces beyond which the grid's outside may hold occupied cells (see ``unknown``)."""
        if self.unknown is not None:
            return self.unknown
        return np.full((2, 3), not self.complete)

    def with_distance(self) -> "VoxelGrid":
        """This grid with its distance field (one or two exact distance transforms of the grid, padded)."""
        if self.distance is not None:
            return self
        if not self.exact:
            raise RobotModelError("a coarsened grid has no distance field: its cells are not the octree's")
        return replace(self, distance=DistanceField.from_occupancy(self.occupied, self.index_min, self.resolution,
                                                                   self.complete, unknown=self.unknown_faces()))

    @classmethod
    def from_obstacle(cls, obstacle: object, region: tuple[np.ndarray, np.ndarray] | None = None,
                      max_cells: int = _MAX_CELLS, coarsen: int = 1) -> "VoxelGrid | None":
        """The grid of an octree obstacle (a ``coal.CollisionObject`` or a bare ``coal.OcTree``) placed at the
        world origin, over its occupied cells or only those in ``region`` ((3,) lo, (3,) hi world corners
        [m]); None for any other obstacle or when the grid would exceed ``max_cells``. With ``coarsen`` > 1 the
        grid's cells are that many octree cells a side, occupied when any of theirs is (``exact`` False: it
        only tells shapes that are FREE)."""
        cells = octree_cells(obstacle)
        return None if cells is None else cls.from_cells(cells, region, max_cells, coarsen)

    @classmethod
    def from_cells(cls, cells: "OctreeCells", region: tuple[np.ndarray, np.ndarray] | None = None,
                   max_cells: int = _MAX_CELLS, coarsen: int = 1) -> "VoxelGrid | None":
        """``from_obstacle`` on the octree's cells (``octree_cells``), read once for several grids."""
        if coarsen < 1:
            raise RobotModelError(f"coarsen must be >= 1 cell, got {coarsen}")
        res = cells.resolution * coarsen
        if cells.lo.shape[0] == 0:
            return cls(res, np.zeros(3, np.int64), np.zeros((1, 1, 1), bool), np.zeros((2, 2, 2), np.int32),
                       exact=coarsen == 1)
        # the bounds of the (coarse) cells: floor and ceiling division keep the order, so the nodes' bounds
        # divided are the divided nodes' bounds
        index_min, index_max = cells.bounds[0] // coarsen, -((-cells.bounds[1]) // coarsen)
        complete = True
        unknown = np.zeros((2, 3), dtype=bool)
        if region is not None:
            r_lo = np.floor(np.asarray(region[0], dtype=np.float64) / res).astype(np.int64)
            r_hi = np.floor(np.asarray(region[1], dtype=np.float64) / res).astype(np.int64) + 1
            clipped_min, clipped_max = np.maximum(index_min, r_lo), np.minimum(index_max, r_hi)
            unknown = np.stack((clipped_min > index_min, clipped_max < index_max))
            complete = not bool(unknown.any())
            index_min, index_max = clipped_min, np.maximum(clipped_max, clipped_min + 1)
            unknown[1] |= index_max > clipped_max  # an empty region: everything beyond is unknown
            unknown[0] |= index_max > clipped_max
        shape = index_max - index_min
        if int(np.prod(shape)) > max_cells:
            return None
        lo, hi, n_side = cells.lo, cells.hi, cells.n_side
        if coarsen > 1:  # the coarse cells covering each node
            lo, hi = lo // coarsen, -((-hi) // coarsen)
            n_side = np.where(np.all(hi - lo == 1, axis=1), 1, 2)
        occ = np.zeros(tuple(shape), dtype=bool)
        rel_lo, rel_hi = np.clip(lo - index_min, 0, shape), np.clip(hi - index_min, 0, shape)
        inside = np.all(rel_hi > rel_lo, axis=1)  # nodes (partly) in the grid
        single = inside & (n_side == 1)
        occ[rel_lo[single, 0], rel_lo[single, 1], rel_lo[single, 2]] = True
        for (i0, j0, k0), (i1, j1, k1) in zip(rel_lo[inside & ~single], rel_hi[inside & ~single]):
            occ[i0:i1, j0:j1, k0:k1] = True  # a pruned node (several cells a side)
        prefix = np.zeros(tuple(shape + 1), dtype=np.int32)
        prefix[1:, 1:, 1:] = occ.cumsum(0, dtype=np.int32).cumsum(1, dtype=np.int32).cumsum(2, dtype=np.int32)
        return cls(res, index_min, occ, prefix, complete, unknown=unknown, exact=coarsen == 1)

    def count(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Occupied cells (M,) meeting the world boxes [lo, hi] (M, 3) [m] (closed boxes); on a region grid, a
        box reaching out of the grid through a face the region cut counts at least 1."""
        shape = np.asarray(self.occupied.shape)
        j0 = np.floor(lo / self.resolution).astype(np.int64) - self.index_min
        j1 = np.floor(hi / self.resolution).astype(np.int64) - self.index_min + 1
        i0, i1 = np.minimum(np.maximum(j0, 0), shape), np.minimum(np.maximum(j1, 0), shape)
        P = self.prefix
        x0, y0, z0 = i0.T
        x1, y1, z1 = i1.T
        n = (P[x1, y1, z1] - P[x0, y1, z1] - P[x1, y0, z1] - P[x1, y1, z0]
             + P[x0, y0, z1] + P[x0, y1, z0] + P[x1, y0, z0] - P[x0, y0, z0])
        if not self.complete:
            unknown = self.unknown_faces()
            out = np.any(((j0 < 0) & unknown[0]) | ((j1 > shape) & unknown[1]), axis=1)
            n = np.where(out, np.maximum(n, 1), n)
        return n

    def occupied_at(self, points: np.ndarray) -> np.ndarray:
        """Whether each world point (..., 3) [m] lies in an occupied cell."""
        idx = np.floor(points * (1.0 / self.resolution)).astype(np.int64) - self.index_min
        nx, ny, nz = self.occupied.shape
        inside = ((idx[..., 0] >= 0) & (idx[..., 0] < nx) & (idx[..., 1] >= 0) & (idx[..., 1] < ny)
                  & (idx[..., 2] >= 0) & (idx[..., 2] < nz))
        flat = (idx[..., 0] * ny + idx[..., 1]) * nz + idx[..., 2]
        return self.occupied.reshape(-1)[np.where(inside, flat, 0)] & inside


class ShapeTable:
    """Bounds and interior sample points of primitive shapes, for ``VoxelGrid`` classification.

    Each shape's world AABB is ``centre +- (|R| @ core + round)`` (the shape lies in the Minkowski sum of a
    box of half sides ``core`` and a ball of radius ``round``); its samples lie ``depth`` or more inside it,
    spaced ``spacing`` or less apart (boxes, capsules, cylinders, spheres; other shapes get none).
    """

    def __init__(self, geometries: Sequence[coal.CollisionGeometry], spacing: float, depth: float = 1e-3,
                 max_samples: int = 27) -> None:
        if not spacing > 0 or not depth > 0:
            raise RobotModelError(f"spacing and depth must be > 0 m, got {spacing}, {depth}")
        self.spheres = SphereTable(geometries, spacing)  # for a grid with a distance field
        n = len(geometries)
        self.centre = np.zeros((n, 3))  # local AABB centre
        self.core = np.zeros((n, 3))
        self.round = np.zeros(n)
        self.samples: list[np.ndarray] = []  # per shape (S, 3), local frame
        self.kind = np.full(n, OTHER, dtype=np.int64)  # for the exact cube tests (``cube_tests``)
        self._packed: tuple | None = None  # the sphere sets and samples as flat arrays (``verdicts``)
        for g, geom in enumerate(geometries):
            samples = np.zeros((0, 3))
            if isinstance(geom, coal.Box):
                h = np.asarray(geom.halfSide, dtype=np.float64)
                self.core[g] = h
                self.kind[g] = BOX
                samples = _grid_points(h - depth, spacing, max_samples)
            elif isinstance(geom, coal.Capsule):
                self.core[g] = (0.0, 0.0, geom.halfLength)
                self.round[g] = geom.radius
                self.kind[g] = CAPSULE
                if geom.radius > depth:  # the axis, and four lines around it at 0.6 r (>= depth inside)
                    axis = _grid_points(np.array([0.0, 0.0, geom.halfLength]), spacing, max(1, max_samples // 5))
                    rho = max(0.0, min(0.6 * geom.radius, geom.radius - depth))
                    ring = np.array([[0.0, 0.0, 0.0], [rho, 0, 0], [-rho, 0, 0], [0, rho, 0], [0, -rho, 0]])
                    samples = (axis[:, None, :] + ring[None]).reshape(-1, 3)
            elif isinstance(geom, coal.Sphere):
                self.round[g] = geom.radius
                self.kind[g] = CAPSULE  # of half length 0
                if geom.radius > depth:
                    samples = np.zeros((1, 3))
            elif isinstance(geom, coal.Cylinder):
                self.core[g] = (geom.radius, geom.radius, geom.halfLength)
                if geom.radius > depth and geom.halfLength > depth:
                    samples = _grid_points(np.array([0.0, 0.0, geom.halfLength - depth]), spacing, max_samples)
            else:
                geom.computeLocalAABB()
                lo, hi = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
                self.centre[g], self.core[g] = (lo + hi) / 2, (hi - lo) / 2
            self.samples.append(samples)

    def aabb(self, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World AABBs (lo, hi) (M, 3) of shapes (M,) placed at rotations R (M, 3, 3), translations t (M, 3)."""
        c = t + np.einsum("mij,mj->mi", R, self.centre[shape_ids])
        half = (np.einsum("mij,mj->mi", np.abs(R), self.core[shape_ids])
                + (self.round[shape_ids] + _AABB_GROWTH)[:, None])
        return c - half, c + half

    def classify(self, grid: VoxelGrid, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """FREE / HIT / UNKNOWN (M,) int8 for shapes (M,) at world placements R (M, 3, 3), t (M, 3): the cheap
        tests (FREE: the AABB meets no occupied cell; HIT: an interior sample in an occupied cell, or with the
        grid's distance field an inner sphere reaching into an occupied cube). ``refine`` decides more of the
        UNKNOWN ones at a higher cost."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        lo, hi = self.aabb(shape_ids, R, t)
        verdict = np.where(grid.count(lo, hi) > 0, UNKNOWN, FREE).astype(np.int8)
        m = np.flatnonzero(verdict == UNKNOWN)
        if m.size and grid.exact:
            if grid.distance is not None:
                verdict[m[self.spheres.hits(grid.distance, shape_ids[m], R[m], t[m], exact=False)]] = HIT
            else:
                verdict[m[self._sample_hits(grid, shape_ids[m], R[m], t[m])]] = HIT
        return verdict

    def refine(self, grid: VoxelGrid, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """FREE / HIT / UNKNOWN (M,) int8 for shapes that ``classify`` left UNKNOWN: with the grid's distance
        field, FREE when every outer sphere is clear of the occupied cubes; HIT when an inner sphere reaches into
        one (the exact bound) or an interior sample lies in an occupied cell."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        verdict = np.full(shape_ids.shape[0], UNKNOWN, dtype=np.int8)
        if grid.distance is None or not grid.exact:
            return verdict
        hit = self.spheres.hits(grid.distance, shape_ids, R, t)  # the few inner spheres first
        verdict[hit] = HIT
        m = np.flatnonzero(~hit)
        if m.size:
            free = self.spheres.frees(grid.distance, shape_ids[m], R[m], t[m])
            verdict[m[free]] = FREE
            m = m[~free]
        if m.size:
            verdict[m[self._sample_hits(grid, shape_ids[m], R[m], t[m])]] = HIT
        return verdict

    def verdicts(self, grid: VoxelGrid, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``classify`` then ``refine`` on what it left UNKNOWN, in one compiled pass per shape
        (``grid_verdicts``) on an exact grid with a (non-empty) distance field; numpy otherwise."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        return self.verdicts_in(grid, shape_ids, np.arange(shape_ids.size), R, t, np.eye(3), np.zeros(3))

    def verdicts_in(self, grid: VoxelGrid, shape_ids: np.ndarray, rows: np.ndarray, R_base: np.ndarray,
                    t_base: np.ndarray, R_local: np.ndarray, t_local: np.ndarray) -> np.ndarray:
        """``verdicts`` of shapes (M,) placed at ``R_base[rows] @ R_local``, ``R_base[rows] @ t_local +
        t_base[rows]``: frames (B, 3, 3), (B, 3) of which ``rows`` (M,) picks one per shape, and one placement
        (3, 3), (3,) in them (the search's palm poses and a hand geom's placement in the palm frame)."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        rows = np.asarray(rows, dtype=np.int64)
        field = grid.distance
        if field is None or field.empty or not grid.exact:
            Rb = np.asarray(R_base)[rows]
            R = (Rb.reshape(-1, 3) @ R_local).reshape(-1, 3, 3)
            t = np.einsum("nij,j->ni", Rb, t_local) + np.asarray(t_base)[rows]
            verdict = self.classify(grid, shape_ids, R, t)
            m = np.flatnonzero(verdict == UNKNOWN)
            if m.size:
                verdict[m] = self.refine(grid, shape_ids[m], R[m], t[m])
            return verdict
        if self._packed is None:
            def pack(sets: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
                at = np.cumsum([0] + [len(c) for c, _ in sets]).astype(np.int64)
                return (np.ascontiguousarray(np.vstack([c.reshape(-1, 3) for c, _ in sets]), dtype=np.float64),
                        np.ascontiguousarray(np.concatenate([r for _, r in sets]), dtype=np.float64), at)
            samples_at = np.cumsum([0] + [len(S) for S in self.samples]).astype(np.int64)
            self._packed = (*pack(self.spheres.outer), *pack(self.spheres.inner),
                            np.ascontiguousarray(np.vstack([S.reshape(-1, 3) for S in self.samples])), samples_at)
        R_base = np.ascontiguousarray(R_base, dtype=np.float64)
        t_base = np.ascontiguousarray(t_base, dtype=np.float64)
        R_local = np.ascontiguousarray(R_local, dtype=np.float64)
        t_local = np.ascontiguousarray(t_local, dtype=np.float64)
        rest = (self.centre, self.core, self.round, *self._packed, grid.occupied, grid.prefix,
                np.asarray(grid.index_min, np.int64), float(grid.resolution), grid.unknown_faces(), bool(grid.complete),
                field.centre, field.nearest, np.asarray(field.index_min, np.int64),
                np.asarray(field.occ_lo, np.float64), np.asarray(field.occ_hi, np.float64),
                np.asarray(field.cut_lo, np.float64), np.asarray(field.cut_hi, np.float64),
                bool(field.complete), _FREE_MARGIN, _HIT_DEPTH)
        return split_rows(shape_ids.size, lambda lo, hi: shape_verdicts(shape_ids[lo:hi], rows[lo:hi], R_base, t_base,
                                                                        R_local, t_local, *rest))

    def cubes(self, grid: VoxelGrid, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """FREE / HIT / UNKNOWN (M,) int8 for shapes (M,) at world placements R (M, 3, 3), t (M, 3), decided cube
        by cube against the grid's occupied cells (``cube_tests``: boxes, capsules and spheres; the rest stay
        UNKNOWN; a coarsened grid decides nothing). Costlier than ``refine``: for what it leaves to coal."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        if not grid.exact or shape_ids.size == 0:
            return np.full(shape_ids.shape[0], UNKNOWN, dtype=np.int8)
        kind, core, rounding = self.kind[shape_ids], np.ascontiguousarray(self.core[shape_ids]), \
            np.ascontiguousarray(self.round[shape_ids])
        R, t = np.ascontiguousarray(R, dtype=np.float64), np.ascontiguousarray(t, dtype=np.float64)
        rest = (grid.occupied, np.asarray(grid.index_min, dtype=np.int64), float(grid.resolution), grid.unknown_faces(),
                _FREE_MARGIN, _HIT_DEPTH)
        return split_rows(shape_ids.size, lambda lo, hi: cube_verdicts(kind[lo:hi], core[lo:hi], rounding[lo:hi],
                                                                       R[lo:hi], t[lo:hi], *rest))

    def classify_all(self, grids: Sequence[VoxelGrid], shape_ids: np.ndarray, R: np.ndarray,
                     t: np.ndarray) -> np.ndarray:
        """``verdicts`` (``classify`` then, with a distance field, ``refine``) against each grid in turn, each on
        what the ones before it left UNKNOWN."""
        shape_ids = np.asarray(shape_ids, dtype=np.int64)
        verdict = np.full(shape_ids.shape[0], UNKNOWN, dtype=np.int8)
        for grid in grids:
            m = np.flatnonzero(verdict == UNKNOWN)
            if m.size == 0:
                break
            verdict[m] = self.verdicts(grid, shape_ids[m], R[m], t[m])
        return verdict

    def _sample_hits(self, grid: VoxelGrid, shape_ids: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(M,) True where an interior sample of the shape lies in an occupied cell."""
        hit = np.zeros(shape_ids.shape[0], dtype=bool)
        for g in np.unique(shape_ids).tolist():
            S = self.samples[g]
            if S.shape[0] == 0:
                continue
            m = np.flatnonzero(shape_ids == g)
            points = S @ np.swapaxes(R[m], 1, 2) + t[m, None, :]  # (m, S, 3)
            hit[m[grid.occupied_at(points).any(axis=1)]] = True
        return hit


@dataclass(frozen=True)
class OctreeCells:
    """An octree's occupied nodes as cell-index boxes: first cell (N, 3) int, one past the last (N, 3) int,
    cells a side (N,) int (pruned nodes: 2^k), on the grid of ``resolution`` [m]."""

    resolution: float
    lo: np.ndarray
    hi: np.ndarray
    n_side: np.ndarray

    @functools.cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The first cell (3,) and one past the last (3,) over all nodes (not empty)."""
        return self.lo.min(axis=0), self.hi.max(axis=0)


_SOURCES: "weakref.WeakKeyDictionary[object, tuple[np.ndarray, float]]" = weakref.WeakKeyDictionary()
_KEY_RANGE = 32768  # octomap's keys are 16 bits: a point whose cell index is outside [-32768, 32768) is dropped


def register_source(obstacle: object, points_world: np.ndarray, resolution: float) -> None:
    """Remember that this octree obstacle was built from these points (N, 3) at this resolution
    (``obstacle_from_points``), so ``octree_cells`` can read its cells from the points instead of the tree."""
    _SOURCES[obstacle] = (np.asarray(points_world, dtype=np.float64), float(resolution))


def cells_from_points(points_world: np.ndarray, resolution: float) -> OctreeCells:
    """The leaf cells an octree built from these points (N, 3) [m] at ``resolution`` [m] occupies
    (``coal.makeOctree``: per point the cell octomap's ``coordToKey`` gives, ``floor(x * (1 / resolution))`` in
    double precision on each axis), one cell a node, sorted. The same cells as the tree's own (``toBoxes``,
    pruned nodes split; ``tests/test_distance_field.py`` compares them, points on cell faces included), without
    walking the tree."""
    res = float(resolution)
    keys = np.floor(np.asarray(points_world, dtype=np.float64).reshape(-1, 3) * (1.0 / res))
    keys = keys[np.all((keys >= -_KEY_RANGE) & (keys < _KEY_RANGE), axis=1)].astype(np.int64)
    if keys.shape[0] == 0:
        empty = np.zeros((0, 3), np.int64)
        return OctreeCells(res, empty, empty.copy(), np.zeros(0, np.int64))
    k_min = keys.min(axis=0)
    span = keys.max(axis=0) - k_min + 1
    flat = np.unique(((keys[:, 0] - k_min[0]) * span[1] + (keys[:, 1] - k_min[1])) * span[2] + (keys[:, 2] - k_min[2]))
    lo = np.stack(np.unravel_index(flat, tuple(span)), axis=1).astype(np.int64) + k_min
    return OctreeCells(res, lo, lo + 1, np.ones(lo.shape[0], np.int64))


def octree_cells(obstacle: object) -> OctreeCells | None:
    """The occupied nodes of an octree obstacle (a ``coal.CollisionObject`` at the world origin or a bare
    ``coal.OcTree``); None for any other obstacle. For an obstacle ``obstacle_from_points`` built (and so
    ``register_source`` knows), its cells come from the points (``cells_from_points``: one a node)."""
    if isinstance(obstacle, coal.CollisionObject):
        tf = obstacle.getTransform()
        if not (np.array_equal(tf.getRotation(), np.eye(3)) and not np.any(tf.getTranslation())):
            return None
        geometry = obstacle.collisionGeometry()
    else:
        geometry = obstacle
    if not isinstance(geometry, coal.OcTree):
        return None
    source = _SOURCES.get(obstacle)
    if source is not None and source[1] == float(geometry.getResolution()):
        return cells_from_points(*source)
    res = float(geometry.getResolution())
    boxes = np.asarray(geometry.toBoxes(), dtype=np.float64).reshape(-1, 6)  # x, y, z, size, occupancy, threshold
    boxes = boxes[boxes[:, 4] >= boxes[:, 5]]
    n_side = np.rint(boxes[:, 3] / res).astype(np.int64)  # cells per box side (pruned nodes: 2^k)
    lo = np.floor(boxes[:, :3] / res + 1e-6 - n_side[:, None] / 2).astype(np.int64)  # first cell index
    return OctreeCells(res, lo, lo + n_side[:, None], n_side)


def _grid_points(half: np.ndarray, spacing: float, max_samples: int) -> np.ndarray:
    """Points (S, 3) on a regular grid filling the box [-half, half] (half >= 0 per axis; an empty array when
    any half side is negative), at most ``spacing`` apart along each axis where the count allows."""
    if np.any(half < 0):
        return np.zeros((0, 3))
    counts = np.maximum(1, np.ceil(2 * half / spacing).astype(int) + 1)
    while int(np.prod(counts)) > max_samples:
        counts = np.maximum(1, counts - (counts == counts.max()))
    axes = [np.linspace(-h, h, int(k)) if k > 1 else np.zeros(1) for h, k in zip(half, counts)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
