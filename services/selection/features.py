"""The local point-cloud features of a grasp candidate (seed 001 section 3; seed 000 section 5.3).

For each candidate palm pose the points within the region sphere (10 cm about the hand tip, seed 001 section 2)
are moved into the palm frame (z = out, x = horizontal = closing direction h, y = vertical) and reduced to the
19 features of seed 001, in the seed's order (``FEATURE_NAMES``):

Distribution (7, seed 001 section 3.1):
    0-2   point counts in the region sphere, the grasp sphere and the edge region (region points with extension
          below the fingertips' extension at the candidate's opening);
    3-4   region: evenness about the centre ``|1/2 - n(height > 0) / n|`` and strictly above/below the hand
          ``|1/2 - n_above / (n_above + n_below)|`` with above/below = ``|height| > hand_half_height``;
    5-6   the same two for the edge region.
Plane approximation (12, seed 001 section 3.2), for the region then the edge region:
    directional similarity ``|u_i . h|`` for i = 1..3, then the difference from ideal
    ``((s1 - si) / (s1 - s3) - |u_i . h|)^2`` for i = 1..3, where ``u_i, s_i`` are the principal directions
    and singular values (descending) of the region's mean-centred N x 3 point matrix.

Seed 001 gives the ideal in singular values; seed 000 section 5.3.3 writes it with variances. We follow
seed 001 (the 19-feature specification). The seed lists its two evenness measures and two plane metrics "for
each of the local and edge regions"; we group them by region, region first.

Degenerate cases (finite values, never NaN):
    * evenness with nothing to count (empty region, or no point strictly above or below the hand): 0.5, the
      worst value (seed 000 section 5.3.2: 0 best, 0.5 worst);
    * plane metrics with fewer than 3 points, or ``s1 - s3 <= degenerate_tol`` (no dominant direction):
      similarity 0 and difference 1 (the worst difference).

Optional contact-normal features (seed 000 section 5.3.4; off by default, as the thesis found them unhelpful,
section 6.2): for the two finger closing directions (+x, -x) and out (+z), the ``contact_points`` grasp-sphere
points met first along that direction are fitted with a plane (SVD) and the feature is ``|n . d|`` (ideal 1;
0 when fewer than 3 points). When the grasp sphere is not inside the region sphere, its count is taken over the
whole grasp sphere but the contact normals see only its part inside the region.

Implementation (compiled with numba; ``stairgrasp bench features``):

* One pass per candidate over the cloud's sorted voxel grid (:class:`CloudIndex`): the (x, y) columns that the
  region sphere's disc touches, each over the z range the sphere spans there; every point met is tested, the
  region, edge, height and grasp counts and the region and edge moments (count, sums, second moments) are
  accumulated, and the grasp points' palm-frame coordinates kept for the contact normals. The moments are rotated
  into the palm frame and their scatter matrices (and the contact-normal planes) decomposed by a 3x3 Jacobi
  eigensolver in the same pass (numpy's batched ``eigh`` costs about 10 us a 3x3 matrix, more than a candidate's
  whole budget).
* The search lists an approach's rolls, spreads and openings one after the other: a row whose region centre,
  origin and region / grasp tests equal the previous row's reuses its gathered points and region moments, and,
  with the same palm axes too, its contact normals (the same points in the same frame). About 90 % of the rows
  of a captured frame share the previous row's region.
* Every test of a (candidate, point) pair is the sign of a linear function ``w . [p, |p|^2, 1]`` of the point p
  relative to an origin shared by the candidates whose region centres lie in one ``group_cell`` grid cell (their
  mean region centre): the spheres ``r^2 - |p - c|^2 >= 0``, the half-spaces ``(p - c) . a - b``. It is evaluated
  as one chain of fused multiply-adds in the order ``p_x, p_y, p_z, |p|^2, 1``, the arithmetic of the matrix
  product the earlier (grouped numpy) implementation used (OpenBLAS's kernel here: checked on all 888 test values
  below 1e-14 in a captured frame), so a point on a boundary rounds to the same side.
  This matters: every candidate's own grasp point lies on its palm axis, at height ``0 +- 1e-18..1e-15`` m, and
  the region's centre count depends on its side. All in float64: a float32 test would move points within ~1e-8
  m of a boundary across it.
* A point exactly on a boundary is counted on the side its rounding puts it, as in any floating-point
  implementation; so where a region or edge has exactly 3 points (a rank-2 scatter), its third singular value
  is the square root of rounding noise and ``ideal_diff_u2`` is defined to about 1e-7 only.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from stairgrasp.services.robot_model.hand_geometry import HandGeometry
from stairgrasp.services.robot_model.threads import split_rows

from .errors import SelectionError
from .grasp_features import GRASP_FEATURE_NAMES, grasp_features
from .object_features import OBJECT_FEATURE_NAMES, object_features

__all__ = [
    "CONTACT_NORMAL_NAMES",
    "FEATURE_NAMES",
    "FEATURE_SETS",
    "GRASP_FEATURE_NAMES",
    "OBJECT_FEATURE_NAMES",
    "CloudIndex",
    "FeatureConfig",
    "compute_features",
    "feature_names",
    "feature_set_config",
]

_PLANE_NAMES = tuple(f"similarity_u{i}" for i in (1, 2, 3)) + tuple(f"ideal_diff_u{i}" for i in (1, 2, 3))

FEATURE_NAMES: tuple[str, ...] = (
    "count_region",
    "count_grasp",
    "count_edge",
    "region_evenness_centre",
    "region_evenness_strict",
    "edge_evenness_centre",
    "edge_evenness_strict",
    *(f"region_{n}" for n in _PLANE_NAMES),
    *(f"edge_{n}" for n in _PLANE_NAMES),
)
"""The 19 features of seed 001, in order."""

CONTACT_NORMAL_NAMES: tuple[str, ...] = (
    "contact_normal_finger_pos_x",
    "contact_normal_finger_neg_x",
    "contact_normal_palm_out",
)
"""Seed 000 section 5.3.4 contact-normal features, appended when ``FeatureConfig.contact_normals``."""

_MARGIN = 1e-6  # [m] added to the radius of the points a candidate tests, so rounding never drops one


@dataclass(frozen=True)
class FeatureConfig:
    """Feature settings.

    Attributes:
        contact_normals: append the three contact-normal features (seed 000 section 5.3.4).
        object_features: append the object features (``object_features.py``: the palm against the target
            segment's centroid, extent and principal axes; they use the cloud's segment labels when given).
        grasp_features: append the grasp features (``grasp_features.py``: how the closing hand meets the target,
            the other objects in its way, where on the object the grasp is; after the object features).
        aperture_open: the fingertip aperture at opening 0 [m] (the BarrettHand's 15 cm, docs/training.md),
            linear to 0 at opening 1 (a proxy: the hand model gives no aperture).
        contact_points: points per contact-normal plane (seed 000 section 6.2: "around 10").
        degenerate_tol: ``s1 - s3`` at or below this [m] means no dominant direction.
        rotation_tol: how far ``R^T R`` of a palm pose may be from identity.
        group_cell: candidates whose region centres share a grid cell of this size [m] evaluate their tests about
            one origin (the cell's mean region centre); it fixes how a point on a boundary rounds (module
            docstring), as the earlier grouped implementation did, and is kept at its value for that reason.
        workers: threads over the candidates (the compiled pass releases the GIL); 0 (default): the kernel
            threads (``robot_model.threads``: the cores, ``STAIRGRASP_KERNEL_THREADS``), each part at least
            ``threads.MIN_ROWS`` candidates.
            Results do not depend on it.
    """

    contact_normals: bool = False
    object_features: bool = False
    grasp_features: bool = False
    aperture_open: float = 0.15
    contact_points: int = 10
    degenerate_tol: float = 1e-9
    rotation_tol: float = 1e-6
    group_cell: float = 0.08
    workers: int = 0

    def __post_init__(self) -> None:
        if self.contact_points < 3:
            raise SelectionError(f"contact_points must be >= 3 to fit a plane, got {self.contact_points}")
        if not (self.degenerate_tol >= 0.0 and self.rotation_tol > 0.0):
            raise SelectionError("degenerate_tol must be >= 0 and rotation_tol > 0")
        if self.workers < 0:
            raise SelectionError(f"workers must be >= 0 (0: the kernel threads), got {self.workers}")
        if not (np.isfinite(self.aperture_open) and self.aperture_open > 0.0):
            raise SelectionError(f"aperture_open must be a positive length in m, got {self.aperture_open}")
        if not (np.isfinite(self.group_cell) and self.group_cell > 0.0):
            raise SelectionError(f"group_cell must be a positive length in m, got {self.group_cell}")


def feature_names(config: FeatureConfig = FeatureConfig()) -> tuple[str, ...]:
    """The feature names ``compute_features`` produces under ``config``, in column order."""
    return (FEATURE_NAMES + (CONTACT_NORMAL_NAMES if config.contact_normals else ())
            + (OBJECT_FEATURE_NAMES if config.object_features else ())
            + (GRASP_FEATURE_NAMES if config.grasp_features else ()))


FEATURE_SETS: dict[str, dict[str, bool]] = {
    "seed": {"contact_normals": False, "object_features": False, "grasp_features": False},
    "seed+cn": {"contact_normals": True, "object_features": False, "grasp_features": False},
    "full": {"contact_normals": True, "object_features": True, "grasp_features": False},
    "rank": {"contact_normals": True, "object_features": True, "grasp_features": True},
}
"""Named feature sets a model file declares: ``seed`` = seed 001's 19; ``seed+cn`` = 22 with the contact normals
(seed 000 section 5.3.4); ``full`` = 22 + the 14 object features (36); ``rank`` = 36 + the 20 grasp features
(56, the ranking model's)."""


def feature_set_config(name: str, base: FeatureConfig = FeatureConfig()) -> FeatureConfig:
    """``base`` (its tuning settings) computing the feature set ``name``. Raises ``SelectionError`` on an unknown
    name."""
    if name not in FEATURE_SETS:
        raise SelectionError(f"unknown feature set {name!r}; this code computes {sorted(FEATURE_SETS)}")
    return replace(base, **FEATURE_SETS[name])


def _ranges(starts: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """The concatenation of ``arange(s, s + n)`` over (starts, lens)."""
    total = int(lens.sum())
    offsets = np.repeat(starts - (np.cumsum(lens) - lens), lens)
    return offsets + np.arange(total)


class CloudIndex:
    """A world-frame cloud (N, 3) [m] in a sorted voxel grid; build once per scene, query for many balls.

    The points are sorted by the key of their ``cell``-sized voxel, x-major, so the voxels of one (x, y) column
    are one contiguous slice; a ball query visits the columns its disc touches, each over the z range the ball
    spans there, and keeps the points within the radius.
    """

    def __init__(self, cloud_world: np.ndarray, cell: float = 0.03) -> None:
        cloud_world = np.array(cloud_world, dtype=float, order="C")
        if cloud_world.ndim != 2 or cloud_world.shape[1] != 3:
            raise SelectionError(f"cloud must have shape (N, 3), got {cloud_world.shape}")
        if not np.all(np.isfinite(cloud_world)):
            raise SelectionError("cloud must be finite (drop invalid depth returns first)")
        if not (np.isfinite(cell) and cell > 0.0):
            raise SelectionError(f"cell must be a positive length in m, got {cell}")
        cloud_world.setflags(write=False)
        self.points = cloud_world
        xyz = np.ascontiguousarray(cloud_world.T)  # (3, N): row reductions are much faster than (N, 3) columns
        n = xyz.shape[1]
        self._origin = xyz.min(axis=1) if n else np.zeros(3)
        extent = float((xyz.max(axis=1) - self._origin).max()) if n else 0.0
        self.cell = max(float(cell), extent / 2**20)  # at most 2^20 voxels a side: keys fit in int64
        ijk = np.clip(np.floor((xyz - self._origin[:, None]) / self.cell), 0, 2**20).astype(np.int64)  # (3, N)
        self._dims = ijk.max(axis=1) + 1 if n else np.ones(3, dtype=np.int64)
        keys = (ijk[0] * self._dims[1] + ijk[1]) * self._dims[2] + ijk[2]
        self._order = np.argsort(keys)
        self._keys = keys[self._order]
        self._xyz = np.take(xyz, self._order, axis=1)  # (3, N) coordinates in key order
        self._xyz.setflags(write=False)

    def __len__(self) -> int:
        return len(self.points)

    def _voxel(self, p: np.ndarray) -> np.ndarray:
        """Voxel indices (..., 3) of points; outside the grid clipped to -1 or the size (no integer overflow)."""
        return np.clip(np.floor((p - self._origin) / self.cell), -1, 2**21).astype(np.int64)

    @property
    def sorted_xyz(self) -> np.ndarray:
        """(3, N) the point coordinates in the grid's order, read-only; ``points[order] == sorted_xyz.T``."""
        return self._xyz

    @property
    def order(self) -> np.ndarray:
        """(N,) the grid's order of the points."""
        return self._order

    @functools.cached_property
    def column_starts(self) -> np.ndarray:
        """(nx * ny + 1,) the position in grid order of each (x, y) column's first point (column ``i * ny + j``
        holds positions ``column_starts[c]:column_starts[c + 1]``, sorted by z voxel); empty when the grid has
        more than 2^22 columns (a far-flung cloud: then the columns are found by binary search)."""
        nx, ny, nz = (int(d) for d in self._dims)
        if nx * ny > 1 << 22:
            return np.zeros(0, dtype=np.int64)
        return np.searchsorted(self._keys, np.arange(nx * ny + 1, dtype=np.int64) * nz).astype(np.int64)

    @property
    def grid(self) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        """The grid as the compiled passes read it: its origin (3,) [m], cell [m], dims (3,) and the sorted
        voxel keys (N,)."""
        return self._origin, self.cell, self._dims, self._keys

    def balls(self, centres: np.ndarray, radii: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Points within ``radii`` [m] of each of Q centres (Q, 3), as positions in the grid's order.

        Returns:
            positions ``(K,)`` into ``sorted_xyz`` / ``order`` and counts ``(Q,)``; the hits of centre 0 come
            first, then those of centre 1, and so on.
        """
        centres = np.asarray(centres, dtype=float).reshape(-1, 3)
        q = len(centres)
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (q,))
        if len(self.points) == 0 or q == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(q, dtype=np.intp)
        h, dims = self.cell, self._dims
        lo = np.maximum(self._voxel(centres - radii[:, None]), 0)
        hi = np.minimum(self._voxel(centres + radii[:, None]), dims - 1)
        nx, ny = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0), np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
        n_col = nx * ny
        cq = np.repeat(np.arange(q), n_col)  # the query of each (x, y) column of each query box
        local = np.arange(len(cq)) - np.repeat(np.cumsum(n_col) - n_col, n_col)
        i, j = lo[cq, 0] + local // ny[cq], lo[cq, 1] + local % ny[cq]
        # The ball's extent over the column: from the disc's nearest point to the column's xy rectangle.
        rel = centres[cq, :2] - self._origin[:2]
        gap_x = np.maximum(np.maximum(i * h - rel[:, 0], rel[:, 0] - (i + 1) * h), 0.0)
        gap_y = np.maximum(np.maximum(j * h - rel[:, 1], rel[:, 1] - (j + 1) * h), 0.0)
        half_z2 = radii[cq] ** 2 - gap_x**2 - gap_y**2
        touch = half_z2 >= 0.0
        cq, i, j, half_z = cq[touch], i[touch], j[touch], np.sqrt(half_z2[touch])
        cz = centres[cq, 2] - self._origin[2]
        k_lo = np.clip(np.floor((cz - half_z) / h), 0, dims[2]).astype(np.int64)
        k_hi = np.clip(np.floor((cz + half_z) / h), -1, dims[2] - 1).astype(np.int64)
        base = (i * dims[1] + j) * dims[2]
        a = np.searchsorted(self._keys, base + k_lo, side="left")
        b = np.searchsorted(self._keys, base + k_hi, side="right")
        n = np.maximum(b - a, 0)
        pos = _ranges(a, n)
        pos_query = np.repeat(cq, n)
        d2 = np.zeros(len(pos))
        for axis in range(3):
            d2 += (np.take(self._xyz[axis], pos) - np.repeat(centres[cq, axis], n)) ** 2
        keep = d2 <= np.repeat(radii[cq] ** 2, n)
        return pos[keep], np.bincount(pos_query[keep], minlength=q).astype(np.intp)

    def query_radius(self, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Points within ``radius`` of each of M centres, flat: point indices ``(K,)`` and counts ``(M,)``.

        The hits of centre 0 come first, then those of centre 1, and so on.
        """
        pos, lens = self.balls(centres, radius)
        return self._order[pos], lens

    def count_radius(self, centres: np.ndarray, radius: float) -> np.ndarray:
        """Number of points within ``radius`` of each centre, ``(M,)``."""
        return self.balls(centres, radius)[1]


def _check_poses(T_world_palm: np.ndarray, tol: float) -> np.ndarray:
    T = np.asarray(T_world_palm, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise SelectionError(f"T_world_palm must have shape (M, 4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise SelectionError("T_world_palm must be finite")
    R = T[:, :3, :3]
    err = np.abs(np.einsum("mji,mjk->mik", R, R) - np.eye(3)).max(initial=0.0)
    if err > tol:
        raise SelectionError(f"T_world_palm rotations must be orthonormal (max |R^T R - I| = {err:.3g} > {tol})")
    return T


def _cell_labels(centres: np.ndarray, cell: float) -> np.ndarray:
    """(M,) ids 0..G-1 of the ``cell``-sized grid cells that hold each of M points (M, 3)."""
    ijk = np.floor(centres / cell)
    ijk -= ijk.min(axis=0)
    dims = ijk.max(axis=0) + 1
    if np.prod(dims) >= 2.0**62:  # far-flung candidates: rows, not integer keys
        return np.unique(ijk, axis=0, return_inverse=True)[1].reshape(-1)
    ijk = ijk.astype(np.int64)
    dims = dims.astype(np.int64)
    return np.unique((ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2], return_inverse=True)[1]


def compute_features(
    cloud: np.ndarray | CloudIndex,
    T_world_palm: np.ndarray,
    hand_geom: HandGeometry,
    config: FeatureConfig = FeatureConfig(),
    openings: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    standoffs: np.ndarray | None = None,
    spread_share: np.ndarray | None = None,
) -> np.ndarray:
    """Features of M candidate palm poses over one world-frame cloud.

    Args:
        cloud: (N, 3) world-frame points [m], or a prebuilt :class:`CloudIndex` (reuse it across calls).
        T_world_palm: (M, 4, 4) palm poses in world.
        hand_geom: the hand's spheres and fingertip extension.
        config: feature settings.
        openings: (M,) finger openings in [0, 1] that set each edge region's fingertip extension;
            None = fully open (the maximum extension, seed 000 section 5.3.1).
        labels: (N,) segment label per cloud point (-1 = support / none), used by the object and grasp features
            only; None = the local stand-in (``object_features.py``).
        standoffs: (M,) the candidates' standoffs [m]; spread_share: (M,) their spreads' index over the hand's
            last index; grasp features only (None: 0).

    Returns:
        (M, F) float64 features, F = 19 (22 with contact normals, + 14 object features, + 20 grasp features),
        columns as ``feature_names(config)``.
    """
    index = cloud if isinstance(cloud, CloudIndex) else CloudIndex(cloud)
    T = _check_poses(T_world_palm, config.rotation_tol)
    m = len(T)
    if openings is None:
        tip = np.full(m, float(hand_geom.fingertip_extension(0.0)))
    else:
        openings = np.asarray(openings, dtype=float)
        if openings.shape != (m,):
            raise SelectionError(f"openings must have shape ({m},), got {openings.shape}")
        if not np.all((openings >= 0.0) & (openings <= 1.0)):
            raise SelectionError("openings must lie in [0, 1] (0 = fully open, 1 = closed)")
        tip = hand_geom.fingertip_extension(openings)
    if m == 0:
        return np.zeros((0, len(feature_names(config))))
    R, t = T[:, :3, :3], T[:, :3, 3]
    region, grasp = hand_geom.region_sphere, hand_geom.grasp_sphere
    cand = _Candidates(
        R=R,
        centres=t + region.extension * R[:, :, 2],
        grasp_centres=t + grasp.extension * R[:, :, 2],
        edge_limit=tip - region.extension,
    )
    features = np.zeros((m, len(FEATURE_NAMES) + (len(CONTACT_NORMAL_NAMES) if config.contact_normals else 0)))
    _local_features(index, cand, _group_origins(cand.centres, config.group_cell), hand_geom, config, features)
    if not config.object_features:
        return features
    if labels is not None and np.asarray(labels).shape != (len(index),):
        raise SelectionError(f"labels must have one entry per cloud point ({len(index)}), "
                             f"got shape {np.asarray(labels).shape}")
    opened = openings if openings is not None else np.zeros(m)
    obj = object_features(index.points, labels, T, opened, grasp.extension, region.radius, config.aperture_open,
                          config.degenerate_tol)
    if not config.grasp_features:
        return np.concatenate([features, obj], axis=1)
    for name, a in (("standoffs", standoffs), ("spread_share", spread_share)):
        if a is not None and (np.asarray(a).shape != (m,) or not np.all(np.isfinite(a))):
            raise SelectionError(f"{name} must be {m} finite numbers, got shape {np.asarray(a).shape}")
    hand = grasp_features(index.points, labels, T, opened, standoffs, spread_share, grasp.extension, region.radius,
                          hand_geom.hand_half_height, float(hand_geom.fingertip_extension(0.0)),
                          config.aperture_open)
    return np.concatenate([features, obj, hand], axis=1)


@dataclass(frozen=True)
class _Candidates:
    """Per-candidate geometry in world: R (M, 3, 3) palm axes, region and grasp centres (M, 3) [m], and the
    edge limit (M,) [m]: region points whose palm-frame z about the region centre is below it are edge points."""

    R: np.ndarray
    centres: np.ndarray
    grasp_centres: np.ndarray
    edge_limit: np.ndarray


def _group_origins(centres: np.ndarray, cell: float) -> np.ndarray:
    """(M, 3) per candidate the mean region centre [m] of the candidates whose region centres (M, 3) share its
    ``cell``-sized grid cell: the origin its tests are evaluated about."""
    labels = _cell_labels(centres, cell)
    by_group = np.argsort(labels, kind="stable")
    n_group = np.bincount(labels)
    starts = np.cumsum(n_group) - n_group
    origins = np.add.reduceat(centres[by_group], starts) / n_group[:, None]  # (G, 3)
    return origins[labels]


def _tests(cand: _Candidates, origins: np.ndarray, hand_geom: HandGeometry) -> np.ndarray:
    """(M, 4, 5): per candidate, four linear functions of a point's ``[p, |p|^2, 1]`` (p relative to the
    candidate's origin, (M, 3) ``origins``) whose signs are its tests: region ``r^2 - |p - c|^2 >= 0``, edge
    ``(p - c) . z - edge_limit < 0``, height ``(p - c) . y`` (against 0 and +-hand_half_height), grasp like
    region."""
    m = len(origins)
    c, gc = cand.centres - origins, cand.grasp_centres - origins
    y_axis, z_axis = cand.R[:, :, 1], cand.R[:, :, 2]
    W = np.zeros((m, 4, 5))
    W[:, 0, :3] = 2.0 * c
    W[:, 0, 3] = -1.0
    W[:, 0, 4] = hand_geom.region_sphere.radius**2 - np.einsum("mi,mi->m", c, c)
    W[:, 1, :3] = z_axis
    W[:, 1, 4] = -np.einsum("mi,mi->m", c, z_axis) - cand.edge_limit
    W[:, 2, :3] = y_axis
    W[:, 2, 4] = -np.einsum("mi,mi->m", c, y_axis)
    W[:, 3, :3] = 2.0 * gc
    W[:, 3, 3] = -1.0
    W[:, 3, 4] = hand_geom.grasp_sphere.radius**2 - np.einsum("mi,mi->m", gc, gc)
    return W


def _local_features(index: CloudIndex, cand: _Candidates, origins: np.ndarray, hand_geom: HandGeometry,
                    config: FeatureConfig, out: np.ndarray) -> None:
    """Columns 0-18 (and 19-21 with contact normals) of ``out`` (M, 19 or 22) by the compiled pass, over
    ``config.workers`` threads."""
    m = len(out)
    region, grasp = hand_geom.region_sphere, hand_geom.grasp_sphere
    # the ball every tested point lies in: the region sphere (and the grasp sphere), with a margin for rounding
    reach = region.radius if hand_geom.grasp_inside_region else max(
        region.radius, abs(grasp.extension - region.extension) + grasp.radius)
    grid_origin, cell, dims, keys = index.grid
    xyz = index.sorted_xyz
    W = _tests(cand, origins, hand_geom)
    R = np.ascontiguousarray(cand.R)
    centres = np.ascontiguousarray(cand.centres)
    origins = np.ascontiguousarray(origins)
    args = (xyz[0], xyz[1], xyz[2], keys, index.column_starts, np.asarray(grid_origin, np.float64), float(cell),
            np.asarray(dims, np.int64), float(reach + _MARGIN), float(hand_geom.hand_half_height),
            bool(hand_geom.grasp_inside_region), int(config.contact_points), float(config.degenerate_tol))

    def run(lo: int, hi: int) -> np.ndarray:
        _local_pass(*args, centres[lo:hi], origins[lo:hi], W[lo:hi], R[lo:hi], out[lo:hi])
        return out[lo:hi, :0]

    if config.workers == 0:  # the rows are disjoint; the pass releases the GIL
        split_rows(m, run)
        return
    workers = min(config.workers, m)
    if workers == 1:
        run(0, m)
        return
    bounds = np.linspace(0, m, workers + 1).astype(int)
    with ThreadPoolExecutor(workers) as pool:
        list(pool.map(run, bounds[:-1], bounds[1:]))


# ---- the compiled pass -------------------------------------------------------------------------------------


@intrinsic
def _fma(typingctx, a, b, c):  # pragma: no cover (compiled)
    """``a * b + c`` rounded once (the hardware fused multiply-add)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def _eigh3(A: np.ndarray, w: np.ndarray, V: np.ndarray) -> None:  # pragma: no cover (compiled)
    """Eigenvalues w (3,) ascending and eigenvectors (the columns of V (3, 3)) of the symmetric 3x3 ``A``
    (overwritten), as ``np.linalg.eigh`` returns them, by cyclic Jacobi rotations (Numerical Recipes, 3rd ed.,
    section 11.1: each rotation zeroes one off-diagonal element; an element negligible against both its diagonal
    elements is set to 0; done when all three are 0)."""
    for i in range(3):
        for j in range(3):
            V[i, j] = 1.0 if i == j else 0.0
    for sweep in range(50):
        if A[0, 1] == 0.0 and A[0, 2] == 0.0 and A[1, 2] == 0.0:
            break
        for pair in range(3):
            p = 0 if pair < 2 else 1
            q = 1 if pair == 0 else 2
            r = 3 - p - q
            apq = A[p, q]
            if apq == 0.0:
                continue
            app, aqq = A[p, p], A[q, q]
            g = 100.0 * abs(apq)
            if abs(app) + g == abs(app) and abs(aqq) + g == abs(aqq):
                A[p, q] = A[q, p] = 0.0
                continue
            h = aqq - app
            if abs(h) + g == abs(h):
                t = apq / h
            else:
                theta = 0.5 * h / apq
                t = 1.0 / (abs(theta) + np.sqrt(1.0 + theta * theta))
                if theta < 0.0:
                    t = -t
            c = 1.0 / np.sqrt(1.0 + t * t)
            s = t * c
            tau = s / (1.0 + c)
            A[p, p] = app - t * apq
            A[q, q] = aqq + t * apq
            A[p, q] = A[q, p] = 0.0
            arp, arq = A[r, p], A[r, q]
            A[r, p] = A[p, r] = arp - s * (arq + tau * arp)
            A[r, q] = A[q, r] = arq + s * (arp - tau * arq)
            for k in range(3):
                vkp, vkq = V[k, p], V[k, q]
                V[k, p] = vkp - s * (vkq + tau * vkp)
                V[k, q] = vkq + s * (vkp - tau * vkq)
    for i in range(3):
        w[i] = A[i, i]
    for i in range(2):  # selection sort of three, the columns of V with them
        j = i
        for k in range(i + 1, 3):
            if w[k] < w[j]:
                j = k
        if j != i:
            w[i], w[j] = w[j], w[i]
            for k in range(3):
                V[k, i], V[k, j] = V[k, j], V[k, i]


@numba.njit(cache=True, nogil=True)
def _plane_row(mom: np.ndarray, R: np.ndarray, tol: float, A: np.ndarray, w: np.ndarray, V: np.ndarray,
               out: np.ndarray, col: int) -> None:  # pragma: no cover (compiled)
    """Seed 001 section 3.2 metrics into ``out[col:col + 6]`` from one region's moments ``mom`` (10,) =
    ``[n, sum p, sum p_i p_j (i <= j)]`` in world axes and the palm axes R (3, 3): similarity ``|u_i . h|`` for
    i = 1..3, then the squared difference from ideal (0 and 1 without 3 points or a dominant direction)."""
    n = mom[0]
    s0 = R[0, 0] * mom[1] + R[1, 0] * mom[2] + R[2, 0] * mom[3]  # palm-frame sums R^T s
    s1 = R[0, 1] * mom[1] + R[1, 1] * mom[2] + R[2, 1] * mom[3]
    s2 = R[0, 2] * mom[1] + R[1, 2] * mom[2] + R[2, 2] * mom[3]
    inv_n = 1.0 / max(n, 1.0)
    for j in range(3):  # B = S R (S the symmetric second moments from mom[4:10])
        A[0, j] = mom[4] * R[0, j] + mom[5] * R[1, j] + mom[6] * R[2, j]
        A[1, j] = mom[5] * R[0, j] + mom[7] * R[1, j] + mom[8] * R[2, j]
        A[2, j] = mom[6] * R[0, j] + mom[8] * R[1, j] + mom[9] * R[2, j]
    b00, b01, b02 = A[0, 0], A[0, 1], A[0, 2]
    b10, b11, b12 = A[1, 0], A[1, 1], A[1, 2]
    b20, b21, b22 = A[2, 0], A[2, 1], A[2, 2]
    s = (s0, s1, s2)
    for i in range(3):  # the palm-frame second moments R^T S R less s s^T / n: the scatter
        ri0, ri1, ri2 = R[0, i], R[1, i], R[2, i]
        for j in range(i, 3):
            bj0 = b00 if j == 0 else (b01 if j == 1 else b02)
            bj1 = b10 if j == 0 else (b11 if j == 1 else b12)
            bj2 = b20 if j == 0 else (b21 if j == 1 else b22)
            A[i, j] = A[j, i] = (ri0 * bj0 + ri1 * bj1 + ri2 * bj2) - s[i] * s[j] * inv_n
    _eigh3(A, w, V)
    sv0 = np.sqrt(max(w[2], 0.0))
    sv2 = np.sqrt(max(w[0], 0.0))
    spread = sv0 - sv2
    if n < 3 or not spread > tol:
        for i in range(3):
            out[col + i] = 0.0
            out[col + 3 + i] = 1.0
        return
    for i in range(3):  # descending: u_1 is the last column
        sim = abs(V[0, 2 - i])
        ideal = (sv0 - np.sqrt(max(w[2 - i], 0.0))) / spread
        out[col + i] = sim
        out[col + 3 + i] = (ideal - sim) ** 2


@numba.njit(cache=True, nogil=True)
def _first_along(L: np.ndarray, g: int, k: int, best: np.ndarray, rows: np.ndarray) -> None:  # pragma: no cover (compiled)
    """Per direction d = +x, -x, +z (palm frame), the rows of the (at most) ``k`` of the ``g`` points ``L[:g]``
    smallest along d into ``rows[d, :k]`` (-1 past the end), their values into ``best[d, :k]``, ascending.

    A bounded insertion in one pass (``np.partition`` compiled by numba is 2-3x slower on ~100 points, and numba
    has no ``argpartition``); among equal values the first rows win, where ``argpartition`` picks any of them
    (such ties are duplicate points: the same plane).
    """
    best[:, :k] = np.inf
    rows[:, :k] = -1
    for j in range(g):
        for d in range(3):
            v = L[j, 0] if d == 0 else (-L[j, 0] if d == 1 else L[j, 2])
            if not v < best[d, k - 1]:
                continue
            i = k - 1
            while i > 0 and best[d, i - 1] > v:
                best[d, i] = best[d, i - 1]
                rows[d, i] = rows[d, i - 1]
                i -= 1
            best[d, i] = v
            rows[d, i] = j


@numba.njit(cache=True, nogil=True)
def _contact_normal(L: np.ndarray, rows: np.ndarray, axis: int, tol: float, A: np.ndarray, w: np.ndarray,
                    V: np.ndarray) -> float:  # pragma: no cover (compiled)
    """Seed 000 section 5.3.4: ``|n . d|`` (d along the palm ``axis``) of the plane through the points
    ``L[rows]`` (rows (k,), -1 = none; palm frame); 0 with fewer than 3 points or no plane."""
    n = 0
    mx = my = mz = 0.0
    for r in rows:
        if r >= 0:
            n += 1
            mx += L[r, 0]
            my += L[r, 1]
            mz += L[r, 2]
    if n < 3:
        return 0.0
    mx, my, mz = mx / n, my / n, mz / n
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    for r in rows:
        if r >= 0:
            dx, dy, dz = L[r, 0] - mx, L[r, 1] - my, L[r, 2] - mz
            a00 += dx * dx
            a01 += dx * dy
            a02 += dx * dz
            a11 += dy * dy
            a12 += dy * dz
            a22 += dz * dz
    A[0, 0], A[0, 1], A[0, 2] = a00, a01, a02
    A[1, 0], A[1, 1], A[1, 2] = a01, a11, a12
    A[2, 0], A[2, 1], A[2, 2] = a02, a12, a22
    _eigh3(A, w, V)
    if not w[1] > tol * tol:
        return 0.0
    return abs(V[axis, 0])


@numba.njit(cache=True, nogil=True, inline="always")
def _cell_of(v: float, cell: float, top: int) -> int:  # pragma: no cover (compiled)
    """``floor(v / cell)`` clipped to [-1, top + 1] (no integer overflow for far points)."""
    f = np.floor(v / cell)
    if f < -1.0:
        return -1
    if f > top + 1.0:
        return top + 1
    return int(f)


@numba.njit(cache=True, nogil=True, inline="always")
def _same_row(a: np.ndarray, c: int) -> bool:  # pragma: no cover (compiled)
    """Whether rows c and c - 1 of ``a`` (M, k) are equal."""
    for i in range(a.shape[1]):
        if a[c, i] != a[c - 1, i]:
            return False
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _evenness(part: float, whole: float) -> float:  # pragma: no cover (compiled)
    """``|1/2 - part / whole|``, 0.5 (worst) where there is nothing to count."""
    return abs(0.5 - part / whole) if whole > 0.0 else 0.5


@numba.njit(cache=True, nogil=True)
def _gather(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, keys: np.ndarray, column_starts: np.ndarray,
            grid_origin: np.ndarray, cell: float, dims: np.ndarray, reach: float, centre: np.ndarray,
            origin: np.ndarray, px: np.ndarray, py: np.ndarray, pz: np.ndarray) -> int:  # pragma: no cover (compiled)
    """The points of the grid's (x, y) columns that the ball (``centre`` (3,), ``reach``) touches, each column
    over the z range the ball spans there (a superset of the ball), relative to ``origin`` (3,), into
    ``px, py, pz``; returns their number."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    dense = column_starts.shape[0] > 0
    ox, oy, oz = origin[0], origin[1], origin[2]
    rx, ry, rz = centre[0] - grid_origin[0], centre[1] - grid_origin[1], centre[2] - grid_origin[2]
    reach2 = reach * reach
    n = 0
    for i in range(max(_cell_of(rx - reach, cell, nx), 0), min(_cell_of(rx + reach, cell, nx), nx - 1) + 1):
        gap_x = max(max(i * cell - rx, rx - (i + 1) * cell), 0.0)
        for j in range(max(_cell_of(ry - reach, cell, ny), 0), min(_cell_of(ry + reach, cell, ny), ny - 1) + 1):
            gap_y = max(max(j * cell - ry, ry - (j + 1) * cell), 0.0)
            half2 = reach2 - gap_x * gap_x - gap_y * gap_y
            if half2 < 0.0:
                continue
            half = np.sqrt(half2)
            k_lo = max(_cell_of(rz - half, cell, nz), 0)
            k_hi = min(_cell_of(rz + half, cell, nz), nz - 1)
            if k_lo > k_hi:
                continue
            column = i * ny + j
            key_lo, key_hi = column * nz + k_lo, column * nz + k_hi
            if dense:
                a, b = column_starts[column], column_starts[column + 1]
                while a < b and keys[a] < key_lo:
                    a += 1
                while b > a and keys[b - 1] > key_hi:
                    b -= 1
            else:
                a = np.searchsorted(keys, key_lo)
                b = np.searchsorted(keys, key_hi, side="right")
            for pos in range(a, b):
                px[n] = xs[pos] - ox
                py[n] = ys[pos] - oy
                pz[n] = zs[pos] - oz
                n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _classify(n: int, px: np.ndarray, py: np.ndarray, pz: np.ndarray, W: np.ndarray, hh: float,
              grasp_inside: bool, region: np.ndarray, edge: np.ndarray,
              grasp: np.ndarray) -> tuple[int, int, int, int, int, int, int]:  # pragma: no cover (compiled)
    """The tests of n points (``px, py, pz`` about the candidate's origin) against one candidate's tests W
    (4, 5): region, edge (and region) and grasp (and region) as 0/1 into ``region, edge, grasp`` (n,); returns
    the counts: region points above the centre, strictly above, below the hand; the same for the edge; grasp
    points (in the region too when ``grasp_inside``)."""
    r0, r1, r2, r3, r4 = W[0, 0], W[0, 1], W[0, 2], W[0, 3], W[0, 4]
    e0, e1, e2, e3, e4 = W[1, 0], W[1, 1], W[1, 2], W[1, 3], W[1, 4]
    h0, h1, h2, h3, h4 = W[2, 0], W[2, 1], W[2, 2], W[2, 3], W[2, 4]
    g0, g1, g2, g3, g4 = W[3, 0], W[3, 1], W[3, 2], W[3, 3], W[3, 4]
    n_centre = n_above = n_below = e_centre = e_above = e_below = n_grasp = 0
    for k in range(n):
        x, y, z = px[k], py[k], pz[k]
        q = (x * x + y * y) + z * z
        # each test is one chain of fused multiply-adds in the order x, y, z, q, 1 (module docstring)
        in_region = _fma(r3, q, _fma(r2, z, _fma(r1, y, r0 * x))) + r4 >= 0.0
        in_edge = in_region & (_fma(e3, q, _fma(e2, z, _fma(e1, y, e0 * x))) + e4 < 0.0)
        height = _fma(h3, q, _fma(h2, z, _fma(h1, y, h0 * x))) + h4
        in_grasp = _fma(g3, q, _fma(g2, z, _fma(g1, y, g0 * x))) + g4 >= 0.0
        up, above, below = height > 0.0, height > hh, height < -hh
        n_centre += in_region & up
        n_above += in_region & above
        n_below += in_region & below
        e_centre += in_edge & up
        e_above += in_edge & above
        e_below += in_edge & below
        n_grasp += (in_grasp & in_region) if grasp_inside else in_grasp
        region[k] = in_region
        edge[k] = in_edge
        grasp[k] = in_grasp & in_region
    return n_centre, n_above, n_below, e_centre, e_above, e_below, n_grasp


@numba.njit(cache=True, nogil=True, fastmath=True)
def _moments(n: int, px: np.ndarray, py: np.ndarray, pz: np.ndarray, mask: np.ndarray,
             out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """``out`` (10,) = ``[count, sum p, sum p_i p_j (i <= j)]`` of the n points ``px, py, pz`` where ``mask``
    (n,) is 1 (0/1 weights: sums in any order, so compiled with fastmath; tests stay exact elsewhere)."""
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = 0.0
    for k in range(n):
        m = mask[k]
        x, y, z = px[k], py[k], pz[k]
        mx, my, mz = m * x, m * y, m * z
        s0 += m
        s1 += mx
        s2 += my
        s3 += mz
        s4 += mx * x
        s5 += mx * y
        s6 += mx * z
        s7 += my * y
        s8 += my * z
        s9 += mz * z
    out[0], out[1], out[2], out[3], out[4] = s0, s1, s2, s3, s4
    out[5], out[6], out[7], out[8], out[9] = s5, s6, s7, s8, s9


@numba.njit(cache=True, nogil=True)
def _palm_points(n: int, px: np.ndarray, py: np.ndarray, pz: np.ndarray, mask: np.ndarray, centre: np.ndarray,
                 R: np.ndarray, L: np.ndarray) -> int:  # pragma: no cover (compiled)
    """The points where ``mask`` (n,) is 1, about ``centre`` (3,) in the palm frame R (3, 3), into ``L`` (at
    least n + 1, 3) in order; returns their number."""
    cx, cy, cz = centre[0], centre[1], centre[2]
    g = 0
    for k in range(n):
        if mask[k]:
            dx, dy, dz = px[k] - cx, py[k] - cy, pz[k] - cz
            L[g, 0] = _fma(dz, R[2, 0], _fma(dy, R[1, 0], dx * R[0, 0]))
            L[g, 1] = _fma(dz, R[2, 1], _fma(dy, R[1, 1], dx * R[0, 1]))
            L[g, 2] = _fma(dz, R[2, 2], _fma(dy, R[1, 2], dx * R[0, 2]))
            g += 1
    return g


@numba.njit(cache=True, nogil=True)
def _local_pass(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, keys: np.ndarray, column_starts: np.ndarray,
                grid_origin: np.ndarray, cell: float, dims: np.ndarray, reach: float, hh: float,
                grasp_inside: bool, k: int, tol: float, centres: np.ndarray, origins: np.ndarray, W: np.ndarray,
                R: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """The local features of M candidates into ``out`` (M, 19 or 22; 22: with the contact normals).

    ``xs, ys, zs`` (N,) the cloud in the grid's order with its sorted voxel ``keys`` (N,), ``column_starts``
    (``CloudIndex.column_starts``, or empty), the grid's origin (3,), ``cell`` and ``dims`` (3,); per candidate
    its region centre (M, 3) in world, the origin of its tests (M, 3), the tests W (M, 4, 5) (``_tests``) and
    its palm axes R (M, 3, 3); every point within ``reach`` [m] of the region centre is tested.
    """
    contact = out.shape[1] > 19
    cap = xs.shape[0] + 1
    px, py, pz = np.empty(cap), np.empty(cap), np.empty(cap)
    region, edge = np.empty(cap), np.empty(cap)
    grasp = np.empty(cap, dtype=np.int64)
    L = np.empty((cap, 3))  # one candidate's grasp points in its palm frame
    best = np.empty((3, max(k, 1)))
    rows = np.empty((3, max(k, 1)), dtype=np.int64)
    mom = np.empty((2, 10))  # region, edge: [n, sum p, sum p_i p_j] about the origin, world axes
    A = np.empty((3, 3))
    w = np.empty(3)
    V = np.empty((3, 3))
    centre = np.empty(3)
    n = 0
    for c in range(centres.shape[0]):
        # candidates in a row that differ only in roll, spread or opening share the region: gather it once
        same = c > 0 and _same_row(centres, c) and _same_row(origins, c) and _same_row(W[:, 0], c) and _same_row(
            W[:, 3], c)
        if not same:
            n = _gather(xs, ys, zs, keys, column_starts, grid_origin, cell, dims, reach, centres[c], origins[c],
                        px, py, pz)
        n_centre, n_above, n_below, e_centre, e_above, e_below, n_grasp = _classify(
            n, px, py, pz, W[c], hh, grasp_inside, region, edge, grasp)
        if not same:
            _moments(n, px, py, pz, region, mom[0])
        _moments(n, px, py, pz, edge, mom[1])
        n_region, n_edge = mom[0, 0], mom[1, 0]
        row = out[c]
        row[0] = n_region
        row[1] = n_grasp
        row[2] = n_edge
        row[3] = _evenness(n_centre, n_region)
        row[4] = _evenness(n_above, n_above + n_below)
        row[5] = _evenness(e_centre, n_edge)
        row[6] = _evenness(e_above, e_above + e_below)
        _plane_row(mom[0], R[c], tol, A, w, V, row, 7)
        _plane_row(mom[1], R[c], tol, A, w, V, row, 13)
        if contact:
            # the same grasp points in the same palm frame (a spread or opening apart): the same contact normals
            if same and _same_row(R[:, :, 0], c) and _same_row(R[:, :, 1], c) and _same_row(R[:, :, 2], c):
                row[19], row[20], row[21] = out[c - 1, 19], out[c - 1, 20], out[c - 1, 21]
                continue
            for i in range(3):  # the region centre about the origin
                centre[i] = 0.5 * W[c, 0, i]
            g = _palm_points(n, px, py, pz, grasp, centre, R[c], L)
            _first_along(L, g, k, best, rows)
            row[19] = _contact_normal(L, rows[0, :k], 0, tol, A, w, V)
            row[20] = _contact_normal(L, rows[1, :k], 0, tol, A, w, V)
            row[21] = _contact_normal(L, rows[2, :k], 2, tol, A, w, V)
