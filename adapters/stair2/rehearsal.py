"""Rehearsal: grasps tried on a simulated copy of the perceived object before the robot commits to one.

The copy is built from what the camera saw and nothing else: the target segment's points (as they travel on
the wire), the perceived support plane, and assumed material values. It never reads the simulated world's
objects, so it is the same for the simulated robot and for a real one (the real WAM's adapter can run it on
the same MJCF).

The perceived object (``perceived_object``, ``RehearsalConfig.model``):

- ``hull`` (the default): the convex hull of the segment's points and of their projections onto the support
  plane, a *column hull*: the object as seen from above extruded down to the table, because the camera sees
  the top and the near side and nothing of the far side or below. Concavities (a helmet's inside, an L's
  corner, a coil's hole) are filled, so a grasp that needs them fails in the rehearsal.
- ``columns``: a height map of boxes on ``cell`` (1.5 cm) cells, each as high as the highest point in it,
  one-cell gaps closed: it keeps holes and inside corners but not the far side. Measured on the single suite
  it held fewer objects than ``hull`` (docs/results.md "rehearsal"): its cells overshoot the edges, so convex
  objects come out 4-54% fatter than their hull; it is not the default.
- ``auto``: the columns where their volume is below ``concave_ratio`` (0.9) of the hull's (a hole or an inside
  corner: the coil's 0.48-0.54, the ski boot's 0.78-0.82, an upturned helmet's 0.76; every convex bench class
  1.04 or more), the hull elsewhere.

Either is a rigid solid of ``density`` (500 kg/m^3: between the bench's cardboard and foam and its plastic and
fruit), at most ``max_mass`` (1 kg: a mass prior; a larger copy is made lighter, as the household objects the
hand is for are), with sliding friction ``friction`` 0.6 (below most real pairs). The hand's pad friction is
the robot description's.

Each grasp runs as the simulated robot's fast trial (``trials.run_trial``: the arm placed at the pre-grasp,
the guarded approach along the planner's approach chain, close, lift 15 cm, hold, shake) but held 2 s after
the lift as the full trial is (the fast trial's 0.3 s let slow slips through), in a world of the robot, a
table at the plane's height under the adapter's known table footprint, and the copy. The approach chain is
the planner's (``services.planning.approach_chain`` with the planning defaults), so no IK is solved that
planning would not solve.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from stairgrasp.services.validation import require_positive

from .scene import DENSITY_RANGE, ObjectSpec, Placement, Pose2D, Scene, Table
from .objects import ShapeSpec, hull_volume
from .trials import Grasp, TrialConfig, TrialResult, run_trial
from .world import SimWorld

__all__ = ["Rehearsal", "RehearsalConfig", "RehearsalError", "RehearsalRun", "perceived_object"]

log = logging.getLogger(__name__)


class RehearsalError(ValueError):
    """The rehearsal's inputs cannot make an object (too few points, a flat segment, no plane below it)."""


@dataclass(frozen=True)
class RehearsalConfig:
    """How the perceived copy is made and tried.

    Attributes:
        density: the copy's assumed density [kg/m^3].
        friction: the copy's sliding friction (the hand's pad friction stays robot.xml's).
        max_points: the segment's points used for the hull, subsampled evenly [count].
        min_height: a segment lower than this above the plane gives no copy [m].
        max_mass: the copy's mass prior: a copy heavier than this at ``density`` gets a lower density [kg].
        model: ``hull``, ``columns`` or ``auto`` (the module docstring).
        cell: the ``columns`` model's grid cell [m].
        concave_ratio: ``auto`` takes the columns when their volume is below this share of the hull's.
        trial: the trial's settings (the fast trial, held ``hold_s`` after the lift as a full trial is).
    """

    density: float = 800.0
    friction: float = 0.5
    max_points: int = 4096
    min_height: float = 0.005
    max_mass: float = 1.0
    model: str = "hull"
    cell: float = 0.015
    concave_ratio: float = 0.9
    trial: TrialConfig = field(default_factory=lambda: TrialConfig(fast_hold_s=TrialConfig().hold_s))

    def __post_init__(self) -> None:
        require_positive(self, ("density", "friction", "max_points", "min_height", "cell", "max_mass"),
                         RehearsalError)
        if self.model not in ("hull", "columns", "auto"):
            raise RehearsalError(f"model must be 'hull', 'columns' or 'auto', got {self.model!r}")
        if self.friction > 1.0:
            raise RehearsalError(f"friction must be <= 1.0 (DESIGN.md), got {self.friction}")


