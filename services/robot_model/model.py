"""The robot model: pinocchio kinematics and coal collision geometry built from one MJCF.

One MJCF is the single source of truth (docs/architecture.md, "Robot description contract"):
``pin.buildModelFromMJCF`` gives the kinematic tree, ``pin.buildGeomFromMJCF(..., COLLISION)`` its primitive
collision shapes as coal geometries. MJCF sites are imported by pinocchio as operational frames
(``pin.FrameType.OP_FRAME``) with the site's placement, so ``palm`` and ``flange`` are looked up by name.

Geometry is split in two groups:

- hand geometry: every geom on the palm site's body or on a body below it (palm, knuckles, fingers);
- arm geometry: every other geom (pedestal, links, wrist).

Self-collision pairs follow the usual SRDF-free rule: every pair of geoms on different links, except

- geoms on the same pinocchio joint (bodies welded by fixed joints count as one link),
- a link and its geometric parent (the nearest ancestor link that has geometry: "adjacent" links, including
  those joined through geometry-less intermediate links such as the WAM's shoulder bodies),
- hand-vs-hand pairs (fingers touching each other or the palm is the hand closing, not a collision),
- pairs already in collision at the home pose (hand fully open) -- designed-in overlaps.

Thread safety: a ``RobotModel`` holds one ``pin.Data``, one set of ``GeometryData`` and coal request/result
objects, and caches the last configuration. It is NOT thread-safe: give each worker its own ``clone()``
(the pinocchio models and coal shapes are shared read-only; only the data is copied).
"""

from __future__ import annotations

import logging
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence, Union

import coal
import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model.chain_fk import chain_placements
from stairgrasp.services.robot_model.hand import HandModel
from stairgrasp.services.robot_model.errors import RobotModelError
from stairgrasp.services.robot_model.planar_ik import PlanarWristIK
from stairgrasp.services.robot_model.srs_ik import SphericalWristIK, joint_axis
from stairgrasp.services.robot_model.distance_field import SphereTable
from stairgrasp.services.robot_model.self_pairs import pairs_meet
from stairgrasp.services.robot_model.threads import split_rows
from stairgrasp.services.robot_model.voxels import HIT, UNKNOWN, ShapeTable, VoxelGrid, register_source

__all__ = ["CollisionReport", "Obstacle", "RobotModel", "obstacle_from_points"]

log = logging.getLogger(__name__)

Obstacle = Union[coal.CollisionObject, coal.CollisionGeometry, None]
"""A scene obstacle: a coal collision object (typically an octree of the scene cloud), a bare coal geometry
(taken at the world origin), or None for an empty scene."""

_HOME_SLACK = 0.05  # [rad] a home pose this far outside a limit is clamped (with a warning), beyond refused
_SINGLE_DOF_JOINTS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
                      "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


