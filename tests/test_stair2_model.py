"""The STAIR 2 description: MJCF in MuJoCo and pinocchio, FK against the DH table, limits, hand model, CLI."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from stairgrasp.adapters import registry
from stairgrasp.adapters.registry import UnknownRobotError, get_robot, list_robots
from stairgrasp.services.robot_model.entry import RobotEntry, RobotEntryError
from stairgrasp.adapters.stair2 import robot as stair2_robot
from stairgrasp.adapters.stair2.dh import DHError, dh_fk
from stairgrasp.adapters.stair2.hand_control import set_hand
from stairgrasp.adapters.stair2.robot import BARRETT_HAND, STAIR2, STAIR2_HAND_LIMITS, fingertip_extension_exact
from stairgrasp.clients import robot_cli

PATH = str(STAIR2.mjcf_path)
# WAM User Manual (ROBOT_FACTS.md): the reference the MJCF must reproduce
MANUAL_LIMITS = [(-2.6, 2.6), (-2.0, 2.0), (-2.8, 2.8), (-0.9, 3.1), (-4.76, 1.24), (-1.6, 1.6), (-3.0, 3.0)]
EFFORT = [60, 60, 45, 30, 10, 10, 10]
LIBBARRETT_MASSES = [10.768, 3.875, 1.802, 2.173, 0.357, 0.409, 0.0755]
_G = mujoco.mjtGeom
PRIMITIVES = {_G.mjGEOM_CAPSULE, _G.mjGEOM_BOX, _G.mjGEOM_CYLINDER, _G.mjGEOM_SPHERE}


def _site(d, name):
    T = np.eye(4)
    T[:3, :3] = d.site(name).xmat.reshape(3, 3)
    T[:3, 3] = d.site(name).xpos
    return T


def _T_world_base(d):
    T = np.eye(4)
    T[:3, :3] = d.body("base").xmat.reshape(3, 3)
    T[:3, 3] = d.body("base").xpos
    return T


def _random_q(m, rng, n):
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    return rng.uniform(lo, hi, size=(n, m.nq))


def test_compiles_in_mujoco_and_pinocchio_with_the_same_joints_and_geoms(mj, pinm):
    m, _ = mj
    model, _, geom = pinm
    names = tuple(m.joint(i).name for i in range(m.njnt))
    assert names == STAIR2.joint_names
    assert tuple(model.names[1:]) == STAIR2.joint_names
    assert model.nq == m.nq == 15
    mj_geoms = [m.geom(i).name for i in range(m.ngeom)]
    assert [o.name for o in geom.geometryObjects] == mj_geoms
    assert all(mujoco.mjtGeom(int(t)) in PRIMITIVES for t in m.geom_type)
    prefixes = ("pedestal", "base", "link", "palm_", "f1_", "f2_", "f3_")
    assert all(n.startswith(prefixes) and n.endswith("_geom") for n in mj_geoms)
    assert m.opt.timestep == pytest.approx(0.002) and np.allclose(m.opt.gravity, [0, 0, -9.81])
    assert np.all(m.geom_friction[:, 0] <= 1.0)


def test_mujoco_and_pinocchio_fk_agree(mj, pinm):
    m, d = mj
    model, data, _ = pinm
    for q in _random_q(m, np.random.default_rng(1), 20):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(model, data, q)
        for site in ("flange", "palm", "f1_tip", "f2_tip", "f3_tip"):
            np.testing.assert_allclose(_site(d, site), data.oMf[model.getFrameId(site)].homogeneous, atol=1e-9)


def test_collision_geometry_placed_the_same(mj, pinm):
    m, d = mj
    model, data, geom = pinm
    gdata = pin.GeometryData(geom)
    q = _random_q(m, np.random.default_rng(2), 1)[0]
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    pin.updateGeometryPlacements(model, data, geom, gdata, q)
    for i, o in enumerate(geom.geometryObjects):
        np.testing.assert_allclose(gdata.oMg[i].translation, d.geom_xpos[i], atol=1e-9)
        np.testing.assert_allclose(gdata.oMg[i].rotation, d.geom_xmat[i].reshape(3, 3), atol=1e-9)


def _coal_size(geometry) -> np.ndarray:
    """A coal primitive's size in MuJoCo's convention (half sizes; capsule/cylinder: radius, half length)."""
    name = type(geometry).__name__
    if name == "Box":
        return np.asarray(geometry.halfSide)
    if name == "Sphere":
        return np.array([geometry.radius])
    if name in ("Capsule", "Cylinder"):
        return np.array([geometry.radius, geometry.halfLength])
    raise AssertionError(f"unexpected coal shape {name}")


def test_collision_shapes_have_the_same_sizes(mj, pinm):
    m, _ = mj
    _, _, geom = pinm
    for i, o in enumerate(geom.geometryObjects):
        size = _coal_size(o.geometry)
        np.testing.assert_allclose(size, m.geom_size[i][: len(size)], atol=1e-12, err_msg=o.name)


def test_arm_servos_hold_home_and_track_a_step():
    m = mujoco.MjModel.from_xml_path(PATH)
    d = mujoco.MjData(m)
    home = np.array(STAIR2.home_q)
    d.qpos[:7] = home
    set_hand(m, d, BARRETT_HAND.joint_values("power", 0.0))
    d.ctrl[:7] = home
    for _ in range(500):  # 1 s
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos[:7] - home).max() < 0.01 and d.ncon == 0
    target = np.array([0.3, -1.0, 0.2, 2.0, -0.3, 0.5, 0.4])
    d.ctrl[:7] = target
    for _ in range(1000):  # 2 s
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos[:7] - target).max() < 0.02
    assert np.all(np.abs(d.actuator_force[:7]) <= np.array(EFFORT) + 1e-9)


def test_flange_matches_the_dh_table(mj):
    m, d = mj
    for q in _random_q(m, np.random.default_rng(3), 50):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        T_base_flange = np.linalg.solve(_T_world_base(d), _site(d, "flange"))
        T_dh = dh_fk(q[:7])
        assert np.linalg.norm(T_base_flange[:3, 3] - T_dh[:3, 3]) < 1e-3
        np.testing.assert_allclose(T_base_flange[:3, :3], T_dh[:3, :3], atol=1e-6)


def test_dh_reference_rejects_bad_input():
    with pytest.raises(DHError):
        dh_fk(np.zeros(6))
    with pytest.raises(DHError):
        dh_fk(np.array([0, 0, 0, np.nan, 0, 0, 0]))
    # the arm points straight up at zero: flange at d3 + d5 + d7 above the base
    np.testing.assert_allclose(dh_fk(np.zeros(7))[:3, 3], [0, 0, 0.55 + 0.30 + 0.06], atol=1e-12)


def test_base_sits_on_the_pedestal_at_table_height(mj):
    m, d = mj
    d.qpos[:] = 0
    mujoco.mj_kinematics(m, d)
    base_z = d.body("base").xpos[2]
    ped = m.geom("pedestal_geom")
    pedestal_top = m.geom_pos[ped.id][2] + m.geom_size[ped.id][2]
    assert base_z - pedestal_top == pytest.approx(0.346, abs=1e-9)
    assert 1.0 <= base_z <= 1.1
    np.testing.assert_allclose(d.body("base").xmat.reshape(3, 3), np.eye(3))


# the hand is parked in the power spread: at home it sits beside the shoulder, and the balanced spread swings
# F1 into the shoulder (link1/link2) at openings below about 0.6
@pytest.mark.parametrize(
    ("spread", "opening"), [("power", 0.0), ("power", 0.5), ("power", 1.0), ("balanced", 1.0)]
)
def test_home_pose_is_collision_free(spread, opening):
    m = mujoco.MjModel.from_xml_path(PATH)
    d = mujoco.MjData(m)
    d.qpos[:7] = STAIR2.home_q
    set_hand(m, d, BARRETT_HAND.joint_values(spread, opening))
    assert d.ncon == 0, [(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact]


def test_joint_and_effort_limits_present(mj, pinm):
    m, _ = mj
    model, _, _ = pinm
    assert np.all(m.jnt_limited == 1)
    for k, ((lo, hi), tau) in enumerate(zip(MANUAL_LIMITS, EFFORT)):
        j = m.joint(f"j{k + 1}")
        hi_expected = 3.14 if k == 3 else hi  # J4 widened so that home (3.13) is inside, see robot.xml
        np.testing.assert_allclose(j.range, [lo, hi_expected])
        a = m.actuator(f"j{k + 1}")
        np.testing.assert_allclose(a.forcerange, [-tau, tau])
        np.testing.assert_allclose(a.ctrlrange, j.range)
        assert model.effortLimit[k] == tau
    assert all(lo <= h <= hi for h, (lo, hi) in zip(STAIR2.home_q, m.jnt_range[:7]))
    for name, (lo, hi) in zip(BARRETT_HAND.joint_names, STAIR2_HAND_LIMITS):
        np.testing.assert_allclose(m.joint(name).range, [lo, hi], atol=1e-7)
    assert math.degrees(STAIR2_HAND_LIMITS[1][1]) == pytest.approx(140)
    assert math.degrees(STAIR2_HAND_LIMITS[2][1]) == pytest.approx(48)


def test_masses(mj):
    m, _ = mj
    for k, mass in enumerate(LIBBARRETT_MASSES):
        assert m.body(f"link{k + 1}").mass[0] == pytest.approx(mass)
    bodies = ("bh_palm", "f1_spread", "f2_spread", "f1_inner", "f1_outer", "f2_inner", "f2_outer", "f3_inner", "f3_outer")
    hand = [m.body(b).mass[0] for b in bodies]
    assert 1.1 <= sum(hand) <= 1.2
    assert np.all(np.linalg.eigvalsh(np.diag(m.body_inertia[1])) > 0)


def test_palm_frame_convention(mj):
    m, d = mj
    d.qpos[:] = _random_q(m, np.random.default_rng(4), 1)[0]
    d.qpos[7:] = BARRETT_HAND.joint_values("power", 0.0)
    mujoco.mj_kinematics(m, d)
    T_flange, T_palm = _site(d, "flange"), _site(d, "palm")
    T_flange_palm = np.linalg.solve(T_flange, T_palm)
    np.testing.assert_allclose(T_flange_palm[:3, 2], [0, 0, 1], atol=1e-9)  # out = the flange's z
    assert T_flange_palm[2, 3] == pytest.approx(0.08)  # palm surface 80 mm out
    # x (horizontal) points from F3 toward the F1/F2 side; y (vertical) is normal to both
    p = {b: np.linalg.solve(T_palm, np.append(d.body(b).xpos, 1))[:3] for b in ("f1_inner", "f2_inner", "f3_inner")}
    assert p["f1_inner"][0] > 0 and p["f2_inner"][0] > 0 and p["f3_inner"][0] < 0
    np.testing.assert_allclose(p["f3_inner"][1], 0, atol=1e-9)


def test_spreads_power_and_balanced():
    m = mujoco.MjModel.from_xml_path(PATH)
    d = mujoco.MjData(m)
    for spread, angle_between in (("power", None), ("balanced", 120.0)):
        set_hand(m, d, BARRETT_HAND.joint_values(spread, 0.0))
        T_palm = _site(d, "palm")
        dirs = {}
        for f in ("f1", "f2", "f3"):
            knuckle = np.linalg.solve(T_palm, np.append(d.body(f"{f}_inner").xpos, 1))[:2]
            tip = np.linalg.solve(T_palm, np.append(d.site(f"{f}_tip").xpos, 1))[:2]
            dirs[f] = (tip - knuckle) / np.linalg.norm(tip - knuckle)
        if angle_between is None:  # F1/F2 parallel, both opposite F3
            np.testing.assert_allclose(dirs["f1"], dirs["f2"], atol=1e-9)
            np.testing.assert_allclose(dirs["f1"], -dirs["f3"], atol=1e-9)
        else:
            for a, b in (("f1", "f2"), ("f2", "f3"), ("f3", "f1")):
                assert math.degrees(math.acos(np.clip(dirs[a] @ dirs[b], -1, 1))) == pytest.approx(angle_between, abs=1e-6)


def test_hand_model_matches_the_mjcf():
    m = mujoco.MjModel.from_xml_path(PATH)
    d = mujoco.MjData(m)
    for opening in np.linspace(0, 1, 11):
        q = BARRETT_HAND.joint_values("power", float(opening))
        set_hand(m, d, q)
        T_palm = _site(d, "palm")
        heights = [np.linalg.solve(T_palm, np.append(d.site(f"{f}_tip").xpos, 1))[2] for f in ("f1", "f2", "f3")]
        np.testing.assert_allclose(heights, fingertip_extension_exact(float(opening)), atol=1e-9)
        np.testing.assert_allclose(q[[2, 5, 7]], q[[1, 4, 6]] / 3.0)  # outer at 1/3 of inner
    # fully closed in the power spread, the fingertips have crossed the palm centre toward the other side
    set_hand(m, d, BARRETT_HAND.joint_values("power", 1.0))
    tips = {f: np.linalg.solve(_site(d, "palm"), np.append(d.site(f"{f}_tip").xpos, 1))[:3] for f in ("f1", "f2", "f3")}
    assert tips["f3"][0] > 0 and tips["f1"][0] < 0 and tips["f2"][0] < 0
    assert all(t[2] > 0 for t in tips.values())  # above the palm surface
    for opening, extension in stair2_robot.FINGERTIP_EXTENSION_TABLE:
        assert extension == pytest.approx(fingertip_extension_exact(opening), abs=1e-4)
    assert BARRETT_HAND.fingertip_extension_open == pytest.approx(fingertip_extension_exact(0.0), abs=1e-4)
    assert BARRETT_HAND.fingertip_extension_closed == pytest.approx(fingertip_extension_exact(1.0), abs=1e-4)
    assert 0.09 <= max(fingertip_extension_exact(np.linspace(0, 1, 101))) <= 0.12  # seed 001: ~10 cm reach
    assert BARRETT_HAND.joint_names == STAIR2.joint_names[7:]


def test_registry_rules():
    names = list_robots()
    assert list(names) == sorted(names) and "stair2" in names
    assert list(registry._ROBOTS) == sorted(registry._ROBOTS)
    for name in names:
        entry = get_robot(name)
        assert isinstance(entry, RobotEntry) and entry.name == name and entry.mjcf_path.is_file()
    with pytest.raises(UnknownRobotError, match="stair2"):
        get_robot("nope")
    with pytest.raises(dataclasses.FrozenInstanceError):
        STAIR2.name = "x"  # type: ignore[misc]
    with pytest.raises(RobotEntryError):
        dataclasses.replace(STAIR2, home_q=(0.0,) * 6)
    for module in (registry, stair2_robot, robot_cli, importlib.import_module("stairgrasp.adapters.stair2")):
        for attr in module.__all__:
            assert hasattr(module, attr), (module.__name__, attr)


def _ns(**kw):
    return argparse.Namespace(**kw)


@pytest.mark.parametrize("frame", ["flange", "palm"])
def test_cli_fk_json(capsys, frame):
    q = np.array([0.3, -1.1, 0.4, 1.7, -0.5, 0.8, 1.2])
    rc = robot_cli.cmd_fk(_ns(robot="stair2", q=",".join(map(str, q)), frame=frame, json=True))
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"robot", "frame", "T_base_frame"} and out["robot"] == "stair2" and out["frame"] == frame
    T = np.array(out["T_base_frame"])
    T_flange = dh_fk(q)
    if frame == "flange":
        np.testing.assert_allclose(T, T_flange, atol=1e-9)
    else:
        np.testing.assert_allclose(T[:3, 2], T_flange[:3, 2], atol=1e-9)
        np.testing.assert_allclose(T[:3, 3], T_flange[:3, 3] + 0.08 * T_flange[:3, 2], atol=1e-9)


@pytest.mark.parametrize("q", ["0,0,0", "0,0,0,0,0,0,nan", "0,0,0,3.3,0,0,0", "a,b,c,d,e,f,g", "0,0,0,0,0,0,0,0"])
def test_cli_fk_rejects_bad_q(capsys, q):
    assert robot_cli.cmd_fk(_ns(robot="stair2", q=q, frame="flange", json=True)) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("error:")


def test_cli_list_describe_and_parser(capsys):
    assert robot_cli.cmd_list(_ns(json=True)) == 0
    assert json.loads(capsys.readouterr().out) == {"robots": list(list_robots())}
    assert robot_cli.cmd_describe(_ns(robot="stair2", json=True)) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["arm_joints"] == list(STAIR2.arm_joints) and info["hand"]["name"] == BARRETT_HAND.name
    assert info["joint_limits"]["j2"] == [-2.0, 2.0]
    assert robot_cli.cmd_describe(_ns(robot="nope", json=False)) == 2
    capsys.readouterr()
    parser = argparse.ArgumentParser()
    robot_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["robot", "fk", "stair2", "--q", "0,0,0,0,0,0,0", "--frame", "palm", "--json"])
    assert args.func is robot_cli.cmd_fk and args.frame == "palm" and args.json
