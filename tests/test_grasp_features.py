"""The grasp features (``services/selection/grasp_features.py``) on analytic clouds: a box between the fingers,
off-centre, with another object in the hand's way, and the columns that pass through."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.clients.simloop import stair2_robot
from stairgrasp.services.robot_model.hand_geometry import HandGeometry
from stairgrasp.services.selection import (GRASP_FEATURE_NAMES, CloudIndex, SelectionError, compute_features,
                                           feature_names, feature_set_config)

BOX = np.array([0.06, 0.08, 0.10])  # full extents [m]: 6 cm along world x (the closing direction below)
TOP = 0.75 + BOX[2]  # the box stands on a table at 0.75 m


def _box_surface(rng: np.random.Generator, centre_xy: np.ndarray, size: np.ndarray, n: int = 3000) -> np.ndarray:
    """Points on the five visible faces of a box standing on the table (n, 3) [m]."""
    lo = np.array([*(centre_xy - size[:2] / 2), 0.75])
    hi = lo + size
    p = rng.uniform(lo, hi, size=(n, 3))
    face = rng.integers(5, size=n)
    for k, (axis, side) in enumerate([(0, lo), (0, hi), (1, lo), (1, hi), (2, hi)]):
        p[face == k, axis] = side[axis]
    return p


def _scene(rng: np.random.Generator, other: bool = False) -> tuple[np.ndarray, np.ndarray]:
    table = np.column_stack([rng.uniform(0.3, 0.9, 4000), rng.uniform(-0.3, 0.3, 4000), np.full(4000, 0.75)])
    box = _box_surface(rng, np.array([0.6, 0.0]), BOX)
    parts, labels = [table, box], [np.full(len(table), -1), np.zeros(len(box), int)]
    if other:  # a small block 2 cm beyond the box's +x face, inside the open hand's sweep
        o = _box_surface(rng, np.array([0.6 + BOX[0] / 2 + 0.035, 0.0]), np.array([0.03, 0.03, 0.10]), 800)
        parts.append(o)
        labels.append(np.ones(len(o), int))
    return np.vstack(parts), np.concatenate(labels).astype(np.int32)


def _top_down(x: float, y: float, z: float) -> np.ndarray:
    """A palm pose over (x, y) at height z: out = -world z, closing = world x."""
    T = np.eye(4)
    out, closing = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])
    T[:3, 0], T[:3, 2] = closing, out
    T[:3, 1] = np.cross(out, closing)
    T[:3, 3] = (x, y, z)
    return T


def _features(cloud, labels, T, openings=None, standoffs=None, spread=None) -> dict[str, np.ndarray]:
    geom = HandGeometry.from_hand(stair2_robot().hand)
    config = feature_set_config("rank")
    m = len(T)
    X = compute_features(CloudIndex(cloud), np.asarray(T), geom, config,
                         openings=np.zeros(m) if openings is None else openings, labels=labels,
                         standoffs=standoffs, spread_share=spread)
    names = feature_names(config)
    assert X.shape == (m, len(names)) and np.all(np.isfinite(X))
    return {n: X[:, names.index(n)] for n in GRASP_FEATURE_NAMES}


def test_a_centred_top_down_grasp_meets_the_box_on_both_sides() -> None:
    cloud, labels = _scene(np.random.default_rng(0))
    f = _features(cloud, labels, [_top_down(0.6, 0.0, TOP + 0.02)])
    assert f["hand_two_sided"][0] == 1.0
    assert f["hand_width"][0] == pytest.approx(BOX[0], abs=0.004)
    assert f["hand_offset_x"][0] < 0.003
    assert f["hand_depth_near"][0] == pytest.approx(0.02, abs=0.003)  # the palm 2 cm above the top
    assert f["approach_down"][0] == pytest.approx(1.0) and f["closing_vertical"][0] == pytest.approx(0.0)
    assert f["other_log_points"][0] == 0.0
    assert f["segment_height"][0] == pytest.approx(BOX[2], abs=0.01)
    assert f["contact_log_patch"][0] > np.log(5)  # both finger sides meet a face, not a point


def test_an_off_centre_grasp_and_one_beside_the_box() -> None:
    cloud, labels = _scene(np.random.default_rng(1))
    f = _features(cloud, labels, [_top_down(0.62, 0.0, TOP + 0.02), _top_down(0.6 + BOX[0] / 2 + 0.06, 0.0,
                                                                              TOP + 0.02)])
    assert f["hand_offset_x"][0] == pytest.approx(0.02, abs=0.004)
    assert f["hand_two_sided"][0] == 1.0
    # 6 cm beyond the +x face: the box is on the hand's -x side only
    assert f["hand_two_sided"][1] == 0.0 and f["hand_offset_x"][1] > 0.04


def test_another_object_in_the_hand_is_counted() -> None:
    cloud, labels = _scene(np.random.default_rng(2), other=True)
    alone, labels_alone = _scene(np.random.default_rng(2))
    T = [_top_down(0.6, 0.0, TOP + 0.02)]
    assert _features(cloud, labels, T)["other_log_points"][0] > np.log(10)
    assert _features(alone, labels_alone, T)["other_log_points"][0] == 0.0


def test_poses_shared_by_several_rows_and_the_pass_through_columns() -> None:
    cloud, labels = _scene(np.random.default_rng(3))
    T = [_top_down(0.6, 0.0, TOP + 0.02)] * 3
    f = _features(cloud, labels, T, openings=np.array([0.0, 0.5, 0.9]), standoffs=np.array([0.01, 0.02, 0.03]),
                  spread=np.array([0.0, 0.5, 1.0]))
    for name in GRASP_FEATURE_NAMES[:11]:  # the pose's columns: the same for the three rows
        assert np.all(f[name] == f[name][0]), name
    np.testing.assert_allclose(f["standoff"], [0.01, 0.02, 0.03])
    np.testing.assert_allclose(f["spread_share"], [0.0, 0.5, 1.0])
    aperture = 0.15 * (1 - np.array([0.0, 0.5, 0.9]))
    np.testing.assert_allclose(f["width_over_aperture"], f["hand_width"] / np.maximum(aperture, 0.01))


def test_without_labels_the_region_stands_in_and_bad_inputs_are_refused() -> None:
    cloud, labels = _scene(np.random.default_rng(4))
    T = [_top_down(0.6, 0.0, TOP + 0.02)]
    f = _features(cloud, None, T)
    assert f["hand_two_sided"][0] == 1.0 and f["other_log_points"][0] == 0.0
    with pytest.raises(SelectionError, match="standoffs"):
        _features(cloud, labels, T, standoffs=np.array([np.nan]))
    with pytest.raises(SelectionError, match="spread_share"):
        _features(cloud, labels, T, spread=np.zeros(2))
