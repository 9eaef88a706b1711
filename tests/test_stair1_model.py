"""The STAIR 1 description (Katana 6M180-like arm + parallel-plate gripper): MJCF in MuJoCo and pinocchio, the
published numbers, the hand model, the 5-joint closed-form IK and a search on it, the CLI."""

from __future__ import annotations

import argparse
import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from test_search import box_surface
from test_stair2_model import PRIMITIVES, _coal_size, _random_q, _site

from stairgrasp.adapters.registry import get_robot, list_robots
from stairgrasp.adapters.stair1.robot import PARALLEL_GRIPPER, PLATE, STAIR1
from stairgrasp.clients import robot_cli
from stairgrasp.services.robot_model import RobotModel, obstacle_from_points
from stairgrasp.services.robot_model.planar_ik import PlanarWristIK
from stairgrasp.services.search import SearchConfig, approach_direction, azimuth, expand

PATH = str(STAIR1.mjcf_path)
# ../shared/ROBOT_FACTS.md: the Katana 6M180's joint limits [rad] and link lengths [m]
PUBLISHED_LIMITS = [(-3.03, 2.89), (-0.14, 2.17), (-2.22, 2.05), (-2.03, 1.88), (-2.99, 2.87)]
LINKS = (0.190, 0.139, 0.1473)


@pytest.fixture(scope="module")
def katana() -> RobotModel:
    return RobotModel.from_mjcf(STAIR1.mjcf_path.read_text(), STAIR1.hand, STAIR1.arm_joints, STAIR1.ready_q)


def test_registered_and_compiled_the_same_in_mujoco_and_pinocchio(mj, pinm):
    assert "stair1" in list_robots() and get_robot("stair1") is STAIR1
    m, _ = mj
    model, _, geom = pinm
    names = tuple(m.joint(i).name for i in range(m.njnt))
    assert names == STAIR1.joint_names == ("j1", "j2", "j3", "j4", "j5", "finger_left", "finger_right")
    assert tuple(model.names[1:]) == names and model.nq == m.nq == 7
    assert [o.name for o in geom.geometryObjects] == [m.geom(i).name for i in range(m.ngeom)]
    assert all(mujoco.mjtGeom(int(t)) in PRIMITIVES for t in m.geom_type)
    assert m.opt.timestep == pytest.approx(0.002) and np.all(m.geom_friction[:, 0] <= 1.0)


def test_mujoco_and_pinocchio_place_the_sites_and_collision_shapes_the_same(mj, pinm):
    m, d = mj
    model, data, geom = pinm
    gdata = pin.GeometryData(geom)
    for q in _random_q(m, np.random.default_rng(1), 20):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(model, data, q)
        for site in ("flange", "palm", "left_tip", "right_tip"):
            np.testing.assert_allclose(_site(d, site), data.oMf[model.getFrameId(site)].homogeneous, atol=1e-9)
        pin.updateGeometryPlacements(model, data, geom, gdata, q)
        for i, o in enumerate(geom.geometryObjects):
            np.testing.assert_allclose(gdata.oMg[i].translation, d.geom_xpos[i], atol=1e-9, err_msg=o.name)
            np.testing.assert_allclose(gdata.oMg[i].rotation, d.geom_xmat[i].reshape(3, 3), atol=1e-9)
            size = _coal_size(o.geometry)
            np.testing.assert_allclose(size, m.geom_size[i][:len(size)], atol=1e-12, err_msg=o.name)


def test_published_limits_and_link_lengths(mj):
    m, d = mj
    for n, (lo, hi) in enumerate(PUBLISHED_LIMITS):
        assert tuple(m.jnt_range[m.joint(f"j{n + 1}").id]) == pytest.approx((lo, hi), abs=1e-12)
    d.qpos[:] = 0.0
    mujoco.mj_kinematics(m, d)
    # at zero the arm stands straight up: J2 0.2015 m above the pedestal's top, then the three links
    z = [d.xanchor[m.joint(f"j{k}").id][2] for k in (2, 3, 4)] + [_site(d, "flange")[2, 3]]
    top = m.geom("pedestal_geom").size[2] * 2
    assert z[0] - top == pytest.approx(0.2015, abs=1e-9)
    np.testing.assert_allclose(np.diff(z), LINKS, atol=1e-9)
    np.testing.assert_allclose(d.xanchor[[m.joint(f"j{k}").id for k in range(1, 6)], :2], 0.0, atol=1e-12)