def perceived_object(points: np.ndarray, plane_normal: np.ndarray, plane_offset: float,
                     config: RehearsalConfig = RehearsalConfig()) -> tuple[ObjectSpec, float]:
    """The copy of ``points`` (N, 3) [m, world] standing on the plane ``n . p = offset`` (n up, the wire's
    ``Plane``), ``config.model``'s, as a scene object at its place, and the plane's height under it [m].
    Raises ``RehearsalError``."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if P.shape[0] < 4:
        raise RehearsalError(f"the target has {P.shape[0]} points; a copy needs at least 4")
    if P.shape[0] > config.max_points:
        P = P[np.linspace(0, P.shape[0] - 1, config.max_points).round().astype(np.intp)]
    n = np.asarray(plane_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    if n[2] < 0.5:
        raise RehearsalError(f"the support plane's normal {n.round(3).tolist()} is not up")
    xy = P[:, :2].mean(axis=0)
    table_z = float((plane_offset - n[0] * xy[0] - n[1] * xy[1]) / n[2])
    height = float(P[:, 2].max() - table_z)
    if height < config.min_height:
        raise RehearsalError(f"the target rises {1e3 * height:.1f} mm above the plane; at least "
                             f"{1e3 * config.min_height:.0f} mm gives a copy")
    if config.model == "columns":
        return _columns(P, table_z, config), table_z
    hull = _column_hull(P, table_z, config)
    if config.model == "auto":
        columns = _columns(P, table_z, config)
        if _volume(columns) < config.concave_ratio * _volume(hull):  # a hole or an inside corner: keep it
            return columns, table_z
    return hull, table_z


def _volume(obj: ObjectSpec) -> float:
    return float(sum(hull_volume(np.asarray(v)) for v in obj.shape.get("parts")))  # type: ignore[union-attr]


def _column_hull(P: np.ndarray, table_z: float, config: RehearsalConfig) -> ObjectSpec:
    """The convex hull of ``P`` and of its projection onto the plane at ``table_z``."""
    Q = np.vstack([P, np.column_stack([P[:, :2], np.full(P.shape[0], table_z)])])
    Q[:, 2] = np.maximum(Q[:, 2], table_z)  # points under the plane (noise) rest on it
    if hull_volume(Q) < 1e-9:
        raise RehearsalError("the target's points span no volume")
    from scipy.spatial import ConvexHull

    V = Q[ConvexHull(Q).vertices]
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre = (lo[:2] + hi[:2]) / 2.0
    local = V - np.array([centre[0], centre[1], table_z])
    shape = ShapeSpec("hulls", (("parts", (tuple(tuple(float(c) for c in row) for row in local),)),))
    return ObjectSpec(name="perceived", shape=shape, density=config.density, friction=config.friction,
                      pose=Pose2D(float(centre[0]), float(centre[1]), 0.0), rgba=(0.5, 0.8, 0.5, 1.0))


def _columns(P: np.ndarray, table_z: float, config: RehearsalConfig) -> ObjectSpec:
    """The height map of ``P`` on a ``config.cell`` grid (each cell the highest point in it; one-cell gaps
    closed), as boxes standing on the plane, runs of cells along x of about one height merged."""
    from scipy import ndimage

    c = config.cell
    lo = P[:, :2].min(axis=0)
    ij = np.floor((P[:, :2] - lo) / c).astype(np.intp)
    shape = tuple(ij.max(axis=0) + 1)
    height = np.zeros(shape)
    np.maximum.at(height, (ij[:, 0], ij[:, 1]), P[:, 2] - table_z)
    occupied = height > config.min_height
    closed = ndimage.binary_closing(np.pad(occupied, 1), structure=np.ones((3, 3)))[1:-1, 1:-1]
    filled = ndimage.grey_dilation(height, size=(3, 3))
    height = np.where(occupied, height, np.where(closed, filled, 0.0))
    parts = []
    for i in range(shape[0]):
        j = 0
        while j < shape[1]:
            if height[i, j] <= config.min_height:
                j += 1
                continue
            k = j + 1
            while k < shape[1] and height[i, k] > config.min_height and abs(height[i, k] - height[i, j]) < 0.005:
                k += 1
            h = float(height[i, j:k].max())
            x0, x1 = lo[0] + i * c, lo[0] + (i + 1) * c
            y0, y1 = lo[1] + j * c, lo[1] + k * c
            parts.append(np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (0.0, h)]))
            j = k
    if not parts:
        raise RehearsalError("the target's height map has no cell above the plane")
    V = np.concatenate(parts)
    centre = (V[:, :2].min(axis=0) + V[:, :2].max(axis=0)) / 2.0
    local = tuple(tuple(tuple(float(v) for v in row) for row in part - [centre[0], centre[1], 0.0])
                  for part in parts)
    return ObjectSpec(name="perceived", shape=ShapeSpec("hulls", (("parts", local),)), density=config.density,
                      friction=config.friction, pose=Pose2D(float(centre[0]), float(centre[1]), 0.0),
                      rgba=(0.5, 0.8, 0.5, 1.0))


@dataclass(frozen=True)
class RehearsalRun:
    """What one rehearsal tried: each grasp's trial (in order; fewer than given when it stopped at the first
    that held), the copy's mass [kg] and the wall time [s]."""

    results: tuple[TrialResult, ...]
    mass: float
    wall_s: float


