"""Grasp search core on toy arms and point-cloud scenes (real pinocchio + coal): ``expand`` over grasp points,
seed 002's orthogonal and componentwise proposals, and the wire form of what search returns."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_robot_model import toy_arm, toy_hand

from stairgrasp.services.convert import candidates_from_wire, candidates_to_wire, funnel_to_wire
from stairgrasp.services.robot_model import RobotModel, obstacle_from_points
from stairgrasp.services.robot_model.hand import Sphere
from stairgrasp.services.robot_model.hand_geometry import HandGeometry
from stairgrasp.services.search import (
    ComponentwiseConfig,
    OrthogonalConfig,
    SearchConfig,
    SearchConstraints,
    SearchError,
    approach_direction,
    azimuth,
    best_component,
    componentwise_grasps,
    expand,
    fingertip_support,
    line_models,
    orthogonal_grasps,
    principal_axes,
    slide_targets,
    propose,
    stack_poses,
    yaw_pitch,
)

TABLE_Z = 0.70


def route_counts(funnel, n_spreads: int = 2) -> dict:
    """``Funnel.route_counts``: the counts that do not depend on whether the checks went through a grid."""
    return funnel.route_counts(n_spreads)


def box_surface(rng: np.random.Generator, centre, size, density: float = 40000.0) -> np.ndarray:
    """Points (N, 3) on a box's top face and its four sides (what a camera around the robot sees)."""
    c, h = np.asarray(centre, float), np.asarray(size, float) / 2
    faces = []
    for axis, sign in ((2, 1), (0, -1), (0, 1), (1, 1), (1, -1)):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        n = int(4 * h[u_ax] * h[v_ax] * density) + 1
        p = np.zeros((n, 3))
        p[:, u_ax] = rng.uniform(-h[u_ax], h[u_ax], n)
        p[:, v_ax] = rng.uniform(-h[v_ax], h[v_ax], n)
        p[:, axis] = sign * h[axis]
        faces.append(p + c)
    return np.vstack(faces)


def table(rng: np.random.Generator, n: int = 6000) -> np.ndarray:
    return np.c_[rng.uniform(0.35, 0.95, n), rng.uniform(-0.35, 0.35, n), np.full(n, TABLE_Z)]


BOX_CENTRE = np.array([0.6, 0.0, TABLE_Z + 0.06])
BOX_SIZE = (0.02, 0.06, 0.12)  # thin along x: the toy hand (4 cm between fingers) closes across it


def top_points(k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.4, 0.4, (k, 2)) * np.asarray(BOX_SIZE[:2]) / 2
    return np.c_[BOX_CENTRE[0] + u[:, 0], BOX_CENTRE[1] + u[:, 1], np.full(k, BOX_CENTRE[2] + BOX_SIZE[2] / 2)]


@pytest.fixture(scope="module")
def arm7() -> RobotModel:
    return toy_arm(7)


@pytest.fixture(scope="module")
def lone_box():
    rng = np.random.default_rng(10)
    return obstacle_from_points(np.vstack((table(rng), box_surface(rng, BOX_CENTRE, BOX_SIZE))), 0.01)


@pytest.fixture(scope="module")
def full_on_lone_box(arm7, lone_box):
    return expand(top_points(3), lone_box, arm7, config=SearchConfig(mode="full"))


def off_grid(out: np.ndarray, p: np.ndarray, p_base: np.ndarray, cfg: SearchConfig = SearchConfig()) -> float:
    """Angle [rad] from an out direction (3,) to the nearest direction ``full`` mode commands at point p."""
    az = azimuth(p, p_base)
    grid = np.array([approach_direction(float(y), float(pt), az) for pt in cfg.pitches for y in cfg.yaws])
    return float(np.arccos(np.clip(np.max(grid @ out), -1.0, 1.0)))


def candidate_keys(candidates) -> list[tuple]:
    """What identifies a candidate exactly: its point, spread, opening and joint values."""
    return [(c.point_index, c.spread, c.opening, c.q_arm.tobytes(), c.q_hand.tobytes()) for c in candidates]


def test_config_grids_follow_the_seed() -> None:
    cfg = SearchConfig()
    assert (len(cfg.yaws), len(cfg.pitches), len(cfg.rolls)) == (7, 4, 12)
    np.testing.assert_allclose(np.degrees(cfg.rolls[[0, -1]]), [-165, 165])
    np.testing.assert_allclose(np.degrees(cfg.pitches), [0, 30, 60, 90])
    with pytest.raises(SearchError, match="mode"):
        SearchConfig(mode="greedy")  # type: ignore[arg-type]
    with pytest.raises(SearchError, match="step_deg"):
        SearchConfig(step_deg=0)
    with pytest.raises(SearchError, match="workspace"):
        SearchConstraints(workspace_min=(0, 0, 0))
    with pytest.raises(SearchError, match="grid_min_configs"):
        SearchConfig(grid_min_configs=-1)


def test_directions_round_trip() -> None:
    rng = np.random.default_rng(11)
    np.testing.assert_allclose(approach_direction(0.0, np.pi / 2, 0.3), [0, 0, -1], atol=1e-12)
    base = np.zeros(3)
    p = np.array([1.0, 1.0, 0.0])
    np.testing.assert_allclose(approach_direction(0.0, 0.0, azimuth(p, base)), [np.sqrt(0.5), np.sqrt(0.5), 0])
    for _ in range(50):
        yaw, pitch, az = rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        out = approach_direction(yaw, pitch, az)
        assert abs(np.linalg.norm(out) - 1) < 1e-12
        np.testing.assert_allclose(yaw_pitch(out, az), (yaw, pitch), atol=1e-9)


def test_kept_candidates_are_at_their_points_feasible_and_minimally_open(arm7, lone_box, full_on_lone_box) -> None:
    result, points = full_on_lone_box, top_points(3)
    assert result.candidates, result.funnel
    p_base = arm7.T_world_base[:3, 3]
    hand = arm7.hand
    for c in result.candidates:
        p = points[c.point_index]
        q = arm7.q_full(c.q_arm, c.q_hand)
        T = arm7.fk(q, "palm")
        np.testing.assert_allclose(T, c.T_world_palm, atol=1e-9)
        # the close pose: the palm site the candidate's standoff back along -out from its grasp point
        assert any(abs(c.standoff - s) < 1e-9 for s in SearchConfig().standoffs(arm7.hand_front_extent()))
        assert np.linalg.norm(T[:3, 3] + c.standoff * T[:3, 2] - p) <= 1e-3
        assert np.degrees(off_grid(T[:3, 2], p, p_base)) <= 1.0  # one of the commanded directions
        assert arm7.within_limits(q)
        assert not arm7.in_collision(q, lone_box, standoff=result.contact_margin)
        np.testing.assert_allclose(c.q_hand, hand.joint_values(c.spread, c.opening))
    per_point = np.bincount([c.point_index for c in result.candidates], minlength=3)
    assert per_point.max() <= 7 * 4 * 3 * 12 * 2


def test_funnel_accounts_for_every_combination(full_on_lone_box) -> None:
    f = full_on_lone_box.funnel
    assert f.targets == 3 and f.directions == 3 * (7 * 3 + 1)  # straight down (pitch 90) is one direction
    n_gaps = len(SearchConfig().standoff_gaps)
    assert f.standoffs == n_gaps * (f.directions - f.outside_approach_cone)  # the standoff grid is searched
    assert f.arm_configs == 12 * (f.standoffs - f.ik_failed)
    assert f.kept + f.no_free_opening + f.too_wide + f.palm_side_collision == 2 * (f.arm_configs - f.out_of_limits
                                                                                     - f.arm_in_collision)
    assert f.kept == len(full_on_lone_box.candidates)
    assert f.no_free_opening > 0  # the box does block openings
    assert f.ms_total >= f.ms_ik + f.ms_hand_collision


