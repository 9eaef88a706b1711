"""The scene a plan is made in: the world-frame cloud as coal octrees, with and without the target object.

The target segment's points are an obstacle for the whole transit and for the arm throughout; near the grasp
the hand must touch them, so the approach's contact zone and the lift check the hand against the scene
without them (and the lift checks the arm without them too: the object moves with the hand).
Each obstacle keeps its points, from which the checker builds its occupancy grid (``occupancy.Occupancy``);
a kd-tree of the points (the broad phase when there is no grid) is built only when asked for.
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from stairgrasp.services.planning.errors import PlanningError
from stairgrasp.services.robot_model import Obstacle, RobotModelError, obstacle_from_points, support_plane_points

__all__ = ["PlanningScene", "SceneObstacle"]

_tokens = itertools.count(1)


class SceneObstacle:
    """One obstacle: a coal octree (or None when empty) and the points it was built from.

    Attributes:
        obstacle: coal collision object, or None for nothing. Built from the points on first use: the
            checker's occupancy grid (from the points) clears most shapes, and coal is asked only about the
            rest, so a plan whose checks the grid all clears never builds the octree.
        points: (N, 3) world points [m] the octree is built from (read-only), or None for an obstacle given
            ready-made.
        resolution: the octree's leaf size [m] (0 when not built from points).
        empty: nothing to collide with.
    """

    def __init__(self, obstacle: Obstacle, points: np.ndarray | None = None, resolution: float = 0.0) -> None:
        self._given = obstacle
        self.points = points
        self.resolution = float(resolution)
        self._lock = threading.Lock()

    @classmethod
    def from_points(cls, points_world: np.ndarray, resolution: float) -> "SceneObstacle":
        if len(points_world) == 0:
            return cls(None)
        points = np.array(points_world, dtype=np.float64)
        points.setflags(write=False)
        return cls(None, points, float(resolution))

    @property
    def built(self) -> bool:
        """Whether the octree exists (given, or built from the points on a first use)."""
        return self._given is not None

    @property
    def empty(self) -> bool:
        return self._given is None and self.points is None

    @property
    def obstacle(self) -> Obstacle:
        if self._given is None and self.points is not None:
            with self._lock:
                if self._given is None:
                    self._given = obstacle_from_points(self.points, self.resolution)
        return self._given

    @cached_property
    def tree(self) -> cKDTree | None:
        """kd-tree of the points (built on first use), or None (no points: no broad phase, coal decides)."""
        return None if self.points is None else cKDTree(self.points)

    @property
    def inflation(self) -> float:
        """How far an occupied octree cell reaches beyond its point [m] (the cell's diagonal)."""
        return float(np.sqrt(3.0) * self.resolution)


@dataclass(frozen=True)
class PlanningScene:
    """A scene: everything (``full``), everything but the target segment (``without_target``) and, with a
    support plane, everything but the target and the plane's points (``on_support``: what the fingertips meet
    near the grasp, where they may rest on the table, ``plan``).

    ``token`` identifies the scene for the roadmap's validity caches (a new scene, a new token).
    """

    full: SceneObstacle
    without_target: SceneObstacle
    token: int = field(default_factory=lambda: next(_tokens))
    on_support: SceneObstacle | None = None

    @classmethod
    def from_points(cls, points_world: np.ndarray, labels: np.ndarray | None = None,
                    target_segment: int | None = None, resolution: float = 0.01,
                    plane: tuple[np.ndarray, float] | None = None, band: float = 0.015) -> "PlanningScene":
        """From a world cloud (N, 3) [m] and per-point segment labels (N,); the points labelled
        ``target_segment`` are the object to grasp. ``plane`` (unit normal (3,), offset [m]): the support plane;
        its points are those labelled -1 (support or none) at most ``band`` [m] above it or anywhere below
        (``robot_model.support_plane_points``, search's rule too), left out of ``on_support``."""
        p = np.asarray(points_world, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise PlanningError(f"points must be a finite (N, 3) array, got shape {p.shape}")
        if not resolution > 0:
            raise PlanningError(f"octree resolution must be > 0 m, got {resolution}")
        keep = np.ones(len(p), dtype=bool)
        if target_segment is not None:
            if labels is None or np.shape(labels) != (len(p),):
                raise PlanningError(f"a target segment needs labels of shape ({len(p)},), got "
                                    f"{None if labels is None else np.shape(labels)}")
            keep = np.asarray(labels) != target_segment
        full = SceneObstacle.from_points(p, resolution)
        rest = full if keep.all() else SceneObstacle.from_points(p[keep], resolution)
        on_support = None
        if plane is not None and labels is not None:
            try:
                on_plane = support_plane_points(p, labels, plane[0], plane[1], band)
            except RobotModelError as e:
                raise PlanningError(str(e)) from None
            on_support = SceneObstacle.from_points(p[keep & ~on_plane], resolution)
        return cls(full, rest, on_support=on_support)

    @classmethod
    def from_obstacle(cls, obstacle: Obstacle) -> "PlanningScene":
        """From a ready coal obstacle (no target separation and no broad phase: slower)."""
        o = SceneObstacle(obstacle)
        return cls(o, o)

    @classmethod
    def empty(cls) -> "PlanningScene":
        o = SceneObstacle(None)
        return cls(o, o)
