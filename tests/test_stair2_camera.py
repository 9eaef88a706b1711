"""The simulated time-of-flight camera: geometry, noise, dropouts (real MuJoCo ray casts)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from stairgrasp.adapters.stair2.camera import (
    CameraError,
    DepthFrame,
    ToFCamera,
    ToFConfig,
    back_project,
    camera_pose_looking_at,
    intrinsics,
)

BOX_CENTRE = np.array([0.8, 0.05, 0.06])
BOX_HALF = np.array([0.04, 0.07, 0.06])
BOX_YAW = 0.4


def _world(extra: str = "") -> tuple[mujoco.MjModel, mujoco.MjData]:
    c, h = BOX_CENTRE, BOX_HALF
    xml = f"""<mujoco><compiler angle="radian"/><worldbody>
      <geom name="floor" type="plane" size="10 10 0.1"/>
      <geom name="box" type="box" pos="{c[0]} {c[1]} {c[2]}" size="{h[0]} {h[1]} {h[2]}"
            euler="0 0 {BOX_YAW}"/>
      {extra}
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _box_sdf(p_world: np.ndarray) -> np.ndarray:
    """Signed distance of points (N, 3) to the test box [m]."""
    c, s = math.cos(BOX_YAW), math.sin(BOX_YAW)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    q = np.abs((p_world - BOX_CENTRE) @ R) - BOX_HALF
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


T_CAM = camera_pose_looking_at([0.2, -0.6, 0.9], [0.8, 0.05, 0.0])


def test_intrinsics_match_the_field_of_view() -> None:
    cfg = ToFConfig()
    K = intrinsics(cfg)
    # the outermost pixel edges (at -0.5 and W - 0.5) subtend the full field of view
    assert math.degrees(2 * math.atan((cfg.width / 2) / K[0, 0])) == pytest.approx(cfg.fov_x_deg)
    assert math.degrees(2 * math.atan((cfg.height / 2) / K[1, 1])) == pytest.approx(cfg.fov_y_deg)
    assert K[0, 2] == pytest.approx((cfg.width - 1) / 2) and K[1, 2] == pytest.approx((cfg.height - 1) / 2)


def test_box_points_land_on_its_visible_faces_within_noise() -> None:
    model, data = _world()
    box = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    cam = ToFCamera(model, T_CAM, ToFConfig(), rng=np.random.default_rng(3))
    frame = cam.capture(data)
    assert frame.depth.shape == (144, 176) and frame.depth.dtype == np.float32
    _, geomid, _ = cam.cast(data)
    box_pixels = (geomid == box) & (frame.depth > 0)
    assert box_pixels.sum() > 200  # a 8 x 14 x 12 cm box at about 1.1 m fills a few hundred pixels
    d = np.where(box_pixels, frame.depth, 0)
    p_box = back_project(d, frame.K, frame.T_world_camera)
    sdf = _box_sdf(p_box)
    sigma = ToFConfig().noise_sigma
    assert np.abs(sdf).max() < 5 * sigma
    assert np.sqrt(np.mean(sdf ** 2)) < 1.5 * sigma
    # they lie on faces turned towards the camera, and every such face is seen
    c, s = math.cos(BOX_YAW), math.sin(BOX_YAW)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    local = (p_box - BOX_CENTRE) @ R / BOX_HALF  # in [-1, 1]^3, one coordinate at +-1 on a face
    near_faces = (np.abs(np.abs(local) - 1.0) * BOX_HALF < 0.015).sum(axis=1)
    local = local[near_faces == 1]  # points away from the edges, where the face is unambiguous
    assert len(local) > 150
    face_axis = np.argmax(np.abs(local), axis=1)
    face_sign = np.sign(local[np.arange(len(local)), face_axis])
    cam_local = (T_CAM[:3, 3] - BOX_CENTRE) @ R / BOX_HALF
    visible = np.abs(cam_local) > 1.0  # a face is visible if the camera is outside its plane
    assert np.all(visible[face_axis] & (np.sign(cam_local[face_axis]) == face_sign))
    assert set(np.unique(face_axis).tolist()) == set(np.nonzero(visible)[0].tolist())  # every visible face