def test_boxed_in_object_yields_fewer_candidates(arm7, full_on_lone_box) -> None:
    rng = np.random.default_rng(10)
    cloud = [table(rng), box_surface(rng, BOX_CENTRE, BOX_SIZE)]
    for dx, dy in ((-0.06, 0.0), (0.06, 0.0), (0.0, -0.085), (0.0, 0.085)):
        cloud.append(box_surface(rng, BOX_CENTRE + [dx, dy, 0.02], (0.04, 0.06, 0.16)))
    boxed = expand(top_points(3), obstacle_from_points(np.vstack(cloud), 0.01), arm7, config=SearchConfig())
    assert len(boxed.candidates) < len(full_on_lone_box.candidates)


def test_out_of_reach_point_yields_nothing_and_counts_ik_failures(arm7, lone_box) -> None:
    far = np.array([[1.8, 0.0, TABLE_Z + 0.1]])
    for mode in ("naive", "full"):
        r = expand(far, lone_box, arm7, config=SearchConfig(mode=mode))
        assert len(r.candidates) == 0
        n_gaps = len(SearchConfig().standoff_gaps)
        assert r.funnel.ik_failed == r.funnel.standoffs == n_gaps * r.funnel.directions > 0


def test_naive_roll_full_counts_grow(arm7) -> None:
    rng = np.random.default_rng(12)
    points = np.c_[rng.uniform(0.45, 0.7, 4), rng.uniform(-0.2, 0.2, 4), np.full(4, TABLE_Z + 0.2)]
    obstacle = obstacle_from_points(table(rng), 0.01)
    counts = {m: len(expand(points, obstacle, arm7, config=SearchConfig(mode=m)).candidates)
              for m in ("naive", "roll", "full")}
    n_spreads = len(arm7.hand.spread_names)
    n_standoffs = len(SearchConfig().standoff_gaps)
    assert 1 <= counts["naive"] <= 4 * n_standoffs * n_spreads  # one arm configuration per point and standoff
    assert counts["naive"] <= counts["roll"] <= 12 * 4 * n_standoffs * n_spreads
    assert counts["roll"] <= counts["full"]


def test_constraints_filter_and_are_counted(arm7, lone_box) -> None:
    points = top_points(2, seed=3)
    down = SearchConstraints(approach_axis=(0.0, 0.0, -1.0), approach_half_angle=np.radians(20))
    r = expand(points, lone_box, arm7, config=SearchConfig(), constraints=down)
    assert r.funnel.outside_approach_cone == 2 * 21  # only pitch 90 is within 20 deg of straight down
    for c in r.candidates:
        assert c.T_world_palm[2, 2] <= -np.cos(np.radians(20))
    box = SearchConstraints(workspace_min=(0.0, -1.0, 0.0), workspace_max=(points[0, 0] + 1e-6, 1.0, 2.0))
    r = expand(points[[0, 0]] + [[0, 0, 0], [0.01, 0, 0]], lone_box, arm7, config=SearchConfig(mode="naive"),
               constraints=box)
    assert r.funnel.outside_workspace == 1 and r.funnel.targets == 2
    seg = SearchConstraints(target_segment=7)
    r = expand(points, lone_box, arm7, config=SearchConfig(mode="naive"), constraints=seg,
               segment_ids=np.array([7, 2]))
    assert r.funnel.other_segment == 1 and all(c.point_index == 0 for c in r.candidates)
    with pytest.raises(SearchError, match="segment_ids"):
        expand(points, lone_box, arm7, constraints=seg)


@pytest.mark.parametrize("closed_form", [True, False])
def test_five_joint_arm_search_works(lone_box, closed_form: bool) -> None:
    """A Katana-shaped 5-joint arm, with its closed-form IK (``planar_ik``: the out directions off the arm's
    plane counted as ``unreachable_direction``) and with damped least squares (they fail IK)."""
    arm5 = toy_arm(5)
    r = expand(top_points(2, seed=4), lone_box, arm5, config=SearchConfig(closed_form_ik=closed_form))
    assert r.candidates, r.funnel
    assert (r.funnel.unreachable_direction > 0) == closed_form
    for c in r.candidates:
        q = arm5.q_full(c.q_arm, c.q_hand)
        T = arm5.fk(q, "palm")
        assert np.linalg.norm(T[:3, 3] + c.standoff * T[:3, 2] - top_points(2, seed=4)[c.point_index]) <= 1e-3
        assert arm5.within_limits(q) and not arm5.in_collision(q, lone_box, standoff=r.contact_margin)


def test_bad_requests_are_refused(arm7, lone_box) -> None:
    with pytest.raises(SearchError, match="grasp_points"):
        expand(np.zeros((3, 2)), lone_box, arm7)
    with pytest.raises(SearchError, match="step_deg"):
        SearchConfig(step_deg=float("inf"))
    with pytest.raises(SearchError, match="contact_margin"):
        SearchConfig(contact_margin=-0.01)
    with pytest.raises(SearchError, match="standoff_gaps"):
        SearchConfig(standoff_gaps=())


@pytest.fixture(scope="module")
def wam() -> RobotModel:
    from stairgrasp.adapters.stair2.robot import STAIR2

    return RobotModel.from_mjcf(STAIR2.mjcf_path, STAIR2.hand, STAIR2.arm_joints, STAIR2.ready_q)


def _wam_scene_cloud() -> tuple[np.ndarray, np.ndarray]:
    """``wam_scene``'s cloud (N, 3) [m] and labels (N,) (-1: the table at z = 0.75 m, 0: the box)."""
    rng = np.random.default_rng(13)
    table_z, centre, size = 0.75, np.array([0.55, 0.0, 0.81]), (0.06, 0.08, 0.12)
    cloud = np.c_[rng.uniform(0.3, 1.0, 6000), rng.uniform(-0.5, 0.5, 6000), np.full(6000, table_z)]
    cloud = cloud[~np.all(np.abs(cloud[:, :2] - centre[:2]) < 0.05, axis=1)]
    box = box_surface(rng, centre, size)
    return np.vstack((cloud, box)), np.r_[np.full(len(cloud), -1), np.zeros(len(box), np.int64)]


@pytest.fixture(scope="module")
def wam_scene():
    """A 6 x 8 x 12 cm box on a table in front of the WAM, and two grasp points on its top face."""
    cloud, _ = _wam_scene_cloud()
    obstacle = obstacle_from_points(cloud, 0.01)
    return obstacle, np.array([[0.55, 0.01, 0.87], [0.53, -0.02, 0.87]])


@pytest.mark.parametrize("closed_form", [True, False])
def test_stair2_full_search_keeps_feasible_candidates(wam, wam_scene, closed_form: bool) -> None:
    obstacle, points = wam_scene
    cfg = SearchConfig(closed_form_ik=closed_form, grid_min_configs=0)
    r = expand(points, obstacle, wam, config=cfg)
    without_grid = expand(points, obstacle, wam, config=SearchConfig(closed_form_ik=closed_form,
                                                                     grid_min_configs=10**9))
    assert candidate_keys(r.candidates) == candidate_keys(without_grid.candidates)
    assert route_counts(r.funnel) == route_counts(without_grid.funnel)
    assert r.funnel.arm_in_collision <= without_grid.funnel.arm_in_collision
    assert r.candidates, r.funnel
    assert r.contact_margin == pytest.approx(SearchConfig().contact_margin)
    p_base = wam.T_world_base[:3, 3]
    tol_p = 1e-6 if closed_form else 1e-3
    for c in r.candidates:
        q = wam.q_full(c.q_arm, c.q_hand)
        T = wam.fk(q, "palm")
        np.testing.assert_allclose(T, c.T_world_palm, atol=1e-9)
        assert np.linalg.norm(T[:3, 3] + c.standoff * T[:3, 2] - points[c.point_index]) <= tol_p
        assert off_grid(T[:3, 2], points[c.point_index], p_base) <= (1e-6 if closed_form else np.radians(1.0))
        assert wam.within_limits(q) and not wam.in_collision(q, obstacle, standoff=r.contact_margin)
    f = r.funnel
    assert f.arm_configs == 12 * (f.standoffs - f.ik_failed)
    assert f.kept + f.no_free_opening + f.palm_side_collision == 2 * (f.arm_configs - f.out_of_limits
                                                                    - f.arm_in_collision)


