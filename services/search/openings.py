"""The hand's openings: per hand configuration its joint values, geom placements and fingertip bounds
(``HandTable``), and per arm configuration and spread the most closed collision-free opening from a start
opening towards open (seed 000 section 4.3; the start is the most closed opening whose fingertips clear the
object, ``robot_model.aperture``), one configuration at a time (``smallest_opening``) or batched over many
(``free_openings``, the same answers).

Scene checks are made at the close pose, the hand backed off along -out by the contact margin
(``SearchConfig.contact_margin``).
Batched checks first go through ``VoxelGrid`` / ``ShapeTable`` (``robot_model.voxels``), exact where they
answer; coal decides the rest. Verdicts are cached per geom on the hand joint values that move it.
"""

from __future__ import annotations

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModel
from stairgrasp.services.robot_model.aperture import finger_bounds
from stairgrasp.services.robot_model.voxels import FREE, HIT, UNKNOWN, ShapeTable, VoxelGrid

__all__ = ["HandTable", "free_openings", "smallest_opening"]


def free_openings(model: RobotModel, obstacle: Obstacle, voxels: VoxelGrid | None, shapes: ShapeTable,
                   q_arm: np.ndarray, T_world_palm: np.ndarray, spreads: tuple[str, ...],
                   openings: tuple[float, ...], table: "HandTable", standoff: float,
                   start: np.ndarray | None = None, stop: np.ndarray | None = None) -> np.ndarray:
    """Index into ``openings`` (R, S) of the first opening (closed towards open, from ``start`` (R, S), an index
    into ``openings``, -1 = none; default 0, up to ``stop`` (R, S) inclusive; default the last) at which the
    hand of each arm configuration (R, n_arm) with palm pose (R, 4, 4) and each spread is free of the scene
    (backed off by ``standoff``) and of the arm; -1 where none is. The same answers as ``smallest_opening``
    per row."""
    n_rows = q_arm.shape[0]
    found = np.full((n_rows, len(spreads)), -1, dtype=np.int64)
    if n_rows == 0:
        return found
    start = np.zeros((n_rows, len(spreads)), dtype=np.int64) if start is None else np.asarray(start)
    stop = np.full((n_rows, len(spreads)), len(openings) - 1, dtype=np.int64) if stop is None else np.asarray(stop)
    R_palm = T_world_palm[:, :3, :3]
    t_palm = T_world_palm[:, :3, 3] - standoff * T_world_palm[:, :3, 2]  # backed off along -out
    searching = start >= 0
    verdicts: dict[tuple, np.ndarray] = {}  # geom key -> (R,) FREE / HIT / UNKNOWN, -1 = not yet classified
    # per spread, the geoms whose key is the same at every opening: a hit of one blocks every opening
    constant = {spread: [j for j in table.order
                         if len({e[2][j] for (sp, _), e in table.entries.items() if sp == spread}) == 1]
                for spread in spreads}
    for o, opening in enumerate(openings):
        for s, spread in enumerate(spreads):
            entry = table.entries.get((spread, opening))
            searching[:, s] &= stop[:, s] >= o
            rows = np.flatnonzero(searching[:, s] & (start[:, s] <= o))
            if entry is None or rows.size == 0:  # outside the hand's joint limits, or all found
                continue
            q_hand, T_palm_geoms, keys = entry
            blocked = np.zeros(rows.size, dtype=bool)
            columns = []
            for j in table.order:  # classify each geom where no geom before it hit
                v = verdicts.get(keys[j])
                if v is None:
                    v = verdicts[keys[j]] = np.full(n_rows, -1, dtype=np.int8)
                todo = rows[~blocked & (v[rows] < 0)]
                if todo.size:
                    if voxels is None:
                        v[todo] = UNKNOWN
                    else:
                        Tg = T_palm_geoms[j]
                        R = R_palm[todo] @ Tg[:3, :3]
                        t = R_palm[todo] @ Tg[:3, 3] + t_palm[todo]
                        v[todo] = shapes.classify(voxels, np.full(todo.size, j), R, t)
                column = v[rows]
                blocked |= column == HIT
                columns.append(column)
            for j in constant[spread]:  # blocked at every opening: no free opening for this spread
                searching[rows[verdicts[keys[j]][rows] == HIT], s] = False
            V = np.stack(columns, axis=1)  # (n, J) in table.order
            unsure = np.flatnonzero(~blocked & np.any(V == UNKNOWN, axis=1))
            for n, row in zip(unsure.tolist(), V[unsure].tolist()):  # coal decides what the grid could not
                r = int(rows[n])
                for j, verdict in zip(table.order, row):
                    if verdict == UNKNOWN:
                        verdict = HIT if model.hand_geom_hits(T_world_palm[r], T_palm_geoms[j], j, obstacle,
                                                              standoff) else FREE
                        verdicts[keys[j]][r] = verdict
                    if verdict == HIT:
                        blocked[n] = True
                        break
            free = rows[~blocked]
            if free.size:
                free = free[~model.hand_self_collisions(q_arm[free], np.tile(q_hand, (free.size, 1)),
                                                        T_world_palm[free])]
                found[free, s] = o
                searching[free, s] = False
    return found


def smallest_opening(model: RobotModel, obstacle: Obstacle, q_arm: np.ndarray, T_world_palm: np.ndarray,
                      spread: str, openings: tuple[float, ...], hand: "HandTable", cache: dict[tuple, bool],
                      standoff: float, start: int = 0, stop: int | None = None) -> tuple[float, np.ndarray] | None:
    """The first opening (closed towards open, from index ``start`` into ``openings`` up to ``stop`` inclusive)
    whose hand is free of the scene and of the arm."""
    order = hand.order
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
            if hit is None:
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
    opening is outside the joint limits) and per opening the fingertip reach along out [m]."""

    def __init__(self, model: RobotModel, spreads: tuple[str, ...], openings: tuple[float, ...]) -> None:
        moved_by = model.hand_geom_joints()
        ids = model.hand_geom_ids
        self.order = sorted(range(len(ids)), key=lambda j: len(moved_by[ids[j]]))  # palm first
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
