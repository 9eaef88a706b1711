"""How the closing hand meets the target: the object's points between the fingers, where the fingers touch, the
other objects in the hand's way, and where on the object (and in the world) the grasp is.

Issue #28 item 4 (docs/training.md "The ranking model"): seed 001's 19 features and the object features say
what the local region and the whole segment look like; they do not say whether the fingers, closing across the
palm, meet the object on both sides, near their tips or deep in the hand, whether another object sits between
them, or how high up the object the hand is. These features do, from what the wire gives selection: the cloud,
its per-point segment labels, the palm poses, openings, standoffs and spreads.

The hand box of a candidate (palm frame: x = closing, y = vertical, z = out): ``|x| <= aperture_open / 2``,
``|y| <= hand_half_height``, ``0 <= z <= fingertip_extension_open``: the volume the open fingers sweep as they
close. It does not depend on the opening, so candidates that share a palm pose (the search lists a pose's
spreads and openings one after another) share one pass. Target segment: the segment of the labelled point
nearest the grasp centre within the region radius (``object_features.py``); its points, at most
``MAX_POINTS`` of them taken at an even stride, and those of every other segment (``MAX_OTHER``) are tested.

Columns (``GRASP_FEATURE_NAMES``):

    hand_log_points       ``log(1 + n)`` of target points in the hand box
    hand_width            their extent along x [m] (where the two finger sides meet the object; 0 if none)
    hand_offset_x         ``|midpoint|`` of that extent along x [m] (the object off-centre between the fingers)
    hand_two_sided        1 when the extent spans both sides of the palm axis (by > 5 mm), else 0
    hand_depth_near       the nearest of them along out [m] (the palm's gap to the object; the box's depth if none)
    hand_depth_far        the farthest [m] (0 if none)
    contact_depth_pos     mean out coordinate of the points within ``PATCH`` of the +x extreme [m] (where the +x
                          finger side touches: near the tips or deep; 0 if none); contact_depth_neg the -x one
    contact_log_patch     ``log(1 + min(n_pos, n_neg))`` of those two patches
    beyond_tips_share     target points in the box's x/y bounds beyond the fingertips, over those and the box's
    other_log_points      ``log(1 + n)`` of other segments' points in the hand box widened by ``PATCH`` along x
    width_over_aperture   ``hand_width / max(aperture, 1 cm)`` at the candidate's opening
    approach_down         ``-z . e_z`` (1 = straight down, 0 = horizontal, -1 = up)
    closing_vertical      ``|x . e_z|``
    grasp_height          the grasp centre's height above the segment's lowest point [m]
    grasp_height_share    that over the segment's height (at least 1 cm)
    segment_height        the segment's height: 98th minus 2nd percentile of its z [m]
    segment_log_volume    ``log`` of its axis-aligned extents' product (2nd-98th percentiles) [log m^3]
    standoff              the candidate's standoff [m] (the search's, 0 when not given)
    spread_share          its spread's index over the hand's last index (0 when not given)

Without labels, the points of the region sphere stand in for the target and there are no other segments.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree

from stairgrasp.services.robot_model.threads import split_rows

__all__ = ["GRASP_FEATURE_NAMES", "MAX_OTHER", "MAX_POINTS", "PATCH", "grasp_features"]

GRASP_FEATURE_NAMES: tuple[str, ...] = (
    "hand_log_points",
    "hand_width",
    "hand_offset_x",
    "hand_two_sided",
    "hand_depth_near",
    "hand_depth_far",
    "contact_depth_pos",
    "contact_depth_neg",
    "contact_log_patch",
    "beyond_tips_share",
    "other_log_points",
    "width_over_aperture",
    "approach_down",
    "closing_vertical",
    "grasp_height",
    "grasp_height_share",
    "segment_height",
    "segment_log_volume",
    "standoff",
    "spread_share",
)
_POSE_COLUMNS = 11  # columns 0-10 depend on the palm pose only (one pass per distinct pose)
MAX_POINTS = 768  # target points tested per candidate, at most (an even stride over the segment)
MAX_OTHER = 1024  # other segments' points, at most
PATCH = 0.01  # [m] a finger contact patch: points within this of an extreme along x
_TWO_SIDED = 0.005  # [m]
_MIN_APERTURE = 0.01  # [m]
_MIN_HEIGHT = 0.01  # [m]


def _stride(points: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` of ``points`` (n, 3), at an even stride (deterministic)."""
    if len(points) <= most:
        return np.ascontiguousarray(points, dtype=np.float64)
    return np.ascontiguousarray(points[np.linspace(0, len(points) - 1, most).astype(np.int64)], dtype=np.float64)


