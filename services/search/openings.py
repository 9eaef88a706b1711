"""The hand's openings: per hand configuration its joint values, geom placements and fingertip bounds
(``HandTable``), and per arm configuration and spread the most closed collision-free opening from a start
opening towards open (seed 000 section 4.3; the start is the most closed opening whose fingertips clear the
object, ``robot_model.aperture``), one configuration at a time (``smallest_opening``) or batched over many
(``free_openings``, the same answers).

Scene checks are made at the close pose, the hand backed off along -out by the contact margin
(``SearchConfig.contact_margin``). With a ``FingertipSupport`` (``search.support``) the distal links
(``HandTable.distal``) are checked against the scene without the support plane's points and against the plane
itself at the close pose (``below_support``); the other geoms against the whole scene.
Batched checks first go through ``VoxelGrid`` / ``ShapeTable`` (``robot_model.voxels``: the grid, its distance
field, then cube by cube, compiled), exact where they answer; coal decides the rest. Verdicts are cached per geom on the hand joint values that move it.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModel
from stairgrasp.services.robot_model.aperture import finger_bounds, finger_profile, fingertip_geoms, profile_edges
from stairgrasp.services.robot_model.distance_field import _HIT_DEPTH
from stairgrasp.services.robot_model.voxels import FREE, HIT, UNKNOWN, ShapeTable, VoxelGrid
from stairgrasp.services.search.support import FingertipSupport, below_support

__all__ = ["HandTable", "free_openings", "palm_core_hits", "smallest_opening"]


def free_openings(model: RobotModel, obstacle: Obstacle, voxels: VoxelGrid | None, shapes: ShapeTable,
                   q_arm: np.ndarray, T_world_palm: np.ndarray, spreads: tuple[str, ...],
                   openings: tuple[float, ...], table: "HandTable", standoff: float,
                   start: "np.ndarray | Callable[[np.ndarray], np.ndarray] | None" = None,
                   relax: int | None = None, support: FingertipSupport | None = None,
                   support_voxels: VoxelGrid | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Index into ``openings`` (R, S) of the first opening (closed towards open, from the start opening up to
    ``relax`` openings past it inclusive; default: up to the last) at which the hand of each arm configuration
    (R, n_arm) with palm pose (R, 4, 4) and each spread is free of the scene (backed off by ``standoff``) and of
    the arm; -1 where none is. The same answers as ``smallest_opening`` per row. Also returns the starts.

    ``start``: (R, S) index into ``openings`` (-1 = none; default 0), or a function giving the (n, S) starts
    of rows (n,) (the aperture rule), asked only for the rows whose palm side is free for some spread; the
    returned starts (R, S) are then -2 where the palm side of the spread hits (the start is not judged).

    ``support``: the distal links (``table.distal``) are checked against ``support.obstacle`` (pre-classified
    on ``support_voxels``, its grid, when given) and the plane (``below_support``) instead of the scene.

    First, per spread, the geoms whose placement is the same at every opening (the palm side: palm, knuckles)
    are decided for every row, coal included; a row they block has no free opening for that spread, and most
    rows end there. Then opening by opening, the fingers of the rows still searching."""
    n_rows = q_arm.shape[0]
    found = np.full((n_rows, len(spreads)), -1, dtype=np.int64)
    lazy = callable(start)
    if n_rows == 0:
        return found, np.full((0, len(spreads)), -1, dtype=np.int64)
    if start is None:
        start = np.zeros((n_rows, len(spreads)), dtype=np.int64)
    elif not lazy:
        start = np.asarray(start)
    R_palm = np.ascontiguousarray(T_world_palm[:, :3, :3])
    t_palm = T_world_palm[:, :3, 3] - standoff * T_world_palm[:, :3, 2]  # backed off along -out
    searching = np.ones((n_rows, len(spreads)), dtype=bool) if lazy else start >= 0
    verdicts: dict[tuple, np.ndarray] = {}  # geom key -> (R,) FREE / HIT / UNKNOWN, -1 = not yet classified
    on_support = frozenset(table.distal) if support is not None else frozenset()

    def scene_of(j: int) -> tuple[Obstacle, VoxelGrid | None]:
        """The obstacle geom j is checked against, and its grid."""
        return (support.obstacle, support_voxels) if j in on_support else (obstacle, voxels)

    def classify(j: int, key: tuple, T_palm_geom: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The verdicts (R,) of geom j (key) with these rows classified by the grid (UNKNOWN without one); a
        distal link on a support first by the plane (HIT where it reaches below)."""
        v = verdicts.get(key)
        if v is None:
            v = verdicts[key] = np.full(n_rows, -1, dtype=np.int8)
        todo = rows[v[rows] < 0]
        scene, grid = scene_of(j)
        if todo.size and j in on_support:
            below = below_support(shapes, j, T_world_palm[todo], T_palm_geom, support)
            v[todo[below]] = HIT
            todo = todo[~below]
            if scene is None:  # nothing above the plane
                v[todo] = FREE
                todo = todo[:0]
        if todo.size:
            if grid is None:
                v[todo] = UNKNOWN
            else:  # placed in the kernel: palm pose of the row x the geom's placement in the palm frame
                v[todo] = shapes.verdicts_in(grid, np.full(todo.size, j), todo, R_palm, t_palm,
                                             T_palm_geom[:3, :3], T_palm_geom[:3, 3])
        return v

    def decide(rows: np.ndarray, geoms: list[tuple[int, tuple, np.ndarray]]) -> np.ndarray:
        """(n,) True where one of the geoms (j, key, T_palm_geom) hits the scene at the row: the grid and its
        distance field first for all (``ShapeTable.verdicts``), then the exact cube tests (``ShapeTable.cubes``)
        and coal for the rows no verdict blocks, coal geom by geom until one hits."""
        blocked = np.zeros(rows.size, dtype=bool)
        columns = []
        for j, key, T_palm_geom in geoms:  # classify each geom where no geom before it hit
            columns.append(classify(j, key, T_palm_geom, rows[~blocked]))
            blocked |= columns[-1][rows] == HIT
        V = np.stack([v[rows] for v in columns], axis=1)  # (n, J)
        unsure = np.flatnonzero(~blocked & np.any(V == UNKNOWN, axis=1))
        if unsure.size and (voxels is not None or support_voxels is not None):
            # the exact cube tests (``ShapeTable.cubes``) on what the grid and its field left open, before coal,
            # each geom on its own scene's grid
            n_u, c_u = np.nonzero(V[unsure] == UNKNOWN)
            on_grid = np.array([scene_of(geoms[c][0])[1] is not None for c in range(len(geoms))])[c_u]
            n_u, c_u = n_u[on_grid], c_u[on_grid]
            r_u = rows[unsure[n_u]]
            Tg = np.stack([g[2] for g in geoms])[c_u]  # (u, 4, 4)
            Rp = R_palm[r_u]
            R = Rp @ Tg[:, :3, :3]
            t = (Rp @ Tg[:, :3, 3, None])[:, :, 0] + t_palm[r_u]
            ids = np.array([g[0] for g in geoms])[c_u]
            exact = np.empty(c_u.size, dtype=np.int8)
            distal = np.isin(ids, list(on_support))
            for sel, grid in ((~distal, voxels), (distal, support_voxels)):
                if sel.any():
                    exact[sel] = shapes.cubes(grid, ids[sel], R[sel], t[sel])
            V[unsure[n_u], c_u] = exact
            for c in np.unique(c_u).tolist():
                sel = c_u == c
                verdicts[geoms[c][1]][r_u[sel]] = exact[sel]
            blocked[unsure] |= np.any(V[unsure] == HIT, axis=1)
            unsure = np.flatnonzero(~blocked & np.any(V == UNKNOWN, axis=1))
        for n, row in zip(unsure.tolist(), V[unsure].tolist()):  # coal decides what the grid could not
            r = int(rows[n])
            for (j, key, T_palm_geom), verdict in zip(geoms, row):
                if verdict == UNKNOWN:
                    verdict = HIT if model.hand_geom_hits(T_world_palm[r], T_palm_geom, j, scene_of(j)[0],
                                                          standoff) else FREE
                    verdicts[key][r] = verdict
                if verdict == HIT:
                    blocked[n] = True
                    break
        return blocked

    # per spread, the geoms whose key is the same at every opening: decided once per row, and a hit blocks
    # every opening of the spread
    constant: dict[str, list[int]] = {}
    for s, spread in enumerate(spreads):
        entries = [e for (sp, _), e in table.entries.items() if sp == spread]
        constant[spread] = [j for j in table.order if len({e[2][j] for e in entries}) == 1]
        rows = np.flatnonzero(searching[:, s])
        if not entries or rows.size == 0 or not constant[spread]:
            continue
        _, T_palm_geoms, keys = entries[0]
        blocked = decide(rows, [(j, keys[j], T_palm_geoms[j]) for j in constant[spread]])
        searching[rows[blocked], s] = False
    if lazy:  # the aperture rule for the rows the palm side leaves
        asked = np.flatnonzero(searching.any(axis=1))
        starts = np.full((n_rows, len(spreads)), -2, dtype=np.int64)
        if asked.size:
            starts[asked] = start(asked)
        start = starts
        start[~searching] = -2
        searching &= start >= 0
    stop = np.full((n_rows, len(spreads)), len(openings) - 1, dtype=np.int64) if relax is None else start + relax
    for o, opening in enumerate(openings):
        for s, spread in enumerate(spreads):
            entry = table.entries.get((spread, opening))
            searching[:, s] &= stop[:, s] >= o
            rows = np.flatnonzero(searching[:, s] & (start[:, s] <= o))
            if entry is None or rows.size == 0:  # outside the hand's joint limits, or all found
                continue
            q_hand, T_palm_geoms, keys = entry
            fixed = set(constant[spread])
            blocked = decide(rows, [(j, keys[j], T_palm_geoms[j]) for j in table.order if j not in fixed])
            free = rows[~blocked]
            if free.size:
                free = free[~model.hand_self_collisions(q_arm[free], np.tile(q_hand, (free.size, 1)),
                                                        T_world_palm[free])]
                found[free, s] = o
                searching[free, s] = False
    return found, start


def smallest_opening(model: RobotModel, obstacle: Obstacle, q_arm: np.ndarray, T_world_palm: np.ndarray,
                      spread: str, openings: tuple[float, ...], hand: "HandTable", cache: dict[tuple, bool],
                      standoff: float, start: int = 0, stop: int | None = None,
                      support: FingertipSupport | None = None) -> tuple[float, np.ndarray] | None:
    """The first opening (closed towards open, from index ``start`` into ``openings`` up to ``stop`` inclusive)
    whose hand is free of the scene and of the arm; with a ``support`` the distal links are checked against
    ``support.obstacle`` and the plane instead of the scene (``free_openings``)."""
    order = hand.order
    on_support = frozenset(hand.distal) if support is not None else frozenset()
    if start < 0:
        return None
    for opening in openings[start:None if stop is None else stop + 1]:
        entry = hand.entries.get((spread, opening))
        if entry is None:  # outside the hand's joint limits
            continue
        q_hand, T_palm_geoms, keys = entry
        free = True
        for j in order:
            key = keys[j]
            hit = cache.get(key)
            if hit is None and j in on_support:  # the plane, then the scene without the plane's points
                below = bool(below_support(model.hand_shapes(), j, T_world_palm, T_palm_geoms[j], support)[0])
                hit = cache[key] = below or model.hand_geom_hits(T_world_palm, T_palm_geoms[j], j, support.obstacle,
                                                                 standoff)
            elif hit is None:
                hit = cache[key] = model.hand_geom_hits(T_world_palm, T_palm_geoms[j], j, obstacle, standoff)
            if hit:
                free = False
                if j != order[0]:  # the geom that hit is likely to hit at the next opening too: try it first
                    order = [j] + [i for i in order if i != j]
                break
        if free:
            q_full = model.q_full(q_arm, q_hand)
            if not model.hand_self_collision(q_full):
                return opening, q_full
    return None


class HandTable:
    """Per hand configuration: q_hand, the hand geoms' palm-frame placements, and per geom a cache key made
    of the hand joint values that move it (so a geom the spread does not move is checked once per opening);
    per spread the fingertip bounds (O, 2) [m] at each opening (``aperture.finger_bounds``; -inf where the
    opening is outside the joint limits), per spread the distal links' depth profile (O, B, 2) [m] on the depth
    bins ``edges`` (``aperture.finger_profile``; -inf outside the joint limits), per opening the fingertip
    reach along out [m], and the positions of the distal links in ``hand_geom_ids`` (``distal``: the geoms a
    ``FingertipSupport`` lets rest on the support plane)."""

    @classmethod
    def of(cls, model: RobotModel, spreads: tuple[str, ...], openings: tuple[float, ...]) -> "HandTable":
        """The table of this model (a worker's own), built once per spreads and openings (it depends on nothing
        else: the hand model and its geometry are fixed for a model)."""
        tables = _TABLES.setdefault(model, {})
        key = (tuple(spreads), tuple(float(o) for o in openings))
        if key not in tables:
            tables[key] = cls(model, spreads, openings)
        return tables[key]

    def __init__(self, model: RobotModel, spreads: tuple[str, ...], openings: tuple[float, ...]) -> None:
        moved_by = model.hand_geom_joints()
        ids = model.hand_geom_ids
        self.order = sorted(range(len(ids)), key=lambda j: len(moved_by[ids[j]]))  # palm first
        self.distal = tuple(fingertip_geoms(model))
        self.entries: dict[tuple[str, float], tuple[np.ndarray, np.ndarray, list[tuple]]] = {}
        for s in spreads:
            for o in openings:
                q = model.hand.joint_values(s, o)
                if np.any(q < model.hand_lower - 1e-9) or np.any(q > model.hand_upper + 1e-9):
                    continue
                keys = [(j, q[list(moved_by[ids[j]])].round(9).tobytes()) for j in range(len(ids))]
                self.entries[(s, o)] = (q, model.hand_placements(q), keys)
        self.bounds = {s: np.array([finger_bounds(model, s, o) if (s, o) in self.entries else (-np.inf, -np.inf)
                                    for o in openings]) for s in spreads}
        self.reaches = np.array([model.hand.fingertip_extension(o) for o in openings])
        # the fingertips reach equally far at every opening (a parallel gripper's plates slide straight across).
        # The clearing rules model fingers that curl (the BarrettHand's tips sweep in depth as they close, into
        # what lies below them) and take every object as filled out to its outline, so they refuse a rim held
        # between two plates, one inside a bowl or a mug; for sliding plates the search takes the most closed
        # collision-free opening with no rule
        self.translates = bool(self.reaches.max() - self.reaches.min() <= 1e-9) if self.reaches.size else False
        # bins down to the deepest a distal link gets at any opening (the reach interpolates; take a margin)
        self.edges = profile_edges(float(self.reaches.max()) + 0.05)
        blocked = np.full((self.edges.size - 1, 2), -np.inf)
        self.profiles = {s: np.array([finger_profile(model, s, o, self.edges) if (s, o) in self.entries else blocked
                                      for o in openings]) for s in spreads}
        fixed = [j for j in range(len(ids)) if not moved_by[ids[j]]]
        placements = next(iter(self.entries.values()))[1] if self.entries else None
        self.core_centres, self.core_radii = _roll_core(
            [(model.collision_model.geometryObjects[ids[j]].geometry, placements[j]) for j in fixed]
            if placements is not None else [])


_MIN_CORE_RADIUS = 0.005  # [m] smaller core balls decide too little to be worth a look-up
_MAX_CORE_BALLS = 8


def _roll_core(geoms: list[tuple[object, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Balls centred on the palm's z axis, each inside one of the boxes ``geoms`` ((coal geometry, (4, 4)
    placement in the palm frame); other shapes are passed over): centres (B, 3) with x = y = 0 exactly, radii
    (B,) [m]. A turn of the palm about its z axis moves none of them, so a ball that reaches into the scene
    blocks the hand at every roll, spread and opening (``palm_core_hits``). Per box, along the axis, the largest
    ball first, then those not inside a ball already taken, down to ``_MIN_CORE_RADIUS``."""
    balls: list[tuple[float, float]] = []  # (z, radius)
    for geometry, T in geoms:
        if type(geometry).__name__ != "Box":
            continue
        half = np.asarray(geometry.halfSide, dtype=np.float64)
        R, c = T[:3, :3], T[:3, 3]
        reach = float(np.linalg.norm(half))
        z = np.linspace(c[2] - reach, c[2] + reach, 401)
        # a ball at (0, 0, z) lies inside the box when, along each box axis, its offset plus the radius fits
        offset = np.abs((np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1) - c) @ R)  # (Z, 3)
        radius = np.min(half - offset, axis=1)
        for n in np.argsort(-radius, kind="stable"):
            if radius[n] < _MIN_CORE_RADIUS or len(balls) >= _MAX_CORE_BALLS:
                break
            if all(abs(z[n] - zb) + radius[n] > rb for zb, rb in balls):
                balls.append((float(z[n]), float(radius[n])))
    centres = np.zeros((len(balls), 3))
    centres[:, 2] = [zb for zb, _ in balls]
    return centres, np.array([rb for _, rb in balls], dtype=np.float64)


