"""The grasp contract: the palm pose a candidate carries (its standoff included) is the pose search checks,
planning's approach ends at and a trial closes the hand at; the approach is guarded; no IK after planning;
the opening clears the object; the standoff is searched, on the wire and in the funnel."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp import protocol as p
from stairgrasp.adapters.stair2 import trials as trials_module
from stairgrasp.adapters.stair2.service import SimAdapter
from stairgrasp.adapters.stair2.trials import Grasp, JointTrajectory, run_trial
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients.simloop import as_grasp, stair2_robot
from stairgrasp.services.convert import candidates_from_wire, candidates_to_wire, funnel_to_wire
from stairgrasp.services.planning import approach_chain
from stairgrasp.services.robot_model import obstacle_from_points
from stairgrasp.services.robot_model.aperture import finger_bounds, object_profile
from stairgrasp.services.search import SearchConfig, expand
from stairgrasp.services.search.openings import HandTable

from test_stair2_trials import BOX, BOX_XY, TABLE_Z, _box_scene, _ik, _top_down, spy_set_hand


def _box_cloud(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The table (label -1) and the test box's top and sides (label 0) as points [m], and their labels."""
    hx, hy, hz = np.asarray(BOX) / 2
    cx, cy = BOX_XY
    top = np.c_[rng.uniform(cx - hx, cx + hx, 400), rng.uniform(cy - hy, cy + hy, 400), np.full(400, TABLE_Z + BOX[2])]
    side = np.c_[np.full(200, cx - hx), rng.uniform(cy - hy, cy + hy, 200), rng.uniform(TABLE_Z, TABLE_Z + BOX[2], 200)]
    tab = np.c_[rng.uniform(0.35, 0.95, 3000), rng.uniform(-0.4, 0.4, 3000), np.full(3000, TABLE_Z)]
    tab = tab[~((np.abs(tab[:, 0] - cx) <= hx) & (np.abs(tab[:, 1] - cy) <= hy))]
    cloud = np.vstack((top, side, tab))
    labels = np.r_[np.zeros(len(top) + len(side), np.int32), np.full(len(tab), -1, np.int32)]
    return cloud, labels


POINTS = np.array([[BOX_XY[0], BOX_XY[1], TABLE_Z + BOX[2]], [BOX_XY[0], BOX_XY[1] + 0.03, TABLE_Z + BOX[2]]])


@pytest.fixture(scope="module")
def box_search():
    robot = stair2_robot()
    cloud, labels = _box_cloud(np.random.default_rng(3))
    cfg = SearchConfig(pitch_deg=(60.0, 90.0))
    result = expand(POINTS, obstacle_from_points(cloud, 0.01), robot.model, cfg, segment_ids=np.zeros(2, np.int32),
                    cloud=cloud, labels=labels)
    return robot, cloud, labels, cfg, result


def test_search_checks_the_close_pose_over_the_standoff_grid(box_search) -> None:
    robot, _, _, cfg, r = box_search
    model = robot.model
    assert r.candidates, r.funnel
    grid = cfg.standoffs(model.hand_front_extent())
    assert grid[0] == pytest.approx(model.hand_front_extent()) and len(grid) == len(cfg.standoff_gaps) == 4
    for c in r.candidates:
        T = model.fk(model.q_full(c.q_arm, c.q_hand), model.palm_frame_id)
        np.testing.assert_allclose(T, c.T_world_palm, atol=1e-9)  # the pose the hand closes at
        assert min(abs(grid - c.standoff)) < 1e-9
    assert {round(c.standoff, 6) for c in r.candidates} > {round(float(grid[-1]), 6)}  # several standoffs kept
    f = r.funnel
    assert f.standoffs == len(grid) * (f.directions - f.outside_approach_cone)
    wire = funnel_to_wire(f, len(model.hand.spread_names))
    stage = {s.name: s for s in wire.stages}["standoffs"]
    assert stage.count_in == f.standoffs and stage.reasons["ik_failed"] == f.ik_failed
    assert "too_wide" in {s.name: s for s in wire.stages}["hand"].reasons


