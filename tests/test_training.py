"""Selection training data from real simulated trials, and the shipped model on its held-out set."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stairgrasp.adapters.stair2.trials import Grasp, run_trial
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients.catalogue import SINGLE_CLASSES, SIZE_RANGES
from stairgrasp.clients.simloop import stratified_order
from stairgrasp.clients.training.selection import (cv_table, default_holdout_path, evaluate_models, holdout_metrics,
                                                   load_holdout)
from stairgrasp.clients.training.shapes import DENSITY, FRICTION, TRAINING_SHAPES
from stairgrasp.clients.training.selection_data import (
    Dataset,
    DatasetConfig,
    DatasetError,
    generate_selection_dataset,
    scene_samples,
    training_scene,
)
from stairgrasp.services.selection import FEATURE_NAMES, cross_validate, feature_names_of, load_model, score
from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

TINY = DatasetConfig(good_per_object=2, bad_per_object=2, max_trials=5, give_up_after=5, max_attempts=20,
                     classes=("box", "cylinder"))
SEED = 12345  # not the shipped model's seed (0)


@pytest.fixture(scope="module")
def tiny() -> Dataset:
    return generate_selection_dataset(seed=SEED, n_scenes=2, jobs=1, config=TINY)


def test_dataset_has_finite_features_and_trial_labels(tiny: Dataset) -> None:
    assert tiny.X.shape == (len(tiny), 19) and tiny.X_cn.shape == (len(tiny), 22)
    assert tiny.X_full.shape == (len(tiny), 36)
    assert len(tiny) > 0 and np.all(np.isfinite(tiny.X)) and np.all(np.isfinite(tiny.X_cn))
    assert np.all(np.isfinite(tiny.X_full))
    assert set(np.unique(tiny.y)) <= {0, 1}
    np.testing.assert_array_equal(tiny.X_cn[:, :19], tiny.X)
    np.testing.assert_array_equal(tiny.X_full[:, :22], tiny.X_cn)
    for s in tiny.meta["scenes"]:
        mine = tiny.scene_ids == s["scene"]
        assert s["good"] == int(tiny.y[mine].sum()) <= TINY.good_per_object
        assert s["bad"] == int((tiny.y[mine] == 0).sum()) <= TINY.bad_per_object
        assert s["good"] + s["bad"] <= s["trials"] <= TINY.max_trials
    assert list(tiny.object_classes[tiny.scene_ids == 0]) == ["box"] * int((tiny.scene_ids == 0).sum())


def test_labels_replay_as_the_trials_they_came_from() -> None:
    samples = scene_samples(SEED, 0, TINY)
    assert len(samples.y) > 0
    scene, world_seed = training_scene(SEED, 0, TINY.classes)
    with SimWorld(scene, seed=world_seed) as world:
        for k in range(len(samples.y)):
            world.reset(seed=world_seed)
            r = run_trial(world, Grasp(samples.q_arm[k], samples.spreads[k], float(samples.openings[k])), fast=True)
            assert int(r.held) == samples.y[k]


def test_same_seed_same_data_for_any_jobs(tiny: Dataset) -> None:
    again = generate_selection_dataset(seed=SEED, n_scenes=2, jobs=2, config=TINY)
    np.testing.assert_array_equal(again.X, tiny.X)
    np.testing.assert_array_equal(again.X_cn, tiny.X_cn)
    np.testing.assert_array_equal(again.X_full, tiny.X_full)
    np.testing.assert_array_equal(again.y, tiny.y)
    np.testing.assert_array_equal(again.scene_ids, tiny.scene_ids)
    assert again.meta["scenes"] == tiny.meta["scenes"]


def test_training_shapes_are_broad_and_not_the_benchmarks() -> None:
    rng = np.random.default_rng(0)
    assert len(TRAINING_SHAPES) >= 10
    bench_builders = {c.build for c in SINGLE_CLASSES}
    types = set()
    for cls in TRAINING_SHAPES:
        assert cls.build not in bench_builders
        specs = [cls.build(rng) for _ in range(5)]
        types |= {s["shape"]["type"] for s in specs}
        assert all(DENSITY[0] <= s["density"] <= DENSITY[1] and FRICTION[0] <= s["friction"] <= FRICTION[1] <= 1.0
                   for s in specs)
        assert len({json.dumps(s["shape"], sort_keys=True) for s in specs}) == 5  # varied instances
    assert {"box", "cylinder", "sphere", "ellipsoid", "plate", "L", "U", "cup", "bowl", "capsule"} <= types
    assert SIZE_RANGES  # the catalogue's old training ranges are still there for its own users
    a, _ = training_scene(3, 7)
    b, _ = training_scene(3, 7)
    c, _ = training_scene(3, 7, stream=1)
    assert a == b and a != c
    assert a.objects[0].name == TRAINING_SHAPES[7 % len(TRAINING_SHAPES)].name and a.name == "train_3_0_7"
    with pytest.raises(DatasetError, match="unknown object class"):
        training_scene(3, 0, ("teapot",))


def test_every_training_draw_is_a_valid_scene() -> None:
    """Every instance the training distribution draws loads as a scene (an L or U drawn with bars wider than a
    third of their length once stopped a held-out set's generation)."""
    from stairgrasp.clients.training.selection_data import CLASSES

    for stream in (0, 1):
        for index in range(40 * len(CLASSES)):
            scene, _ = training_scene(0, index, stream=stream)  # raises SceneError on an invalid draw
            assert len(scene.objects) == 1


def test_stratified_order_cycles_over_points() -> None:
    point_index = np.array([0, 0, 0, 0, 1, 1, 2])
    order = stratified_order(point_index, np.random.default_rng(1))
    assert sorted(order.tolist()) == list(range(7))
    assert sorted(point_index[order[:3]].tolist()) == [0, 1, 2]  # one candidate of each point first


def _fake(y: np.ndarray, objects: np.ndarray) -> Dataset:
    n = len(y)
    X = np.arange(n * 19, dtype=float).reshape(n, 19)
    return Dataset(X, np.c_[X, np.zeros((n, 3))], y, objects, objects.copy(), np.array(["block"] * n),
                   {"config": {"classes": ["block"]}})


def test_balanced_keeps_the_minority_and_spreads_the_majority() -> None:
    y = np.array([1, 0, 0, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0])
    objects = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2])
    b = _fake(y, objects).balanced(seed=4)
    assert int(b.y.sum()) == 3 and len(b) == 6
    assert set(np.unique(b.object_ids[b.y == 0]).tolist()) == {0, 1, 2}  # one bad of each object
    assert np.all(np.diff(b.X[:, 0]) > 0)  # scene order kept
    np.testing.assert_array_equal(_fake(y, objects).balanced(seed=4).X, b.X)


