"""STAIR 1's dishwasher (seed 000 section 6.5): the pulled-out lower rack in front of the arm, tines in rows, and
plates standing between them; composed around ``robot.xml`` with ``mujoco.MjSpec``.

Layout (world frame as the robot's: z up, +x forward; chosen, and why):

- the rack: a 0.40 (x) x 0.50 (y) m wire basket whose floor is 0.15 m above the floor (a pulled-out lower
  rack), its near edge 0.14 m in front of the arm's base axis (just clear of the pedestal): the Katana's
  reach (0.33 m shoulder to wrist, the wrist 0.22 m behind the palm) takes plates standing in its first rows
  from above;
- tines: 3 mm-radius rods 8 cm tall in rows along x, the rows 4 cm apart in y (a 3.4 cm slot between two
  rods); a plate stands in a slot, leaning on the tines;
- plates: solid discs, 22-26 cm across and 1.6-2.2 cm thick (a dinner plate's rim to foot height, the
  thickness the plates close across), porcelain density 2400 kg/m^3 scaled by 0.25 for the disc being solid
  where a plate is a shell (0.36-0.70 kg; dinner plates weigh 0.4-0.7 kg), sliding friction 0.5 (glazed,
  wet); the disc's
  plane is the xz plane (its face normal along y), so a top grasp closes across its thickness.

Contact pairs with the gripper's plates and the rack use the geometric mean of the two frictions (never above
1.0, DESIGN.md "physics stays honest"), as the STAIR 2 world does (``adapters.stair2.world.pair_friction``).
Bowls and mugs (mugs with handles by convex decomposition) are issue #14's next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from stairgrasp.adapters.stair2.world import pair_friction

from .robot import MJCF_PATH

__all__ = ["DishwasherError", "PlateSpec", "Rack", "build_dishwasher", "random_plates"]

GRAVITY = (0.0, 0.0, -9.81)
TORSIONAL, ROLLING = 0.005, 0.0001
PAD_GEOMS = ("plate_left_geom", "plate_right_geom", "gripper_body_geom")
PLATE_DENSITY = 2400.0 * 0.25  # [kg/m^3] porcelain, scaled for a solid disc standing in for a plate's shell
PLATE_FRICTION = 0.5


class DishwasherError(ValueError):
    """A rack or plate layout that cannot be built."""


@dataclass(frozen=True)
class Rack:
    """The lower rack [m]: its near edge and floor, size, tine rows."""

    near_x: float = 0.14
    floor_z: float = 0.15
    size: tuple[float, float] = (0.40, 0.50)
    tine_radius: float = 0.003
    tine_height: float = 0.08
    row_pitch: float = 0.04  # between tine rows along y
    tine_pitch: float = 0.05  # between tines along a row (x)
    friction: float = 0.6  # plastic-coated wire

    def __post_init__(self) -> None:
        if not (self.size[0] > 0 and self.size[1] > 0 and self.row_pitch > 2 * self.tine_radius
                and self.tine_pitch > 0 and self.floor_z >= 0 and 0.0 <= self.friction <= 1.0):
            raise DishwasherError(f"a rack needs positive sizes and pitches wider than a tine, got {self}")

    def slots(self) -> np.ndarray:
        """(S,) y [m] of the slots' centres (between neighbouring tine rows)."""
        rows = self.row_ys()
        return 0.5 * (rows[1:] + rows[:-1])

    def row_ys(self) -> np.ndarray:
        half = self.size[1] / 2
        n = int(math.floor(self.size[1] / self.row_pitch))
        return (np.arange(n + 1) - n / 2) * self.row_pitch if n * self.row_pitch <= 2 * half else np.zeros(1)


@dataclass(frozen=True)
class PlateSpec:
    """One plate standing in a slot: its centre's x and the slot's y [m], diameter and thickness [m]."""

    name: str
    x: float
    y: float
    diameter: float
    thickness: float

    @property
    def mass(self) -> float:
        return PLATE_DENSITY * math.pi * (self.diameter / 2) ** 2 * self.thickness


def random_plates(rng: np.random.Generator, rack: Rack = Rack(), n: int = 3) -> tuple[PlateSpec, ...]:
    """``n`` plates in distinct slots of the rack's near half, at random x along the slot, diameters 22-26 cm and
    thicknesses 1.6-2.2 cm."""
    slots = rack.slots()
    if n > len(slots) // 2:
        raise DishwasherError(f"{n} plates need {2 * n} slots (every other one), the rack has {len(slots)}")
    picks = np.sort(rng.choice(np.arange(0, len(slots), 2), size=n, replace=False))
    plates = []
    for k, s in enumerate(picks):
        d = float(rng.uniform(0.22, 0.26))
        x = float(rack.near_x + d / 2 + rng.uniform(0.0, 0.04))
        plates.append(PlateSpec(f"plate{k}", x, float(slots[s]), d, float(rng.uniform(0.016, 0.022))))
    return tuple(plates)


