"""Rehearsal: grasps tried on a simulated copy of the perceived object (adapters/stair2/rehearsal.py), the
adapter's ``rehearse`` verb, and the coordinator's rehearse stage, with real MuJoCo, pinocchio and Zenoh."""

from __future__ import annotations

import json
from contextlib import ExitStack

import numpy as np
import pytest

from stairgrasp import protocol as p
from stairgrasp.adapters.stair2.rehearsal import Rehearsal, RehearsalConfig, RehearsalError, perceived_object
from stairgrasp.adapters.stair2.scene import SceneError, load_scene, scene_from_dict
from stairgrasp.adapters.stair2.service import SimAdapterConfig
from stairgrasp.adapters.stair2.trials import ArmKinematics, Grasp, run_trial
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients import GraspClient
from stairgrasp.clients.bench.trials import top_down_grasp
from stairgrasp.clients.demo import wait_for_services
from stairgrasp.clients.simloop import capture
from stairgrasp.clients.wiring import DEFAULT_SERVICES, embedded_services
from stairgrasp.services.recorder import Recorder
from stairgrasp.services.runtime import NodeConfig, RemoteError, open_session

from conftest import stairgrasp_cmd

UP = np.array([0.0, 0.0, 1.0])


def _box_points(size=(0.06, 0.10, 0.12), centre=(0.6, 0.1), table_z=0.75, n=400, seed=0) -> np.ndarray:
    """Points on a box's top and two visible sides (what a camera above and in front sees)."""
    r = np.random.default_rng(seed)
    sx, sy, sz = size
    cx, cy = centre
    top = np.column_stack([cx + r.uniform(-sx / 2, sx / 2, n), cy + r.uniform(-sy / 2, sy / 2, n),
                           np.full(n, table_z + sz)])
    front = np.column_stack([np.full(n, cx - sx / 2), cy + r.uniform(-sy / 2, sy / 2, n),
                             table_z + r.uniform(0.01, sz, n)])
    return np.vstack([top, front])


def test_the_copy_is_the_column_hull_of_the_points_down_to_the_plane():
    P = _box_points()
    obj, table_z = perceived_object(P, UP, 0.75)
    assert table_z == pytest.approx(0.75)
    assert (obj.pose.x, obj.pose.y) == pytest.approx((0.6, 0.1), abs=2e-3)
    V = np.asarray(obj.shape.get("parts")[0])
    assert V[:, 2].min() == pytest.approx(0.0, abs=1e-9) and V[:, 2].max() == pytest.approx(0.12, abs=1e-9)
    assert np.ptp(V[:, 0]) == pytest.approx(0.06, abs=3e-3) and np.ptp(V[:, 1]) == pytest.approx(0.10, abs=3e-3)
    assert obj.density == RehearsalConfig().density and obj.friction == RehearsalConfig().friction
    # a tilted plane n . p = offset: the table under the object's centre
    n = np.array([0.05, 0.0, 1.0]) / np.linalg.norm([0.05, 0.0, 1.0])
    _, z = perceived_object(P + [0, 0, 0.1], n, float(n @ [0.6, 0.1, 0.85]))
    assert z == pytest.approx(0.85, abs=2e-3)


def test_the_columns_copy_keeps_the_hole_of_a_ring_and_the_hull_fills_it():
    r = np.random.default_rng(1)
    a = r.uniform(0, 2 * np.pi, 3000)
    rad = r.uniform(0.12, 0.16, 3000)
    ring = np.column_stack([0.6 + rad * np.cos(a), rad * np.sin(a), 0.75 + r.uniform(0.03, 0.04, 3000)])

    def covers(obj, xy):
        parts = [np.asarray(v) + [obj.pose.x, obj.pose.y, 0.0] for v in obj.shape.get("parts")]
        return any(np.all(v[:, :2].min(0) <= xy) and np.all(xy <= v[:, :2].max(0)) for v in parts)

    hull, _ = perceived_object(ring, UP, 0.75, RehearsalConfig(model="hull"))
    cols, _ = perceived_object(ring, UP, 0.75, RehearsalConfig(model="columns"))
    centre, on_ring = np.array([0.6, 0.0]), np.array([0.6 + 0.14, 0.0])
    assert covers(cols, on_ring) and not covers(cols, centre)
    assert len(hull.shape.get("parts")) == 1 and covers(hull, centre)
    tops = [np.asarray(v)[:, 2].max() for v in cols.shape.get("parts")]
    assert 0.03 <= min(tops) and max(tops) <= 0.04 + 1e-9
    # "auto" keeps the ring's hole (its height map holds far less than its hull) and a box's hull
    auto, _ = perceived_object(ring, UP, 0.75, RehearsalConfig(model="auto"))
    assert len(auto.shape.get("parts")) > 1 and not covers(auto, centre)
    box, _ = perceived_object(_box_points(), UP, 0.75, RehearsalConfig(model="auto"))
    assert len(box.shape.get("parts")) == 1


