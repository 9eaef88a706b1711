"""Support plane and object segments recovered on ray-cast MuJoCo scenes with known objects."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.services.perception import (
    NoSupportPlaneError,
    PlaneConfig,
    depth_to_cloud,
    fit_support_plane,
    perceive_geometry,
    segment_objects,
)
from stairgrasp.services.perception.segment import connected_voxels
from stairgrasp.adapters.stair2.camera import camera_pose_looking_at
from stairgrasp.clients.training.perception import TABLE_TOP_Z, random_scene, render_scene

Z = TABLE_TOP_Z
KNOWN_OBJECTS = [
    ("box", [("box", (0.04, 0.06, 0.08), (0.70, -0.18, Z + 0.08), 0.3)]),
    ("cylinder", [("cylinder", (0.04, 0.07, 0.0), (0.88, 0.08, Z + 0.07), 0.0)]),
    ("long box", [("box", (0.12, 0.03, 0.03), (0.62, 0.22, Z + 0.03), 0.5)]),
]
T_CAM = camera_pose_looking_at(np.array([0.05, 0.0, 1.45]), np.array([0.75, 0.0, Z]))


def _truth_visible_centroids(scene) -> np.ndarray:
    """Centroids (n_objects, 3) of each object's noise-free visible points."""
    clean = depth_to_cloud(scene.depth_clean, scene.K, scene.T_world_camera)
    obj = scene.object_image[clean.pixels[:, 1], clean.pixels[:, 0]]
    return np.array([clean.points_world[obj == k].mean(axis=0) for k in range(len(scene.objects))])


@pytest.fixture(scope="module")
def known_scene():
    return render_scene(KNOWN_OBJECTS, T_CAM, np.random.default_rng(7))


def test_table_plane_is_recovered(known_scene) -> None:
    geo = perceive_geometry(known_scene.depth, known_scene.K, known_scene.T_world_camera,
                            workspace=known_scene.workspace)
    assert np.rad2deg(geo.plane.tilt) < 0.5
    assert geo.plane.offset == pytest.approx(Z, abs=0.003)
    table = known_scene.object_image[geo.cloud.pixels[:, 1], geo.cloud.pixels[:, 0]] == -1
    # nearly all table points are inliers, nearly no object point is
    assert geo.plane.inliers[table].mean() > 0.95
    assert geo.plane.inliers[~table].mean() < 0.1


def test_known_objects_are_segmented_with_their_centroids(known_scene) -> None:
    geo = perceive_geometry(known_scene.depth, known_scene.K, known_scene.T_world_camera,
                            workspace=known_scene.workspace)
    assert len(geo.segments) == len(KNOWN_OBJECTS)
    truth = _truth_visible_centroids(known_scene)
    found = np.array([s.centroid for s in geo.segments])
    dist = np.linalg.norm(found[:, None] - truth[None], axis=2)
    assert sorted(np.argmin(dist, axis=1).tolist()) == [0, 1, 2]  # one segment per object
    assert dist.min(axis=1).max() < 0.015
    # segments hold the points of their object only
    obj = known_scene.object_image[geo.cloud.pixels[:, 1], geo.cloud.pixels[:, 0]]
    for seg in geo.segments:
        ids, counts = np.unique(obj[seg.indices], return_counts=True)
        assert counts.max() / counts.sum() > 0.97 and ids[np.argmax(counts)] >= 0


def test_segment_pca_is_sorted_and_finds_the_long_axis(known_scene) -> None:
    geo = perceive_geometry(known_scene.depth, known_scene.K, known_scene.T_world_camera,
                            workspace=known_scene.workspace)
    for seg in geo.segments:
        assert np.all(np.diff(seg.eigenvalues) <= 0)
        np.testing.assert_allclose(seg.axes.T @ seg.axes, np.eye(3), atol=1e-9)
        assert np.all(seg.extent > 0) and seg.top > 0
    truth = _truth_visible_centroids(known_scene)
    long_box = min(geo.segments, key=lambda s: np.linalg.norm(s.centroid - truth[2]))
    yaw = 0.5
    along = abs(long_box.axes[:, 0] @ np.array([np.cos(yaw), np.sin(yaw), 0.0]))
    assert along > np.cos(np.deg2rad(10))
    assert long_box.extent[0] == pytest.approx(0.24, abs=0.03)
    assert long_box.top == pytest.approx(0.06, abs=0.01)


