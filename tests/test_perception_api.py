"""perceive() end to end, and the package's face."""

from __future__ import annotations

import numpy as np
import pytest

import stairgrasp.services.perception as perception
from stairgrasp.services.perception import (
    ClassifierConfig,
    EmptyWorkspaceError,
    NoSupportPlaneError,
    PerceptionConfig,
    PerceptionError,
    perceive,
)
from stairgrasp.adapters.stair2.camera import ToFConfig, camera_pose_looking_at, intrinsics
from stairgrasp.clients.training.perception import random_scene, render_scene
from stairgrasp.services.perception.segment import describe_segment


def test_all_names_resolve() -> None:
    assert all(hasattr(perception, name) for name in perception.__all__)


@pytest.fixture(scope="module")
def scene():
    return random_scene(2024, n_objects=3)


def test_perceive_returns_the_top_20_spread_points_on_objects(scene) -> None:
    result = perceive(scene, workspace=(scene.workspace.lo, scene.workspace.hi))
    gp = result.grasp_points
    cfg = ClassifierConfig()
    assert 0 < gp.n_top <= cfg.top_k and gp.n_top <= len(gp) <= gp.n_top + len(result.segments)
    top = gp.scores[: gp.n_top]
    assert np.all(np.diff(top) <= 0) and np.all((gp.scores >= 0) & (gp.scores <= 1))
    d = np.linalg.norm(gp.points_world[:, None] - gp.points_world[None], axis=2) + np.eye(len(gp))
    assert d.min() >= cfg.nms_radius
    assert np.all(gp.segment_ids >= 0)
    np.testing.assert_array_equal(result.point_segment[gp.point_indices], gp.segment_ids)
    np.testing.assert_allclose(result.cloud.points_world[gp.point_indices], gp.points_world)
    assert gp.scores[0] == pytest.approx(result.scores.max())
    assert len(result.occupancy.points_world) == len(result.cloud)
    assert {"cloud", "plane", "segment", "score", "total"} <= set(result.timings_ms)


def test_perceive_is_deterministic(scene) -> None:
    a, b = perceive(scene, workspace=scene.workspace), perceive(scene, workspace=scene.workspace)
    np.testing.assert_array_equal(a.grasp_points.points_world, b.grasp_points.points_world)
    np.testing.assert_array_equal(a.scores, b.scores)


def test_top_k_follows_the_config(scene) -> None:
    cfg = PerceptionConfig(classifier=ClassifierConfig(top_k=5, nms_radius=0.05, centre_points=False))
    gp = perceive(scene, cfg, workspace=scene.workspace).grasp_points
    assert len(gp) == gp.n_top == 5


def test_each_segment_gets_a_point_at_the_centre_of_its_top(scene) -> None:
    """After the top-k, one point per segment at its top face's centre (the scored point nearest the mean of the
    points within ``top_band`` of its top), unless a top-k point is already within the NMS radius of it."""
    cfg = ClassifierConfig(top_k=5)
    result = perceive(scene, PerceptionConfig(classifier=cfg), workspace=scene.workspace)
    gp = result.grasp_points
    centres = np.arange(gp.n_top, len(gp))
    assert gp.n_top == 5 and centres.size >= 1
    p_top = gp.points_world[: gp.n_top]
    for k in centres:
        sid = int(gp.segment_ids[k])
        seg = result.point_segment == sid
        top = np.percentile(result.heights[seg], 98.0)
        face = seg & (result.heights >= top - cfg.top_band)
        centre = result.cloud.points_world[face, :2].mean(axis=0)
        assert result.heights[gp.point_indices[k]] >= top - cfg.top_band  # on the top face
        # the nearest scored point of that face to its centre
        scored = result.scored_indices[face[result.scored_indices]]
        d = np.linalg.norm(result.cloud.points_world[scored, :2] - centre, axis=1)
        assert np.linalg.norm(gp.points_world[k, :2] - centre) == pytest.approx(d.min())
        assert d.min() <= cfg.centre_tolerance
        assert np.min(np.linalg.norm(p_top - gp.points_world[k], axis=1)) >= cfg.nms_radius
        np.testing.assert_array_equal(gp.scores[k], result.scores[result.scored_indices == gp.point_indices[k]])
    assert len(set(gp.segment_ids[centres].tolist())) == centres.size  # at most one a segment
    # a segment without a centre point has a top-k point within the NMS radius of where it would be
    off = perceive(scene, PerceptionConfig(classifier=ClassifierConfig(top_k=5, centre_points=False)),
                   workspace=scene.workspace).grasp_points
    np.testing.assert_array_equal(off.points_world, gp.points_world[: gp.n_top])


def test_empty_table_gives_no_grasp_points() -> None:
    T = camera_pose_looking_at(np.array([0.05, 0.0, 1.45]), np.array([0.75, 0.0, 0.75]))
    s = render_scene([], T, np.random.default_rng(0))
    result = perceive(s, workspace=s.workspace)
    assert result.segments == () and len(result.grasp_points) == 0


