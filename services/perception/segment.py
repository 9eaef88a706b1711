"""Object segments: the points above the support plane, grouped by connected components on a voxel grid, then
split where touching objects meet (issue #28 item 6).

**Coarse stage.** Occupied voxels of pitch ``SegmentConfig.voxel`` (1.5 cm) that touch by a face, an edge or a
corner form one segment, so anything closer than about 3 cm joins: in clutter one segment often holds two objects.

**Split stage** (``SplitConfig``; it needs the camera the cloud came from, ``SensorView``). Within each coarse
segment of at least two pieces' worth of points:

1. *Neighbourhood graph* over the organised image: two points are neighbours when their pixels lie within
   ``window`` pixels of each other and the points within ``radius`` in 3-D (a depth step cuts the edge).
2. *Normals*: PCA of each point's neighbours, refined once with the neighbours weighted by how well their normals
   agree (so that a normal near a crease leans to its own face), turned towards the camera.
3. *Affinity* of an edge: 1 on a flat or convex join, exp(-(c / concavity_scale)^2) for its concavity c (the two
   normals turning towards each other along the edge, and either centroid rising above the other's tangent plane,
   per unit length). Two objects meet in a concave crease or a step; an object's own edges are convex.
4. *Cuts*: each connected piece of the graph is cut in two by a normalized cut (Shi and Malik's spectral
   relaxation: the Fiedler vector by inverse iteration on the graph coarsened to cells, the points of a ``block``
   x ``block``-pixel square joined by convex edges; then the sweep cut of least ncut). A cut is kept when it is
   cheap (ncut < ``max_ncut``), when the edges it cuts are concave on average (mean affinity <
   ``max_cut_affinity``) and when both sides are convex bodies away from the cut (at most ``max_concave_share``
   of their own edges concave: the inside of a bowl or a cup is concave all over, the crease between two objects
   is a line). Kept cuts are cut again, ``max_depth`` levels deep.
5. *Gaps*: pieces with no edge between them (a gap wider than ``radius``) but within ``link`` of each other are
   kept apart only when the camera saw into the gap (more mid-points of their close pairs seen than hidden behind
   something nearer; a mid-point on a pixel without a return counts as neither) and both are convex; a gap hidden
   behind an object keeps them together, as the coarse stage did. Pieces cut apart stay apart. Pieces of fewer
   than ``min_part`` points join a neighbour (the nearest, or the largest of their coarse segment when none is
   near).

Cost: linear in the object points (1000-2400 in a six-object clutter frame) plus one banded Cholesky factor a
cut tried; the loops are compiled with numba (cached; the first call of a fresh checkout compiles them). The defaults were tuned on seeded simulated SwissRanger frames (176 x
144, 4 mm noise, objects at about 1.1 m): touching pairs of boxes and cylinders and single boxes, cylinders,
bowls, cups, rings and L-bars (tests/test_perception_touching.py has some of them). They favour keeping one object
whole over splitting two: what the split cannot see, it leaves joined. Flush faces (two boxes of one height side
by side, fronts in one plane) and a contact plane seen edge on show no crease; a bowl or a cup is never cut from
what touches it (its inside is concave); a gap seen only through dropped pixels counts as unseen. A frame without
a view keeps the coarse segments.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from .cloud import validate_intrinsics, validate_pose
from .errors import ConfigError, InvalidDepthError
from .plane import Plane

__all__ = [
    "Segment",
    "SegmentConfig",
    "SensorView",
    "SplitConfig",
    "connected_voxels",
    "describe_segment",
    "segment_objects",
    "split_touching",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SplitConfig:
    """Splitting touching objects apart (module docstring, split stage). Lengths in metres.

    Attributes:
        enabled: False keeps the coarse segments.
        window: neighbour search half-width in the image [px] (2: +-1.1 cm at 1 m on the SwissRanger).
        radius: neighbours lie within this distance [m]; normals are fitted over them (about 20 points at 1 m).
        sharpen: scale of the normal refinement's weights exp(-(1 - |n_i . n_j|) / sharpen); 0 skips it.
        concavity_scale: an edge of concavity c has affinity exp(-(c / concavity_scale)^2).
        concave_affinity: edges of lower affinity count as concave (for ``max_concave_share``).
        max_cut_affinity: a cut is kept only when the mean affinity of the edges it cuts is below this.
        max_ncut: ... and when its normalized cut is below this.
        max_concave_share: ... and when at most this share of each side's own edges is concave.
        min_part: fewest points a piece may have (smaller ones join a neighbour; ``SegmentConfig.min_points``
            when that is larger).
        link: pieces with no edge between them but points within this distance [m] are tested for a seen gap.
        occlusion_margin: a gap's mid-point is hidden when the camera saw something this much nearer [m] (2.5
            sigma of the SwissRanger's noise).
        block: the cut is computed on cells within squares of block x block pixels [px].
        iterations: inverse-iteration steps towards the Fiedler vector.
        max_depth: a segment is cut at most this many times in a row (up to 2**max_depth pieces).
    """

    enabled: bool = True
    window: int = 2
    radius: float = 0.015
    sharpen: float = 0.15
    concavity_scale: float = 0.25
    concave_affinity: float = 0.5
    max_cut_affinity: float = 0.2
    max_ncut: float = 0.08
    max_concave_share: float = 0.25
    min_part: int = 30
    link: float = 0.03
    occlusion_margin: float = 0.01
    block: int = 2
    iterations: int = 8
    max_depth: int = 3

    def __post_init__(self) -> None:
        if not (1 <= self.window <= 10 and 1 <= self.block <= 8 and 1 <= self.iterations <= 200
                and 0 <= self.max_depth <= 8 and self.min_part >= 1):
            raise ConfigError(f"need window in [1, 10] px, block in [1, 8] px, iterations in [1, 200], max_depth "
                              f"in [0, 8] and min_part >= 1, got {self}")
        if not (0.002 <= self.radius <= 0.1 and self.radius <= self.link <= 0.2 and 0.0 <= self.occlusion_margin
                <= 0.1):
            raise ConfigError(f"need radius in [0.002, 0.1] m, link in [radius, 0.2] m and occlusion_margin in "
                              f"[0, 0.1] m, got {self}")
        shares = (self.concave_affinity, self.max_cut_affinity, self.max_concave_share)
        if not (0.0 <= self.sharpen <= 10.0 and 0.0 < self.concavity_scale <= 10.0 and 0.0 < self.max_ncut <= 2.0
                and all(0.0 <= s <= 1.0 for s in shares)):
            raise ConfigError(f"need sharpen in [0, 10], concavity_scale in (0, 10], max_ncut in (0, 2] and "
                              f"affinities and shares in [0, 1], got {self}")


@dataclass(frozen=True)
class SegmentConfig:
    """Segmentation settings.

    Attributes:
        plane_margin: points less than this above the support plane (or below it) are support [m].
        voxel: grid pitch for connectivity [m]; occupied voxels touching by a face, edge or corner connect.
        min_points: segments with fewer points are dropped as noise.
        max_height: points higher than this above the plane are ignored [m] (lamps, the robot's own arm).
        split: splitting touching objects apart (``SplitConfig``).
    """

    plane_margin: float = 0.01
    voxel: float = 0.015
    min_points: int = 30
    max_height: float = 1.0
    split: SplitConfig = SplitConfig()

    def __post_init__(self) -> None:
        if not (0.0 <= self.plane_margin < self.max_height) or not (0.001 <= self.voxel <= 0.2):
            raise ConfigError(f"need 0 <= plane_margin < max_height and voxel in [0.001, 0.2] m, got {self}")
        if self.min_points < 1:
            raise ConfigError(f"min_points must be positive, got {self.min_points}")


@dataclass(frozen=True)
class SensorView:
    """The camera a cloud was taken with: K (3, 3) pinhole intrinsics, T_world_camera (4, 4), the (u, v) pixel of
    every point (N, 2) int and the image size (H, W). The split stage looks along its rays."""

    K: np.ndarray
    T_world_camera: np.ndarray
    pixels: np.ndarray
    image_shape: tuple[int, int]

    def __post_init__(self) -> None:
        h, w = (int(s) for s in self.image_shape)
        pixels = np.asarray(self.pixels)
        if pixels.ndim != 2 or pixels.shape[1] != 2 or not np.issubdtype(pixels.dtype, np.integer):
            raise InvalidDepthError(f"pixels must be an (N, 2) integer array, got {pixels.dtype} {pixels.shape}")
        if pixels.size and ((pixels.min(axis=0) < 0).any() or (pixels.max(axis=0) >= (w, h)).any()):
            raise InvalidDepthError(f"pixels must lie in the {w} x {h} image")
        object.__setattr__(self, "K", validate_intrinsics(self.K, (h, w)))
        object.__setattr__(self, "T_world_camera", validate_pose(self.T_world_camera))
        object.__setattr__(self, "pixels", pixels.astype(np.int64))
        object.__setattr__(self, "image_shape", (h, w))
@dataclass(frozen=True)
class Segment:
    """One object segment (world frame).

    Attributes:
        id: index of the segment in the scene, 0.. in decreasing size.
        indices: (M,) int64 indices of its points in the scene cloud.
        centroid: (3,) mean of its points [m].
        axes: (3, 3) principal axes as columns, by decreasing variance (seed 002 sec. II-B).
        eigenvalues: (3,) variances along ``axes`` [m^2], descending.
        extent: (3,) max - min of the points projected on each axis [m].
        top: greatest height of its points above the support plane [m] (98th percentile, robust to noise).
    """

    id: int
    indices: np.ndarray
    centroid: np.ndarray
    axes: np.ndarray
    eigenvalues: np.ndarray
    extent: np.ndarray
    top: float

    @property
    def n_points(self) -> int:
        return int(self.indices.shape[0])


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def describe_segment(seg_id: int, indices: np.ndarray, p_world: np.ndarray, heights: np.ndarray) -> Segment:
    """Centroid, PCA axes/eigenvalues (descending), extent and top of the points ``p_world[indices]``."""
    pts = p_world[indices].astype(np.float64)
    centroid = pts.mean(axis=0)
    centred = pts - centroid
    evals, evecs = np.linalg.eigh(centred.T @ centred / max(len(pts), 1))
    order = np.argsort(evals)[::-1]
    evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
    proj = centred @ evecs
    extent = proj.max(axis=0) - proj.min(axis=0)
    top = float(np.percentile(heights[indices], 98.0))
    return Segment(
        seg_id,
        _readonly(np.asarray(indices, dtype=np.int64)),
        _readonly(centroid),
        _readonly(evecs),
        _readonly(evals),
        _readonly(extent),
        top,
    )


_FORWARD = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1) if (dx, dy, dz) > (0, 0, 0)],
    dtype=np.int64,
)  # 13 offsets: each neighbour pair once


def connected_voxels(p: np.ndarray, voxel: float) -> np.ndarray:
    """(N, 3) points -> (N,) int64 component label (0..C-1) of 26-connected occupied voxels of pitch ``voxel``."""
    ijk = np.floor(p / voxel).astype(np.int64)
    ijk -= ijk.min(axis=0) - 1
    dims = ijk.max(axis=0) + 2
    keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    uniq, point_voxel = np.unique(keys, return_inverse=True)
    n_vox = uniq.shape[0]
    vox = np.stack(np.unravel_index(uniq, tuple(dims)), axis=1)
    src, dst = [], []
    for off in _FORWARD:
        nk = ((vox[:, 0] + off[0]) * dims[1] + vox[:, 1] + off[1]) * dims[2] + vox[:, 2] + off[2]
        pos = np.minimum(np.searchsorted(uniq, nk), n_vox - 1)
        hit = uniq[pos] == nk
        src.append(np.nonzero(hit)[0])
        dst.append(pos[hit])
    a, b = np.concatenate(src), np.concatenate(dst)
    label = np.arange(n_vox)
    # min-label propagation with pointer jumping: converges in a few rounds on compact objects
    while True:
        m = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, m)
        np.minimum.at(new, b, m)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    _, comp = np.unique(label, return_inverse=True)
    return comp[point_voxel]


# ------------------------------------------------------------------------------------------------ split stage


@numba.njit(cache=True, nogil=True)
def _window_pairs(img: np.ndarray, uv: np.ndarray, group: np.ndarray, p: np.ndarray, window: int,
                  max_dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover (compiled)
    """Pairs (i, j, distance [m]) of points p (M, 3) of one ``group`` (M,) whose pixels uv (M, 2) are at most
    ``window`` apart and whose distance is at most ``max_dist``, each pair once (img: the point index at each
    pixel, -1 for none, padded by ``window``). Shapes (E,)."""
    m = uv.shape[0]
    cap = m * (2 * window * window + 2 * window)
    ii = np.empty(cap, dtype=np.int64)
    jj = np.empty(cap, dtype=np.int64)
    dd = np.empty(cap)
    e = 0
    for a in range(m):
        u0, v0 = uv[a, 0] + window, uv[a, 1] + window
        for dv in range(window + 1):
            for du in range(-window, window + 1):
                if dv == 0 and du <= 0:
                    continue
                b = img[v0 + dv, u0 + du]
                if b < 0 or group[b] != group[a]:
                    continue
                d = np.sqrt((p[b, 0] - p[a, 0]) ** 2 + (p[b, 1] - p[a, 1]) ** 2 + (p[b, 2] - p[a, 2]) ** 2)
                if d <= max_dist:
                    ii[e], jj[e], dd[e] = a, b, d
                    e += 1
    return ii[:e], jj[:e], dd[:e]


@numba.njit(cache=True, nogil=True)
def _neighbour_lists(m: int, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """Edges i-j (E,) over M points as neighbour lists: (start (M + 1,), neighbours (2E,)); point a's neighbours
    are neighbours[start[a]:start[a + 1]]."""
    start = np.zeros(m + 1, dtype=np.int64)
    for e in range(i.size):
        start[i[e] + 1] += 1
        start[j[e] + 1] += 1
    for a in range(m):
        start[a + 1] += start[a]
    fill = start[:-1].copy()
    out = np.empty(2 * i.size, dtype=np.int64)
    for e in range(i.size):
        out[fill[i[e]]] = j[e]
        fill[i[e]] += 1
        out[fill[j[e]]] = i[e]
        fill[j[e]] += 1
    return start, out


@numba.njit(cache=True, nogil=True)
def _local_planes(start: np.ndarray, neighbours: np.ndarray, p: np.ndarray, eye: np.ndarray, normal: np.ndarray,
                  sharpen: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover (compiled)
    """Centroid (M, 3) [m] and unit normal (M, 3), turned towards ``eye`` (3,), of each point with its graph
    neighbours (``_neighbour_lists``). With ``sharpen`` > 0 a neighbour j of i weighs exp(-(1 - |n_i . n_j|) /
    sharpen) (``normal`` (M, 3), a first estimate), else 1; the point itself weighs 1. The normal is the
    covariance's least axis, by power iteration on its adjugate (whose largest axis it is) from the view ray."""
    m = p.shape[0]
    centre = np.empty((m, 3))
    out = np.empty((m, 3))
    for a in range(m):
        s0, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz = 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for t in range(start[a], start[a + 1]):
            b = neighbours[t]
            x, y, z = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
            w = 1.0
            if sharpen > 0.0:
                c = abs(normal[a, 0] * normal[b, 0] + normal[a, 1] * normal[b, 1] + normal[a, 2] * normal[b, 2])
                w = np.exp(-(1.0 - c) / sharpen)
            s0 += w
            sx += w * x
            sy += w * y
            sz += w * z
            sxx += w * x * x
            sxy += w * x * y
            sxz += w * x * z
            syy += w * y * y
            syz += w * y * z
            szz += w * z * z
        mx, my, mz = sx / s0, sy / s0, sz / s0
        cxx, cxy, cxz = sxx / s0 - mx * mx, sxy / s0 - mx * my, sxz / s0 - mx * mz
        cyy, cyz, czz = syy / s0 - my * my, syz / s0 - my * mz, szz / s0 - mz * mz
        # adjugate of the covariance (symmetric)
        axx, axy, axz = cyy * czz - cyz * cyz, cxz * cyz - cxy * czz, cxy * cyz - cxz * cyy
        ayy, ayz, azz = cxx * czz - cxz * cxz, cxy * cxz - cxx * cyz, cxx * cyy - cxy * cxy
        centre[a, 0], centre[a, 1], centre[a, 2] = p[a, 0] + mx, p[a, 1] + my, p[a, 2] + mz
        nx, ny, nz = eye[0] - centre[a, 0], eye[1] - centre[a, 1], eye[2] - centre[a, 2]
        for _ in range(8):
            nx, ny, nz = axx * nx + axy * ny + axz * nz, axy * nx + ayy * ny + ayz * nz, axz * nx + ayz * ny + azz * nz
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            if norm < 1e-300:
                break
            nx, ny, nz = nx / norm, ny / norm, nz / norm
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-300:  # a point alone or a line of points: no plane; face the camera
            nx, ny, nz = eye[0] - centre[a, 0], eye[1] - centre[a, 1], eye[2] - centre[a, 2]
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if nx * (eye[0] - centre[a, 0]) + ny * (eye[1] - centre[a, 1]) + nz * (eye[2] - centre[a, 2]) < 0.0:
            norm = -norm
        out[a, 0], out[a, 1], out[a, 2] = nx / norm, ny / norm, nz / norm
    return centre, out


@numba.njit(cache=True, nogil=True)
def _edge_affinities(centre: np.ndarray, normal: np.ndarray, i: np.ndarray, j: np.ndarray,
                     scale: float) -> np.ndarray:  # pragma: no cover (compiled)
    """(E,) exp(-(c / scale)^2) of each edge's concavity c: the normals turning towards each other along the edge
    and either centroid rising above the other's tangent plane, each per unit of the centroids' distance."""
    out = np.empty(i.size)
    for e in range(i.size):
        a, b = i[e], j[e]
        dx, dy, dz = centre[b, 0] - centre[a, 0], centre[b, 1] - centre[a, 1], centre[b, 2] - centre[a, 2]
        length = max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
        rise_a = normal[a, 0] * dx + normal[a, 1] * dy + normal[a, 2] * dz
        rise_b = -(normal[b, 0] * dx + normal[b, 1] * dy + normal[b, 2] * dz)
        turn = max(rise_a + rise_b, 0.0) / length  # (n_a - n_b) . d > 0: the normals turn towards each other
        rise = max(max(rise_a, rise_b), 0.0) / length
        c2 = turn * turn + rise * rise
        out[e] = np.exp(-c2 / (scale * scale)) if c2 > 0.0 else 1.0
    return out


def _affinities(p: np.ndarray, i: np.ndarray, j: np.ndarray, eye: np.ndarray, cfg: SplitConfig) -> np.ndarray:
    """(E,) affinity in (0, 1] of each edge i-j (E,) between points p (M, 3) (module docstring, steps 2 and 3)."""
    eye = np.asarray(eye, dtype=np.float64)
    start, neighbours = _neighbour_lists(p.shape[0], i, j)
    centre, normal = _local_planes(start, neighbours, p, eye, np.zeros((1, 3)), 0.0)
    if cfg.sharpen > 0.0:
        centre, normal = _local_planes(start, neighbours, p, eye, normal, cfg.sharpen)
    return _edge_affinities(centre, normal, i, j, cfg.concavity_scale)


@numba.njit(cache=True, nogil=True)
def _root(parent: np.ndarray, x: int) -> int:  # pragma: no cover (compiled)
    """Union-find root of x (path halving)."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@numba.njit(cache=True, nogil=True)
def _pieces_and_cells(m: int, i: np.ndarray, j: np.ndarray, w: np.ndarray, square: np.ndarray,
                      concave_below: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """Connected pieces of the graph of edges i-j (E,) over M points, and their cells: the points of one pixel
    square (``square`` (M,)) joined by edges of affinity (``w`` (E,)) at least ``concave_below``. Returns (piece
    (M,) numbered by first point, cell (M,) numbered piece by piece and by first point within a piece, start
    (n_pieces + 1,): piece k holds cells start[k]..start[k + 1] - 1)."""
    piece_root, cell_root = np.arange(m), np.arange(m)
    for e in range(i.size):
        a, b = i[e], j[e]
        ra, rb = _root(piece_root, a), _root(piece_root, b)
        if ra != rb:
            piece_root[max(ra, rb)] = min(ra, rb)
        if square[a] == square[b] and w[e] >= concave_below:
            ra, rb = _root(cell_root, a), _root(cell_root, b)
            if ra != rb:
                cell_root[max(ra, rb)] = min(ra, rb)
    piece, label = np.empty(m, dtype=np.int64), np.full(m, -1, dtype=np.int64)
    n_pieces = 0
    for a in range(m):
        r = _root(piece_root, a)
        if label[r] < 0:
            label[r] = n_pieces
            n_pieces += 1
        piece[a] = label[r]
    start = np.zeros(n_pieces + 1, dtype=np.int64)
    label[:] = -1
    for a in range(m):
        r = _root(cell_root, a)
        if label[r] < 0:
            label[r] = 0
            start[piece[a] + 1] += 1
    for k in range(n_pieces):
        start[k + 1] += start[k]
    following = start[:-1].copy()
    cell = np.empty(m, dtype=np.int64)
    label[:] = -1
    for a in range(m):
        r = _root(cell_root, a)
        if label[r] < 0:
            label[r] = following[piece[a]]
            following[piece[a]] += 1
        cell[a] = label[r]
    return piece, cell, start


@dataclass(frozen=True)
class _CellGraph:
    """The edge graph coarsened to cells: per cell its points, own volume (each point counts 1, each edge inside
    it twice its affinity), centroid (C, 3) [m], internal edge and concave-edge counts; per pair of cells a < b
    with edges between them (by a) the summed affinity, the edge count and the concave count of those edges."""

    points: np.ndarray
    own_volume: np.ndarray
    centre: np.ndarray
    internal: np.ndarray
    internal_concave: np.ndarray
    a: np.ndarray
    b: np.ndarray
    weight: np.ndarray
    count: np.ndarray
    concave: np.ndarray


@numba.njit(cache=True, nogil=True)
def _cell_edges(cell: np.ndarray, n_cells: int, p: np.ndarray, i: np.ndarray, j: np.ndarray, w: np.ndarray,
                concave_below: float) -> tuple:  # pragma: no cover (compiled)
    """``_CellGraph``'s arrays (in its field order) for points p (M, 3) in cells ``cell`` (M,) and edges i-j (E,)
    of affinity w (E,)."""
    points, own = np.zeros(n_cells), np.zeros(n_cells)
    centre = np.zeros((n_cells, 3))
    internal, internal_concave = np.zeros(n_cells), np.zeros(n_cells)
    for a in range(cell.size):
        c = cell[a]
        points[c] += 1.0
        centre[c, 0] += p[a, 0]
        centre[c, 1] += p[a, 1]
        centre[c, 2] += p[a, 2]
    for c in range(n_cells):
        own[c] = points[c]
        centre[c] /= points[c]
    # edges between cells, bucketed by their lower cell, then merged per pair
    per_low = np.zeros(n_cells + 1, dtype=np.int64)
    for e in range(i.size):
        ca, cb = cell[i[e]], cell[j[e]]
        if ca == cb:
            own[ca] += 2.0 * w[e]
            internal[ca] += 1.0
            internal_concave[ca] += 1.0 if w[e] < concave_below else 0.0
        else:
            per_low[min(ca, cb) + 1] += 1
    for c in range(n_cells):
        per_low[c + 1] += per_low[c]
    fill = per_low[:-1].copy()
    high, vals = np.empty(per_low[-1], dtype=np.int64), np.empty(per_low[-1])
    for e in range(i.size):
        ca, cb = cell[i[e]], cell[j[e]]
        if ca != cb:
            lo = min(ca, cb)
            high[fill[lo]], vals[fill[lo]] = max(ca, cb), w[e]
            fill[lo] += 1
    n = per_low[-1]
    ea, eb = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    weight, count, concave = np.zeros(n), np.zeros(n), np.zeros(n)
    mark, slot = np.full(n_cells, -1, dtype=np.int64), np.zeros(n_cells, dtype=np.int64)
    u = 0
    for lo in range(n_cells):
        for t in range(per_low[lo], per_low[lo + 1]):
            hi = high[t]
            if mark[hi] != lo:
                mark[hi], slot[hi] = lo, u
                ea[u], eb[u] = lo, hi
                u += 1
            q = slot[hi]
            weight[q] += vals[t]
            count[q] += 1.0
            concave[q] += 1.0 if vals[t] < concave_below else 0.0
    return points, own, centre, internal, internal_concave, ea[:u], eb[:u], weight[:u], count[:u], concave[:u]


@numba.njit(cache=True, nogil=True)
def _fiedler(band: np.ndarray, vol: np.ndarray, x: np.ndarray, iterations: int) -> np.ndarray:  # pragma: no cover
    """Inverse iteration towards the Fiedler vector: x <- (L + eps D)^-1 D x, kept D-orthogonal to the constant and
    D-normalised. ``band`` (k, b + 1): the positive definite L + eps D by rows, band[i, d] = A[i, i - d] (factored
    in place into its Cholesky factor); vol (k,) = diag(D); x (k,) the start. Returns x (k,)."""
    k, b = band.shape[0], band.shape[1] - 1
    for i in range(k):  # band Cholesky A = L L^T, L in the same layout
        for d in range(min(i, b), -1, -1):
            j = i - d
            s = band[i, d]
            for q in range(max(i - b, 0), j):
                s -= band[i, i - q] * band[j, j - q]
            band[i, d] = np.sqrt(max(s, 1e-300)) if d == 0 else s / band[j, 0]
    total = vol.sum()
    for _ in range(iterations):
        x = x - (vol @ x) / total
        y = vol * x
        for i in range(k):  # L y' = y
            s = y[i]
            for q in range(max(i - b, 0), i):
                s -= band[i, i - q] * y[q]
            y[i] = s / band[i, 0]
        for i in range(k - 1, -1, -1):  # L^T x = y'
            s = y[i]
            for q in range(i + 1, min(k, i + b + 1)):
                s -= band[q, q - i] * y[q]
            y[i] = s / band[i, 0]
        x = y - (vol @ y) / total
        x /= np.sqrt(vol @ (x * x)) + 1e-300
    return x


@numba.njit(cache=True, nogil=True)
def _sweep_cut(cells: np.ndarray, points: np.ndarray, own: np.ndarray, centre: np.ndarray, internal: np.ndarray,
               internal_concave: np.ndarray, ea: np.ndarray, eb: np.ndarray, ew: np.ndarray, en: np.ndarray,
               ec: np.ndarray, local: np.ndarray, iterations: int,
               min_part: int) -> tuple[np.ndarray, float, float, float, float]:  # pragma: no cover (compiled)
    """The least-ncut sweep cut of a piece (sorted cell ids ``cells`` (k,)) along its Fiedler vector: (side (k,)
    bool, ncut (inf when no side would hold ``min_part`` points), mean affinity of the cut edges, concave share of
    each side away from the cut). ``local`` (C,) is scratch, all -1 on entry and on return."""
    k = cells.size
    for t in range(k):
        local[cells[t]] = t
    la, lb = np.empty(ea.size, dtype=np.int64), np.empty(ea.size, dtype=np.int64)
    lw, ln, lc = np.empty(ea.size), np.empty(ea.size), np.empty(ea.size)
    n, band_width = 0, 0
    for e in range(ea.size):
        x, y = local[ea[e]], local[eb[e]]
        if x >= 0 and y >= 0:
            la[n], lb[n], lw[n], ln[n], lc[n] = x, y, ew[e], en[e], ec[e]
            band_width = max(band_width, y - x)
            n += 1
    for t in range(k):
        local[cells[t]] = -1
    degree = np.zeros(k)
    for e in range(n):
        degree[la[e]] += lw[e]
        degree[lb[e]] += lw[e]
    pts = points[cells]
    vol = own[cells] + degree
    band = np.zeros((k, band_width + 1))  # L + 1e-3 D by rows: cells are in pixel order, neighbours close in index
    band[:, 0] = degree + 1e-3 * vol
    for e in range(n):
        band[lb[e], lb[e] - la[e]] = -lw[e]
    # start: the position along the piece's long axis
    c = centre[cells]
    mean_c = (pts @ c) / pts.sum()
    c = c - mean_c
    scatter = (c * pts.reshape(-1, 1)).T @ c
    x = c @ np.linalg.eigh(scatter)[1][:, 2]
    x = _fiedler(band, vol, x, iterations)
    order = np.argsort(x, kind="mergesort")
    rank = np.empty(k, dtype=np.int64)
    rank[order] = np.arange(k)
    cut_w, cut_n = np.zeros(k + 1), np.zeros(k + 1)
    for e in range(n):
        r0, r1 = min(rank[la[e]], rank[lb[e]]), max(rank[la[e]], rank[lb[e]])
        cut_w[r0] += lw[e]
        cut_w[r1] -= lw[e]
        cut_n[r0] += ln[e]
        cut_n[r1] -= ln[e]
    total_vol, total_pts = vol.sum(), pts.sum()
    best, best_ncut = -1, np.inf
    w_run, n_run, vol_a, pts_a = 0.0, 0.0, 0.0, 0.0
    best_w, best_n = 0.0, 0.0
    for t in range(k - 1):
        w_run += cut_w[t]
        n_run += cut_n[t]
        vol_a += vol[order[t]]
        pts_a += pts[order[t]]
        if pts_a < min_part or total_pts - pts_a < min_part:
            continue
        ncut = w_run / vol_a + w_run / max(total_vol - vol_a, 1e-12)
        if ncut < best_ncut:
            best, best_ncut, best_w, best_n = t, ncut, w_run, n_run
    side = np.zeros(k, dtype=np.bool_)
    if best < 0:
        return side, np.inf, 1.0, 1.0, 1.0
    for t in range(best + 1):
        side[order[t]] = True
    # concave shares away from the cut (the crease itself bends the normals of the cells on it)
    border = np.zeros(k, dtype=np.bool_)
    for e in range(n):
        if side[la[e]] != side[lb[e]]:
            border[la[e]] = True
            border[lb[e]] = True
    shares = np.zeros(2)
    for h in range(2):
        want = h == 0
        all_edges, all_concave, core_edges, core_concave = 0.0, 0.0, 0.0, 0.0
        for t in range(k):
            if side[t] == want:
                all_edges += internal[cells[t]]
                all_concave += internal_concave[cells[t]]
                if not border[t]:
                    core_edges += internal[cells[t]]
                    core_concave += internal_concave[cells[t]]
        for e in range(n):
            if side[la[e]] == want and side[lb[e]] == want:
                all_edges += ln[e]
                all_concave += lc[e]
                if not (border[la[e]] or border[lb[e]]):
                    core_edges += ln[e]
                    core_concave += lc[e]
        if core_edges < 0.5 * all_edges:  # a thin side: judge all of it
            core_edges, core_concave = all_edges, all_concave
        shares[h] = core_concave / core_edges if core_edges > 0 else 0.0
    return side, best_ncut, best_w / best_n if best_n > 0 else 0.0, shares[0], shares[1]


def _normalized_cut(g: _CellGraph, cells: np.ndarray, local: np.ndarray, cfg: SplitConfig,
                    min_part: int) -> np.ndarray | None:
    """The kept cut of a piece (sorted cell ids (k,)): (k,) bool side, or None (module docstring, step 4)."""
    if cells.size < 2 or g.points[cells].sum() < 2 * min_part:
        return None
    side, ncut, mean, share_a, share_b = _sweep_cut(cells, g.points, g.own_volume, g.centre, g.internal,
                                                    g.internal_concave, g.a, g.b, g.weight, g.count, g.concave,
                                                    local, cfg.iterations, min_part)
    kept = ncut < cfg.max_ncut and mean < cfg.max_cut_affinity and max(share_a, share_b) <= cfg.max_concave_share
    if np.isfinite(ncut) and log.isEnabledFor(logging.DEBUG):
        log.debug("cut of %d points into %d + %d: ncut %.4f, mean affinity %.3f, concave shares %.3f, %.3f: %s",
                  int(g.points[cells].sum()), int(g.points[cells][side].sum()), int(g.points[cells][~side].sum()),
                  ncut, mean, share_a, share_b, "kept" if kept else "refused")
    return side if kept else None


def _seen_gaps(mid: np.ndarray, p_world: np.ndarray, view: SensorView, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """For gap mid-points (G, 3) [m]: (seen (G,) bool: the camera's ray through it ends no nearer than it less
    ``margin``; hidden (G,) bool: something nearer than that lies on the ray). A ray without a return is neither."""
    T, K = view.T_world_camera, view.K
    h, w = view.image_shape
    p_cam = (mid - T[:3, 3]) @ T[:3, :3]
    z = np.maximum(p_cam[:, 2], 1e-9)
    u = np.rint(p_cam[:, 0] / z * K[0, 0] + K[0, 2]).astype(np.int64)
    v = np.rint(p_cam[:, 1] / z * K[1, 1] + K[1, 2]).astype(np.int64)
    ok = (p_cam[:, 2] > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    img = np.full((h, w), -1, dtype=np.int64)
    img[view.pixels[:, 1], view.pixels[:, 0]] = np.arange(len(view.pixels))
    hit = np.where(ok, img[np.clip(v, 0, h - 1), np.clip(u, 0, w - 1)], -1)
    eye = T[:3, 3]
    r_seen = np.linalg.norm(p_world[np.maximum(hit, 0)].astype(np.float64) - eye, axis=1)
    r_mid = np.linalg.norm(mid - eye, axis=1)
    hidden = (hit >= 0) & (r_seen < r_mid - margin)
    return (hit >= 0) & ~hidden, hidden


def split_touching(p_world: np.ndarray, above: np.ndarray, coarse: np.ndarray, view: SensorView,
                   config: SplitConfig = SplitConfig(), min_part: int | None = None) -> np.ndarray:
    """Split coarse segments where touching objects meet (module docstring, split stage).

    Args:
        p_world: (N, 3) the whole cloud [m] (support included: gaps are looked into); above: (M,) indices of the
            object points; coarse: (M,) their coarse segment 0..; view: the camera of the cloud (N pixels);
        min_part: fewest points of a piece (default ``config.min_part``).

    Returns (M,) int64 labels 0..C-1 (each within one coarse segment). Deterministic.
    """
    min_part = config.min_part if min_part is None else max(int(min_part), 1)
    coarse = np.asarray(coarse, dtype=np.int64)
    big = np.bincount(coarse)[coarse] >= 2 * min_part  # smaller coarse segments cannot hold two pieces
    if not big.all():
        out = coarse.copy()
        if big.any():
            _, dense = np.unique(coarse[big], return_inverse=True)
            inner = split_touching(p_world, above[big], dense, view, config, min_part)
            out[big] = inner + coarse.max() + 1
        return np.unique(out, return_inverse=True)[1]
    p = np.ascontiguousarray(np.asarray(p_world)[above], dtype=np.float64)
    m = len(p)
    uv = np.ascontiguousarray(view.pixels[above])
    eye = view.T_world_camera[:3, 3]
    h, wd = view.image_shape
    img = np.full((h + 2 * config.window, wd + 2 * config.window), -1, dtype=np.int64)
    img[uv[:, 1] + config.window, uv[:, 0] + config.window] = np.arange(m)
    group = np.ascontiguousarray(coarse, dtype=np.int64)
    i, j, dist = _window_pairs(img, uv, group, p, config.window, config.link)
    near = dist <= config.radius
    gi, gj = i[near], j[near]
    w = _affinities(p, gi, gj, eye, config)
    b = config.block
    square = (uv[:, 1] // b) * (-(-view.image_shape[1] // b)) + uv[:, 0] // b
    cc, cell, starts = _pieces_and_cells(m, gi, gj, w, square, config.concave_affinity)
    n_cc, n_cells = starts.size - 1, int(starts[-1])
    g = _CellGraph(*_cell_edges(cell, n_cells, p, gi, gj, w, config.concave_affinity))
    # step 4: cut each piece, recursively
    part_of_cell = np.empty(n_cells, dtype=np.int64)
    part_cc: list[int] = []
    local = np.full(n_cells, -1, dtype=np.int64)
    for k in range(n_cc):
        stack = [(np.arange(starts[k], starts[k + 1]), 0)]
        while stack:
            cells, depth = stack.pop()
            side = _normalized_cut(g, cells, local, config, min_part) if depth < config.max_depth else None
            if side is None:
                part_of_cell[cells] = len(part_cc)
                part_cc.append(k)
            else:
                stack += [(cells[~side], depth + 1), (cells[side], depth + 1)]
    part = part_of_cell[cell]
    part_coarse = coarse[np.unique(part, return_index=True)[1]]
    if np.bincount(part_coarse).max() == 1:  # every coarse segment is one piece: nothing to join
        return part
    return _join_pieces(p, np.asarray(p_world), coarse, part, np.asarray(part_cc), cc, i[~near],
                        j[~near], dist[~near], g, part_of_cell, view, config, min_part)


def _join_pieces(p: np.ndarray, p_world: np.ndarray, coarse: np.ndarray, part: np.ndarray, part_cc: np.ndarray,
                 cc: np.ndarray, i: np.ndarray, j: np.ndarray, dist: np.ndarray, g: _CellGraph,
                 part_of_cell: np.ndarray, view: SensorView, cfg: SplitConfig, min_part: int) -> np.ndarray:
    """Step 5: pieces of one coarse segment with no edge between them are joined unless the camera saw the gap
    between them and both are convex; pieces cut apart stay apart; small pieces join their nearest."""
    n_parts = part_cc.size
    pa, pb = part_of_cell[g.a], part_of_cell[g.b]
    same = pa == pb
    n_concave = (np.bincount(part_of_cell, g.internal_concave, n_parts)
                 + np.bincount(pa[same], g.concave[same], n_parts))
    n_edges = np.bincount(part_of_cell, g.internal, n_parts) + np.bincount(pa[same], g.count[same], n_parts)
    concave = n_concave > cfg.max_concave_share * n_edges
    # gap pairs between pieces of different connected pieces; a piece with none gets its closest points instead
    keep = cc[i] != cc[j]
    i, j, dist = i[keep], j[keep], dist[keep]
    linked = np.zeros(cc.max() + 1, dtype=bool)
    linked[cc[i]] = linked[cc[j]] = True
    extra_i, extra_j, extra_d = [], [], []
    cc_size = np.bincount(cc)
    small = cc_size < min_part
    cc_coarse = np.empty(cc_size.size, dtype=np.int64)
    cc_coarse[cc] = coarse
    for k in np.flatnonzero(~linked):
        mine = np.flatnonzero(cc == k)
        if small[k]:  # a stray bit far from everything: it goes with the largest piece of its coarse segment
            rivals = np.flatnonzero((cc_coarse == cc_coarse[k]) & ~small)
            if rivals.size:
                other = np.flatnonzero(cc == rivals[np.argmax(cc_size[rivals])])[0]
                extra_i.append(mine[:1])
                extra_j.append(np.array([other]))
                extra_d.append(np.array([np.inf]))
            continue
        others = np.flatnonzero((coarse == coarse[mine[0]]) & (cc != k))
        if others.size == 0:
            continue
        d, nn = cKDTree(p[others]).query(p[mine], k=1)
        close = np.argsort(d, kind="stable")[:16]
        extra_i.append(mine[close])
        extra_j.append(others[nn[close]])
        extra_d.append(d[close])
    if extra_i:
        i = np.concatenate([i, *extra_i])
        j = np.concatenate([j, *extra_j])
        dist = np.concatenate([dist, *extra_d])
    forced = small[cc[i]] | small[cc[j]]
    seen, hidden = _seen_gaps((p[i] + p[j]) / 2.0, p_world, view, cfg.occlusion_margin)
    # per pair of pieces: seen and hidden gap counts, closest distance, forced
    lo, hi = np.minimum(part[i], part[j]), np.maximum(part[i], part[j])
    keys, inv = np.unique(lo * n_parts + hi, return_inverse=True)
    n_seen = np.bincount(inv, seen, keys.size)
    n_hidden = np.bincount(inv, hidden, keys.size)
    closest = np.full(keys.size, np.inf)
    np.minimum.at(closest, inv, dist)
    must = np.bincount(inv, forced, keys.size) > 0
    root = list(range(n_parts))
    members = {q: {int(part_cc[q])} for q in range(n_parts)}  # connected pieces each group holds

    def find(q: int) -> int:
        while root[q] != q:
            root[q] = root[root[q]]
            q = root[q]
        return q

    for e in np.lexsort((keys, closest, ~must)):  # forced joins first, then by closeness
        qa, qb = int(keys[e] // n_parts), int(keys[e] % n_parts)
        ra, rb = find(qa), find(qb)
        if ra == rb:
            continue
        apart = n_seen[e] > n_hidden[e] and not (concave[qa] or concave[qb])
        if log.isEnabledFor(logging.DEBUG):
            log.debug("gap %.3f m between pieces %d and %d: %d seen, %d hidden mid-points, concave %s, forced %s",
                      closest[e], qa, qb, int(n_seen[e]), int(n_hidden[e]), (bool(concave[qa]), bool(concave[qb])),
                      bool(must[e]))
        if not must[e] and (apart or members[ra] & members[rb]):
            continue
        root[rb] = ra
        members[ra] |= members.pop(rb)
    group = np.array([find(q) for q in range(n_parts)])[part]
    size = np.bincount(group, minlength=n_parts)
    for q in np.flatnonzero((size > 0) & (size < min_part)):  # still small (a stray bit far from the rest)
        mine = np.flatnonzero(group == q)
        others = np.flatnonzero((coarse == coarse[mine[0]]) & (group != q))
        if others.size:
            group[mine] = group[others[cKDTree(p[others]).query(p[mine], k=1)[1].min()]]
    return np.unique(group, return_inverse=True)[1]


def segment_objects(
    p_world: np.ndarray, plane: Plane, config: SegmentConfig = SegmentConfig(), view: SensorView | None = None
) -> tuple[np.ndarray, tuple[Segment, ...], np.ndarray]:
    """Split the points above the support plane into object segments (module docstring: coarse stage, then the
    split stage when ``view`` is given and ``config.split.enabled``).

    Returns (point_segment (N,) int32 with -1 for support/noise/ignored points, segments ordered by decreasing
    size with ids 0.., heights (N,) float64 above the plane [m]).
    """
    heights = plane.height(np.asarray(p_world, dtype=np.float64))
    point_segment = np.full(p_world.shape[0], -1, dtype=np.int32)
    above = np.nonzero((heights > config.plane_margin) & (heights < config.max_height))[0]
    segments: list[Segment] = []
    if view is not None and view.pixels.shape[0] != p_world.shape[0]:
        raise InvalidDepthError(f"the view has {view.pixels.shape[0]} pixels for {p_world.shape[0]} points")
    if above.size:
        comp = connected_voxels(p_world[above].astype(np.float64), config.voxel)
        if view is not None and config.split.enabled:
            comp = split_touching(p_world, above, comp, view, config.split, max(config.split.min_part,
                                                                                 config.min_points))
        counts = np.bincount(comp)
        keep = np.nonzero(counts >= config.min_points)[0]
        keep = keep[np.argsort(-counts[keep], kind="stable")]
        order = np.argsort(comp, kind="stable")
        starts = np.concatenate(([0], np.cumsum(counts)))
        for seg_id, c in enumerate(keep):
            idx = np.sort(above[order[starts[c] : starts[c + 1]]])
            point_segment[idx] = seg_id
            segments.append(describe_segment(seg_id, idx, p_world, heights))
    point_segment.setflags(write=False)
    heights.setflags(write=False)
    return point_segment, tuple(segments), heights