def test_the_gripper_is_the_hand_model_and_the_mjcf(mj):
    """The plates: 0 .. 40 mm each, gap 80 mm open and 0 closed, 40 x 20 mm faces reaching 40 mm out of the palm,
    20 N a plate; the palm frame's x is the closing direction."""
    m, d = mj
    hand = PARALLEL_GRIPPER
    assert hand.spread_names == ("power",) and hand.joint_names == ("finger_left", "finger_right")
    for name in hand.joint_names:
        assert tuple(m.jnt_range[m.joint(name).id]) == pytest.approx((0.0, PLATE.travel))
        assert tuple(m.jnt_actfrcrange[m.joint(name).id]) == pytest.approx((-PLATE.grip_force, PLATE.grip_force))
    assert tuple(m.actuator("plate_motor").forcerange) == pytest.approx((-PLATE.grip_force, PLATE.grip_force))
    for name in ("plate_left_geom", "plate_right_geom"):
        half = m.geom(name).size
        assert 2 * half == pytest.approx((PLATE.thickness, PLATE.width, PLATE.length))
    for opening, gap in ((0.0, PLATE.max_gap), (0.5, PLATE.max_gap / 2), (1.0, 0.0)):
        d.qpos[:5] = np.array(STAIR1.ready_q)
        d.qpos[5:] = hand.joint_values("power", opening)
        mujoco.mj_kinematics(m, d)
        palm = _site(d, "palm")
        inv = np.linalg.inv(palm)
        faces = []
        for name in ("plate_left_geom", "plate_right_geom"):
            c = (inv @ np.r_[d.geom_xpos[m.geom(name).id], 1.0])[:3]
            faces.append(c)
            assert c[2] + m.geom(name).size[2] == pytest.approx(hand.fingertip_extension(opening))
        left, right = faces
        assert left[0] < 0 < right[0] or opening == 1.0
        assert (right[0] - m.geom("plate_right_geom").size[0]) - (left[0] + m.geom("plate_left_geom").size[0]) \
            == pytest.approx(gap, abs=1e-12)


