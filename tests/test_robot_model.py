"""Robot model (pinocchio + coal from MJCF) and general IK, on toy arms checked against real MuJoCo."""

from __future__ import annotations

import json
from pathlib import Path

import coal
import mujoco
import numpy as np
import pinocchio as pin
import pytest

from stairgrasp.services.robot_model.hand import HandModel
from stairgrasp.services.robot_model import IKConfig, RobotModel, RobotModelError, obstacle_from_points, solve_ik

DATA = Path(__file__).parent / "data"
HOME7 = (0.0, -1.0, 0.0, 2.0, 0.0, 0.0, 0.0)
HOME5 = (0.0, 0.6, 1.0, 0.8, 0.0)


def toy_hand() -> HandModel:
    return HandModel.from_dict(json.loads((DATA / "toy_hand.json").read_text()))


def toy_arm(n_joints: int = 7) -> RobotModel:
    if n_joints == 7:
        return RobotModel.from_mjcf(DATA / "toy_arm.xml", toy_hand(), [f"j{i}" for i in range(1, 8)], HOME7)
    return RobotModel.from_mjcf(DATA / "toy_arm5.xml", toy_hand(), [f"j{i}" for i in range(1, 6)], HOME5)


@pytest.fixture(scope="module")
def arm7() -> RobotModel:
    return toy_arm(7)


@pytest.fixture(scope="module")
def arm5() -> RobotModel:
    return toy_arm(5)


