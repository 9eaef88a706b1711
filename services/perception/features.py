"""Grasp-point features (seed 000 chapter 3: features of image patches and of the 3-D cloud).

Every object point gets one row. Its neighbourhoods are square patches of the depth image centred on its
pixel (half-widths ``FeatureConfig.patch_half_widths``), restricted to points of its own segment, so that each
patch is also a local 3-D neighbourhood on the object; sums over patches come from integral images, so the cost
is linear in the number of pixels whatever the patch size.

Per scale (8): share of the patch on the segment, linearity, planarity and curvature from the local PCA
eigenvalues, |normal_z|, spread (sqrt of the largest eigenvalue) [m], mean height of the neighbours above the
point [m], horizontal offset of their mean [m].
Per point (11): depth gradient relative to depth, depth edge (largest jump to a neighbour) [m], distance to the
segment boundary [m], height above the support [m], gap to the segment top [m], relative height, segment top [m],
segment horizontal extents (major, minor) [m], horizontal distance to the segment centroid [m] and that
distance over half the major extent.
Shape (``FeatureConfig.shape``, 10): what a closing hand meets at the point. Chords: the segment's extent [m]
through the point along a horizontal closing direction, over the segment points in a slab (``chord_slab``)
through the point across that direction, for the segment's major and minor horizontal axes and the two
diagonals (major, minor, narrowest, widest); offsets of the point from the centroid along the major and minor
axes [m] and as shares of the half extents; the local top (highest segment point within ``column_radius``
horizontally, above the support) [m] and the point's depth below it [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cloud import Cloud
from .errors import ConfigError
from .segment import Segment

__all__ = ["FEATURE_NAMES", "FeatureConfig", "chords", "column_tops", "grasp_point_features"]

_PER_SCALE = ("share", "linearity", "planarity", "curvature", "normal_z", "spread", "rise", "offset_xy")
_PER_POINT = (
    "depth_gradient",
    "depth_edge",
    "boundary_distance",
    "height",
    "top_gap",
    "relative_height",
    "segment_top",
    "segment_extent_major",
    "segment_extent_minor",
    "radial_distance",
    "radial_ratio",
)
_SHAPE = (
    "chord_major",
    "chord_minor",
    "chord_narrowest",
    "chord_widest",
    "offset_major",
    "offset_minor",
    "offset_major_ratio",
    "offset_minor_ratio",
    "column_top",
    "column_depth",
)


@dataclass(frozen=True)
class FeatureConfig:
    """Feature settings: patch half-widths [px] (3, 7, 15 and 31 px patches: about 1.5, 3.5, 7.5 and 15 cm at
    1 m for the SwissRanger; the last is the hand's scale), the depth-edge cap [m], the boundary-distance cap
    [px]; ``shape``: the shape features (module docstring), with the chord slab's half-width [m] (bins of this
    width, the point's bin and its two neighbours) and the local-top radius [m]."""

    patch_half_widths: tuple[int, ...] = (1, 3, 7)
    edge_cap: float = 0.1
    boundary_cap: int = 8
    shape: bool = False
    chord_slab: float = 0.01
    column_radius: float = 0.02

    def __post_init__(self) -> None:
        if not self.patch_half_widths or any(w < 1 or w > 50 for w in self.patch_half_widths):
            raise ConfigError(f"patch half-widths must be in [1, 50] px, got {self.patch_half_widths}")
        if self.edge_cap <= 0.0 or self.boundary_cap < 1:
            raise ConfigError(f"edge_cap must be positive and boundary_cap >= 1, got {self}")
        if not (0.001 <= self.chord_slab <= 0.1) or not (0.001 <= self.column_radius <= 0.2):
            raise ConfigError(f"chord_slab must be in [0.001, 0.1] m and column_radius in [0.001, 0.2] m, got {self}")

    @property
    def names(self) -> tuple[str, ...]:
        per_scale = tuple(f"{n}_w{w}" for w in self.patch_half_widths for n in _PER_SCALE)
        return per_scale + _PER_POINT + (_SHAPE if self.shape else ())

    @classmethod
    def for_names(cls, names: tuple[str, ...] | list[str]) -> FeatureConfig:
        """The configuration (default caps and lengths) whose ``names`` are ``names`` (a model file's), e.g. to
        score with a model of another feature set. Raises ``ConfigError`` when no configuration gives them."""
        names = tuple(names)
        widths = tuple(int(n.rsplit("_w", 1)[1]) for n in names if n.startswith(f"{_PER_SCALE[0]}_w"))
        try:
            config = cls(patch_half_widths=widths, shape=_SHAPE[0] in names)
        except (ConfigError, ValueError) as e:
            raise ConfigError(f"no feature configuration gives the names {names}: {e}") from None
        if config.names != names:
            raise ConfigError(f"no feature configuration gives the names {names}")
        return config


FEATURE_NAMES = FeatureConfig().names


def _box_sums(integral: np.ndarray, r: np.ndarray, c: np.ndarray, w: int) -> np.ndarray:
    """Sums over the (2w+1)^2 patches at (r, c) from an integral image (C, h+1, w+1) -> (C, M)."""
    h, wd = integral.shape[1] - 1, integral.shape[2] - 1
    r0, r1 = np.maximum(r - w, 0), np.minimum(r + w + 1, h)
    c0, c1 = np.maximum(c - w, 0), np.minimum(c + w + 1, wd)
    return integral[:, r1, c1] - integral[:, r0, c1] - integral[:, r1, c0] + integral[:, r0, c0]


def _sym3_eig(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form eigen-decomposition of symmetric 3x3 matrices given as 6 rows (xx, xy, xz, yy, yz, zz), (6, M).

    Returns (eigenvalues (M, 3) descending, unit eigenvector of the smallest (M, 3)). Vectorised;
    several times faster than batched ``np.linalg.eigh`` on (M, 3, 3) for the tiny matrices used here.
    """
    a00, a01, a02, a11, a12, a22 = c
    q = (a00 + a11 + a22) / 3.0
    p1 = a01**2 + a02**2 + a12**2
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    safe = np.where(p > 1e-15, p, 1.0)
    b00, b11, b22 = (a00 - q) / safe, (a11 - q) / safe, (a22 - q) / safe
    b01, b02, b12 = a01 / safe, a02 / safe, a12 / safe
    det = b00 * (b11 * b22 - b12**2) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    e1 = q + 2.0 * p * np.cos(phi)
    e3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e2 = 3.0 * q - e1 - e3
    d0, d1, d2 = a00 - e3, a11 - e3, a22 - e3
    # rows of (A - e3 I): (d0, a01, a02), (a01, d1, a12), (a02, a12, d2); their cross products span the null space
    cands = np.stack(
        (
            np.stack((a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01)),
            np.stack((a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02)),
            np.stack((d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02)),
        )
    )  # (3 candidates, 3 components, M)
    norms2 = np.einsum("kcm,kcm->km", cands, cands)
    best = np.argmax(norms2, axis=0)
    cols = np.arange(c.shape[1])
    vec = cands[best, :, cols]  # (M, 3)
    n_best = np.sqrt(norms2[best, cols])
    rows = np.stack((np.stack((d0, a01, a02)), np.stack((a01, d1, a12)), np.stack((a02, a12, d2))))  # (3, 3, M)
    row_n2 = np.einsum("kcm,kcm->km", rows, rows)
    big = np.argmax(row_n2, axis=0)
    r_big = rows[big, :, cols]  # (M, 3)
    r_n2 = row_n2[big, cols]
    degenerate = n_best**2 <= 1e-12 * r_n2**2  # rank(A - e3 I) <= 1: the smallest eigenvalue is repeated
    if np.any(degenerate):
        # any unit vector orthogonal to the one remaining row spans the null space
        rb = r_big[degenerate]
        axis = np.eye(3)[np.argmin(np.abs(rb), axis=1)]
        vec[degenerate] = np.cross(rb, axis)
        n_best = n_best.copy()
        n_best[degenerate] = np.linalg.norm(vec[degenerate], axis=1)
    vec = vec / np.maximum(n_best, 1e-300)[:, None]
    vec[n_best < 1e-30] = (0.0, 0.0, 1.0)  # isotropic or empty: no preferred normal
    return np.stack((e1, e2, e3), axis=1), vec


def _depth_image_features(depth: np.ndarray, u: np.ndarray, v: np.ndarray, cap: float) -> np.ndarray:
    """(M, 2): |grad z| / z and the largest |z jump| to an 8-neighbour (invalid neighbours ignored), capped."""
    z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    zp = np.pad(z, 1, constant_values=np.nan)
    centre = z[v, u]
    gu = (zp[v + 1, u + 2] - zp[v + 1, u]) / 2.0
    gv = (zp[v + 2, u + 1] - zp[v, u + 1]) / 2.0
    grad = np.nan_to_num(np.hypot(gu, gv) / centre, nan=0.0)
    jumps = np.stack([np.abs(zp[v + 1 + dv, u + 1 + du] - centre) for dv in (-1, 0, 1) for du in (-1, 0, 1)])
    edge = np.minimum(np.nan_to_num(np.nanmax(np.where(np.isnan(jumps), -1.0, jumps), axis=0), nan=0.0), cap)
    return np.stack((np.minimum(grad, 1.0), np.maximum(edge, 0.0)), axis=1)


def _bin_reduce(key: np.ndarray, values: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of ``values`` (S,) per bin ``key`` (S,) in [0, n_bins), each widened to the bin's two
    neighbours; empty bins give (+inf, -inf). Shapes (n_bins,)."""
    lo = np.full(n_bins + 2, np.inf)
    hi = np.full(n_bins + 2, -np.inf)
    np.minimum.at(lo, key + 1, values)
    np.maximum.at(hi, key + 1, values)
    lo3 = np.minimum(np.minimum(lo[:-2], lo[1:-1]), lo[2:])
    hi3 = np.maximum(np.maximum(hi[:-2], hi[1:-1]), hi[2:])
    return lo3, hi3


def chords(xy_seg: np.ndarray, xy_query: np.ndarray, directions: np.ndarray, slab: float) -> np.ndarray:
    """Extent [m] of a segment through each query point along each closing direction.

    xy_seg: (S, 2) the segment's points (horizontal) [m]; xy_query: (M, 2) [m]; directions: (D, 2) unit;
    slab: bin width [m]: the segment points whose coordinate across the direction falls in the query's bin or
    its two neighbours count. Returns (M, D), 0 where no segment point shares the slab.
    """
    out = np.zeros((xy_query.shape[0], directions.shape[0]))
    if xy_seg.shape[0] == 0 or xy_query.shape[0] == 0:
        return out
    for j, d in enumerate(directions):
        perp = np.array([-d[1], d[0]])
        along, across = xy_seg @ d, xy_seg @ perp
        k0 = np.floor(across.min() / slab)
        key = (np.floor(across / slab) - k0).astype(np.int64)
        n_bins = int(key.max()) + 1
        lo, hi = _bin_reduce(key, along, n_bins)
        kq = (np.floor((xy_query @ perp) / slab) - k0).astype(np.int64)
        inside = (kq >= 0) & (kq < n_bins)
        kq = np.clip(kq, 0, n_bins - 1)
        width = hi[kq] - lo[kq]
        out[:, j] = np.where(inside & np.isfinite(width), width, 0.0)
    return out


def column_tops(xy_seg: np.ndarray, h_seg: np.ndarray, xy_query: np.ndarray, radius: float) -> np.ndarray:
    """(M,) the highest ``h_seg`` (S,) among segment points within about ``radius`` [m] horizontally of each query
    point (a grid of ``radius`` cells, the query's cell and its 8 neighbours); a query with none gets its own
    cell's lowest neighbour height, 0 if the segment is empty."""
    if xy_seg.shape[0] == 0:
        return np.zeros(xy_query.shape[0])
    origin = xy_seg.min(axis=0)
    cell = np.floor((xy_seg - origin) / radius).astype(np.int64)
    nx, ny = int(cell[:, 0].max()) + 1, int(cell[:, 1].max()) + 1
    grid = np.full((nx + 2, ny + 2), -np.inf)
    np.maximum.at(grid, (cell[:, 0] + 1, cell[:, 1] + 1), h_seg)
    g = np.pad(grid, 1, constant_values=-np.inf)
    top = np.max(np.stack([g[1 + a:nx + 3 + a, 1 + b:ny + 3 + b] for a in (-1, 0, 1) for b in (-1, 0, 1)]), axis=0)
    cq = np.floor((xy_query - origin) / radius).astype(np.int64) + 1
    cq[:, 0] = np.clip(cq[:, 0], 0, nx + 1)
    cq[:, 1] = np.clip(cq[:, 1], 0, ny + 1)
    t = top[cq[:, 0], cq[:, 1]]
    return np.where(np.isfinite(t), t, 0.0)


def grasp_point_features(
    cloud: Cloud,
    point_segment: np.ndarray,
    heights: np.ndarray,
    segments: tuple[Segment, ...],
    depth: np.ndarray,
    K: np.ndarray,
    config: FeatureConfig = FeatureConfig(),
    query: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Features of every point on an object segment.

    Args:
        cloud: the scene cloud (N points) with pixels; point_segment: (N,) int, -1 off objects;
        heights: (N,) height above the support [m]; segments: from ``segment_objects``;
        depth: (H, W) the depth image the cloud came from [m]; K: (3, 3) its intrinsics.
        query: optional (N,) bool, the points to describe (default: every object point); neighbourhoods
            always use every point of the segment.

    Returns:
        (indices (M,) int64 into the cloud, X (M, F) float64 with columns ``config.names``).
    """
    n_feat = len(config.names)
    all_idx, all_rows = [], []
    w_max = max(config.patch_half_widths)
    H, W = cloud.image_shape
    labels_img = np.full((H, W), -2, dtype=np.int32)  # -2 no point, -1 support, k segment
    labels_img[cloud.pixels[:, 1], cloud.pixels[:, 0]] = point_segment
    for seg in segments:
        seg_idx = seg.indices
        u, v = cloud.pixels[seg_idx, 0].astype(np.int64), cloud.pixels[seg_idx, 1].astype(np.int64)
        p_seg = cloud.points_world[seg_idx].astype(np.float64) - seg.centroid
        r_lo, c_lo = max(int(v.min()) - w_max, 0), max(int(u.min()) - w_max, 0)
        r_hi, c_hi = min(int(v.max()) + w_max + 1, H), min(int(u.max()) + w_max + 1, W)
        hs, ws = r_hi - r_lo, c_hi - c_lo
        x, y, z = p_seg[:, 0], p_seg[:, 1], p_seg[:, 2]
        channels = np.zeros((10, hs, ws))
        for k, val in enumerate((np.ones_like(x), x, y, z, x * x, x * y, x * z, y * y, y * z, z * z)):
            channels[k, v - r_lo, u - c_lo] = val
        xy_seg = p_seg[:, :2]
        _, evecs2 = np.linalg.eigh(xy_seg.T @ xy_seg / len(seg_idx))
        proj = xy_seg @ evecs2
        ext = proj.max(axis=0) - proj.min(axis=0)  # (minor, major)
        xy_all, h_all = xy_seg, heights[seg_idx]
        if query is not None:
            keep = query[seg_idx]
            if not np.any(keep):
                continue
            seg_idx, u, v, p_seg = seg_idx[keep], u[keep], v[keep], p_seg[keep]
        idx = seg_idx
        p = p_seg
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        r, c = v - r_lo, u - c_lo
        integral = np.zeros((10, hs + 1, ws + 1))
        integral[:, 1:, 1:] = channels.cumsum(axis=1).cumsum(axis=2)
        cols = []
        for w in config.patch_half_widths:
            s = _box_sums(integral, r, c, w)
            n = s[0]
            mean = s[1:4] / n
            m2 = s[4:10] / n
            cov6 = np.stack(
                (
                    m2[0] - mean[0] ** 2,
                    m2[1] - mean[0] * mean[1],
                    m2[2] - mean[0] * mean[2],
                    m2[3] - mean[1] ** 2,
                    m2[4] - mean[1] * mean[2],
                    m2[5] - mean[2] ** 2,
                )
            )
            evals, normal = _sym3_eig(cov6)  # descending
            l1, l2, l3 = (np.clip(evals[:, i], 0.0, None) for i in range(3))
            eps = 1e-12
            cols += [
                n / (2 * w + 1) ** 2,
                (l1 - l2) / (l1 + eps),
                (l2 - l3) / (l1 + eps),
                l3 / (l1 + l2 + l3 + eps),
                np.abs(normal[:, 2]),
                np.sqrt(l1),
                mean[2] - z,
                np.hypot(mean[0] - x, mean[1] - y),
            ]
        img = _depth_image_features(depth, u, v, config.edge_cap)
        # distance to the boundary: erode "not another label" (no-point pixels count as inside: dropout holes)
        window = labels_img[r_lo:r_hi, c_lo:c_hi]
        inside = (window == seg.id) | (window == -2)
        dist = np.zeros((hs, ws), dtype=np.float64)
        cur = inside.copy()
        for _ in range(config.boundary_cap):
            padded = np.pad(cur, 1, constant_values=False)
            cur = cur & padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
            dist += cur
        boundary_m = (dist[r, c] + 1.0) * np.asarray(depth, dtype=np.float64)[v, u] / K[0, 0]
        h = heights[idx]
        top = max(seg.top, 1e-3)
        radial = np.hypot(x, y)
        cols += [
            img[:, 0],
            img[:, 1],
            boundary_m,
            h,
            seg.top - h,
            h / top,
            np.full(len(idx), seg.top),
            np.full(len(idx), ext[1]),
            np.full(len(idx), ext[0]),
            radial,
            radial / max(0.5 * ext[1], 1e-3),
        ]
        if config.shape:
            major, minor = evecs2[:, 1], evecs2[:, 0]
            diag1, diag2 = (major + minor) / np.sqrt(2.0), (major - minor) / np.sqrt(2.0)
            ch = chords(xy_all, p[:, :2], np.stack((major, minor, diag1, diag2)), config.chord_slab)
            a_off, b_off = np.abs(p[:, :2] @ major), np.abs(p[:, :2] @ minor)
            col_top = np.maximum(column_tops(xy_all, h_all, p[:, :2], config.column_radius), h)
            cols += [
                ch[:, 0],
                ch[:, 1],
                ch.min(axis=1),
                ch.max(axis=1),
                a_off,
                b_off,
                a_off / max(0.5 * ext[1], 1e-3),
                b_off / max(0.5 * ext[0], 1e-3),
                col_top,
                col_top - h,
            ]
        all_idx.append(np.asarray(idx, dtype=np.int64))
        all_rows.append(np.stack(cols, axis=1))
    if not all_idx:
        return np.zeros(0, dtype=np.int64), np.zeros((0, n_feat))
    return np.concatenate(all_idx), np.concatenate(all_rows)
