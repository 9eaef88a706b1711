"""The ranking model as plain data: a HistGradientBoosting ensemble frozen into ``trees.TreeModel``, evaluated by
the compiled pass exactly as scikit-learn does, saved as JSON and loaded without unpickling, and refused when
edited, malformed or of another feature set."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier

from stairgrasp.services.selection import (SelectionError, TreeModel, feature_names_of, from_sklearn, load_model,
                                           save_model, score)
from stairgrasp.services.selection.trees import raw_scores

SEED = 5


def _fitted(feature_set: str = "rank", n: int = 600, iters: int = 40) -> tuple[HistGradientBoostingClassifier,
                                                                               np.ndarray, tuple[str, ...]]:
    names = feature_names_of(feature_set)
    rng = np.random.default_rng(SEED)
    X = rng.normal(size=(n, len(names)))
    # a non-linear rule: good when centred AND across the narrow side (one linear score cannot say it)
    y = ((np.abs(X[:, 0]) < 0.7) & (X[:, 3] > -0.2)).astype(int)
    clf = HistGradientBoostingClassifier(max_iter=iters, max_leaf_nodes=15, random_state=SEED).fit(X, y)
    return clf, X, names


def test_frozen_ensemble_scores_as_scikit_learn_does() -> None:
    clf, X, names = _fitted()
    model = from_sklearn(clf, names, "rank")
    np.testing.assert_allclose(raw_scores(model, X), clf.decision_function(X), rtol=0, atol=1e-12)
    np.testing.assert_allclose(score(model, X), clf.predict_proba(X)[:, 1], rtol=0, atol=1e-12)
    assert model.n_trees == 40
    # it learnt the conjunction a linear model cannot express
    y = ((np.abs(X[:, 0]) < 0.7) & (X[:, 3] > -0.2)).astype(int)
    assert np.mean((score(model, X) >= 0.5) == y) > 0.95


def test_platt_map_is_applied_to_the_raw_score() -> None:
    clf, X, names = _fitted(iters=10)
    plain = from_sklearn(clf, names, "rank")
    mapped = from_sklearn(clf, names, "rank", platt=(0.5, -0.25))
    z = raw_scores(plain, X)
    np.testing.assert_allclose(score(mapped, X), 1.0 / (1.0 + np.exp(-(0.5 * z - 0.25))), atol=1e-12)


def test_model_file_round_trips_as_json_and_detects_tampering(tmp_path) -> None:
    clf, X, names = _fitted(iters=12)
    model = from_sklearn(clf, names, "rank", metadata={"note": "test"})
    path = tmp_path / "trees.json"
    digest = save_model(model, path)
    doc = json.loads(path.read_text())  # plain JSON: lists of numbers, no pickle anywhere
    assert doc["format"] == "stairgrasp.selection.trees" and doc["sha256"] == digest
    loaded = load_model(path)
    assert isinstance(loaded, TreeModel) and loaded.metadata == {"note": "test"}
    np.testing.assert_array_equal(score(loaded, X), score(model, X))
    doc["value"][-1] += 1.0
    path.write_text(json.dumps(doc))
    with pytest.raises(SelectionError, match="sha256"):
        load_model(path)


def _write(path, doc: dict) -> None:
    from stairgrasp.services.selection.trees import tree_digest

    content = {k: v for k, v in doc.items() if k != "sha256"}
    path.write_text(json.dumps({**content, "sha256": tree_digest(content)}))


def test_a_file_of_another_feature_set_or_with_broken_trees_is_refused(tmp_path) -> None:
    clf, X, names = _fitted(iters=5)
    doc = from_sklearn(clf, names, "rank").to_dict()
    path = tmp_path / "m.json"
    _write(path, {**doc, "feature_set": "full"})  # names of the rank set under another set's name
    with pytest.raises(SelectionError, match="feature set 'full'"):
        load_model(path)
    _write(path, {**doc, "feature_set": "nonsense"})
    with pytest.raises(SelectionError, match="unknown feature set"):
        load_model(path)
    inner = next(i for i, f in enumerate(doc["feature"]) if f >= 0)
    cyclic = dict(doc, left=list(doc["left"]))
    cyclic["left"][inner] = inner  # a node that is its own child would never reach a leaf
    _write(path, cyclic)
    with pytest.raises(SelectionError, match="children"):
        load_model(path)
    shared = dict(doc, right=list(doc["right"]))
    shared["right"][inner] = shared["left"][inner]  # two edges into one node: a graph, not a tree (the lockstep
    _write(path, shared)                             # layout would place the node twice)
    with pytest.raises(SelectionError, match="one parent"):
        load_model(path)
    _write(path, {**doc, "feature": [len(names) + 3 if f >= 0 else f for f in doc["feature"]]})
    with pytest.raises(SelectionError, match="index the"):
        load_model(path)
    _write(path, {**doc, "version": 99})
    with pytest.raises(SelectionError, match="version"):
        load_model(path)
    _write(path, {**doc, "threshold": doc["threshold"][:-1]})
    with pytest.raises(SelectionError, match="threshold"):
        load_model(path)


def test_scores_refuse_features_of_the_wrong_width_or_not_finite() -> None:
    clf, X, names = _fitted(iters=3)
    with pytest.raises(SelectionError, match="shape"):
        score(from_sklearn(clf, names, "rank"), X[:, :10])
    bad = X[:5].copy()
    bad[2, 3] = np.nan
    with pytest.raises(SelectionError, match="finite"):
        score(from_sklearn(clf, names, "rank"), bad)


def test_the_selection_service_scores_with_a_tree_model_file(tmp_path) -> None:
    """A model file of the rank set served by the selection service: the wire's features are the set's, and
    P(good) is the file's model applied to them."""
    from contextlib import ExitStack

    from stairgrasp import protocol as p
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.catalogue import SINGLE_CLASSES, single_scene
    from stairgrasp.adapters.stair2.scene import scene_from_dict
    from stairgrasp.clients.simloop import score_candidates, stair2_robot, world_candidates
    from stairgrasp.clients.wiring import start_services
    from stairgrasp.services.convert import candidates_to_wire
    from stairgrasp.services.recorder import Recorder
    from stairgrasp.services.runtime import Caller, NodeConfig, open_session
    from stairgrasp.clients.demo import wait_for_services
    from stairgrasp.services.selection.service import SelectionServiceConfig

    clf, _, names = _fitted(iters=20)
    path = tmp_path / "trees.json"
    save_model(from_sklearn(clf, names, "rank"), path)
    robot = stair2_robot()
    scene = scene_from_dict(single_scene(SINGLE_CLASSES[1], np.random.default_rng(SEED)))
    with SimWorld(scene, seed=SEED) as world:
        view, cands = world_candidates(world, robot)
    cands = cands[:300]
    assert len(cands) > 10
    request = p.ScoreRequest(cloud=p.PointCloud(points=view.cloud), robot="stair2",
                             candidates=candidates_to_wire("stair2", robot.model, cands),
                             labels=np.asarray(view.perception.point_segment, np.int32))
    node = NodeConfig(mode="embedded", workers=1)
    with ExitStack() as stack:
        session = stack.enter_context(open_session(node))
        start_services(stack, session, ("selection",), node, Recorder(None), "t",
                       {"selection": SelectionServiceConfig(model=path)})
        caller = stack.enter_context(Caller(session))
        wait_for_services(caller, ("selection",), timeout=60.0)
        scores = caller.call("selection", "score", request, timeout=60.0)
    assert list(scores.feature_names) == list(names)
    model = load_model(path)
    np.testing.assert_allclose(scores.p_good, score(model, np.asarray(scores.features, np.float64)), atol=1e-4)
    # the same as the offline path the benchmarks and the training use
    np.testing.assert_allclose(scores.p_good, score_candidates(view, cands, robot, model), atol=1e-4)


