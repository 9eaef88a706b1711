"""The simulated STAIR 2 world: robot.xml + floor + table + objects + the time-of-flight camera, in MuJoCo.

The world is composed with ``mujoco.MjSpec`` around the robot's own MJCF, so ``robot.xml`` stays the single
source of truth for the arm and hand: the composer only adds bodies to the world body (a floor plane, the
table, one free body per object, the camera site) and enforces gravity 9.81 m/s^2 down (DESIGN.md "Simulation
and how a grasp is judged"). Object contacts use ``condim`` 4 (sliding + torsional friction, MuJoCo's default
coefficients 0.005 torsional, 0.0001 rolling) with the scene's sliding friction. **Pair rule**: every hand geom x
object geom and table top x object geom is an explicit MuJoCo ``<pair>`` (which replaces the dynamic contact of
the same geoms) whose sliding friction is the geometric mean of the two geoms' coefficients,
sqrt(mu_1 mu_2) (``pair_friction``; Box2D's mixing rule). A hand pair's ``solref``/``solimp`` are the object's
(a compliant object is soft under a finger); a table pair keeps MuJoCo's rigid defaults (the support spreads an
object's weight over a face, so real foam barely compresses there, while MuJoCo's few contact points would
sink it). Other pairs (object-object, arm, floor) keep
MuJoCo's rule, the larger of the two coefficients, all <= 1.0. The hand's pad friction is robot.xml's (class
``bh_pad``) unless ``WorldConfig.pad_friction`` or the scene's ``pad_friction`` replaces it.

The camera (``camera.py``) is fixed on the robot frame, above and behind the arm and looking down at the table,
as STAIR's SwissRanger is (seed 000 section 3.1, figure 3.1a): by default 0.20 m behind the ``base`` body
(the J1/J2 axes, 1.05 m above the floor in robot.xml), 0.50 m above it, optical axis in the x-z plane tilted 45
degrees below horizontal. With the table top at 0.75 m the axis meets it at x = 0.60 m, about 1.1 m away, and
the image spans it from x = 0.18 m to beyond its far edge (1.15 m), about +-0.5 m wide at its centre. The site ``tof_camera`` carries
its frame with OpenCV axes (x right, y down, z forward); a MuJoCo camera ``tof_view`` (OpenGL axes) shows the
same view in a viewer.

``StaticWorld`` is the other world here: fixed primitive geoms (a floor, a table slab, objects given as parts
in world coordinates), no robot and no physics, in which the same camera casts synthetic frames with their
ground truth (the perception training scenes).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from .camera import DepthFrame, ToFCamera, ToFConfig
from .hand_control import set_hand as _set_hand
from .objects import Part
from .robot import BARRETT_HAND, MJCF_PATH, STAIR2
from .scene import MAX_FRICTION, ObjectSpec, Pose2D, Scene, SceneError, load_scene, object_parts, place_objects

__all__ = ["CameraMount", "LabelledFrame", "ROBOT_XML", "SimWorld", "StaticWorld", "WorldConfig", "WorldError",
           "add_object_body", "build_world_spec", "pair_friction"]

log = logging.getLogger(__name__)

ROBOT_XML = MJCF_PATH
GRAVITY = (0.0, 0.0, -9.81)
ARM_JOINTS = STAIR2.arm_joints
PARKED_XY = (-2.0, 2.5)  # where removed objects go: the floor behind the robot, out of the camera's view [m]
PARKED_SPACING = 0.45  # [m] along -y between parked objects, so that they never touch
PARKED_DROP_Z = 0.3  # [m] parked objects are dropped from this height onto the floor
HAND_ROOT_BODY = "bh_palm"  # the hand's root body in robot.xml: its subtree's geoms carry the pad friction
TORSIONAL, ROLLING = 0.005, 0.0001  # MuJoCo's default torsional and rolling coefficients
_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
    "hull": mujoco.mjtGeom.mjGEOM_MESH,
}


class WorldError(ValueError):
    """The world cannot be built or a request of it is malformed."""


@dataclass(frozen=True)
class CameraMount:
    """Camera pose relative to the robot's ``base`` body: offset (x back/forward, y, z up) [m] in the world
    axes, and the tilt of the optical axis below horizontal [deg] (looking along +x)."""

    offset_base: tuple[float, float, float] = (-0.20, 0.0, 0.50)
    tilt_deg: float = 45.0

    def __post_init__(self) -> None:
        if not 0.0 < self.tilt_deg < 90.0:
            raise WorldError(f"camera tilt must be in (0, 90) degrees below horizontal, got {self.tilt_deg}")

    def T_world_camera(self, p_world_base: np.ndarray) -> np.ndarray:
        """OpenCV camera pose (4, 4): z along (cos t, 0, -sin t), x = -world y, y = z cross x."""
        t = math.radians(self.tilt_deg)
        z = np.array([math.cos(t), 0.0, -math.sin(t)])
        x = np.array([0.0, -1.0, 0.0])
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = np.asarray(p_world_base, dtype=np.float64) + np.asarray(self.offset_base)
        return T


@dataclass(frozen=True)
class WorldConfig:
    """How a world is built and reset.

    Attributes:
        robot_xml: the robot's MJCF; None builds a world with no robot (table, objects, camera only).
        camera: sensor parameters; mount: where it sits.
        settle_s: simulated time objects are left to settle after placement [s].
        drop_height: objects are placed this far above the table and fall onto it [m].
        home_q_arm: the arm configuration during reset and settling (the WAM home pose, ROBOT_FACTS.md);
            None = the robot file's ``qpos0``. J4 is clipped to its 3.1 rad limit (the facts say 3.13).
        pad_friction: the hand's pad sliding friction in [0, 1]; None = robot.xml's (0.8). A scene's own
            ``pad_friction`` takes precedence.
    """

    robot_xml: Path | None = ROBOT_XML
    camera: ToFConfig = field(default_factory=ToFConfig)
    mount: CameraMount = field(default_factory=CameraMount)
    settle_s: float = 0.4
    drop_height: float = 0.002
    home_q_arm: tuple[float, ...] | None = (0.0, -2.0, 0.0, 3.1, 0.0, 0.0, 0.0)
    pad_friction: float | None = None

    def __post_init__(self) -> None:
        if not self.settle_s >= 0.0 or not 0.0 <= self.drop_height <= 0.1:
            raise WorldError(f"settle_s must be >= 0 and drop_height in [0, 0.1] m, got {self}")
        if self.pad_friction is not None and not 0.0 <= self.pad_friction <= MAX_FRICTION:
            raise WorldError(f"pad_friction must be in [0, {MAX_FRICTION}] (DESIGN.md: physics stays honest), "
                             f"got {self.pad_friction}")


def pair_friction(mu_1: float, mu_2: float) -> float:
    """The sliding friction of an explicit contact pair: the geometric mean sqrt(mu_1 mu_2) of its geoms'
    coefficients (between the smaller and the larger, so never above 1.0 when both are <= 1.0)."""
    return math.sqrt(max(mu_1, 0.0) * max(mu_2, 0.0))


def _base_position(robot_xml: Path) -> np.ndarray:
    """World position of the robot's ``base`` body at qpos0 (the DH base frame). Shape (3,) [m]."""
    model = mujoco.MjModel.from_xml_path(str(robot_xml))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    if bid < 0:
        raise WorldError(f"{robot_xml}: no body named 'base' (docs/architecture.md robot description contract)")
    return data.xpos[bid].copy()


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(-1))
    return q