def test_floor_points_are_at_floor_height_and_the_box_occludes_it() -> None:
    model, data = _world()
    cam = ToFCamera(model, T_CAM, ToFConfig(noise_sigma=0.0))
    frame = cam.capture(data)
    _, geomid, _ = cam.cast(data)
    on_floor = (geomid == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")) & (frame.depth > 0)
    p = back_project(np.where(on_floor, frame.depth, 0), frame.K, frame.T_world_camera)
    assert len(p) > 10000 and np.abs(p[:, 2]).max() < 1e-5  # noise free: exact ray casts (float32 depth)
    floor = np.ones(len(p), dtype=bool)
    # the floor right behind the box (seen from the camera) is hidden
    behind = BOX_CENTRE + 0.06 * (BOX_CENTRE - T_CAM[:3, 3]) / np.linalg.norm(BOX_CENTRE - T_CAM[:3, 3])
    behind[2] = 0.0
    assert np.min(np.linalg.norm(p[floor, :2] - behind[:2], axis=1)) > 0.02


def test_projection_of_a_known_point_reads_its_depth() -> None:
    model, data = _world()
    frame = ToFCamera(model, T_CAM, ToFConfig(noise_sigma=0.0)).capture(data)
    p_world = BOX_CENTRE + np.array([0, 0, BOX_HALF[2]])  # top face centre
    T_camera_world = np.linalg.inv(frame.T_world_camera)
    p_camera = T_camera_world[:3, :3] @ p_world + T_camera_world[:3, 3]
    u, v, _ = frame.K @ (p_camera / p_camera[2])
    assert frame.depth[int(round(v)), int(round(u))] == pytest.approx(p_camera[2], abs=2e-3)


def test_grazing_angles_drop_out() -> None:
    model, data = _world()
    # nearly horizontal view along the floor: far rows meet it at grazing angles
    T = camera_pose_looking_at([0.0, 0.0, 0.3], [3.0, 0.0, 0.0])
    cfg = ToFConfig(noise_sigma=0.0, max_range=50.0)
    cam = ToFCamera(model, T, cfg)
    ranges, geomid, _ = cam.cast(data)
    frame = cam.capture(data)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    on_floor = (geomid == floor) & (ranges >= cfg.min_range)
    # the floor normal is +z: |cos incidence| is the ray's vertical component, computed independently here
    rays = np.stack(np.meshgrid((np.arange(176) - frame.K[0, 2]) / frame.K[0, 0],
                                (np.arange(144) - frame.K[1, 2]) / frame.K[1, 1]), -1)
    d_world = np.concatenate([rays, np.ones((144, 176, 1))], -1) @ T[:3, :3].T
    cos_inc = np.abs(d_world[..., 2]) / np.linalg.norm(d_world, axis=-1)
    grazing = on_floor & (cos_inc < cfg.min_cos_incidence - 1e-3)
    facing = on_floor & (cos_inc > cfg.min_cos_incidence + 1e-3)
    assert grazing.sum() > 500 and facing.sum() > 500
    assert np.all(frame.depth[grazing] == 0)
    assert np.all(frame.depth[facing] > 0)
    # without the grazing cut-off those pixels return
    frame_all = ToFCamera(model, T, ToFConfig(noise_sigma=0.0, max_range=50.0, min_cos_incidence=0.0)).capture(data)
    assert np.all(frame_all.depth[grazing] > 0)


def test_out_of_range_drops_out() -> None:
    wall = '<geom name="wall" type="box" pos="{x} 0 1" size="0.05 5 5"/>'
    T = camera_pose_looking_at([0.0, 0.0, 1.0], [1.0, 0.0, 1.0])
    cfg = ToFConfig(noise_sigma=0.0)
    for x, expect_valid in ((4.0, True), (6.0, False), (0.25, False)):
        model, data = _world(wall.format(x=x))
        frame = ToFCamera(model, T, cfg).capture(data)
        centre = frame.depth[60:84, 76:100]  # the centre of the image sees the wall face-on
        if expect_valid:
            assert np.allclose(centre, x - 0.05, atol=1e-4)
        else:
            assert np.all(centre == 0)


def test_noise_is_seeded_and_about_four_millimetres() -> None:
    model, data = _world()
    a = ToFCamera(model, T_CAM, rng=np.random.default_rng(11)).capture(data)
    b = ToFCamera(model, T_CAM, rng=np.random.default_rng(11)).capture(data)
    c = ToFCamera(model, T_CAM, rng=np.random.default_rng(12)).capture(data)
    clean = ToFCamera(model, T_CAM, ToFConfig(noise_sigma=0.0)).capture(data)
    assert np.array_equal(a.depth, b.depth) and not np.array_equal(a.depth, c.depth)
    both = (a.depth > 0) & (clean.depth > 0)
    # range error = depth error * |ray| / z-component: compare along the ray
    K = a.K
    u, v = np.meshgrid(np.arange(176), np.arange(144))
    ray_len = np.sqrt(((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2 + 1)
    err = ((a.depth - clean.depth) * ray_len)[both]
    assert np.std(err) == pytest.approx(ToFConfig().noise_sigma, rel=0.05)
    assert abs(np.mean(err)) < 2e-4


def test_robot_pixels_are_self_filtered() -> None:
    model, data = _world()
    box = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    robot = np.zeros(model.ngeom, dtype=bool)
    robot[box] = True  # pretend the box is part of the robot
    cam = ToFCamera(model, T_CAM, ToFConfig(noise_sigma=0.0), robot_geoms=robot)
    _, geomid, cos_incidence = cam.cast(data)
    frame = cam.capture(data)
    on_box = geomid == box
    assert on_box.sum() > 200
    assert np.all(frame.depth[on_box] == 0)
    seen = ToFCamera(model, T_CAM, ToFConfig(noise_sigma=0.0, see_robot=True), robot_geoms=robot).capture(data)
    returns = on_box & (cos_incidence >= ToFConfig().min_cos_incidence)
    assert returns.sum() > 200 and np.all(seen.depth[returns] > 0)


def test_frames_are_immutable_and_configs_validated() -> None:
    model, data = _world()
    frame = ToFCamera(model, T_CAM).capture(data)
    assert isinstance(frame, DepthFrame)
    with pytest.raises(ValueError):
        frame.depth[0, 0] = 1.0
    with pytest.raises(CameraError, match="min_range < max_range"):
        ToFConfig(min_range=6.0)
    with pytest.raises(CameraError, match="fov_x_deg"):
        ToFConfig(fov_x_deg=0.0)
    with pytest.raises(CameraError, match="rigid"):
        ToFCamera(model, np.eye(4) * 2)


def test_perception_back_projection_agrees_with_the_camera_model() -> None:
    from stairgrasp.services.perception.cloud import depth_to_cloud

    model, data = _world()
    frame = ToFCamera(model, T_CAM, rng=np.random.default_rng(0)).capture(data)
    cloud = depth_to_cloud(frame.depth, frame.K, frame.T_world_camera)
    ours = frame.points_world()
    assert len(cloud) == len(ours)
    assert np.allclose(cloud.points_world, ours, atol=1e-5)  # both row-major over the valid pixels


def test_depth_noise_model_casts_z_depth_and_drops_returns_at_random() -> None:
    model, data = _world()
    every_hit = dict(min_range=0.0, max_range=19.0, min_cos_incidence=0.0)
    by_range = ToFCamera(model, T_CAM, ToFConfig(noise_sigma=0.0, **every_hit)).capture(data)
    by_depth = ToFCamera(model, T_CAM, ToFConfig(noise_on="depth", noise_sigma=0.0, **every_hit)).capture(data)
    np.testing.assert_allclose(by_depth.depth, by_range.depth, atol=1e-6)  # the same z-depths, cast two ways
    ranges, _, _ = ToFCamera(model, T_CAM, ToFConfig(noise_on="depth", **every_hit)).cast(data)
    ranges_unit, _, _ = ToFCamera(model, T_CAM, ToFConfig(**every_hit)).cast(data)
    np.testing.assert_allclose(ranges, ranges_unit, atol=1e-9)  # cast() reports ray lengths in both models
    cfg = ToFConfig(noise_on="depth", noise_sigma=0.004, dropout=0.1, **every_hit)
    a, geomid, clean = ToFCamera(model, T_CAM, cfg, rng=np.random.default_rng(5)).capture_with_truth(data)
    b = ToFCamera(model, T_CAM, cfg, rng=np.random.default_rng(5)).capture(data)
    assert np.array_equal(a.depth, b.depth)  # seeded
    hit = geomid >= 0
    np.testing.assert_array_equal(clean, by_depth.depth)  # the truth is the noise-free frame
    dropped = hit & (a.depth == 0)
    assert dropped.sum() / hit.sum() == pytest.approx(0.1, abs=0.01)
    err = (a.depth - clean)[hit & (a.depth > 0)]
    assert np.std(err) == pytest.approx(0.004, rel=0.05)  # along z, not along the ray


def test_noise_model_and_dropout_are_validated() -> None:
    with pytest.raises(CameraError, match="noise_on"):
        ToFConfig(noise_on="phase")
    with pytest.raises(CameraError, match="dropout"):
        ToFConfig(dropout=1.0)


def test_a_static_world_labels_each_pixel_with_the_object_it_sees() -> None:
    from stairgrasp.adapters.stair2.objects import Part
    from stairgrasp.adapters.stair2.world import StaticWorld, WorldError

    box = Part("box", (0.05, 0.05, 0.05), (0.75, 0.0, 0.80))
    can = Part("cylinder", (0.03, 0.05), (0.75, 0.25, 0.80))
    T = camera_pose_looking_at([0.05, 0.0, 1.45], [0.75, 0.0, 0.75])
    with StaticWorld([[box], [can]]) as world:
        shot = world.capture(T, ToFConfig(noise_sigma=0.0), np.random.default_rng(0))
    assert set(np.unique(shot.object_image).tolist()) == {-1, 0, 1}
    p = back_project(np.where(shot.object_image == 0, shot.frame.depth, 0), shot.frame.K, shot.frame.T_world_camera)
    assert np.all(np.abs(p[:, :2] - [0.75, 0.0]) < 0.051) and np.all(p[:, 2] > 0.749)  # on the box
    np.testing.assert_array_equal(shot.depth_clean[shot.frame.depth > 0], shot.frame.depth[shot.frame.depth > 0])
    with pytest.raises(WorldError, match="primitive"):
        StaticWorld([[Part("mesh", (), mesh_path="x.obj")]])
