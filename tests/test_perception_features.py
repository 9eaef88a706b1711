"""Grasp-point features on known geometry."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stairgrasp.services.perception import FEATURE_NAMES, ConfigError, FeatureConfig, grasp_point_features
from stairgrasp.services.perception import perceive_geometry
from stairgrasp.services.perception.features import _sym3_eig
from stairgrasp.adapters.stair2.camera import camera_pose_looking_at
from stairgrasp.clients.training.perception import SYNTHETIC_CAMERA, TABLE_TOP_Z, render_scene

Z = TABLE_TOP_Z
BOX = ("box", [("box", (0.06, 0.06, 0.05), (0.75, 0.0, Z + 0.05), 0.0)])


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rank=st.integers(0, 3))
def test_closed_form_eigen_matches_numpy(seed: int, rank: int) -> None:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(64, 3, max(rank, 1))) * (rank > 0)
    C = A @ A.transpose(0, 2, 1)
    c6 = np.stack([C[:, 0, 0], C[:, 0, 1], C[:, 0, 2], C[:, 1, 1], C[:, 1, 2], C[:, 2, 2]])
    evals, normal = _sym3_eig(c6)
    w, V = np.linalg.eigh(C)
    scale = max(float(np.abs(w).max()), 1e-12)
    # closed form loses ~half the digits at repeated eigenvalues: still far below the cloud noise
    np.testing.assert_allclose(evals, w[:, ::-1], atol=1e-6 * scale)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-9)
    # the normal spans the smallest eigenvalue's space: C n = lambda_min n
    np.testing.assert_allclose(np.einsum("mij,mj->mi", C, normal), evals[:, 2:3] * normal, atol=1e-6 * scale)


@pytest.fixture(scope="module")
def box_features():
    camera = replace(SYNTHETIC_CAMERA, noise_sigma=0.0, dropout=0.0)
    T = camera_pose_looking_at(np.array([0.2, 0.0, 1.55]), np.array([0.75, 0.0, Z]))
    scene = render_scene([BOX], T, np.random.default_rng(0), camera)
    geo = perceive_geometry(scene.depth, scene.K, scene.T_world_camera, workspace=scene.workspace)
    idx, X = grasp_point_features(geo.cloud, geo.point_segment, geo.heights, geo.segments, scene.depth, scene.K)
    return geo, idx, X


def _col(name: str) -> int:
    return FEATURE_NAMES.index(name)


def test_features_are_finite_and_named(box_features) -> None:
    geo, idx, X = box_features
    assert X.shape == (len(idx), len(FEATURE_NAMES)) and np.all(np.isfinite(X))
    assert set(idx.tolist()) == set(np.flatnonzero(geo.point_segment >= 0).tolist())


def test_top_face_is_flat_and_level_and_the_sides_are_not(box_features) -> None:
    geo, idx, X = box_features
    h = geo.heights[idx]
    top = h > 0.095
    side = (h > 0.02) & (h < 0.07)
    assert top.sum() > 100 and side.sum() > 50
    nz = X[:, _col("normal_z_w3")]
    assert np.median(nz[top]) > 0.99 and np.median(nz[side]) < 0.1
    assert np.median(X[top, _col("top_gap")]) == pytest.approx(0.0, abs=0.005)
    assert np.median(X[side, _col("top_gap")]) > 0.03
    assert X[0, _col("segment_top")] == pytest.approx(0.10, abs=0.005)
    assert X[0, _col("segment_extent_major")] == pytest.approx(0.12, abs=0.02)


def test_boundary_distance_and_edges_mark_the_rim(box_features) -> None:
    geo, idx, X = box_features
    p = geo.cloud.points_world[idx]
    top = geo.heights[idx] > 0.095
    r = np.max(np.abs(p[:, :2] - (0.75, 0.0)), axis=1)  # Chebyshev distance from the box axis
    centre, rim = top & (r < 0.02), top & (p[:, 0] > 0.75 + 0.05)  # rim away from the camera (at x = 0.2)
    assert centre.sum() > 10 and rim.sum() > 10
    b = X[:, _col("boundary_distance")]
    assert b[centre].min() > b[rim].max()
    assert np.median(X[rim, _col("depth_edge")]) > np.median(X[centre, _col("depth_edge")])


def test_feature_config_is_validated() -> None:
    with pytest.raises(ConfigError):
        FeatureConfig(patch_half_widths=())
    with pytest.raises(ConfigError):
        FeatureConfig(patch_half_widths=(0, 3))