def test_a_copy_heavier_than_the_mass_prior_is_made_lighter():
    big = _box_points(size=(0.3, 0.3, 0.2), n=2000)
    scene = Rehearsal(load_scene("table_box").table, RehearsalConfig(max_mass=1.0)).scene(big, UP, 0.75)
    with SimWorld.from_scene(scene, seed=0) as world:
        assert world.model.body_mass[world._obj_body[0]] == pytest.approx(1.0, rel=1e-3)
    small = Rehearsal(load_scene("table_box").table).scene(_box_points(), UP, 0.75)
    with SimWorld.from_scene(small, seed=0) as world:  # 6 x 10 x 12 cm at the default density: under the prior
        expected = RehearsalConfig().density * 0.06 * 0.10 * 0.12
        assert expected < 1.0
        assert world.model.body_mass[world._obj_body[0]] == pytest.approx(expected, rel=0.08)


@pytest.mark.parametrize("points, normal, match", [
    (np.zeros((3, 3)), UP, "at least 4"),
    (np.column_stack([np.random.default_rng(0).uniform(0.5, 0.6, (50, 2)), np.full(50, 0.751)]), UP, "rises"),
    (_box_points(), np.array([1.0, 0.0, 0.2]), "not up"),
    (np.column_stack([np.linspace(0.5, 0.6, 20), np.full(20, 0.1), np.linspace(0.8, 0.9, 20)]), UP, "no volume"),
])
def test_a_copy_that_cannot_be_made_is_a_clear_error(points, normal, match):
    with pytest.raises(RehearsalError, match=match):
        perceived_object(points, normal, 0.75)


def test_rehearsal_config_refuses_dishonest_friction_and_unknown_models():
    with pytest.raises(RehearsalError, match="friction"):
        RehearsalConfig(friction=1.2)
    with pytest.raises(RehearsalError, match="model"):
        RehearsalConfig(model="voxels")


def test_the_scene_format_takes_inline_convex_parts():
    cube = [[x, y, z] for x in (0, 0.05) for y in (0, 0.05) for z in (0, 0.05)]
    doc = {"name": "h", "objects": [{"shape": {"type": "hulls", "parts": [cube, [[v[0] + 0.05, v[1], v[2]]
                                                                                 for v in cube]]},
                                     "density": 500, "pose": {"x": 0.6, "y": 0.0, "yaw": 0.0}}]}
    scene = scene_from_dict(doc)
    with SimWorld.from_scene(scene, seed=0) as world:
        bid = world._obj_body[0]
        assert world.model.body_mass[bid] == pytest.approx(500 * 2 * 0.05 ** 3, rel=1e-3)
        assert world.object_lowest_z()[0] == pytest.approx(world.table_top_z, abs=2e-3)
    for bad, match in (([cube[:3]], "4 to"), ([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]], "no volume"),
                       ("cube", "list of 1"), ([[[0, 0, "a"]] * 4], "finite number"),
                       ([cube, [[v[0] + 1.5, v[1], v[2]] for v in cube]], "span")):
        with pytest.raises(SceneError, match=match):
            scene_from_dict({**doc, "objects": [{**doc["objects"][0], "shape": {"type": "hulls", "parts": bad}}]})


