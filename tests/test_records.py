"""Request records (issue #17): every request the coordinator ran kept in SQLite, shown, exported, replayed, and
the robot's real outcome reported back; a SIGKILL during writes leaves a readable database."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from contextlib import ExitStack

import numpy as np
import pytest

from conftest import stairgrasp_cmd
from stairgrasp import protocol as p
from stairgrasp.adapters.stair2.service import SimAdapterConfig
from stairgrasp.clients import GraspClient, GraspError
from stairgrasp.clients.demo import wait_for_services
from stairgrasp.clients.wiring import DEFAULT_SERVICES, embedded_services
from stairgrasp.services.convert import pose_to_matrix
from stairgrasp.services.coordinator.pipeline import PipelineConfig
from stairgrasp.services.recorder import Recorder
from stairgrasp.services.records import PARTS, RecordError, RecordStore
from stairgrasp.services.runtime import NodeConfig, open_session


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    records = tmp_path_factory.mktemp("records")
    recordings = tmp_path_factory.mktemp("recordings")
    node = NodeConfig(mode="embedded", workers=2)
    with open_session(node) as session, ExitStack() as stack:
        embedded_services(stack, session, node, Recorder(recordings),
                          {"adapter": SimAdapterConfig(scene="table_box", seed=2),
                           "coordinator": PipelineConfig(records=str(records))})
        with GraspClient(session=session) as client:
            wait_for_services(client.caller, tuple(DEFAULT_SERVICES))
            result = client.grasp(execute=False, timeout=60.0, seed=2)
            yield client, records, recordings, result


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(stairgrasp_cmd(*args), capture_output=True, text=True, timeout=300)


def test_a_request_is_recorded_as_it_was_answered(served) -> None:
    client, records, recordings, result = served
    with RecordStore(records, readonly=True) as store:
        record = store.get(result.request_id)
    s = record.summary
    assert (s.status, s.robot, s.planned, s.executed, s.held) == ("ok", "stair2", True, False, None)
    assert s.chosen == next(r.index for r in result.ranking if r.status == "chosen")
    assert s.description_hash and s.selection_hash and s.recording == str(recordings / result.request_id)
    assert {"request", "capture", "perceive", "search", "score", "plan", "result"} <= set(record.encoded)
    kept = record.part("result")
    assert p.encode(kept, "x") == p.encode(result, "x")  # byte for byte what the client got
    assert isinstance(record.part("capture"), p.Capture) and isinstance(record.part("search"), p.Candidates)
    assert len(record.part("search")) == len(record.part("score").p_good)


def test_the_command_line_lists_shows_and_exports(served, tmp_path) -> None:
    client, records, _, result = served
    listed = _cli("records", "list", "--dir", str(records), "--json")
    assert listed.returncode == 0, listed.stderr
    assert result.request_id in [r["id"] for r in json.loads(listed.stdout)]
    shown = _cli("records", "show", result.request_id, "--dir", str(records), "--json")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["chosen"]["index"] == next(r.index for r in result.ranking if r.status == "chosen")
    out = tmp_path / "grasp.json"
    exported = _cli("records", "export", result.request_id, "--format", "json", "--dir", str(records), "--out",
                    str(out))
    assert exported.returncode == 0, exported.stderr
    doc = json.loads(out.read_text())
    chosen = doc["candidates"][doc["chosen"]]
    assert np.allclose(chosen["T_world_palm"], pose_to_matrix(result.chosen.T_world_palm), atol=1e-9)
    assert np.allclose(chosen["q"], result.chosen.q)
    assert chosen["rank"] == [r.index for r in result.ranking].index(doc["chosen"])  # planning's fall-back kept
    assert doc["frames"]["T_world_palm"].startswith("the palm frame at close")
    npz = tmp_path / "grasp.npz"
    assert _cli("records", "export", result.request_id, "--format", "npz", "--dir", str(records), "--out",
                str(npz)).returncode == 0
    with np.load(npz) as z:
        assert np.allclose(z["T_world_palm"][int(z["chosen"])], pose_to_matrix(result.chosen.T_world_palm))
        assert z["q"].shape == (len(doc["candidates"]), len(doc["joint_names"]))
    missing = _cli("records", "show", "no-such-request", "--dir", str(records))
    assert missing.returncode == 2 and "no record of request" in missing.stderr
    assert _cli("records", "list", "--dir", str(tmp_path / "empty")).returncode == 2


def test_a_failed_request_and_a_reported_outcome_are_kept(served) -> None:
    client, records, _, result = served
    with pytest.raises(GraspError) as e:
        client.grasp(execute=False, timeout=20.0, robot="no_such_robot", request_id="failed-1")
    client.report_outcome(result.request_id, held=True, notes="held on the real arm")
    with pytest.raises(GraspError):
        client.report_outcome("never-ran", held=False)
    with RecordStore(records, readonly=True) as store:
        failed = store.get("failed-1")
        reported = store.get(result.request_id)
        assert [r.id for r in store.list(status=e.value.code.value)] == ["failed-1"]
    assert failed.summary.status == e.value.code.value and failed.part("error").code == e.value.code
    assert [(o.held, o.notes) for o in reported.outcomes] == [(True, "held on the real arm")]


def test_a_replay_with_the_same_model_makes_the_same_choice(served) -> None:
    client, records, recordings, result = served
    out = _cli("replay", result.request_id, "--dir", str(records), "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    changes = json.loads(out.stdout)["changes"]
    assert changes["chosen"]["same"] and changes["funnel_same"] and changes["score_change_max"] < 1e-6, changes
    assert (recordings / f"{result.request_id}-replay").is_dir()  # beside the original's recording


_WRITER = """
import sys, numpy as np
from stairgrasp import protocol as p
from stairgrasp.services.records import RecordStore
store = RecordStore(sys.argv[1])
rng = np.random.default_rng(0)
i = 0
while True:
    cloud = p.PointCloud(points=rng.normal(size=(20000, 3)).astype(np.float32))
    store.add(f"r{i}", p.GraspRequest(robot="stair2", cloud=cloud), {}, error=p.ProtocolError(p.ErrorCode.NO_PATH, "x"))
    i += 1
    if i == 5:
        print("writing", flush=True)