def test_the_opening_clears_the_box_and_is_not_flat(box_search) -> None:
    robot, cloud, labels, cfg, r = box_search
    model, hand = robot.model, robot.model.hand
    openings = np.array([c.opening for c in r.candidates])
    assert (openings > 0.0).mean() > 0.5, np.unique(openings, return_counts=True)  # flat fingers are no default
    box = cloud[labels == 0]
    step = int(np.ceil(len(box) / cfg.max_object_points))  # the search's even subsample of the target's points
    steps = list(hand.opening_steps)
    table = HandTable.of(model, hand.spread_names, hand.opening_steps)
    for c in r.candidates[:: max(1, len(r.candidates) // 50)]:
        o = steps.index(c.opening)
        target = np.vstack((box[::step], POINTS[c.point_index][None, :]))
        # the profile rule: in every depth bin a distal link occupies, the link lies outside the box's points
        # at that depth and in front of it (aperture.clearing_starts), and the links do not cross the palm axis
        seen = np.maximum.accumulate(object_profile(target, c.T_world_palm[None], table.edges,
                                                    hand.grasp_sphere.radius)[0], axis=0)
        assert np.all(table.profiles[c.spread][o] >= seen + cfg.aperture_clearance - 1e-9)
        assert np.all(finger_bounds(model, c.spread, c.opening) >= cfg.aperture_clearance - 1e-9)


def test_standoff_travels_on_the_wire(box_search) -> None:
    robot, _, _, _, r = box_search
    cands = r.candidates[:20]
    wire = candidates_to_wire("stair2", robot.model, cands)
    again = p.decode(p.encode(wire), p.Candidates).message
    back = candidates_from_wire(again, robot.model.n_arm)
    np.testing.assert_allclose([c.standoff for c in back], [c.standoff for c in cands], atol=1e-6)
    bad = wire.model_dump()
    bad["standoff"] = np.full(len(cands), -0.01, np.float32)
    with pytest.raises(ValueError, match="standoff"):
        p.Candidates.model_validate(bad)


def _candidate_grasp(world: SimWorld, robot) -> Grasp:
    """A top-down grasp over the test box with the palm 4 cm above its top, and the planner's approach."""
    T = _top_down(np.array([BOX_XY[0], BOX_XY[1], TABLE_Z + BOX[2] + 0.04]))
    q = _ik(world.model, T, np.array([0.0, 0.8, 0.0, 1.6, 0.0, 0.7, 0.0]))
    chain = approach_chain(robot.model, q)
    assert chain is not None
    return Grasp(q, "power", 0.4, approach=chain)


def test_the_hand_closes_at_the_checked_pose_when_nothing_is_touched() -> None:
    robot = stair2_robot()
    with SimWorld.from_scene(_box_scene(), seed=0) as world:
        grasp = _candidate_grasp(world, robot)
        T_checked = robot.model.fk_arm(grasp.q_arm)
        world.remove_objects(list(world.object_names))  # nothing in the way
        r = run_trial(world, grasp, fast=True)
    assert r.approach_contact is None
    assert np.linalg.norm(r.T_world_palm_close[:3, 3] - T_checked[:3, 3]) <= 0.002
    assert r.approach_shortfall <= 0.002


def test_the_guarded_approach_stops_at_the_first_palm_contact() -> None:
    robot = stair2_robot()
    with SimWorld.from_scene(_box_scene(), seed=0) as world:
        # the close pose 3 cm inside the box: the knuckles meet its top on the way
        T = _top_down(np.array([BOX_XY[0], BOX_XY[1], TABLE_Z + BOX[2] - 0.03]))
        q = _ik(world.model, T, np.array([0.0, 0.8, 0.0, 1.6, 0.0, 0.7, 0.0]))
        grasp = Grasp(q, "power", 0.4, approach=approach_chain(robot.model, q))
        r = run_trial(world, grasp, fast=True)
    assert r.approach_contact is not None
    assert r.approach_shortfall >= 0.02  # stopped short: about 3 cm + the knuckles' 2.4 cm


def test_execute_drives_the_given_waypoints_and_solves_no_ik(monkeypatch) -> None:
    robot = stair2_robot()
    adapter = SimAdapter(scene="table_box", seed=0)
    try:
        world = adapter.world
        grasp = _candidate_grasp(world, robot)
        transit = JointTrajectory.straight(world.q_arm(), grasp.approach[0], speed=1.0)
        times = np.r_[transit.times, transit.times[-1] + 0.05 * np.arange(1, len(grasp.approach) + 1)]
        arm = np.vstack((transit.q, grasp.approach))
        q = np.hstack((arm, np.tile(grasp.q_hand, (len(arm), 1))))
        traj = p.Trajectory(joint_names=list(adapter.entry.arm_joints) + list(adapter.entry.hand.joint_names),
                            positions=q, times=times)

        def no_ik(*args, **kwargs):
            raise AssertionError("IK solved after planning")

        monkeypatch.setattr(trials_module.ArmKinematics, "solve", no_ik)
        monkeypatch.setattr(trials_module, "_solve_approach", no_ik)
        request = p.ExecuteRequest(trajectory=traj, approach_at=len(transit.q) - 1, close_at=len(arm) - 1,
                                   spread="power", opening=0.4)
        report = adapter.execute(request, _NoCtx())
        assert report.executed
    finally:
        adapter.close()


def test_a_candidate_trial_gets_the_planners_approach() -> None:
    robot = stair2_robot()
    with SimWorld.from_scene(_box_scene(), seed=0) as world:
        g = _candidate_grasp(world, robot)

        class C:
            q_arm, spread, opening = g.q_arm, "power", 0.4

        grasp = as_grasp(C())
    np.testing.assert_allclose(grasp.approach, approach_chain(robot.model, g.q_arm))


class _NoLog:
    enabled = False

    def points(self, *a, **k) -> None:
        pass


class _NoCtx:
    log = _NoLog()


def test_execute_pre_shapes_where_the_trajectory_does(monkeypatch) -> None:
    """A trajectory whose hand keeps its start shape through the transit and takes the preshape at the
    pre-grasp (the planner's ``preshape_at_pregrasp``) is executed so: the hand at the start shape first, at the
    preshape once the arm is at the pre-grasp; one pre-shaped from the start gets the preshape at once."""
    robot = stair2_robot()
    adapter = SimAdapter(scene="table_box", seed=0)
    try:
        world = adapter.world
        grasp = _candidate_grasp(world, robot)
        start_hand = np.asarray(world.state()[7:], np.float64)
        transit = JointTrajectory.straight(world.q_arm(), grasp.approach[0], speed=1.0)
        times = np.r_[transit.times, transit.times[-1] + 0.05 * np.arange(1, len(grasp.approach) + 2)]
        arm = np.vstack((transit.q, grasp.approach[:1], grasp.approach))  # the pre-grasp twice: the hand moves there
        names = list(adapter.entry.arm_joints) + list(adapter.entry.hand.joint_names)
        placed = spy_set_hand(monkeypatch, world)
        for late in (True, False):
            hand = np.tile(grasp.q_hand, (len(arm), 1))
            if late:
                hand[: len(transit.q)] = start_hand
            traj = p.Trajectory(joint_names=names, positions=np.hstack((arm, hand)), times=times)
            request = p.ExecuteRequest(trajectory=traj, approach_at=len(transit.q), close_at=len(arm) - 1,
                                       spread="power", opening=0.4)
            placed.clear()
            world.reset(seed=0)
            assert adapter.execute(request, _NoCtx()).executed
            if late:
                np.testing.assert_allclose(placed[0][0], start_hand, atol=1e-12)
                np.testing.assert_allclose(placed[1][0], grasp.q_hand, atol=1e-12)
                assert np.abs(placed[1][1] - grasp.approach[0]).max() < 0.05  # at the pre-grasp
            else:
                np.testing.assert_allclose(placed[0][0], grasp.q_hand, atol=1e-12)
                assert not any(np.allclose(q, start_hand) for q, _ in placed[:2])
    finally:
        adapter.close()