class Rehearsal:
    """Tries grasps on perceived copies, in a private world (never the adapter's own). Not thread-safe."""

    def __init__(self, table: Table, config: RehearsalConfig = RehearsalConfig()) -> None:
        self.table = table
        self.config = config
        self._world: SimWorld | None = None

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None

    def scene(self, points: np.ndarray, plane_normal: np.ndarray, plane_offset: float) -> Scene:
        """The rehearsal's scene: the table footprint at the perceived plane's height, the perceived copy."""
        obj, table_z = perceived_object(points, plane_normal, plane_offset, self.config)
        volume = _volume(obj)
        if volume * obj.density > self.config.max_mass:  # the mass prior: no heavier than max_mass
            obj = replace(obj, density=max(DENSITY_RANGE[0], self.config.max_mass / volume))
        table = replace(self.table, height=float(np.clip(table_z, 0.1, 2.0)))
        x, y = obj.pose.x, obj.pose.y  # type: ignore[union-attr]
        if not table.contains(np.array([x, y])).all():
            raise RehearsalError(f"the target at ({x:.2f}, {y:.2f}) m is not over the table top {table.size} "
                                 f"centred at {table.center}")
        c, s = np.asarray(table.center), np.asarray(table.size) / 2.0
        region = Placement(x_range=(c[0] - s[0], c[0] + s[0]), y_range=(c[1] - s[1], c[1] + s[1]))
        return Scene(name="rehearsal", table=table, placement=region, objects=(obj,))

    def run(self, points: np.ndarray, plane_normal: np.ndarray, plane_offset: float, grasps: Iterable[Grasp],
            stop_at_first_held: bool = True, stop: Callable[[], bool] | None = None) -> RehearsalRun:
        """Each grasp's fast trial on the copy of ``points``, in order (``grasps`` is read lazily: the ones
        after a stop are never made), from the same reset; stops after the
        first that holds when ``stop_at_first_held``, and before the next grasp when ``stop()`` says so (a
        deadline). Raises ``RehearsalError``."""
        t0 = time.perf_counter()
        scene = self.scene(points, plane_normal, plane_offset)
        if self._world is None:
            self._world = SimWorld.from_scene(scene, seed=0)
        results: list[TrialResult] = []
        for grasp in grasps:
            if stop is not None and results and stop():
                break
            self._world.reset(scene, seed=0)
            r = run_trial(self._world, grasp, self.config.trial, fast=True)
            results.append(r)
            if r.held and stop_at_first_held:
                break
        mass = float(self._world.model.body_mass[self._world._obj_body[0]])
        wall = time.perf_counter() - t0
        log.info("rehearsal: %d grasps tried, %d held, copy %.3f kg, %.2f s", len(results),
                 sum(r.held for r in results), mass, wall)
        return RehearsalRun(tuple(results), mass, wall)