@pytest.fixture(scope="module")
def block_view():
    """The table_box block as the camera sees it, and a top-down grasp across it that holds there."""
    world = SimWorld.from_scene("table_box", seed=3)
    q = top_down_grasp(world, ArmKinematics(world))
    assert q is not None
    view = capture(world)
    labels = np.asarray(view.perception.point_segment)
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    points = view.cloud[labels == ids[np.argmax(counts)]]
    plane = view.perception.plane
    world.reset(seed=3)
    real = run_trial(world, Grasp(q, "power", 0.5), fast=True)
    yield world, q, points, plane, real
    world.close()


def test_a_grasp_that_holds_the_object_holds_its_copy_and_one_beside_it_does_not(block_view):
    world, q, points, plane, real = block_view
    assert real.held
    rehearsal = Rehearsal(load_scene("table_box").table)
    kin = ArmKinematics(world)
    T = kin.palm_pose(q)
    T_off = T.copy()
    T_off[:3, 3] += [0.0, 0.15, 0.0]  # the same grasp 15 cm to the side: nothing between the fingers
    q_off, ok = kin.solve(q, T_off, q_posture=q, max_iter=300)
    assert ok
    grasps = [Grasp(q, "power", 0.5), Grasp(q_off, "power", 0.5)]
    run = rehearsal.run(points, plane.normal, plane.offset, grasps, stop_at_first_held=False)
    assert [r.held for r in run.results] == [True, False]
    assert run.results[1].failure in ("close", "lift")
    assert 0.05 < run.mass < 1.0
    first = rehearsal.run(points, plane.normal, plane.offset, grasps, stop_at_first_held=True)
    assert len(first.results) == 1 and first.results[0].held
    rehearsal.close()


def test_the_rehearsal_reads_the_points_not_the_world(block_view):
    """The copy is made from the points alone: the robot's world holding something else changes nothing."""
    world, q, points, plane, _ = block_view
    rehearsal = Rehearsal(load_scene("table_box").table)
    before = rehearsal.run(points, plane.normal, plane.offset, [Grasp(q, "power", 0.5)])
    world.reset("table_clutter", seed=0)
    after = rehearsal.run(points, plane.normal, plane.offset, [Grasp(q, "power", 0.5)])
    assert before.results[0].held == after.results[0].held
    assert before.results[0].clearance_lift == pytest.approx(after.results[0].clearance_lift, abs=1e-9)
    assert before.mass == after.mass
    rehearsal.close()


def test_rehearse_request_validation():
    pts = np.zeros((10, 3), np.float32)
    plane = p.Plane(normal=(0.0, 0.0, 1.0), offset=0.75)
    ok = dict(points=pts, plane=plane, q_arm=np.zeros((2, 7)), spread=["power", "power"],
              opening=np.array([0.3, 0.4], np.float32))
    p.RehearseRequest(**ok)
    for bad in ({"q_arm": np.zeros((3, 7))}, {"opening": np.array([0.3, 1.5], np.float32)},
                {"points": np.zeros((2, 3), np.float32)}, {"spread": []}):
        with pytest.raises(ValueError):
            p.RehearseRequest(**{**ok, **bad})
    with pytest.raises(ValueError):
        p.GraspRequest(rehearse=p.MAX_REHEARSALS + 1)


@pytest.fixture(scope="module")
def embedded():
    config = NodeConfig(mode="embedded", workers=2)
    with open_session(config) as session, ExitStack() as stack:
        embedded_services(stack, session, config, Recorder(None),
                          {"adapter": SimAdapterConfig(scene="table_box", seed=3)})
        with GraspClient(session=session) as client:
            wait_for_services(client.caller, tuple(DEFAULT_SERVICES))
            yield client