@pytest.mark.parametrize("closed_form", [True, False])
def test_each_direction_is_searched_once_and_only_repeats_are_dropped(wam, wam_scene, closed_form: bool) -> None:
    """Straight down, every yaw of the grid is the same direction: with ``distinct_directions`` its first yaw
    alone is searched. The other yaws only repeated its candidates (the same palm pose, arm configuration,
    spread, opening and standoff, to rounding), so the candidates are the whole grid's with the repeats taken
    out, in the same order (closed-form IK: the first of each, bit for bit), or the same set (DLS)."""
    obstacle, points = wam_scene
    once = expand(points, obstacle, wam, config=SearchConfig(closed_form_ik=closed_form))
    grid = expand(points, obstacle, wam, config=SearchConfig(closed_form_ik=closed_form, distinct_directions=False))
    assert once.funnel.directions == len(points) * (7 * 3 + 1)
    assert grid.funnel.directions == len(points) * 7 * 4

    def key(c) -> tuple:  # the candidate to 1e-6 (m, rad)
        return (c.point_index, c.spread, c.opening, round(c.standoff, 9), np.round(c.T_world_palm, 6).tobytes(),
                np.round(c.q_arm, 6).tobytes())

    first: dict[tuple, object] = {}
    for c in grid.candidates:
        first.setdefault(key(c), c)
    assert len(first) < 0.8 * len(grid.candidates)  # the grid does repeat itself (straight down is common)
    assert len({key(c) for c in once.candidates}) == len(once.candidates)  # nothing twice
    if closed_form:
        assert candidate_keys(once.candidates) == candidate_keys(list(first.values()))
    else:
        assert sorted(map(key, once.candidates)) == sorted(first)


@pytest.mark.parametrize("field", [False, True])
@pytest.mark.parametrize("on_support", [False, True])
def test_batched_openings_equal_the_one_at_a_time_search(wam, wam_scene, field: bool, on_support: bool) -> None:
    """The batched hand stage (voxel pre-classification, with or without the distance field, coal for the rest,
    batched self-collision) finds, for every arm configuration and spread, the same smallest free opening as
    ``smallest_opening``; so it does with the fingertips on the support plane (``FingertipSupport``: the distal
    links against the scene without the table's points, on its own grid, and against the plane)."""
    from stairgrasp.services.robot_model.voxels import ShapeTable, VoxelGrid
    from stairgrasp.services.search.openings import HandTable, free_openings, smallest_opening

    obstacle, points = wam_scene
    support = support_grid = None
    if on_support:
        cloud, labels = _wam_scene_cloud()
        support = fingertip_support(cloud, labels, np.array([0.0, 0.0, 1.0]), 0.75, 0.015, 0.002)
        support_grid = VoxelGrid.from_obstacle(support.obstacle)
        support_grid = support_grid.with_distance() if field else support_grid
    rng = np.random.default_rng(14)
    hand = wam.hand
    q_arms = []
    for p in np.vstack((points, points + [0.0, 0.03, -0.05])):  # the top face and beside the box
        outs = np.array([approach_direction(y, pt, azimuth(p, wam.T_world_base[:3, 3]))
                         for y in np.radians([-60, 0, 30, 90]) for pt in np.radians([0, 45, 90])])
        q, ok = wam.closed_form_ik.solve(np.tile(p, (len(outs), 1)), outs, np.tile(wam.home_q_arm, (len(outs), 1)))
        for x in q[ok]:
            for roll in rng.uniform(-2.8, 2.8, 4):
                x = x.copy()
                x[wam.roll_joint_index] = roll
                q_arms.append(x)
    q_arms = np.array(q_arms)
    T = np.array([wam.fk_arm(x) for x in q_arms])
    table = HandTable(wam, hand.spread_names, hand.opening_steps)
    standoff = 0.04  # palms on the surface backed off 4 cm: a mix of free and blocked openings
    grid = VoxelGrid.from_obstacle(obstacle)
    grid = grid.with_distance() if field else grid
    shapes = ShapeTable(wam.hand_geometries(), 0.01)
    found, _ = free_openings(wam, obstacle, grid, shapes, q_arms, T, hand.spread_names, hand.opening_steps, table,
                             standoff, support=support, support_voxels=support_grid)
    # starts asked for lazily (the aperture rule, only where the palm side is free) give the same openings as
    # the same starts given up front
    S0 = rng.integers(-1, 6, found.shape)
    asked = []

    def starts_of(rows: np.ndarray) -> np.ndarray:
        asked.append(rows)
        return S0[rows]

    up_front, s_up = free_openings(wam, obstacle, grid, shapes, q_arms, T, hand.spread_names, hand.opening_steps,
                                   table, standoff, S0, 2, support, support_grid)
    lazy, s_lazy = free_openings(wam, obstacle, grid, shapes, q_arms, T, hand.spread_names, hand.opening_steps,
                                 table, standoff, starts_of, 2, support, support_grid)
    np.testing.assert_array_equal(lazy, up_front)
    np.testing.assert_array_equal(s_up, S0)
    palm_hit = s_lazy == -2
    assert palm_hit.any() and len(asked) == 1 and len(asked[0]) < len(q_arms)
    np.testing.assert_array_equal(s_lazy[~palm_hit], S0[~palm_hit])
    assert np.all(lazy[palm_hit] == -1) and np.all((lazy >= S0) | (lazy == -1))
    assert np.all(lazy[lazy >= 0] <= S0[lazy >= 0] + 2)
    for n, (x, T_palm) in enumerate(zip(q_arms, T)):
        for s, spread in enumerate(hand.spread_names):
            one = smallest_opening(wam, obstacle, x, T_palm, spread, hand.opening_steps, table, {}, standoff,
                                   support=support)
            assert (found[n, s] < 0) == (one is None)
            if one is not None:
                assert hand.opening_steps[found[n, s]] == one[0]
    assert (found < 0).sum() > 50 and (found >= 0).sum() > 50 and len(np.unique(found[found >= 0])) >= 4
    if on_support:  # the plane decides some of these hands differently from the table's cells
        today, _ = free_openings(wam, obstacle, grid, shapes, q_arms, T, hand.spread_names, hand.opening_steps,
                                 table, standoff)
        assert np.count_nonzero(found != today) >= 1


def test_roll_that_moves_the_palm_is_re_solved_with_the_roll_locked() -> None:
    """An arm whose palm sits off the wrist roll axis: each roll is re-solved with the roll held."""
    from test_robot_model import DATA, HOME7

    text = (DATA / "toy_arm.xml").read_text().replace('<body name="palm_body" pos="0 0 0.06">',
                                                       '<body name="palm_body" pos="0.03 0 0.06">')
    offset = RobotModel.from_mjcf(text, toy_hand(), [f"j{i}" for i in range(1, 8)], HOME7)
    point = np.array([[0.55, 0.1, TABLE_Z + 0.2]])
    cfg = SearchConfig(pitch_deg=(90.0, 90.0), yaw_deg=(0.0, 0.0))
    r = expand(point, None, offset, config=cfg)
    assert r.funnel.directions == 1
    assert len(r.candidates) >= 6, r.funnel
    rolls = {round(float(c.q_arm[offset.roll_joint_index]), 6) for c in r.candidates}
    assert rolls <= {round(float(x), 6) for x in cfg.rolls} and len(rolls) >= 3
    for c in r.candidates:
        T = offset.fk(offset.q_full(c.q_arm, c.q_hand), "palm")
        assert np.linalg.norm(T[:3, 3] + c.standoff * T[:3, 2] - point[0]) <= 1e-3
        assert T[2, 2] <= -np.cos(np.radians(1.0))


