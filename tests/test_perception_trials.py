"""Grasp-point data labelled by simulated trials: deterministic for any number of jobs; the trained model's
file round-trips and is refused by an extractor of other features."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.clients.catalogue import NOVEL_CLASSES
from stairgrasp.clients.training.perception import TRIAL_LABELS, train_on_trials
from stairgrasp.clients.training.perception_trials import (
    PERCEPTION_TRIAL_CLASSES,
    TrialDataset,
    TrialLabelConfig,
    generate_trial_dataset,
)
from stairgrasp.services.perception import ConfigError, FeatureConfig, ModelError, load_model, save_model

SHAPE = FeatureConfig(patch_half_widths=(1, 3, 7, 15), shape=True)
TINY = TrialLabelConfig(tries=1, max_attempts=2, points_per_scene=3)
SEED = 4321  # not the shipped model's seed (0)


@pytest.fixture(scope="module")
def tiny() -> TrialDataset:
    return generate_trial_dataset(SEED, 2, jobs=1, feature_config=SHAPE, config=TINY)


def test_trial_dataset_is_the_same_for_any_jobs(tiny: TrialDataset) -> None:
    again = generate_trial_dataset(SEED, 2, jobs=2, feature_config=SHAPE, config=TINY)
    assert len(tiny) > 0 and tiny.X.shape == (len(tiny), len(SHAPE.names)) and np.all(np.isfinite(tiny.X))
    for a, b in ((tiny.X, again.X), (tiny.y, again.y), (tiny.with_candidates, again.with_candidates),
                 (tiny.scene_ids, again.scene_ids)):
        np.testing.assert_array_equal(a, b)
    assert tiny.meta == again.meta
    assert set(np.unique(tiny.y)) <= {0, 1} and np.all(tiny.y <= tiny.with_candidates)  # held needs a candidate
    for s in tiny.meta["scenes"]:
        assert s["held"] <= s["with_candidates"] <= s["points"] <= TINY.points_per_scene
        assert s["trials"] <= s["points"] * TINY.tries


def test_trial_scenes_hold_none_of_the_benchmark_classes() -> None:
    assert not {c.name for c in PERCEPTION_TRIAL_CLASSES} & {c.name for c in NOVEL_CLASSES}
    with pytest.raises(ConfigError):
        TrialLabelConfig(tries=3, max_attempts=2)


def _fake(n: int = 120, seed: int = 0) -> TrialDataset:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, len(SHAPE.names)))
    y = (X[:, 0] + 0.5 * rng.normal(size=n) > 0).astype(np.int64)
    meta = {"n_scenes": 4, "seed": seed, "stream": 3, "classes": ["block"], "config": {"tries": 3}, "scenes": []}
    return TrialDataset(X, y, np.ones(n, bool), np.arange(n) % 4, np.array(["block"] * n), SHAPE.names, meta)


def test_trial_model_is_deterministic_round_trips_and_is_refused_for_other_features(tmp_path) -> None:
    data = _fake()
    a, b = train_on_trials(data), train_on_trials(data)
    assert a.sha256 == b.sha256 and a.metadata["labels"] == TRIAL_LABELS
    path = save_model(a, tmp_path / "m.json")
    save_model(b, tmp_path / "n.json")
    assert path.read_bytes() == (tmp_path / "n.json").read_bytes()
    loaded = load_model(path, feature_names=SHAPE.names)
    assert loaded.sha256 == a.sha256 and loaded.feature_names == SHAPE.names
    np.testing.assert_array_equal(loaded.predict_proba(data.X), a.predict_proba(data.X))
    assert np.mean((loaded.predict_proba(data.X) >= 0.5) == data.y) > 0.7
    other = FeatureConfig(patch_half_widths=(1, 3, 7), shape=False)
    with pytest.raises(ModelError, match="differ"):
        load_model(path, feature_names=other.names)