def add_object_body(spec: mujoco.MjSpec, o: ObjectSpec, pos: Sequence[float], surfaces: Sequence[tuple[str, float]],
                    quat_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0), rigid: Sequence[str] = ()) -> None:
    """Add object ``o`` to ``spec`` as a free body ``obj_<name>`` at ``pos`` [m] (its frame: resting on z = 0),
    one geom ``obj_<name>_g<k>`` per part (hulls and meshes as meshes), and a contact pair with each of
    ``surfaces`` ((geom name, sliding friction)) at the geometric mean of the two frictions; the object's
    ``solref`` / ``solimp`` apply to its pairs except with the ``rigid`` surfaces (a support spread over a face)."""
    body = spec.worldbody.add_body(name=f"obj_{o.name}", pos=list(pos), quat=list(quat_wxyz))
    body.add_freejoint(name=f"obj_{o.name}_free")
    soft = {k: list(v) for k, v in (("solref", o.solref), ("solimp", o.solimp)) if v is not None}
    for k, p in enumerate(object_parts(o)):
        gname = f"obj_{o.name}_g{k}"
        kw = dict(name=gname, type=_GEOM_TYPES[p.kind], pos=list(p.pos), quat=list(p.quat_wxyz),
                  density=o.density, friction=[o.friction, TORSIONAL, ROLLING], condim=4, rgba=list(o.rgba),
                  **soft)
        if p.kind == "mesh":
            mesh_name = f"obj_{o.name}_mesh{k}"
            spec.add_mesh(name=mesh_name, file=p.mesh_path, scale=[p.mesh_scale] * 3)
            kw["meshname"] = mesh_name
        elif p.kind == "hull":
            mesh_name = f"obj_{o.name}_hull{k}"
            spec.add_mesh(name=mesh_name, uservert=p.vertex_array().reshape(-1).tolist())
            kw["meshname"] = mesh_name
        else:
            kw["size"] = list(p.size) + [0.0] * (3 - len(p.size))
        body.add_geom(**kw)
        for sname, mu in surfaces:
            f = pair_friction(mu, o.friction)
            spec.add_pair(name=f"pair_{sname}_{gname}", geomname1=sname, geomname2=gname, condim=4,
                          friction=[f, f, TORSIONAL, ROLLING, ROLLING], **(soft if sname not in rigid else {}))