def test_scene_too_large_for_a_dense_grid_gives_the_same_candidates(wam, wam_scene) -> None:
    """A cloud spanning a room (a sparse 4 x 4 m floor 0.3 m below the pedestal) does not fit a dense grid:
    the hand's grid then covers its reach around the grasp points only (with a distance field; the faces the
    region did not cut are known to hide nothing), the arm's adds a coarsened grid of the whole room, with the
    same answers."""
    from stairgrasp.services.robot_model.voxels import VoxelGrid
    from stairgrasp.services.search.expand import _voxel_grids
    from stairgrasp.services.search.openings import HandTable

    obstacle, points = wam_scene
    rng = np.random.default_rng(15)
    floor = np.c_[rng.uniform(-2.0, 2.0, 3000), rng.uniform(-2.0, 2.0, 3000), np.full(3000, -0.3)]
    box = np.asarray(obstacle.collisionGeometry().toBoxes().tolist())[:, :3]
    room = obstacle_from_points(np.vstack((box, floor)), 0.01)
    assert VoxelGrid.from_obstacle(room) is None
    table = HandTable(wam, wam.hand.spread_names, wam.hand.opening_steps)
    grid, arm_grids = _voxel_grids(room, points, wam, table, 0.04)
    assert grid is not None and not grid.complete and grid.distance is not None
    assert grid.unknown[0, 2] and not grid.unknown[1, 2]  # the floor is cut away below; nothing lies above
    assert arm_grids[0] is grid and arm_grids[1].complete and not arm_grids[1].exact
    keys, funnels = [], []
    for limit in (0, 10**9):
        r = expand(points, room, wam, config=SearchConfig(grid_min_configs=limit))
        keys.append(candidate_keys(r.candidates))
        funnels.append(route_counts(r.funnel))
        for c in r.candidates[::7]:
            assert not wam.in_collision(wam.q_full(c.q_arm, c.q_hand), room, standoff=r.contact_margin)
    assert keys[0] == keys[1] and keys[0] and funnels[0] == funnels[1]


# ---------------------------------------------------------------------------- seed 002's proposal planners
GEOM = HandGeometry(grasp_sphere=Sphere(0.05, 0.05), region_sphere=Sphere(0.10, 0.10),
                    fingertip_extension_open=0.10, fingertip_extension_closed=0.06, hand_half_height=0.05)


def _box(rng, centre, R, size, n=3000) -> np.ndarray:
    """Points filling a box of edge lengths ``size`` (3,) [m] with axes the columns of R."""
    return centre + rng.uniform(-0.5, 0.5, (n, 3)) * size @ R.T


def _bar(rng, a, b, width, n) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + (b - a) * rng.uniform(0, 1, (n, 1)) + rng.uniform(-width / 2, width / 2, (n, 3))


def test_box_is_approached_along_its_second_axis_closing_across_its_thinnest() -> None:
    rng = np.random.default_rng(0)
    yaw = 0.4
    R = Rotation.from_euler("z", yaw).as_matrix()
    # Columns of R: the box's x (middle, 10 cm), y (thin, 5 cm) axes; world z is the long, 20 cm axis.
    centre = np.array([0.6, 0.1, 0.85])
    pts = _box(rng, centre, R, np.array([0.10, 0.05, 0.20]))
    targets = orthogonal_grasps(pts, GEOM)
    first = targets[0].T_world_palm
    x, y, out = first[:3, 0], first[:3, 1], first[:3, 2]
    middle, thin, long = R[:, 0], R[:, 1], np.array([0.0, 0.0, 1.0])
    assert targets[0].axis_order == (0, 1, 2)
    assert abs(out @ middle) > 0.99                        # approach along the second axis
    assert abs(x @ thin) > 0.99                            # fingers close across the thinnest dimension
    assert y @ long > 0.99                                 # hand Y on the first axis, vertical up
    away = np.r_[centre[:2] / np.linalg.norm(centre[:2]), 0.0]  # horizontal, from the base at the origin
    assert out @ away > 0                                   # from the robot's side
    # Palmar distance (seed 002 Algorithm 1): the palm sits at the box's extent, 5 cm from its middle.
    assert targets[0].palmar_distance == pytest.approx(0.05, abs=0.003)
    np.testing.assert_allclose(first[:3, 3], centre - 0.05 * out, atol=0.005)
    np.testing.assert_allclose(first[:3, :3].T @ first[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(first[:3, :3]) == pytest.approx(1.0)


def test_alternatives_switch_the_approach_axis_and_never_come_from_below() -> None:
    rng = np.random.default_rng(1)
    pts = _box(rng, np.array([0.6, 0.0, 0.85]), np.eye(3), np.array([0.10, 0.05, 0.20]))
    targets = orthogonal_grasps(pts, GEOM)
    poses = stack_poses(targets)
    assert poses.shape == (len(targets), 4, 4)
    assert np.all(poses[:, 2, 2] <= OrthogonalConfig().max_out_up)
    approach_axes = [t.axis_order[1] for t in targets]
    assert approach_axes[0] == 1 and approach_axes[1] != 1     # the first fallback approaches along another axis
    pa = principal_axes(pts)
    # Approaching along the vertical long axis: only from above survives.
    from_long = [t for t in targets if t.axis_order[1] == 0]
    assert from_long and all(t.T_world_palm[:3, 2] @ pa.axes[0] * np.sign(pa.axes[0][2]) < -0.99 for t in from_long)
    # Approaching back towards the robot (from the far side) is discarded.
    assert all(t.T_world_palm[0, 2] > -0.5 for t in targets)
    with pytest.raises(SearchError, match="points"):
        orthogonal_grasps(pts[:2], GEOM)


def _purity(labels_true: np.ndarray, chosen: np.ndarray) -> tuple[float, int]:
    counts = np.bincount(labels_true[chosen])
    return counts.max() / counts.sum(), int(np.argmax(counts))


def _shapes():
    rng = np.random.default_rng(5)
    L = [_bar(rng, [0.50, 0.0, 0.8], [0.75, 0.0, 0.8], 0.03, 600),
         _bar(rng, [0.50, 0.015, 0.8], [0.50, 0.2, 0.8], 0.03, 480)]
    U = [_bar(rng, [0.50, 0.0, 0.8], [0.74, 0.0, 0.8], 0.03, 500),
         _bar(rng, [0.50, 0.02, 0.8], [0.50, 0.2, 0.8], 0.03, 400),
         _bar(rng, [0.74, 0.02, 0.8], [0.74, 0.2, 0.8], 0.03, 400)]
    dirs = {"L": [np.array([1.0, 0, 0]), np.array([0, 1.0, 0])],
            "U": [np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 1.0, 0])]}
    return {"L": L, "U": U}, dirs


@pytest.mark.parametrize("shape", ["L", "U"])
def test_componentwise_splits_bent_shapes_into_their_bars(shape: str) -> None:
    bars, dirs = _shapes()
    pts = np.concatenate(bars[shape])
    truth = np.concatenate([np.full(len(b), i) for i, b in enumerate(bars[shape])])
    for seed in (0, 1):
        models, labels = line_models(pts, seed=seed)
        # Every bar is explained by a line model along it.
        for i, bar in enumerate(bars[shape]):
            on_bar = [m for m in models if abs(m.direction @ dirs[shape][i]) > np.cos(np.deg2rad(15))
                      and np.linalg.norm(m.centroid - bar.mean(axis=0)) < 0.1]
            assert on_bar, f"{shape} bar {i} has no line model along it (seed {seed})"
        comp = best_component(pts, seed=seed)
        purity, bar = _purity(truth, comp.indices)
        assert purity >= 0.85
        axis = principal_axes(comp.points).axes[0]
        assert abs(axis @ dirs[shape][bar]) > np.cos(np.deg2rad(15))
        # The grasp is planned on that bar: the palm closes across it, not across the whole shape.
        _, targets = componentwise_grasps(pts, GEOM, seed=seed)
        mid = targets[0].midpoint_world
        assert np.linalg.norm(mid - bars[shape][bar].mean(axis=0)) < 0.06


def test_componentwise_is_deterministic_for_a_seed() -> None:
    bars, _ = _shapes()
    pts = np.concatenate(bars["U"])
    a, b = best_component(pts, seed=4), best_component(pts, seed=4)
    np.testing.assert_array_equal(a.indices, b.indices)
    with pytest.raises(SearchError, match="prune_ratio"):
        ComponentwiseConfig(prune_ratio=1.5)


