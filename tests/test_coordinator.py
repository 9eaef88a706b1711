"""One grasp request end to end: embedded, across processes, with a client's own cloud, cancel, time budget,
fall-back down the ranking, and a typed error for every failure mode."""

from __future__ import annotations

import json
import subprocess
import sys
from contextlib import ExitStack

import numpy as np
import pytest

from stairgrasp import protocol as p
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients import GraspClient, GraspError
from stairgrasp.adapters.stair2.service import SimAdapterConfig
from stairgrasp.clients.demo import wait_for_services
from stairgrasp.services.convert import pose_to_matrix
from stairgrasp.services.recorder import Recorder
from stairgrasp.clients.wiring import DEFAULT_SERVICES, builtin_robots, embedded_services, start_services
from stairgrasp.services.runtime import NodeConfig, RemoteError, open_session

from conftest import stairgrasp_cmd


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    record = tmp_path_factory.mktemp("recordings")
    config = NodeConfig(mode="embedded", workers=2)
    with open_session(config) as session, ExitStack() as stack:
        embedded_services(stack, session, config, Recorder(record, strict=True),
                          {"adapter": SimAdapterConfig(scene="table_box", seed=1)})
        with GraspClient(session=session) as client:
            wait_for_services(client.caller, tuple(DEFAULT_SERVICES))
            yield client, record


@pytest.fixture(scope="module")
def no_adapter():
    """Every service but the adapter: a remote robot that sends its own cloud."""
    config = NodeConfig(mode="embedded", workers=2)
    names = tuple(n for n in DEFAULT_SERVICES if n != "adapter")
    with open_session(config) as session, ExitStack() as stack:
        start_services(stack, session, names, config, Recorder(None), "na")
        with GraspClient(session=session) as client:
            wait_for_services(client.caller, names)
            yield client


@pytest.fixture(scope="module")
def table_cloud() -> np.ndarray:
    with SimWorld.from_scene("table_box", seed=4) as world:
        return world.capture().points_world().astype(np.float32)


def test_a_full_request_embedded(embedded):
    client, record = embedded
    seen: list[p.Progress] = []
    result = client.grasp(strategy="comparative", execute=False, timeout=60.0, on_progress=seen.append,
                          robot="stair2", seed=1)
    assert result.outcome.planned and result.chosen is not None and result.trajectory is not None
    assert result.ranking[0].score >= result.ranking[-1].score
    assert {"capture", "perceive", "search", "score", "plan"} <= set(result.stage_ms)
    stages = {s.name: s for s in result.funnel.stages}
    assert stages["kept"].count_out == stages["hand"].count_out > 0
    # the trajectory ends lifted above the grasp: the palm rises ~15 cm after the close
    traj = result.trajectory
    assert traj.joint_names[:7] == [f"j{i}" for i in range(1, 8)]
    assert {"transit", "approach", "close", "lift"} <= set(traj.segments)
    assert {pr.stage for pr in seen} >= {"capture", "perceive", "search", "plan"}
    assert list((record / result.recording_id).glob("*.rrd")), "every request is recorded"


def test_an_executed_request_reports_the_trial(embedded):
    client, _ = embedded
    client.caller.call("adapter", "reset", p.ResetRequest(scene="table_box", seed=1), instance="stair2")
    result = client.grasp(strategy="comparative", execute=True, timeout=60.0, robot="stair2", seed=1)
    assert result.outcome.executed
    assert result.outcome.lifted in (True, False) and result.outcome.held in (True, False)
    if result.outcome.held:
        assert result.outcome.lifted


@pytest.mark.parametrize("strategy", ["orthogonal", "random"])
def test_other_strategies(embedded, strategy):
    client, _ = embedded
    client.caller.call("adapter", "reset", p.ResetRequest(scene="table_box", seed=1), instance="stair2")
    result = client.grasp(strategy=strategy, execute=False, timeout=60.0, robot="stair2", seed=3)
    assert result.strategy.value == strategy and result.outcome.planned
    scores = [r.score for r in result.ranking]
    if strategy == "orthogonal" and len(scores) > 2:  # the model's P(good), not a made-up ramp
        assert not np.allclose(scores, np.linspace(1.0, 0.5, len(scores)))


def test_a_proposal_keeps_the_seeds_target_order_and_the_model_ranks_within_each_target():
    from stairgrasp.services.coordinator.pipeline import proposal_order

    target = np.array([0, 0, 0, 1, 1, 2, 0])
    p_good = np.array([0.2, 0.9, 0.5, 0.1, 0.8, 0.3, 0.9])
    np.testing.assert_array_equal(proposal_order(target, p_good), [1, 6, 2, 0, 4, 3, 5])


