"""Planning core on the simulated STAIR 2 (WAM + BarrettHand) with real pinocchio, coal and OMPL.

Scenes are point grids (table, a target block, a wall); candidates come from the robot model's IK so the
tests depend only on planning and robot_model.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from stairgrasp.adapters.registry import get_robot
from stairgrasp.services.planning import (
    CollisionChecker,
    GraspPlanner,
    NoPathError,
    PlanningConfig,
    PlanningError,
    PlanningScene,
    PlanResult,
    bisection_order,
    cartesian_chain,
    plan_grasp,
    solve_pose_ik,
    time_parameterise,
)
from stairgrasp.services.robot_model import RobotModel, solve_ik
from stairgrasp.services.robot_model.candidate import CONTACT_MARGIN, Candidate

ROBOT = get_robot("stair2")
DOWN = np.array([0.0, 0.0, -1.0])
IK_SEED = np.array([0.0, 0.8, 0.0, 1.6, 0.0, 0.7, 0.0])
TARGET = 1  # label of the block to grasp


def grid(lo, hi, step: float = 0.01) -> np.ndarray:
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


TABLE = grid((0.35, -0.6, 0.75), (1.1, 0.6, 0.75))
BLOCK = grid((0.57, -0.42, 0.76), (0.63, -0.18, 0.86))  # the target (a long block), right of the wall
WALL = grid((0.35, -0.01, 0.76), (0.95, 0.01, 1.20))  # between the start (y > 0) and the blocks (y < 0)


def make_scene(*parts: tuple[np.ndarray, int]) -> PlanningScene:
    points = np.vstack([p for p, _ in parts])
    labels = np.concatenate([np.full(len(p), k) for p, k in parts])
    return PlanningScene.from_points(points, labels, TARGET)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    home = np.array(ROBOT.home_q)
    home = np.clip(home, -np.inf, 3.0)  # the entry's J4 home 3.13 is outside the MJCF's 3.1 limit
    return RobotModel.from_mjcf(ROBOT.mjcf_path, ROBOT.hand, ROBOT.arm_joints, home)


def candidate(model: RobotModel, p_world, opening: float = 0.3, point_index: int = 0) -> Candidate:
    q = solve_ik(model, np.asarray(p_world, float), DOWN, IK_SEED)[0]
    q_hand = ROBOT.hand.joint_values("power", opening)
    return Candidate(q_arm=q, q_hand=q_hand, T_world_palm=model.fk(model.q_full(q, q_hand)), spread="power",
                     opening=opening, point_index=point_index)


@pytest.fixture(scope="module")
def start_q(model: RobotModel) -> np.ndarray:
    q = solve_ik(model, np.array([0.6, 0.3, 0.95]), DOWN, IK_SEED)[0]
    return np.concatenate((q, ROBOT.hand.joint_values("power", 0.0)))


@pytest.fixture(scope="module")
def wall_scene() -> PlanningScene:
    return make_scene((TABLE, 0), (BLOCK, TARGET), (WALL, 2))


@pytest.fixture(scope="module")
def grasp(model: RobotModel) -> Candidate:
    return candidate(model, [0.6, -0.31, 0.90])


def new_planner(model: RobotModel, **kw) -> GraspPlanner:
    """Budgets far above need so a loaded machine cannot turn a plan into a timeout (no test depends on time)."""
    kw = {"candidate_time": 30.0, "total_time": 120.0, **kw}
    return GraspPlanner(model, ROBOT.velocity_limits, ROBOT.acceleration_limits, PlanningConfig(**kw))


@pytest.fixture(scope="module")
def kept_planner(model: RobotModel) -> GraspPlanner:
    return new_planner(model)


@pytest.fixture(scope="module")
def wall_plan(kept_planner, wall_scene, start_q, grasp) -> PlanResult:
    return kept_planner.plan(wall_scene, start_q, [grasp])


def dense_recheck(model: RobotModel, plan: PlanResult, scene: PlanningScene, cfg: PlanningConfig,
                  step: float = 0.01) -> list[tuple[int, str]]:
    """Every sample and 1 cm-spaced states between samples, checked with the RobotModel itself (not the
    planner's checker), under the documented rules; returns the (sample, segment) that collide."""
    ck = CollisionChecker(model)  # only for its distance metric, interpolation and finger reach
    standoff = CONTACT_MARGIN  # the hand checks' back-off at and near the close pose
    n = model.n_arm
    cand = plan.candidate
    p_grasp, out = cand.T_world_palm[:3, 3], cand.T_world_palm[:3, 2]
    moved_by = model.hand_geom_joints()
    palm = [g for g in model.hand_geom_ids if not moved_by[g]]
    fingers = [g for g in model.hand_geom_ids if moved_by[g]]
    bad = []
    for name, a, b in plan.segments:
        if name == "close":
            continue
        for i in range(max(a, 1), b):
            prev, cur = plan.positions[i - 1], plan.positions[i]
            states = np.vstack((ck.interpolate(prev, cur, step), cur))
            for q in states:
                q_arm, q_hand = q[:n], q[n:]
                if name == "lift":
                    q_full = model.q_full(q_arm, cand.q_hand)  # the fingers stop on the object
                    hit = (model.arm_in_collision(q_full, scene.without_target.obstacle)
                           or model.hand_in_collision(q_full, scene.without_target.obstacle, standoff))
                else:
                    q_full = model.q_full(q_arm, q_hand)
                    back = float((p_grasp - model.fk(q_full)[:3, 3]) @ out)
                    zone = ck.finger_reach(cand.q_hand) + cfg.contact_margin
                    if name == "approach" and back <= zone + 1e-3:
                        hit = (model.arm_in_collision(q_full, scene.full.obstacle)
                               or model.hand_in_collision(q_full, scene.full.obstacle, standoff, palm)
                               or model.hand_in_collision(q_full, scene.without_target.obstacle, standoff,
                                                          fingers))
                    else:
                        hit = model.in_collision(q_full, scene.full.obstacle)
                if hit:
                    bad.append((i, name))
                    break
    return bad


# ------------------------------------------------------------------------------------------------ plans
def test_plan_around_wall_is_collision_free_and_ends_lifted(model, wall_plan, wall_scene, start_q, grasp) -> None:
    plan = wall_plan
    assert [s[0] for s in plan.segments] == ["transit", "approach", "close", "lift"]
    assert plan.segments[0][1] == 0 and plan.segments[-1][2] == len(plan.positions)
    assert all(plan.segments[k][2] == plan.segments[k + 1][1] for k in range(3))
    np.testing.assert_allclose(plan.positions[0], start_q, atol=1e-12)
    assert plan.close_index == plan.segment("close")[0]
    np.testing.assert_allclose(plan.positions[plan.close_index, :7], grasp.q_arm, atol=1e-9)
    np.testing.assert_allclose(plan.positions[plan.close_index, 7:], grasp.q_hand, atol=1e-9)
    q_closed = ROBOT.hand.joint_values("power", 1.0)
    np.testing.assert_allclose(plan.positions[-1, 7:], q_closed, atol=1e-9)
    T_end = model.fk_arm(plan.positions[-1, :7])
    np.testing.assert_allclose(T_end[:3, 3], grasp.T_world_palm[:3, 3] + [0, 0, 0.15], atol=2e-3)
    np.testing.assert_allclose(T_end[:3, :3], grasp.T_world_palm[:3, :3], atol=5e-3)
    a, _ = plan.segment("approach")
    T_pre = model.fk_arm(plan.positions[a, :7])
    np.testing.assert_allclose(T_pre[:3, 3], grasp.T_world_palm[:3, 3] - 0.10 * grasp.T_world_palm[:3, 2], atol=2e-3)
    # the wall is in the way: the straight joint-space motion start -> pre-grasp collides
    ck = CollisionChecker(model)
    pre = np.concatenate((plan.positions[a, :7], grasp.q_hand))
    assert not ck.motion_valid(np.concatenate((start_q[:7], grasp.q_hand)), pre, 0.01, wall_scene.full)
    assert dense_recheck(model, plan, wall_scene, PlanningConfig()) == []


def test_a_preshape_the_start_cannot_take_is_taken_at_the_pre_grasp(model, wall_scene) -> None:
    """At the WAM's home the hand is folded beside the shoulder: the balanced spread's finger 1 strikes the upper
    arm there, so by default the candidate fails (``preshape_collision``); with ``preshape_at_pregrasp`` the plan
    keeps the start's hand through the transit and pre-shapes at the pre-grasp, the arm still; a power preshape, free at home, is taken in place at the start as before. The adapters find where
    (``preshape_index``) and the whole motion passes the robot model's own checks."""
    from stairgrasp.adapters.adapter_service import preshape_index

    home = np.concatenate((np.asarray(model.home_q_arm), ROBOT.hand.joint_values("power", 0.0)))
    q = solve_ik(model, np.array([0.6, -0.31, 0.90]), DOWN, IK_SEED)[0]
    planner = new_planner(model, preshape_at_pregrasp=True)
    q_balanced = ROBOT.hand.joint_values("balanced", 0.3)
    refused = Candidate(q_arm=q, q_hand=q_balanced, T_world_palm=model.fk(model.q_full(q, q_balanced)),
                        spread="balanced", opening=0.3, point_index=0)
    with pytest.raises(NoPathError) as e:  # the default: the preshape at the start or not at all
        new_planner(model).plan(wall_scene, home, [refused])
    assert [a.reason for a in e.value.attempts] == ["preshape_collision"]
    for spread, at_start in (("balanced", False), ("power", True)):
        q_hand = ROBOT.hand.joint_values(spread, 0.3)
        assert model.self_collision(model.q_full(home[:7], q_hand)) is not at_start
        cand = Candidate(q_arm=q, q_hand=q_hand, T_world_palm=model.fk(model.q_full(q, q_hand)), spread=spread,
                         opening=0.3, point_index=0)
        plan = planner.plan(wall_scene, home, [cand])
        a, _ = plan.segment("approach")
        k = preshape_index(plan.positions[: a + 1], 7, q_hand)
        hand, arm = plan.positions[: a + 1, 7:], plan.positions[: a + 1, :7]
        np.testing.assert_allclose(hand[-1], q_hand, atol=1e-9)
        if at_start:
            assert k == 0 and np.abs(arm[: np.flatnonzero(np.all(np.abs(hand - q_hand) < 1e-9, axis=1))[0]]
                                     - home[:7]).max() < 1e-9
        else:
            m = int(np.flatnonzero(np.any(np.abs(hand - home[7:]) > 1e-9, axis=1))[0])  # the hand starts moving
            assert 0 < m <= k <= a and np.abs(arm[m - 1] - home[:7]).max() > 0.5  # once the arm is far from home
            np.testing.assert_allclose(arm[m - 1:], np.tile(arm[a], (a - m + 2, 1)), atol=1e-9)  # in place
        assert dense_recheck(model, plan, wall_scene, PlanningConfig()) == []


def test_trajectory_respects_velocity_and_acceleration_limits(wall_plan) -> None:
    t, q = wall_plan.times, wall_plan.positions
    assert np.all(np.diff(t) > 0)
    vmax = np.concatenate((ROBOT.velocity_limits, np.full(8, PlanningConfig().hand_velocity_limit)))
    amax = np.concatenate((ROBOT.acceleration_limits, np.full(8, PlanningConfig().hand_acceleration_limit)))
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    assert np.all(np.abs(v) <= vmax * (1 + 1e-6))
    acc = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    assert np.all(np.abs(acc) <= amax * (1 + 1e-6))
    assert np.abs(v).max() > 0.5 * vmax.min()  # not trivially slow


def test_rrtconnect_option_plans_a_collision_free_motion(model, wall_scene, start_q, grasp) -> None:
    cfg = PlanningConfig(planner="rrtconnect", candidate_time=30.0, total_time=60.0)
    plan = plan_grasp(model, wall_scene, start_q, [grasp], cfg, velocity_limits=ROBOT.velocity_limits,
                      acceleration_limits=ROBOT.acceleration_limits)
    assert plan.planner == "rrtconnect"
    assert dense_recheck(model, plan, wall_scene, cfg) == []


# ---------------------------------------------------------------------------------------------- fallback
def test_fallback_takes_the_next_candidate_when_the_best_is_enclosed(model, start_q) -> None:
    best = candidate(model, [0.6, -0.38, 0.90], point_index=0)
    second = candidate(model, [0.6, -0.22, 0.90], point_index=1)  # the block's other end
    # a cage of points around the best candidate's pre-grasp (palm 10 cm above the grasp)
    p_pre = best.T_world_palm[:3, 3] + np.array([0.0, 0.0, 0.10])
    cage = grid(p_pre - 0.02, p_pre + 0.02)
    scene = make_scene((TABLE, 0), (BLOCK, TARGET), (cage, 4))
    plan = new_planner(model).plan(scene, start_q, [best, second])
    assert plan.rank == 1 and plan.candidate is second
    assert [a.reason for a in plan.attempts] == ["pregrasp_collision", "ok"]
    assert [a.point_index for a in plan.attempts] == [0, 1]


def carved_cloud(model: RobotModel, states: list[np.ndarray], radius: float = 0.16) -> np.ndarray:
    """A dense block of points in front of the robot with pockets carved around the robot's links at the given
    full states (each joint-to-child-joint segment, fingers included): those states are free, almost
    nothing else is."""
    cloud = grid((0.25, -0.8, 0.76), (1.1, 0.8, 1.9), 0.03)
    tree = cKDTree(cloud)
    keep = np.ones(len(cloud), dtype=bool)
    for q in states:
        model.fk(model.q_full(q[:7], q[7:]))
        origins = np.array([M.translation for M in model.data.oMi])
        for j in range(2, model.model.njoints):
            a, b = origins[model.model.parents[j]], origins[j]
            centres = a + np.linspace(0, 1, 12)[:, None] * (b - a)
            for hits in tree.query_ball_point(centres, radius):
                keep[hits] = False
        palm = model.fk(model.q_full(q[:7], q[7:]))[:3, 3]
        keep[tree.query_ball_point(palm, radius)] = False
    return cloud[keep]


def test_no_path_raises_the_typed_error_listing_what_was_tried(model, start_q, grasp) -> None:
    out = -grasp.T_world_palm[:3, 2]
    chain = cartesian_chain(model, grasp.q_arm, out, 0.10, 0.01, 0.25)
    lift = cartesian_chain(model, grasp.q_arm, [0, 0, 1], 0.15, 0.01, 0.25)
    states = [start_q, np.concatenate((start_q[:7], grasp.q_hand))]
    states += [np.concatenate((q, grasp.q_hand)) for q in np.vstack((chain, lift))]
    scene = PlanningScene.from_points(carved_cloud(model, states))
    other = candidate(model, [0.6, -0.25, 0.90], point_index=7)  # inside the same pockets
    planner = new_planner(model, prm_fallback_rrtconnect=False)
    with pytest.raises(NoPathError) as info:
        planner.plan(scene, start_q, [grasp, other])
    attempts = info.value.attempts
    assert [a.reason for a in attempts] == ["no_path", "no_path"]
    assert [(a.rank, a.point_index) for a in attempts] == [(0, 0), (1, 7)]
    assert "#0: no_path" in str(info.value) and "#1: no_path" in str(info.value)
    assert planner.roadmap.stats.served == 0 and planner.roadmap.stats.vertex_checks > 0


def test_start_in_collision_and_bad_inputs_are_refused(model, start_q, grasp) -> None:
    palm = model.fk(model.q_full(start_q[:7], start_q[7:]))[:3, 3]
    scene = PlanningScene.from_points(grid(palm - 0.02, palm + 0.02))
    with pytest.raises(NoPathError, match="start configuration is in collision"):
        new_planner(model).plan(scene, start_q, [grasp])
    with pytest.raises(PlanningError, match="start_q must be"):
        new_planner(model).plan(scene, start_q[:7], [grasp])
    with pytest.raises(NoPathError, match="no candidates"):
        new_planner(model).plan(scene, start_q, [])
    with pytest.raises(PlanningError, match="planner must be"):
        PlanningConfig(planner="astar")  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="resolution must be positive"):
        PlanningConfig(resolution=0.0)
    with pytest.raises(PlanningError, match="roadmap_size"):
        PlanningConfig(roadmap_size=1)
    with pytest.raises(PlanningError, match="hand_standoff"):
        PlanningConfig(hand_standoff=-0.01)
    with pytest.raises(PlanningError, match="planner must be"):
        new_planner(model).plan(scene, start_q, [grasp], planner="astar")  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="time_budget"):
        new_planner(model).plan(scene, start_q, [grasp], time_budget=0.0)
    with pytest.raises(PlanningError, match="limits must be"):
        GraspPlanner(model, (2.0,) * 6, ROBOT.acceleration_limits)