"""


def test_a_sigkill_during_writes_leaves_a_readable_database(tmp_path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    with RecordStore(tmp_path) as store:  # opening replays the WAL
        n = store.count()
        assert n >= 5
        assert store._db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        for summary in store.list(limit=n):
            record = store.get(summary.id)
            assert record.part("request").cloud.points.shape == (20000, 3)  # every committed record whole
            assert record.part("error").code == p.ErrorCode.NO_PATH


def test_retention_keeps_the_newest(tmp_path) -> None:
    with RecordStore(tmp_path, max_records=3) as store:
        for i in range(5):
            store.add(f"r{i}", p.GraspRequest(), {}, error=p.ProtocolError(p.ErrorCode.TIMEOUT, "x"))
            time.sleep(0.01)
        assert [s.id for s in store.list()] == ["r4", "r3", "r2"]
        with pytest.raises(RecordError, match="unknown parts"):
            store.add("r9", p.GraspRequest(), {"features": p.Ack()}, error=p.ProtocolError(p.ErrorCode.TIMEOUT, ""))
    assert set(PARTS) >= {"request", "result", "error"}
    with pytest.raises(RecordError):
        RecordStore(tmp_path / "none", readonly=True)


def test_a_reported_outcome_reaches_training_from_records(served, tmp_path) -> None:
    import hashlib

    client, records, _, result = served
    client.report_outcome(result.request_id, held=False, notes="slipped on the real arm")  # the latest counts
    out = tmp_path / "selection.json"
    trained = _cli("train", "selection", "--scenes", "2", "--holdout", "0", "--max-trials", "4", "--seed", "3",
                   "--from-records", str(records), "--records-weight", "3", "--out", str(out))
    assert trained.returncode == 0, trained.stdout[-2000:] + trained.stderr[-2000:]
    meta = json.loads(out.read_text())["metadata"]
    used = sorted([(result.request_id, False)])
    assert meta["records"]["used"] == 1 and meta["records"]["weight"] == 3
    assert meta["records"]["sha256"] == hashlib.sha256(json.dumps(used).encode()).hexdigest()
    plain = tmp_path / "plain.json"
    assert _cli("train", "selection", "--scenes", "2", "--holdout", "0", "--max-trials", "4", "--seed", "3",
                "--out", str(plain)).returncode == 0
    assert json.loads(plain.read_text())["metadata"]["samples"] + 3 == meta["samples"]
    bad = _cli("train", "selection", "--from-records", str(tmp_path / "nowhere"))
    assert bad.returncode == 2 and "no records database" in bad.stderr


def test_reported_outcomes_join_the_ranking_models_fit(served) -> None:
    """The shipped ranking model's features are recorded whole: ``train ranker --from-records`` adds each
    reported request's chosen candidate, as the service scored it, with the report's label, ``weight`` times in
    a group of its own."""
    import hashlib

    from stairgrasp.clients.training.ranker import RankingSet, _with_records
    from stairgrasp.services.selection import feature_names_of

    client, records, _, result = served
    client.report_outcome(result.request_id, held=True)  # the latest report counts
    names = feature_names_of("rank")
    sim = RankingSet(np.zeros((4, len(names))), np.array([0, 1, 0, 1]), np.array([0, 1, 0, 0]),
                     np.array([0, 0, 1, 1]), np.array(["box"] * 4), names, "rank")
    merged, info = _with_records(sim, records, 3)
    assert info["used"] == 1 and info["weight"] == 3 and len(merged.held) == 4 + 3
    assert info["sha256"] == hashlib.sha256(json.dumps([[result.request_id, True]]).encode()).hexdigest()
    assert np.all(merged.held[4:] == 1) and np.all(merged.robust[4:] == 1) and np.all(merged.scene[4:] == -1)
    with RecordStore(records, readonly=True) as store:
        record = store.get(result.request_id)
        recorded = np.asarray(record.part("score").features[record.summary.chosen], np.float64)
    np.testing.assert_array_equal(merged.X[4:], np.repeat(recorded[None], 3, axis=0))