def test_random_scenes_give_one_segment_per_visible_object() -> None:
    matches = 0
    n = 12
    for seed in range(500, 500 + n):
        scene = random_scene(seed)
        geo = perceive_geometry(scene.depth, scene.K, scene.T_world_camera, workspace=scene.workspace)
        visible = np.bincount(scene.object_image[scene.object_image >= 0], minlength=len(scene.objects))
        matches += len(geo.segments) == int((visible >= 60).sum())
        assert abs(geo.plane.offset - Z) < 0.005
    assert matches >= 0.8 * n


def test_empty_table_has_no_segments() -> None:
    scene = render_scene([], T_CAM, np.random.default_rng(1))
    geo = perceive_geometry(scene.depth, scene.K, scene.T_world_camera, workspace=scene.workspace)
    assert geo.segments == () and np.all(geo.point_segment == -1)


def test_a_large_wall_does_not_beat_a_smaller_table() -> None:
    rng = np.random.default_rng(2)
    wall = np.column_stack((np.full(20000, 1.2), rng.uniform(-1, 1, 20000), rng.uniform(0, 2, 20000)))
    table = np.column_stack((rng.uniform(0.4, 1.0, 3000), rng.uniform(-0.5, 0.5, 3000), np.full(3000, 0.7)))
    plane = fit_support_plane(np.concatenate((wall, table)), PlaneConfig(seed=0))
    assert plane.tilt < np.deg2rad(1.0)
    assert np.abs(plane.height(table)).max() < 0.003
    assert plane.inliers[20000:].mean() > 0.99


def test_no_horizontal_plane_raises() -> None:
    rng = np.random.default_rng(4)
    wall = np.column_stack((np.full(5000, 1.2), rng.uniform(-1, 1, 5000), rng.uniform(0, 2, 5000)))
    with pytest.raises(NoSupportPlaneError):
        fit_support_plane(wall)
    with pytest.raises(NoSupportPlaneError):
        fit_support_plane(wall[:50])


def test_plane_fit_is_deterministic_in_its_seed(known_scene) -> None:
    cloud = depth_to_cloud(known_scene.depth, known_scene.K, known_scene.T_world_camera)
    a, b = fit_support_plane(cloud.points_world), fit_support_plane(cloud.points_world)
    assert np.array_equal(a.normal, b.normal) and a.offset == b.offset


def test_connected_voxels_matches_brute_force_components() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 0.3, (400, 3))
    voxel = 0.03
    labels = connected_voxels(pts, voxel)
    ijk = np.floor(pts / voxel).astype(int)
    # brute force: voxels adjacent when every index differs by at most one
    adj = np.abs(ijk[:, None] - ijk[None]).max(axis=2) <= 1
    comp = -np.ones(len(pts), int)
    c = 0
    for s in range(len(pts)):
        if comp[s] < 0:
            stack = [s]
            comp[s] = c
            while stack:
                i = stack.pop()
                for j in np.flatnonzero(adj[i] & (comp < 0)):
                    comp[j] = c
                    stack.append(j)
            c += 1
    # same partition up to relabelling
    pairs = set(zip(labels.tolist(), comp.tolist()))
    assert len(pairs) == len(set(labels.tolist())) == len(set(comp.tolist()))


def test_segments_drop_support_and_tiny_clusters(known_scene) -> None:
    geo = perceive_geometry(known_scene.depth, known_scene.K, known_scene.T_world_camera,
                            workspace=known_scene.workspace)
    labels, segments, heights = segment_objects(geo.cloud.points_world, geo.plane)
    assert np.all(heights[labels >= 0] > 0.01)
    assert all(s.n_points >= 30 for s in segments)
    assert [s.n_points for s in segments] == sorted((s.n_points for s in segments), reverse=True)