# ----------------------------------------------------------------------------------------------- roadmap
def test_roadmap_is_kept_and_revalidated_across_scenes(model, kept_planner, wall_plan, start_q, grasp) -> None:
    roadmap = kept_planner.roadmap
    first = (roadmap.stats.builds, roadmap.stats.queries, roadmap.stats.served, roadmap.stats.scene_resets)
    assert first == (1, 1, 1, 1)
    # a second scene: the wall moved 5 cm; the same roadmap serves it after re-validating lazily
    moved = make_scene((TABLE, 0), (BLOCK, TARGET), (WALL + [0.0, 0.05, 0.0], 2))
    plan = kept_planner.plan(moved, start_q, [grasp])
    assert kept_planner.roadmap is roadmap
    s = roadmap.stats
    assert (s.builds, s.queries, s.served, s.scene_resets) == (1, 2, 2, 2)
    assert dense_recheck(model, plan, moved, kept_planner.config) == []


def test_roadmap_path_goes_through_roadmap_vertices(model, wall_scene, start_q, grasp) -> None:
    planner = new_planner(model)
    q_hand = grasp.q_hand
    pre = cartesian_chain(model, grasp.q_arm, -grasp.T_world_palm[:3, 2], 0.10, 0.01, 0.25)[-1]
    import time
    path = planner.roadmap.query(start_q[:7], pre, q_hand, wall_scene, time.monotonic() + 5.0)
    assert path is not None and len(path) >= 3
    inner = path[1:-1]
    assert all(np.any(np.all(planner.roadmap.vertices == v, axis=1)) for v in inner)
    ck = planner.checker
    assert all(ck.motion_valid(np.concatenate((a, q_hand)), np.concatenate((b, q_hand)), 0.015, wall_scene.full)
               for a, b in zip(path[:-1], path[1:]))


