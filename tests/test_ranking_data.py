"""The ranking data (``clients/training/ranking_data.py``): shards that hold what a feature needs, the same for
any number of jobs, resumable, refused when of another configuration or malformed; and the ranker fitted on
them (``clients/training/ranker.py``) judged per scene."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.clients.training.ranking_data import (FAILURES, RankingDataConfig, RankingDataError, generate,
                                                      load_shard, load_shards, ranking_scene, shard_path)

SEED = 3
TINY = RankingDataConfig(max_trials=3, max_attempts=6, give_up_after=3)


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    one = tmp_path_factory.mktemp("one")
    two = tmp_path_factory.mktemp("two")
    generate(one, seed=SEED, n_scenes=2, jobs=1, config=TINY, first=6)  # scenes 6 (an L) and 7 (clutter)
    generate(two, seed=SEED, n_scenes=2, jobs=2, config=TINY, first=6)
    return one, two


def test_shards_are_the_same_for_any_jobs_and_hold_what_features_need(shards) -> None:
    one, two = shards
    a, b = load_shards(one), load_shards(two)
    assert [s.summary["scene"] for s in a] == [6, 7]
    for x, y in zip(a, b):
        assert x.summary == y.summary
        for name in ("cloud", "point_segment", "T_world_palm", "q", "opening", "held", "robust", "X_full"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))
    s = a[0]
    assert "guide" not in s.summary["config"] and "guided_rows" not in s.summary  # unguided data as before
    assert len(s.cloud) == len(s.point_segment) > 1000 and s.plane.shape == (4,)
    assert 0 < len(s.held) <= TINY.max_attempts and s.labelled.sum() <= TINY.max_trials
    assert np.all(s.robust[s.held == 0] == -1)  # the robustness trial runs for held candidates only
    assert np.all(np.isin(s.robust[s.held == 1], (0, 1)))
    assert set(FAILURES[f] for f in s.failure[s.held == 0]) <= {"pregrasp", "close", "lift", "shake"}
    assert a[1].summary["class"] == "clutter" and len(a[1].summary["classes"]) >= 2


def test_the_features_recomputed_from_a_shard_are_the_services(shards) -> None:
    from stairgrasp.clients.training.ranker import shard_features

    s = load_shards(shards[0])[0]
    X = shard_features(s, "rank")
    assert X.shape == (len(s.held), 56)
    np.testing.assert_allclose(X[:, :36], s.X_full, atol=1e-6)  # the full set as computed at generation


def test_generation_resumes_and_refuses_another_configuration(shards, tmp_path) -> None:
    one, _ = shards
    before = shard_path(one, 6).stat().st_mtime_ns
    generate(one, seed=SEED, n_scenes=2, jobs=1, config=TINY, first=6)  # nothing to do: both shards are there
    assert shard_path(one, 6).stat().st_mtime_ns == before
    with pytest.raises(RankingDataError, match="another seed or configuration"):
        generate(one, seed=SEED, n_scenes=1, jobs=1, config=RankingDataConfig(max_trials=4, max_attempts=6,
                                                                              give_up_after=3), first=6)
    bad = tmp_path / "shard_00000.npz"
    bad.write_bytes(b"not a shard")
    with pytest.raises(RankingDataError, match="not a ranking shard"):
        load_shard(bad)


def test_scenes_are_seeded_and_clutter_fits_the_region() -> None:
    a, seed_a, classes_a = ranking_scene(SEED, 9)
    b, seed_b, classes_b = ranking_scene(SEED, 9)
    assert a == b and seed_a == seed_b and classes_a == classes_b
    assert len(classes_a) >= 2  # index 9: a clutter scene
    _, _, single = ranking_scene(SEED, 11)
    assert single == ["big_box"]  # BROAD_SHAPES[11], the first of the added classes
    with pytest.raises(RankingDataError):
        RankingDataConfig(max_trials=0)


def test_the_bulky_classes_add_solids_within_their_ranges_and_are_their_own_configuration(tmp_path) -> None:
    """``classes="bulky"`` cycles the 16 broad classes and the three bulky solids (scenes 16, 36 and 56 of 19
    classes: a block, a thick L or U, a thick shell), each drawn within its documented ranges; the broad data's
    scenes are unchanged (their configuration does not name the classes), and the bulky data are another
    configuration, so a folder of one refuses the other."""
    from stairgrasp.clients.training.ranking_data import _config_dict
    from stairgrasp.clients.training.shapes import BROAD_SHAPES, BULKY_SHAPES

    bulky = RankingDataConfig(classes="bulky")
    assert [c.name for c in BULKY_SHAPES[:len(BROAD_SHAPES)]] == [c.name for c in BROAD_SHAPES]
    assert ranking_scene(SEED, 11) == ranking_scene(SEED, 11, RankingDataConfig(classes="broad"))
    sizes = {}
    for index in range(16, 16 + 19 * 8):
        if index % 19 < 16 or bulky.is_clutter(index):
            continue
        scene, _, (name,) = ranking_scene(SEED, index, bulky)
        shape = scene.objects[0].shape
        sizes.setdefault(name, []).append((shape.type, dict(shape.params)))
    assert set(sizes) == {"block", "thick_L", "thick_shell"} and all(len(v) >= 3 for v in sizes.values())
    for kind, p in sizes["block"]:
        assert kind == "box" and all(0.08 <= v <= 0.28 for v in p["size"])
    for kind, p in sizes["thick_L"]:
        assert kind in ("L", "U") and 0.14 <= p["length"] <= 0.36 and 0.04 <= p["thickness"] <= 0.13
        assert p["width"] <= 0.12 and p["length"] > 3 * p["width"] - 1e-9
    for kind, p in sizes["thick_shell"]:
        assert kind == "shell" and 0.012 <= p["wall"] <= 0.04 and p["wall"] <= 0.4 * min(p["radii"]) + 1e-9
    assert "classes" not in _config_dict(RankingDataConfig()) and _config_dict(bulky)["classes"] == "bulky"
    with pytest.raises(RankingDataError, match="classes"):
        RankingDataConfig(classes="bench")


def test_the_rebuild_command_names_the_fits_settings_that_differ_from_the_defaults() -> None:
    from stairgrasp.clients.training.ranker import RankerConfig, RankingSet, _rebuild

    data = RankingSet(np.zeros((0, 1)), np.zeros(0), np.zeros(0), np.zeros(0, int), np.zeros(0, str), ("a",), "rank",
                      [{"seed": 1, "config": {"classes": "bulky"}}] * 3)
    assert _rebuild(data).endswith("--scenes 3 --seed 1 --classes bulky && stairgrasp train ranker --data DIR --jobs 2")
    assert _rebuild(data, RankerConfig(max_iter=100, learning_rate=0.1)).endswith(
        "train ranker --data DIR --jobs 2 --trees 100 --learning-rate 0.1")
    assert _rebuild(data, RankerConfig(label="held")).endswith("--jobs 2 --label held")


def test_ranking_metrics_judge_per_scene() -> None:
    from stairgrasp.clients.training.ranker import ranking_metrics

    scene = np.array([0, 0, 0, 1, 1, 1, 2, 2])
    y = np.array([0, 1, 0, 1, 0, 0, 0, 0])  # scene 2 has no held candidate: not counted in top-1
    p = np.array([0.9, 0.8, 0.1, 0.7, 0.2, 0.1, 0.5, 0.4])
    m = ranking_metrics(p, y, scene)
    assert m["scenes"] == 3 and m["scenes_with_held"] == 2
    assert m["top1"] == 0.5 and m["top5"] == 1.0
    assert m["top1_chance"] == pytest.approx((1 / 3 + 1 / 3) / 2)
    assert m["scene_auc"] == pytest.approx((0.5 + 1.0) / 2)


def test_train_data_and_ranker_from_the_command_line(shards, tmp_path) -> None:
    """`stairgrasp train data` as a user types it writes its shard; `train ranker` on two scenes (too few for
    its grouped folds) ends with a clear error, not a traceback."""
    import subprocess
    import sys

    out = tmp_path / "data"
    run = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "train", "data", "--out", str(out),
                          "--scenes", "1", "--first", "6", "--seed", str(SEED), "--max-trials", "3"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "1 scenes in" in run.stdout and shard_path(out, 6).exists()
    run = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "train", "ranker", "--data", str(shards[0]),
                          "--out", str(tmp_path / "m.json")], capture_output=True, text=True, timeout=600)
    assert run.returncode != 0 and "stairgrasp train ranker:" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "m.json").exists()
    run = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "train", "ranker", "--data", str(shards[0]),
                          "--out", str(tmp_path / "m.json"), "--trees", "0"], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode != 0 and "max_iter >= 1" in run.stderr and "Traceback" not in run.stderr
    run = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "train", "data", "--out", str(out),
                          "--scenes", "1", "--guide", str(tmp_path / "no_model.json")],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode != 0 and "is not a file" in run.stderr and "Traceback" not in run.stderr


def test_a_guided_scene_tries_the_guide_models_best_candidates_first(tmp_path) -> None:
    """With ``guide``, a scene's first trials are the guide model's best candidates, best first: scored from the
    shard as the service scores them, the guided rows are in descending order and no later row beats them."""
    from stairgrasp.clients.training.ranker import shard_features
    from stairgrasp.services.selection import load_model, score
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    config = RankingDataConfig(max_trials=8, max_attempts=10, give_up_after=8, guide=str(SHIPPED_MODEL_PATH),
                               guide_top=4, low_pad_friction=0.0)
    generate(tmp_path, seed=SEED, n_scenes=1, jobs=1, config=config, first=6)
    s = load_shard(shard_path(tmp_path, 6))
    assert s.summary["guided_rows"] == 4 and len(s.summary["guide_sha256"]) == 64
    assert s.summary["config"]["guide_top"] == 4
    p = score(load_model(SHIPPED_MODEL_PATH), shard_features(s, "rank"))
    top, rest = p[:4], p[4:]
    assert np.all(np.diff(top) <= 1e-9) and (len(rest) == 0 or rest.max() <= top.min() + 1e-9)
    with pytest.raises(RankingDataError, match="not a file"):
        RankingDataConfig(guide=str(tmp_path / "missing.json"))
    with pytest.raises(RankingDataError, match="guide_top"):
        RankingDataConfig(guide=str(SHIPPED_MODEL_PATH), guide_top=0)


def test_several_data_folders_keep_their_scenes_apart_and_each_gives_its_held_out_share(shards) -> None:
    from stairgrasp.clients.training.ranker import SCENE_BLOCK, RankingSet, load_ranking_set, split_scenes

    data = load_ranking_set(list(shards), feature_set="seed")
    assert set(np.unique(data.scene)) <= {6, 7, SCENE_BLOCK + 6, SCENE_BLOCK + 7}
    assert (data.scene >= SCENE_BLOCK).sum() == (data.scene < SCENE_BLOCK).sum()  # the same scenes twice
    with pytest.raises(ValueError, match="distinct"):
        load_ranking_set([shards[0], shards[0]])
    scene = np.concatenate([np.repeat(np.arange(10), 2), SCENE_BLOCK + np.repeat(np.arange(20), 2)])
    y = np.tile([0, 1], 30)
    synthetic = RankingSet(np.zeros((60, 1)), y, y.copy(), scene, np.array(["c"] * 60), ("f",), "seed")
    fit_set, held, cut = split_scenes(synthetic, 0.2, folds=2)
    assert cut == 8  # the first folder's last 2 of 10 scenes
    assert sorted(set(held.scene)) == [8, 9] + [SCENE_BLOCK + k for k in range(16, 20)]
    assert len(fit_set.scene) + len(held.scene) == 60