def test_an_ensemble_scores_the_mean_of_its_members_raw_scores_and_refuses_other_feature_sets(tmp_path) -> None:
    from stairgrasp.services.selection import average_models

    clf_a, X, names = _fitted(iters=30)
    rng = np.random.default_rng(SEED + 1)
    Xb = rng.normal(size=(500, len(names)))
    yb = ((np.abs(Xb[:, 0]) < 0.6) & (Xb[:, 3] > 0.0)).astype(int)
    clf_b = HistGradientBoostingClassifier(max_iter=20, max_leaf_nodes=7, random_state=SEED).fit(Xb, yb)
    a = from_sklearn(clf_a, names, "rank", platt=(0.9, -0.2))
    b = from_sklearn(clf_b, names, "rank", platt=(1.1, 0.1))
    both = average_models([a, b], metadata={"note": "ensemble"})
    assert both.n_trees == 50 and both.platt == pytest.approx((1.0, -0.05))
    z = 0.5 * (clf_a.decision_function(X) + clf_b.decision_function(X))
    np.testing.assert_allclose(raw_scores(both, X), z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(score(both, X), 1.0 / (1.0 + np.exp(-(1.0 * z - 0.05))), atol=1e-12)
    path = tmp_path / "ensemble.json"
    save_model(both, path)
    np.testing.assert_array_equal(score(load_model(path), X), score(both, X))  # plain data, as any tree model
    seed_names = feature_names_of("seed")
    clf_s = HistGradientBoostingClassifier(max_iter=5, random_state=SEED).fit(X[:, :len(seed_names)],
                                                                                (X[:, 0] > 0).astype(int))
    with pytest.raises(SelectionError, match="share a feature set"):
        average_models([a, from_sklearn(clf_s, seed_names, "seed")])
    with pytest.raises(SelectionError, match="two or more"):
        average_models([a])


def test_train_ranker_refuses_an_ensemble_member_that_is_not_a_tree_model(tmp_path) -> None:
    """`train ranker --ensemble-with` as a user types it: a logistic model or a missing file is a clear error
    before any data is read."""
    import subprocess
    import sys

    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    for member, message in ((SHIPPED_MODEL_PATH.with_name("seed.json"), "is not a tree model"),
                            (tmp_path / "missing.json", "cannot read selection model")):
        run = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "train", "ranker", "--data",
                              str(tmp_path / "no-data"), "--out", str(tmp_path / "m.json"), "--ensemble-with",
                              str(member)], capture_output=True, text=True, timeout=300)
        assert run.returncode != 0 and message in run.stderr and "Traceback" not in run.stderr