def test_plans_are_deterministic_for_a_seed(model, wall_scene, start_q, grasp) -> None:
    a = new_planner(model, seed=3).plan(wall_scene, start_q, [grasp])
    b = new_planner(model, seed=3).plan(wall_scene, start_q, [grasp])
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.times, b.times)
    assert a.segments == b.segments
    # a request's seed is an argument: the same plan as a planner configured with it, and the config is untouched
    planner = new_planner(model)
    config = planner.config
    c = planner.plan(wall_scene, start_q, [grasp], seed=3)
    np.testing.assert_array_equal(c.positions, a.positions)
    np.testing.assert_array_equal(c.times, a.times)
    assert planner.config is config and config.seed == 0


def test_the_planner_is_a_per_request_choice(model, wall_scene, start_q, grasp) -> None:
    planner = new_planner(model)  # configured for the roadmap
    plan = planner.plan(wall_scene, start_q, [grasp], planner="rrtconnect", seed=1, time_budget=60.0)
    assert plan.planner == "rrtconnect" and planner._roadmap is None  # no roadmap was built for it
    assert planner.config.planner == "prm" and planner.config.total_time == 120.0


# ----------------------------------------------------------------------------------------------- pieces
def test_checker_agrees_with_the_robot_model(model, wall_scene) -> None:
    rng = np.random.default_rng(0)
    ck = CollisionChecker(model)
    q_arm = rng.uniform(model.arm_lower, model.arm_upper, (300, 7))
    q_hand = np.stack([ROBOT.hand.joint_values("balanced", o) for o in rng.uniform(0, 1, 300)])
    Q = np.hstack((q_arm, q_hand))
    got = ck.valid(Q, wall_scene.full)
    ref = np.array([not model.in_collision(model.q_full(a, h), wall_scene.full.obstacle)
                    for a, h in zip(q_arm, q_hand)])
    np.testing.assert_array_equal(got, ref)
    assert 0 < got.sum() < len(got)  # both outcomes occur
    got = ck.valid(Q, wall_scene.full, wall_scene.without_target, standoff=0.015)
    ref = np.array([not (model.arm_in_collision(model.q_full(a, h), wall_scene.full.obstacle)
                         or model.hand_in_collision(model.q_full(a, h), wall_scene.without_target.obstacle, 0.015))
                    for a, h in zip(q_arm, q_hand)])
    np.testing.assert_array_equal(got, ref)


