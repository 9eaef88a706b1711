"""Grasp trials in the simulated STAIR 2 world (real MuJoCo: the WAM + BarrettHand of robot.xml)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from stairgrasp.adapters.stair2.robot import BARRETT_HAND
from stairgrasp.adapters.stair2.scene import scene_from_dict
from stairgrasp.adapters.stair2.trials import (
    Grasp,
    JointTrajectory,
    TrialConfig,
    TrialError,
    run_trial,
)
from stairgrasp.adapters.stair2.world import SimWorld, WorldError

BOX = (0.06, 0.10, 0.12)  # x (narrow, the closing direction below), y, z [m]
BOX_XY = (0.60, 0.0)
TABLE_Z = 0.75


def _box_scene():
    return scene_from_dict({
        "name": "one_box",
        "table": {"height": TABLE_Z},
        "objects": [{"name": "block", "shape": {"type": "box", "size": list(BOX)}, "density": 600,
                     "friction": 0.8, "pose": {"x": BOX_XY[0], "y": BOX_XY[1], "yaw": 0.0}}],
    })


def _top_down(p_world: np.ndarray) -> np.ndarray:
    """Palm pose looking straight down (out = -z), closing along world x (the box's narrow side)."""
    T = np.eye(4)
    x, z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = p_world
    return T


def _ik(model: mujoco.MjModel, T_target: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Test helper: damped least-squares IK of the palm site over j1..j7 (MuJoCo site Jacobian)."""
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "palm")
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"j{i}") for i in range(1, 8)]
    qadr, dadr = model.jnt_qposadr[jids], model.jnt_dofadr[jids]
    lo, hi = model.jnt_range[jids].T
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    q = q0.astype(float).copy()
    for _ in range(500):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        R = data.site_xmat[site].reshape(3, 3)
        e = np.concatenate([T_target[:3, 3] - data.site_xpos[site],
                            0.5 * sum(np.cross(R[:, i], T_target[:3, i]) for i in range(3))])
        if np.linalg.norm(e) < 1e-6:
            return q
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        J = np.vstack([jacp[:, dadr], jacr[:, dadr]])
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e), lo, hi)
    raise AssertionError("test IK did not converge")


@pytest.fixture(scope="module")
def world():
    with SimWorld.from_scene(_box_scene(), seed=0) as w:
        yield w


def _grasp_q(world: SimWorld, dx: float = 0.0, dy: float = 0.0) -> np.ndarray:
    # palm 2 cm above the box top, centred over it (or shifted dx along the closing direction, dy across it)
    p = np.array([BOX_XY[0] + dx, BOX_XY[1] + dy, TABLE_Z + BOX[2] + 0.02])
    return _ik(world.model, _top_down(p), np.array([0.0, 0.8, 0.0, 1.6, 0.0, 0.7, 0.0]))


def test_top_down_grasp_across_the_narrow_side_is_held_fast_and_full(world: SimWorld) -> None:
    grasp = Grasp(_grasp_q(world), spread="power", opening=0.5)
    results = {}
    for fast in (True, False):
        world.reset(seed=0)
        results[fast] = run_trial(world, grasp, fast=fast)
        z = world.object_lowest_z()[0] - world.table_top_z
        assert z > 0.08  # still up in the hand at the end
    for r in results.values():
        assert r.lifted and r.held and r.object == "block" and r.failure is None
        assert r.fingers_in_contact == 3
        assert r.clearance_lift > 0.10 and r.clearance_shake > 0.08  # lifted 15 cm, some slip allowed
    # the full mode drives the arm from home and holds 2 s: it simulates longer than the fast one
    assert results[False].sim_time > results[True].sim_time + 2.0
    assert results[True].mode == "fast" and results[False].mode == "full"


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_same_hand_five_cm_beside_the_box_is_not_held(world: SimWorld, side: float) -> None:
    # beside: the hand's centre 5 cm beyond the box's side face, across the closing direction, so the fingers
    # close on air. (An offset along the closing direction is not "beside": the nearer finger pushes the box
    # towards the farther one, seed 000 section 5.3.2, and the grasp may well hold.)
    world.reset(seed=0)
    dy = side * (BOX[1] / 2 + 0.05)
    r = run_trial(world, Grasp(_grasp_q(world, dy=dy), spread="power", opening=0.5), fast=True)
    assert not r.lifted and not r.held and r.failure in ("close", "lift")
    assert world.object_lowest_z()[0] - world.table_top_z < 0.01  # the box is back on (or still on) the table


def test_fast_mode_starts_at_the_pregrasp_and_approaches_along_out(world: SimWorld) -> None:
    q = _grasp_q(world)
    world.reset(seed=0)
    box_before = world.object_positions()[0].copy()
    cfg = TrialConfig(lift_height=1e-3, max_lift_height=1e-3, fast_hold_s=0.0, shake_s=0.0, close_timeout_s=0.02)
    r = run_trial(world, Grasp(q, "power", 0.5), config=cfg, fast=True)
    # the palm started 10 cm above the grasp (back along out = -z), came straight down, ended at the grasp
    grasp_p = np.array([BOX_XY[0], BOX_XY[1], TABLE_Z + BOX[2] + 0.02])
    path = r.palm_path[:, 1:]
    assert r.palm_path[0, 0] == 0.0
    assert np.linalg.norm(path[0] - (grasp_p + [0, 0, 0.10])) < 2e-3
    assert np.abs(path[:, :2] - grasp_p[:2]).max() < 5e-3  # straight along out
    z = path[r.palm_path[:, 0] <= cfg.approach_distance / cfg.approach_speed, 2]
    assert np.max(z - np.minimum.accumulate(z)) < 1e-3  # descending all the way in (servo ripple < 1 mm)
    assert np.linalg.norm(path[-1] - grasp_p) < 0.01
    assert np.linalg.norm(world.object_positions()[0] - box_before) < 0.005  # the box was not knocked


def test_unreachable_pregrasp_fails_without_simulating(world: SimWorld) -> None:
    world.reset(seed=0)
    t0 = world.data.time
    r = run_trial(world, Grasp(_grasp_q(world), "power", 0.5), config=TrialConfig(approach_distance=1.5))
    assert r.failure == "pregrasp" and not r.lifted and world.data.time == t0


def test_inputs_are_validated(world: SimWorld) -> None:
    with pytest.raises(TrialError, match="7 finite joint angles"):
        Grasp(np.zeros(6))
    with pytest.raises(TrialError, match="unknown spread"):
        Grasp(np.zeros(7), spread="pinch")
    with pytest.raises(TrialError, match="opening must be in"):
        Grasp(np.zeros(7), opening=1.5)
    with pytest.raises(TrialError, match="increase strictly"):
        JointTrajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 7)))
    world.reset(seed=0)
    q = _grasp_q(world)
    fast = JointTrajectory(np.array([0.0, 0.1]), np.stack([world.q_arm(), q]))
    with pytest.raises(TrialError, match="rad/s; the limit is 2.0"):
        run_trial(world, Grasp(q), fast=False, trajectory=fast)
    elsewhere = JointTrajectory(np.array([0.0, 5.0]), np.stack([q, q]))
    with pytest.raises(TrialError, match="must start at the arm's current configuration"):
        run_trial(world, Grasp(q), fast=False, trajectory=elsewhere)
    with pytest.raises(TrialError, match="TrialConfig.lift_s must be positive"):
        TrialConfig(lift_s=0.0)


def test_joint_trajectory_interpolates_and_holds_at_the_ends() -> None:
    q = np.stack([np.zeros(7), np.full(7, 1.0), np.full(7, 0.5)])
    traj = JointTrajectory(np.array([0.0, 1.0, 3.0]), q)
    assert np.allclose(traj.sample(0.5), 0.5) and np.allclose(traj.sample(2.0), 0.75)
    assert np.allclose(traj.sample(-1.0), 0.0) and np.allclose(traj.sample(9.0), 0.5)


def test_world_with_the_robot_state_limits_and_self_filter(world: SimWorld) -> None:
    world.reset(seed=0)
    assert world.state().shape == (7 + len(BARRETT_HAND.joint_names),)
    assert world.hand_geoms.sum() >= 9 and not np.any(world.hand_geoms & world.object_geoms)
    with pytest.raises(WorldError, match="outside the joint limits at \\['j4'\\]"):
        world.set_arm(np.array([0.0, 0.0, 0.0, 3.5, 0.0, 0.0, 0.0]))
    # put the arm up into the camera's view: its pixels are dropped, the table behind it is occluded
    world.set_arm(np.array([0.0, 0.9, 0.0, 1.2, 0.0, 0.5, 0.0]))
    _, geomid, _ = world.camera.cast(world.data)
    frame = world.capture()
    robot_px = world.robot_geoms[np.where(geomid >= 0, geomid, 0)] & (geomid >= 0)
    assert robot_px.sum() > 200
    assert np.all(frame.depth[robot_px] == 0)
    # the camera looks down at the table from above and behind the arm
    p = frame.points_world()
    on_table = np.abs(p[:, 2] - world.table_top_z) < 0.015
    assert on_table.mean() > 0.5
    assert world.T_world_camera[2, 3] > world.table_top_z + 0.5 and world.T_world_camera[0, 3] < 0
    assert math.degrees(math.asin(-world.T_world_camera[2, 2])) == pytest.approx(45.0)


def test_trials_are_deterministic_and_the_physics_honest(world: SimWorld) -> None:
    q = _grasp_q(world)
    paths = []
    for _ in range(2):
        world.reset(seed=3)
        paths.append(run_trial(world, Grasp(q, "power", 0.5), fast=True).palm_path)
    assert np.array_equal(paths[0], paths[1])
    m = world.model
    assert np.allclose(m.opt.gravity, [0.0, 0.0, -9.81])
    assert np.all(m.geom_friction[:, 0] <= 1.0)


def spy_set_hand(monkeypatch, world: SimWorld) -> list[tuple[np.ndarray, np.ndarray]]:
    """Test helper: every kinematic hand placement of the trials (``trials.set_hand``) from now on, as (hand
    joints, the arm's joints then), in order; the placements still happen."""
    import stairgrasp.adapters.stair2.trials as trials

    placed: list[tuple[np.ndarray, np.ndarray]] = []
    real = trials.set_hand

    def spy(m, d, q, *a, **k):
        placed.append((np.asarray(q).copy(), world.q_arm().copy()))
        return real(m, d, q, *a, **k)

    monkeypatch.setattr(trials, "set_hand", spy)
    return placed


def test_a_plan_that_pre_shapes_at_the_pre_grasp_keeps_the_start_hand_through_the_transit(world: SimWorld,
                                                                                            monkeypatch) -> None:
    """``transit_hand`` (the adapter's reading of a plan that pre-shapes at the pre-grasp): the hand is placed
    at it for the transit and at the grasp's preshape only once the arm is at the pre-grasp; the grasp holds as
    with the preshape from the start. A malformed one is refused."""
    import stairgrasp.adapters.stair2.trials as trials

    grasp = Grasp(_grasp_q(world), spread="balanced", opening=0.3)
    world.reset(seed=0)
    start = world.q_arm()
    kin = trials.ArmKinematics(world, TrialConfig().damping)
    q_pre = trials._solve_approach(kin, grasp.q_arm, kin.palm_pose(grasp.q_arm), TrialConfig().approach_distance)[0][0]
    path = JointTrajectory.straight(start, q_pre)
    placed = spy_set_hand(monkeypatch, world)
    open_power = BARRETT_HAND.joint_values("power", 0.0)
    r = run_trial(world, grasp, fast=False, trajectory=path, transit_hand=open_power)
    assert r.held
    np.testing.assert_allclose(placed[0][0], open_power)
    np.testing.assert_allclose(placed[0][1], start, atol=1e-9)
    np.testing.assert_allclose(placed[1][0], grasp.q_hand)
    assert np.abs(placed[1][1] - q_pre).max() < 0.05 and np.abs(placed[1][1] - start).max() > 0.3
    placed.clear()
    world.reset(seed=0)
    assert run_trial(world, grasp, fast=False, trajectory=JointTrajectory.straight(world.q_arm(), q_pre)).held
    assert len(placed) == 1 and np.allclose(placed[0][0], grasp.q_hand)  # without it: the preshape at the start
    world.reset(seed=0)
    with pytest.raises(TrialError, match="transit_hand"):
        run_trial(world, grasp, fast=False, trajectory=JointTrajectory.straight(world.q_arm(), q_pre),
                  transit_hand=np.zeros(3))