def test_orthogonal_on_the_whole_U_misses_while_componentwise_hits_material() -> None:
    bars, _ = _shapes()
    pts = np.concatenate(bars["U"])
    whole = orthogonal_grasps(pts, GEOM)[0]
    _, parts = componentwise_grasps(pts, GEOM, seed=0)
    def material_near(p: np.ndarray) -> int:
        return int(np.sum(np.linalg.norm(pts - p, axis=1) < 0.03))
    # The U's centroid is empty space (seed 002 section III.A); the component's midpoint is on a bar.
    assert material_near(whole.midpoint_world) == 0
    assert material_near(parts[0].midpoint_world) > 20


@pytest.fixture(scope="module")
def wam_box():
    """The WAM's scene with the box's own points: a 6 x 8 x 12 cm box on a table in front of the arm."""
    rng = np.random.default_rng(13)
    table_z, centre, size = 0.75, np.array([0.55, 0.0, 0.81]), (0.06, 0.08, 0.12)
    cloud = np.c_[rng.uniform(0.3, 1.0, 6000), rng.uniform(-0.5, 0.5, 6000), np.full(6000, table_z)]
    cloud = cloud[~np.all(np.abs(cloud[:, :2] - centre[:2]) < 0.05, axis=1)]
    box = box_surface(rng, centre, size)
    return obstacle_from_points(np.vstack((cloud, box)), 0.01), box


@pytest.mark.parametrize("strategy", ["orthogonal", "componentwise"])
def test_proposals_go_through_the_search_funnel(wam, wam_box, strategy: str) -> None:
    """Seed 002's palm poses become candidates by search's rules: at the pose, feasible, smallest opening,
    in the strategy's order of preference; seeded."""
    obstacle, box = wam_box
    proposal = propose(box, obstacle, wam, strategy, seed=2)
    r = proposal.result
    assert r.candidates, r.funnel
    assert (proposal.component is None) == (strategy == "orthogonal")
    assert proposal.poses.shape == (len(proposal.targets), 4, 4) and r.funnel.targets == len(proposal.targets)
    assert r.funnel.kept == len(r.candidates)
    index = [c.point_index for c in r.candidates]
    # at most one candidate per pose, standoff and spread
    keys = set(zip(index, (round(c.standoff, 9) for c in r.candidates), (c.spread for c in r.candidates)))
    assert index == sorted(index) and len(keys) == len(index)
    hand = wam.hand
    for c in r.candidates:
        q = wam.q_full(c.q_arm, c.q_hand)
        T = wam.fk(q, "palm")
        np.testing.assert_allclose(T, c.T_world_palm, atol=1e-9)
        target = proposal.targets[c.point_index].T_world_palm
        assert np.linalg.norm(T[:3, 3] + c.standoff * T[:3, 2] - target[:3, 3]) <= 1e-3
        assert T[:3, 2] @ target[:3, 2] >= np.cos(np.radians(1.0))
        assert abs(T[:3, 0] @ target[:3, 0]) >= np.cos(np.radians(2.0))  # closing axis either way round
        assert wam.within_limits(q) and not wam.in_collision(q, obstacle, standoff=r.contact_margin)
        np.testing.assert_allclose(c.q_hand, hand.joint_values(c.spread, c.opening))
    again = propose(box, obstacle, wam, strategy, seed=2)
    assert candidate_keys(again.result.candidates) == candidate_keys(r.candidates)


def test_a_target_slides_along_its_hand_y_within_the_object() -> None:
    """``slide_targets``: the same palm orientation, the midpoint moved along the palm's y by 1, -1, 2, -2, ...
    steps while it stays inside the object's extent along y; the palm at Algorithm 1's distance over the points
    near it; none with ``slide_steps`` 0."""
    rng = np.random.default_rng(5)
    support = (np.array([0.0, 0.0, 1.0]), 0.75)
    config = OrthogonalConfig(axis_orders=((0, 2, 1),))  # top-down, hand Y along the bar
    for length, offsets in ((0.30, [0.025, -0.025, 0.05, -0.05, 0.075, -0.075]), (0.10, [0.025, -0.025])):
        bar = box_surface(rng, (0.55, 0.0, 0.77), (length, 0.07, 0.04))
        target = orthogonal_grasps(bar, GEOM, config, support)[0]
        T0 = target.T_world_palm
        assert T0[2, 2] < -0.99 and abs(T0[0, 1]) > 0.99  # out down, hand Y along the bar (x)
        slid = slide_targets(bar, target, config, support)
        assert [round(t.slide, 6) for t in slid] == offsets
        for t in slid:
            np.testing.assert_allclose(t.T_world_palm[:3, :3], T0[:3, :3])
            np.testing.assert_allclose(t.midpoint_world, target.midpoint_world + t.slide * T0[:3, 1], atol=1e-12)
            np.testing.assert_allclose(t.T_world_palm[:3, 3], t.midpoint_world - t.palmar_distance * T0[:3, 2])
            assert t.palmar_distance == pytest.approx(target.palmar_distance, abs=1e-3)  # a bar of one height
            assert (t.axis_order, t.approach_sign) == (target.axis_order, target.approach_sign)
    assert slide_targets(bar, target, OrthogonalConfig(axis_orders=((0, 2, 1),), slide_steps=0), support) == []
    with pytest.raises(SearchError, match="slide"):
        OrthogonalConfig(slide_step=0.0)


def test_a_proposal_slides_a_blocked_target_along_the_object(wam) -> None:
    """Something above a bar's middle blocks the arm at the seed's midpoint: the target slid along the bar gets
    candidates (listed after it, each candidate at its own slid pose), where the seed's rule alone gets none;
    every slid target tried is listed, as the funnel counts it."""
    rng = np.random.default_rng(13)
    table_z = 0.75
    cloud = np.c_[rng.uniform(0.3, 1.0, 6000), rng.uniform(-0.5, 0.5, 6000), np.full(6000, table_z)]
    cloud = cloud[~np.all(np.abs(cloud[:, :2] - [0.55, 0.0]) < [0.15, 0.035], axis=1)]
    bar = box_surface(rng, (0.55, 0.0, 0.77), (0.30, 0.07, 0.04))
    lamp = box_surface(rng, (0.55, 0.0, 0.90), (0.04, 0.04, 0.04))  # hanging over the bar's middle
    obstacle = obstacle_from_points(np.vstack((cloud, bar, lamp)), 0.01)
    support = (np.array([0.0, 0.0, 1.0]), table_z)
    top_down = ((0, 2, 1),)
    seed_rule = propose(bar, obstacle, wam, "orthogonal", orthogonal=OrthogonalConfig(axis_orders=top_down,
                                                                                     slide_steps=0), support=support)
    assert len(seed_rule.targets) == 1 and not seed_rule.result.candidates
    assert seed_rule.result.funnel.arm_in_collision > 0
    slid = propose(bar, obstacle, wam, "orthogonal", orthogonal=OrthogonalConfig(axis_orders=top_down),
                   support=support)
    r = slid.result
    assert r.candidates and r.funnel.targets == len(slid.targets) > 1
    assert slid.targets[0].slide == 0.0 and all(t.slide != 0.0 for t in slid.targets[1:])
    for c in r.candidates:
        t = slid.targets[c.point_index]
        assert t.slide != 0.0
        assert np.linalg.norm(c.T_world_palm[:3, 3] + c.standoff * c.T_world_palm[:3, 2] - t.T_world_palm[:3, 3]) <= 1e-3
        assert abs(c.T_world_palm[0, 3] - 0.55) >= 0.04  # clear of what hangs over the middle
    assert [c.point_index for c in r.candidates] == sorted(c.point_index for c in r.candidates)