def test_lever_arm_metric_bounds_palm_travel(model) -> None:
    rng = np.random.default_rng(1)
    ck = CollisionChecker(model)
    for _ in range(50):
        a, b = rng.uniform(model.arm_lower, model.arm_upper, (2, 7))
        b = a + 0.1 * (b - a)
        travel = np.linalg.norm(model.fk_arm(a)[:3, 3] - model.fk_arm(b)[:3, 3])
        assert travel <= ck.distance(a, b) + 1e-12


def test_full_pose_ik_and_chains(model, grasp) -> None:
    T = grasp.T_world_palm.copy()
    T[:3, 3] += [0.02, -0.03, 0.05]
    q = solve_pose_ik(model, T, grasp.q_arm)
    assert q is not None
    np.testing.assert_allclose(model.fk_arm(q), T, atol=2e-4)
    chain = cartesian_chain(model, grasp.q_arm, [0, 0, 1], 0.15, 0.01, 0.25)
    assert chain.shape == (16, 7)
    z = np.array([model.fk_arm(c)[2, 3] for c in chain])
    np.testing.assert_allclose(np.diff(z), 0.01, atol=2e-4)


def test_bisection_order_is_a_permutation_middle_first() -> None:
    def reference(n: int) -> list[int]:  # level by level, each index at its first appearance
        order, seen, level = [], set(), 1
        while len(order) < n:
            for k in range(1, 2 * level, 2):
                i = min(n - 1, int(k * n / (2 * level)))
                if i not in seen:
                    seen.add(i)
                    order.append(i)
            level *= 2
            if level > 4 * n:
                order.extend(i for i in range(n) if i not in seen)
                break
        return order

    for n in list(range(1, 40)) + [353, 1000, 1001]:
        order = bisection_order(n)
        assert sorted(order.tolist()) == list(range(n))
        assert order[0] == n // 2
        assert order.tolist() == reference(n)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 6))