def palm_core_hits(voxels: VoxelGrid, table: "HandTable", T_world_palm: np.ndarray, standoff: float) -> np.ndarray:
    """(R,) True where a ball of ``table``'s roll core (``HandTable.core_centres``) at palm poses (R, 4, 4),
    backed off by ``standoff`` along -out, reaches ``_HIT_DEPTH`` into an occupied cube of the grid (its exact
    distance bound, as an inner sphere's HIT in ``SphereTable.hits``): the palm side hits there at every roll
    about the palm's z axis, so ``free_openings`` would find no opening for any spread. False where the grid has
    no exact distance field to ask."""
    T = np.asarray(T_world_palm, dtype=np.float64)
    hit = np.zeros(T.shape[0], dtype=bool)
    field = voxels.distance
    if field is None or field.empty or not voxels.exact or table.core_radii.size == 0 or T.shape[0] == 0:
        return hit
    z_axis = T[:, :3, 2]
    base = T[:, :3, 3] - standoff * z_axis
    centres = base[:, None, :] + table.core_centres[None, :, 2, None] * z_axis[:, None, :]  # (R, B, 3)
    return np.any(field.upper(centres) < table.core_radii - _HIT_DEPTH, axis=1)


_TABLES: "weakref.WeakKeyDictionary[RobotModel, dict[tuple, HandTable]]" = weakref.WeakKeyDictionary()