def test_perceive_errors_are_typed(scene) -> None:
    with pytest.raises(EmptyWorkspaceError):
        perceive(scene, workspace=(np.full(3, 10.0), np.full(3, 11.0)))

    class Frame:  # a camera looking at the sky: one wall-like patch far away, no support plane
        depth = np.where(np.arange(176)[None, :] < 40, 3.0, 0.0).repeat(144, axis=0).astype(np.float32)
        K = intrinsics(ToFConfig())
        T_world_camera = camera_pose_looking_at(np.array([0.0, 0.0, 1.0]), np.array([5.0, 0.0, 1.0]))

    with pytest.raises(NoSupportPlaneError) as info:
        perceive(Frame())
    assert isinstance(info.value, PerceptionError) and info.value.code == "no_support_plane"


def test_a_client_cloud_is_perceived_like_the_frame_it_came_from(scene) -> None:
    from stairgrasp.services.perception import depth_to_cloud, perceive_points, render_depth

    cloud = depth_to_cloud(scene.depth, scene.K, scene.T_world_camera)
    depth = render_depth(cloud.points_world, scene.K, scene.T_world_camera, scene.depth.shape)
    valid = scene.depth > 0
    assert np.array_equal(depth > 0, valid)
    np.testing.assert_allclose(depth[valid], scene.depth[valid], rtol=1e-5)
    a = perceive(scene, workspace=scene.workspace)
    b = perceive_points(cloud.points_world, scene.K, scene.T_world_camera, scene.depth.shape,
                        workspace=scene.workspace)
    assert len(a.segments) == len(b.segments)
    np.testing.assert_allclose(a.grasp_points.points_world, b.grasp_points.points_world, atol=1e-4)


def test_a_top_face_with_an_empty_centre_gives_no_centre_point() -> None:
    """``segment_centres`` on synthetic segments: a slab's top gives the point nearest its middle; a ring's top
    (the hole in the middle) and two blocks of one height side by side (one segment, as touching objects
    give) give none; points off the top face are never chosen."""
    rng = np.random.default_rng(4)
    slab = np.c_[rng.uniform(-0.18, 0.18, 800), rng.uniform(-0.11, 0.11, 800), np.full(800, 0.08)]
    side = np.c_[np.full(200, -0.11), rng.uniform(-0.11, 0.11, 200), rng.uniform(0.0, 0.08, 200)][:, [1, 0, 2]]
    a = rng.uniform(0, 2 * np.pi, 600)
    ring = np.c_[0.18 * np.cos(a), 0.18 * np.sin(a), np.full(600, 0.05)] + [1.0, 0.0, 0.0]
    blocks = np.c_[rng.uniform(-0.03, 0.03, 400), rng.uniform(-0.03, 0.03, 400), np.full(400, 0.06)]
    blocks[:200, 0] += 0.08
    blocks[200:, 0] -= 0.08
    blocks += [0.0, 1.0, 0.0]
    P = np.vstack((slab, side, ring, blocks))
    labels = np.r_[np.zeros(1000, int), np.ones(600, int), np.full(400, 2)]
    heights = P[:, 2].copy()
    segments = [describe_segment(k, np.flatnonzero(labels == k), P, heights) for k in range(3)]
    got = perception.segment_centres(P, heights, labels, segments, np.arange(len(P)), 0.02, 0.015)
    middle = slab[:, :2].mean(axis=0)  # the top face's mean (the side's points lie below the band)
    assert got.tolist() == [int(np.argmin(np.linalg.norm(slab[:, :2] - middle, axis=1)))]
    assert np.linalg.norm(P[got[0], :2]) < 0.015 and heights[got[0]] == pytest.approx(0.08)
    # without the tolerance every segment gives its nearest top point, the hole's and the gap's included
    assert len(perception.segment_centres(P, heights, labels, segments, np.arange(len(P)), 0.02)) == 3


def test_uniform_grasp_points_are_a_seeded_draw_over_the_scored_object_points(scene) -> None:
    """``ClassifierConfig(selection="uniform")``: top_k of the scored object points drawn uniformly (seeded),
    the centre points after them; the classifier's scores still reported; another seed, another draw."""
    ws = (scene.workspace.lo, scene.workspace.hi)

    def uniform(seed: int):
        return perceive(scene, PerceptionConfig(classifier=ClassifierConfig(selection="uniform", uniform_seed=seed)),
                        workspace=ws)

    a, b, c = uniform(0), uniform(0), uniform(1)
    learnt = perceive(scene, workspace=ws)
    gp = a.grasp_points
    assert gp.n_top == ClassifierConfig().top_k and np.all(gp.segment_ids >= 0)
    np.testing.assert_array_equal(gp.point_indices, b.grasp_points.point_indices)
    assert set(gp.point_indices[: gp.n_top].tolist()) <= set(a.scored_indices.tolist())
    assert set(gp.point_indices[: gp.n_top].tolist()) != set(c.grasp_points.point_indices[: gp.n_top].tolist())
    assert set(gp.point_indices[: gp.n_top].tolist()) != set(learnt.grasp_points.point_indices[: gp.n_top].tolist())
    by_index = dict(zip(a.scored_indices.tolist(), a.scores.tolist()))
    np.testing.assert_allclose(gp.scores[: gp.n_top], [by_index[i] for i in gp.point_indices[: gp.n_top]])
    with pytest.raises(PerceptionError, match="selection"):
        ClassifierConfig(selection="best")