def test_a_proposal_plans_on_the_largest_segment_that_holds_a_grasp_point() -> None:
    """``targets.proposal_segment``: the named segment, else the largest with a grasp point (not the segment of
    the best one: the split stage cuts limbs off as small segments of their own), else the largest."""
    from stairgrasp import protocol as p
    from stairgrasp.services.targets import proposal_segment

    sizes = {0: 40, 1: 500, 2: 200, 3: 900}  # 3: the largest, without a grasp point
    labels = np.concatenate([np.full(n, i, np.int32) for i, n in sizes.items()])
    pts = np.random.default_rng(0).uniform(0.4, 0.6, (len(labels), 3)).astype(np.float32)

    def scene(grasp_segments: list[int]) -> p.Scene:
        k = len(grasp_segments)
        return p.Scene(cloud=p.PointCloud(points=pts), labels=labels, plane=None,
                       segments=[p.Segment(id=i, n_points=n, centroid=(0.5, 0.0, 0.8), extent=(0.1, 0.05, 0.02),
                                           axes=((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))) for i, n in sizes.items()],
                       grasp_points=np.zeros((k, 3), np.float32), grasp_scores=np.linspace(1, 0, k, dtype=np.float32),
                       grasp_segments=np.asarray(grasp_segments, np.int32))

    anything = p.Target()
    assert proposal_segment(scene([0, 2, 1, 0]), anything) == 1  # the best point lies on the 40-point piece
    assert proposal_segment(scene([0, 2]), anything) == 2
    assert proposal_segment(scene([]), anything) == 3
    assert proposal_segment(scene([0, 2, 1]), p.Target(kind="object", segment_id=0)) == 0


def test_proposals_refuse_what_they_cannot_plan_on(wam, wam_box) -> None:
    obstacle, box = wam_box
    with pytest.raises(SearchError, match="points"):
        propose(box[:2], obstacle, wam, "orthogonal")
    with pytest.raises(SearchError, match="strategy"):
        propose(box, obstacle, wam, "teleport")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ the wire form
def test_candidates_wire_round_trip_is_exact(arm7, full_on_lone_box) -> None:
    """wire -> internal -> wire gives the same message bit for bit; internal -> wire keeps every value (the
    opening as float32, the wire's type)."""
    from messages_examples import same

    from stairgrasp import protocol as p

    r = full_on_lone_box
    n_spreads = len(arm7.hand.spread_names)
    wire = candidates_to_wire("toy", arm7, r.candidates, funnel_to_wire(r.funnel, n_spreads))
    assert len(wire) == len(r.candidates) > 0
    assert wire.joint_names == list(arm7.arm_joints) + list(arm7.hand.joint_names)
    received = p.decode(p.encode(wire)).message  # as a service receives it: read-only views of the frame
    back = candidates_from_wire(received, arm7.n_arm)
    assert same(candidates_to_wire("toy", arm7, back, received.funnel), wire)
    for a, b in zip(r.candidates, back):
        np.testing.assert_array_equal(a.q_arm, b.q_arm)
        np.testing.assert_array_equal(a.q_hand, b.q_hand)
        np.testing.assert_array_equal(a.T_world_palm, b.T_world_palm)
        assert (a.spread, a.point_index) == (b.spread, b.point_index)
        assert b.opening == float(np.float32(a.opening))
    picked = candidates_from_wire(received, arm7.n_arm, np.array([2, 0], np.int32))
    assert candidate_keys(picked) == candidate_keys([back[2], back[0]])
    stages = {s.name: s for s in wire.funnel.stages}
    assert stages["kept"].count_out == r.funnel.kept and stages["targets"].count_in == r.funnel.targets
    empty = candidates_to_wire("toy", arm7, (), p.Funnel())
    assert len(empty) == 0 and empty.q.shape == (0, arm7.n_arm + arm7.n_hand)
    assert len(candidates_from_wire(empty, arm7.n_arm)) == 0


def test_the_palms_roll_core_lies_in_the_palm_at_every_roll_and_its_hits_are_coals(wam, wam_scene) -> None:
    """``HandTable``'s roll core: balls on the palm's z axis inside the palm box, at every roll about that axis;
    where ``palm_core_hits`` says a palm pose hits, coal finds the palm geom in the scene at every roll of
    that pose (so ``free_openings`` would find no opening), and it does decide some poses of a real search."""
    import coal

    from stairgrasp.services.robot_model.voxels import VoxelGrid
    from stairgrasp.services.search.openings import HandTable, free_openings, palm_core_hits
    from stairgrasp.services.robot_model.voxels import ShapeTable

    table = HandTable(wam, wam.hand.spread_names, wam.hand.opening_steps)
    centres, radii = table.core_centres, table.core_radii
    assert radii.size >= 1 and np.all(centres[:, :2] == 0.0) and radii.max() >= 0.03
    palm = wam.hand_geom_ids.index(next(i for i in wam.hand_geom_ids
                                        if wam.collision_model.geometryObjects[i].name.startswith("palm_geom")))
    T_palm_geom = next(iter(table.entries.values()))[1][palm]
    half = np.asarray(wam.collision_model.geometryObjects[wam.hand_geom_ids[palm]].geometry.halfSide)
    rng = np.random.default_rng(21)
    for c, r in zip(centres, radii):  # points of each ball, turned about z, in the palm box's frame
        d = rng.normal(size=(500, 3))
        p = c + d / np.linalg.norm(d, axis=1, keepdims=True) * r * rng.uniform(0, 1, (500, 1)) ** (1 / 3)
        for roll in rng.uniform(-np.pi, np.pi, 8):
            Rz = Rotation.from_euler("z", roll).as_matrix()
            local = (p @ Rz.T - T_palm_geom[:3, 3]) @ T_palm_geom[:3, :3]
            assert np.all(np.abs(local) <= half + 1e-12)

    obstacle, points = wam_scene
    grid = VoxelGrid.from_obstacle(obstacle).with_distance()
    poses = []
    for p in np.vstack((points, points + [0.0, 0.0, -0.05], points + [0.04, 0.0, -0.08])):  # on, in, beside
        outs = np.array([approach_direction(y, pt, azimuth(p, wam.T_world_base[:3, 3]))
                         for y in np.radians([-60, 0, 60]) for pt in np.radians([0, 45, 90])])
        q, ok = wam.closed_form_ik.solve(p - 0.03 * outs, outs, np.tile(wam.home_q_arm, (len(outs), 1)))
        poses += [wam.fk_arm(x) for x in q[ok]]
    T = np.array(poses)
    standoff = SearchConfig().contact_margin
    hit = palm_core_hits(grid, table, T, standoff)
    assert 3 <= hit.sum() < len(T)
    box = wam.collision_model.geometryObjects[wam.hand_geom_ids[palm]].geometry
    octree = obstacle.collisionGeometry()
    shapes = ShapeTable(wam.hand_geometries(), 0.01)
    for n in np.flatnonzero(hit):
        for roll in np.radians(np.arange(-165, 166, 30)):
            Tr = T[n].copy()
            Tr[:3, :3] = T[n][:3, :3] @ Rotation.from_euler("z", roll).as_matrix()
            G = Tr @ T_palm_geom
            t = G[:3, 3] - standoff * Tr[:3, 2]
            assert coal.collide(box, coal.Transform3s(G[:3, :3], t), octree, coal.Transform3s(),
                                coal.CollisionRequest(), coal.CollisionResult())
        q_arm = np.tile(wam.home_q_arm, (1, 1))
        found, start = free_openings(wam, obstacle, grid, shapes, q_arm, T[n][None], wam.hand.spread_names,
                                     wam.hand.opening_steps, table, standoff, lambda rows: np.zeros((rows.size, 2),
                                                                                                   np.int64))
        assert np.all(start == -2) and np.all(found == -1)


