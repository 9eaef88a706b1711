"""Full palm poses -> feasible candidates: the back end of the orthogonal and componentwise strategies.

Seed 002 gives a palm pose (approach and hand axes) with the palm at the points' extent along out (Algorithm
1's palmar distance); this backs the palm off by each of search's standoffs (``SearchConfig.standoffs``: the
knuckles in front of the palm site plus a gap), solves the arm for each (position + out by IK, then the wrist
roll that turns the palm's closing axis onto the target's), checks the arm, and finds for each spread the most
closed collision-free opening whose fingertips clear the target's points, exactly as search does for its own
configurations. A pose whose IK fails is skipped, so a list of alternatives in order of preference implements
the seed's axis-order fallback.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import replace

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModel, solve_ik
from stairgrasp.services.robot_model.candidate import Candidate, Funnel

from .config import SearchConfig
from .directions import palm_matches
from .openings import HandTable, smallest_opening
from stairgrasp.services.robot_model.aperture import clearing_starts, local_points
from .result import SearchResult
from .support import FingertipSupport, below_support

__all__ = ["configure_poses"]


def _wrap_into(angle: float, lo: float, hi: float) -> float | None:
    for k in (0, 1, -1, 2, -2):
        a = angle + 2 * np.pi * k
        if lo - 1e-9 <= a <= hi + 1e-9:
            return float(np.clip(a, lo, hi))
    return None


def _tips_x(model: RobotModel, table: HandTable) -> dict[tuple[str, float], np.ndarray]:
    """Per preshape (spread, opening) of ``table`` (those within the joint limits) the distal links' tip ends
    along the palm's closing axis x (F,) [m], palm frame: the same at every palm pose, so made once a call."""
    ends = [local_points(model.collision_model.geometryObjects[model.hand_geom_ids[j]].geometry)[0]
            for j in table.distal]
    out = {}
    for key, entry in table.entries.items():
        xs = []
        for j, e in zip(table.distal, ends):
            W = entry[1][j][:3, :3] @ e.T + entry[1][j][:3, 3:4]  # (3, P) palm frame
            xs.append(W[0, int(np.argmax(W[2]))])  # the end furthest along out
        out[key] = np.asarray(xs)
    return out


def _landing_start(model: RobotModel, obj: np.ndarray, T_palm: np.ndarray, table: HandTable,
                   spreads: tuple[str, ...], config: SearchConfig, landing: FingertipSupport,
                   tips_x: dict[tuple[str, float], np.ndarray]) -> np.ndarray:
    """(S,) per spread the index into the hand's openings of the landing preshape at this palm pose (4, 4),
    or -1: the most closed opening at which every fingertip lies outside the target's side it faces across
    the closing axis (a finger's side is the one it points to fully open; the sides are those of the points
    within ``config.landing_band`` of the palm's axis along y), and some distal link reaches below the support
    plane (``below_support`` at tolerance 0): the fingers come down on the table beside the object.
    ``tips_x``: ``_tips_x`` of ``table``."""
    out = np.full(len(spreads), -1, dtype=np.int64)
    P = (obj - T_palm[:3, 3]) @ T_palm[:3, :3]  # palm frame
    P = P[np.abs(P[:, 1]) <= config.landing_band]
    if P.shape[0] == 0:
        return out
    side_pos, side_neg = float(P[:, 0].max()), float(-P[:, 0].min())
    touching = replace(landing, tolerance=0.0)
    shapes, openings = model.hand_shapes(), model.hand.opening_steps
    for s_k, spread in enumerate(spreads):
        fully_open = tips_x.get((spread, min(openings)))
        if fully_open is None:
            continue
        sign = np.where(fully_open >= 0.0, 1.0, -1.0)
        for o_k in np.argsort(-np.asarray(openings)):  # closed towards open
            tips = tips_x.get((spread, openings[o_k]))
            if tips is None:
                continue
            if np.all(sign * tips >= np.where(sign > 0, side_pos, side_neg)):
                entry = table.entries[(spread, openings[o_k])]
                if any(bool(below_support(shapes, j, T_palm, entry[1][j], touching)[0]) for j in table.distal):
                    out[s_k] = int(o_k)
                break
    return out