def grasp_features(cloud_world: np.ndarray, labels: np.ndarray | None, T_world_palm: np.ndarray,
                   openings: np.ndarray, standoffs: np.ndarray | None, spread_share: np.ndarray | None,
                   grasp_extension: float, region_radius: float, hand_half_height: float, reach: float,
                   aperture_open: float) -> np.ndarray:
    """The grasp features (module docstring) of M candidates, (M, 20) float64, columns ``GRASP_FEATURE_NAMES``.

    Args:
        cloud_world: (N, 3) world points [m]; labels: (N,) segment per point (< 0 = support / none) or None.
        T_world_palm: (M, 4, 4) palm poses (orthonormal; checked by the caller); openings: (M,) in [0, 1].
        standoffs: (M,) [m] or None; spread_share: (M,) in [0, 1] or None.
        grasp_extension, region_radius, hand_half_height: the hand's numbers [m] (``HandGeometry``);
        reach: the fingertip extension of the open hand [m]; aperture_open: the aperture at opening 0 [m].
    """
    cloud_world = np.asarray(cloud_world, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4)
    m = len(T)
    out = np.zeros((m, len(GRASP_FEATURE_NAMES)))
    if m == 0:
        return out
    R, t = T[:, :3, :3], T[:, :3, 3]
    grasp_centres = t + grasp_extension * R[:, :, 2]
    target = np.full(m, -1, dtype=np.int64)
    segments: dict[int, np.ndarray] = {}
    if labels is not None:
        labels = np.asarray(labels).reshape(-1)
        on_object = np.nonzero(labels >= 0)[0]
        if len(on_object):
            dist, nearest = cKDTree(cloud_world[on_object]).query(grasp_centres)
            target = np.where(dist <= region_radius, labels[on_object[nearest]], -1).astype(np.int64)
            segments = {int(s): cloud_world[labels == s] for s in np.unique(target[target >= 0])}
    elif len(cloud_world):
        tree = cKDTree(cloud_world)
        for k in range(m):  # the region sphere stands in for the target (module docstring)
            idx = tree.query_ball_point(grasp_centres[k], region_radius)
            if idx:
                segments[-2 - k] = cloud_world[np.sort(idx)]
                target[k] = -2 - k
    # the palm poses, one pass each (module docstring)
    flat = T[:, :3, :].reshape(m, 12)
    keys = np.concatenate([flat, target[:, None].astype(np.float64)], axis=1)
    distinct, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    pose_cols = np.zeros((len(distinct), _POSE_COLUMNS))
    pose_target = target[first]
    for s, points in segments.items():
        rows = np.nonzero(pose_target == s)[0]
        P = _stride(points, MAX_POINTS)
        O = _stride(cloud_world[(labels >= 0) & (labels != s)], MAX_OTHER) if labels is not None else np.zeros((0, 3))
        Rs = np.ascontiguousarray(R[first[rows]])
        ts = np.ascontiguousarray(t[first[rows]])
        part = np.zeros((len(rows), _POSE_COLUMNS))

        def run(lo: int, hi: int, P=P, O=O, Rs=Rs, ts=ts, part=part) -> np.ndarray:
            _hand_pass(P, O, Rs[lo:hi], ts[lo:hi], float(hand_half_height), float(reach), 0.5 * float(aperture_open),
                       part[lo:hi])
            return part[lo:hi, :0]

        split_rows(len(rows), run)
        pose_cols[rows] = part
        z = points[:, 2]
        lo_z, hi_z = np.percentile(z, (2.0, 98.0)) if len(points) else (0.0, 0.0)
        ext = np.percentile(points, 98.0, axis=0) - np.percentile(points, 2.0, axis=0) if len(points) else np.zeros(3)
        mine = np.nonzero(target == s)[0]
        height = grasp_centres[mine, 2] - float(z.min())
        out[mine, 14] = height
        out[mine, 15] = height / max(float(hi_z - lo_z), _MIN_HEIGHT)
        out[mine, 16] = float(hi_z - lo_z)
        out[mine, 17] = float(np.log(max(float(np.prod(np.maximum(ext, 1e-3))), 1e-9)))
    none = np.nonzero(pose_target == -1)[0]
    pose_cols[none, 4] = reach
    out[:, :_POSE_COLUMNS] = pose_cols[inverse]
    aperture = aperture_open * (1.0 - np.asarray(openings, dtype=np.float64).reshape(m))
    out[:, 11] = out[:, 1] / np.maximum(aperture, _MIN_APERTURE)
    out[:, 12] = -R[:, 2, 2]
    out[:, 13] = np.abs(R[:, 2, 0])
    if standoffs is not None:
        out[:, 18] = np.asarray(standoffs, dtype=np.float64).reshape(m)
    if spread_share is not None:
        out[:, 19] = np.asarray(spread_share, dtype=np.float64).reshape(m)
    return out


