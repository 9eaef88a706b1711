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

Implementation (``stairgrasp bench features``, 1000 candidates on a 25k-point SwissRanger frame: about 45 ms of CPU on
the shared 2-core machine, 2.5x less than one KD-tree query per candidate):

* Candidates whose region centres share a ``group_cell`` grid cell form a group; the group's region spheres
  (and grasp spheres) lie in one ball about its origin (the mean region centre), so the cloud is searched once
  per group, in a sorted voxel grid (:class:`CloudIndex`), not once per candidate.
* Every test of a (candidate, point) pair is the sign of a linear function of the point's ``[p, |p|^2, 1]``
  (p relative to the group origin): the spheres ``r^2 - |p - c|^2 >= 0``, the half-spaces ``(p - c) . a - b``.
  One matmul per block of groups evaluates the four functions (region, edge, height, grasp) for every pair,
  and the thresholds are comparisons with scalars.
* Counts are popcounts of ANDs of the tests' packed bits; the region and edge moments (count, sums, second
  moments) are one matmul of the 0/1 masks with the points' ``[1, p, p_i p_j]``; their scatter matrices,
  rotated into each palm frame, go through one batched 3x3 ``eigh``. All in float64: a float32 test would move
  points within ~1e-8 m of a boundary across it.
* A point exactly on a boundary (e.g. the grasp point itself, at height 0 on the palm axis) is counted on the
  side its rounding (~1e-18 m) puts it, as in any floating-point implementation.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from threadpoolctl import ThreadpoolController

from stairgrasp.services.robot_model.hand_geometry import HandGeometry

from .errors import SelectionError
from .object_features import OBJECT_FEATURE_NAMES, object_features

