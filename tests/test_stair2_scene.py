"""Scenes: validation of scene files, seeded placement, masses from density, settling (real MuJoCo)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from stairgrasp.adapters.stair2.scene import (
    Scene,
    SceneError,
    footprint,
    list_scenes,
    load_scene,
    mesh_scene,
    place_objects,
    scene_from_dict,
)
from stairgrasp.adapters.stair2.scene import _rect_corners, _rects_overlap  # noqa: PLC2701 (geometry check)
from stairgrasp.adapters.stair2.world import SimWorld, WorldConfig

NO_ROBOT = WorldConfig(robot_xml=None)


def _doc(**objects_override: object) -> dict:
    return {
        "name": "t",
        "table": {"center": [0.75, 0.0], "size": [0.8, 1.2], "height": 0.75, "friction": 0.8},
        "placement": {"region": {"x": [0.45, 0.85], "y": [-0.3, 0.3]}},
        "objects": [{"name": "b", "shape": {"type": "box", "size": [0.05, 0.08, 0.1]}, "density": 600,
                     **objects_override}],
    }


def _write(tmp_path: Path, doc: object) -> Path:
    p = tmp_path / "scene.json"
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def _cube_obj(path: Path, side: float) -> None:
    h = side / 2
    v = [(x, y, z) for x in (-h, h) for y in (-h, h) for z in (0.3, 0.3 + side)]  # offset on purpose
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    lines = [f"v {x} {y} {z}" for x, y, z in v] + [f"f {a} {b} {c}\nf {a} {c} {d}" for a, b, c, d in faces]
    path.write_text("\n".join(lines) + "\n")


def test_shipped_scenes_load_and_list() -> None:
    names = list_scenes()
    assert {"table_box", "table_clutter"} <= set(names)
    for n in names:
        scene = load_scene(n)
        assert isinstance(scene, Scene) and scene.objects
        assert all(o.friction <= 1.0 for o in scene.objects) and scene.table.friction <= 1.0


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ("{not json", "not valid JSON"),
        ({"name": "t"}, r"missing field\(s\) \['objects'\]"),
        (_doc(friction=1.5), r"objects\[0\]\.friction: 1.5 is outside the allowed range \[0.0, 1.0\]"),
        (_doc(density=-3), r"objects\[0\]\.density \[kg/m\^3\]: -3 is outside"),
        (_doc(shape={"type": "teapot"}), r"objects\[0\]\.shape\.type: unknown shape 'teapot'; allowed"),
        (_doc(shape={"type": "box"}), r"objects\[0\]\.shape: missing field\(s\) \['size'\]"),
        (_doc(shape={"type": "box", "size": [0.1, 0.1]}), r"size \[m\]: expected a list of 3 numbers"),
        (_doc(shape={"type": "box", "size": [0.1, 0.1, 3.0]}), r"size \[m\]\[2\]: 3.0 is outside"),
        (_doc(shape={"type": "mesh", "path": "nope.stl"}), r"no such mesh file"),
        (_doc(shape={"type": "mesh", "path": "thing.ply"}), r"must be a .obj or .stl"),
        (_doc(colour="red"), r"unknown field\(s\) \['colour'\]"),
        (_doc(pose={"x": 3.0, "y": 0.0}), r"pose: \(3.0, 0.0\) is not on the table top"),
        (_doc(shape={"type": "bowl", "radius": 0.05, "height": 0.05, "base_radius": 0.08}), "base_radius < radius"),
    ],
)
def test_bad_scene_files_give_clear_errors(tmp_path: Path, doc: object, match: str) -> None:
    with pytest.raises(SceneError, match=match):
        load_scene(_write(tmp_path, doc))


def test_region_must_lie_on_the_table() -> None:
    doc = _doc()
    doc["placement"]["region"]["x"] = [0.2, 0.9]
    with pytest.raises(SceneError, match="placement.region.*not inside the table top"):
        scene_from_dict(doc)
    doc["placement"]["mode"] = "pile"
    doc["placement"]["region"]["x"] = [0.5, 0.9]
    with pytest.raises(SceneError, match="mode: 'pile'; allowed"):
        scene_from_dict(doc)


def test_unknown_scene_name_lists_the_shipped_ones() -> None:
    with pytest.raises(SceneError, match="shipped scenes: \\[.*table_box"):
        load_scene("no_such_scene")


def _world_rects(scene: Scene, poses: tuple) -> list[np.ndarray]:
    rects = []
    for o, p in zip(scene.objects, poses):
        c, h = footprint(o)
        cs, sn = math.cos(p.yaw), math.sin(p.yaw)
        rects.append(_rect_corners(np.array([p.x, p.y]) + np.array([[cs, -sn], [sn, cs]]) @ c, h, p.yaw))
    return rects


@pytest.mark.parametrize("name", ["table_clutter", "table_kitchen"])
def test_placement_is_seeded_deterministic_and_respects_the_mode(name: str) -> None:
    scene = load_scene(name)
    a = place_objects(scene, np.random.default_rng(5))
    b = place_objects(scene, np.random.default_rng(5))
    c = place_objects(scene, np.random.default_rng(6))
    assert a == b and a != c
    pl = scene.placement
    for seed in range(8):
        poses = place_objects(scene, np.random.default_rng(seed))
        xy = np.array([[p.x, p.y] for p in poses])
        assert np.all((xy[:, 0] >= pl.x_range[0]) & (xy[:, 0] <= pl.x_range[1]))
        assert np.all((xy[:, 1] >= pl.y_range[0]) & (xy[:, 1] <= pl.y_range[1]))
        rects = _world_rects(scene, poses)
        n = len(rects)
        for i in range(n):
            others = [rects[j] for j in range(n) if j != i]
            assert not any(_rects_overlap(rects[i], r) for r in others)
            if pl.mode == "separate":  # footprints grown by gap / 2 each stay apart
                half = [footprint(o)[1] + pl.gap / 2 * 0.999 for o in scene.objects]
                grown = [_rect_corners(r.mean(0), h, p.yaw) for r, h, p in zip(rects, half, poses)]
                assert not any(_rects_overlap(grown[i], grown[j]) for j in range(n) if j != i)
            else:  # clutter: every object has a neighbour within gap
                grown_i = _rect_corners(rects[i].mean(0), footprint(scene.objects[i])[1] + pl.gap, poses[i].yaw)
                assert any(_rects_overlap(grown_i, r) for r in others)


def test_masses_follow_density() -> None:
    doc = {
        "name": "masses",
        "table": {"height": 0.75},
        "placement": {"region": {"x": [0.45, 0.85], "y": [-0.45, 0.45]}, "gap": 0.01},
        "objects": [
            {"name": "box", "shape": {"type": "box", "size": [0.05, 0.08, 0.1]}, "density": 600},
            {"name": "can", "shape": {"type": "cylinder", "radius": 0.03, "height": 0.12}, "density": 1000},
            {"name": "ball", "shape": {"type": "sphere", "radius": 0.04}, "density": 300},
            {"name": "plate", "shape": {"type": "plate", "radius": 0.1, "thickness": 0.01}, "density": 2400},
            {"name": "ell", "shape": {"type": "L", "length": 0.2, "width": 0.04, "thickness": 0.02}, "density": 600},
            {"name": "you", "shape": {"type": "U", "length": 0.2, "width": 0.04, "thickness": 0.02}, "density": 600},
            {"name": "cup", "shape": {"type": "cup", "radius": 0.04, "height": 0.1, "wall": 0.005},
             "density": 1000},
        ],
    }
    with SimWorld.from_scene(scene_from_dict(doc), seed=0, config=NO_ROBOT) as w:
        m = w.object_mass
        assert m("box") == pytest.approx(600 * 0.05 * 0.08 * 0.1, rel=1e-6)
        assert m("can") == pytest.approx(1000 * math.pi * 0.03 ** 2 * 0.12, rel=1e-6)
        assert m("ball") == pytest.approx(300 * 4 / 3 * math.pi * 0.04 ** 3, rel=1e-6)
        assert m("plate") == pytest.approx(2400 * math.pi * 0.1 ** 2 * 0.01, rel=1e-6)
        # bars that abut at the corners: no volume counted twice
        assert m("ell") == pytest.approx(600 * (2 * 0.2 - 0.04) * 0.04 * 0.02, rel=1e-6)
        assert m("you") == pytest.approx(600 * (3 * 0.2 - 2 * 0.04) * 0.04 * 0.02, rel=1e-6)
        # an open cylinder: disc + wall, the wall a ring of chords (a polygon within 2 % of the annulus)
        shell = math.pi * (0.04 ** 2 - 0.035 ** 2) * 0.1 + math.pi * 0.035 ** 2 * 0.005
        assert m("cup") == pytest.approx(1000 * shell, rel=0.02)


def test_objects_settle_on_the_table() -> None:
    with SimWorld.from_scene("table_clutter", seed=2, config=NO_ROBOT) as w:
        assert np.all(np.abs(w.object_lowest_z() - w.table_top_z) < 0.004)
        assert np.abs(w.data.qvel).max() < 0.05
        before = w.object_positions()
        w.step(200)
        assert np.abs(w.object_positions() - before).max() < 0.003  # at rest


def test_world_reset_is_seeded_and_the_camera_sees_the_objects() -> None:
    with SimWorld.from_scene("table_box", seed=4, config=NO_ROBOT) as a, \
            SimWorld.from_scene("table_box", seed=4, config=NO_ROBOT) as b:
        assert np.array_equal(a.object_positions(), b.object_positions())
        fa, fb = a.capture(), b.capture()
        assert np.array_equal(fa.depth, fb.depth)
        _, geomid, _ = a.camera.cast(a.data)
        on_obj = a.object_geoms[np.where(geomid >= 0, geomid, 0)] & (geomid >= 0) & (fa.depth > 0)
        assert on_obj.sum() > 100
        first = a.object_positions()
        a.reset()
        assert not np.allclose(a.object_positions(), first)  # a fresh draw from the same generator
        a.reset(seed=4)
        assert np.allclose(a.object_positions(), first)
        a.reset("table_kitchen")
        assert a.object_names == ("plate", "bowl", "cup")


def _cube_stl(path: Path, side: float) -> None:
    """Binary STL of the same cube as ``_cube_obj``."""
    obj = path.with_suffix(".tmp.obj")
    _cube_obj(obj, side)
    lines = obj.read_text().splitlines()
    v = np.array([[float(c) for c in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    tris = [[int(i) - 1 for i in ln.split()[1:]] for ln in lines if ln.startswith("f ")]
    rec = np.zeros(len(tris), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = v[np.array(tris)]
    path.write_bytes(b"\0" * 80 + np.uint32(len(tris)).tobytes() + rec.tobytes())


@pytest.mark.parametrize("suffix", [".obj", ".stl"])
def test_mesh_objects_rest_on_the_table_with_mass_from_their_volume(tmp_path: Path, suffix: str) -> None:
    mesh = tmp_path / f"cube{suffix}"
    (_cube_obj if suffix == ".obj" else _cube_stl)(mesh, 0.06)
    scene = mesh_scene(mesh, density=700.0, friction=0.6)
    with SimWorld.from_scene(scene, seed=1, config=NO_ROBOT) as w:
        assert w.object_mass("cube") == pytest.approx(700 * 0.06 ** 3, rel=1e-3)
        assert abs(w.object_lowest_z()[0] - w.table_top_z) < 0.004
        # the back-projected cloud has points at the cube's top face
        p = w.capture().points_world()
        top = w.object_positions()[0, :2]
        near = np.linalg.norm(p[:, :2] - top, axis=1) < 0.02
        assert near.sum() > 5
        assert np.median(p[near, 2]) == pytest.approx(w.table_top_z + 0.06, abs=0.006)


@pytest.mark.parametrize("module", ["camera", "objects", "scene", "world", "trials"])
def test_public_names_resolve(module: str) -> None:
    import importlib

    mod = importlib.import_module(f"stairgrasp.adapters.stair2.{module}")
    assert all(hasattr(mod, name) for name in mod.__all__)


def test_removed_objects_leave_the_view_and_collide_with_nothing_but_the_floor() -> None:
    import mujoco

    from stairgrasp.adapters.stair2.world import WorldError

    with SimWorld.from_scene("table_kitchen", seed=3) as w:  # with the robot
        gone = ("bowl", "cup")
        ids = [w.object_names.index(n) for n in gone]
        mujoco.mj_forward(w.model, w.data)
        _, hit, _ = w.camera.cast(w.data)
        seen = w.object_of_geom[np.where(hit >= 0, hit, 0)][hit >= 0]
        assert all((seen == k).sum() > 50 for k in ids)  # both in view before
        plate_before = w.object_positions()[w.object_names.index("plate")]
        w.remove_objects(list(gone))
        w.step(int(round(1.5 / w.model.opt.timestep)))  # they drop to the floor and come to rest
        _, hit, _ = w.camera.cast(w.data)
        seen = w.object_of_geom[np.where(hit >= 0, hit, 0)][hit >= 0]
        assert not np.isin(seen, ids).any()  # out of the camera's view
        assert not np.isin(w.object_of_geom[np.where(hit >= 0, hit, 0)], ids).any()
        floor = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        mine = np.isin(w.object_of_geom, ids)
        for c in w.data.contact[: w.data.ncon]:
            if mine[c.geom1] or mine[c.geom2]:
                assert floor in (c.geom1, c.geom2), "a removed object touches something other than the floor"
        pos = w.object_positions()
        assert np.all(pos[ids, 2] < 0.1) and np.linalg.norm(pos[ids[0], :2] - pos[ids[1], :2]) > 0.3
        w.step(200)
        assert np.abs(w.object_positions()[ids] - pos[ids]).max() < 0.002  # at rest
        assert np.linalg.norm(w.object_positions()[w.object_names.index("plate")] - plate_before) < 0.003
        with pytest.raises(WorldError, match="teapot"):
            w.remove_objects(["teapot"])
        w.reset(seed=3)  # a reset puts them back on the table
        assert np.all(np.abs(w.object_lowest_z() - w.table_top_z) < 0.004)


def test_nudged_objects_move_rigidly_in_the_table_plane_and_big_steps_are_refused() -> None:
    """`SimWorld.nudge_objects`: the origin shifts by (dx, dy), the orientation turns by dyaw about z, the
    height and tilt stay; a step over 5 cm or 0.5 rad is refused (it is not a nudge)."""
    from stairgrasp.adapters.stair2.world import WorldError

    with SimWorld.from_scene(scene_from_dict(_doc()), seed=2, config=NO_ROBOT) as w:
        w.reset()
        before = w.object_poses()["b"]
        w.nudge_objects(0.003, -0.002, math.radians(2.0))
        after = w.object_poses()["b"]
        assert np.allclose(after[:3, 3], before[:3, 3] + [0.003, -0.002, 0.0], atol=1e-9)
        c, s = math.cos(math.radians(2.0)), math.sin(math.radians(2.0))
        assert np.allclose(after[:3, :3], np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ before[:3, :3], atol=1e-9)
        w.step(200)  # it rests where it was put
        assert np.allclose(w.object_poses()["b"][:3, 3], after[:3, 3], atol=1e-3)
        with pytest.raises(WorldError, match="at most 5 cm"):
            w.nudge_objects(0.06, 0.0, 0.0)
        with pytest.raises(WorldError, match="0.5 rad"):
            w.nudge_objects(0.0, 0.0, 0.6)