def test_time_parameterisation_stays_within_limits(seed: int, n_way: int) -> None:
    rng = np.random.default_rng(seed)
    W = rng.uniform(-2, 2, (n_way, 3))
    vmax, amax = rng.uniform(0.5, 3, 3), rng.uniform(1, 10, 3)
    P, t, idx = time_parameterise(W, vmax, amax, 0.01)
    np.testing.assert_allclose(P[idx], W, atol=1e-12)
    dt = np.diff(t)
    v = np.diff(P, axis=0) / dt[:, None]
    acc = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    assert np.all(np.abs(v) <= vmax * (1 + 1e-9)) and np.all(np.abs(acc) <= amax * (1 + 1e-6))
    # synchronised: every joint of a piece reaches its waypoint at the same sample
    assert np.all(np.diff(idx) > 0)


# ------------------------------------------------------------------------------------ batched checks vs coal
@pytest.fixture(scope="module")
def captured_scene():
    """A frame of the simulated STAIR 2 camera on ``table_box``, perceived as the services do: the scene the
    planning service builds from it (the first segment as the target)."""
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import capture

    with SimWorld.from_scene("table_box", seed=0) as world:
        view = capture(world)
    cloud = view.cloud.astype(np.float64)
    labels = np.asarray(view.perception.point_segment)
    target = int(labels[labels >= 0][0])
    return PlanningScene.from_points(cloud, labels, target), cloud