def test_the_ranker_ensemble_is_judged_on_the_held_out_scenes_and_names_its_members(tmp_path) -> None:
    from stairgrasp.clients.training.ranker import RankingSet, _ensemble, _ensemble_member

    clf_a, X, names = _fitted(iters=30)
    clf_b, _, _ = _fitted(iters=10)
    member = tmp_path / "member.json"
    save_model(from_sklearn(clf_b, names, "rank", metadata={"trained_on": {"data": "other"}, "rebuild": "cmd"}),
               member)
    fitted = from_sklearn(clf_a, names, "rank", metadata={"trained_on": {"data": "here"}, "rebuild": "train"})
    y = ((np.abs(X[:, 0]) < 0.7) & (X[:, 3] > -0.2)).astype(int)
    held = RankingSet(X, y, y, np.repeat(np.arange(60), 10), np.array(["box"] * len(y)), names, "rank")
    evaluation = {"holdout": {}}
    both = _ensemble(fitted, [_ensemble_member(member)], held, evaluation, "robust")
    assert both.n_trees == 40 and evaluation["holdout"]["ensemble"]["held"]["top1"] > 0.9
    files = [m.get("file") for m in both.metadata["members"]]
    assert files == ["fitted here", "member.json"] and both.metadata["members"][1]["rebuild"] == "cmd"
    assert "--ensemble-with member.json" in both.metadata["rebuild"]
    assert both.metadata["evaluation"]["holdout"]["ensemble"]["held"]["top1"] > 0.9