def random_q_arm(model: RobotModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(model.arm_lower, model.arm_upper)


def test_fk_matches_mujoco_sites(arm7: RobotModel) -> None:
    mj = mujoco.MjModel.from_xml_path(str(DATA / "toy_arm.xml"))
    d = mujoco.MjData(mj)
    rng = np.random.default_rng(0)
    hand = arm7.hand
    for _ in range(20):
        q_arm = random_q_arm(arm7, rng)
        q_hand = hand.joint_values("balanced", float(rng.uniform()))
        q = arm7.q_full(q_arm, q_hand)
        for k, name in enumerate(arm7.arm_joints + hand.joint_names):
            d.qpos[mj.joint(name).qposadr[0]] = np.concatenate((q_arm, q_hand))[k]
        mujoco.mj_kinematics(mj, d)
        for site in ("palm", "flange"):
            T = arm7.fk(q, site)
            np.testing.assert_allclose(T[:3, 3], d.site(site).xpos, atol=1e-9)
            np.testing.assert_allclose(T[:3, :3], d.site(site).xmat.reshape(3, 3), atol=1e-9)
        np.testing.assert_allclose(arm7.fk_arm(q_arm), arm7.fk(q, "palm"), atol=1e-12)


def test_indices_limits_and_round_trip(arm7: RobotModel) -> None:
    mj = mujoco.MjModel.from_xml_path(str(DATA / "toy_arm.xml"))
    for k, name in enumerate(arm7.arm_joints):
        np.testing.assert_allclose([arm7.arm_lower[k], arm7.arm_upper[k]], mj.joint(name).range)
    rng = np.random.default_rng(1)
    q_arm, q_hand = random_q_arm(arm7, rng), arm7.hand.joint_values("power", 0.3)
    a, h = arm7.split(arm7.q_full(q_arm, q_hand))
    np.testing.assert_array_equal(a, q_arm)
    np.testing.assert_array_equal(h, q_hand)
    assert arm7.within_limits(arm7.q_full(q_arm, q_hand))
    beyond = q_arm.copy()
    beyond[3] = arm7.arm_upper[3] + 0.1
    assert not arm7.within_limits(arm7.q_full(beyond, q_hand))


def test_geometry_groups_and_self_pairs(arm7: RobotModel) -> None:
    names = arm7.geom_names
    assert {names[i] for i in arm7.hand_geom_ids} == {"palm_geom", "f1_geom", "f2_geom"}
    pairs = {frozenset((names[a], names[b])) for a, b in arm7.self_collision_pairs}
    assert frozenset(("link2_geom", "link4_geom")) not in pairs  # adjacent through geometry-less link3
    assert frozenset(("f1_geom", "f2_geom")) not in pairs  # hand vs hand: the hand closing
    assert frozenset(("link4_geom", "palm_geom")) not in pairs  # adjacent through the wrist
    assert frozenset(("pedestal_geom", "base_geom")) not in pairs  # same link
    assert frozenset(("link2_geom", "f1_geom")) in pairs
    assert not arm7.self_collision(arm7.q_full(arm7.home_q_arm))


def test_self_collision_agrees_with_mujoco(arm7: RobotModel) -> None:
    """On random configurations, the checked pairs collide exactly when MuJoCo finds them penetrating."""
    mj = mujoco.MjModel.from_xml_path(str(DATA / "toy_arm.xml"))
    d = mujoco.MjData(mj)
    names = arm7.geom_names
    checked = {frozenset((names[a], names[b])) for a, b in arm7.self_collision_pairs}
    rng = np.random.default_rng(2)
    n_colliding = 0
    for _ in range(200):
        q_arm = random_q_arm(arm7, rng)
        q_hand = arm7.hand.joint_values("power", 0.0)
        for name, v in zip(arm7.arm_joints + arm7.hand.joint_names, np.concatenate((q_arm, q_hand))):
            d.qpos[mj.joint(name).qposadr[0]] = v
        mujoco.mj_forward(mj, d)
        mj_pairs, borderline = set(), set()
        for c in d.contact[: d.ncon]:
            pair = frozenset((mj.geom(c.geom1).name, mj.geom(c.geom2).name))
            if pair in checked:
                (mj_pairs if c.dist < -1e-3 else borderline).add(pair)
        report = arm7.collision_report(arm7.q_full(q_arm, q_hand), None)
        ours = {frozenset(p) for p in report.self_pairs}
        assert mj_pairs <= ours
        assert ours - mj_pairs <= borderline
        n_colliding += bool(ours)
    assert n_colliding > 5  # the sample did exercise self-collision


def test_obstacle_collision_by_group(arm7: RobotModel) -> None:
    q = arm7.q_full(arm7.home_q_arm)
    T = arm7.fk(q, "palm")
    rng = np.random.default_rng(3)
    # a cloud in front of the palm, where the open fingers are
    around_fingers = T[:3, 3] + T[:3, 2] * 0.05 + rng.normal(0, 0.01, (200, 3))
    report = arm7.collision_report(q, obstacle_from_points(around_fingers, 0.01))
    assert report.hand and not report.arm and not report.self_pairs
    assert arm7.hand_in_collision(q, obstacle_from_points(around_fingers))
    assert not arm7.arm_in_collision(q, obstacle_from_points(around_fingers))
    # a cloud around the upper arm only
    p_elbow = arm7.fk(q, "link3")[:3, 3]
    around_arm = p_elbow + rng.normal(0, 0.01, (200, 3))
    assert arm7.arm_in_collision(q, obstacle_from_points(around_arm))
    assert not arm7.hand_in_collision(q, obstacle_from_points(around_arm))
    far = obstacle_from_points(np.array([[3.0, 3.0, 0.0]]))
    assert not arm7.in_collision(q, far)
    assert not arm7.in_collision(q, None)


def test_standoff_lets_the_palm_touch_a_surface(arm7: RobotModel) -> None:
    """A surface through the palm origin, normal to out: the palm touches it; backed off by the standoff it
    does not, while the fingers (which pass through the plane) still do."""
    q = arm7.q_full(arm7.home_q_arm, arm7.hand.joint_values("power", 0.0))
    T = arm7.fk(q, "palm")
    rng = np.random.default_rng(4)
    u = rng.uniform(-0.06, 0.06, (400, 2))
    obstacle = obstacle_from_points(T[:3, 3] + u[:, :1] * T[:3, 0] + u[:, 1:] * T[:3, 1], 0.01)
    assert "palm_geom" in arm7.collision_report(q, obstacle).hand
    backed_off = arm7.collision_report(q, obstacle, standoff=0.015).hand
    assert "palm_geom" not in backed_off and "f1_geom" in backed_off


def test_clone_has_its_own_data(arm7: RobotModel) -> None:
    other = arm7.clone()
    rng = np.random.default_rng(5)
    qa, qb = arm7.q_full(random_q_arm(arm7, rng)), arm7.q_full(random_q_arm(arm7, rng))
    Ta = arm7.fk(qa)
    Tb = other.fk(qb)
    np.testing.assert_allclose(arm7.fk(qa), Ta)
    assert not np.allclose(Ta, Tb)
    assert other.data is not arm7.data


def _check_solution(model: RobotModel, q: np.ndarray, p: np.ndarray, out: np.ndarray | None) -> None:
    T = model.fk_arm(q)
    assert np.linalg.norm(T[:3, 3] - p) <= 1e-3
    if out is not None:
        assert np.degrees(np.arccos(np.clip(T[:3, 2] @ out, -1, 1))) <= 1.0
    assert np.all(q >= model.arm_lower) and np.all(q <= model.arm_upper)


def test_ik_reaches_fk_targets_within_tolerance(arm7: RobotModel) -> None:
    rng = np.random.default_rng(6)
    solved = 0
    for _ in range(15):
        T = arm7.fk_arm(random_q_arm(arm7, rng))
        p, out = T[:3, 3], T[:3, 2]
        sols = solve_ik(arm7, p, out, arm7.home_q_arm, IKConfig(max_solutions=1, n_random_seeds=8))
        for q in sols:
            _check_solution(arm7, q, p, out)
        solved += bool(sols)
    assert solved >= 13


def test_ik_returns_distinct_solutions(arm7: RobotModel) -> None:
    p, out = np.array([0.6, 0.1, 0.85]), np.array([0.0, 0.0, -1.0])
    cfg = IKConfig(max_solutions=4, n_random_seeds=10, distinct_distance=0.3)
    sols = solve_ik(arm7, p, out, arm7.home_q_arm, cfg)
    assert len(sols) >= 2
    for i, a in enumerate(sols):
        _check_solution(arm7, a, p, out)
        for b in sols[i + 1:]:
            assert np.linalg.norm(a - b) > 0.3


def test_ik_position_only_and_locked_roll(arm7: RobotModel) -> None:
    p = np.array([0.5, -0.2, 0.9])
    (q,) = solve_ik(arm7, p, None, arm7.home_q_arm, IKConfig(max_solutions=1))
    _check_solution(arm7, q, p, None)
    out = np.array([1.0, 0.0, -1.0]) / np.sqrt(2)
    sols = solve_ik(arm7, p, out, arm7.home_q_arm, IKConfig(max_solutions=1), locked={6: 1.0})
    assert sols and sols[0][6] == 1.0
    _check_solution(arm7, sols[0], p, out)


def test_ik_out_of_reach_returns_empty(arm7: RobotModel) -> None:
    assert solve_ik(arm7, np.array([2.0, 0.0, 0.8]), np.array([1.0, 0, 0]), arm7.home_q_arm) == []


def test_five_joint_arm_reaches_point_and_direction(arm5: RobotModel) -> None:
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(10):
        T = arm5.fk_arm(random_q_arm(arm5, rng))
        p, out = T[:3, 3], T[:3, 2]
        sols = solve_ik(arm5, p, out, arm5.home_q_arm, IKConfig(max_solutions=1, n_random_seeds=10))
        for q in sols:
            _check_solution(arm5, q, p, out)
        solved += bool(sols)
    assert solved >= 8


def test_invalid_inputs_are_refused(arm7: RobotModel) -> None:
    with pytest.raises(RobotModelError, match="not in the model"):
        RobotModel.from_mjcf(DATA / "toy_arm.xml", toy_hand(), ["j1", "j2", "j3", "j4", "nope"])
    with pytest.raises(RobotModelError, match=">= 5 joints"):
        RobotModel.from_mjcf(DATA / "toy_arm.xml", toy_hand(), ["j1", "j2", "j3", "j4"])
    with pytest.raises(RobotModelError, match="does not exist"):
        RobotModel.from_mjcf(DATA / "missing.xml", toy_hand(), ["j1"] * 5)
    with pytest.raises(RobotModelError, match="q_arm needs shape"):
        arm7.q_full(np.zeros(3))
    with pytest.raises(RobotModelError, match="target_out"):
        solve_ik(arm7, np.zeros(3), np.zeros(3))
    with pytest.raises(RobotModelError, match="outside its limits"):
        solve_ik(arm7, np.zeros(3), None, locked={6: 10.0})
    with pytest.raises(RobotModelError, match="resolution"):
        obstacle_from_points(np.zeros((3, 3)), 0.0)
    with pytest.raises(RobotModelError, match="IKConfig.max_iterations"):
        IKConfig(max_iterations=0)


def test_from_mjcf_text(arm7: RobotModel) -> None:
    text = (DATA / "toy_arm.xml").read_text()
    model = RobotModel.from_mjcf(text, toy_hand(), list(arm7.arm_joints), HOME7)
    q = arm7.q_full(arm7.home_q_arm)
    np.testing.assert_allclose(model.fk(q), arm7.fk(q))


@pytest.fixture(scope="module")
def stair2() -> RobotModel:
    from stairgrasp.adapters.stair2.robot import STAIR2

    return RobotModel.from_mjcf(STAIR2.mjcf_path, STAIR2.hand, STAIR2.arm_joints, STAIR2.home_q)


def test_stair2_fk_matches_mujoco_and_roll_keeps_the_palm(stair2: RobotModel) -> None:
    from stairgrasp.adapters.stair2.robot import MJCF_PATH

    mj = mujoco.MjModel.from_xml_path(str(MJCF_PATH))
    d = mujoco.MjData(mj)
    rng = np.random.default_rng(8)
    for _ in range(10):
        q_arm, q_hand = random_q_arm(stair2, rng), stair2.hand.joint_values("balanced", float(rng.uniform()))
        for name, v in zip(stair2.arm_joints + stair2.hand.joint_names, np.concatenate((q_arm, q_hand))):
            d.qpos[mj.joint(name).qposadr[0]] = v
        mujoco.mj_kinematics(mj, d)
        T = stair2.fk(stair2.q_full(q_arm, q_hand), "palm")
        np.testing.assert_allclose(T[:3, 3], d.site("palm").xpos, atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], d.site("palm").xmat.reshape(3, 3), atol=1e-9)
        rolled = q_arm.copy()
        rolled[stair2.roll_joint_index] = rng.uniform(-3.0, 3.0)
        T_rolled = stair2.fk_arm(rolled)
        np.testing.assert_allclose(T_rolled[:3, 3], T[:3, 3], atol=1e-9)  # the wrist roll turns about out
        np.testing.assert_allclose(T_rolled[:3, 2], T[:3, 2], atol=1e-9)
    assert 0.0 < stair2.hand_front_extent() < 0.05  # the knuckles stand in front of the palm surface