def build_world_spec(scene: Scene, config: WorldConfig = WorldConfig()) -> tuple[mujoco.MjSpec, float, np.ndarray]:
    """Compose the world's spec. Returns (spec, table top z [m], T_world_camera (4, 4)). Objects are created
    at their resting height above the table centre; ``SimWorld`` sets their poses."""
    if config.robot_xml is not None:
        robot_xml = Path(config.robot_xml)
        if not robot_xml.is_file():
            raise WorldError(f"robot description {robot_xml} does not exist")
        spec = mujoco.MjSpec.from_file(str(robot_xml))
        p_base = _base_position(robot_xml)
    else:
        spec = mujoco.MjSpec()
        p_base = np.array([0.0, 0.0, 0.75])
    spec.option.gravity = np.array(GRAVITY)
    table = scene.table
    top_z = float(table.height)

    wb = spec.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.1], rgba=[0.5, 0.5, 0.5, 1])
    tb = wb.add_body(name="table", pos=[table.center[0], table.center[1], 0.0])
    sx, sy = table.size
    friction = [table.friction, 0.005, 0.0001]
    tb.add_geom(name="table_top", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, table.thickness / 2],
                pos=[0.0, 0.0, top_z - table.thickness / 2], friction=friction, rgba=[0.55, 0.45, 0.35, 1])
    leg_h = top_z - table.thickness
    if leg_h > 0.01:
        for i, (lx, ly) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
            tb.add_geom(name=f"table_leg{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025, 0.025, leg_h / 2],
                        pos=[lx * (sx / 2 - 0.04), ly * (sy / 2 - 0.04), leg_h / 2], rgba=[0.4, 0.3, 0.25, 1])

    hand: list[tuple[str, float]] = []  # (geom name, sliding friction) of the hand's geoms
    if config.robot_xml is not None:
        pad = scene.pad_friction if scene.pad_friction is not None else config.pad_friction
        root = spec.body(HAND_ROOT_BODY)
        if root is None:
            raise WorldError(f"{config.robot_xml}: no body {HAND_ROOT_BODY!r} (the hand's root)")
        for g in root.find_all(mujoco.mjtObj.mjOBJ_GEOM):
            if pad is not None:
                g.friction = [pad, g.friction[1], g.friction[2]]
            hand.append((g.name, float(g.friction[0])))
    surfaces = [*hand, ("table_top", float(table.friction))]

    for o in scene.objects:
        add_object_body(spec, o, [table.center[0], table.center[1], top_z + 0.05], surfaces, rigid=("table_top",))

    T_world_camera = config.mount.T_world_camera(p_base)
    q_site = _quat_from_matrix(T_world_camera[:3, :3])
    wb.add_site(name="tof_camera", pos=T_world_camera[:3, 3].tolist(), quat=q_site.tolist(), size=[0.02, 0, 0])
    # MuJoCo cameras look along -z with y up: rotate the OpenCV frame by pi about its x axis
    R_gl = T_world_camera[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    wb.add_camera(name="tof_view", pos=T_world_camera[:3, 3].tolist(), quat=_quat_from_matrix(R_gl).tolist(),
                  fovy=config.camera.fov_y_deg)
    return spec, top_z, T_world_camera


class SimWorld:
    """A MuJoCo world built from a scene, with the arm, hand, table, objects and the ToF camera.

    Use as a context manager or call ``close()``. Build with ``SimWorld.from_scene(scene, seed)``.

    Attributes:
        model, data: the MuJoCo model and data.
        scene: the scene the world was built from.
        table_top_z: the table top's height [m].
        robot_geoms, hand_geoms, object_geoms: (ngeom,) bool masks; object_of_geom: (ngeom,) object index or -1.
        table_geom: the table top's geom id.
        arm_joints: the arm's joint names (``j1`` .. ``j7``) when a robot is present, else ().
    """

    def __init__(self, scene: Scene, seed: int = 0, config: WorldConfig = WorldConfig()) -> None:
        self.config = config
        self.scene = scene
        self._rng = np.random.default_rng(seed)
        self._build(scene)
        self.reset()

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_scene(cls, scene: Scene | str | Path, seed: int = 0, config: WorldConfig = WorldConfig()) -> SimWorld:
        """A world for a scene (a ``Scene``, a shipped scene name, or a scene file path), seeded."""
        return cls(load_scene(scene) if isinstance(scene, (str, Path)) else scene, seed=seed, config=config)

    def _build(self, scene: Scene) -> None:
        spec, self.table_top_z, T_world_camera = build_world_spec(scene, self.config)
        try:
            self.model = spec.compile()
        except ValueError as e:  # MuJoCo's compiler reports errors as ValueError with its message
            raise WorldError(f"scene {scene.name!r} does not compile with the robot: {e}") from e
        self.data = mujoco.MjData(self.model)
        self.scene = scene
        m = self.model
        self._obj_body = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"obj_{o.name}")
                                   for o in scene.objects])
        self._obj_qadr = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self._obj_body])
        self._obj_dadr = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self._obj_body])
        table_bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table")
        scene_bodies = {0, table_bid, *self._obj_body.tolist()}
        self.robot_geoms = np.array([int(b) not in scene_bodies for b in m.geom_bodyid], dtype=bool)
        self.object_geoms = np.isin(m.geom_bodyid, self._obj_body)
        self.object_of_geom = np.full(m.ngeom, -1, dtype=int)  # (ngeom,) object index, -1 = not an object
        for k, b in enumerate(self._obj_body):
            self.object_of_geom[m.geom_bodyid == b] = k
        self.hand_geoms = (self._subtree_geoms("palm") if self.config.robot_xml is not None
                           else np.zeros(m.ngeom, dtype=bool))
        self.table_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table_top")
        if self.config.robot_xml is not None:
            self.arm_joints = ARM_JOINTS
            self._arm_jid = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ARM_JOINTS])
            if np.any(self._arm_jid < 0):
                raise WorldError(f"robot file lacks arm joints {[j for j, i in zip(ARM_JOINTS, self._arm_jid) if i < 0]}")
            self.arm_qadr = m.jnt_qposadr[self._arm_jid]
            self.arm_dadr = m.jnt_dofadr[self._arm_jid]
            self.arm_actuators = self._actuators_for(self._arm_jid)
        else:
            self.arm_joints = ()
            self.arm_qadr = self.arm_dadr = self.arm_actuators = np.zeros(0, dtype=int)
        self.camera = ToFCamera(m, T_world_camera, self.config.camera, self.robot_geoms, self._rng)
        log.info("built world for scene %r: %d bodies, %d geoms, table top at %.3f m", scene.name, m.nbody,
                 m.ngeom, self.table_top_z)

    def _subtree_geoms(self, site: str) -> np.ndarray:
        """(ngeom,) bool: geoms on the body carrying ``site`` and on all its descendants (the hand)."""
        m = self.model
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid < 0:
            raise WorldError(f"the robot has no site {site!r} (docs/architecture.md robot description contract)")
        root = int(m.site_bodyid[sid])
        in_tree = np.zeros(m.nbody, dtype=bool)
        for b in range(m.nbody):  # parents precede children in MuJoCo's body order
            in_tree[b] = b == root or (b > 0 and in_tree[m.body_parentid[b]])
        return in_tree[m.geom_bodyid]

    def _actuators_for(self, joint_ids: np.ndarray) -> np.ndarray:
        """The actuator driving each joint (-1 where none)."""
        m = self.model
        out = np.full(len(joint_ids), -1, dtype=int)
        for a in range(m.nu):
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                hits = np.nonzero(joint_ids == m.actuator_trnid[a, 0])[0]
                if hits.size:
                    out[hits[0]] = a
        return out

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the simulation (the model and data are dropped)."""
        self.__dict__.pop("data", None)
        self.__dict__.pop("model", None)

    # ------------------------------------------------------------------ reset and placement

    def reset(self, scene: Scene | str | Path | None = None, seed: int | None = None) -> tuple[Pose2D, ...]:
        """Put the robot at home and the objects at fresh placements, then let them settle.

        A different ``scene`` rebuilds the model; ``seed`` reseeds the world's generator (placement and
        camera noise). Returns the placements drawn (object-frame origins on the table, before settling).
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.camera.rng = self._rng
        if scene is not None:
            scene = load_scene(scene) if isinstance(scene, (str, Path)) else scene
            if scene != self.scene:
                self._build(scene)
                self.camera.rng = self._rng
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        if self.config.robot_xml is not None and self.config.home_q_arm is not None:
            self.set_arm(np.asarray(self.config.home_q_arm))
        poses = place_objects(self.scene, self._rng)
        for k, pose in enumerate(poses):
            a = self._obj_qadr[k]
            d.qpos[a:a + 3] = (pose.x, pose.y, self.table_top_z + self.config.drop_height)
            d.qpos[a + 3:a + 7] = (math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2))
        mujoco.mj_forward(m, d)
        self.step(int(round(self.config.settle_s / m.opt.timestep)))
        self._objects_rest = self.object_positions()
        self._n_parked = 0
        return poses

    def remove_objects(self, names: Sequence[str]) -> None:
        """Take objects out of the world until the next ``reset``: each is parked at rest on the floor behind
        the robot (``PARKED_XY``, out of the camera's view, out of reach of the robot and the table), the
        parked ones ``PARKED_SPACING`` apart so that they never touch. Raises ``WorldError`` for an unknown
        name. The objects are dropped from ``PARKED_DROP_Z``: step the world to let them land."""
        unknown = [n for n in names if n not in self.object_names]
        if unknown:
            raise WorldError(f"no objects named {unknown} in the world; objects: {list(self.object_names)}")
        d = self.data
        for name in names:
            k = self.object_names.index(name)
            a, v = self._obj_qadr[k], self._obj_dadr[k]
            d.qpos[a:a + 7] = (PARKED_XY[0], PARKED_XY[1] - PARKED_SPACING * self._n_parked, PARKED_DROP_Z,
                               1.0, 0.0, 0.0, 0.0)
            d.qvel[v:v + 6] = 0.0
            self._n_parked += 1
        mujoco.mj_forward(self.model, d)

    def nudge_objects(self, dx: float, dy: float, dyaw: float) -> None:
        """Move every object rigidly in the table plane, as it rests: its origin by (``dx``, ``dy``) [m] and
        its orientation by ``dyaw`` [rad] about the world's z through its origin (a perception error of a few
        millimetres, for robustness trials); velocities kept (an object at rest has next to none). Raises ``WorldError`` for a step over 5 cm or
        0.5 rad (not a nudge)."""
        if not (math.hypot(dx, dy) <= 0.05 and abs(dyaw) <= 0.5):
            raise WorldError(f"a nudge moves at most 5 cm and 0.5 rad, got ({dx}, {dy}) m, {dyaw} rad")
        d = self.data
        q_turn = np.array([math.cos(dyaw / 2), 0.0, 0.0, math.sin(dyaw / 2)])
        for a in self._obj_qadr:
            d.qpos[a:a + 2] += (dx, dy)
            q = np.empty(4)
            mujoco.mju_mulQuat(q, q_turn, d.qpos[a + 3:a + 7].copy())
            d.qpos[a + 3:a + 7] = q
        mujoco.mj_forward(self.model, d)
        self._objects_rest = self.object_positions()

    # ------------------------------------------------------------------ state

    def state(self) -> np.ndarray:
        """The robot's joint positions: arm j1..j7 then the hand joints of ``hand_joint_names`` [rad]."""
        return self.data.qpos[np.concatenate([self.arm_qadr, self.joint_qadr(self.hand_joint_names)])].copy()

    @property
    def hand_joint_names(self) -> tuple[str, ...]:
        return BARRETT_HAND.joint_names if self.config.robot_xml is not None else ()

    def joint_qadr(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """qpos addresses of named joints."""
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        missing = [n for n, i in zip(names, ids) if i < 0]
        if missing:
            raise WorldError(f"no joints named {missing} in the world")
        return np.asarray(self.model.jnt_qposadr[ids], dtype=int)

    def q_arm(self) -> np.ndarray:
        """Arm joint positions j1..j7 [rad]. Shape (7,)."""
        return self.data.qpos[self.arm_qadr].copy()

    def set_arm(self, q_arm: np.ndarray) -> None:
        """Place the arm kinematically at ``q_arm`` (7,) [rad], zero its velocity, and aim its position
        actuators there. Raises ``WorldError`` outside the joint limits."""
        q_arm = np.asarray(q_arm, dtype=np.float64)
        if q_arm.shape != (len(self.arm_joints),):
            raise WorldError(f"q_arm must have shape ({len(self.arm_joints)},), got {q_arm.shape}")
        lo, hi = self.model.jnt_range[self._arm_jid].T
        bad = (q_arm < lo - 1e-9) | (q_arm > hi + 1e-9)
        if np.any(bad):
            raise WorldError(f"q_arm outside the joint limits at {[self.arm_joints[i] for i in np.nonzero(bad)[0]]}: "
                             f"{q_arm[bad]} not in {list(zip(lo[bad], hi[bad]))}")
        self.data.qpos[self.arm_qadr] = q_arm
        self.data.qvel[self.arm_dadr] = 0.0
        has = self.arm_actuators >= 0
        self.data.ctrl[self.arm_actuators[has]] = q_arm[has]
        mujoco.mj_forward(self.model, self.data)

    def set_hand(self, q_hand: np.ndarray) -> None:
        """Place the hand kinematically at q_hand (8,) [rad] (``BARRETT_HAND.joint_names`` order) and make
        its servos hold it (``hand_control.set_hand``)."""
        _set_hand(self.model, self.data, q_hand)

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.scene.objects)

    def object_positions(self) -> np.ndarray:
        """Object body origins in the world [m]. Shape (n_objects, 3)."""
        return self.data.xpos[self._obj_body].copy()

    def object_poses(self) -> dict[str, np.ndarray]:
        """Object name -> T_world_object (4, 4) (object frame as in ``objects.py``: bottom centre, z up)."""
        out = {}
        for o, b in zip(self.scene.objects, self._obj_body):
            T = np.eye(4)
            T[:3, :3] = self.data.xmat[b].reshape(3, 3)
            T[:3, 3] = self.data.xpos[b]
            out[o.name] = T
        return out

    def object_mass(self, name: str) -> float:
        """Mass of an object [kg] as MuJoCo computed it from its density."""
        return float(self.model.body_mass[self._obj_body[self.object_names.index(name)]])

    def object_lowest_z(self) -> np.ndarray:
        """The lowest point of each object's geoms (their bounding boxes) [m]. Shape (n_objects,)."""
        m, d = self.model, self.data
        out = np.full(len(self._obj_body), np.inf)
        for k, b in enumerate(self._obj_body):
            for g in np.nonzero(m.geom_bodyid == b)[0]:
                c_local, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
                R = d.geom_xmat[g].reshape(3, 3)
                z = d.geom_xpos[g, 2] + R[2] @ c_local - np.abs(R[2]) @ half
                out[k] = min(out[k], z)
        return out

    # ------------------------------------------------------------------ simulation and sensing

    def step(self, n: int = 1) -> None:
        """Advance the physics by n steps of ``model.opt.timestep``."""
        if n < 0:
            raise WorldError(f"step count must be >= 0, got {n}")
        if n:
            mujoco.mj_step(self.model, self.data, nstep=n)

    @property
    def T_world_camera(self) -> np.ndarray:
        return self.camera.T_world_camera.copy()

    def capture(self) -> DepthFrame:
        """A time-of-flight frame of the current state."""
        mujoco.mj_forward(self.model, self.data)
        return self.camera.capture(self.data)


