"""The logistic selection model: training, cross-validation, the JSON file, and a sensible preference on plates."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stairgrasp.services.robot_model.hand import Sphere
from stairgrasp.services.robot_model.hand_geometry import HandGeometry
from stairgrasp.services.selection import (FEATURE_NAMES, MODEL_VERSION, SelectionError,
                                           compute_features, cross_validate, load_model, save_model, score, train)

GEOM = HandGeometry(grasp_sphere=Sphere(0.05, 0.05), region_sphere=Sphere(0.10, 0.10),
                    fingertip_extension_open=0.10, fingertip_extension_closed=0.06, hand_half_height=0.05)


def _plate(rng: np.random.Generator, radius: float, centre: np.ndarray, n: int = 1500) -> np.ndarray:
    """A horizontal plate 1 cm thick: points on its two faces and rim [m]."""
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.choice([-0.005, 0.005], n) + rng.normal(0, 0.001, n)
    return centre + np.c_[r * np.cos(a), r * np.sin(a), z]


def _rim_grasp(rng: np.random.Generator, radius: float, centre: np.ndarray, across_normal: bool) -> np.ndarray:
    """A palm approaching the rim horizontally; closing across the plate's normal (good) or along its face."""
    a = rng.uniform(0, 2 * np.pi)
    radial = np.array([np.cos(a), np.sin(a), 0.0])
    out = -radial
    up = np.array([0.0, 0.0, 1.0])
    tangent = np.cross(up, out)
    x = up if across_normal else tangent
    tilt = rng.normal(0, 0.1, 3)  # about 6 deg of noise
    K = np.array([[0, -tilt[2], tilt[1]], [tilt[2], 0, -tilt[0]], [-tilt[1], tilt[0], 0]])
    R = np.stack([x, np.cross(out, x), out], axis=1)
    U, _, Vt = np.linalg.svd((np.eye(3) + K) @ R)
    R = U @ Vt
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centre + radius * radial - rng.uniform(0.03, 0.07) * out + rng.normal(0, 0.005, 3)
    return T


def _plate_set(seed: int, plates: int, per_plate: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X, y, group = [], [], []
    for k in range(plates):
        radius = rng.uniform(0.09, 0.14)
        centre = np.array([0.6, 0.0, 0.75]) + rng.normal(0, 0.05, 3)
        cloud = _plate(rng, radius, centre)
        labels = np.arange(2 * per_plate) % 2
        T = np.stack([_rim_grasp(rng, radius, centre, bool(lab)) for lab in labels])
        X.append(compute_features(cloud, T, GEOM))
        y.append(labels)
        group.append(np.full(len(labels), k))
    return np.concatenate(X), np.concatenate(y), np.concatenate(group)


def test_model_prefers_closing_across_a_plate_over_along_its_face() -> None:
    X, y, _ = _plate_set(seed=0, plates=12, per_plate=5)
    model = train(X, y, seed=0)
    Xt, yt, group = _plate_set(seed=1, plates=6, per_plate=5)
    p = score(model, Xt)
    assert np.all((p >= 0) & (p <= 1))
    # On every unseen plate, each good grasp outranks each bad one.
    for k in np.unique(group):
        on = group == k
        assert p[on & (yt == 1)].min() > p[on & (yt == 0)].max()
    cv = cross_validate(np.r_[X, Xt], np.r_[y, yt], folds=10, seed=0)
    assert cv.test_accuracy >= 0.95 and cv.train_accuracy >= 0.95
    assert cv.fold_test_accuracy.shape == (10,)


def test_cross_validation_reports_error_rates_on_a_constructed_set() -> None:
    rng = np.random.default_rng(7)
    n = 400
    X = rng.normal(size=(n, len(FEATURE_NAMES)))
    w = np.zeros(len(FEATURE_NAMES))
    w[[0, 4, 9]] = [2.0, -1.5, 1.0]
    y = (X @ w + rng.normal(0, 0.8, n) > 0).astype(int)
    cv = cross_validate(X, y, folds=10, seed=3)
    noise_free = np.mean((X @ w > 0) == y)  # the Bayes-optimal accuracy on this sample
    assert 0.8 <= cv.test_accuracy <= cv.train_accuracy + 0.05
    assert cv.test_accuracy <= noise_free + 0.05
    assert 0.0 < cv.false_positive_rate < 0.25 and 0.0 < cv.false_negative_rate < 0.25
    # Same seed, same folds, same numbers.
    again = cross_validate(X, y, folds=10, seed=3)
    np.testing.assert_array_equal(again.fold_test_accuracy, cv.fold_test_accuracy)
    assert again.false_positive_rate == cv.false_positive_rate
    model = train(X, y, seed=0)
    assert np.corrcoef(model.coef, w)[0, 1] > 0.9


def test_model_file_round_trips_and_detects_tampering(tmp_path) -> None:
    rng = np.random.default_rng(2)
    X = rng.normal(size=(60, 19))
    y = (X[:, 0] > 0).astype(int)
    model = train(X, y, seed=0)
    path = tmp_path / "selection.json"
    digest = save_model(model, path)
    data = json.loads(path.read_text())
    assert data["sha256"] == digest and data["version"] == MODEL_VERSION
    assert data["feature_names"] == list(FEATURE_NAMES)
    loaded = load_model(path)
    np.testing.assert_array_equal(score(loaded, X), score(model, X))

    data["coef"][0] += 1.0
    path.write_text(json.dumps(data))
    with pytest.raises(SelectionError, match="sha256"):
        load_model(path)
    data["version"] = MODEL_VERSION + 1
    path.write_text(json.dumps(data))
    with pytest.raises(SelectionError, match="version"):
        load_model(path)


def test_training_input_is_validated() -> None:
    X = np.zeros((10, 19))
    with pytest.raises(SelectionError, match="both"):
        train(X, np.ones(10), seed=0)
    with pytest.raises(SelectionError, match="0 \\(bad"):
        train(X, np.full(10, 2), seed=0)
    with pytest.raises(SelectionError, match="columns"):
        train(np.zeros((10, 3)), np.arange(10) % 2, seed=0)
    with pytest.raises(SelectionError, match="shape"):
        score(train(np.random.default_rng(0).normal(size=(10, 19)), np.arange(10) % 2), np.zeros((2, 5)))