def test_the_closed_form_ik_solves_what_the_arm_reaches_and_says_what_it_cannot(katana):
    ik = katana.closed_form_ik
    assert isinstance(ik, PlanarWristIK)
    rng = np.random.default_rng(3)
    q = rng.uniform(katana.arm_lower, katana.arm_upper, (200, 5))
    T = ik.palm_poses(q)
    for x, Tx in zip(q[:5], T[:5]):
        np.testing.assert_allclose(Tx, katana.fk_arm(x), atol=1e-12)
    assert np.all(ik.reachable(T[:, :3, 3], T[:, :3, 2]))
    # from far seeds: a solution, at the target
    sol, ok = ik.solve(T[:, :3, 3], T[:, :3, 2], np.tile(katana.home_q_arm, (200, 1)))
    assert ok.all()
    T_sol = ik.palm_poses(sol)
    np.testing.assert_allclose(T_sol[:, :3, 3], T[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(T_sol[:, :3, 2], T[:, :3, 2], atol=1e-9)
    assert np.all((sol >= katana.arm_lower - 1e-12) & (sol <= katana.arm_upper + 1e-12))
    # seeded with the configuration itself: that configuration (the nearest solution)
    same, ok = ik.solve(T[:, :3, 3], T[:, :3, 2], q)
    assert ok.all()
    np.testing.assert_allclose(same, q, atol=1e-8)
    # an out direction off the arm's plane cannot be taken; a palm 2 m away cannot be reached
    p = np.array([[0.30, 0.05, 0.45]])
    az = azimuth(p[0], katana.T_world_base[:3, 3])
    side = approach_direction(np.radians(30.0), np.radians(60.0), az)[None]
    front = approach_direction(0.0, np.radians(60.0), az)[None]
    assert not ik.reachable(p, side)[0] and ik.reachable(p, front)[0]
    assert not ik.solve(p, side, katana.home_q_arm[None])[1][0]
    assert ik.solve(p, front, katana.home_q_arm[None])[1][0]
    assert not ik.solve(p + [2.0, 0.0, 0.0], front, katana.home_q_arm[None])[1][0]


def test_a_search_on_stair1_keeps_feasible_top_grasps_and_counts_the_directions_it_cannot_take(katana):
    """A 4 x 8 x 10 cm box on a table 0.30 m up, 0.25 m in front: top grasps with the plates across the box's
    4 cm side, each inside the limits, free of the scene at the close pose and palm at the grasp point; the
    out directions off the arm's plane are counted apart from IK's other failures."""
    rng = np.random.default_rng(4)
    table_z, centre, size = 0.30, np.array([0.25, 0.0, 0.35]), (0.04, 0.08, 0.10)
    table = np.c_[rng.uniform(0.15, 0.60, 6000), rng.uniform(-0.3, 0.3, 6000), np.full(6000, table_z)]
    table = table[~np.all(np.abs(table[:, :2] - centre[:2]) < 0.05, axis=1)]
    box = box_surface(rng, centre, size)
    cloud = np.vstack((table, box))
    labels = np.r_[np.full(len(table), -1), np.ones(len(box), int)]
    obstacle = obstacle_from_points(cloud, 0.01)
    points = np.array([[0.25, 0.0, 0.40], [0.25, 0.02, 0.40], [0.24, -0.01, 0.40]])
    r = expand(points, obstacle, katana, config=SearchConfig(grid_min_configs=0), segment_ids=np.ones(3, int),
               cloud=cloud, labels=labels)
    f = r.funnel
    assert f.directions == 3 * 22 and f.unreachable_direction == 3 * 18 * 4  # 18 of 22 directions off the plane
    assert f.arm_configs == 12 * (f.standoffs - f.ik_failed - f.unreachable_direction)
    assert f.kept + f.no_free_opening + f.too_wide + f.palm_side_collision == f.arm_configs - f.out_of_limits \
        - f.arm_in_collision
    assert len(r.candidates) >= 6, str(f.as_dict())
    for c in r.candidates:
        q = katana.q_full(c.q_arm, c.q_hand)
        T = katana.fk(q, "palm")
        np.testing.assert_allclose(T, c.T_world_palm, atol=1e-9)
        assert np.linalg.norm(T[:3, 3] + c.standoff * T[:3, 2] - points[c.point_index]) <= 1e-6
        assert T[2, 2] < -0.99  # from above
        assert abs(T[0, 0]) > 0.9  # the plates close across the box's 4 cm side
        assert katana.within_limits(q) and not katana.in_collision(q, obstacle, standoff=r.contact_margin)


def test_cli_covers_stair1(capsys):
    q = np.array([0.2, 0.9, 1.2, 1.0, -0.4])
    assert robot_cli.cmd_fk(argparse.Namespace(robot="stair1", q=",".join(map(str, q)), frame="palm",
                                               json=True)) == 0
    out = json.loads(capsys.readouterr().out)
    model = pin.buildModelFromMJCF(PATH)
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.r_[q, 0.0, 0.0])
    T_base = data.oMf[model.getFrameId("base")].homogeneous
    np.testing.assert_allclose(np.array(out["T_base_frame"]),
                               np.linalg.inv(T_base) @ data.oMf[model.getFrameId("palm")].homogeneous, atol=1e-9)
    assert robot_cli.cmd_describe(argparse.Namespace(robot="stair1", json=True)) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["arm_joints"] == list(STAIR1.arm_joints) and info["hand"]["name"] == PARALLEL_GRIPPER.name
    assert robot_cli.cmd_fk(argparse.Namespace(robot="stair1", q="0,0,0,0,0,0,0", frame="palm", json=True)) == 2
    assert capsys.readouterr().err.startswith("error:")


def test_the_upper_arm_clears_the_base_over_its_whole_range(katana) -> None:
    """Reaching down into a rack takes J2 near its 2.17 rad limit: the base housing never meets the upper arm
    there (the arm folding onto its pedestal and base with the forearm and wrist does: those are real)."""
    import pinocchio as pin

    cm, cd = katana.collision_model, katana._cdata_arm
    pair = next(i for i, cp in enumerate(cm.collisionPairs)
                if {cm.geometryObjects[cp.first].name, cm.geometryObjects[cp.second].name}
                == {"base_geom", "link2_geom"})
    for q2 in np.linspace(-0.14, 2.17, 24):
        for q3 in np.linspace(-2.22, 2.05, 12):
            qf = katana.q_full(np.array([0.3, q2, q3, 0.5, 0.0]))
            pin.computeCollisions(katana.model, katana.data, cm, cd, qf, False)
            assert not cd.collisionResults[pair].isCollision(), (q2, q3)