def obstacle_from_points(points_world: np.ndarray, resolution: float = 0.01) -> coal.CollisionObject:
    """An octree obstacle from a world-frame point cloud.

    Args:
        points_world: (N, 3) points [m], world frame; N >= 1.
        resolution: octree leaf size [m], > 0.
    """
    p = np.asarray(points_world, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise RobotModelError(f"points must be a non-empty (N, 3) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise RobotModelError("points must be finite")
    if not resolution > 0:
        raise RobotModelError(f"octree resolution must be > 0 m, got {resolution}")
    p = np.ascontiguousarray(p)
    octree = coal.makeOctree(p, float(resolution))
    obstacle = coal.CollisionObject(octree, coal.Transform3s())
    register_source(obstacle, p.copy(), float(resolution))  # its cells without walking the tree (octree_cells)
    return obstacle


def support_plane_points(points_world: np.ndarray, labels: np.ndarray, normal: np.ndarray, offset: float,
                         band: float) -> np.ndarray:
    """(N,) bool: the support plane's points of a perceived cloud (N, 3) [m] with its segment labels (N,):
    those labelled -1 (support or none) at most ``band`` [m] above the plane ``normal . p = offset`` (normal
    pointing up, normalised here) or anywhere below it. The one rule search and planning use to leave the
    table out of what the fingertips meet."""
    p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    labels = np.asarray(labels).reshape(-1)
    n = np.asarray(normal, dtype=np.float64)
    if labels.shape[0] != p.shape[0]:
        raise RobotModelError(f"labels must have one entry per point, got {labels.shape[0]} for {p.shape[0]}")
    if n.shape != (3,) or not np.all(np.isfinite(n)) or not np.linalg.norm(n) > 0:
        raise RobotModelError(f"the plane's normal must be a finite non-zero 3-vector, got {normal}")
    return (labels == -1) & (p @ (n / np.linalg.norm(n)) - float(offset) <= band)


def _obstacle_parts(obstacle: Obstacle) -> tuple[coal.CollisionGeometry, coal.Transform3s] | None:
    if obstacle is None:
        return None
    if isinstance(obstacle, coal.CollisionObject):
        return obstacle.collisionGeometry(), obstacle.getTransform()
    if isinstance(obstacle, coal.CollisionGeometry):
        return obstacle, coal.Transform3s()
    raise RobotModelError(
        f"obstacle must be a coal.CollisionObject, a coal.CollisionGeometry or None, got {type(obstacle)!r}")


def _unique_frame_names(model: pin.Model) -> pin.Model:
    """A copy whose body/site frames that share a joint's name (MJCF allows a body and its joint to share a
    name) get a type suffix: ``buildReducedModel`` refuses ambiguous names."""
    copy = pin.Model(model)
    counts = Counter(f.name for f in copy.frames)
    for i, frame in enumerate(copy.frames):
        if counts[frame.name] > 1 and frame.type != pin.FrameType.JOINT:
            frame.name = f"{frame.name}_{str(frame.type).rsplit('.', 1)[-1].lower()}"
            copy.frames[i] = frame
    return copy


@dataclass(frozen=True)
class CollisionReport:
    """Which geoms collide at one configuration (names are the MJCF geom names)."""

    arm: tuple[str, ...]  # arm geoms touching the obstacle
    hand: tuple[str, ...]  # hand geoms touching the obstacle
    self_pairs: tuple[tuple[str, str], ...]  # self-colliding geom pairs

    @property
    def in_collision(self) -> bool:
        return bool(self.arm or self.hand or self.self_pairs)


class RobotModel:
    """Kinematics (pinocchio) and collision (coal) of one arm + hand.

    Configurations: ``q_full`` is pinocchio's q (nq,); ``q_arm`` (n_arm,) in ``arm_joints`` order [rad];
    ``q_hand`` (n_hand,) in ``hand.joint_names`` order. Joints that are neither arm nor hand stay at their
    neutral value.
    """

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        hand: HandModel,
        arm_joints: Sequence[str],
        home_q_arm: Sequence[float] | None = None,
    ) -> None:
        self.model = model
        self.hand = hand
        self.arm_joints = tuple(arm_joints)
        if len(self.arm_joints) < 5:
            raise RobotModelError(f"an arm needs >= 5 joints to reach a point and a direction, got "
                                  f"{len(self.arm_joints)}")
        self._arm_jids = self._joint_ids(self.arm_joints, "arm")
        self._hand_jids = self._joint_ids(hand.joint_names, "hand")
        if set(self._arm_jids) & set(self._hand_jids):
            raise RobotModelError("a joint cannot be both an arm and a hand joint")
        self.arm_idx_q = np.array([model.joints[j].idx_q for j in self._arm_jids], dtype=np.int64)
        self.hand_idx_q = np.array([model.joints[j].idx_q for j in self._hand_jids], dtype=np.int64)
        lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
        self.arm_lower, self.arm_upper = lo[self.arm_idx_q].copy(), hi[self.arm_idx_q].copy()
        self.hand_lower, self.hand_upper = lo[self.hand_idx_q].copy(), hi[self.hand_idx_q].copy()
        for a in (self.arm_lower, self.arm_upper, self.hand_lower, self.hand_upper):
            a.setflags(write=False)
        if not np.all(np.isfinite(self.arm_lower) & np.isfinite(self.arm_upper)):
            raise RobotModelError("every arm joint needs finite limits (range, limited='true' in the MJCF)")
        self.q_neutral = pin.neutral(model)
        self.palm_frame_id = self._frame_id(hand.palm_site)
        self.flange_frame_id = self._frame_id(hand.flange_site)
        if home_q_arm is None:
            home = np.clip(np.zeros(self.n_arm), self.arm_lower, self.arm_upper)
        else:
            home = np.asarray(home_q_arm, dtype=np.float64)
            if home.shape != (self.n_arm,):
                raise RobotModelError(f"home_q_arm needs {self.n_arm} values, got shape {home.shape}")
            if np.any(home < self.arm_lower - _HOME_SLACK) or np.any(home > self.arm_upper + _HOME_SLACK):
                raise RobotModelError(f"home_q_arm {home.tolist()} is outside the arm joint limits "
                                      f"[{self.arm_lower.tolist()}, {self.arm_upper.tolist()}]")
            if np.any(home < self.arm_lower) or np.any(home > self.arm_upper):
                # e.g. the WAM's published home has J4 = 3.13 against the manual's 3.1 limit
                log.warning("home_q_arm %s is just outside the limits: clamped", home.tolist())
                home = np.clip(home, self.arm_lower, self.arm_upper)
        self.home_q_arm = home
        self.home_q_arm.setflags(write=False)
        self.data = model.createData()

        # IK model: the arm alone, every other joint locked at neutral (hand joints do not move the palm).
        lock = [j for j in range(1, model.njoints) if j not in self._arm_jids]
        self.ik_model = pin.buildReducedModel(_unique_frame_names(model), lock, self.q_neutral) if lock else model
        self.ik_data = self.ik_model.createData()
        self.ik_palm_frame_id = self.ik_model.getFrameId(hand.palm_site)
        ik_idx = [self.ik_model.joints[self.ik_model.getJointId(n)].idx_v for n in self.arm_joints]
        if ik_idx != list(range(self.n_arm)):
            raise RobotModelError(f"arm joints {self.arm_joints} must be given in chain order")
        if self.model.frames[self.palm_frame_id].parentJoint in self._hand_jids:
            raise RobotModelError("the palm site must be on the arm side of the hand joints")

        # closed-form IK when the arm has a spherical shoulder and wrist (the WAM) or is a 5-joint planar-wrist
        # arm (the Katana), else None (DLS in ik.py)
        self.closed_form_ik = SphericalWristIK.from_model(self.ik_model, self.ik_palm_frame_id, self.arm_lower,
                                                          self.arm_upper) \
            or PlanarWristIK.from_model(self.ik_model, self.ik_palm_frame_id, self.arm_lower, self.arm_upper)
        self.palm_roll_sign = self._palm_roll_sign()
        self.T_world_base = self._base_pose()
        self.reach = self._reach_bound()
        pin.forwardKinematics(self.model, self.data, self.q_neutral)
        self.p_world_first_joint = self.data.oMi[self._arm_jids[0]].translation.copy()  # (3,) [m]

        self.collision_model = collision_model.copy()  # its collision pairs are set here
        self.geom_names = tuple(o.name for o in collision_model.geometryObjects)
        self.hand_geom_ids, self.arm_geom_ids = self._split_geoms()
        self.self_collision_pairs = self._self_collision_pairs()
        self._cdata_arm, self._cdata_hand = self._pair_data()
        self._request = coal.CollisionRequest()
        self._result = coal.CollisionResult()
        self._q_cached: np.ndarray | None = None
        self._arm_shape_table: ShapeTable | None = None
        self._hand_shape_table: ShapeTable | None = None
        self._spheres: tuple[np.ndarray, np.ndarray] | None = None
        self._cover_spheres: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._cover_flat: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the covers as flat arrays
        self._fk_cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # see hand_self_collisions
        self._chains: dict[tuple[int, ...], list[tuple] | None] = {}  # see _revolute_chain (read-only once built)
        self._chains_packed: dict[tuple[int, ...], tuple] = {}  # the chains as arrays (see _placements)
        self._geom_frames = [(o.parentJoint, o.placement.rotation.copy(), o.placement.translation.copy())
                             for o in self.collision_model.geometryObjects]  # joint, placement in its frame
        hand_set = set(self.hand_geom_ids)
        split = [[], []], [[], []]  # (arm-arm, hand-arm) pairs as (a ids, b ids)
        for a, b in self.self_collision_pairs:
            group = split[1] if (a in hand_set or b in hand_set) else split[0]
            group[0].append(a)
            group[1].append(b)
        self._arm_pairs = (np.array(split[0][0], np.int64), np.array(split[0][1], np.int64))
        self._hand_pairs = (np.array(split[1][0], np.int64), np.array(split[1][1], np.int64))
        log.debug("robot model: %d arm joints, %d hand joints, %d geoms (%d hand), %d self pairs",
                  self.n_arm, self.n_hand, len(self.geom_names), len(self.hand_geom_ids),
                  len(self.self_collision_pairs))

    # ----------------------------------------------------------------------------------------- building
    @classmethod
    def from_mjcf(
        cls,
        mjcf: str | Path,
        hand: HandModel,
        arm_joints: Sequence[str],
        home_q_arm: Sequence[float] | None = None,
    ) -> "RobotModel":
        """Build from an MJCF file path, or from MJCF text (a string starting with ``<``)."""
        text = str(mjcf)
        if text.lstrip().startswith("<"):
            with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=True) as f:
                f.write(text)
                f.flush()
                return cls._from_path(f.name, hand, arm_joints, home_q_arm)
        path = Path(mjcf)
        if not path.is_file():
            raise RobotModelError(f"MJCF file {path} does not exist")
        return cls._from_path(str(path), hand, arm_joints, home_q_arm)

    @classmethod
    def _from_path(cls, path: str, hand: HandModel, arm_joints: Sequence[str],
                   home_q_arm: Sequence[float] | None) -> "RobotModel":
        try:
            model = pin.buildModelFromMJCF(path)
            collision_model = pin.buildGeomFromMJCF(model, path, pin.GeometryType.COLLISION)
        except (RuntimeError, ValueError) as e:
            raise RobotModelError(f"pinocchio could not load the MJCF {path}: {e}") from e
        return cls(model, collision_model, hand, arm_joints, home_q_arm)

    def clone(self) -> "RobotModel":
        """A copy sharing the (read-only) models, with its own data: one per worker thread."""
        new = object.__new__(RobotModel)
        new.__dict__.update(self.__dict__)
        new.data = self.model.createData()
        new.ik_data = self.ik_model.createData()
        new._cdata_arm, new._cdata_hand = self._pair_data()
        new._request = coal.CollisionRequest()
        new._result = coal.CollisionResult()
        new._q_cached = None
        new._fk_cache = {}
        return new

    def _joint_ids(self, names: Sequence[str], what: str) -> list[int]:
        ids = []
        for name in names:
            if not self.model.existJointName(name):
                raise RobotModelError(f"{what} joint {name!r} is not in the model; it has "
                                      f"{list(self.model.names)[1:]}")
            jid = self.model.getJointId(name)
            if self.model.joints[jid].shortname() not in _SINGLE_DOF_JOINTS:
                raise RobotModelError(f"{what} joint {name!r} must be a hinge or slide, got "
                                      f"{self.model.joints[jid].shortname()}")
            ids.append(jid)
        return ids

    def _frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise RobotModelError(f"site {name!r} is not in the model (MJCF sites become pinocchio frames)")
        return self.model.getFrameId(name)

    def _palm_roll_sign(self) -> float | None:
        """+1 / -1 when the wrist roll (last arm joint) turns the palm about its own out axis (palm origin on
        the roll axis, out along +/- the axis), so that a roll change by d turns the palm frame by sign * d
        about its z; None otherwise (the roll moves the palm)."""
        frame = self.ik_model.frames[self.ik_palm_frame_id]
        joint = frame.parentJoint
        axis = joint_axis(self.ik_model.joints[joint]) if joint == self.n_arm else None
        if axis is None:
            return None
        M = frame.placement
        on_axis = float(np.linalg.norm(np.cross(M.translation, axis))) < 1e-9
        along = float(np.linalg.norm(np.cross(M.rotation[:, 2], axis))) < 1e-9
        return float(np.sign(M.rotation[:, 2] @ axis)) if on_axis and along else None

    def _base_pose(self) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, self.q_neutral)
        if self.model.existFrame("base", pin.FrameType.BODY):
            return self.data.oMf[self.model.getFrameId("base", pin.FrameType.BODY)].homogeneous.copy()
        return self.data.oMi[self._arm_jids[0]].homogeneous.copy()

    def _reach_bound(self) -> float:
        """Upper bound on the distance from the first arm joint's origin to the palm [m]."""
        total = sum(float(np.linalg.norm(self.model.jointPlacements[j].translation)) for j in self._arm_jids[1:])
        frame = self.model.frames[self.palm_frame_id]
        pin.framesForwardKinematics(self.model, self.data, self.q_neutral)
        last = self.data.oMi[frame.parentJoint].actInv(self.data.oMf[self.palm_frame_id])
        return total + float(np.linalg.norm(last.translation))

    def _split_geoms(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        palm_body = self.model.frames[self.palm_frame_id].parentFrame
        hand, arm = [], []
        for i, obj in enumerate(self.collision_model.geometryObjects):
            f = obj.parentFrame
            while f != 0 and f != palm_body:
                f = self.model.frames[f].parentFrame
            (hand if f == palm_body else arm).append(i)
        return tuple(hand), tuple(arm)

    def _geometric_parent(self, joint: int, joints_with_geometry: set[int]) -> int:
        j = self.model.parents[joint]
        while j != 0 and j not in joints_with_geometry:
            j = self.model.parents[j]
        return j

    def _self_collision_pairs(self) -> tuple[tuple[int, int], ...]:
        objs = self.collision_model.geometryObjects
        with_geometry = {o.parentJoint for o in objs}
        hand = set(self.hand_geom_ids)
        candidates = []
        for a in range(len(objs)):
            for b in range(a + 1, len(objs)):
                ja, jb = objs[a].parentJoint, objs[b].parentJoint
                if ja == jb or (a in hand and b in hand):
                    continue
                if self._geometric_parent(ja, with_geometry) == jb or self._geometric_parent(jb, with_geometry) == ja:
                    continue
                candidates.append((a, b))
        self.collision_model.removeAllCollisionPairs()
        for a, b in candidates:
            self.collision_model.addCollisionPair(pin.CollisionPair(a, b))
        cdata = self.collision_model.createData()
        q_home = self.q_full(self.home_q_arm)
        pin.computeCollisions(self.model, self.data, self.collision_model, cdata, q_home, False)
        keep = []
        for k, (a, b) in enumerate(candidates):
            if cdata.collisionResults[k].isCollision():
                log.info("self-collision pair %s/%s collides at home: excluded", objs[a].name, objs[b].name)
            else:
                keep.append((a, b))
        self.collision_model.removeAllCollisionPairs()
        for a, b in keep:
            self.collision_model.addCollisionPair(pin.CollisionPair(a, b))
        return tuple(keep)

    def _pair_data(self) -> tuple[pin.GeometryData, pin.GeometryData]:
        """Two geometry data: one with the arm-vs-arm pairs active, one with the pairs involving the hand."""
        hand = set(self.hand_geom_ids)
        arm_data, hand_data = self.collision_model.createData(), self.collision_model.createData()
        for k, (a, b) in enumerate(self.self_collision_pairs):
            if a in hand or b in hand:
                arm_data.deactivateCollisionPair(k)
            else:
                hand_data.deactivateCollisionPair(k)
        return arm_data, hand_data

    # --------------------------------------------------------------------------------------- kinematics
    @property
    def n_arm(self) -> int:
        return len(self.arm_joints)

    @property
    def n_hand(self) -> int:
        return len(self.hand.joint_names)

    @property
    def roll_joint_index(self) -> int:
        """Index in q_arm of the wrist roll joint (the last arm joint)."""
        return self.n_arm - 1

    def q_full(self, q_arm: np.ndarray, q_hand: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio q (nq,) from q_arm (n_arm,) and q_hand (n_hand,); q_hand defaults to the first spread,
        fully open."""
        q_arm = np.asarray(q_arm, dtype=np.float64)
        if q_arm.shape != (self.n_arm,):
            raise RobotModelError(f"q_arm needs shape ({self.n_arm},), got {q_arm.shape}")
        if q_hand is None:
            q_hand = self.hand.joint_values(self.hand.spread_names[0], 0.0)
        q_hand = np.asarray(q_hand, dtype=np.float64)
        if q_hand.shape != (self.n_hand,):
            raise RobotModelError(f"q_hand needs shape ({self.n_hand},), got {q_hand.shape}")
        q = self.q_neutral.copy()
        q[self.arm_idx_q] = q_arm
        q[self.hand_idx_q] = q_hand
        return q

    def split(self, q_full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_arm, q_hand) from pinocchio q."""
        q = self._check_q(q_full)
        return q[self.arm_idx_q].copy(), q[self.hand_idx_q].copy()

    def _check_q(self, q_full: np.ndarray) -> np.ndarray:
        q = np.asarray(q_full, dtype=np.float64)
        if q.shape != (self.model.nq,):
            raise RobotModelError(f"q_full needs shape ({self.model.nq},), got {q.shape}")
        return q

    def within_limits(self, q_full: np.ndarray, tol: float = 1e-9) -> bool:
        """True when every joint is inside its MJCF range (+- tol)."""
        q = self._check_q(q_full)
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        finite = np.isfinite(lo) & np.isfinite(hi)
        return bool(np.all((q[finite] >= lo[finite] - tol) & (q[finite] <= hi[finite] + tol)))

    def _update(self, q_full: np.ndarray) -> None:
        q = self._check_q(q_full)
        if self._q_cached is not None and np.array_equal(q, self._q_cached):
            return
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pin.updateGeometryPlacements(self.model, self.data, self.collision_model, self._cdata_arm)
        pin.updateGeometryPlacements(self.model, self.data, self.collision_model, self._cdata_hand)
        self._q_cached = q.copy()

    def fk(self, q_full: np.ndarray, frame: str | int = "palm") -> np.ndarray:
        """World pose (4, 4) of a frame: a site name such as ``"palm"``/``"flange"``, a frame id, or a body
        name (when a body and its joint share a name, pinocchio returns the first frame of that name)."""
        self._update(q_full)
        fid = frame if isinstance(frame, (int, np.integer)) else self._frame_id(frame)
        return self.data.oMf[int(fid)].homogeneous.copy()

    def fk_arm(self, q_arm: np.ndarray) -> np.ndarray:
        """World palm pose (4, 4) from q_arm alone (the IK model)."""
        pin.framesForwardKinematics(self.ik_model, self.ik_data, np.asarray(q_arm, dtype=np.float64))
        return self.ik_data.oMf[self.ik_palm_frame_id].homogeneous.copy()

    # ---------------------------------------------------------------------------------------- collision
    def _obstacle_hits(self, geom_ids: Sequence[int], obstacle: Obstacle, first_only: bool,
                       offset_world: np.ndarray | None = None) -> list[int]:
        parts = _obstacle_parts(obstacle)
        if parts is None:
            return []
        geometry, tf_obstacle = parts
        hits = []
        objs, oMg = self.collision_model.geometryObjects, self._cdata_arm.oMg
        req, res = self._request, self._result
        for i in geom_ids:
            placement = oMg[i]
            if offset_world is None:
                tf = coal.Transform3s(placement)
            else:
                tf = coal.Transform3s(placement.rotation, placement.translation + offset_world)
            res.clear()
            if coal.collide(objs[i].geometry, tf, geometry, tf_obstacle, req, res):
                hits.append(i)
                if first_only:
                    break
        return hits

    def _self_collides(self, which: str) -> bool:
        """Any active self pair of the group ("arm": arm vs arm, "hand": hand vs arm) in collision."""
        cdata = self._cdata_arm if which == "arm" else self._cdata_hand
        return bool(pin.computeCollisions(self.collision_model, cdata, True))

    def _self_hits(self, which: str) -> list[int]:
        """Indices into ``self_collision_pairs`` of every colliding pair of the group."""
        cdata = self._cdata_arm if which == "arm" else self._cdata_hand
        pin.computeCollisions(self.collision_model, cdata, False)
        return [k for k, r in enumerate(cdata.collisionResults) if cdata.activeCollisionPairs[k] and r.isCollision()]

    def _standoff_offset(self, standoff: float) -> np.ndarray | None:
        """World offset (3,) [m] that backs the hand off by ``standoff`` along -out (uses the cached FK)."""
        if standoff == 0.0:
            return None
        return -standoff * self.data.oMf[self.palm_frame_id].rotation[:, 2]

    def arm_in_collision(self, q_full: np.ndarray, obstacle: Obstacle, geom_ids: Sequence[int] | None = None,
                         include_self: bool = True) -> bool:
        """Arm geoms (or the given geom ids) vs the obstacle, and (``include_self``) arm-vs-arm self-collision."""
        self._update(q_full)
        ids = self.arm_geom_ids if geom_ids is None else geom_ids
        if self._obstacle_hits(ids, obstacle, True):
            return True
        return include_self and self._self_collides("arm")

    def arm_collisions(self, q_fulls: np.ndarray, obstacle: Obstacle,
                       voxels: VoxelGrid | Sequence[VoxelGrid] | None = None,
                       geom_ids: Sequence[int] | None = None, include_self: bool = True) -> np.ndarray:
        """``arm_in_collision`` for many configurations (B, nq) at once: (B,) bool, the same answers.

        With ``voxels`` (``VoxelGrid.from_obstacle(obstacle)``, or several grids of it tried in turn, e.g. a
        region grid then a coarse grid of the whole scene) the geoms are first classified in numpy and coal is
        asked only where that is not conclusive; self pairs whose bounding spheres are apart are not asked at
        all."""
        Q = np.asarray(q_fulls, dtype=np.float64).reshape(-1, self.model.nq)
        ids = list(self.arm_geom_ids if geom_ids is None else geom_ids)
        hit = np.zeros(Q.shape[0], dtype=bool)
        grids = [] if voxels is None else [voxels] if isinstance(voxels, VoxelGrid) else list(voxels)
        if not grids or not ids:
            for b, q in enumerate(Q):
                hit[b] = self.arm_in_collision(q, obstacle, ids, include_self)
            return hit
        arm = list(self.arm_geom_ids)
        R, t = self._placements(Q, arm)
        pos = [arm.index(i) for i in ids]
        shape_ids = np.tile(pos, Q.shape[0])
        verdict = self._arm_shapes().classify_all(grids, shape_ids, R[:, pos].reshape(-1, 3, 3),
                                                  t[:, pos].reshape(-1, 3)).reshape(-1, len(ids))
        hit |= np.any(verdict == HIT, axis=1)
        for b in np.flatnonzero(~hit & np.any(verdict == UNKNOWN, axis=1)):
            self._update(Q[b])
            hit[b] = bool(self._obstacle_hits([ids[g] for g in np.flatnonzero(verdict[b] == UNKNOWN)], obstacle,
                                              True))
        if include_self:
            near = self._spheres_meet(R, t, arm, self._arm_pairs)
            for b in np.flatnonzero(~hit & near):
                self._update(Q[b])
                hit[b] = self._self_collides("arm")
        return hit

    def hand_self_collisions(self, q_arms: np.ndarray, q_hands: np.ndarray,
                             T_world_palm: np.ndarray | None = None) -> np.ndarray:
        """``hand_self_collision`` for many (q_arm (B, n_arm), q_hand (B, n_hand)) at once: (B,) bool, the same
        answers; pinocchio is asked only where a hand-arm pair's bounding spheres meet. ``T_world_palm``
        (B, 4, 4): the palm poses of the q_arms when the caller has them (else computed)."""
        q_arms = np.asarray(q_arms, dtype=np.float64).reshape(-1, self.n_arm)
        q_hands = np.asarray(q_hands, dtype=np.float64).reshape(-1, self.n_hand)
        B = q_arms.shape[0]
        out = np.zeros(B, dtype=bool)
        if B == 0 or self._hand_pairs[0].size == 0:
            return out
        n_all = len(self.geom_names)
        if self._revolute_chain(tuple(range(n_all))) is not None:  # every geom by numpy FK, all rows at once
            Q = np.tile(self.q_neutral, (B, 1))
            Q[:, self.arm_idx_q], Q[:, self.hand_idx_q] = q_arms, q_hands
            R, t = self._placements(Q, list(range(n_all)))
            near = self._spheres_meet(R, t, list(range(n_all)), self._hand_pairs)
            for b in np.flatnonzero(near):
                out[b] = self.hand_self_collision(self.q_full(q_arms[b], q_hands[b]))
            return out
        # every geom's world placement: arm geoms from one FK per arm configuration (per roll-independent part
        # of it when the roll turns the palm about out: the geoms the roll moves then follow the palm), hand
        # geoms as palm pose x their palm-frame placement
        arm, hand = list(self.arm_geom_ids), list(self.hand_geom_ids)
        R = np.empty((B, n_all, 3, 3))
        t = np.empty((B, n_all, 3))
        T_palm = (np.array([self.fk_arm(q) for q in q_arms]) if T_world_palm is None
                  else np.asarray(T_world_palm, dtype=np.float64).reshape(B, 4, 4))
        prefix = self.roll_joint_index if self.palm_roll_sign is not None else self.n_arm
        refs = []
        for b, q in enumerate(q_arms):
            key = q[:prefix].tobytes()
            ref = self._fk_cache.get(key)
            if ref is None:
                if len(self._fk_cache) > 4096:
                    self._fk_cache.clear()
                Rr, tr = self._placements(self.q_full(q)[None], arm)
                T_inv = np.eye(4)
                T_inv[:3, :3] = T_palm[b, :3, :3].T
                T_inv[:3, 3] = -T_palm[b, :3, :3].T @ T_palm[b, :3, 3]
                ref = self._fk_cache[key] = (Rr[0], tr[0], T_inv)
            refs.append(ref)
        R[:, arm] = np.array([r[0] for r in refs])
        t[:, arm] = np.array([r[1] for r in refs])
        if prefix < self.n_arm:  # geoms the roll moves are rigid with the palm
            ids = list(self.geom_ids_moved_by(self.roll_joint_index))
            if ids:
                D = T_palm @ np.array([r[2] for r in refs])  # (B, 4, 4) palm now x palm at the reference
                R[:, ids] = D[:, None, :3, :3] @ R[:, ids]
                t[:, ids] = (D[:, None, :3, :3] @ t[:, ids, :, None])[..., 0] + D[:, None, :3, 3]
        hand_rows: dict[bytes, np.ndarray] = {}
        T_pg = np.empty((B, len(hand), 4, 4))
        for n, qh in enumerate(q_hands):
            key = qh.tobytes()
            if key not in hand_rows:
                hand_rows[key] = self.hand_placements(qh)
            T_pg[n] = hand_rows[key]
        R[:, hand] = T_palm[:, None, :3, :3] @ T_pg[:, :, :3, :3]
        t[:, hand] = (T_palm[:, None, :3, :3] @ T_pg[:, :, :3, 3:4])[..., 0] + T_palm[:, None, :3, 3]
        near = self._spheres_meet(R, t, list(range(n_all)), self._hand_pairs)
        for b in np.flatnonzero(near):
            out[b] = self.hand_self_collision(self.q_full(q_arms[b], q_hands[b]))
        return out

    def _placements(self, Q: np.ndarray, geom_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (B, G, 3, 3) and translations (B, G, 3) of geoms at configurations Q (B, nq): forward
        kinematics for all configurations at once when every joint above the geoms is a revolute joint
        (compiled, ``chain_fk``; pinocchio per configuration otherwise); the same placements as pinocchio's to
        rounding."""
        Q = np.asarray(Q, dtype=np.float64).reshape(-1, self.model.nq)
        chain = self._revolute_chain(tuple(geom_ids))
        if chain is None:
            return self._placements_pinocchio(Q, geom_ids)
        key = tuple(geom_ids)
        packed = self._chains_packed.get(key)
        if packed is None:  # the chain and the geoms' frames as arrays for the compiled FK (``chain_fk``)
            at = {j: n for n, (j, *_rest) in enumerate(chain)}
            frames = [self._geom_frames[i] for i in geom_ids]
            packed = self._chains_packed[key] = (
                np.array([at.get(c[1], -1) for c in chain], dtype=np.int64),
                np.array([c[2] for c in chain], dtype=np.float64).reshape(-1, 3, 3),
                np.array([c[3] for c in chain], dtype=np.float64).reshape(-1, 3),
                np.array([c[4] for c in chain], dtype=np.float64).reshape(-1, 3, 3),
                np.array([c[5] for c in chain], dtype=np.int64),
                np.array([at.get(j, -1) for j, _, _ in frames], dtype=np.int64),
                np.array([R for _, R, _ in frames], dtype=np.float64).reshape(-1, 3, 3),
                np.array([t for _, _, t in frames], dtype=np.float64).reshape(-1, 3))
        return chain_placements(np.ascontiguousarray(Q), *packed)

    def _revolute_chain(self, geom_ids: tuple[int, ...]) -> list[tuple] | None:
        """The joints above these geoms, parents first, as (joint id, parent id, placement rotation (3, 3),
        translation (3,), cross-product matrix (3, 3) of the unit axis, index in q); None when one of them is
        not a revolute joint."""
        if geom_ids not in self._chains:
            needed: set[int] = set()
            for i in geom_ids:
                j = self.collision_model.geometryObjects[i].parentJoint
                while j != 0:
                    needed.add(j)
                    j = self.model.parents[j]
            chain: list[tuple] | None = []
            for j in sorted(needed):  # pinocchio numbers a joint after its parent
                axis = joint_axis(self.model.joints[j])
                if axis is None or self.model.joints[j].nq != 1:
                    chain = None
                    break
                M = self.model.jointPlacements[j]
                K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
                chain.append((j, int(self.model.parents[j]), M.rotation.copy(), M.translation.copy(), K,
                              int(self.model.joints[j].idx_q)))
            self._chains[geom_ids] = chain
        return self._chains[geom_ids]

    def _placements_pinocchio(self, Q: np.ndarray, geom_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        R = np.empty((Q.shape[0], len(geom_ids), 3, 3))
        t = np.empty((Q.shape[0], len(geom_ids), 3))
        oMg = self._cdata_arm.oMg
        for b, q in enumerate(Q):  # joint placements and one geometry data only (not the full ``_update``)
            pin.forwardKinematics(self.model, self.data, self._check_q(q))
            pin.updateGeometryPlacements(self.model, self.data, self.collision_model, self._cdata_arm)
            for g, i in enumerate(geom_ids):
                R[b, g], t[b, g] = oMg[i].rotation, oMg[i].translation
        self._q_cached = None  # frames and the hand's geometry data are stale
        return R, t

    def _spheres_meet(self, R: np.ndarray, t: np.ndarray, geom_ids: list[int],
                      pairs: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(B,) True where any pair (geom ids a (P,), b (P,)) may touch, with geoms placed at R (B, G, 3, 3),
        t (B, G, 3) in ``geom_ids`` order: their bounding spheres meet, and so do two of their covering sphere
        sets (``distance_field.sphere_cover``, 2 cm apart; compiled, ``self_pairs``); False means the pair is
        certainly apart."""
        centre, radius = self._bounding_spheres()
        index = {g: n for n, g in enumerate(geom_ids)}
        a = np.array([index[i] for i in pairs[0]], dtype=np.int64)
        b = np.array([index[i] for i in pairs[1]], dtype=np.int64)
        if self._cover_flat is None:
            covers = self._covers()
            self._cover_flat = (np.ascontiguousarray(np.vstack([c for c, _ in covers]), dtype=np.float64),
                                np.ascontiguousarray(np.concatenate([r for _, r in covers]), dtype=np.float64),
                                np.cumsum([0] + [len(c) for c, _ in covers]).astype(np.int64))
        R, t = np.ascontiguousarray(R, dtype=np.float64), np.ascontiguousarray(t, dtype=np.float64)
        rest = (a, b, np.asarray(pairs[0], np.int64), np.asarray(pairs[1], np.int64), centre, radius, *self._cover_flat)
        return split_rows(R.shape[0], lambda lo, hi: pairs_meet(R[lo:hi], t[lo:hi], *rest))

    def _covers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per geom: outer spheres (centres (S, 3) in the geom frame, radii (S,) [m]) whose union contains it."""
        if self._cover_spheres is None:
            table = SphereTable([o.geometry for o in self.collision_model.geometryObjects], spacing=0.02)
            self._cover_spheres = table.outer
        return self._cover_spheres

    def _bounding_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Per geom: a sphere (centre (n, 3) in the geom frame, radius (n,) [m]) that contains it."""
        if self._spheres is None:
            objs = self.collision_model.geometryObjects
            centre, radius = np.zeros((len(objs), 3)), np.zeros(len(objs))
            for n, obj in enumerate(objs):
                g = obj.geometry
                if isinstance(g, coal.Box):
                    radius[n] = float(np.linalg.norm(g.halfSide))
                elif isinstance(g, coal.Capsule):
                    radius[n] = g.halfLength + g.radius
                elif isinstance(g, coal.Sphere):
                    radius[n] = g.radius
                elif isinstance(g, coal.Cylinder):
                    radius[n] = float(np.hypot(g.halfLength, g.radius))
                else:
                    g.computeLocalAABB()
                    lo, hi = np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)
                    centre[n], radius[n] = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
            self._spheres = (centre, radius)
        return self._spheres

    def _arm_shapes(self) -> ShapeTable:
        if self._arm_shape_table is None:
            objs = self.collision_model.geometryObjects
            self._arm_shape_table = ShapeTable([objs[i].geometry for i in self.arm_geom_ids], spacing=0.02)
        return self._arm_shape_table

    def hand_shapes(self) -> ShapeTable:
        """The ``ShapeTable`` of the hand geoms (``hand_geom_ids`` order; samples 1 cm apart), built once."""
        if self._hand_shape_table is None:
            self._hand_shape_table = ShapeTable(self.hand_geometries(), spacing=0.01)
        return self._hand_shape_table

    def hand_geometries(self) -> list[coal.CollisionGeometry]:
        """The coal geometries of the hand geoms, in ``hand_geom_ids`` order (shared, do not modify)."""
        return [self.collision_model.geometryObjects[i].geometry for i in self.hand_geom_ids]

    def hand_in_collision(self, q_full: np.ndarray, obstacle: Obstacle, standoff: float = 0.0,
                          geom_ids: Sequence[int] | None = None) -> bool:
        """Hand geoms vs the obstacle (hand backed off by ``standoff`` m along -out), and hand-vs-arm
        self-collision."""
        self._update(q_full)
        ids = self.hand_geom_ids if geom_ids is None else geom_ids
        if self._obstacle_hits(ids, obstacle, True, self._standoff_offset(standoff)):
            return True
        return self._self_collides("hand")

    def hand_placements(self, q_hand: np.ndarray) -> np.ndarray:
        """Placements T_palm_geom (G, 4, 4) of the hand geoms (``hand_geom_ids`` order) in the palm frame at
        these hand joint values; independent of the arm, so search computes them once per hand configuration."""
        q = self.q_full(self.home_q_arm, q_hand)
        self._update(q)
        T_palm_world = self.data.oMf[self.palm_frame_id].inverse()
        return np.stack([(T_palm_world * self._cdata_arm.oMg[i]).homogeneous for i in self.hand_geom_ids])

    def hand_front_extent(self) -> float:
        """How far the hand's palm-side geometry (the geoms the opening does not move: palm, knuckles) reaches
        in front of the palm site along out [m], over all spreads; negative when it lies behind the site."""
        flexion = np.asarray(self.hand.q_open) != np.asarray(self.hand.q_closed)
        moved_by = self.hand_geom_joints()
        still = [j for j, g in enumerate(self.hand_geom_ids) if not any(flexion[list(moved_by[g])])]
        if not still:
            return 0.0
        extent = -np.inf
        for spread in self.hand.spread_names:
            T_palm_geom = self.hand_placements(self.hand.joint_values(spread, 0.0))
            for j in still:
                geometry = self.collision_model.geometryObjects[self.hand_geom_ids[j]].geometry
                geometry.computeLocalAABB()
                lo, hi = np.asarray(geometry.aabb_local.min_), np.asarray(geometry.aabb_local.max_)
                corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
                z = corners @ T_palm_geom[j, 2, :3] + T_palm_geom[j, 2, 3]
                extent = max(extent, float(z.max()))
        return extent

    def hand_geom_hits(self, T_world_palm: np.ndarray, T_palm_geom: np.ndarray, position: int,
                       obstacle: Obstacle, standoff: float = 0.0) -> bool:
        """True when hand geom ``hand_geom_ids[position]``, placed at ``T_world_palm @ T_palm_geom`` and backed
        off by ``standoff`` m along -out, touches the obstacle. No pinocchio update: the search's inner loop."""
        parts = _obstacle_parts(obstacle)
        if parts is None:
            return False
        T = T_world_palm @ T_palm_geom
        t = T[:3, 3] - standoff * T_world_palm[:3, 2]
        self._result.clear()
        return bool(coal.collide(self.collision_model.geometryObjects[self.hand_geom_ids[position]].geometry,
                                 coal.Transform3s(T[:3, :3], t), parts[0], parts[1], self._request, self._result))

    def hand_self_collision(self, q_full: np.ndarray) -> bool:
        """Hand-vs-arm self-collision only."""
        self._update(q_full)
        return self._self_collides("hand")

    def self_collision(self, q_full: np.ndarray) -> bool:
        self._update(q_full)
        return self._self_collides("arm") or self._self_collides("hand")

    def in_collision(self, q_full: np.ndarray, obstacle: Obstacle, standoff: float = 0.0) -> bool:
        """Arm + hand vs the obstacle, and self-collision."""
        return self.arm_in_collision(q_full, obstacle) or self.hand_in_collision(q_full, obstacle, standoff)

    def collision_report(self, q_full: np.ndarray, obstacle: Obstacle, standoff: float = 0.0) -> CollisionReport:
        """Every colliding geom and self pair, by group (for the funnel's reasons and for review)."""
        self._update(q_full)
        arm = self._obstacle_hits(self.arm_geom_ids, obstacle, False)
        hand = self._obstacle_hits(self.hand_geom_ids, obstacle, False, self._standoff_offset(standoff))
        pairs = sorted(set(self._self_hits("arm")) | set(self._self_hits("hand")))
        names = self.geom_names
        return CollisionReport(
            arm=tuple(names[i] for i in arm),
            hand=tuple(names[i] for i in hand),
            self_pairs=tuple((names[self.self_collision_pairs[k][0]], names[self.self_collision_pairs[k][1]])
                             for k in pairs),
        )

    def geom_ids_moved_by(self, joint_index_in_arm: int, skip_symmetric: bool = False) -> tuple[int, ...]:
        """Arm geom ids whose pose depends on the arm joint at this q_arm index (it or a joint after it).

        With ``skip_symmetric``, geoms on that joint itself whose shape turns into itself about the joint axis
        (a sphere centred on the axis; a cylinder or capsule whose axis is the joint axis) are left out: their
        collisions do not change with that joint (the wrist roll's own link, typically)."""
        jid = self._arm_jids[joint_index_in_arm]
        out = []
        for i in self.arm_geom_ids:
            obj = self.collision_model.geometryObjects[i]
            j = obj.parentJoint
            while j != 0 and j != jid:
                j = self.model.parents[j]
            if j == jid and not (skip_symmetric and obj.parentJoint == jid and self._symmetric_about_joint(obj, jid)):
                out.append(i)
        return tuple(out)

    def _symmetric_about_joint(self, obj: pin.GeometryObject, jid: int) -> bool:
        axis = joint_axis(self.model.joints[jid])
        if axis is None:
            return False
        M = obj.placement  # geom in the joint frame
        on_axis = float(np.linalg.norm(np.cross(M.translation, axis))) < 1e-9
        if isinstance(obj.geometry, coal.Sphere):
            return on_axis
        if isinstance(obj.geometry, (coal.Cylinder, coal.Capsule)):
            return on_axis and abs(abs(float(M.rotation[:, 2] @ axis)) - 1.0) < 1e-9
        return False

    def hand_geom_joints(self) -> dict[int, tuple[int, ...]]:
        """For each hand geom id: the indices into q_hand of the hand joints that move it."""
        hand_pos = {jid: k for k, jid in enumerate(self._hand_jids)}
        out = {}
        for i in self.hand_geom_ids:
            j, moved = self.collision_model.geometryObjects[i].parentJoint, []
            while j != 0:
                if j in hand_pos:
                    moved.append(hand_pos[j])
                j = self.model.parents[j]
            out[i] = tuple(sorted(moved))
        return out