def test_standoff_gaps_shrink_for_fingers_shorter_than_the_barretthands() -> None:
    """``candidate.standoff_grid``: the gaps as given for fingers reaching 10 cm or more (the BarrettHand's
    11.5 cm: STAIR 2's search unchanged), in proportion below (STAIR 1's 4 cm plates)."""
    from stairgrasp.adapters.stair1.robot import PARALLEL_GRIPPER
    from stairgrasp.adapters.stair2.robot import BARRETT_HAND
    from stairgrasp.services.robot_model.candidate import STANDOFF_GAPS, standoff_grid

    np.testing.assert_array_equal(SearchConfig().standoffs(0.024, BARRETT_HAND.max_fingertip_extension),
                                  0.024 + np.array(STANDOFF_GAPS))
    np.testing.assert_array_equal(standoff_grid(0.02, STANDOFF_GAPS, None), 0.02 + np.array(STANDOFF_GAPS))
    np.testing.assert_allclose(SearchConfig().standoffs(0.0, PARALLEL_GRIPPER.max_fingertip_extension),
                               [0.0, 0.006, 0.010, 0.014], atol=1e-15)
    np.testing.assert_allclose(standoff_grid(-0.01, (0.0, 0.02), 0.05), [0.0, 0.01], atol=1e-15)


def test_a_box_seen_from_above_and_one_side_is_completed_down_to_the_table() -> None:
    """A single view sees a lying box's top face and its near side: their principal axes tilt towards the
    camera. Completed down to the support plane (``complete_to_support``) the axes are the box's own again, so
    the approach follows the paper's rule on the object, not on the view."""
    from stairgrasp.services.search.orthogonal import complete_to_support

    rng = np.random.default_rng(3)
    table = 0.75
    size = np.array([0.14, 0.07, 0.045])  # long along world x, middle along y, thin (height) along z
    lo = np.array([0.6, 0.0, table]) - [size[0] / 2, size[1] / 2, 0.0]
    top = lo + rng.uniform(0, 1, (500, 3)) * [size[0], size[1], 0.0] + [0, 0, size[2]]
    near = lo + rng.uniform(0, 1, (300, 3)) * [size[0], 0.0, size[2]]  # the -y side, facing the camera
    seen = np.concatenate([top, near])
    tilted = principal_axes(seen)
    assert abs(tilted.axes[2] @ [0, 0, 1.0]) < 0.97  # the view's thinnest axis is not the vertical
    support = (np.array([0.0, 0.0, 1.0]), table)
    done = principal_axes(complete_to_support(seen, support, 0.005, 8))
    np.testing.assert_allclose(np.abs(done.axes), np.eye(3), atol=0.05)  # long x, middle y, thin z
    targets = orthogonal_grasps(seen, GEOM, OrthogonalConfig(), support)
    first = targets[0].T_world_palm
    assert abs(first[:3, 1] @ [1.0, 0, 0]) > 0.99  # hand Y along the long axis
    assert all(abs(t.T_world_palm[:3, 0] @ [0, 0, 1.0]) < 0.99 or t.axis_order[2] == 2 for t in targets)
    # without a plane (or with no levels) the points are the seed's, as seen
    np.testing.assert_array_equal(complete_to_support(seen, None, 0.005, 8), seen)
    np.testing.assert_array_equal(complete_to_support(seen, support, 0.005, 0), seen)
    with pytest.raises(SearchError, match="support plane"):
        complete_to_support(seen, (np.zeros(3), table), 0.005, 8)
    with pytest.raises(SearchError, match="column_layers"):
        OrthogonalConfig(column_layers=-1)


@pytest.fixture(scope="module")
def wam_low_box():
    """A 5.5 x 15 x 4 cm box (seed 002's powerstrip) on a table whose points have the camera's 3 mm of noise, as
    perception labels them (-1: the table and the box's lowest centimetre; 0: the box), with the table's plane
    z = 0.75 m."""
    rng = np.random.default_rng(29)
    table_z, centre, size = 0.75, np.array([0.6, 0.0, 0.77]), np.array([0.055, 0.15, 0.04])
    n = 40000
    top = np.c_[rng.uniform(0.4, 0.8, n), rng.uniform(-0.3, 0.3, n), table_z + rng.normal(0.0, 0.003, n)]
    top = top[~np.all(np.abs(top[:, :2] - centre[:2]) < size[:2] / 2, axis=1)]
    box = box_surface(rng, centre, size)
    cloud = np.vstack((top, box))
    labels = np.r_[np.full(len(top), -1), np.where(box[:, 2] - table_z > 0.01, 0, -1)]
    return cloud, labels, table_z, centre


