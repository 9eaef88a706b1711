"""The grasp-point classifier: the shipped model beats uniform sampling on held-out scenes; the proxy, NMS,
the model file format and deterministic training."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from stairgrasp.services.perception import (
    FEATURE_NAMES,
    ModelError,
    load_model,
    nms_top_k,
    perceive,
    save_model,
)
from stairgrasp.clients.training.perception import (
    Dataset,
    build_dataset,
    graspable_proxy,
    label_scene_points,
    random_scene,
    rebuild_shipped_model,
    sample_box_surface,
    sample_cylinder_surface,
    synthetic_training_scenes,
    train,
)

HELD_OUT = range(10**6, 10**6 + 12)  # training scenes come from synthetic_training_scenes(0, n): other seeds


def test_shipped_model_beats_uniform_sampling_on_held_out_scenes() -> None:
    model = load_model(feature_names=FEATURE_NAMES)
    top_share, uniform_share = [], []
    for seed in HELD_OUT:
        scene = random_scene(seed)
        result = perceive(scene, workspace=scene.workspace, model=model)
        gp = result.grasp_points
        assert len(gp) > 0
        top_share.append(label_scene_points(scene, gp.pixels, gp.points_world).mean())
        scored = result.scored_indices
        uniform_share.append(
            label_scene_points(scene, result.cloud.pixels[scored], result.cloud.points_world[scored]).mean()
        )
    # the share of the top-20 that are graspable vs the expected share of 20 uniformly drawn object points
    assert np.mean(top_share) > np.mean(uniform_share) + 0.2
    assert np.mean(top_share) > 0.85


def _box_surface(half, z_bottom=0.75, yaw=0.2):
    rng = np.random.default_rng(0)
    return sample_box_surface(half, (0.7, 0.0, z_bottom + half[2]), yaw, rng, 40000.0)


def test_proxy_small_box_top_is_graspable_but_its_bottom_is_not() -> None:
    surface = _box_surface((0.04, 0.05, 0.10))  # 8 x 10 x 20 cm
    top, bottom = np.array([[0.7, 0.0, 0.95]]), np.array([[0.7 + 0.04, 0.0, 0.77]])
    assert graspable_proxy(top, surface)[0]
    assert not graspable_proxy(bottom, surface)[0]


def test_proxy_rejects_wide_and_too_large_objects() -> None:
    wide = _box_surface((0.11, 0.11, 0.05))  # 22 x 22 cm: every chord through the centre exceeds 15 cm
    assert not graspable_proxy(np.array([[0.7, 0.0, 0.85]]), wide)[0]
    huge = _box_surface((0.2, 0.03, 0.05))  # 40 cm long: too large even though 6 cm thin
    assert not graspable_proxy(np.array([[0.7, 0.0, 0.85]]), huge)[0]
    rng = np.random.default_rng(1)
    can = sample_cylinder_surface((0.035, 0.06), (0.7, 0.0, 0.81), 0.0, rng, 40000.0)
    assert graspable_proxy(np.array([[0.7, 0.035, 0.86]]), can)[0]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 25), radius=st.floats(0.0, 0.1))
def test_nms_keeps_the_best_spread_out_points(seed: int, k: int, radius: float) -> None:
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 0.3, (300, 3))
    scores = rng.random(300)
    chosen = nms_top_k(p, scores, k, radius)
    assert 1 <= len(chosen) <= k and chosen[0] == int(np.argmax(scores))
    assert np.all(np.diff(scores[chosen]) <= 0)
    d = np.linalg.norm(p[chosen, None] - p[None, chosen], axis=2) + np.eye(len(chosen))
    assert np.all(d >= radius)
    if len(chosen) < k:  # stopped early: every other point is suppressed by a better chosen one
        others = np.setdiff1d(np.arange(300), chosen)
        near = np.linalg.norm(p[others, None] - p[None, chosen], axis=2) < radius
        assert np.all(near.any(axis=1))


def _small_dataset(seed: int = 3, n: int = 3) -> Dataset:
    return build_dataset(synthetic_training_scenes(seed, n))


def test_numpy_scoring_equals_the_sklearn_pipeline() -> None:
    data = _small_dataset()
    model = train(data, FEATURE_NAMES, seed=0)
    pipe = Pipeline([("s", StandardScaler()), ("l", LogisticRegression(class_weight="balanced", max_iter=2000))])
    pipe.fit(data.X, data.y.astype(int))
    np.testing.assert_allclose(model.predict_proba(data.X), pipe.predict_proba(data.X)[:, 1], atol=1e-9)


def test_training_is_deterministic_and_the_file_round_trips(tmp_path) -> None:
    data = _small_dataset()
    a, b = train(data, FEATURE_NAMES, seed=0), train(data, FEATURE_NAMES, seed=0)
    assert a.sha256 == b.sha256
    path = save_model(a, tmp_path / "m.json")
    loaded = load_model(path, feature_names=FEATURE_NAMES)
    assert loaded.sha256 == a.sha256
    np.testing.assert_array_equal(loaded.predict_proba(data.X[:50]), a.predict_proba(data.X[:50]))


def test_rebuild_is_deterministic(tmp_path) -> None:
    a = rebuild_shipped_model(tmp_path / "a.json", seed=5, n_scenes=2, labels="proxy")
    b = rebuild_shipped_model(tmp_path / "b.json", seed=5, n_scenes=2, labels="proxy")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes() and a.sha256 == b.sha256


def test_tampered_or_foreign_model_files_are_refused(tmp_path) -> None:
    model = load_model()
    path = save_model(model, tmp_path / "m.json")
    doc = json.loads(path.read_text())
    doc["model"]["intercept"] += 1.0
    (tmp_path / "t.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="sha256"):
        load_model(tmp_path / "t.json")
    with pytest.raises(ModelError):
        load_model(path, feature_names=FEATURE_NAMES[:-1])
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ModelError):
        load_model(tmp_path / "bad.json")
    with pytest.raises(ModelError):
        load_model(tmp_path / "missing.json")


def test_shipped_model_records_version_and_training() -> None:
    model = load_model(feature_names=FEATURE_NAMES)
    assert model.version and model.metadata["labels"] == "training.graspable_proxy"
    assert model.metadata["n_samples"] > 10000