def test_config_is_validated() -> None:
    with pytest.raises(DatasetError, match="max_trials"):
        DatasetConfig(max_trials=0)
    with pytest.raises(DatasetError, match="classes"):
        DatasetConfig(classes=("plate", "vase"))
    with pytest.raises(DatasetError, match="n_scenes"):
        generate_selection_dataset(n_scenes=0)


def test_shipped_model_loads_and_beats_chance_on_held_out_scenes() -> None:
    model = load_model(SHIPPED_MODEL_PATH)
    assert model.feature_names == feature_names_of(model.feature_set)
    X, y, doc = load_holdout(default_holdout_path(SHIPPED_MODEL_PATH))
    shipped = json.loads(SHIPPED_MODEL_PATH.read_text())
    assert doc["model_sha256"] == shipped["sha256"]  # produced by the same run as the model
    assert doc["stream"] != 0 and X.shape == (len(y), len(model.feature_names)) and 0 < y.sum() < len(y)
    assert doc.get("feature_set", "seed") == model.feature_set
    p_good = score(model, X)
    m = holdout_metrics(p_good, y)
    assert m["balanced_accuracy"] > 0.5 and m["auc"] > 0.6  # better than chance, and ranks held above failed
    assert m["brier"] < m["brier_constant"] + 0.02  # not worse than a constant at the held-out base rate
    if "scenes" in doc:  # within a scene (what selection does), its best-scored candidate beats a random one
        from stairgrasp.clients.training.selection import scene_top1

        top1, chance, n = scene_top1(p_good, y, np.asarray(doc["scenes"]))
        assert n >= 5 and top1 > chance


def test_evaluate_models_is_reproducible_on_a_tiny_run(tiny: Dataset) -> None:
    if np.bincount(tiny.y, minlength=2).min() < 2:
        pytest.fail("the tiny run gave fewer than 2 good or bad labels; pick another SEED")
    # the CV's folds are grouped by scene: the tiny run's two scenes twice over (as four scenes) give it two
    # scenes of each label to split
    n = int(tiny.scene_ids.max()) + 1
    twice = Dataset(np.vstack([tiny.X] * 2), np.vstack([tiny.X_cn] * 2), np.concatenate([tiny.y] * 2),
                    np.concatenate([tiny.object_ids, tiny.object_ids + n]),
                    np.concatenate([tiny.scene_ids, tiny.scene_ids + n]),
                    np.concatenate([tiny.object_classes] * 2), tiny.meta, np.vstack([tiny.X_full] * 2))
    a = evaluate_models(twice, tiny, seed=0, folds=2)
    b = evaluate_models(twice, tiny, seed=0, folds=2)
    for name in ("seed", "full"):
        assert a[name]["cv"] == b[name]["cv"]
        np.testing.assert_array_equal(a[name]["model"].coef, b[name]["model"].coef)
        assert 0.0 <= a[name]["holdout"]["brier"] <= 1.0