def configure_poses(T_targets: np.ndarray, obstacle: Obstacle, model: RobotModel,
                    config: SearchConfig = SearchConfig(), max_candidates: int | None = None,
                    object_points: np.ndarray | None = None,
                    support: FingertipSupport | None = None) -> SearchResult:
    """Candidates for palm poses (P, 4, 4) at the surface (the seed's palm), in order of preference; at most one
    per pose, standoff and spread, each at its close pose (the palm backed off by the standoff along -out).

    The closing axis may be matched either way round (x or -x): the roll nearer the joint's mid-range that
    reaches the pose is taken first. ``point_index`` of each candidate is the index of its pose.
    ``object_points`` (N, 3) [m]: the target's points, for the aperture rule (None: no object to clear).
    ``support``: the support plane the distal links may rest on (``search.support``; with
    ``config.fingertips_on_support``) and land below (``config.fingertips_land``, ``_landing_start``), or None.
    """
    T_targets = np.asarray(T_targets, dtype=np.float64).reshape(-1, 4, 4)
    t0 = time.perf_counter()
    counts: Counter[str] = Counter()
    hand = model.hand
    table = HandTable.of(model, hand.spread_names, hand.opening_steps)
    standoff = config.contact_margin
    standoffs = config.standoffs(model.hand_front_extent(), model.hand.max_fingertip_extension)
    obj = np.zeros((0, 3)) if object_points is None else np.asarray(object_points, np.float64).reshape(-1, 3)
    if len(obj) > config.max_object_points:
        obj = obj[::int(np.ceil(len(obj) / config.max_object_points))]
    roll_k = model.roll_joint_index
    lo, hi = model.arm_lower[roll_k], model.arm_upper[roll_k]
    home = np.asarray(model.home_q_arm)
    resting = support if config.fingertips_on_support else None
    landing = None if support is None or not config.fingertips_land else replace(support,
                                                                                  tolerance=config.landing_depth)
    tips_x = None if landing is None else _tips_x(model, table)
    candidates: list[Candidate] = []
    ms_ik = 0.0
    poses = [(i, T, float(s)) for i, T in enumerate(T_targets) for s in standoffs]
    counts["targets"] += len(T_targets)
    counts["directions"] += len(T_targets)
    counts["standoffs"] += len(poses)
    for i, T, s_palm in poses:
        out, x_target = T[:3, 2], T[:3, 0]
        p = T[:3, 3] - s_palm * out
        t = time.perf_counter()
        sols = solve_ik(model, p, out, home, config.ik)
        ms_ik += (time.perf_counter() - t) * 1e3
        if not sols:
            counts["ik_failed"] += 1
            continue
        q_arm = sols[0].copy()
        x_now = model.fk_arm(q_arm)[:3, 0]
        turn = float(np.arctan2(np.cross(x_now, x_target) @ out, x_now @ x_target))
        options = [_wrap_into(q_arm[roll_k] + turn + flip, lo, hi) for flip in (0.0, np.pi)]
        options = sorted((r for r in options if r is not None), key=lambda r: abs(r - 0.5 * (lo + hi)))
        counts["arm_configs"] += 1
        if not options:
            counts["out_of_limits"] += 1
            continue
        placed = False
        for roll in options:
            q = q_arm.copy()
            q[roll_k] = roll
            T_palm = model.fk_arm(q)
            if not palm_matches(T_palm, p, out, config.ik):
                sols = solve_ik(model, p, out, q, config.ik, {roll_k: float(roll)})
                if not sols:
                    continue
                q = sols[0]
                T_palm = model.fk_arm(q)
            q_open = model.q_full(q, hand.joint_values(hand.spread_names[0], hand.opening_steps[-1]))
            if model.arm_in_collision(q_open, obstacle):
                continue
            placed = True
            translate = table.translates  # plates sliding across: the most closed free opening, no rule
            starts = np.zeros(len(hand.spread_names), dtype=np.int64) if translate else clearing_starts(
                obj, T_palm[None], table, hand.spread_names, hand.grasp_sphere.radius, config.aperture_rule,
                config.aperture_clearance)[0]
            lands = None if landing is None or translate else _landing_start(model, obj, T_palm, table,
                                                                              hand.spread_names, config, landing,
                                                                              tips_x)
            for s_k, spread in enumerate(hand.spread_names):
                start = int(starts[s_k])
                found = None
                if lands is not None and lands[s_k] >= 0:  # the fingers land on the support beside the object
                    found = smallest_opening(model, obstacle, q, T_palm, spread, hand.opening_steps, table, {},
                                             standoff, int(lands[s_k]), int(lands[s_k]), landing)
                if found is None and start < 0:
                    counts["too_wide"] += 1
                    continue
                if found is None:  # the most closed free opening that clears the target by the aperture rule
                    found = smallest_opening(model, obstacle, q, T_palm, spread, hand.opening_steps, table, {},
                                             standoff, start, None if translate else start + config.opening_relax,
                                             resting)
                if found is None:
                    counts["no_free_opening"] += 1
                    continue
                opening, q_full = found
                q_arm_c, q_hand_c = model.split(q_full)
                counts["kept"] += 1
                candidates.append(Candidate(q_arm=q_arm_c, q_hand=q_hand_c,
                                            T_world_palm=model.fk(q_full, model.palm_frame_id), spread=spread,
                                            opening=float(opening), point_index=i, standoff=s_palm))
            break
        if not placed:
            counts["arm_in_collision"] += 1
        if max_candidates is not None and len(candidates) >= max_candidates:
            break
    funnel = Funnel(**counts, ms_ik=ms_ik, ms_total=(time.perf_counter() - t0) * 1e3)
    return SearchResult(candidates=tuple(candidates), funnel=funnel, contact_margin=standoff)