def test_the_adapter_verb_answers_bad_input_with_a_typed_error_and_keeps_serving(embedded, block_view):
    _, q, points, plane, _ = block_view
    caller = embedded.caller
    good = p.RehearseRequest(points=points.astype(np.float32), plane=p.Plane(normal=tuple(plane.normal),
                                                                              offset=plane.offset),
                             q_arm=q[None], spread=["power"], opening=np.array([0.5], np.float32))
    wrong_columns = good.model_copy(update={"q_arm": np.zeros((1, 5))})
    with pytest.raises(RemoteError) as e:
        caller.call("adapter", "rehearse", wrong_columns, instance="stair2", expect=p.Rehearsal, timeout=30.0)
    assert e.value.code == p.ErrorCode.BAD_REQUEST and "7 columns" in e.value.message
    flat = good.model_copy(update={"points": np.column_stack([points[:, :2], np.full(len(points), 0.7501)])
                                   .astype(np.float32)})
    with pytest.raises(RemoteError) as e:
        caller.call("adapter", "rehearse", flat, instance="stair2", expect=p.Rehearsal, timeout=30.0)
    assert e.value.code == p.ErrorCode.BAD_REQUEST and "rises" in e.value.message
    bad_spread = good.model_copy(update={"spread": ["pinch"]})
    with pytest.raises(RemoteError) as e:
        caller.call("adapter", "rehearse", bad_spread, instance="stair2", expect=p.Rehearsal, timeout=30.0)
    assert e.value.code == p.ErrorCode.BAD_REQUEST
    report = caller.call("adapter", "rehearse", good, instance="stair2", expect=p.Rehearsal, timeout=60.0)
    assert report.held == [True] and report.failure == [""] and report.mass > 0


def test_a_rehearsal_stops_at_its_deadline_with_what_it_tried(embedded, block_view):
    world, q, points, plane, _ = block_view
    kin = ArmKinematics(world)
    T = kin.palm_pose(q)
    T[:3, 3] += [0.0, 0.15, 0.0]  # beside the block: every trial fails, none stops the rehearsal early
    q_off, ok = kin.solve(q, T, q_posture=q, max_iter=300)
    assert ok
    request = p.RehearseRequest(points=points.astype(np.float32),
                                plane=p.Plane(normal=tuple(plane.normal), offset=plane.offset),
                                q_arm=np.repeat(q_off[None], 40, axis=0), spread=["power"] * 40,
                                opening=np.full(40, 0.5, np.float32))
    report = embedded.caller.call("adapter", "rehearse", request, instance="stair2", expect=p.Rehearsal,
                                  timeout=4.0)
    assert 1 <= len(report.held) < 40 and not any(report.held)
    assert "of 40 tried" in report.message


def test_a_rehearsed_request_ranks_the_first_grasp_that_held_on_the_copy_first(embedded):
    client = embedded
    reset = p.ResetRequest(scene="table_box", seed=3)  # the same frame for both requests
    client.caller.call("adapter", "reset", reset, instance="stair2")
    plain = client.grasp(strategy="comparative", execute=False, timeout=60.0, robot="stair2", seed=1)
    client.caller.call("adapter", "reset", reset, instance="stair2")
    assert "rehearse" not in plain.stage_ms and all(r.rehearsed is None for r in plain.ranking)
    result = client.grasp(strategy="comparative", execute=False, timeout=120.0, robot="stair2", seed=1,
                          rehearse=16)
    assert result.stage_ms["rehearse"] > 0
    tried = [r for r in result.ranking if r.rehearsed is not None]
    assert 1 <= len(tried) <= 16
    assert sum(bool(r.rehearsed) for r in tried) <= 1  # it stops at the first that holds
    # on this frame the model's best candidates of the block include one that holds on the copy (seeded)
    assert result.ranking[0].rehearsed is True
    assert [r.index for r in tried if not r.rehearsed] == [r.index for r in plain.ranking[:len(tried) - 1]]
    assert result.ranking[0].index == plain.ranking[len(tried) - 1].index
    assert result.outcome.planned


def test_the_request_cli_refuses_an_out_of_range_rehearse(tmp_path):
    import subprocess

    out = subprocess.run(stairgrasp_cmd("request", "--rehearse", "100", "--json", "--connect",
                                        "tcp/127.0.0.1:1"), capture_output=True, text=True, timeout=120)
    assert out.returncode == 1
    err = json.loads(out.stdout.strip().splitlines()[-1])["error"]
    assert err["code"] == "bad_request" and "--rehearse" in err["message"]