def test_cv_table_prints_the_seed_numbers() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 19))
    y = (X[:, 0] + 0.3 * rng.normal(size=40) > 0).astype(int)
    table = cv_table({"19 features": cross_validate(X, y, folds=10, seed=0)})
    assert "seed 001" in table and "85%" in table and "14%" in table
    assert table.splitlines()[2].startswith("19 features")


def test_grouped_cross_validation_keeps_each_scene_in_one_fold() -> None:
    """Scene-grouped CV tests each fold on scenes it never trained on; near copies inside a scene make
    ungrouped CV optimistic, grouped CV is not fooled by them."""
    rng = np.random.default_rng(3)
    scenes = np.repeat(np.arange(40), 10)
    centre = rng.normal(size=(40, 5))  # each scene's samples are near copies of one another
    X = centre[scenes] + 0.01 * rng.normal(size=(400, 5))
    y = (rng.random(40) < 0.5).astype(int)[scenes]  # the label is the scene's, unrelated to the features
    grouped = cross_validate(X, y, folds=5, seed=0, groups=scenes)
    ungrouped = cross_validate(X, y, folds=5, seed=0)
    assert grouped.test_accuracy < 0.7  # chance: nothing carries over between scenes
    assert grouped.test_accuracy < ungrouped.test_accuracy
    with pytest.raises(Exception, match="groups must have shape"):
        cross_validate(X, y, folds=5, seed=0, groups=scenes[:10])


def test_dataset_file_round_trip_and_validation(tiny: Dataset, tmp_path) -> None:
    from stairgrasp.clients.training.selection import dataset_path
    from stairgrasp.clients.training.selection_data import load_dataset, save_dataset

    path = dataset_path(tmp_path, SEED, 2, TINY, 0)
    assert path != dataset_path(tmp_path, SEED, 2, DatasetConfig(), 0)  # another configuration, another file
    save_dataset(tiny, path)
    back = load_dataset(path)
    for name in ("X", "X_cn", "X_full", "y", "scene_ids", "object_classes"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tiny, name))
    assert back.meta == json.loads(json.dumps(tiny.meta))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a dataset")
    with pytest.raises(DatasetError, match="not a selection dataset"):
        load_dataset(bad)
    np.savez(bad.open("wb"), meta=np.array('{"format": "stairgrasp.selection.dataset"}'), y=np.zeros(3))
    with pytest.raises(DatasetError, match="missing arrays"):
        load_dataset(bad)


def test_scene_top1_ranks_within_scenes() -> None:
    from stairgrasp.clients.training.selection import scene_top1

    groups = np.array([0, 0, 0, 1, 1, 1, 2, 2])
    y = np.array([1, 0, 0, 0, 1, 0, 0, 0])  # scene 2 has no good label: not counted
    p = np.array([0.9, 0.1, 0.2, 0.8, 0.3, 0.1, 0.9, 0.5])
    top1, chance, n = scene_top1(p, y, groups)
    assert (top1, n) == (0.5, 2) and chance == pytest.approx(1 / 3)


def test_cluttered_training_scenes() -> None:
    """Scenes of several procedural objects placed close together, labelled by "an object was held"."""
    scene, world_seed = training_scene(SEED, 2, TINY.classes, objects=3)
    again, _ = training_scene(SEED, 2, TINY.classes, objects=3)
    assert scene == again and len(scene.objects) == 3
    assert [o.name for o in scene.objects] == ["box_0", "cylinder_1", "box_2"]  # consecutive classes from index 2
    assert training_scene(SEED, 2, TINY.classes)[0].objects[0].name == "box"  # one object: as before
    config = DatasetConfig(good_per_object=2, bad_per_object=2, max_trials=4, give_up_after=4, max_attempts=16,
                           classes=("box", "cylinder"), objects_per_scene=3)
    data = generate_selection_dataset(seed=SEED, n_scenes=1, jobs=1, config=config)
    assert data.meta["scenes"][0]["objects"] == ["box_0", "cylinder_1", "box_2"]
    assert data.meta["config"]["objects_per_scene"] == 3
    assert len(data) > 0 and np.all(np.isfinite(data.X_full)) and set(np.unique(data.y)) <= {0, 1}
    with pytest.raises(DatasetError, match="objects_per_scene"):
        DatasetConfig(objects_per_scene=7)