def test_stair2_ik_reaches_fk_targets(stair2: RobotModel) -> None:
    rng = np.random.default_rng(9)
    solved = 0
    for _ in range(15):
        T = stair2.fk_arm(random_q_arm(stair2, rng))
        sols = solve_ik(stair2, T[:3, 3], T[:3, 2], stair2.home_q_arm, IKConfig(max_solutions=2, n_random_seeds=6))
        for q in sols:
            _check_solution(stair2, q, T[:3, 3], T[:3, 2])
        solved += bool(sols)
    assert solved >= 13


# ------------------------------------------------------------------ voxel pre-classification and batched checks
def _cloud(rng: np.random.Generator) -> np.ndarray:
    """A table top with a box on it, a solid block and a few loose points: faces, edges and isolated cells."""
    table = np.c_[rng.uniform(0.3, 0.9, 5000), rng.uniform(-0.3, 0.3, 5000), np.full(5000, 0.75)]
    box = rng.uniform([0.55, -0.05, 0.75], [0.65, 0.05, 0.90], (4000, 3))
    loose = rng.uniform([0.3, -0.3, 0.75], [0.9, 0.3, 1.1], (60, 3))
    g = (np.arange(4) + 0.5) * 0.01  # every cell of a 4 cm cube
    block = np.stack(np.meshgrid(0.40 + g, -0.20 + g, 0.80 + g, indexing="ij"), -1).reshape(-1, 3)
    return np.vstack((table, box, loose, block))