__all__ = [
    "CONTACT_NORMAL_NAMES",
    "FEATURE_NAMES",
    "FEATURE_SETS",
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

_SECOND_I = np.array([0, 0, 0, 1, 1, 2])
_SECOND_J = np.array([0, 1, 2, 1, 2, 2])
_SYM = np.array([[4, 5, 6], [5, 7, 8], [6, 8, 9]])  # (3, 3) columns of p_i p_j in [1, p, p_i p_j]
_FAR = 1e6  # |p|^2 [m^2] of a padding point: fails every sphere test
_MARGIN = 1e-6  # [m] added to a group's search radius so rounding never drops a region point


@dataclass(frozen=True)
class FeatureConfig:
    """Feature settings.

    Attributes:
        contact_normals: append the three contact-normal features (seed 000 section 5.3.4).
        object_features: append the object features (``object_features.py``: the palm against the target
            segment's centroid, extent and principal axes; they use the cloud's segment labels when given).
        aperture_open: the fingertip aperture at opening 0 [m] (the BarrettHand's 15 cm, docs/training.md),
            linear to 0 at opening 1 (a proxy: the hand model gives no aperture).
        contact_points: points per contact-normal plane (seed 000 section 6.2: "around 10").
        degenerate_tol: ``s1 - s3`` at or below this [m] means no dominant direction.
        rotation_tol: how far ``R^T R`` of a palm pose may be from identity.
        chunk: at most this many candidates share one block of padded arrays.
        block_pairs: about this many padded (candidate, point) pairs per block (keeps the temporaries in cache).
        group_cell: candidates whose region centres share a grid cell of this size [m] share one neighbourhood
            search (larger: fewer searches, more pairs per candidate).
        workers: threads over the blocks (numpy and BLAS release the GIL); 1 on a busy or 2-core machine.
        chunk, block_pairs, group_cell and workers trade memory and time only; results do not depend on them.
    """

    contact_normals: bool = False
    object_features: bool = False
    aperture_open: float = 0.15
    contact_points: int = 10
    degenerate_tol: float = 1e-9
    rotation_tol: float = 1e-6
    chunk: int = 16
    block_pairs: int = 1 << 14
    group_cell: float = 0.08
    workers: int = 1

    def __post_init__(self) -> None:
        if self.contact_points < 3:
            raise SelectionError(f"contact_points must be >= 3 to fit a plane, got {self.contact_points}")
        if not (self.degenerate_tol >= 0.0 and self.rotation_tol > 0.0):
            raise SelectionError("degenerate_tol must be >= 0 and rotation_tol > 0")
        if self.chunk < 1 or self.block_pairs < 1 or self.workers < 1:
            raise SelectionError(f"chunk, block_pairs and workers must be >= 1, got {self.chunk}, "
                                 f"{self.block_pairs}, {self.workers}")
        if not (np.isfinite(self.aperture_open) and self.aperture_open > 0.0):
            raise SelectionError(f"aperture_open must be a positive length in m, got {self.aperture_open}")
        if not (np.isfinite(self.group_cell) and self.group_cell > 0.0):
            raise SelectionError(f"group_cell must be a positive length in m, got {self.group_cell}")


def feature_names(config: FeatureConfig = FeatureConfig()) -> tuple[str, ...]:
    """The feature names ``compute_features`` produces under ``config``, in column order."""
    return (FEATURE_NAMES + (CONTACT_NORMAL_NAMES if config.contact_normals else ())
            + (OBJECT_FEATURE_NAMES if config.object_features else ()))


FEATURE_SETS: dict[str, dict[str, bool]] = {
    "seed": {"contact_normals": False, "object_features": False},
    "seed+cn": {"contact_normals": True, "object_features": False},
    "full": {"contact_normals": True, "object_features": True},
}
"""Named feature sets a model file declares: ``seed`` = seed 001's 19; ``seed+cn`` = 22 with the contact normals
(seed 000 section 5.3.4); ``full`` = 22 + the 14 object features (36)."""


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


def _evenness(part: np.ndarray, whole: np.ndarray) -> np.ndarray:
    """``|1/2 - part / whole|``, 0.5 (worst) where there is nothing to count."""
    out = np.full(part.shape, 0.5)
    ok = whole > 0
    out[ok] = np.abs(0.5 - part[ok] / whole[ok])
    return out


def _plane_features(n: np.ndarray, s: np.ndarray, second: np.ndarray, tol: float) -> np.ndarray:
    """Seed 001 section 3.2 metrics from palm-frame moments: counts n (m,), sums s (m, 3), second moments
    (m, 3, 3). Returns (m, 6): similarity ``|u_i . h|`` for i = 1..3, then the squared difference from ideal."""
    scatter = second - s[:, :, None] * s[:, None, :] / np.maximum(n, 1.0)[:, None, None]
    eigval, eigvec = np.linalg.eigh(scatter)  # ascending
    sv = np.sqrt(np.clip(eigval[:, ::-1], 0.0, None))  # (m, 3) singular values, descending
    similarity = np.abs(eigvec[:, 0, ::-1])  # |u_i . h|, h = palm x
    spread = sv[:, 0] - sv[:, 2]
    ok = (n >= 3) & (spread > tol)
    ideal = (sv[:, :1] - sv) / np.where(ok, spread, 1.0)[:, None]
    diff = (ideal - similarity) ** 2
    return np.concatenate([np.where(ok[:, None], similarity, 0.0), np.where(ok[:, None], diff, 1.0)], axis=1)


def _contact_normals(L: np.ndarray, in_grasp: np.ndarray, k: int, tol: float) -> np.ndarray:
    """Seed 000 section 5.3.4: ``|n . d|`` for d = +x, -x, +z over the first ``k`` grasp points along d.

    ``L`` (m, W, 3) padded palm-frame points, ``in_grasp`` (m, W) which of them are grasp-sphere points.
    """
    m, width = in_grasp.shape
    k = min(k, width)
    out = np.zeros((m, 3))
    rows = np.arange(m)[:, None]
    for col, (axis, sign) in enumerate(((0, 1.0), (0, -1.0), (2, 1.0))):
        along = np.where(in_grasp, sign * L[..., axis], np.inf)
        pick = np.argpartition(along, k - 1, axis=1)[:, :k] if k < width else np.broadcast_to(
            np.arange(width), (m, width))
        w = in_grasp[rows, pick]
        P = L[rows, pick] * w[..., None]
        n = w.sum(axis=1).astype(float)
        mean = P.sum(axis=1) / np.maximum(n, 1.0)[:, None]
        Dc = (P - mean[:, None, :]) * w[..., None]
        eigval, eigvec = np.linalg.eigh(np.matmul(Dc.transpose(0, 2, 1), Dc))
        ok = (n >= 3) & (eigval[:, 1] > tol**2)
        out[:, col] = np.where(ok, np.abs(eigvec[:, axis, 0]), 0.0)
    return out


@functools.cache
def _blas_controller() -> ThreadpoolController:
    """The process's BLAS thread pools, found once (about 1 ms)."""
    return ThreadpoolController()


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
) -> np.ndarray:
    """Features of M candidate palm poses over one world-frame cloud.

    Args:
        cloud: (N, 3) world-frame points [m], or a prebuilt :class:`CloudIndex` (reuse it across calls).
        T_world_palm: (M, 4, 4) palm poses in world.
        hand_geom: the hand's spheres and fingertip extension.
        config: feature settings.
        openings: (M,) finger openings in [0, 1] that set each edge region's fingertip extension;
            None = fully open (the maximum extension, seed 000 section 5.3.1).
        labels: (N,) segment label per cloud point (-1 = support / none), used by the object features only;
            None = the local stand-in (``object_features.py``).

    Returns:
        (M, F) float64 features, F = 19 (22 with contact normals, + 14 object features), columns as
        ``feature_names(config)``.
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
    hood = _Neighbourhoods.search(index, cand, _cell_labels(cand.centres, config.group_cell), hand_geom)
    moments = np.empty((m, 2, 10))  # region, edge: [n, sum p, sum p_i p_j] about the group origin, world axes
    counts = np.empty((m, 7))  # region points above the centre / the hand / below the hand; edge ditto; grasp
    contact = np.empty((m, 3)) if config.contact_normals else None
    tests = _tests(cand, hood.origins[hood.labels], hand_geom)

    def run(blocks: list[tuple[np.ndarray, np.ndarray]]) -> None:
        work = _Workspace()
        for groups, rows in blocks:
            _block_moments(groups, rows, hood, tests, cand, hand_geom, config, moments, counts, contact, work)

    blocks = _blocks(hood, config, m)
    workers = min(config.workers, len(blocks))
    # Many small matmuls and 3x3 eigh: BLAS threads only add synchronisation (10x slower on a busy machine).
    with _blas_controller().limit(limits=1, user_api="blas"):
        if workers == 1:
            run(blocks)
        else:  # the blocks write disjoint rows; numpy and BLAS release the GIL
            with ThreadPoolExecutor(workers) as pool:
                list(pool.map(run, [blocks[i::workers] for i in range(workers)]))
        features = _features(moments, counts, contact, R, config.degenerate_tol)
    if not config.object_features:
        return features
    if labels is not None and np.asarray(labels).shape != (len(index),):
        raise SelectionError(f"labels must have one entry per cloud point ({len(index)}), "
                             f"got shape {np.asarray(labels).shape}")
    obj = object_features(index.points, labels, T, openings if openings is not None else np.zeros(m),
                          grasp.extension, region.radius, config.aperture_open, config.degenerate_tol)
    return np.concatenate([features, obj], axis=1)


def _features(moments: np.ndarray, counts: np.ndarray, contact: np.ndarray | None, R: np.ndarray,
              tol: float) -> np.ndarray:
    """The (M, F) features from the region and edge moments (M, 2, 10), the counts (M, 7), the contact normals
    (M, 3) or None, and the palm axes R (M, 3, 3)."""
    n_region, n_edge = moments[:, 0, 0], moments[:, 1, 0]
    features = [
        np.stack([
            n_region,
            counts[:, 6],
            n_edge,
            _evenness(counts[:, 0], n_region),
            _evenness(counts[:, 1], counts[:, 1] + counts[:, 2]),
            _evenness(counts[:, 3], n_edge),
            _evenness(counts[:, 4], counts[:, 4] + counts[:, 5]),
        ], axis=1),
    ]
    Rt = R.transpose(0, 2, 1)
    for which in (0, 1):
        mom = moments[:, which]
        s_palm = np.einsum("mji,mj->mi", R, mom[:, 1:4])
        second_palm = np.matmul(np.matmul(Rt, mom[:, _SYM]), R)
        features.append(_plane_features(mom[:, 0], s_palm, second_palm, tol))
    if contact is not None:
        features.append(contact)
    return np.concatenate(features, axis=1)


@dataclass(frozen=True)
class _Candidates:
    """Per-candidate geometry in world: R (M, 3, 3) palm axes, region and grasp centres (M, 3) [m], and the
    edge limit (M,) [m]: region points whose palm-frame z about the region centre is below it are edge points."""

    R: np.ndarray
    centres: np.ndarray
    grasp_centres: np.ndarray
    edge_limit: np.ndarray


@dataclass(frozen=True)
class _Neighbourhoods:
    """The cloud about each of G groups of candidates, flat: group g owns columns ``first[g]:first[g] + width[g]``
    of ``X`` (rows of ``mono``), its ``lens[g]`` points then padding points that fail every test, ``width[g]``
    a whole number of 64-bit words; the last column is one more padding point.

    Attributes:
        origins: (G, 3) group origins in world [m] (the mean region centre of the group's candidates).
        labels: (M,) the group of each candidate.  members: per group, its candidate rows.
        lens, width, first: (G,) neighbourhood sizes, padded sizes and offsets.
        X: (5, K + 1) ``[p, |p|^2, 1]`` of each point p [m] relative to its group origin.
        monoT: (10, K + 1) ``[1, p, p_i p_j]`` (i <= j) of the same points (zeros for padding).
    """

    origins: np.ndarray
    labels: np.ndarray
    members: list[np.ndarray]
    lens: np.ndarray
    width: np.ndarray
    first: np.ndarray
    X: np.ndarray
    monoT: np.ndarray

    @classmethod
    def search(cls, index: CloudIndex, cand: _Candidates, labels: np.ndarray,
               hand_geom: HandGeometry) -> "_Neighbourhoods":
        """One ball per group (labels (M,) in 0..G-1) that holds its candidates' region (and grasp) spheres."""
        region, grasp = hand_geom.region_sphere, hand_geom.grasp_sphere
        by_group = np.argsort(labels, kind="stable")
        n_group = np.bincount(labels)
        starts = np.cumsum(n_group) - n_group
        origins = np.add.reduceat(cand.centres[by_group], starts) / n_group[:, None]  # (G, 3)
        reach = np.linalg.norm(cand.centres - origins[labels], axis=1) + region.radius
        if not hand_geom.grasp_inside_region:
            reach = np.maximum(reach, np.linalg.norm(cand.grasp_centres - origins[labels], axis=1) + grasp.radius)
        radii = np.maximum.reduceat(reach[by_group], starts) + _MARGIN
        pos, lens = index.balls(origins, radii)
        width = _padded_width(lens)
        first = np.cumsum(width) - width
        total = int(width.sum())
        # Column c of the padded layout holds point `slot` of group `group`, or padding past the group's points.
        group = np.repeat(np.arange(len(lens) + 1), np.append(width, 1))
        slot = np.arange(total + 1) - np.append(first, total)[group]
        real = slot < np.append(lens, 0)[group]
        src = np.where(real, np.append(np.cumsum(lens) - lens, 0)[group] + slot, 0)
        point = np.take(np.append(pos, 0), src)
        xyz = index.sorted_xyz if len(index) else np.zeros((3, 1))
        X = np.empty((5, total + 1))
        o = np.append(origins, np.zeros((1, 3)), axis=0)
        for axis in range(3):
            np.subtract(np.take(xyz[axis], point), np.take(o[:, axis], group), out=X[axis])
        X[:3] *= real
        np.einsum("ik,ik->k", X[:3], X[:3], out=X[3])
        X[3, ~real] = _FAR
        X[4] = 1.0
        monoT = np.empty((10, total + 1))
        monoT[0] = real
        monoT[1:4] = X[:3]
        for row, (i, j) in enumerate(zip(_SECOND_I, _SECOND_J), start=4):
            np.multiply(X[i], X[j], out=monoT[row])
        return cls(origins=origins, labels=labels, members=np.split(by_group, starts[1:]), lens=lens,
                   width=width, first=first, X=X, monoT=monoT)


def _blocks(hood: _Neighbourhoods, config: FeatureConfig, m: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Units (a group and at most ``chunk`` of its candidates) packed into blocks of similar neighbourhood size
    and height, each at most ``block_pairs`` padded (candidate, point) pairs (or one unit) with at most 25 %
    padding. A block is its units' groups (b,) and candidate rows (b, height), padded with ``m``."""
    units = [(int(g), rows[i:i + config.chunk]) for g in np.argsort(hood.lens, kind="stable")
             for rows in (hood.members[g],) for i in range(0, len(rows), config.chunk)]
    packed: list[list[tuple[int, np.ndarray]]] = []
    block: list[tuple[int, np.ndarray]] = []
    width = height = used = 0
    for g, rows in units:
        k = int(hood.width[g])
        w, h, u = max(width, k), max(height, len(rows)), used + k * len(rows)
        padded = (len(block) + 1) * w * h
        if block and (padded > config.block_pairs or padded > 1.25 * u):
            packed.append(block)
            block, w, h, u = [], k, len(rows), k * len(rows)
        block.append((g, rows))
        width, height, used = w, h, u
    packed.append(block)
    blocks = []
    for block in packed:
        rows = np.full((len(block), max(len(r) for _, r in block)), m, dtype=np.intp)
        for u, (_, r) in enumerate(block):
            rows[u, :len(r)] = r
        blocks.append((np.array([g for g, _ in block]), rows))
    return blocks


def _tests(cand: _Candidates, origins: np.ndarray, hand_geom: HandGeometry) -> np.ndarray:
    """(M + 1, 4, 5): per candidate, four linear functions of a point's ``[p, |p|^2, 1]`` (p relative to the
    candidate's group origin, (M, 3) ``origins``) whose signs are its tests: region ``r^2 - |p - c|^2 >= 0``, edge
    ``(p - c) . z - edge_limit < 0``, height ``(p - c) . y`` (against 0 and +-hand_half_height), grasp like region.
    Row M is a padding candidate that has no region and no grasp point."""
    m = len(origins)
    c, gc = cand.centres - origins, cand.grasp_centres - origins
    y_axis, z_axis = cand.R[:, :, 1], cand.R[:, :, 2]
    W = np.zeros((m + 1, 4, 5))
    W[:m, 0, :3] = 2.0 * c
    W[:m, 0, 3] = -1.0
    W[:m, 0, 4] = hand_geom.region_sphere.radius**2 - np.einsum("mi,mi->m", c, c)
    W[:m, 1, :3] = z_axis
    W[:m, 1, 4] = -np.einsum("mi,mi->m", c, z_axis) - cand.edge_limit
    W[:m, 2, :3] = y_axis
    W[:m, 2, 4] = -np.einsum("mi,mi->m", c, y_axis)
    W[:m, 3, :3] = 2.0 * gc
    W[:m, 3, 3] = -1.0
    W[:m, 3, 4] = hand_geom.grasp_sphere.radius**2 - np.einsum("mi,mi->m", gc, gc)
    W[m, (0, 3), 4] = -1.0
    return W


class _Workspace:
    """Scratch arrays reused by the blocks of one call (fresh multi-MB arrays per block cost page faults)."""

    def __init__(self) -> None:
        self._buffers: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype: type = np.float64) -> np.ndarray:
        """An uninitialised C-contiguous array of ``shape`` backed by the buffer ``name``."""
        size = int(np.prod(shape))
        buf = self._buffers.get(name)
        if buf is None or buf.size < size or buf.dtype != dtype:
            buf = self._buffers[name] = np.empty(max(size, 1), dtype=dtype)
        return buf[:size].reshape(shape)


def _padded_width(k: np.ndarray) -> np.ndarray:
    """Neighbourhood sizes padded to multiples of 64 (whole 64-bit words of packed flags), at least 64."""
    return np.maximum(64, -(-k // 64) * 64)


def _block_moments(groups: np.ndarray, rows: np.ndarray, hood: _Neighbourhoods, tests: np.ndarray,
                   cand: _Candidates, hand_geom: HandGeometry, config: FeatureConfig, moments: np.ndarray,
                   counts: np.ndarray, contact: np.ndarray | None, work: _Workspace) -> None:
    """Region and edge moments, the counts and (optionally) the contact normals of one block: units' groups (b,)
    and candidate rows (b, height) padded with M, written into the candidates' rows of ``moments`` (M, 2, 10),
    ``counts`` (M, 7) and ``contact`` (M, 3)."""
    b, height = rows.shape
    width = int(hood.width[groups].max())
    hh = hand_geom.hand_half_height
    real = rows < len(tests) - 1
    sel = rows[real]

    if b == 1:  # one group: its columns as they are
        first = int(hood.first[groups[0]])
        X = hood.X[None, :, first:first + width]
        mono = hood.monoT[:, first:first + width].T[None]  # (1, width, 10), a view
    else:
        slots = np.arange(width)
        point_cols = np.where(slots < hood.width[groups][:, None], hood.first[groups][:, None] + slots,
                              hood.X.shape[1] - 1)  # (b, width), padding -> the padding point
        X = np.take(hood.X, point_cols, axis=1).transpose(1, 0, 2)  # (b, 5, width)
        mono = np.take(hood.monoT, point_cols, axis=1).transpose(1, 2, 0)  # (b, width, 10)
    W = np.take(tests, rows, axis=0).transpose(0, 2, 1, 3).reshape(b, 4 * height, 5)
    V = np.matmul(W, X, out=work.get("V", (b, 4 * height, width))).reshape(b, 4, height, width)

    in_region = np.greater_equal(V[:, 0], 0.0, out=work.get("in_region", (b, height, width), np.bool_))
    in_edge = np.less(V[:, 1], 0.0, out=work.get("in_edge", (b, height, width), np.bool_))
    in_edge &= in_region
    # Counts: popcounts of ANDs of the tests' packed bits.
    tmp = work.get("tmp", (b, height, width), np.bool_)
    bits = [np.packbits(in_region, axis=-1), np.packbits(in_edge, axis=-1)]
    for op, column, level in ((np.greater, 2, 0.0), (np.greater, 2, hh), (np.less, 2, -hh),
                              (np.greater_equal, 3, 0.0)):
        bits.append(np.packbits(op(V[:, column], level, out=tmp), axis=-1))
    region_bits, edge_bits, centre_bits, above_bits, below_bits, grasp_bits = bits
    flags = np.empty((7,) + region_bits.shape, dtype=np.uint8)
    for i, side in enumerate((centre_bits, above_bits, below_bits)):
        np.bitwise_and(side, region_bits, out=flags[i])
        np.bitwise_and(side, edge_bits, out=flags[3 + i])
    if hand_geom.grasp_inside_region:  # grasp points are region points (rounding on a shared boundary)
        np.bitwise_and(grasp_bits, region_bits, out=flags[6])
    else:
        flags[6] = grasp_bits
    counts[sel] = np.bitwise_count(flags.view(np.uint64)).sum(axis=-1, dtype=np.int64)[:, real].T

    # One matmul of the 0/1 masks with the points' [1, p, p_i p_j] gives every moment.
    masks = work.get("masks", (b, 2, height, width))
    masks[:, 0] = in_region
    masks[:, 1] = in_edge
    mom = np.matmul(masks.reshape(b, 2 * height, width), mono).reshape(b, 2, height, 10)
    moments[sel] = mom.transpose(0, 2, 1, 3)[real]
    if contact is not None:
        unit_of = np.nonzero(real)[0]
        c = 0.5 * tests[sel, 0, :3]  # region centres relative to the group origin
        P = X[unit_of, :3, :].transpose(0, 2, 1) - c[:, None, :]  # (m, width, 3) about the region centre
        L = np.matmul(P, cand.R[sel])  # palm frame
        in_grasp = (V[:, 3] >= 0.0) & in_region
        contact[sel] = _contact_normals(L, in_grasp[real], config.contact_points, config.degenerate_tol)
