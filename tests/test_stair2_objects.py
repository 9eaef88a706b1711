"""Objects that are what they stand for: hollow shells with an inside, rings with a hole, meshes as convex parts
(one per ``o`` block, or a cached CoACD decomposition), and resting poses other than the canonical one."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from stairgrasp.adapters.stair2 import objects
from stairgrasp.adapters.stair2.objects import ShapeSpec, build_parts, obj_blocks
from stairgrasp.adapters.stair2.scene import SceneError, mesh_scene, scene_from_dict
from stairgrasp.adapters.stair2.world import SimWorld, WorldConfig
from stairgrasp.clients.catalogue import UPRIGHT_U, scene_document

NO_ROBOT = WorldConfig(robot_xml=None)


def _one(shape: dict, pose: dict | None = None, density: float = 300.0) -> SimWorld:
    entry = {"name": "target", "shape": shape, "density": density, "friction": 0.7}
    if pose is not None:
        entry["pose"] = pose
    return SimWorld(scene_from_dict(scene_document("t", [entry])), seed=0)


def _ray_z(world: SimWorld, origin: np.ndarray, target: np.ndarray) -> tuple[float, int]:
    """The z [m] where a ray from ``origin`` towards ``target`` first hits, and the geom it hits."""
    m, d = world.model, world.data
    vec = np.asarray(target, dtype=np.float64) - origin
    geomid = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(m, d, np.asarray(origin, dtype=np.float64), vec / np.linalg.norm(vec), None, 1, -1, geomid)
    return float(origin[2] + dist * vec[2] / np.linalg.norm(vec)), int(geomid[0])


def test_a_hollow_shell_has_an_inside_the_camera_sees_into() -> None:
    shell = {"type": "shell", "radii": [0.13, 0.10, 0.09], "wall": 0.02, "opening": "up"}
    with _one(shell, {"x": 0.6, "y": 0.0, "yaw": 0.0}) as w:
        T = w.object_poses()["target"]
        lo = w.object_lowest_z()[0]
        m = w.model
        top = max(w.data.geom_xpos[g, 2] + m.geom_aabb[g, 5] for g in np.nonzero(w.object_geoms)[0])
        rim_z = top  # the rim is the highest part of an upturned shell
        centre = T[:3, 3] + np.array([0.0, 0.0, 0.02])  # the inside bottom: the crown's inner face
        z, g = _ray_z(w, w.T_world_camera[:3, 3], centre)  # from the camera's own position
        assert w.object_geoms[g]
        assert z < rim_z - 0.05  # the camera sees down into it, well below the rim
        assert z == pytest.approx(lo + 0.02, abs=0.01)  # ... onto the inner face of the crown
        frame = w.capture()
        p = frame.points_world()
        near = p[np.linalg.norm(p[:, :2] - T[:2, 3], axis=1) < 0.02]
        assert len(near) > 3 and np.median(near[:, 2]) < rim_z - 0.05  # depth at its centre is below its rim
        mass = w.object_mass("target")
        solid = 300.0 * 2.0 / 3.0 * np.pi * 0.13 * 0.10 * 0.09
        assert 0.3 * solid < mass < 0.8 * solid  # a shell, not a solid dome


def test_a_shell_resting_on_its_rim_is_closed_above() -> None:
    shell = {"type": "shell", "radii": [0.13, 0.10, 0.11], "wall": 0.025, "opening": "down"}
    with _one(shell, {"x": 0.6, "y": 0.0, "yaw": 0.0}) as w:
        T = w.object_poses()["target"]
        z, g = _ray_z(w, T[:3, 3] + np.array([0.0, 0.0, 0.5]), T[:3, 3])
        assert w.object_geoms[g] and z == pytest.approx(w.table_top_z + 0.11, abs=0.01)  # the crown


def test_a_ring_has_a_hole() -> None:
    ring = {"type": "ring", "radius": 0.18, "tube_radius": 0.025, "segments": 20}
    with _one(ring, {"x": 0.65, "y": 0.0, "yaw": 0.0}, density=500.0) as w:
        T = w.object_poses()["target"]
        above = T[:3, 3] + np.array([0.0, 0.0, 0.5])
        z, g = _ray_z(w, above, T[:3, 3])
        assert g == w.table_geom and z == pytest.approx(w.table_top_z, abs=1e-6)  # through the hole
        z, g = _ray_z(w, above + [0.155, 0.0, 0.0], T[:3, 3] + [0.155, 0.0, 0.0])
        assert w.object_geoms[g] and z == pytest.approx(w.table_top_z + 0.05, abs=0.004)  # the bundle's top
        torus = 2.0 * np.pi ** 2 * 0.155 * 0.025 ** 2
        assert w.object_mass("target") == pytest.approx(500.0 * torus, rel=0.1)


def _write_two_block_obj(path: Path) -> None:
    """Two 4 cm cubes 10 cm apart, each its own ``o`` block (a convex decomposition tool's output)."""
    lines = []
    for k, x0 in enumerate((0.0, 0.10)):
        lines.append(f"o part{k}")
        base = 8 * k
        for dx in (0.0, 0.04):
            for dy in (0.0, 0.04):
                for dz in (0.0, 0.04):
                    lines.append(f"v {x0 + dx} {dy} {dz}")
        for f in ((1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)):
            lines.append("f " + " ".join(str(base + i) for i in f))
    path.write_text("\n".join(lines) + "\n")


def test_a_multi_block_obj_loads_one_part_per_block_and_the_camera_sees_them_all(tmp_path: Path) -> None:
    path = tmp_path / "two_parts.obj"
    _write_two_block_obj(path)
    assert [len(b) for b in obj_blocks(path)] == [8, 8]
    parts = build_parts(ShapeSpec("mesh", (("path", str(path)), ("scale", 1.0))))
    assert len(parts) == 2 and all(p.kind == "hull" for p in parts)
    scene = mesh_scene(path, density=500.0)
    with SimWorld(scene, seed=2) as w:
        geoms = np.nonzero(w.object_geoms)[0]
        assert len(geoms) == 2
        assert w.object_mass(scene.objects[0].name) == pytest.approx(500.0 * 2 * 0.04 ** 3, rel=1e-3)
        _, geomid, _ = w.camera.capture_with_truth(w.data)
        seen = set(np.unique(geomid[geomid >= 0]).tolist())
        assert set(geoms.tolist()) <= seen


def _write_u_channel_obj(path: Path) -> None:
    """A concave U channel (a 10 x 4 x 6 cm block with a 6 x 4 x 4 cm slot), one block, triangulated."""
    outline = [(0, 0), (0.10, 0), (0.10, 0.06), (0.08, 0.06), (0.08, 0.02), (0.02, 0.02), (0.02, 0.06), (0, 0.06)]
    n = len(outline)
    lines = [f"v {x} {y} {z}" for y in (0.0, 0.04) for x, z in outline]
    for i in range(n):  # side walls
        j = (i + 1) % n
        lines.append(f"f {i + 1} {j + 1} {n + j + 1}")
        lines.append(f"f {i + 1} {n + j + 1} {n + i + 1}")
    for quad in ((0, 1, 4, 5), (1, 2, 3, 4), (5, 6, 7, 0)):
        a, b, c, d = quad
        lines.append(f"f {a + 1} {d + 1} {c + 1}")
        lines.append(f"f {a + 1} {c + 1} {b + 1}")
        lines.append(f"f {n + a + 1} {n + b + 1} {n + c + 1}")
        lines.append(f"f {n + a + 1} {n + c + 1} {n + d + 1}")
    path.write_text("\n".join(lines) + "\n")


def test_a_concave_mesh_is_decomposed_once_and_cached(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "channel.obj"
    _write_u_channel_obj(path)
    monkeypatch.setattr(objects, "CACHE_DIR", tmp_path / "cache")
    monkeypatch.setattr(objects, "_DECOMPOSED", {})
    parts = objects.decompose_mesh(path)
    assert len(parts) >= 2  # the slot stays open
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    import coacd

    def refuse(*a: object, **k: object) -> None:
        raise AssertionError("decomposed again")

    monkeypatch.setattr(coacd, "run_coacd", refuse)
    again = objects.decompose_mesh(path)  # from memory
    monkeypatch.setattr(objects, "_DECOMPOSED", {})
    from_disk = objects.decompose_mesh(path)  # from the file cache
    assert len(again) == len(from_disk) == len(parts)
    with SimWorld(mesh_scene(path, density=600.0), seed=0) as w:
        assert int(w.object_geoms.sum()) == len(parts)
        T = next(iter(w.object_poses().values()))
        z, g = _ray_z(w, T[:3, 3] + np.array([0.0, 0.0, 0.5]), T[:3, 3])  # down into the slot
        assert w.object_geoms[g] and z == pytest.approx(w.table_top_z + 0.02, abs=0.006)


def test_an_upright_u_rests_upright_after_settling() -> None:
    u = {"type": "U", "length": 0.16, "width": 0.04, "thickness": 0.035}
    with _one(u, {"x": 0.6, "y": 0.05, "yaw": 0.7, **UPRIGHT_U}, density=600.0) as w:
        w.step(500)  # 1 s more after the reset's settling
        m, d = w.model, w.data
        geoms = np.nonzero(w.object_geoms)[0]
        top = max(d.geom_xpos[g, 2] + np.abs(d.geom_xmat[g].reshape(3, 3)[2]) @ m.geom_size[g] for g in geoms)
        assert top - w.table_top_z == pytest.approx(0.16, abs=0.005)  # arms up: as tall as the U is long
        assert w.object_lowest_z()[0] - w.table_top_z == pytest.approx(0.0, abs=0.002)  # on the table
        assert np.linalg.norm(d.cvel[w._obj_body[0]]) < 1e-2  # at rest


def test_a_tilted_pose_is_validated() -> None:
    u = {"name": "u", "shape": {"type": "U", "length": 0.16}, "density": 600.0}
    for pose, match in (({"roll": 4.0}, "roll"), ({"x": 0.6, "roll": 0.1}, "both x and y"),
                        ({"yaw": 0.3, "pitch": 0.1}, "yaw needs x and y"), ({"tilt": 1}, "unknown field")):
        with pytest.raises(SceneError, match=match):
            scene_from_dict(scene_document("t", [{**u, "pose": pose}]))
    scene = scene_from_dict(scene_document("t", [{**u, "pose": {"roll": 1.5707963}}]))
    assert scene.objects[0].pose is None and scene.objects[0].tilt == pytest.approx((1.5707963, 0.0))


def test_contact_softness_is_validated() -> None:
    box = {"name": "b", "shape": {"type": "box", "size": [0.1, 0.1, 0.1]}, "density": 30.0}
    for contact, match in (({"solref": [0.001, 1.0]}, r"solref\[0\]"), ({"solimp": [0.9, 0.5, 0.01, 0.5, 2]}, "dmin"),
                           ({"stiffness": 3}, "unknown field")):
        with pytest.raises(SceneError, match=match):
            scene_from_dict(scene_document("t", [{**box, "contact": contact}]))


def test_a_corner_up_tri_corner_rests_on_its_three_bar_ends() -> None:
    from stairgrasp.clients.catalogue import UPRIGHT_TRI_CORNER

    tri = {"type": "tri_corner", "length": 0.16, "width": 0.04, "thickness": 0.035}
    with _one(tri, {"x": 0.6, "y": 0.0, "yaw": 0.2, **UPRIGHT_TRI_CORNER}, density=600.0) as w:
        w.step(500)
        T = w.object_poses()["target"]
        assert T[2, 2] > 0.99  # still standing as placed (its object frame's z up)
        assert w.object_lowest_z()[0] - w.table_top_z == pytest.approx(0.0, abs=0.003)
        assert np.linalg.norm(w.data.cvel[w._obj_body[0]]) < 1e-2