def test_voxel_grid_holds_exactly_the_octree_cells() -> None:
    from stairgrasp.services.robot_model.voxels import VoxelGrid

    rng = np.random.default_rng(30)
    obstacle = obstacle_from_points(_cloud(rng), 0.01)
    grid = VoxelGrid.from_obstacle(obstacle)
    boxes = np.asarray(obstacle.collisionGeometry().toBoxes())
    assert int(grid.occupied.sum()) == int(np.rint(np.sum((boxes[:, 3] / 0.01) ** 3)))
    assert np.all(grid.occupied_at(boxes[:, :3]))  # every node's centre is in an occupied cell
    assert not grid.occupied_at(np.array([[0.6, 0.0, 1.5], [5.0, 5.0, 5.0]])).any()
    assert VoxelGrid.from_obstacle(coal.Box(1.0, 1.0, 1.0)) is None  # not an octree: the caller asks coal


def test_shape_verdicts_never_contradict_coal() -> None:
    from stairgrasp.services.robot_model.voxels import FREE, HIT, ShapeTable, VoxelGrid

    rng = np.random.default_rng(31)
    obstacle = obstacle_from_points(_cloud(rng), 0.01)
    grid = VoxelGrid.from_obstacle(obstacle)
    shapes = [coal.Box(0.11, 0.089, 0.08), coal.Capsule(0.0115, 0.047), coal.Sphere(0.04), coal.Cylinder(0.04, 0.05)]
    table = ShapeTable(shapes, spacing=0.01)
    n = 3000
    ids = rng.integers(0, len(shapes), n)
    R = np.array([pin.Quaternion(*q / np.linalg.norm(q)).toRotationMatrix() for q in rng.normal(size=(n, 4))])
    t = rng.uniform([0.45, -0.15, 0.68], [0.75, 0.15, 0.98], (n, 3))
    verdict = table.classify(grid, ids, R, t)
    request, result = coal.CollisionRequest(), coal.CollisionResult()
    octree, tf = obstacle.collisionGeometry(), obstacle.getTransform()
    truth = np.empty(n, dtype=bool)
    for m in range(n):
        result.clear()
        truth[m] = coal.collide(shapes[ids[m]], coal.Transform3s(R[m], t[m]), octree, tf, request, result)
    assert not np.any(truth[verdict == FREE]) and np.all(truth[verdict == HIT])
    assert np.mean(verdict != 2) > 0.6  # most are decided without coal
    assert (verdict == FREE).sum() > 100 and (verdict == HIT).sum() > 100
    # a grid over a region only (a scene too large for a dense grid): still never contradicts coal
    region = VoxelGrid.from_obstacle(obstacle, (np.array([0.5, -0.1, 0.7]), np.array([0.7, 0.1, 0.95])))
    assert not region.complete and region.occupied.sum() < grid.occupied.sum()
    verdict = table.classify(region, ids, R, t)
    assert not np.any(truth[verdict == FREE]) and np.all(truth[verdict == HIT])
    assert (verdict == FREE).sum() > 10 and (verdict == HIT).sum() > 10


