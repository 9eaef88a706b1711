"""The shape features (what a closing hand meets at a point): chords through the point, offsets from the
centroid, the local top; on hand-made clouds and on rendered scenes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stairgrasp.adapters.stair2.camera import camera_pose_looking_at
from stairgrasp.clients.training.perception import SYNTHETIC_CAMERA, TABLE_TOP_Z, render_scene
from stairgrasp.services.perception import (
    Cloud,
    ConfigError,
    FeatureConfig,
    Segment,
    grasp_point_features,
    perceive_geometry,
)
from stairgrasp.services.perception.features import chords, column_tops

SHAPE = FeatureConfig(patch_half_widths=(1, 3, 7, 15), shape=True)
X_AXIS, Y_AXIS = np.array([1.0, 0.0]), np.array([0.0, 1.0])


def _grid(lx: float, ly: float, step: float = 0.005) -> np.ndarray:
    """(S, 2) a filled lx x ly rectangle centred at the origin [m]."""
    xs, ys = np.arange(-lx / 2, lx / 2 + 1e-9, step), np.arange(-ly / 2, ly / 2 + 1e-9, step)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)


def test_chords_measure_the_width_a_hand_closes_across() -> None:
    bar, block = _grid(0.03, 0.20), _grid(0.15, 0.20)
    centre = np.zeros((1, 2))
    dirs = np.stack((X_AXIS, Y_AXIS))
    w_bar, w_block = chords(bar, centre, dirs, 0.01)[0], chords(block, centre, dirs, 0.01)[0]
    assert w_bar[0] == pytest.approx(0.03, abs=0.006) and w_bar[1] == pytest.approx(0.20, abs=0.006)
    assert w_block[0] == pytest.approx(0.15, abs=0.006)
    assert w_bar.min() < 0.5 * w_block.min()  # the narrowest chord separates a thin bar from a wide block


def test_column_top_is_the_local_highest_point() -> None:
    xy = _grid(0.10, 0.10)
    h = np.where(xy[:, 0] > 0.0, 0.08, 0.02)  # a step: the right half 6 cm higher
    q = np.array([[-0.04, 0.0], [0.04, 0.0], [0.0, 0.0]])
    tops = column_tops(xy, h, q, 0.02)
    assert tops[0] == pytest.approx(0.02) and tops[1] == pytest.approx(0.08) and tops[2] == pytest.approx(0.08)


@pytest.mark.parametrize("xy", [np.zeros((0, 2)), np.zeros((1, 2)), np.full((5, 2), 0.3), _grid(0.0, 0.1)])
def test_degenerate_clouds_give_finite_shape_features(xy: np.ndarray) -> None:
    q = np.array([[0.3, 0.3], [0.0, 0.0], [5.0, -5.0]])
    dirs = np.stack((X_AXIS, Y_AXIS, np.array([np.sqrt(0.5), np.sqrt(0.5)])))
    w = chords(xy, q, dirs, 0.01)
    t = column_tops(xy, np.full(len(xy), 0.05), q, 0.02)
    assert w.shape == (3, 3) and np.all(np.isfinite(w)) and np.all(w >= 0.0)
    assert t.shape == (3,) and np.all(np.isfinite(t))


def test_a_segment_of_coincident_points_gives_finite_features() -> None:
    n = 4
    pixels = np.array([[10, 10], [11, 10], [10, 11], [11, 11]], dtype=np.int32)
    p = np.full((n, 3), (0.7, 0.0, 0.8), dtype=np.float32)
    cloud = Cloud(p, pixels, (20, 20))
    seg = Segment(0, np.arange(n), p[0].astype(np.float64), np.eye(3), np.zeros(3), np.zeros(3), 0.05)
    depth = np.zeros((20, 20), np.float32)
    depth[10:12, 10:12] = 1.0
    K = np.array([[100.0, 0, 10], [0, 100.0, 10], [0, 0, 1]])
    idx, X = grasp_point_features(cloud, np.zeros(n, int), np.full(n, 0.05), (seg,), depth, K, SHAPE)
    assert X.shape == (n, len(SHAPE.names)) and np.all(np.isfinite(X))


def _features_of(objects):
    camera = replace(SYNTHETIC_CAMERA, noise_sigma=0.0, dropout=0.0)
    T = camera_pose_looking_at(np.array([0.2, 0.0, 1.55]), np.array([0.75, 0.0, TABLE_TOP_Z]))
    scene = render_scene(objects, T, np.random.default_rng(0), camera)
    geo = perceive_geometry(scene.depth, scene.K, scene.T_world_camera, workspace=scene.workspace)
    idx, X = grasp_point_features(geo.cloud, geo.point_segment, geo.heights, geo.segments, scene.depth, scene.K,
                                  SHAPE)
    return geo, idx, X


def test_rendered_thin_bar_and_wide_block_are_told_apart_by_the_width_feature() -> None:
    z = TABLE_TOP_Z
    _, _, bar = _features_of([("box", [("box", (0.015, 0.10, 0.02), (0.75, 0.0, z + 0.02), 0.3)])])
    _, _, block = _features_of([("box", [("box", (0.08, 0.10, 0.02), (0.75, 0.0, z + 0.02), 0.3)])])
    col = SHAPE.names.index("chord_narrowest")
    assert np.all(np.isfinite(bar)) and np.all(np.isfinite(block))
    assert np.median(bar[:, col]) < 0.045 and np.median(block[:, col]) > 0.10
    assert np.percentile(bar[:, col], 90) < np.percentile(block[:, col], 10)
    top = SHAPE.names.index("column_top")
    assert np.median(bar[:, top]) == pytest.approx(0.04, abs=0.01)


def test_feature_names_name_their_configuration() -> None:
    assert FeatureConfig.for_names(SHAPE.names) == SHAPE
    assert FeatureConfig.for_names(FeatureConfig().names) == FeatureConfig()
    assert len(SHAPE.names) == len(set(SHAPE.names)) == 4 * 8 + 11 + 10
    with pytest.raises(ConfigError, match="no feature configuration"):
        FeatureConfig.for_names(SHAPE.names[:-1])
    with pytest.raises(ConfigError):
        FeatureConfig(chord_slab=0.0)