def test_a_client_cloud_works_without_an_adapter(no_adapter, table_cloud):
    result = no_adapter.grasp(strategy="comparative", execute=False, timeout=60.0, robot="stair2",
                              cloud=p.PointCloud(points=table_cloud))
    assert result.outcome.planned and "capture" not in result.stage_ms


def test_cancel_stops_the_request(embedded):
    client, _ = embedded
    state: dict = {}

    def on_progress(progress: p.Progress) -> None:
        if progress.stage == "capture" and "sent" not in state:
            state["sent"] = client.cancel(progress.request_id)
    with pytest.raises(GraspError) as info:
        client.grasp(strategy="comparative", execute=False, timeout=60.0, robot="stair2", on_progress=on_progress)
    assert state.get("sent") is True
    assert info.value.code == p.ErrorCode.CANCELLED


def test_a_tiny_time_budget_times_out_with_its_stage(embedded):
    client, _ = embedded
    with pytest.raises(GraspError) as info:
        client.grasp(strategy="comparative", execute=False, timeout=60.0, time_budget_s=0.2, robot="stair2")
    assert info.value.code == p.ErrorCode.TIMEOUT and info.value.stage == "capture"


def _error(client: GraspClient, **kw) -> GraspError:
    with pytest.raises(GraspError) as info:
        client.grasp(execute=False, timeout=60.0, **kw)
    return info.value


def test_every_failure_mode_has_its_typed_error(no_adapter, table_cloud):
    z_table = float(np.percentile(table_cloud[:, 2], 20))
    xy = np.random.default_rng(0).uniform([0.4, -0.3], [0.9, 0.3], (4000, 2))
    bare = np.c_[xy, np.full(len(xy), z_table)].astype(np.float32)
    e = _error(no_adapter, robot="stair2", cloud=p.PointCloud(points=bare))
    assert (e.code, e.stage) == (p.ErrorCode.NO_GRASP_POINTS, "perceive")

    cone = p.ApproachCone(axis=(0.0, 0.0, 1.0), half_angle=0.3)  # only from below the table
    e = _error(no_adapter, robot="stair2", cloud=p.PointCloud(points=table_cloud), approach_cone=cone)
    assert (e.code, e.stage) == (p.ErrorCode.NO_CANDIDATES, "search")

    e = _error(no_adapter, robot="no_such_robot", cloud=p.PointCloud(points=table_cloud))
    assert e.code == p.ErrorCode.UNKNOWN_ROBOT

    e = _error(no_adapter, cloud=p.PointCloud(points=table_cloud))  # no robot named, none live
    assert e.code == p.ErrorCode.BAD_REQUEST

    e = _error(no_adapter, robot="stair2", cloud=p.PointCloud(points=table_cloud), strategy="teleport")
    assert e.code == p.ErrorCode.BAD_REQUEST

    e = _error(no_adapter, robot="stair2")  # capture needs an adapter
    assert (e.code, e.stage) == (p.ErrorCode.UNAVAILABLE, "capture")

    with pytest.raises(GraspError) as info:
        no_adapter.grasp(execute=True, timeout=60.0, robot="stair2", cloud=p.PointCloud(points=table_cloud))
    assert (info.value.code, info.value.stage) == (p.ErrorCode.UNAVAILABLE, "execute")


def _scene_and_candidates(client: GraspClient, cloud: np.ndarray) -> tuple[p.Scene, p.Candidates, p.RobotState]:
    from stairgrasp.adapters.stair2.robot import STAIR2

    caller = client.caller
    scene = caller.call("perception", "perceive", p.PerceiveRequest(cloud=p.PointCloud(points=cloud)),
                        expect=p.Scene)
    cands = caller.call("search", "expand", p.ExpandRequest(scene=scene, robot="stair2"), expect=p.Candidates,
                        timeout=60)
    start = p.RobotState(joint_names=list(cands.joint_names),
                         q=np.r_[STAIR2.home_q, np.zeros(len(cands.joint_names) - 7)])
    return scene, cands, start