def random_edges(model: RobotModel, rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded random edges (arm + hand states): from postures over the table to random nearby ones, so that
    some pass close to the cloud, some through it and some clear of it."""
    edges = []
    for _ in range(n):
        a = np.clip(IK_SEED + rng.normal(0.0, 0.6, 7), model.arm_lower, model.arm_upper)
        b = np.clip(a + rng.normal(0.0, 0.4, 7), model.arm_lower, model.arm_upper)
        q_hand = ROBOT.hand.joint_values(str(rng.choice(["power", "balanced"])), float(rng.uniform(0, 1)))
        edges.append((np.concatenate((a, q_hand)), np.concatenate((b, q_hand))))
    return edges


def test_batched_edge_checks_agree_with_per_state_coal_in_a_captured_scene(model, captured_scene) -> None:
    scene, _ = captured_scene
    rng = np.random.default_rng(13)
    ck = CollisionChecker(model)
    edges = random_edges(model, rng, 40)
    res = PlanningConfig().resolution
    got = ck.motions_valid(edges, res, scene.full)  # one batch, the grid deciding what it can
    obstacle = scene.full.obstacle
    states, ref_edges = [], []
    for a, b in edges:
        inner = ck.interpolate(a, b, res)
        free = [not model.in_collision(model.q_full(q[:7], q[7:]), obstacle) for q in inner]  # coal, state by state
        states.append((inner, free))
        ref_edges.append(all(free))
    np.testing.assert_array_equal(got, np.array(ref_edges))
    assert 0 < got.sum() < len(got)  # both outcomes occur
    Q = np.vstack([s for s, _ in states])
    ref = np.concatenate([f for _, f in states])
    before = ck.n_narrow_phase
    np.testing.assert_array_equal(ck.valid(Q, scene.full), ref)  # every state, not only each edge's first hit
    assert ck.n_narrow_phase - before < len(Q)  # the grid decided most of them: far fewer coal calls than states
    # the contact zone's rules too: fingers against the scene without the target, the palm against all of it
    Q = Q[::3]
    got = ck.valid(Q, scene.full, scene.without_target, CONTACT_MARGIN, scene.full)
    moved_by = model.hand_geom_joints()
    palm = [g for g in model.hand_geom_ids if not moved_by[g]]
    fingers = [g for g in model.hand_geom_ids if moved_by[g]]
    ref = np.array([not (model.arm_in_collision(q_full, scene.full.obstacle)
                         or model.hand_in_collision(q_full, scene.full.obstacle, CONTACT_MARGIN, palm)
                         or model.hand_in_collision(q_full, scene.without_target.obstacle, CONTACT_MARGIN, fingers))
                    for q_full in (model.q_full(q[:7], q[7:]) for q in Q)])
    np.testing.assert_array_equal(got, ref)
    assert 0 < got.sum() < len(got)


def test_the_octree_is_built_only_when_coal_is_asked(model) -> None:
    """A scene's octree (``SceneObstacle.obstacle``) is built on first use: states the occupancy grid clears,
    the fixed geoms (pedestal, base) included, never build it; points inside the pedestal make every state
    invalid (coal, on the octree then built)."""
    ck = CollisionChecker(model)
    q = np.concatenate((IK_SEED, ROBOT.hand.joint_values("power", 0.0)))[None, :]
    far = PlanningScene.from_points(grid([-0.9, 0.5, 0.1], [-0.7, 0.7, 0.3]))  # behind the robot, clear of it
    assert ck.valid(q, far.full)[0] and not far.full.built
    centres, _ = ck._fixed_balls
    inside = PlanningScene.from_points(centres[:1] + np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0]]))
    assert not ck.valid(q, inside.full)[0] and inside.full.built
    assert ck.valid(q, PlanningScene.empty().full)[0]


def test_clear_space_tests_never_clear_a_geom_that_coal_finds_in_contact(model, captured_scene) -> None:
    import coal

    scene, _ = captured_scene
    rng = np.random.default_rng(14)
    ck = CollisionChecker(model)
    Q = np.vstack([np.vstack((a, b)) for a, b in random_edges(model, rng, 150)])
    Q_full = np.tile(model.q_neutral, (len(Q), 1))
    Q_full[:, ck._idx_q] = Q
    R, t, _ = ck._placer.place(Q_full)
    ids = np.concatenate((ck.arm_ids, ck.hand_ids))
    pending = ck._pending(R, t, np.zeros((len(Q), 3)), ids, scene.full)
    self_pending = ck._self_pending(R, t)
    octree, tf = scene.full.obstacle.collisionGeometry(), scene.full.obstacle.getTransform()
    request, result = coal.CollisionRequest(), coal.CollisionResult()
    objs = model.collision_model.geometryObjects
    touching, cleared = 0, 0
    for s in range(len(Q)):
        for j, g in enumerate(ids.tolist()):
            result.clear()
            hit = coal.collide(objs[g].geometry, coal.Transform3s(R[s, g], t[s, g]), octree, tf, request, result)
            touching += hit
            cleared += not pending[s, j]
            assert pending[s, j] or not hit, (s, model.geom_names[g])
        for p, (a, b) in enumerate(zip(ck._pair_a.tolist(), ck._pair_b.tolist())):
            result.clear()
            hit = coal.collide(objs[a].geometry, coal.Transform3s(R[s, a], t[s, a]), objs[b].geometry,
                               coal.Transform3s(R[s, b], t[s, b]), request, result)
            assert self_pending[s, p] or not hit, (s, model.geom_names[a], model.geom_names[b])
    assert touching > 0 and cleared > 0.5 * pending.size  # contacts occur, and the tests clear most geoms


def test_occupancy_grid_holds_every_octree_cell(captured_scene) -> None:
    from stairgrasp.services.planning.occupancy import Occupancy, octree_keys
    from stairgrasp.services.robot_model import obstacle_from_points
    from stairgrasp.services.robot_model.voxels import OctreeCells, VoxelGrid, octree_cells

    _, cloud = captured_scene
    on_faces = np.vstack((TABLE, BLOCK))  # points exactly on cell faces (a 1 cm grid)
    for points in (cloud, on_faces):
        cells = octree_cells(obstacle_from_points(points, 0.01))
        keys = octree_keys(points, 0.01)
        occupied = {tuple(k) for k in keys}
        for lo, hi in zip(cells.lo, cells.hi):  # every octree cell is one of the grid's (a superset)
            for cell in np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3):
                assert tuple(cell) in occupied
        occ = Occupancy.from_points(points, 0.01, max_cells=10**8)
        assert occ.coarsen == 1
        ref = VoxelGrid.from_cells(OctreeCells(0.01, keys, keys + 1, np.ones(len(keys), np.int64)), max_cells=10**8)
        np.testing.assert_array_equal(occ.grid.occupied, ref.occupied)
        np.testing.assert_array_equal(occ.grid.prefix, ref.prefix)
        region = (np.array([0.3, -0.5, 0.6]), np.array([1.0, 0.5, 1.2]))
        occ = Occupancy.from_points(points, 0.01, region, max_cells=20_000)  # coarsened, cut by the region
        ref = VoxelGrid.from_cells(OctreeCells(0.01, keys, keys + 1, np.ones(len(keys), np.int64)), region,
                                   max_cells=20_000, coarsen=occ.coarsen)
        assert occ.coarsen > 1 and np.array_equal(occ.grid.occupied, ref.occupied)
        np.testing.assert_array_equal(occ.grid.unknown_faces(), ref.unknown_faces())


def test_geom_placements_and_se3_log_match_pinocchio(model) -> None:
    import pinocchio as pin

    from stairgrasp.services.planning import se3
    from stairgrasp.services.planning.kinematics import GeomPlacer

    rng = np.random.default_rng(15)
    placer = GeomPlacer(model)
    assert placer.vectorised
    Q = rng.uniform(model.model.lowerPositionLimit, model.model.upperPositionLimit, (50, model.model.nq))
    R, t, out = placer.place(Q)
    R_pin, t_pin, out_pin = placer._place_pinocchio(Q)
    np.testing.assert_allclose(R, R_pin, atol=1e-12)
    np.testing.assert_allclose(t, t_pin, atol=1e-12)
    np.testing.assert_allclose(out, out_pin, atol=1e-12)
    for k in range(600):
        w = rng.normal(size=3)
        angle = (rng.uniform(0, np.pi), 10 ** rng.uniform(-9, -2), np.pi - 10 ** rng.uniform(-9, -1))[k % 3]
        R = pin.exp3(w * angle / np.linalg.norm(w))
        p = rng.normal(size=3) * 0.1
        M = pin.SE3(R, p)
        np.testing.assert_allclose(se3.log6(R, p), pin.log6(M).vector, atol=1e-9)
        np.testing.assert_allclose(se3.jlog6(R, p), pin.Jlog6(M), atol=1e-9)


def test_compiled_full_pose_ik_matches_the_pinocchio_iteration(model, monkeypatch) -> None:
    from stairgrasp.services.planning import approach

    rng = np.random.default_rng(16)
    cases = []
    for k in range(150):
        q = rng.uniform(model.arm_lower, model.arm_upper)
        T = model.fk_arm(q)
        T[:3, 3] += rng.normal(0.0, 0.01 if k % 3 else 0.1, 3)
        cases.append((T, q, solve_pose_ik(model, T, q)))
    monkeypatch.setattr(approach, "_ik_chain", lambda _model: None)  # pinocchio's iteration
    solved = 0
    for T, q, got in cases:
        ref = solve_pose_ik(model, T, q)
        assert (got is None) == (ref is None)
        if ref is not None:
            solved += 1
            np.testing.assert_allclose(got, ref, atol=1e-9)
    assert 0 < solved < len(cases)  # both outcomes occur


def test_the_fingertips_rest_on_the_support_near_the_grasp_only_with_the_plane() -> None:
    """Seed 002's landing preshape over a low box (search's ``fingertips_land``) puts the distal links below the
    table's noisy points at the close pose. With the request's plane the planner checks them near the grasp
    (the approach's contact zone, the lift) against the scene without the target and the plane's points
    (``PlanningScene.on_support``) and plans it; without it (or with ``fingertips_on_support`` off) it refuses it
    where the fingertips meet the table, as before. The distal links are the BarrettHand's outer links."""
    from test_search import box_surface, _palm_over

    from stairgrasp.services.robot_model import obstacle_from_points
    from stairgrasp.services.search import SearchConfig
    from stairgrasp.services.search.pose import configure_poses
    from stairgrasp.services.search.support import fingertip_support

    from stairgrasp.adapters.stair2.robot import STAIR2

    model = RobotModel.from_mjcf(STAIR2.mjcf_path, STAIR2.hand, STAIR2.arm_joints, STAIR2.ready_q)  # search's
    rng = np.random.default_rng(29)
    table_z, centre, size = 0.75, np.array([0.6, 0.0, 0.77]), np.array([0.055, 0.15, 0.04])
    top = np.c_[rng.uniform(0.4, 0.8, 40000), rng.uniform(-0.3, 0.3, 40000), table_z + rng.normal(0.0, 0.003, 40000)]
    top = top[~np.all(np.abs(top[:, :2] - centre[:2]) < size[:2] / 2, axis=1)]
    box = box_surface(rng, centre, size)
    other = box_surface(rng, np.array([0.6, 0.25, 0.80]), np.array([0.05, 0.05, 0.10]))  # another object
    cloud = np.vstack((top, box, other))
    labels = np.r_[np.full(len(top), -1), np.where(box[:, 2] - table_z > 0.01, 0, -1), np.full(len(other), 2)]
    support = fingertip_support(cloud, labels, np.array([0.0, 0.0, 1.0]), table_z, 0.015, 0.002)
    _, T = _palm_over(model, centre + [0.0, 0.0, 0.02])
    found = configure_poses(T[None], obstacle_from_points(cloud), model, SearchConfig(),
                            object_points=cloud[labels == 0], support=support).candidates
    ck = CollisionChecker(model)
    names = [model.collision_model.geometryObjects[int(g)].name for g in ck.hand_ids[ck.tip_mask]]
    assert sorted(names) == ["f1_outer_geom", "f2_outer_geom", "f3_outer_geom"]
    plane = (np.array([0.0, 0.0, 1.0]), table_z)
    with_plane = PlanningScene.from_points(cloud, labels, 0, plane=plane)
    without = PlanningScene.from_points(cloud, labels, 0)
    kept = (labels != 0) & ~((labels == -1) & (cloud[:, 2] - table_z <= 0.015))  # neither the box nor the plane
    assert without.on_support is None and kept.sum() >= len(other)
    np.testing.assert_array_equal(with_plane.on_support.points, cloud[kept])
    start = np.concatenate((np.clip(ROBOT.home_q, -np.inf, 3.0), ROBOT.hand.joint_values("power", 0.0)))
    planner = new_planner(model)
    landed = [c for c in found if c.spread == "power"]
    assert landed, [(c.spread, c.opening) for c in found]
    outcomes = []
    for c in landed:
        try:
            planner.plan(with_plane, start, [c])
            planned = True
        except NoPathError:
            planned = False
        try:
            planner.plan(without, start, [c])
            refused = None
        except NoPathError as e:
            refused = e.attempts[0].reason
        outcomes.append((planned, refused))
    assert any(planned and refused in ("approach_collision", "pregrasp_collision", "lift_collision")
               for planned, refused in outcomes), outcomes