def _palm_over(wam: RobotModel, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q_arm and palm pose of the WAM's palm at p (3,) looking straight down, closing along world x."""
    q, ok = wam.closed_form_ik.solve(p[None], np.array([[0.0, 0.0, -1.0]]), wam.home_q_arm[None])
    assert ok[0]
    k, q = wam.roll_joint_index, q[0]
    x, out = wam.fk_arm(q)[:3, 0], wam.fk_arm(q)[:3, 2]
    turn = float(np.arctan2(np.cross(x, [1.0, 0.0, 0.0]) @ out, x[0]))
    for roll in (q[k] + turn, q[k] - turn, q[k] + turn - np.pi, q[k] - turn + np.pi, q[k] + turn + np.pi):
        r = q.copy()
        r[k] = roll
        T = wam.fk_arm(r)
        if wam.arm_lower[k] <= roll <= wam.arm_upper[k] and abs(T[0, 0]) > 1 - 1e-9:
            return r, T
    raise AssertionError("no roll closes along world x")


def _lowest_fingertip(wam: RobotModel, table, T_world_palm: np.ndarray, spread: str, opening: float) -> float:
    """The lowest world z [m] of the distal links (capsules: their axis ends less the radius) at this palm pose."""
    placements = table.entries[(spread, opening)][1]
    lows = []
    for j in table.distal:
        g = wam.collision_model.geometryObjects[wam.hand_geom_ids[j]].geometry
        G = T_world_palm @ placements[j]
        ends = G[:3, 3] + np.outer([1.0, -1.0], G[:3, 2] * g.halfLength)
        lows.append(float(ends[:, 2].min()) - g.radius)
    return min(lows)


def test_fingertips_may_rest_on_the_support_plane_but_not_go_through_it(wam, wam_low_box) -> None:
    """A wrap preshape (power, opening 0.3) over a low box with its fingertips 1 mm below the table plane: the
    table's noisy points fill octree cells up to 1 cm above the table, so today's check refuses it; with the
    support (``FingertipSupport``: the distal links against the box's points and the plane, 2 mm tolerance) it
    is accepted. 5 mm lower (the tips through the plane) it is refused, by the plane: the box's points alone
    leave it free. The batched search gives the same answers, with and without the grids; the other geoms
    (palm, knuckles, inner links) still see the whole scene."""
    from stairgrasp.services.robot_model.voxels import ShapeTable, VoxelGrid
    from stairgrasp.services.search.openings import HandTable, free_openings, smallest_opening

    cloud, labels, table_z, centre = wam_low_box
    obstacle = obstacle_from_points(cloud)
    support = fingertip_support(cloud, labels, np.array([0.0, 0.0, 1.0]), table_z, 0.015, 0.002)
    hand = wam.hand
    table = HandTable(wam, hand.spread_names, hand.opening_steps)
    names = [wam.collision_model.geometryObjects[i].name for i in wam.hand_geom_ids]
    assert sorted(names[j] for j in table.distal) == ["f1_outer_geom", "f2_outer_geom", "f3_outer_geom"]
    spread, opening, margin = "power", 0.3, SearchConfig().contact_margin
    o = hand.opening_steps.index(opening)
    _, T0 = _palm_over(wam, centre + [0.0, 0.0, 0.10])
    touch = 0.10 - (_lowest_fingertip(wam, table, T0, spread, opening) - table_z) - 0.001  # tips 1 mm below

    def hand_at(depth: float) -> tuple[np.ndarray, np.ndarray]:
        return _palm_over(wam, centre + [0.0, 0.0, touch - depth])

    (q_on, T_on), (q_in, T_in) = hand_at(0.0), hand_at(0.004)
    assert _lowest_fingertip(wam, table, T_on, spread, opening) - table_z == pytest.approx(-0.001, abs=1e-6)
    assert _lowest_fingertip(wam, table, T_in, spread, opening) - table_z == pytest.approx(-0.005, abs=1e-6)
    placements = table.entries[(spread, opening)][1]
    for T in (T_on, T_in):  # the palm side and the inner links clear the whole scene; the tips only the box
        assert not any(wam.hand_geom_hits(T, placements[j], j, obstacle, margin) for j in range(len(names))
                       if j not in table.distal)
        assert not any(wam.hand_geom_hits(T, placements[j], j, support.obstacle, margin) for j in table.distal)
    assert any(wam.hand_geom_hits(T_on, placements[j], j, obstacle, margin) for j in table.distal)

    def single(q, T, on):
        return smallest_opening(wam, obstacle, q, T, spread, hand.opening_steps, table, {}, margin, o, o,
                                support if on else None)

    assert single(q_on, T_on, False) is None  # today: the table's cells
    assert single(q_on, T_on, True)[0] == opening  # now: resting on the plane
    assert single(q_in, T_in, True) is None and single(q_in, T_in, False) is None  # through it: refused

    # batched = single over palm heights around the touch, every spread and openings 0.6 .. 0.1
    depths = np.arange(-0.010, 0.0101, 0.001)
    rows = [hand_at(d) for d in depths]
    q_arms, T = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    start = np.full((len(rows), len(hand.spread_names)), hand.opening_steps.index(0.6))
    shapes = ShapeTable(wam.hand_geometries(), 0.01)
    grids = [(None, None), (VoxelGrid.from_obstacle(obstacle).with_distance(),
                            VoxelGrid.from_obstacle(support.obstacle).with_distance())]
    for on in (False, True):
        answers = []
        for grid, support_grid in grids:
            found, _ = free_openings(wam, obstacle, grid, shapes, q_arms, T, hand.spread_names, hand.opening_steps,
                                     table, margin, start, 5, support if on else None, support_grid)
            answers.append(found)
        np.testing.assert_array_equal(answers[0], answers[1])
        for n in range(len(rows)):
            for s, sp in enumerate(hand.spread_names):
                one = smallest_opening(wam, obstacle, q_arms[n], T[n], sp, hand.opening_steps, table, {}, margin,
                                       int(start[n, s]), int(start[n, s]) + 5, support if on else None)
                assert (answers[0][n, s] < 0) == (one is None)
                if one is not None:
                    assert hand.opening_steps[answers[0][n, s]] == one[0]
        if on:
            with_support = answers[0]
        else:
            today = answers[0]
    assert np.all((with_support <= today) | (today < 0))  # never more open than today's
    assert np.count_nonzero((with_support >= 0) & ((with_support < today) | (today < 0))) >= 3


def test_a_scene_without_a_plane_is_searched_as_before(wam, wam_low_box) -> None:
    """The service's edge (``search.service._obstacle``) makes a ``FingertipSupport`` only from a Scene with a
    plane (and ``SearchConfig.fingertips_on_support``): without one the search is today's; with one the table's
    points are left out of the distal links' octree and the search keeps more wraps of the low box."""
    from stairgrasp import protocol as p
    from stairgrasp.services.robot_model.voxels import octree_cells
    from stairgrasp.services.search.service import _obstacle

    cloud, labels, table_z, centre = wam_low_box
    grasp = np.array([centre + [0.0, dy, 0.02] for dy in (-0.03, 0.0, 0.03)], np.float32)

    def scene(plane: p.Plane | None) -> p.Scene:
        return p.Scene(cloud=p.PointCloud(points=cloud.astype(np.float32)), labels=labels.astype(np.int32),
                       plane=plane, segments=[], grasp_points=grasp, grasp_scores=np.ones(3, np.float32),
                       grasp_segments=np.zeros(3, np.int32))

    def search(wire: p.Scene, config: SearchConfig = SearchConfig()):
        obstacle, support, _ = _obstacle(wire, config)
        points = np.asarray(wire.cloud.points, np.float64)
        return support, expand(np.asarray(wire.grasp_points, np.float64), obstacle, wam, config,
                               segment_ids=np.asarray(wire.grasp_segments), cloud=points,
                               labels=np.asarray(wire.labels), support=support)

    plane = p.Plane(normal=(0.0, 0.0, 1.0), offset=table_z)
    none, without = search(scene(None))
    off, switched_off = search(scene(plane), SearchConfig(fingertips_on_support=False))
    support, with_plane = search(scene(plane), SearchConfig(fingertips_on_support=True))
    _, default = search(scene(plane))  # an option, off by default
    assert candidate_keys(default.candidates) == candidate_keys(switched_off.candidates)
    today = expand(grasp.astype(np.float64), obstacle_from_points(cloud.astype(np.float32).astype(np.float64)), wam,
                   segment_ids=np.zeros(3, np.int64), cloud=cloud.astype(np.float32).astype(np.float64),
                   labels=labels)
    assert none is None and off is None and support is not None
    for r in (without, switched_off):
        assert candidate_keys(r.candidates) == candidate_keys(today.candidates)
        assert r.funnel.route_counts(2) == today.funnel.route_counts(2)
    cells = octree_cells(support.obstacle)
    assert cells.lo[:, 2].min() * 0.01 >= table_z + 0.01 - 1e-9  # only the box above its lowest centimetre
    assert len(with_plane.candidates) > len(today.candidates)
    with pytest.raises(SearchError):
        SearchConfig(support_tolerance=-0.001)


def test_seed002_landing_preshape_puts_the_fingertips_on_the_table_beside_the_low_box(wam, wam_low_box) -> None:
    """Seed 002's planners over a low box (``SearchConfig.fingertips_land``, with the scene's support): at a palm
    pose over the box low enough that the fingers come down on the table, the preshape is the most closed
    opening whose fingertips lie outside the box's sides; its distal links reach below the plane, no deeper
    than ``landing_depth``, the rest of the hand clear of the whole scene. Without a support (or with the option
    off) the poses get today's preshapes, none of whose fingertips reach below the plane."""
    from stairgrasp.services.search.openings import HandTable
    from stairgrasp.services.search.pose import configure_poses

    cloud, labels, table_z, centre = wam_low_box
    obstacle = obstacle_from_points(cloud)
    support = fingertip_support(cloud, labels, np.array([0.0, 0.0, 1.0]), table_z, 0.015, 0.002)
    box = cloud[labels == 0]
    _, T = _palm_over(wam, centre + [0.0, 0.0, 0.02])  # the seed's palm at the box's top, closing along x
    table = HandTable(wam, wam.hand.spread_names, wam.hand.opening_steps)
    config = SearchConfig()

    def lowest(c) -> float:
        return _lowest_fingertip(wam, table, np.asarray(c.T_world_palm), c.spread, c.opening)

    landed = configure_poses(T[None], obstacle, wam, config, object_points=box, support=support).candidates
    today = configure_poses(T[None], obstacle, wam, config, object_points=box).candidates
    off = configure_poses(T[None], obstacle, wam, SearchConfig(fingertips_land=False), object_points=box,
                          support=support).candidates
    assert candidate_keys(off) == candidate_keys(today) and today
    assert all(lowest(c) >= table_z - 1e-9 for c in today)
    down = [c for c in landed if lowest(c) < table_z]
    assert down, "no landing preshape"
    half = 0.055 / 2
    for c in down:
        assert table_z - config.landing_depth - 1e-9 <= lowest(c)
        entry = table.entries[(c.spread, c.opening)][1]
        for j in table.distal:  # each fingertip's far end beyond the box's side across the closing axis
            g = wam.collision_model.geometryObjects[wam.hand_geom_ids[j]].geometry
            ends = entry[j][:3, 3] + np.outer([1.0, -1.0], entry[j][:3, 2] * g.halfLength)
            tip = ends[int(np.argmax(ends[:, 2]))]
            assert abs(tip[0]) >= half - 1e-9
        placements = entry
        assert not any(wam.hand_geom_hits(np.asarray(c.T_world_palm), placements[j], j, obstacle,
                                          config.contact_margin)
                       for j in range(len(wam.hand_geom_ids)) if j not in table.distal)
    with pytest.raises(SearchError):
        SearchConfig(landing_depth=-0.01)