def test_no_path_when_the_robot_starts_in_collision(no_adapter, table_cloud):
    """Points inside the robot's hand where it starts: no path can leave, and the error says why."""
    from stairgrasp.adapters.stair2.robot import STAIR2
    from stairgrasp.services.robots import RobotCache

    scene, cands, start = _scene_and_candidates(no_adapter, table_cloud)
    T = RobotCache(builtin=builtin_robots).get("stair2").model.fk_arm(np.asarray(STAIR2.home_q))
    ball = T[:3, 3] + 0.03 * T[:3, 2] + np.random.default_rng(1).uniform(-0.03, 0.03, (3000, 3))
    cloud = np.vstack([scene.cloud.points, ball.astype(np.float32)])
    with pytest.raises(RemoteError) as info:
        no_adapter.caller.call("planning", "plan", p.PlanRequest(
            robot="stair2", cloud=p.PointCloud(points=cloud), start=start, candidates=cands,
            order=np.arange(len(cands), dtype=np.int32), time_budget_s=10.0), timeout=60)
    assert (info.value.code, info.value.stage) == (p.ErrorCode.NO_PATH, "plan")
    assert "start" in info.value.message


def test_planning_falls_back_to_the_next_candidate(no_adapter, table_cloud):
    """The best candidate's pre-grasp is caged in points: planning takes the next one and says so."""
    caller = no_adapter.caller
    scene, cands, start = _scene_and_candidates(no_adapter, table_cloud)
    best = 0
    T = cands.T_world_palm[best]
    pre = T[:3, 3] - 0.10 * T[:3, 2]
    rng = np.random.default_rng(2)
    d = rng.normal(size=(2000, 3))
    cage = (pre + 0.03 * d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    cloud = np.vstack([scene.cloud.points, cage])
    order = np.r_[best, np.arange(1, len(cands))].astype(np.int32)
    plan = caller.call("planning", "plan", p.PlanRequest(robot="stair2", cloud=p.PointCloud(points=cloud),
                                                         start=start, candidates=cands, order=order,
                                                         time_budget_s=30.0), expect=p.Plan, timeout=60)
    assert plan.chosen != best
    assert plan.tried[0].index == best and plan.tried[0].status == "no_path"
    assert plan.tried[-1].status == "chosen" and plan.tried[-1].index == plan.chosen


def test_across_processes_on_loopback(procs, router, tmp_path):
    server = procs.start("serve", "--connect", router, "--record", str(tmp_path))
    with GraspClient(connect=router) as client:
        wait_for_services(client.caller, tuple(DEFAULT_SERVICES), timeout=120)
        result = client.grasp(strategy="comparative", execute=False, timeout=60.0)
        assert result.outcome.planned and result.robot == "stair2"
        health = client.health("selection")
        assert health and health[0].model_hashes.get("selection")
    out = subprocess.run(stairgrasp_cmd("request", "--connect", router, "--json"), capture_output=True, text=True,
                         timeout=180)
    assert out.returncode == 0, out.stderr
    reply = json.loads(out.stdout)
    assert reply["outcome"]["planned"] is True and reply["chosen"]["spread"] in ("power", "balanced")
    assert list((tmp_path / reply["recording_id"]).glob("*.rrd"))
    assert server.poll() is None


# --------------------------------------------------------------------------- search proposes, selection ranks
def test_search_serves_the_seed_002_proposals(no_adapter, table_cloud):
    """``propose`` is a search verb (selection has none); its candidates come through search's funnel."""
    caller = no_adapter.caller
    scene = caller.call("perception", "perceive", p.PerceiveRequest(cloud=p.PointCloud(points=table_cloud)),
                        expect=p.Scene)
    for strategy in ("orthogonal", "componentwise"):
        request = p.ProposeRequest(scene=scene, robot="stair2", strategy=strategy, seed=3)
        cands = caller.call("search", "propose", request, expect=p.Candidates, timeout=60)
        assert len(cands) > 0 and cands.robot == "stair2"
        stages = {s.name: s for s in cands.funnel.stages}
        assert stages["kept"].count_out == len(cands) and stages["targets"].count_in > 0
        assert np.all(np.diff(cands.source_point) >= 0)  # in the strategy's order of preference
        again = caller.call("search", "propose", request, expect=p.Candidates, timeout=60)
        np.testing.assert_array_equal(again.q, cands.q)  # seeded
    with pytest.raises(RemoteError) as info:
        caller.call("selection", "propose", p.ProposeRequest(scene=scene, robot="stair2", strategy="orthogonal"),
                    timeout=5)
    assert info.value.code == p.ErrorCode.UNAVAILABLE


def test_selection_ranks_with_the_model_or_at_random(no_adapter, table_cloud):
    caller = no_adapter.caller
    scene, cands, _ = _scene_and_candidates(no_adapter, table_cloud)
    n = len(cands)

    def score(**kw) -> p.Scores:
        request = p.ScoreRequest(cloud=scene.cloud, candidates=cands, robot="stair2", **kw)
        return caller.call("selection", "score", request, expect=p.Scores, timeout=60)

    random = [score(ranker="random", seed=s) for s in (5, 5, 6)]
    np.testing.assert_array_equal(random[0].order, random[1].order)  # same seed, same order
    np.testing.assert_array_equal(random[0].order, np.random.default_rng(5).permutation(n))
    assert not np.array_equal(random[0].order, random[2].order)
    for r in random:
        np.testing.assert_array_equal(np.sort(r.order), np.arange(n))
        assert np.all(r.p_good == 0.5) and r.features.shape == (n, 0) and r.feature_names == []
    model = score()
    assert model.features.shape == (n, len(model.feature_names)) > (n, 0)
    np.testing.assert_array_equal(model.order, np.argsort(-model.p_good.astype(np.float64), kind="stable"))
    np.testing.assert_array_equal(score(ranker="model", seed=9).order, model.order)  # the model ignores the seed


def test_a_bad_score_request_gets_a_typed_error_and_selection_keeps_serving(no_adapter, table_cloud):
    caller = no_adapter.caller
    scene, cands, _ = _scene_and_candidates(no_adapter, table_cloud)
    fields = dict(cloud=scene.cloud, candidates=cands, robot="stair2", seed=0)
    bad = p.ScoreRequest.model_construct(**fields, ranker="oracle")  # skips validation: the service must refuse
    with pytest.raises(RemoteError) as info:
        caller.call("selection", "score", bad, expect=p.Scores, timeout=60)
    assert info.value.code == p.ErrorCode.BAD_REQUEST and "ranker" in info.value.message
    scores = caller.call("selection", "score", p.ScoreRequest(**fields, ranker="random"), expect=p.Scores,
                         timeout=60)
    assert len(scores.order) == len(cands)


def test_a_random_request_ranks_as_its_seed_says(embedded):
    """The random strategy's ranking is selection's seeded permutation: ``default_rng(seed).permutation(n)``."""
    client, _ = embedded
    client.caller.call("adapter", "reset", p.ResetRequest(scene="table_box", seed=1), instance="stair2")
    result = client.grasp(strategy="random", execute=False, timeout=60.0, robot="stair2", seed=11)
    n = result.funnel.stages[-1].count_out
    expected = np.random.default_rng(11).permutation(n)[:len(result.ranking)]
    assert [r.index for r in result.ranking] == expected.tolist()
    assert all(r.score == 0.5 for r in result.ranking) and "score" in result.stage_ms


def test_rehearsal_without_an_adapter_is_a_typed_error(no_adapter, table_cloud):
    """A remote robot that sends its own cloud and serves no adapter: the rehearse stage says so, and the
    same request without rehearsal is served."""
    with pytest.raises(GraspError) as e:
        no_adapter.grasp(strategy="comparative", execute=False, timeout=60.0, robot="stair2",
                         cloud=p.PointCloud(points=table_cloud), rehearse=2)
    assert e.value.code == p.ErrorCode.UNAVAILABLE and e.value.stage == "rehearse"
    assert no_adapter.grasp(strategy="comparative", execute=False, timeout=60.0, robot="stair2",
                            cloud=p.PointCloud(points=table_cloud)).outcome.planned


def _stair1_box_cloud() -> np.ndarray:
    """A 4 x 8 x 10 cm box on a table 0.30 m up, 0.25 m in front of STAIR 1's arm (seeded points)."""
    from test_search import box_surface

    rng = np.random.default_rng(4)
    centre = np.array([0.25, 0.0, 0.35])
    table = np.c_[rng.uniform(0.15, 0.60, 6000), rng.uniform(-0.3, 0.3, 6000), np.full(6000, 0.30)]
    table = table[~np.all(np.abs(table[:, :2] - centre[:2]) < 0.05, axis=1)]
    return np.vstack((table, box_surface(rng, centre, (0.04, 0.08, 0.10)))).astype(np.float32)


def test_stair2_and_stair1_requests_back_to_back_across_processes(procs, router):
    """One `stairgrasp serve` (every service, STAIR 2's adapter live) behind a router: a captured STAIR 2 request,
    then a STAIR 1 request with the client's cloud, served from STAIR 1's description (the services do not
    branch on the robot's name), then a robot nobody serves."""
    from stairgrasp.adapters.stair1.robot import STAIR1
    from stairgrasp.services.robot_model import RobotModel

    procs.start("serve", "--connect", router)
    with GraspClient(connect=router) as client:
        wait_for_services(client.caller, tuple(DEFAULT_SERVICES), timeout=120)
        first = client.grasp(strategy="comparative", execute=False, timeout=60.0)
        assert first.robot == "stair2" and first.outcome.planned and len(first.chosen.q) == 7 + 8
        cloud = p.PointCloud(points=_stair1_box_cloud())
        second = client.grasp(strategy="comparative", execute=False, timeout=120.0, robot="stair1", cloud=cloud)
        assert second.robot == "stair1" and second.outcome.planned and "capture" not in second.stage_ms
        assert second.trajectory.joint_names == list(STAIR1.joint_names)
        katana = RobotModel.from_mjcf(STAIR1.mjcf_path.read_text(), STAIR1.hand, STAIR1.arm_joints, STAIR1.ready_q)
        q = second.chosen.q
        assert len(q) == 5 + 2 and katana.within_limits(q)
        T = katana.fk(q, "palm")
        np.testing.assert_allclose(T, pose_to_matrix(second.chosen.T_world_palm), atol=1e-6)
        assert T[2, 2] < -0.9 and abs(T[2, 3] - 0.40 - second.chosen.standoff) < 0.02  # from above, at the top
        _, grasp_at = second.trajectory.segments["approach"]  # the approach ends at the chosen configuration
        np.testing.assert_allclose(second.trajectory.positions[grasp_at][:5], q[:5], atol=1e-6)
        with pytest.raises(GraspError) as info:
            client.grasp(execute=False, timeout=30.0, robot="stair3", cloud=cloud)
        assert info.value.code == p.ErrorCode.UNKNOWN_ROBOT


def test_both_adapters_live_a_captured_stair1_request_is_executed(procs, router):
    """`stairgrasp serve` (STAIR 2's adapter and every service) and `stairgrasp serve adapter:stair1` in two
    processes behind a router: a request naming STAIR 1 is captured from its camera, planned from its
    description and executed as a trial on its simulated arm; STAIR 2's adapter keeps serving STAIR 2."""
    procs.start("serve", "--connect", router)
    procs.start("serve", "adapter:stair1", "--connect", router)
    workspace = p.Box(lo=(0.10, -0.30, 0.10), hi=(0.70, 0.30, 0.60))  # the rack, not the floor
    with GraspClient(connect=router) as client:
        wait_for_services(client.caller, tuple(DEFAULT_SERVICES) + ("adapter:stair1",), timeout=120)
        assert sorted(client.caller.instances("adapter")) == ["stair1", "stair2"]
        client.caller.call("adapter", "reset", p.ResetRequest(scene="dishwasher", seed=0), timeout=30,
                           instance="stair1")
        result = client.grasp(strategy="comparative", execute=True, timeout=120.0, robot="stair1", seed=0,
                              workspace=workspace)
        assert result.robot == "stair1" and result.outcome.planned and result.outcome.executed
        assert {"capture", "perceive", "search", "score", "plan", "execute"} <= set(result.stage_ms)
        assert result.trajectory.joint_names == ["j1", "j2", "j3", "j4", "j5", "finger_left", "finger_right"]
        assert result.message  # the trial says how it went
        again = client.grasp(strategy="comparative", execute=False, timeout=60.0, robot="stair2")
        assert again.robot == "stair2" and again.outcome.planned
    # the same from the command line, as the README types it (exit 0 only when held: the reply says how it went)
    out = subprocess.run(stairgrasp_cmd("request", "--connect", router, "--robot", "stair1", "--workspace",
                                        "0.1,-0.3,0.1,0.7,0.3,0.6", "--execute", "--json", "--seed", "1"),
                         capture_output=True, text=True, timeout=300)
    reply = json.loads(out.stdout)
    assert reply["robot"] == "stair1" and reply["outcome"]["executed"] is True, out.stderr
    assert out.returncode == (0 if reply["outcome"]["held"] else 1)
    for bad in ("0.1,-0.3,0.1", "0.7,0.3,0.6,0.1,-0.3,0.1", "a,b,c,d,e,f"):
        out = subprocess.run(stairgrasp_cmd("request", "--connect", router, f"--workspace={bad}", "--json"),
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 1 and json.loads(out.stdout)["error"]["code"] == "bad_request", bad
