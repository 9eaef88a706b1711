"""Vectorised collision checking of many arm + hand states: exact clear-space tests in front of coal.

Semantics are the ``RobotModel``'s (its geom groups and its self-collision pairs), and so are the verdicts:
coal decides every contact, the tests in front of it only set aside what certainly touches nothing. Checking a
state with ``RobotModel.in_collision`` costs about 0.6 ms on the WAM (126 self pairs, 20 geoms against a 1 cm
octree), and a roadmap edge has hundreds of states. Here, per batch of states (all the interpolated states of
one or many motions at once):

1. every geom is placed by numpy forward kinematics over all states (``kinematics.GeomPlacer``);
2. against the scene: the scene's octree cells as a prefix-sum grid (``occupancy.Occupancy``: a superset of
   the octree's cells over the robot's reach, coarsened to fit a cell budget). A geom is clear when the box
   around its bounding sphere (the local AABB's centre and radius) meets no occupied cell, else when the box of
   every sphere of its outer sphere cover (``robot_model.distance_field.sphere_cover``: the union contains the
   geom; 1 cm apart on the hand, 2 cm on the arm) does: then it meets no octree cell and coal could find no
   contact. Scenes without points (a ready coal obstacle) use the obstacle's own cells; a non-octree obstacle
   gets the kd-tree test (a geom farther than its radius plus an octree cell's diagonal from every point);
3. self pairs: apart when their bounding spheres are, else when every sphere of the smaller one's cover is
   farther than its radius from the other primitive (box, sphere, capsule, cylinder: exact point distances);
4. coal: ``coal.collide`` on what is left, states in the caller's order (coarse-to-fine for a motion), stopping
   at a motion's first hit.

Arm geoms that no arm joint moves (pedestal, base) are checked once per obstacle. Self pairs between two such
geoms are constant and skipped (the model already dropped those colliding at home).

The joint metric: ``weights[i]`` bounds how far any point of the geometry moved by joint i travels per radian
(the chain's link lengths from joint i to the geom, plus the geom's offset and radius) [m/rad], so the
weighted L1 norm ``sum_i weights[i] |dq_i|`` bounds the travel of every robot point between two states [m].
A motion is checked at states no more than ``resolution`` apart in that metric (default 2 cm for any point of
the arm and hand, fingertips included; on the WAM the palm then moves at most 1 cm between checks, median
5 mm, measured over random motions).
"""

from __future__ import annotations

import functools
import logging
import threading
import weakref
from typing import Sequence

import coal
import numpy as np

from stairgrasp.services.planning.clearance import BOX, CAPSULE, CYLINDER, SPHERE, scene_pending, self_pending
from stairgrasp.services.planning.errors import PlanningError
from stairgrasp.services.planning.kinematics import GeomPlacer
from stairgrasp.services.planning.occupancy import CLEAR_MARGIN, Occupancy
from stairgrasp.services.planning.scene import SceneObstacle
from stairgrasp.services.robot_model import RobotModel
from stairgrasp.services.robot_model.aperture import fingertip_geoms
from stairgrasp.services.robot_model.distance_field import SphereTable

__all__ = ["CollisionChecker", "bisection_order"]

log = logging.getLogger(__name__)

_COVER_SPACING_HAND, _COVER_SPACING_ARM = 0.01, 0.02  # [m] outer sphere covers (the search's own spacings)
_FIRST_CHUNK = 16  # states of a motion checked before the rest (coarse-to-fine: a colliding motion stops early)
_REGION_MARGIN = 0.1  # [m] the occupancy region beyond the robot's reach (hand standoffs; beyond it coal decides)
_warm_lock = threading.Lock()
_warmed: list[bool] = []  # the kernels ran once in this process (``CollisionChecker._warm_up``)


def bisection_order(n: int) -> np.ndarray:
    """Indices 0..n-1 in coarse-to-fine (van der Corput) order: the middle first, then the quarters, ...
    (read-only; kept per n)."""
    return _bisection_order(max(int(n), 0))