def test_batched_arm_checks_equal_one_at_a_time(stair2: RobotModel) -> None:
    from stairgrasp.services.robot_model.voxels import VoxelGrid

    rng = np.random.default_rng(32)
    obstacle = obstacle_from_points(_cloud(rng), 0.01)
    grid = VoxelGrid.from_obstacle(obstacle)
    Q = np.array([stair2.q_full(random_q_arm(stair2, rng)) for _ in range(300)])
    for ids, with_self in ((None, True), (list(stair2.arm_geom_ids[:-1]), False)):
        expected = np.array([stair2.arm_in_collision(q, obstacle, ids, with_self) for q in Q])
        np.testing.assert_array_equal(stair2.arm_collisions(Q, obstacle, grid, ids, with_self), expected)
        np.testing.assert_array_equal(stair2.arm_collisions(Q, obstacle, None, ids, with_self), expected)
        assert 0 < expected.sum() < len(Q)
    no_scene = np.array([stair2.self_collision(q) and stair2.arm_in_collision(q, None) for q in Q])
    assert no_scene.any()  # random configurations do fold the arm into itself


def test_batched_hand_self_collision_equals_one_at_a_time(stair2: RobotModel) -> None:
    rng = np.random.default_rng(33)
    hand = stair2.hand
    base = [random_q_arm(stair2, rng) for _ in range(150)]
    q_arms, q_hands = [], []
    for q in base:  # several rolls of each arm configuration, as search asks
        for roll in rng.uniform(-3.0, 3.0, 3):
            x = q.copy()
            x[stair2.roll_joint_index] = roll
            q_arms.append(x)
            q_hands.append(hand.joint_values(hand.spread_names[rng.integers(2)], float(rng.uniform())))
    q_arms, q_hands = np.array(q_arms), np.array(q_hands)
    expected = np.array([stair2.hand_self_collision(stair2.q_full(a, h)) for a, h in zip(q_arms, q_hands)])
    assert 0 < expected.sum() < len(expected)
    np.testing.assert_array_equal(stair2.hand_self_collisions(q_arms, q_hands), expected)
    T = np.array([stair2.fk_arm(a) for a in q_arms])
    np.testing.assert_array_equal(stair2.clone().hand_self_collisions(q_arms, q_hands, T), expected)


def test_sphere_screen_of_self_pairs_never_skips_a_colliding_pair(stair2: RobotModel) -> None:
    """``RobotModel._spheres_meet`` (compiled, ``robot_model.self_pairs``): on random configurations, every one
    where pinocchio finds an arm or hand-arm self-collision is screened in, and most free ones are screened out
    (so pinocchio is asked rarely)."""
    rng = np.random.default_rng(34)
    hand = stair2.hand
    Q = np.array([stair2.q_full(random_q_arm(stair2, rng), hand.joint_values(hand.spread_names[rng.integers(2)],
                                                                             float(rng.uniform())))
                  for _ in range(1000)])
    ids = list(range(len(stair2.geom_names)))
    R, t = stair2._placements(Q, ids)
    hits = 0
    for pairs, which in ((stair2._arm_pairs, "arm"), (stair2._hand_pairs, "hand")):
        near = stair2._spheres_meet(R, t, ids, pairs)
        truth = np.array([bool(stair2._update(q) or stair2._self_collides(which)) for q in Q])
        assert np.all(near[truth]), which
        assert np.mean(near[~truth]) < 0.9, which
        hits += int(truth.sum())
    assert hits > 10  # random configurations do fold the arm into itself
