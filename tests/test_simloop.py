"""The offline tools' simulation loop (``clients/simloop.py``): its candidates are the services' for the same
capture, and a trial of a candidate is deterministic for a seed (real MuJoCo, pinocchio, coal, Zenoh embedded)."""

from __future__ import annotations

from contextlib import ExitStack

import numpy as np
import pytest

from stairgrasp import protocol as p
from stairgrasp.adapters.stair2.trials import Grasp
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients.simloop import (as_grasp, candidates, capture, stair2_robot, stratified_order, try_candidates,
                                        world_candidates)
from stairgrasp.clients.training.selection_data import training_scene

SEED = 2024


@pytest.fixture(scope="module")
def world_and_seed():
    scene, world_seed = training_scene(SEED, 2)  # a wooden block on the table_box table
    with SimWorld(scene, seed=world_seed) as world:
        yield world, world_seed


@pytest.fixture(scope="module")
def caller():
    from stairgrasp.clients.demo import wait_for_services
    from stairgrasp.clients.wiring import start_services
    from stairgrasp.services.recorder import Recorder
    from stairgrasp.services.runtime import Caller, NodeConfig, open_session

    node = NodeConfig(mode="embedded", workers=1)
    with ExitStack() as stack:
        session = stack.enter_context(open_session(node))
        start_services(stack, session, ("perception", "search"), node, Recorder(None), "loop")
        c = stack.enter_context(Caller(session))
        wait_for_services(c, ("perception", "search"), timeout=60.0)
        yield c


def test_candidates_are_what_the_services_return_for_the_same_capture(world_and_seed, caller) -> None:
    from stairgrasp.services.convert import frame_to_wire

    world, world_seed = world_and_seed
    world.reset(seed=world_seed)
    frame = world.capture()
    world.reset(seed=world_seed)  # the same reset gives the same frame (placement and camera noise)
    view, ours = world_candidates(world, stair2_robot(), "full")
    assert len(ours) > 20
    scene = caller.call("perception", "perceive", p.PerceiveRequest(frame=frame_to_wire(
        frame.depth, frame.K, frame.T_world_camera, frame.stamp, "tof")), timeout=60.0)
    np.testing.assert_allclose(np.asarray(scene.grasp_points), view.perception.grasp_points.points_world, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(scene.grasp_segments), view.perception.grasp_points.segment_ids)
    theirs = caller.call("search", "expand", p.ExpandRequest(scene=scene, robot="stair2", mode="full"), timeout=120.0)
    assert len(theirs) == len(ours)
    np.testing.assert_allclose(theirs.q, [np.r_[c.q_arm, c.q_hand] for c in ours], atol=1e-7)
    np.testing.assert_allclose(theirs.T_world_palm, [c.T_world_palm for c in ours], atol=1e-7)
    assert [theirs.spreads[int(k)] for k in theirs.spread] == [c.spread for c in ours]
    np.testing.assert_array_equal(theirs.opening, np.float32([c.opening for c in ours]))
    np.testing.assert_array_equal(theirs.source_point, [c.point_index for c in ours])
    # the two steps of world_candidates, and other points than perception's
    world.reset(seed=world_seed)
    again = capture(world)
    assert [c.point_index for c in candidates(again, stair2_robot(), "full")] == [c.point_index for c in ours]
    first = np.asarray(view.perception.grasp_points.points_world)[:1]
    one = candidates(again, stair2_robot(), "full", points=first)
    assert 0 < len(one) < len(ours) and all(c.point_index == 0 for c in one)
    naive = candidates(again, stair2_robot(), "naive")
    assert len(naive) < len(ours)


def test_a_trial_of_a_candidate_is_deterministic_for_a_seed(world_and_seed) -> None:
    world, world_seed = world_and_seed
    world.reset(seed=world_seed)
    _, cands = world_candidates(world, stair2_robot(), "full")
    order = stratified_order(np.array([c.point_index for c in cands]), np.random.default_rng(0))[:4]
    first = list(try_candidates(world, world_seed, cands, order))
    world.reset(seed=world_seed + 1)  # whatever ran before, each trial starts from its own reset
    world.step(100)
    again = list(try_candidates(world, world_seed, cands, order[::-1]))[::-1]
    assert [k for k, _ in first] == [k for k, _ in again] == [int(k) for k in order]
    for (_, a), (_, b) in zip(first, again):
        assert (a.held, a.lifted, a.failure, a.object) == (b.held, b.lifted, b.failure, b.object)
        np.testing.assert_array_equal(a.palm_path, b.palm_path)
    assert any(r.failure != "pregrasp" for _, r in first)  # some of them were simulated
    # a Grasp and the candidate it is made of run the same trial
    k = next(k for k, r in first if r.failure != "pregrasp")
    (_, by_grasp), = try_candidates(world, world_seed, [as_grasp(cands[k])])
    assert isinstance(as_grasp(cands[k]), Grasp)
    np.testing.assert_array_equal(by_grasp.palm_path, dict(first)[k].palm_path)
    full = list(try_candidates(world, world_seed, [cands[k]], fast=False))
    assert full[0][1].mode == "full" and dict(first)[k].mode == "fast"
