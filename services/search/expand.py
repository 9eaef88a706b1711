"""Grasp-point expansion: 3-D grasp points -> feasible arm + hand configurations (seed 000 chapter 4).

For each grasp point: directions (yaw x pitch, or one IK-chosen direction in naive/roll), the palm standoffs
(``SearchConfig.standoffs``: the palm site that far back along -out from the point), one IK solution per
direction and standoff, wrist rolls (set on the last arm joint; re-solved with the roll locked if the roll
moves the palm on this arm), then per spread the most closed collision-free opening whose fingertips clear the
target's points across the closing direction (``robot_model.aperture``), towards open. A candidate's
``T_world_palm`` is the palm pose at which the hand closes (docs/architecture.md "The grasp contract"); every
kept candidate is inside the joint limits, free of the scene at that pose (the hand backed off only by
``SearchConfig.contact_margin``) and free of self-collision.

IK in ``full`` mode: with the robot's closed-form solver (``RobotModel.closed_form_ik``, the WAM's) every
direction of every point in one call, the solution nearest the IK seed posture (``home_q_arm``); otherwise
(``SearchConfig.closed_form_ik=False``, or an arm without one) damped least squares, all directions of a point
together, seeded with the same direction's solution at the previous point, then home, then random.

The checks are batched over all points: the arm once per IK solution (the geoms the roll does not move, and
the arm's self-collision when the roll moves no arm geom; the geoms it moves once per roll), then the hand for
every (arm configuration, spread) together: the palm side (the geoms no opening moves) for every row first,
then opening by opening the fingers of the rows it did not block. Scene checks first go through ``VoxelGrid`` /
``ShapeTable`` (``robot_model.voxels``) and the grid's distance field (``robot_model.distance_field``): numpy
classifications of each placed geom against the octree's occupied cells that are exact where they answer
(FREE: no occupied cell meets the geom's bounds, or every sphere of a cover is clear of the occupied cubes;
HIT: an inner sphere or a point inside the geom reaches into an occupied cell; compiled with numba,
``robot_model.grid_verdicts``), then, for what is left near contact, cube by cube (``robot_model.cube_tests``:
separating axes for boxes, segment-to-cube distances for capsules and spheres); coal decides the rest, so the
answers are coal's (docs/architecture.md, "The batched collision checker"). Hand verdicts are cached per geom
on the hand joints that move it (the palm side once per roll, a finger the spread does not move once per
opening); self-collision pairs whose bounding spheres or sphere covers are apart are not asked.

With a ``FingertipSupport`` (``search.support``: the scene's support plane) the distal finger links are checked
against the scene without the plane's points (its own grid, built beside the scene's) and against the plane
itself, so a preshape's fingertips may rest on the table but not go through it; everything else as above.
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModel, solve_ik, solve_ik_batch
from stairgrasp.services.robot_model.aperture import clearing_starts
from stairgrasp.services.robot_model.candidate import CandidateBatch, Funnel
from stairgrasp.services.robot_model.threads import in_background
from stairgrasp.services.robot_model.voxels import VoxelGrid, octree_cells
from stairgrasp.services.search.config import SearchConfig, SearchConstraints
from stairgrasp.services.search.directions import approach_direction, azimuth, palm_matches
from stairgrasp.services.search.errors import SearchError
from stairgrasp.services.search.openings import HandTable, free_openings, palm_core_hits
from stairgrasp.services.search.result import SearchResult
from stairgrasp.services.search.support import FingertipSupport

__all__ = ["expand"]

# two unit directions closer than this (cosine; about 1.4e-6 rad) are the same: the grid's yaws at pitch 90 deg
_SAME_DIRECTION = 1.0 - 1e-12

log = logging.getLogger(__name__)


class _Clock:
    def __init__(self) -> None:
        self.ms: Counter[str] = Counter()

    def run(self, stage: str, fn, *args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.ms[stage] += (time.perf_counter() - t) * 1e3


@dataclass(frozen=True)
class _Records:
    """Arm configurations at their rolls: IK solution index (R,) into the search's list, q_arm (R, n_arm),
    palm poses at close (R, 4, 4)."""

    config: np.ndarray
    q_arm: np.ndarray
    T_world_palm: np.ndarray


def expand(
    grasp_points: np.ndarray,
    obstacle: Obstacle,
    model: RobotModel,
    config: SearchConfig = SearchConfig(),
    constraints: SearchConstraints = SearchConstraints(),
    segment_ids: np.ndarray | None = None,
    cloud: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    only: tuple[int, int] | None = None,
    support: FingertipSupport | None = None,
) -> SearchResult:
    """Expand grasp points into feasible candidates.

    Args:
        grasp_points: (K, 3) world points [m] on the surface in front of the palm centre (the palm site is
            a standoff back along -out from each).
        obstacle: the scene (a coal octree of the cloud, see ``obstacle_from_points``), or None.
        model: robot model (not thread-safe: one per worker, ``RobotModel.clone``); its hand is the hand.
        config: mode and grids (seed 000 chapter 4 defaults).
        constraints: approach cone, workspace box, target segment.
        segment_ids: (K,) segment id of each point, needed when ``constraints.target_segment`` is set.
        cloud, labels: (N, 3) world points [m] and their (N,) segment ids: the target's points of each grasp
            point (those of its segment) for the aperture rule; without them the fingertips need only clear
            the grasp point itself.
        only: (start, stop): expand only grasp points start..stop-1 (a shard); the scene's grids are still those
            of all the points, so each point's candidates are the ones the whole search gives it (exact with
            closed-form IK; DLS warm-starts each point from the one before it, so a shard's first point may
            differ), and the funnel counts only the shard's points.
        support: the support plane the distal links may rest on (``search.support``), or None: every hand geom
            against ``obstacle``.

    Candidates come in the order point, direction (pitch-major), standoff, roll, spread.
    """
    points = np.asarray(grasp_points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise SearchError(f"grasp_points must be a finite (K, 3) array, got shape {points.shape}")
    hand = model.hand
    if constraints.target_segment is not None:
        if segment_ids is None or np.shape(segment_ids) != (points.shape[0],):
            raise SearchError("a target segment needs segment_ids of shape (K,)")
    first, stop = (0, points.shape[0]) if only is None else (int(only[0]), int(only[1]))
    if not 0 <= first < stop <= points.shape[0]:
        raise SearchError(f"only {only} must be a range inside the {points.shape[0]} grasp points")
    t_start = time.perf_counter()
    counts: Counter[str] = Counter()
    clock = _Clock()

    roll_k = model.roll_joint_index
    if config.mode == "naive":
        rolls = np.array([0.5 * (model.arm_lower[roll_k] + model.arm_upper[roll_k])])
    else:
        rolls = config.rolls
    # every mode tries the hand's spreads and the smallest collision-free opening (the rule; the
    # modes differ in how the arm's orientation is searched)
    spreads = hand.spread_names
    openings = hand.opening_steps
    table = HandTable.of(model, spreads, openings)
    q_hand_open = hand.joint_values(spreads[0], openings[-1])
    arm_rolled = set(model.geom_ids_moved_by(roll_k, skip_symmetric=True))
    arm_fixed = [i for i in model.arm_geom_ids if i not in arm_rolled]
    arm_rolled_ids = [i for i in model.arm_geom_ids if i in arm_rolled]
    p_base = model.T_world_base[:3, 3]
    standoff = config.contact_margin  # the hand checks' back-off at the close pose [m]
    # (G,) palm site to the grasp point [m]
    standoffs = config.standoffs(model.hand_front_extent(), model.hand.max_fingertip_extension)
    home = np.asarray(model.home_q_arm)
    # the scene's grids and distance field (``_voxel_grids``; scipy's transform releases the GIL) built on a
    # kernel thread while the IK and the rolls run here; a small search never asks for them
    model.hand_shapes()  # built here, not on the other thread (the model is not thread-safe)
    grid_job = support_job = None
    reach = standoff + float(standoffs.max())
    if obstacle is not None and config.mode == "full":
        grid_job = in_background(_voxel_grids, obstacle, points, model, table, reach)
    if support is not None and support.obstacle is not None and config.mode == "full":
        support_job = in_background(_voxel_grids, support.obstacle, points, model, table, reach)
    by_direction: dict[tuple[float, float, float], np.ndarray] = {}  # (yaw, pitch, s) -> last IK solution
    rng = np.random.default_rng(config.ik.rng_seed)

    # 1. directions per point, then IK: with the closed-form solver all points at once, each direction's
    # solution nearest the seed posture; with DLS point by point, each warm-starting the next
    todo: list[tuple[int, np.ndarray, list[tuple[float, float, np.ndarray]]]] = []  # (k, p, directions)
    for k in range(first, stop):
        p = points[k]
        counts["targets"] += 1
        if not constraints.in_workspace(p):
            counts["outside_workspace"] += 1
            continue
        if constraints.target_segment is not None and int(segment_ids[k]) != constraints.target_segment:
            counts["other_segment"] += 1
            continue
        directions = []
        if config.mode == "full":
            az = azimuth(p, p_base)
            seen = np.empty((len(config.pitches) * len(config.yaws), 3))
            n_seen = 0
            for pitch in config.pitches:
                for yaw in config.yaws:
                    out = approach_direction(float(yaw), float(pitch), az)
                    if config.distinct_directions and n_seen and float(np.max(seen[:n_seen] @ out)) > _SAME_DIRECTION:
                        continue  # straight down every yaw is the same direction: its first yaw stands for all
                    seen[n_seen] = out
                    n_seen += 1
                    counts["directions"] += 1
                    if constraints.in_cone(out):
                        directions.append((float(yaw), float(pitch), out))
                    else:
                        counts["outside_approach_cone"] += 1
        else:
            counts["directions"] += 1
        todo.append((k, p, directions))
    if config.mode == "full" and config.closed_form_ik and model.closed_form_ik is not None:
        solved_all, unreachable = clock.run("ik", _solve_closed_form, model, todo, home, standoffs)
    else:
        solved_all, unreachable = None, [0] * len(todo)

    # (k, q_arm, out, standoff, palm site or None: p_k - standoff * out)
    configs: list[tuple[int, np.ndarray, np.ndarray, float, np.ndarray | None]] = []
    for n_todo, (k, p, directions) in enumerate(todo):
        if config.mode == "full":
            counts["standoffs"] += len(directions) * len(standoffs)
            if solved_all is not None:
                solved = solved_all[n_todo]
            else:
                solved = [row for s in standoffs for row in clock.run(
                    "ik", _solve_directions, model, p, float(s), directions, by_direction, home, config, rng)]
            counts["unreachable_direction"] += unreachable[n_todo]
            counts["ik_failed"] += len(directions) * len(standoffs) - len(solved) - unreachable[n_todo]
            configs.extend((k, q, out, s, None) for q, _, _, out, s in solved)  # palm site: p - s out
        else:
            sols = clock.run("ik", solve_ik, model, p, None, home, config.ik)
            if not sols:
                counts["standoffs"] += len(standoffs)
                counts["ik_failed"] += len(standoffs)
                continue
            out = model.fk_arm(sols[0])[:3, 2]
            if not constraints.in_cone(out):
                counts["outside_approach_cone"] += 1
                continue
            counts["standoffs"] += len(standoffs)
            for s in standoffs:  # the same out, the palm backed off along it
                target = p - float(s) * out
                q_s = clock.run("ik", solve_ik, model, target, out, sols[0], config.ik) if s > 0 else sols
                if not q_s:
                    counts["ik_failed"] += 1
                    continue
                configs.append((k, q_s[0], out, float(s), target))

    # 2. rolls per IK solution, then the arm: roll-independent geoms (and self-collision when the roll moves no
    # arm geom) once per IK solution, the geoms the roll moves once per roll
    in_limits = (rolls >= model.arm_lower[roll_k] - 1e-9) & (rolls <= model.arm_upper[roll_k] + 1e-9)
    counts["arm_configs"] += len(rolls) * len(configs)
    counts["out_of_limits"] += int(np.count_nonzero(~in_limits)) * len(configs)
    rec = _roll_all(model, points, configs, rolls[in_limits], config, counts, clock)
    # the voxel pre-classification pays for its grid (a few ms, counted in ms_arm_collision) only on a large
    # search (full mode)
    voxels, arm_grids, support_voxels = None, None, None
    if obstacle is not None and len(rec.config) >= config.grid_min_configs:
        if grid_job is not None:
            voxels, arm_grids = clock.run("arm_collision", grid_job.result)
        else:
            voxels, arm_grids = clock.run("arm_collision", _voxel_grids, obstacle, points, model, table, reach)
    if support is not None and support.obstacle is not None and len(rec.config) >= config.grid_min_configs:
        if support_job is not None:
            support_voxels = clock.run("hand_collision", support_job.result)[0]
        else:
            support_voxels = clock.run("hand_collision", _voxel_grids, support.obstacle, points, model, table,
                                       reach)[0]
    # one arm check per run of rows with the same roll-independent part of q_arm (an IK solution's rolls are
    # consecutive), at the first roll of the run, as a roll-by-roll search would
    part = rec.q_arm[:, :roll_k]
    new_run = np.r_[True, np.any(part[1:] != part[:-1], axis=1)] if len(part) else np.zeros(0, dtype=bool)
    first, rec_check = np.flatnonzero(new_run), np.cumsum(new_run) - 1
    # the palm's roll core first (``palm_core_hits``): where it reaches into the scene, every roll's palm side
    # hits, so the run's rows are palm-side collisions before the arm is asked (the roll turns the palm about
    # its own out axis, so one look-up serves the run)
    core_hit = np.zeros(len(first), dtype=bool)
    if voxels is not None and model.palm_roll_sign is not None and len(first):
        core_hit = clock.run("hand_collision", palm_core_hits, voxels, table, rec.T_world_palm[first], standoff)
    arm_hit = core_hit.copy()
    ask = np.flatnonzero(~core_hit)
    if ask.size:
        check_q = np.tile(model.q_full(home, q_hand_open), (ask.size, 1))
        check_q[:, model.arm_idx_q] = rec.q_arm[first[ask]]
        arm_hit[ask] = clock.run("arm_collision", model.arm_collisions, check_q, obstacle, arm_grids, arm_fixed,
                                 not arm_rolled_ids)
    core_rows = core_hit[rec_check] if len(first) else np.zeros(0, dtype=bool)
    counts["palm_side_collision"] += len(spreads) * int(np.count_nonzero(core_rows))
    arm_free = ~arm_hit[rec_check]
    if arm_rolled_ids:
        for n in np.flatnonzero(arm_free):
            arm_free[n] = not clock.run("arm_collision", model.arm_in_collision,
                                        model.q_full(rec.q_arm[n], q_hand_open), obstacle, arm_rolled_ids)
    counts["arm_in_collision"] += int(np.count_nonzero(~arm_free & ~core_rows))
    free_rows = np.flatnonzero(arm_free)
    q_arm_all, T_all = rec.q_arm[free_rows], rec.T_world_palm[free_rows]

    # 3. the hand: per (arm configuration, spread) the palm side (palm, knuckles) against the scene, then the
    # most closed opening whose fingertips clear the target, then towards open the first free one
    shapes = model.hand_shapes()
    point_of_config = np.array([c[0] for c in configs], dtype=np.int64)
    point_of_row = point_of_config[rec.config[free_rows]] if len(free_rows) else np.zeros(0, np.int64)
    # the palm side first (most rows end there), then the aperture rule only for the rows it leaves
    def starts_of(rows: np.ndarray) -> np.ndarray:
        return _clearing_starts(model, points, point_of_row[rows], T_all[rows], segment_ids, cloud, labels, spreads,
                                table, config)

    # fingertips that keep their reach at every opening (``HandTable.translates``): no clearing rule, the most
    # closed collision-free opening
    relax: int | None = config.opening_relax
    if table.translates:
        starts_of, relax = (lambda rows: np.zeros((rows.size, len(spreads)), dtype=np.int64)), None
    found, start = clock.run("hand_collision", free_openings, model, obstacle, voxels, shapes, q_arm_all, T_all,
                             spreads, openings, table, standoff, starts_of, relax, support, support_voxels)

    counts["palm_side_collision"] += int(np.count_nonzero(start == -2))  # before the aperture rule
    counts["too_wide"] += int(np.count_nonzero(start == -1))
    counts["no_free_opening"] += int(np.count_nonzero((start >= 0) & (found < 0)))
    kept_rows, kept_spreads = np.nonzero((start >= 0) & (found >= 0))  # row-major: point, direction, ..., spread
    counts["kept"] += int(kept_rows.size)
    kept_n = free_rows[kept_rows]
    kept_o = found[kept_rows, kept_spreads]
    # one array per field (``CandidateBatch``): a row becomes a ``Candidate`` only when it is read
    H_table = np.array([[table.entries[(sp, op)][0] if (sp, op) in table.entries else q_hand_open
                         for op in openings] for sp in spreads])  # (S, O, n_hand)
    config_of = rec.config[kept_n]
    standoff_of_config = np.array([c[3] for c in configs], dtype=np.float64)
    candidates = CandidateBatch(rec.q_arm[kept_n], H_table[kept_spreads, kept_o], rec.T_world_palm[kept_n], spreads,
                                kept_spreads, np.asarray(openings, np.float64)[kept_o],
                                point_of_config[config_of] if len(configs) else np.zeros(0, np.int64),
                                standoff_of_config[config_of] if len(configs) else np.zeros(0))

    ms = clock.ms
    funnel = Funnel(**counts, ms_ik=ms["ik"], ms_arm_collision=ms["arm_collision"],
                    ms_hand_collision=ms["hand_collision"], ms_total=(time.perf_counter() - t_start) * 1e3)
    log.debug("search %s: %s", config.mode, funnel)
    return SearchResult(candidates=candidates, funnel=funnel, contact_margin=standoff)


def _clearing_starts(model: RobotModel, points: np.ndarray, point_of_row: np.ndarray, T_world_palm: np.ndarray,
                     segment_ids: np.ndarray | None, cloud: np.ndarray | None, labels: np.ndarray | None,
                     spreads: tuple[str, ...], table: HandTable, config: SearchConfig) -> np.ndarray:
    """(R, S) index into the openings of the most closed opening whose fingertips clear the target's points
    across the closing direction by ``config.aperture_clearance`` under ``config.aperture_rule``
    (``aperture.clearing_starts``); -1 where none does.
    The target of a row is its grasp point's segment in ``cloud`` / ``labels`` (the grasp point alone when
    these are not given)."""
    n_rows = len(point_of_row)
    start = np.full((n_rows, len(spreads)), -1, dtype=np.int64)
    if n_rows == 0:
        return start
    have_segments = cloud is not None and labels is not None and segment_ids is not None
    cloud_pts = None if cloud is None else np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    label_arr = None if labels is None else np.asarray(labels).reshape(-1)
    by_segment: dict[int, np.ndarray] = {}  # the segment's points, thinned (once per segment)
    for k in np.unique(point_of_row).tolist():
        seg = int(segment_ids[k]) if have_segments else -1
        if seg >= 0 and seg not in by_segment:
            pts = cloud_pts[label_arr == seg]
            step = max(1, int(np.ceil(len(pts) / max(1, config.max_object_points))))
            by_segment[seg] = pts[::step]
        # the target: its segment's points and this grasp point (its own: a point's candidates never depend on
        # which other points the search was given, so a shard of the points gives the same candidates)
        target = np.vstack((by_segment[seg], points[k][None, :])) if seg >= 0 else points[k][None, :]
        rows = np.flatnonzero(point_of_row == k)
        start[rows] = clearing_starts(target, T_world_palm[rows], table, spreads,
                                      model.hand.grasp_sphere.radius, config.aperture_rule, config.aperture_clearance)
    return start


def _voxel_grids(obstacle: Obstacle, points: np.ndarray, model: RobotModel, table: HandTable,
                 standoff: float) -> tuple[VoxelGrid | None, list[VoxelGrid] | None]:
    """The grid for the hand checks and the grids for the arm's. The octree's voxel grid with its distance field
    serves both; for a scene too large for a dense grid, the hand's is the grid of the region the hand can reach
    around the grasp points, and the arm's that grid then the whole scene's at the finest coarsened cells that
    fit (which tells only FREE); None when nothing fits."""
    cells = octree_cells(obstacle)
    if cells is None:
        return None, None
    grid = VoxelGrid.from_cells(cells)
    if grid is not None:
        grid = grid.with_distance()
        return grid, [grid]
    shapes = model.hand_shapes()
    bound = np.linalg.norm(shapes.core, axis=1) + shapes.round + np.linalg.norm(shapes.centre, axis=1)  # (J,)
    reach = max(float(np.max(np.linalg.norm(T[:, :3, 3], axis=1) + bound)) for _, T, _ in table.entries.values())
    margin = reach + standoff + 0.01
    region = VoxelGrid.from_cells(cells, (points.min(axis=0) - margin, points.max(axis=0) + margin))
    region = None if region is None else region.with_distance()
    coarse = None
    for factor in (2, 4, 8, 16):
        coarse = VoxelGrid.from_cells(cells, coarsen=factor)
        if coarse is not None:
            break
    arm = [g for g in (region, coarse) if g is not None]
    return region, arm or None


def _roll_all(model: RobotModel, points: np.ndarray,
              configs: list[tuple[int, np.ndarray, np.ndarray, float, np.ndarray]],
              rolls: np.ndarray, config: SearchConfig, counts: Counter, clock: _Clock) -> _Records:
    """Every IK solution of ``configs`` at each roll (n,) [rad] (in-limit rolls), solution-major.

    Where the roll turns the palm about its own out axis (``RobotModel.palm_roll_sign``), the palm pose is the
    IK solution's turned about z; otherwise each roll is re-solved with the roll locked (a failure counts as
    ``ik_failed`` and drops the roll)."""
    roll_k, n_r, n_arm = model.roll_joint_index, len(rolls), model.n_arm
    if not configs or n_r == 0:
        return _Records(np.zeros(0, np.int64), np.zeros((0, n_arm)), np.zeros((0, 4, 4)))
    Q_ik = np.array([c[1] for c in configs])  # (C, n_arm)
    q = np.repeat(Q_ik, n_r, axis=0)
    q[:, roll_k] = np.tile(rolls, len(configs))
    index = np.repeat(np.arange(len(configs)), n_r)
    if model.palm_roll_sign is not None:
        T0 = model.closed_form_ik.palm_poses(Q_ik) if model.closed_form_ik is not None \
            else np.array([model.fk_arm(q_ik) for q_ik in Q_ik])  # (C, 4, 4)
        angle = model.palm_roll_sign * (q[:, roll_k] - Q_ik[index, roll_k])
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        T = T0[index]
        x, y = T[:, :3, 0].copy(), T[:, :3, 1].copy()
        T[:, :3, 0] = c * x + s * y
        T[:, :3, 1] = -s * x + c * y
        return _Records(index, q, T)
    keep, Ts = [], []
    for n in range(q.shape[0]):
        k, _, out, s, p = configs[index[n]]
        p = points[k] - s * out if p is None else p
        T = model.fk_arm(q[n])
        if not palm_matches(T, p, out, config.ik):  # the roll moved the palm on this arm
            sols = clock.run("ik", solve_ik, model, p, out, q[n], config.ik, {roll_k: float(q[n, roll_k])})
            if not sols:
                counts["ik_failed"] += 1
                continue
            q[n] = sols[0]
            T = model.fk_arm(q[n])
        keep.append(n)
        Ts.append(T)
    return _Records(index[keep], q[keep], np.array(Ts).reshape(-1, 4, 4))


def _solve_closed_form(model: RobotModel, todo: list[tuple[int, np.ndarray, list[tuple[float, float, np.ndarray]]]],
                       home: np.ndarray, standoffs: np.ndarray
                       ) -> tuple[list[list[tuple[np.ndarray, float, float, np.ndarray, float]]], list[int]]:
    """Per point of ``todo``: (q_arm, yaw, pitch, out, standoff) of every direction and standoff the closed-form
    IK reaches (the palm site ``standoff`` back along -out from the point), direction-major, the solution nearest
    the seed posture ``home`` (palm targets beyond the arm's reach bound are skipped); and per point how many of
    its (direction, standoff) targets have a direction the arm cannot take at all (a solver with ``reachable``:
    a 5-joint arm's out must lie in its plane), which are not solved."""
    out: list[list[tuple[np.ndarray, float, float, np.ndarray, float]]] = [[] for _ in todo]
    unreachable = [0] * len(todo)
    index = [(n, d) for n, (_, _, dirs) in enumerate(todo) for d in range(len(dirs))]  # direction-major
    if not index or standoffs.size == 0:
        return out, unreachable
    G = standoffs.size
    point = np.array([todo[n][1] for n, _ in index])  # (D, 3)
    outs = np.array([todo[n][2][d][2] for n, d in index])  # (D, 3)
    P = (point[:, None, :] - standoffs[None, :, None] * outs[:, None, :]).reshape(-1, 3)  # (D * G, 3) palm sites
    O = np.repeat(outs, G, axis=0)
    # within the reach bound; rows within 1e-9 m of it are measured as the bound has always been measured
    dist = np.sqrt(np.sum((P - model.p_world_first_joint) ** 2, axis=1))
    near = np.flatnonzero(np.abs(dist - model.reach) < 1e-9)
    dist[near] = [float(np.linalg.norm(P[i] - model.p_world_first_joint)) for i in near]
    takes = getattr(model.closed_form_ik, "reachable", None)
    if takes is not None:
        can = takes(P, O)
        for i in np.flatnonzero(~can):
            unreachable[index[i // G][0]] += 1
        dist[~can] = np.inf
    keep = np.flatnonzero(dist <= model.reach)
    if keep.size == 0:
        return out, unreachable
    q, ok = model.closed_form_ik.solve(P[keep], O[keep], np.tile(home, (keep.size, 1)))
    for i in np.flatnonzero(ok):
        n, d = index[keep[i] // G]
        yaw, pitch, direction = todo[n][2][d]
        out[n].append((q[i].copy(), yaw, pitch, direction, float(standoffs[keep[i] % G])))
    return out, unreachable


def _solve_directions(model: RobotModel, p: np.ndarray, standoff: float,
                      directions: list[tuple[float, float, np.ndarray]],
                      by_direction: dict[tuple[float, float, float], np.ndarray], home: np.ndarray,
                      config: SearchConfig, rng: np.random.Generator
                      ) -> list[tuple[np.ndarray, float, float, np.ndarray, float]]:
    """One DLS IK solution per direction, the palm ``standoff`` [m] back along -out from the point (3,), all
    directions of a point solved together.

    Seeds: the solution of the same direction at the last point that reached it (grasp points lie close
    together), else the home pose; failures retry from home, then from ``config.ik.n_random_seeds`` random
    configurations."""
    if not directions or float(np.linalg.norm(p - model.p_world_first_joint)) > model.reach + standoff:
        return []
    keys = [(yaw, pitch, standoff) for yaw, pitch, _ in directions]
    outs = np.array([out for _, _, out in directions])
    targets = p[None, :] - standoff * outs  # (D, 3) palm sites
    seeds = np.array([by_direction.get(k, home) for k in keys])
    from_home = np.array([k not in by_direction for k in keys])
    q = np.empty_like(seeds)
    ok = np.zeros(len(keys), dtype=bool)
    attempts = [seeds, None] + [rng.uniform(model.arm_lower, model.arm_upper, seeds.shape)
                                for _ in range(config.ik.n_random_seeds)]
    for attempt, start in enumerate(attempts):
        todo = ~ok if attempt != 1 else ~ok & ~from_home
        if attempt == 1:
            start = np.tile(home, (len(keys), 1))
        idx = np.flatnonzero(todo)
        if idx.size == 0:
            continue
        q_try, ok_try = solve_ik_batch(model, targets[idx], outs[idx], start[idx], config.ik)
        q[idx[ok_try]] = q_try[ok_try]
        ok[idx[ok_try]] = True
    solved = []
    for k in np.flatnonzero(ok):
        by_direction[keys[k]] = q[k].copy()
        solved.append((q[k].copy(), directions[k][0], directions[k][1], directions[k][2], standoff))
    return solved