@dataclass(frozen=True)
class LabelledFrame:
    """A depth frame with its ground truth.

    Attributes:
        frame: the camera's frame (noise and dropouts as configured).
        object_image: (H, W) int32, the index of the object each pixel's ray hit first; -1 for the table,
            the floor or nothing.
        depth_clean: (H, W) float32 noise-free z-depth of every hit [m], 0 where nothing was hit.
    """

    frame: DepthFrame
    object_image: np.ndarray
    depth_clean: np.ndarray


def _part_xml(p: Part, group: int) -> str:
    """One primitive geom in MJCF text, lengths and quaternion to 1e-6."""
    size = " ".join(f"{v:.6f}" for v in p.size)
    pos = " ".join(f"{v:.6f}" for v in p.pos)
    quat = " ".join(f"{v:.6f}" for v in p.quat_wxyz)
    return f'<geom type="{p.kind}" size="{size}" pos="{pos}" quat="{quat}" group="{group}"/>'


class StaticWorld:
    """Fixed primitive geoms and no robot: a floor plane, a table slab and objects, cast by the ToF camera.

    Nothing moves (no physics is stepped); the world exists to cast synthetic frames with their ground truth.
    Use as a context manager or call ``close()``.

    Args:
        objects: per object, its parts (``objects.Part``: box, cylinder, sphere, capsule or ellipsoid; no
            meshes) in *world* coordinates [m]; object ``k`` is index ``k`` of ``LabelledFrame.object_image``.
        table_center: (x, y) of the table top's centre [m]; table_half_size: its half extents (x, y) [m].
        table_top_z: the top surface's height [m]; table_half_thickness: half the slab's thickness [m].
        floor_half_size: the floor plane's half extent [m] (rays beyond it see nothing).

    The model is composed as MJCF text with lengths to 1e-6 m (the perception training scenes' format).
    """

    def __init__(self, objects: Sequence[Sequence[Part]], table_center: tuple[float, float] = (0.75, 0.0),
                 table_half_size: tuple[float, float] = (0.35, 0.5), table_top_z: float = 0.75,
                 table_half_thickness: float = 0.025, floor_half_size: float = 5.0) -> None:
        cx, cy = table_center
        hx, hy = table_half_size
        if not (hx > 0 and hy > 0 and table_half_thickness > 0 and floor_half_size > 0):
            raise WorldError(f"table and floor sizes must be positive, got table half size {table_half_size}, "
                             f"half thickness {table_half_thickness}, floor half size {floor_half_size}")
        bad = sorted({p.kind for parts in objects for p in parts} - (set(_GEOM_TYPES) - {"mesh", "hull"}))
        if bad:
            raise WorldError(f"a static world takes primitive parts only, got {bad}")
        xml = [f'<geom type="plane" size="{floor_half_size} {floor_half_size} 0.1"/>',
               f'<geom type="box" size="{hx} {hy} {table_half_thickness}" '
               f'pos="{cx} {cy} {table_top_z - table_half_thickness}"/>']
        for i, parts in enumerate(objects):
            xml.append(f'<body name="obj{i}">' + "".join(_part_xml(p, 1) for p in parts) + "</body>")
        try:
            self.model = mujoco.MjModel.from_xml_string("<mujoco><worldbody>" + "".join(xml)
                                                        + "</worldbody></mujoco>")
        except ValueError as e:
            raise WorldError(f"the static world does not compile: {e}") from e
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        # (ngeom,) object index of each geom: body 0 is the world (floor, table), object k is body k + 1
        self.object_of_geom = (self.model.geom_bodyid - 1).astype(np.int32)
        self.n_objects = len(objects)

    def __enter__(self) -> StaticWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the model and data."""
        self.__dict__.pop("data", None)
        self.__dict__.pop("model", None)

    def capture(self, T_world_camera: np.ndarray, config: ToFConfig, rng: np.random.Generator) -> LabelledFrame:
        """A frame from a camera at ``T_world_camera`` (4, 4) (OpenCV axes) with sensor ``config``, its noise
        drawn from ``rng``, and the frame's ground truth."""
        camera = ToFCamera(self.model, T_world_camera, config, rng=rng)
        frame, geomid, clean = camera.capture_with_truth(self.data)
        object_image = np.where(geomid >= 0, self.object_of_geom[np.maximum(geomid, 0)], -1).astype(np.int32)
        return LabelledFrame(frame, object_image, clean)
