"""The orthogonal grasp planner (seed 002 section II).

The principal axes ``a1, a2, a3`` (descending variance) of the target segment's points are found by PCA. The
hand approaches along the second axis, the seed's "hand Y" lies along the first, and the palm is placed at the
palmar distance ``l`` from the midpoint along the approach axis (seed 002 Algorithm 1: ``l = |max(P')|`` with
``P'`` the projection of the points on the approach axis).

Frames. The seed's hand Y is the BarrettHand frame's axis across the finger pair F1/F2, perpendicular to the
closing direction. In our palm frame (z = out, x = horizontal = closing direction, y = vertical) that is **y**:

    palm z (out)      = the approach axis        (a2 in the primary grasp)
    palm y (vertical) = the seed's hand Y        (a1, the longest axis)
    palm x (closing)  = y x z                    (a3, the thinnest axis)

so the fingers close across the object's thinnest dimension, the physically sensible grasp.

Alternatives (seed 002 section II.B: "the relative order of axis importance is switched so that the grasp
approaches along a different axis" when IK fails). An axis order ``(i, j, k)`` puts hand Y on ``a_i``, approaches
along ``a_j`` and closes across ``a_k``. The default order list keeps, in turn, the primary grasp; the long axis
along Y while approaching along a3; the closing direction across a3 while approaching along a1; then the other
three permutations. Each order is tried with both approach signs, the one from the robot's side first; an
approach from below the table (out pointing up by more than ``max_out_up``) or from the far side (out pointing
back at the robot, not from above) is discarded. The caller runs IK on the list in order until one succeeds.

Sliding (ours, ``slide_targets``): when a target gives no feasible hand configuration at the midpoint (the hand
does not fit there: a limb across the closing direction, the fork of a Y), the same target slid along the hand
Y axis, in steps of ``slide_step`` either way within the object's extent along it, is tried before the next
axis order (docs/architecture.md "Seed 002's planners").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import permutations

import numpy as np

from stairgrasp.services.robot_model.hand_geometry import HandGeometry

from .errors import SearchError

__all__ = ["OrthogonalConfig", "PalmTarget", "PrincipalAxes", "orthogonal_grasps", "principal_axes", "slide_targets",
           "stack_poses"]

_DEFAULT_ORDERS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))


@dataclass(frozen=True)
class OrthogonalConfig:
    """Planner settings.

    Attributes:
        axis_orders: (hand-Y axis, approach axis, closing axis) as 0-based principal-axis indices, in order of
            preference; must be permutations of (0, 1, 2).
        standoff: extra distance [m] added to the palmar distance (seed 002: 0, the palm at the points' extent).
        base_position_world: (3,) the robot base [m] (world origin under the arm, architecture.md); sets which
            side is the robot's.
        max_out_up: the largest world-z component of out allowed [unitless]; > 0 tolerates PCA noise on a
            horizontal approach, larger values would approach from below the table.
        far_side_tol: an approach is kept when ``out . (away - up) >= -far_side_tol`` (away = horizontal unit
            from the base to the midpoint): from the robot's side, from above, or sideways.
        min_points: fewest points to plan on.
        column_cell, column_layers: with a support plane, the axes and the palmar distance are taken of the
            object completed down to it (``complete_to_support``: the footprint in ``column_cell`` [m] squares,
            each a column of ``column_layers`` points): a single view sees an object's top and near side only,
            and the axes of those alone tilt towards the camera (docs/architecture.md "Seed 002's planners").
            ``column_layers`` 0: the seed's rule on the points as seen.
        slide_step, slide_steps: a target without a feasible configuration is slid along its hand Y axis by
            ``slide_step`` [m] times 1, -1, 2, -2, ... ``slide_steps`` (``slide_targets``; 0: the seed's midpoint
            only); its palmar distance is then Algorithm 1's over the points within ``slide_band`` [m] of the
            slid midpoint along Y.
    """

    axis_orders: tuple[tuple[int, int, int], ...] = _DEFAULT_ORDERS
    standoff: float = 0.0
    base_position_world: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_out_up: float = 0.2
    far_side_tol: float = 0.25
    min_points: int = 3
    column_cell: float = 0.005
    column_layers: int = 8
    slide_step: float = 0.025
    slide_steps: int = 3
    slide_band: float = 0.04

    def __post_init__(self) -> None:
        if not (np.isfinite(self.slide_step) and self.slide_step > 0.0 and 0 <= self.slide_steps <= 16
                and np.isfinite(self.slide_band) and self.slide_band > 0.0):
            raise SearchError(f"slide_step and slide_band must be positive lengths [m] and slide_steps in [0, 16], "
                              f"got {self.slide_step}, {self.slide_band}, {self.slide_steps}")
        if not (np.isfinite(self.column_cell) and self.column_cell > 0.0) or not 0 <= self.column_layers <= 64:
            raise SearchError(f"column_cell must be a positive length [m] and column_layers in [0, 64], got "
                              f"{self.column_cell}, {self.column_layers}")
        valid = set(permutations(range(3)))
        if not self.axis_orders or any(tuple(o) not in valid for o in self.axis_orders):
            raise SearchError(f"axis_orders must be non-empty permutations of (0, 1, 2), got {self.axis_orders}")
        if not (np.isfinite(self.standoff) and self.standoff >= 0.0):
            raise SearchError(f"standoff must be a finite length >= 0 m, got {self.standoff}")
        if len(self.base_position_world) != 3 or not np.all(np.isfinite(self.base_position_world)):
            raise SearchError("base_position_world must be 3 finite numbers [m]")
        if not -1.0 <= self.max_out_up <= 1.0:
            raise SearchError(f"max_out_up must lie in [-1, 1], got {self.max_out_up}")
        if not 0.0 <= self.far_side_tol <= 2.0:
            raise SearchError(f"far_side_tol must lie in [0, 2], got {self.far_side_tol}")
        if self.min_points < 3:
            raise SearchError(f"min_points must be >= 3, got {self.min_points}")


@dataclass(frozen=True)
class PrincipalAxes:
    """PCA of a point set: ``centroid`` (3,) [m], ``axes`` (3, 3) rows a1..a3 (unit, descending variance),
    ``std`` (3,) [m] the standard deviation along each."""

    centroid: np.ndarray
    axes: np.ndarray
    std: np.ndarray


@dataclass(frozen=True)
class PalmTarget:
    """One target palm pose of the orthogonal planner.

    Attributes:
        T_world_palm: (4, 4) read-only palm pose (z = out, x = closing, y = vertical).
        axis_order: (hand-Y axis, approach axis, closing axis), 0-based principal-axis indices.
        approach_sign: +1 if out = +a_approach, -1 if out = -a_approach.
        palmar_distance: palm distance from the midpoint along out [m] (seed 002 Algorithm 1 plus standoff).
        midpoint_world: (3,) the point the palm faces [m]: the points' centroid, moved by ``slide`` along the
            palm's y for a slid target.
        slide: how far the target was slid along its hand Y axis [m] (0: the seed's midpoint).
    """

    T_world_palm: np.ndarray
    axis_order: tuple[int, int, int]
    approach_sign: int
    palmar_distance: float
    midpoint_world: np.ndarray = field(repr=False)
    slide: float = 0.0

    def __post_init__(self) -> None:
        for label in ("T_world_palm", "midpoint_world"):
            arr = np.array(getattr(self, label), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, label, arr)


def principal_axes(points_world: np.ndarray) -> PrincipalAxes:
    """PCA of (N, 3) points; each axis sign is fixed so that its largest component is positive."""
    p = np.asarray(points_world, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise SearchError(f"principal axes need (N >= 3, 3) points, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise SearchError("points must be finite")
    centroid = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - centroid, full_matrices=False)
    signs = np.sign(vt[np.arange(3), np.argmax(np.abs(vt), axis=1)])
    axes = vt * signs[:, None]
    return PrincipalAxes(centroid=centroid, axes=axes, std=sv / np.sqrt(len(p)))


def complete_to_support(points_world: np.ndarray, support: tuple[np.ndarray, float] | None,
                        cell: float, layers: int) -> np.ndarray:
    """The object as a column down to the support plane (``support``: normal (3,), offset [m], the plane
    ``n . x = offset``): the points' footprint on the plane in ``cell``-sized squares, each filled from the plane
    to the highest point above it with ``layers`` evenly spaced points at the square's mean position, so that
    every part of the object weighs by its volume, not by how many points the camera saw of it. The points as
    they are without a plane, with ``layers`` 0, or when none lies above the plane."""
    p = np.asarray(points_world, dtype=float)
    if support is None or layers == 0:
        return p
    n = np.asarray(support[0], dtype=float)
    norm = float(np.linalg.norm(n))
    if not (n.shape == (3,) and np.all(np.isfinite(n)) and norm > 0 and np.isfinite(support[1])):
        raise SearchError(f"the support plane needs a finite non-zero normal and offset, got {support}")
    n = n / norm
    h = p @ n - float(support[1]) / norm
    keep = h > 0.0
    if not keep.any():
        return p
    p, h = p[keep], h[keep]
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    cells = np.floor(np.column_stack([p @ u, p @ v]) / cell).astype(np.int64)
    _, which = np.unique(cells, axis=0, return_inverse=True)
    which = which.reshape(-1)
    k = int(which.max()) + 1
    top = np.zeros(k)
    np.maximum.at(top, which, h)
    count = np.bincount(which, minlength=k).astype(float)
    foot = np.zeros((k, 3))
    np.add.at(foot, which, p - h[:, None] * n)
    foot /= count[:, None]
    f = (np.arange(layers) + 0.5) / layers
    return (foot[:, None, :] + (top[:, None] * f[None, :])[:, :, None] * n).reshape(-1, 3)


def orthogonal_grasps(
    points_world: np.ndarray, hand_geom: HandGeometry, config: OrthogonalConfig = OrthogonalConfig(),
    support: tuple[np.ndarray, float] | None = None,
) -> list[PalmTarget]:
    """Target palm poses for the segment's (N, 3) world points, in order of preference (see module doc).

    The hand geometry enters through the palm frame: its origin is the palm surface, so the palm is placed at
    the points' extent; ``config.standoff`` adds clearance. ``support``: the support plane (unit normal,
    offset) the points are completed down to (``config.column_cell``, ``column_layers``), or None.
    """
    del hand_geom  # the palmar distance depends on the hand only through the palm frame's origin
    p = np.asarray(points_world, dtype=float)
    if len(p) < config.min_points:
        raise SearchError(f"orthogonal planner needs >= {config.min_points} points, got {len(p)}")
    p = complete_to_support(p, support, config.column_cell, config.column_layers)
    pa = principal_axes(p)
    mid = pa.centroid
    up = np.array([0.0, 0.0, 1.0])
    away = mid - np.asarray(config.base_position_world, dtype=float)
    away[2] = 0.0
    norm = np.linalg.norm(away)
    away = away / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    targets: list[PalmTarget] = []
    for order in config.axis_orders:
        i_y, i_app, _ = order
        a_app = pa.axes[i_app]
        signed = []
        for sign in (1, -1):
            out = sign * a_app
            if out[2] > config.max_out_up:
                continue  # from below the table
            preference = float(out @ (away - up))
            if preference < -config.far_side_tol:
                continue  # from the far side, pointing back at the robot, and not from above
            signed.append((preference, sign, out))
        for _, sign, out in sorted(signed, key=lambda s: -s[0]):
            y = pa.axes[i_y] - (pa.axes[i_y] @ out) * out
            y /= np.linalg.norm(y)
            if y @ up < 0.0 or (abs(y @ up) < 1e-9 and y @ away < 0.0):
                y = -y  # vertical points up (or away from the robot when horizontal)
            x = np.cross(y, out)
            distance = float(np.max((p - mid) @ -out)) + config.standoff  # Algorithm 1, P' on the palm side
            T = np.eye(4)
            T[:3, 0], T[:3, 1], T[:3, 2] = x, y, out
            T[:3, 3] = mid - distance * out
            targets.append(PalmTarget(T_world_palm=T, axis_order=tuple(order), approach_sign=sign,
                                      palmar_distance=distance, midpoint_world=mid))
    return targets


def slide_targets(points_world: np.ndarray, target: PalmTarget, config: OrthogonalConfig = OrthogonalConfig(),
                  support: tuple[np.ndarray, float] | None = None) -> list[PalmTarget]:
    """``target`` slid along its hand Y axis (the palm's y), nearest first: offsets ``slide_step`` x 1, -1, 2, -2,
    ... ``slide_steps``, kept while the slid midpoint lies inside the points' extent along y by at least half a
    step; each faces the same way, its palm at Algorithm 1's distance over the (completed) points within
    ``slide_band`` of it along y, plus ``config.standoff``. Empty with ``slide_steps`` 0."""
    p = complete_to_support(np.asarray(points_world, dtype=float), support, config.column_cell, config.column_layers)
    T0 = np.asarray(target.T_world_palm)
    y, out = T0[:3, 1], T0[:3, 2]
    mid = np.asarray(target.midpoint_world) - target.slide * y
    along = (p - mid) @ y
    lo, hi = float(along.min()), float(along.max())
    slid: list[PalmTarget] = []
    for k in range(1, config.slide_steps + 1):
        for sign in (1, -1):
            offset = sign * k * config.slide_step
            if not lo + 0.5 * config.slide_step <= offset <= hi - 0.5 * config.slide_step:
                continue
            near = p[np.abs(along - offset) <= config.slide_band]
            if len(near) < config.min_points:
                continue
            m = mid + offset * y
            distance = float(np.max((near - m) @ -out)) + config.standoff
            T = T0.copy()
            T[:3, 3] = m - distance * out
            slid.append(PalmTarget(T_world_palm=T, axis_order=target.axis_order, approach_sign=target.approach_sign,
                                   palmar_distance=distance, midpoint_world=m, slide=offset))
    return slid


def stack_poses(targets: list[PalmTarget]) -> np.ndarray:
    """The targets' palm poses as one (P, 4, 4) array, in the list's order."""
    if not targets:
        return np.zeros((0, 4, 4))
    return np.stack([t.T_world_palm for t in targets])
