"""Object-level features of a grasp candidate: where the palm is on the target segment, how wide the segment is
across the closing direction against the hand's aperture, and how the approach and closing directions lie
against the segment's principal axes.

Seed 001's 19 features look only at the local region (10 cm about the hand tip): a side grasp 4 cm off the
centre of a box and a centred one see nearly the same local cloud. These features look at the whole target
segment (the perceived object), from what the wire gives selection: the cloud, its per-point segment labels
(optional), the palm poses and openings.

Target segment of a candidate: the segment of the labelled point (label >= 0) nearest its grasp centre
(palm + grasp-sphere extension along out), if that point is within the region-sphere radius; without labels,
the cloud points within the region sphere stand in for the segment (the features then degrade to local ones).

Features (palm frame: x = closing direction h, y = vertical, z = out; ``c`` the segment centroid, ``t`` the palm
origin, ``e_1..3`` the segment's principal axes by decreasing variance):

    centroid_offset_x       ``|(c - t) . x|`` [m]: off-centre along the closing direction
    centroid_offset_y       ``|(c - t) . y|`` [m]: off-centre across it (a side grasp above or below the middle)
    centroid_offset_z       ``(c - t) . z`` [m]: how far ahead of the palm the object's centre is
    segment_extent_x        the segment's extent along x (2nd to 98th percentile of its points) [m]
    aperture                the fingertip aperture at the candidate's opening [m] (``FeatureConfig.aperture_open``
                            times ``1 - opening``: a linear proxy, 0 = fully open)
    extent_over_aperture    ``segment_extent_x / max(aperture, 1 cm)``: > 1 means the object is wider than the hand
    segment_extent_y        the extent along y [m]
    approach_axis_1..3      ``|z . e_i|``
    closing_axis_1..3       ``|x . e_i|``
    segment_log_points      ``log(1 + n)`` of the segment's points

Degenerate cases give finite values: no target segment -> offsets the region radius (x, y) and 0 (z), extents,
ratios, axis terms and count 0; fewer than 3 points or no dominant direction -> axis terms 0.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["OBJECT_FEATURE_NAMES", "object_features"]

OBJECT_FEATURE_NAMES: tuple[str, ...] = (
    "centroid_offset_x",
    "centroid_offset_y",
    "centroid_offset_z",
    "segment_extent_x",
    "aperture",
    "extent_over_aperture",
    "segment_extent_y",
    "approach_axis_1",
    "approach_axis_2",
    "approach_axis_3",
    "closing_axis_1",
    "closing_axis_2",
    "closing_axis_3",
    "segment_log_points",
)

_MIN_APERTURE = 0.01  # [m] floor of the ratio's denominator (a closed hand)
_Q = (2.0, 98.0)  # percentiles that bound an extent (drops stray depth returns)
_SAME_AXIS = 1e-12  # axes this close (rounding apart: e.g. the same approach rolled back) share percentiles, which
# then move by at most the segment's radius times this (< 1e-12 m)


def _segment_rows(points: np.ndarray, R: np.ndarray, t: np.ndarray, tol: float) -> np.ndarray:
    """Features (m, 14) except the aperture columns, of m candidates (R (m, 3, 3), t (m, 3)) on one segment
    ``points`` (n, 3) [m]."""
    m, n = len(R), len(points)
    out = np.zeros((m, len(OBJECT_FEATURE_NAMES)))
    c = points.mean(axis=0)
    d = c[None, :] - t  # (m, 3)
    x, y, z = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    out[:, 0] = np.abs(np.einsum("mi,mi->m", d, x))
    out[:, 1] = np.abs(np.einsum("mi,mi->m", d, y))
    out[:, 2] = np.einsum("mi,mi->m", d, z)
    # the extents depend on the closing and vertical axes only: candidates that differ in standoff or spread
    # share them, so each distinct axis is projected once
    axes, inverse = _distinct_rows(np.concatenate([x, y]))
    lo, hi = _percentiles(points, axes)
    extent = (hi - lo)[inverse]
    out[:, 3] = extent[:m]
    out[:, 6] = extent[m:]
    if n >= 3:
        eigval, eigvec = np.linalg.eigh(np.cov(points.T, bias=True))  # ascending
        if eigval[2] - eigval[0] > tol**2:
            axes = eigvec[:, ::-1]  # columns e_1, e_2, e_3
            out[:, 7:10] = np.abs(z @ axes)
            out[:, 10:13] = np.abs(x @ axes)
    out[:, 13] = np.log1p(n)
    return out


def object_features(cloud_world: np.ndarray, labels: np.ndarray | None, T_world_palm: np.ndarray,
                    openings: np.ndarray, grasp_extension: float, region_radius: float, aperture_open: float,
                    tol: float = 1e-9) -> np.ndarray:
    """The object features (module docstring) of M candidates, (M, 14) float64, columns ``OBJECT_FEATURE_NAMES``.

    Args:
        cloud_world: (N, 3) world points [m].
        labels: (N,) segment per point (-1 or below = support / none), or None (local stand-in, module docstring).
        T_world_palm: (M, 4, 4) palm poses (orthonormal rotations; checked by the caller).
        openings: (M,) openings in [0, 1].
        grasp_extension, region_radius: the hand's grasp-sphere extension and region-sphere radius [m].
        aperture_open: the fingertip aperture at opening 0 [m].
    """
    cloud_world = np.asarray(cloud_world, dtype=float).reshape(-1, 3)
    T = np.asarray(T_world_palm, dtype=float).reshape(-1, 4, 4)
    m = len(T)
    R, t = T[:, :3, :3], T[:, :3, 3]
    out = np.zeros((m, len(OBJECT_FEATURE_NAMES)))
    out[:, 0:2] = region_radius
    aperture = aperture_open * (1.0 - np.asarray(openings, dtype=float).reshape(m))
    if m == 0:
        return out
    grasp_centres = t + grasp_extension * R[:, :, 2]
    if labels is None:
        tree = cKDTree(cloud_world) if len(cloud_world) else None
        for k in range(m):
            idx = tree.query_ball_point(grasp_centres[k], region_radius) if tree is not None else []
            if idx:
                out[k:k + 1] = _segment_rows(cloud_world[np.sort(idx)], R[k:k + 1], t[k:k + 1], tol)
    else:
        labels = np.asarray(labels).reshape(-1)
        if labels.shape != (len(cloud_world),):
            raise ValueError(f"labels must have one entry per cloud point ({len(cloud_world)}), got {labels.shape}")
        on_object = np.nonzero(labels >= 0)[0]
        if len(on_object):
            dist, nearest = cKDTree(cloud_world[on_object]).query(grasp_centres)
            target = np.where(dist <= region_radius, labels[on_object[nearest]], -1)
            for s in np.unique(target[target >= 0]):
                rows = np.nonzero(target == s)[0]
                out[rows] = _segment_rows(cloud_world[labels == s], R[rows], t[rows], tol)
    out[:, 4] = aperture
    out[:, 5] = out[:, 3] / np.maximum(aperture, _MIN_APERTURE)
    return out


def _distinct_rows(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of X (k, 3) and, per row of X, its distinct row: ``np.unique(X, axis=0,
    return_inverse=True)`` up to the order of the distinct rows (a lexsort of the columns: 5x faster)."""
    order = np.lexsort((X[:, 2], X[:, 1], X[:, 0]))
    S = X[order]
    new = np.ones(len(S), dtype=bool)
    new[1:] = np.any(S[1:] != S[:-1], axis=1)
    inverse = np.empty(len(X), dtype=np.intp)
    inverse[order] = np.cumsum(new) - 1
    return S[new], inverse