@numba.njit(cache=True, nogil=True)
def _hand_pass(P: np.ndarray, O: np.ndarray, R: np.ndarray, t: np.ndarray, hh: float, reach: float,
               half_ap: float, out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """Columns 0-10 (module docstring) of m palm poses (R (m, 3, 3), t (m, 3)) over the target points P (n, 3)
    and the other segments' points O (o, 3), into ``out`` (m, 11)."""
    n = P.shape[0]
    xs = np.empty(n)
    zs = np.empty(n)
    for k in range(R.shape[0]):
        n_in = 0
        beyond = 0
        xlo, xhi, znear, zfar = np.inf, -np.inf, np.inf, -np.inf
        for i in range(n):
            d0, d1, d2 = P[i, 0] - t[k, 0], P[i, 1] - t[k, 1], P[i, 2] - t[k, 2]
            x = d0 * R[k, 0, 0] + d1 * R[k, 1, 0] + d2 * R[k, 2, 0]
            y = d0 * R[k, 0, 1] + d1 * R[k, 1, 1] + d2 * R[k, 2, 1]
            z = d0 * R[k, 0, 2] + d1 * R[k, 1, 2] + d2 * R[k, 2, 2]
            if abs(y) > hh or abs(x) > half_ap or z < 0.0:
                continue
            if z > reach:
                beyond += 1
                continue
            xs[n_in] = x
            zs[n_in] = z
            n_in += 1
            xlo = min(xlo, x)
            xhi = max(xhi, x)
            znear = min(znear, z)
            zfar = max(zfar, z)
        out[k, 0] = np.log1p(n_in)
        out[k, 9] = beyond / (n_in + beyond + 1.0)
        if n_in == 0:
            out[k, 4] = reach
        else:
            out[k, 1] = xhi - xlo
            out[k, 2] = abs(0.5 * (xhi + xlo))
            out[k, 3] = 1.0 if (xlo < -_TWO_SIDED and xhi > _TWO_SIDED) else 0.0
            out[k, 4] = znear
            out[k, 5] = zfar
            n_pos = n_neg = 0
            s_pos = s_neg = 0.0
            for j in range(n_in):
                if xs[j] >= xhi - PATCH:
                    n_pos += 1
                    s_pos += zs[j]
                if xs[j] <= xlo + PATCH:
                    n_neg += 1
                    s_neg += zs[j]
            out[k, 6] = s_pos / n_pos
            out[k, 7] = s_neg / n_neg
            out[k, 8] = np.log1p(min(n_pos, n_neg))
        n_other = 0
        for i in range(O.shape[0]):
            d0, d1, d2 = O[i, 0] - t[k, 0], O[i, 1] - t[k, 1], O[i, 2] - t[k, 2]
            x = d0 * R[k, 0, 0] + d1 * R[k, 1, 0] + d2 * R[k, 2, 0]
            y = d0 * R[k, 0, 1] + d1 * R[k, 1, 1] + d2 * R[k, 2, 1]
            z = d0 * R[k, 0, 2] + d1 * R[k, 1, 2] + d2 * R[k, 2, 2]
            if abs(y) <= hh and abs(x) <= half_ap + PATCH and 0.0 <= z <= reach:
                n_other += 1
        out[k, 10] = np.log1p(n_other)