@functools.lru_cache(maxsize=4096)
def _bisection_order(n: int) -> np.ndarray:
    """Level by level (1, 2, 4, ... up to 4 n parts), the indices ``int(k n / (2 level))`` for odd k, each index
    at its first appearance, then any index no level gave, in increasing order."""
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    parts = []
    level = 1
    while level <= 4 * n:
        k = np.arange(1, 2 * level, 2)
        parts.append(np.minimum(n - 1, (k * n / (2 * level)).astype(np.int64)))
        level *= 2
    seq = np.concatenate(parts)
    _, first = np.unique(seq, return_index=True)
    order = seq[np.sort(first)]
    if len(order) < n:
        order = np.concatenate((order, np.setdiff1d(np.arange(n), order)))
    order.setflags(write=False)
    return order


def _primitive(geometry: coal.CollisionGeometry) -> tuple[int, np.ndarray] | None:
    """(kind, parameters (4,)) of ``clearance.shape_distance``: box (half sides, -), sphere (radius, -, -, -),
    capsule and cylinder (radius, half length, -, -) [m]; None for other shapes."""
    if isinstance(geometry, coal.Box):
        return BOX, np.r_[np.asarray(geometry.halfSide, dtype=np.float64), 0.0]
    if isinstance(geometry, coal.Sphere):
        return SPHERE, np.array([float(geometry.radius), 0.0, 0.0, 0.0])
    if isinstance(geometry, coal.Capsule):
        return CAPSULE, np.array([float(geometry.radius), float(geometry.halfLength), 0.0, 0.0])
    if isinstance(geometry, coal.Cylinder):
        return CYLINDER, np.array([float(geometry.radius), float(geometry.halfLength), 0.0, 0.0])
    return None