def _percentiles(points: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.percentile(points @ axes.T, _Q, axis=0)`` (linear interpolation) of the n points (n, 3) [m] projected
    on u axes (u, 3): the (u,) low and high percentiles, by the compiled ``_percentile_pass``."""
    n = len(points)
    q = np.true_divide(np.asarray(_Q), 100)
    virtual = (n - 1) * q  # numpy's "linear" method
    below = np.floor(virtual).astype(np.int64)
    above = np.minimum(below + 1, n - 1)
    gamma = virtual - below
    centroid = points.mean(axis=0)
    rho = float(np.sqrt(((points - centroid) ** 2).sum(axis=1)).max())
    # the unit axes in bands of polar angle about as wide as their spacing, each band by azimuth, one band one
    # way and the next the other: consecutive axes are close (the pass bounds one axis's ranks by the last's)
    width = max(np.sqrt(4.0 * np.pi / max(len(axes), 1)), 0.02)
    band = np.floor(np.arccos(np.clip(axes[:, 2], -1.0, 1.0)) / width)
    azimuth = np.arctan2(axes[:, 1], axes[:, 0])
    order = np.lexsort((np.where(band % 2 == 0, azimuth, -azimuth), band))
    lo, hi = np.empty(len(axes)), np.empty(len(axes))
    _percentile_pass(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(axes, dtype=np.float64),
                     order, below, above, gamma, centroid, rho, lo, hi)
    return lo, hi


@numba.njit(cache=True, nogil=True, inline="always")
def _lerp(a: float, b: float, t: float) -> float:  # pragma: no cover (compiled)
    """numpy's ``_lerp`` (the percentiles' interpolation) for one value."""
    diff = b - a
    return b - diff * (1.0 - t) if t >= 0.5 else a + diff * t


@numba.njit(cache=True, nogil=True)
def _smallest(vals: np.ndarray, m: int, k: int, sign: float, best: np.ndarray) -> None:  # pragma: no cover (compiled)
    """The ``k`` smallest of ``sign * vals[:m]`` into ``best[:k]``, ascending, by a bounded insertion (k is
    about 2 % of the points: far cheaper than sorting them, and numba has no ``argpartition``/fast partition)."""
    filled = 0
    for j in range(m):
        v = sign * vals[j]
        if filled == k and not v < best[k - 1]:
            continue
        i = filled if filled < k else k - 1
        if filled < k:
            filled += 1
        while i > 0 and best[i - 1] > v:
            best[i] = best[i - 1]
            i -= 1
        best[i] = v


@numba.njit(cache=True, nogil=True)
def _percentile_pass(P: np.ndarray, axes: np.ndarray, order: np.ndarray, below: np.ndarray, above: np.ndarray,
                     gamma: np.ndarray, centroid: np.ndarray, rho: float, lo: np.ndarray,
                     hi: np.ndarray) -> None:  # pragma: no cover (compiled)
    """Per axis a (u, 3), in ``order``, the values at ranks ``below[i]``, ``above[i]`` of ``P @ a`` (n points
    P (n, 3)) interpolated by ``gamma[i]``: i = 0 into ``lo``, i = 1 into ``hi``.

    Exact order statistics with little sorting: along the previous axis b the low ranks' values are at most
    T; every point then lies at most ``T + c . (a - b) + rho |a - b|`` along a (c the centroid, rho the largest
    distance of a point from it), so the values up to that bound hold the low ranks of a (likewise above for the
    high ranks), and only they are sorted. The first axis, and any whose bound keeps half the points, sorts all.
    An axis within ``_SAME_AXIS`` of the last computed one takes its percentiles shifted by ``c . (a - b)``.
    """
    n = P.shape[0]
    proj = np.empty(n)
    keep_lo = np.empty(n)
    keep_hi = np.empty(n)
    best = np.empty(n)
    # along the last computed axis b: the value at the highest low rank / the lowest high rank, the percentiles
    t_lo = t_hi = lo_b = hi_b = 0.0
    b0 = b1 = b2 = 0.0
    for t in range(order.shape[0]):
        u = order[t]
        a0, a1, a2 = axes[u, 0], axes[u, 1], axes[u, 2]
        d0, d1, d2 = a0 - b0, a1 - b1, a2 - b2
        delta = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        slack = rho * delta + 1e-9  # 1e-9 m: far above the rounding
        shift = centroid[0] * d0 + centroid[1] * d1 + centroid[2] * d2
        if t > 0 and delta <= _SAME_AXIS:  # the last computed axis's values, shifted: within rho * delta
            lo[u] = lo_b + shift
            hi[u] = hi_b + shift
            continue
        cut_lo = t_lo + shift + slack if t > 0 else -np.inf
        cut_hi = t_hi + shift - slack if t > 0 else np.inf
        m_lo = m_hi = 0
        for i in range(n):
            v = P[i, 0] * a0 + P[i, 1] * a1 + P[i, 2] * a2
            proj[i] = v
            if v <= cut_lo:
                keep_lo[m_lo] = v
                m_lo += 1
            if v >= cut_hi:
                keep_hi[m_hi] = v
                m_hi += 1
        # the ranks among the kept values (a prefix, or a suffix, of the sorted projections), or among all
        if not (t > 0 and m_lo > above[0] and 2 * m_lo <= n):
            keep_lo[:n] = proj
            m_lo = n
        _smallest(keep_lo, m_lo, above[0] + 1, 1.0, best)
        v0, v1 = best[below[0]], best[above[0]]
        lo[u] = _lerp(v0, v1, gamma[0])
        t_lo = v1
        if not (t > 0 and m_hi >= n - below[1] and 2 * m_hi <= n):
            keep_hi[:n] = proj
            m_hi = n
        _smallest(keep_hi, m_hi, n - below[1], -1.0, best)  # the largest: rank r is -best[n - 1 - r]
        v0, v1 = -best[n - 1 - below[1]], -best[n - 1 - above[1]]
        hi[u] = _lerp(v0, v1, gamma[1])
        t_hi = v0
        lo_b, hi_b = lo[u], hi[u]
        b0, b1, b2 = a0, a1, a2