@dataclass(frozen=True)
class Dishwasher:
    """A built world: the MuJoCo model, its data, and what was placed."""

    model: mujoco.MjModel
    data: mujoco.MjData
    rack: Rack
    plates: tuple[PlateSpec, ...] = field(default=())

    def plate_pose(self, name: str) -> np.ndarray:
        """(4, 4) the plate's world pose (its disc axis is the pose's y axis)."""
        b = self.model.body(f"obj_{name}")
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[b.id].reshape(3, 3)
        T[:3, 3] = self.data.xpos[b.id]
        return T


def build_dishwasher(plates: tuple[PlateSpec, ...], rack: Rack = Rack(), robot_xml: str | None = None) -> Dishwasher:
    """The robot, the floor, the rack with its tines and the plates standing in their slots (at rest after
    ``settle`` seconds of simulation: call ``settle``)."""
    spec = mujoco.MjSpec.from_file(str(robot_xml or MJCF_PATH))
    spec.option.gravity = np.array(GRAVITY)
    wb = spec.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.1], rgba=[0.5, 0.5, 0.5, 1])
    sx, sy = rack.size
    cx = rack.near_x + sx / 2
    body = wb.add_body(name="rack", pos=[cx, 0.0, 0.0])
    friction = [rack.friction, TORSIONAL, ROLLING]
    body.add_geom(name="rack_floor", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, 0.005],
                  pos=[0.0, 0.0, rack.floor_z - 0.005], friction=friction, rgba=[0.8, 0.8, 0.85, 1])
    tines = []
    xs = np.arange(-sx / 2 + rack.tine_pitch / 2, sx / 2, rack.tine_pitch)
    for i, y in enumerate(rack.row_ys()):
        for j, x in enumerate(xs):
            name = f"tine_{i}_{j}"
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                          size=[rack.tine_radius, rack.tine_height / 2 - rack.tine_radius, 0.0],
                          pos=[float(x), float(y), rack.floor_z + rack.tine_height / 2], friction=friction,
                          rgba=[0.8, 0.8, 0.85, 1])
            tines.append(name)
    surfaces = [(g, 0.8) for g in PAD_GEOMS] + [("rack_floor", rack.friction)] + [(t, rack.friction) for t in tines]
    for p in plates:
        if not (rack.near_x + p.diameter / 2 <= p.x <= rack.near_x + sx - p.diameter / 2):
            raise DishwasherError(f"{p.name} does not fit on the rack at x = {p.x}")
        b = wb.add_body(name=f"obj_{p.name}", pos=[p.x, p.y, rack.floor_z + p.diameter / 2 + 0.002])
        b.add_freejoint(name=f"obj_{p.name}_free")
        gname = f"obj_{p.name}_g0"
        # a cylinder along y: the disc's axis across the slot
        b.add_geom(name=gname, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[p.diameter / 2, p.thickness / 2, 0.0],
                   quat=[math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0], density=PLATE_DENSITY,
                   friction=[PLATE_FRICTION, TORSIONAL, ROLLING], condim=4, rgba=[0.95, 0.95, 0.9, 1])
        for sname, mu in surfaces:
            f = pair_friction(mu, PLATE_FRICTION)
            spec.add_pair(name=f"pair_{sname}_{gname}", geomname1=sname, geomname2=gname, condim=4,
                          friction=[f, f, TORSIONAL, ROLLING, ROLLING])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return Dishwasher(model, data, rack, tuple(plates))


def settle(world: Dishwasher, seconds: float = 1.0, q_arm: np.ndarray | None = None) -> None:
    """Step the world with the arm held (servos at ``q_arm``, default the model's qpos0) and the gripper open."""
    m, d = world.model, world.data
    arm = [m.actuator(f"j{k}").id for k in range(1, 6)]
    if q_arm is not None:
        for k, a in enumerate(arm):
            d.qpos[m.jnt_qposadr[m.joint(f"j{k + 1}").id]] = q_arm[k]
            d.ctrl[a] = q_arm[k]
    d.ctrl[m.actuator("plate_motor").id] = 0.0
    mujoco.mj_forward(m, d)
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
