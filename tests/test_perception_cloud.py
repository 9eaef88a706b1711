"""Depth -> world cloud, workspace crop, and the input errors (real numbers, no mocks)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stairgrasp.services.perception import (
    CloudConfig,
    EmptyFrameError,
    EmptyWorkspaceError,
    IntrinsicsError,
    InvalidDepthError,
    PerceptionError,
    PoseError,
    TooManyPointsError,
    Workspace,
    WorkspaceError,
    crop,
    depth_to_cloud,
)
from stairgrasp.adapters.stair2.camera import ToFConfig, camera_pose_looking_at, intrinsics

K = intrinsics(ToFConfig())  # the SwissRanger's 176 x 144, 47.5 x 39.6 deg
T = camera_pose_looking_at(np.array([0.0, 0.0, 1.4]), np.array([0.8, 0.1, 0.75]))


def _project(p_world: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) -> (pixel coordinates (N, 2), depth (N,))."""
    T_camera_world = np.linalg.inv(T_world_camera)
    p_camera = p_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    uv = p_camera[:, :2] / p_camera[:, 2:3] * np.diag(K)[:2] + K[:2, 2]
    return uv, p_camera[:, 2]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dropout=st.floats(0.0, 0.9))
def test_back_projection_reprojects_onto_its_pixel_and_depth(seed: int, dropout: float) -> None:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 4.0, (144, 176)).astype(np.float32)
    depth[rng.random(depth.shape) < dropout] = 0.0
    depth[0, 0] = np.nan
    depth[0, 1] = np.inf
    cloud = depth_to_cloud(depth, K, T)
    valid = np.isfinite(depth) & (depth > 0)
    assert len(cloud) == int(valid.sum())
    assert cloud.points_world.dtype == np.float32 and cloud.points_world.shape == (len(cloud), 3)
    uv, z = _project(cloud.points_world.astype(np.float64), K, T)
    np.testing.assert_allclose(uv, cloud.pixels, atol=2e-3)
    np.testing.assert_allclose(z, depth[cloud.pixels[:, 1], cloud.pixels[:, 0]], rtol=1e-5)
    idx = cloud.index_image()
    assert np.array_equal(idx >= 0, valid)


def test_flat_floor_seen_straight_down_is_at_z_zero() -> None:
    T_down = camera_pose_looking_at(np.array([0.0, 0.0, 2.0]), np.array([1e-5, 0.0, 0.0]))  # (almost) straight down
    cloud = depth_to_cloud(np.full((144, 176), 2.0, np.float32), K, T_down)
    np.testing.assert_allclose(cloud.points_world[:, 2], 0.0, atol=1e-5)


def test_crop_keeps_exactly_the_points_in_the_box() -> None:
    rng = np.random.default_rng(3)
    cloud = depth_to_cloud(rng.uniform(0.5, 2.0, (144, 176)).astype(np.float32), K, T)
    ws = Workspace(np.array([0.3, -0.3, 0.5]), np.array([1.0, 0.4, 1.2]))
    kept = crop(cloud, ws)
    p = cloud.points_world
    inside = np.all((p >= ws.lo) & (p <= ws.hi), axis=1)
    assert 0 < len(kept) < len(cloud) and len(kept) == int(inside.sum())
    assert np.array_equal(kept.pixels, cloud.pixels[inside])
    assert crop(cloud, None) is cloud


def test_range_limits_invalidate_pixels() -> None:
    depth = np.full((144, 176), 1.0, np.float32)
    depth[:10] = 9.0
    depth[10:20] = 0.01
    assert len(depth_to_cloud(depth, K, T, CloudConfig())) == 124 * 176


@pytest.mark.parametrize(
    ("depth", "error"),
    [
        (np.zeros((0, 176), np.float32), EmptyFrameError),
        (np.zeros((144, 176), np.float32), InvalidDepthError),
        (np.full((144, 176), np.nan, np.float32), InvalidDepthError),
        (np.ones((144, 176, 2), np.float32), InvalidDepthError),
        (np.broadcast_to(np.float32(1.0), (10, 1_000_000)), TooManyPointsError),  # 10 million, not allocated
    ],
)
def test_bad_depth_raises_its_error(depth: np.ndarray, error: type[PerceptionError]) -> None:
    with pytest.raises(error) as info:
        depth_to_cloud(depth, K, T)
    assert isinstance(info.value, PerceptionError) and info.value.code != PerceptionError.code


def _with(K: np.ndarray, i: int, j: int, value: float) -> np.ndarray:
    K = K.copy()
    K[i, j] = value
    return K


@pytest.mark.parametrize(
    "bad_K",
    [
        _with(K, 0, 0, 0.0),  # fx = 0
        _with(K, 1, 1, -200.0),  # fy < 0
        _with(K, 0, 2, 176.0),  # cx outside the image
        _with(K, 1, 2, -1.0),  # cy outside
        _with(K, 0, 1, 0.5),  # skew
        _with(K, 0, 0, np.nan),
        K[:2],  # shape mismatch
        np.eye(4),
    ],
)
def test_bad_intrinsics_raise_intrinsics_error(bad_K: np.ndarray) -> None:
    with pytest.raises(IntrinsicsError):
        depth_to_cloud(np.ones((144, 176), np.float32), bad_K, T)


def test_bad_pose_raises_pose_error() -> None:
    shear = T.copy()
    shear[0, 1] += 0.3
    for bad in (shear, T[:3], np.full((4, 4), np.nan)):
        with pytest.raises(PoseError):
            depth_to_cloud(np.ones((144, 176), np.float32), K, bad)


def test_workspace_errors() -> None:
    with pytest.raises(WorkspaceError):
        Workspace(np.zeros(3), np.zeros(3))
    with pytest.raises(WorkspaceError):
        Workspace(np.zeros(2), np.ones(2))
    cloud = depth_to_cloud(np.ones((144, 176), np.float32), K, T)
    with pytest.raises(EmptyWorkspaceError):
        crop(cloud, Workspace(np.array([50.0, 50.0, 50.0]), np.array([51.0, 51.0, 51.0])))


def test_render_depth_refuses_oversized_clouds_and_keeps_the_nearest_point() -> None:
    from stairgrasp.services.perception import render_depth

    with pytest.raises(TooManyPointsError):
        render_depth(np.zeros((11, 3)), K, T, (144, 176), CloudConfig(max_pixels=10))
    near = T[:3, 3] + 1.0 * T[:3, 2]  # 1 m and 2 m along the optical axis: one pixel, nearest wins
    far = T[:3, 3] + 2.0 * T[:3, 2]
    depth = render_depth(np.stack((far, near)), K, T, (144, 176))
    assert np.count_nonzero(depth) == 1 and depth.max() == pytest.approx(1.0)