class CollisionChecker:
    """Checks batches of states ``Q`` (S, n_arm + n_hand) [rad] (arm then hand joints) of one robot.

    Not thread-safe (its caches and coal request); give each worker its own (it is cheap to build).
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self._pm = model.model
        self._gm = model.collision_model
        objs = self._gm.geometryObjects
        self.n_geoms = len(objs)
        self._geoms = [o.geometry for o in objs]
        centres, radii = np.zeros((self.n_geoms, 3)), np.zeros(self.n_geoms)
        for g, geometry in enumerate(self._geoms):
            geometry.computeLocalAABB()
            centres[g], radii[g] = np.asarray(geometry.aabb_center), float(geometry.aabb_radius)
        self._centre_local, self._radius = centres, radii
        moving = set(model.geom_ids_moved_by(0))
        self.fixed_ids = tuple(i for i in model.arm_geom_ids if i not in moving)
        self.arm_ids = np.array([i for i in model.arm_geom_ids if i in moving], dtype=np.int64)
        self.hand_ids = np.array(model.hand_geom_ids, dtype=np.int64)
        moved_by = model.hand_geom_joints()
        self.palm_mask = np.array([not moved_by[int(g)] for g in self.hand_ids])  # hand geoms no hand joint moves
        self.palm_ids = tuple(int(g) for g in self.hand_ids[self.palm_mask])
        self.tip_mask = np.zeros(len(self.hand_ids), dtype=bool)  # the distal finger links (``tips_scene``)
        self.tip_mask[fingertip_geoms(model)] = True
        self.tip_mask &= ~self.palm_mask
        self.finger_ids = tuple(int(g) for g in self.hand_ids[~self.palm_mask])
        fixed = set(self.fixed_ids)
        pairs = [(a, b) for a, b in model.self_collision_pairs if not (a in fixed and b in fixed)]
        self._pair_a = np.array([a for a, _ in pairs], dtype=np.int64)
        self._pair_b = np.array([b for _, b in pairs], dtype=np.int64)
        self._pair_r = self._radius[self._pair_a] + self._radius[self._pair_b]
        self._idx_q = np.concatenate((model.arm_idx_q, model.hand_idx_q))
        self._placer = GeomPlacer(model)
        hand = set(model.hand_geom_ids)
        tables = {spacing: SphereTable(self._geoms, spacing) for spacing in (_COVER_SPACING_HAND, _COVER_SPACING_ARM)}
        covers = [tables[_COVER_SPACING_HAND if g in hand else _COVER_SPACING_ARM].outer[g] for g in range(self.n_geoms)]
        self._cover_n = np.array([len(r) for _, r in covers])  # spheres per geom (``_pair_side`` compares them)
        # the fixed geoms' sphere covers in the world (no joint moves them): a scene whose occupancy grid every
        # sphere clears needs no coal check of them (nor its octree, ``SceneObstacle.obstacle``)
        self._fixed_balls = (np.zeros((0, 3)), np.zeros(0))
        if self.fixed_ids:
            R_f, t_f = model._placements_pinocchio(model.q_full(model.home_q_arm)[None, :], list(self.fixed_ids))
            self._fixed_balls = (np.vstack([covers[g][0] @ R_f[0, n].T + t_f[0, n]
                                            for n, g in enumerate(self.fixed_ids)]),
                                 np.concatenate([covers[g][1] for g in self.fixed_ids]))
        for g in self.fixed_ids:  # never placed against the scene, and in self pairs measured exactly unless they
            covers[g] = (self._centre_local[g][None, :], self._radius[g:g + 1])  # are no primitive: one sphere then
        # every geom's outer spheres in one flat list: centres (N, 3) in the geom's frame, radii (N,) [m]; geom g's
        # from _cover_at[g] to _cover_at[g + 1]
        self._cover_c = np.ascontiguousarray(np.vstack([c for c, _ in covers]))
        self._cover_r = np.concatenate([r for _, r in covers])
        self._cover_at = np.cumsum([0] + [len(r) for _, r in covers]).astype(np.int64)
        # per self pair: the geom measured exactly and the one whose sphere cover is measured against it
        # (kind -1: neither is a primitive, coal decides), see ``_pair_side``
        sides = [self._pair_side(int(a), int(b)) for a, b in zip(self._pair_a, self._pair_b)]
        self._pair_shape = np.array([sd[0] if sd else 0 for sd in sides], dtype=np.int64)
        self._pair_spheres = np.array([sd[1] if sd else 0 for sd in sides], dtype=np.int64)
        prims = [_primitive(self._geoms[int(g)]) if sd else None for g, sd in zip(self._pair_shape, sides)]
        self._pair_kind = np.array([-1 if pr is None else pr[0] for pr in prims], dtype=np.int64)
        self._pair_params = np.array([np.zeros(4) if pr is None else pr[1] for pr in prims]).reshape(-1, 4)
        self._request = coal.CollisionRequest()
        self._result = coal.CollisionResult()
        # per scene, kept only while the scene lives (a request's scene is dropped with the request: no growth)
        self._fixed_cache: weakref.WeakKeyDictionary[SceneObstacle, bool] = weakref.WeakKeyDictionary()
        self._occupancy_cache: weakref.WeakKeyDictionary[SceneObstacle, Occupancy | None] = \
            weakref.WeakKeyDictionary()
        self._reach_cache: dict[bytes, float] = {}
        self.weights = self._lever_arms()
        self.weights.setflags(write=False)
        # every point of a moving geom lies within weights[0] of the first arm joint's origin (the fixed geoms are
        # checked by coal once per scene): the occupancy grids cover that, and a hand backed off by a standoff
        half = float(self.weights[0]) + _REGION_MARGIN
        self.region = (model.p_world_first_joint - half, model.p_world_first_joint + half)  # (3,) corners [m]
        self.n_states_checked = 0
        self.n_narrow_phase = 0
        with _warm_lock:
            if not _warmed:
                self._warm_up()
                _warmed.append(True)

    def _warm_up(self) -> None:
        """Run the compiled kernels once on a tiny scene (numba loads them from its disk cache, or compiles them,
        on a process's first call: a second or more), so that no request's time budget pays for it."""
        n_arm = self.model.n_arm
        q = np.concatenate((self.model.home_q_arm, np.zeros(self.model.n_hand)))
        q = np.clip(q, np.concatenate((self.model.arm_lower, self.model.hand_lower)),
                    np.concatenate((self.model.arm_upper, self.model.hand_upper)))
        p = self.model.p_world_first_joint + np.array([[0.5, 0.5, 0.0], [0.5, 0.52, 0.0]])
        full = SceneObstacle.from_points(p, 0.01)
        rest = SceneObstacle.from_points(p[:1], 0.01)
        moved = q.copy()
        moved[:n_arm] = 0.5 * (self.model.arm_lower + self.model.arm_upper)
        self.check(q[None, :], [(q, moved)], 0.05, full, rest, 0.01, full)
        self.check(q[None, :], [(q, moved)], 0.05, full)
        self._occupancy_cache.clear()
        self._fixed_cache.clear()
        self.n_states_checked = self.n_narrow_phase = 0

    def _pair_side(self, a: int, b: int) -> tuple[int, int] | None:
        """(shape, spheres): the geom of the pair measured exactly and the one whose sphere cover is measured
        (the one with fewer spheres where both are primitives), or None when neither is a primitive."""
        exact = [g for g in (a, b) if _primitive(self._geoms[g]) is not None]
        if not exact:
            return None
        if len(exact) == 2:
            shape = a if self._cover_n[a] >= self._cover_n[b] else b  # the sphere side: fewer spheres
        else:
            shape = exact[0]
        return shape, (b if shape == a else a)

    # ------------------------------------------------------------------------------------------ metric
    def _lever_arms(self) -> np.ndarray:
        """(n_arm + n_hand,) [m/rad]: the farthest any geom point moved by each joint can be from its axis."""
        m, objs = self._pm, self._gm.geometryObjects
        jids = [m.getJointId(n) for n in self.model.arm_joints + self.model.hand.joint_names]
        out = np.zeros(len(jids))
        for k, jid in enumerate(jids):
            best = 0.0
            for g, o in enumerate(objs):
                reach = float(np.linalg.norm(o.placement.act(self._centre_local[g]))) + self._radius[g]
                j = o.parentJoint
                while j != 0 and j != jid:
                    reach += float(np.linalg.norm(m.jointPlacements[j].translation))
                    j = m.parents[j]
                if j == jid:
                    best = max(best, reach)
            out[k] = max(best, 1e-3)
        return out

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Weighted L1 distance [m] between states (..., n) (n = n_arm: arm only, or n_arm + n_hand); a bound
        on any robot point's travel."""
        d = np.abs(np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64))
        return d @ self.weights[:d.shape[-1]]

    def interpolate(self, a: np.ndarray, b: np.ndarray, resolution: float) -> np.ndarray:
        """States strictly between a and b (K, n), at most ``resolution`` [m] apart (endpoints excluded)."""
        n_steps = int(np.ceil(float(self.distance(a, b)) / resolution))
        if n_steps <= 1:
            return np.zeros((0, len(a)))
        s = np.arange(1, n_steps)[:, None] / n_steps
        return a + s * (b - a)

    def finger_reach(self, q_hand: np.ndarray) -> float:
        """How far along out from the palm the fingers' geometry reaches at these hand joints [m] (their
        bounding spheres' farthest point)."""
        q_hand = np.asarray(q_hand, dtype=np.float64)
        key = q_hand.tobytes()
        reach = self._reach_cache.get(key)
        if reach is None:
            T = self.model.hand_placements(q_hand)  # (G, 4, 4) palm frame
            fingers = ~self.palm_mask
            ids = self.hand_ids[fingers]
            z = np.einsum("gj,gj->g", T[fingers, 2, :3], self._centre_local[ids]) + T[fingers, 2, 3]
            reach = float(np.max(z + self._radius[ids])) if fingers.any() else 0.0
            if len(self._reach_cache) > 64:
                self._reach_cache.clear()
            self._reach_cache[key] = reach
        return reach

    # ------------------------------------------------------------------------------------ scene tests
    def _fixed_free(self, scene: SceneObstacle) -> bool:
        hit = self._fixed_cache.get(scene)
        if hit is not None:
            return hit
        free = True
        occ = None if scene.empty or not self.fixed_ids else self.occupancy(scene)
        # coal only when some fixed geom's cover sphere meets an occupied cell of the grid (or there is no grid)
        if not scene.empty and self.fixed_ids and (occ is None or not np.all(occ.clear_spheres(*self._fixed_balls))):
            q = self.model.q_full(self.model.home_q_arm)
            free = not self.model.arm_in_collision(q, scene.obstacle, self.fixed_ids, include_self=False)
        self._fixed_cache[scene] = free
        return free

    def occupancy(self, scene: SceneObstacle) -> Occupancy | None:
        """The scene's occupancy grid over the robot's reach (built on first use, kept while the scene lives), or
        None when the scene's obstacle is not an octree."""
        if scene in self._occupancy_cache:
            return self._occupancy_cache[scene]
        if scene.points is not None:
            occ = Occupancy.from_points(scene.points, scene.resolution, self.region)
        else:
            occ = None if scene.obstacle is None else Occupancy.from_obstacle(scene.obstacle, self.region)
        self._occupancy_cache[scene] = occ
        return occ

    def _pending(self, R: np.ndarray, t: np.ndarray, shift: np.ndarray, ids: np.ndarray,
                 scene: SceneObstacle) -> np.ndarray:
        """(S, k) bool: the geoms ``ids`` (k,) placed at R (S, G + 1, 3, 3), t (S, G + 1, 3) less ``shift``
        (S, 3) [m] that coal must check against the scene (the rest certainly touch nothing of it)."""
        S, k = R.shape[0], len(ids)
        if scene.empty or k == 0 or S == 0:
            return np.zeros((S, k), dtype=bool)
        occ = self.occupancy(scene)
        if occ is None:
            if scene.tree is None:
                return np.ones((S, k), dtype=bool)
            centres = (R[:, ids] @ self._centre_local[ids][None, :, :, None])[..., 0] + t[:, ids] - shift[:, None]
            r = self._radius[ids] + scene.inflation
            d, _ = scene.tree.query(centres.reshape(-1, 3), k=1, distance_upper_bound=float(r.max()))
            return d.reshape(S, k) <= r[None, :]
        return scene_pending(R, t, shift, ids, self._centre_local, self._radius, self._cover_c, self._cover_r,
                             self._cover_at, *occ.kernel_args, CLEAR_MARGIN)

    def _self_pending(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(S, P) bool: the self pairs coal must check at geoms placed at R (S, G + 1, 3, 3), t (S, G + 1, 3)."""
        return self_pending(R, t, self._pair_a, self._pair_b, self._pair_shape, self._pair_spheres, self._pair_kind,
                            self._pair_params, self._centre_local, self._radius, self._cover_c, self._cover_r,
                            self._cover_at)

    def _collides(self, g: int, R: np.ndarray, t: np.ndarray, other, T_other: coal.Transform3s) -> bool:
        self._result.clear()
        self.n_narrow_phase += 1
        return bool(coal.collide(self._geoms[g], coal.Transform3s(R, t), other, T_other, self._request, self._result))

    # ---------------------------------------------------------------------------------------- checking
    def _check(self, Q: np.ndarray, arm_scene: SceneObstacle, hand_scene: SceneObstacle, standoff: float,
               stop: bool, palm_scene: SceneObstacle | None, group: np.ndarray | None = None,
               tips_scene: SceneObstacle | None = None) -> np.ndarray:
        """(S,) bool validity of states Q (S, n). With ``stop``, the states form motions (``group`` (S,) int:
        the motion of each state; None: one motion) and a motion's states are all False from its first
        colliding state on (the rest of it is not checked)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        n = self.model.n_arm + self.model.n_hand
        if Q.ndim != 2 or Q.shape[1] != n:
            raise PlanningError(f"states must be (S, {n}) arm + hand joint values, got shape {Q.shape}")
        S = len(Q)
        valid = np.ones(S, dtype=bool)
        if S == 0:
            return valid
        if not self._fixed_free(arm_scene):
            valid[:] = False
            return valid
        group = np.zeros(S, dtype=np.int64) if group is None else np.asarray(group, dtype=np.int64)
        Q_full = np.empty((S, len(self.model.q_neutral)))
        Q_full[:] = self.model.q_neutral
        Q_full[:, self._idx_q] = Q
        R, t, out = self._placer.place(Q_full)
        self.n_states_checked += S
        shift = standoff * out if standoff else np.zeros((S, 3))  # the hand's back-off (S, 3) [m]
        none = np.zeros((S, 3))
        palm_scene = palm_scene or hand_scene
        tips_scene = tips_scene or hand_scene
        inner = ~self.palm_mask & ~self.tip_mask
        pend_arm = self._pending(R, t, none, self.arm_ids, arm_scene)
        if palm_scene is hand_scene and tips_scene is hand_scene:
            pend_hand = self._pending(R, t, shift, self.hand_ids, hand_scene)
        else:
            pend_hand = np.zeros((S, len(self.hand_ids)), dtype=bool)
            for mask, scene in ((inner, hand_scene), (self.tip_mask, tips_scene), (self.palm_mask, palm_scene)):
                if mask.any():
                    pend_hand[:, mask] = self._pending(R, t, shift, self.hand_ids[mask], scene)
        pend_self = self._self_pending(R, t)
        # coal on what is left, in state order
        s_arm, k_arm = np.nonzero(pend_arm)
        s_hand, k_hand = np.nonzero(pend_hand)
        s_self, k_self = np.nonzero(pend_self)
        state = np.concatenate((s_arm, s_hand, s_self))
        if state.size == 0:
            return valid
        kind = np.concatenate((np.zeros(len(s_arm), np.int8), np.ones(len(s_hand), np.int8),
                               np.full(len(s_self), 2, np.int8)))
        index = np.concatenate((k_arm, k_hand, k_self))
        order = np.argsort(state, kind="stable")
        arm_parts = (arm_scene.obstacle.collisionGeometry(), arm_scene.obstacle.getTransform()) \
            if len(s_arm) else None
        hand_parts = (hand_scene.obstacle.collisionGeometry(), hand_scene.obstacle.getTransform()) \
            if pend_hand[:, inner].any() or (tips_scene is hand_scene and pend_hand[:, self.tip_mask].any()) \
            else None
        tips_parts = (tips_scene.obstacle.collisionGeometry(), tips_scene.obstacle.getTransform()) \
            if pend_hand[:, self.tip_mask].any() else None
        palm_parts = (palm_scene.obstacle.collisionGeometry(), palm_scene.obstacle.getTransform()) \
            if pend_hand[:, self.palm_mask].any() else None
        dead = np.zeros(int(group.max()) + 1, dtype=bool)
        for s, kd, k in zip(state[order].tolist(), kind[order].tolist(), index[order].tolist()):
            if not valid[s] or dead[group[s]]:
                continue
            if kd == 0:
                g = int(self.arm_ids[k])
                hit = self._collides(g, R[s, g], t[s, g], *arm_parts)
            elif kd == 1:
                g = int(self.hand_ids[k])
                parts = palm_parts if self.palm_mask[k] else tips_parts if self.tip_mask[k] else hand_parts
                hit = self._collides(g, R[s, g], t[s, g] - shift[s], *parts)
            else:
                a, b = int(self._pair_a[k]), int(self._pair_b[k])
                hit = self._collides(a, R[s, a], t[s, a], self._geoms[b], coal.Transform3s(R[s, b], t[s, b]))
            if hit:
                valid[s] = False
                if stop:
                    dead[group[s]] = True
                    if dead.all():
                        break
        if stop:
            valid &= ~dead[group]
        return valid

    def _first_invalid(self, Q: np.ndarray, arm_scene: SceneObstacle, hand_scene: SceneObstacle,
                       standoff: float, stop: bool, palm_scene: SceneObstacle | None = None,
                       group: np.ndarray | None = None, tips_scene: SceneObstacle | None = None) -> np.ndarray:
        """``_check``; with ``stop``, the first ``_FIRST_CHUNK`` states on their own first, so that a motion
        that collides there costs no more."""
        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        if not stop or len(Q) <= 2 * _FIRST_CHUNK:
            return self._check(Q, arm_scene, hand_scene, standoff, stop, palm_scene, group, tips_scene)
        group = np.zeros(len(Q), dtype=np.int64) if group is None else np.asarray(group, dtype=np.int64)
        head = self._check(Q[:_FIRST_CHUNK], arm_scene, hand_scene, standoff, stop, palm_scene, group[:_FIRST_CHUNK],
                           tips_scene)
        dead = np.zeros(int(group.max()) + 1, dtype=bool)
        dead[group[:_FIRST_CHUNK][~head]] = True
        valid = ~dead[group]
        rest = np.flatnonzero(valid[_FIRST_CHUNK:]) + _FIRST_CHUNK
        if rest.size:
            valid[rest] = self._check(Q[rest], arm_scene, hand_scene, standoff, stop, palm_scene, group[rest],
                                      tips_scene)
            dead[group[rest][~valid[rest]]] = True
        return valid & ~dead[group]

    def valid(self, Q: np.ndarray, arm_scene: SceneObstacle, hand_scene: SceneObstacle | None = None,
              standoff: float = 0.0, palm_scene: SceneObstacle | None = None) -> np.ndarray:
        """(S,) bool: each state free of the scene and of self-collision. The arm is checked against
        ``arm_scene``; the fingers against ``hand_scene`` (default ``arm_scene``) and the palm (the hand geoms
        no hand joint moves) against ``palm_scene`` (default ``hand_scene``), both backed off ``standoff`` m
        along -out."""
        hand_scene = hand_scene or arm_scene
        return self._first_invalid(Q, arm_scene, hand_scene, standoff, False, palm_scene)

    def all_valid(self, Q: np.ndarray, arm_scene: SceneObstacle, hand_scene: SceneObstacle | None = None,
                  standoff: float = 0.0, palm_scene: SceneObstacle | None = None) -> bool:
        """True when every state of Q is valid (as ``valid``); stops at the first invalid one (give Q
        coarse-to-fine)."""
        hand_scene = hand_scene or arm_scene
        return bool(self._first_invalid(Q, arm_scene, hand_scene, standoff, True, palm_scene).all())

    def motion_valid(self, a: np.ndarray, b: np.ndarray, resolution: float, arm_scene: SceneObstacle,
                     hand_scene: SceneObstacle | None = None, standoff: float = 0.0,
                     palm_scene: SceneObstacle | None = None) -> bool:
        """The straight joint-space motion a -> b, endpoints excluded, checked coarse-to-fine at
        ``resolution`` [m] (the weighted-L1 metric)."""
        inner = self.interpolate(np.asarray(a, float), np.asarray(b, float), resolution)
        if len(inner) == 0:
            return True
        return self.all_valid(inner[bisection_order(len(inner))], arm_scene, hand_scene, standoff, palm_scene)

    def motions_valid(self, motions: Sequence[tuple[np.ndarray, np.ndarray]], resolution: float,
                      arm_scene: SceneObstacle, hand_scene: SceneObstacle | None = None, standoff: float = 0.0,
                      palm_scene: SceneObstacle | None = None) -> np.ndarray:
        """(M,) bool: ``motion_valid`` of each motion (a, b), all checked in one batch (``check``)."""
        n = self.model.n_arm + self.model.n_hand
        return self.check(np.zeros((0, n)), motions, resolution, arm_scene, hand_scene, standoff, palm_scene)[1]

    def check(self, states: np.ndarray, motions: Sequence[tuple[np.ndarray, np.ndarray]], resolution: float,
              arm_scene: SceneObstacle, hand_scene: SceneObstacle | None = None, standoff: float = 0.0,
              palm_scene: SceneObstacle | None = None,
              tips_scene: SceneObstacle | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``valid`` of states (S, n) and ``motion_valid`` of motions [(a, b)] (M), in one batch: (S,) and (M,)
        bool. The states first, then the motions' inner states coarse-to-fine across all of them (every
        motion's middle first); each state and each motion stops at its first collision. ``tips_scene``: what
        the distal finger links are checked against (default ``hand_scene``)."""
        hand_scene = hand_scene or arm_scene
        states = np.atleast_2d(np.asarray(states, dtype=np.float64))
        S = states.shape[0] if states.size else 0
        parts, group, level = [states[:S]], [np.arange(S, dtype=np.int64)], [np.full(S, -1.0)]
        for m, (a, b) in enumerate(motions):
            inner = self.interpolate(np.asarray(a, float), np.asarray(b, float), resolution)
            if len(inner):
                parts.append(inner[bisection_order(len(inner))])
                group.append(np.full(len(inner), S + m, dtype=np.int64))
                level.append(np.arange(len(inner)) / len(inner))
        ok = np.ones(S + len(motions), dtype=bool)
        if sum(len(p) for p in parts) == 0:
            return ok[:S], ok[S:]
        order = np.argsort(np.concatenate(level), kind="stable")
        Q, g = np.vstack(parts)[order], np.concatenate(group)[order]
        valid = self._first_invalid(Q, arm_scene, hand_scene, standoff, True, palm_scene, g, tips_scene)
        ok[np.unique(g[~valid])] = False
        return ok[:S], ok[S:]
