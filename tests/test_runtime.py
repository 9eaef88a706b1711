"""The service runtime against real Zenoh: a router and services in separate processes on loopback."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

from pathlib import Path

import numpy as np
import pytest

from stairgrasp import protocol as p
from stairgrasp.services.echo import build as build_echo
from stairgrasp.services.recorder import Recorder
from stairgrasp.services.runtime import BuildContext, Caller, NodeConfig, RemoteError, Service, Verb


def wait_instances(caller: Caller, service: str, want: set[str], timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if set(caller.instances(service)) == want:
            return
        time.sleep(0.05)
    raise AssertionError(f"{service} instances {caller.instances(service)} never became {want}")


def raw_error(session, key: str, payload: bytes) -> p.ErrorReply:
    replies = list(session.get(key, payload=payload, timeout=5.0))
    assert len(replies) == 1 and replies[0].err is not None
    return p.decode(replies[0].err.payload.to_bytes(), expect=p.ErrorReply).message


def test_separate_processes_serve_fail_over_and_stop(procs, router, client_session):
    w1 = procs.start("serve", "echo", "--connect", router, "--instance", "w1")
    w2 = procs.start("serve", "echo", "--connect", router, "--instance", "w2")
    with Caller(client_session) as caller:
        wait_instances(caller, "echo", {"w1", "w2"})
        cloud = p.PointCloud(points=np.random.default_rng(1).normal(size=(25_000, 3)).astype(np.float32))
        back = caller.call("echo", "echo", p.Echo(text="hello", cloud=cloud), timeout=10.0, expect=p.Echo)
        assert back.text == "hello" and np.array_equal(back.cloud.points, cloud.points)
        served = {caller.call("echo", "health", p.HealthRequest(), expect=p.Health).instance for _ in range(6)}
        assert served == {"w1", "w2"}  # calls are spread over live instances

        # a call in flight on w1 when w1 is SIGKILLed gets `unavailable` (not a silent timeout) ...
        outcome: dict = {}

        def slow() -> None:
            try:
                caller.call("echo", "echo", p.Echo(sleep_s=20.0), instance="w1", timeout=30.0)
            except RemoteError as e:
                outcome["code"] = e.code
        t = threading.Thread(target=slow)
        t.start()
        time.sleep(1.0)
        w1.send_signal(signal.SIGKILL)
        t.join(timeout=25.0)
        assert outcome.get("code") == p.ErrorCode.UNAVAILABLE
        # ... and the next call is served by the live instance
        wait_instances(caller, "echo", {"w2"})
        assert caller.call("echo", "health", p.HealthRequest(), expect=p.Health).instance == "w2"

        w2.send_signal(signal.SIGTERM)
        assert w2.wait(timeout=10.0) == 0
        wait_instances(caller, "echo", set())
        with pytest.raises(RemoteError) as info:
            caller.call("echo", "echo", p.Echo(text="anyone?"), timeout=3.0)
        assert info.value.code == p.ErrorCode.UNAVAILABLE


def test_bad_input_gets_typed_errors_and_the_service_keeps_serving(procs, router, client_session):
    procs.start("serve", "echo", "--connect", router, "--instance", "solo")
    key = p.service_key("echo", "solo", "echo")
    with Caller(client_session) as caller:
        wait_instances(caller, "echo", {"solo"})
        assert raw_error(client_session, key, b"\x00garbage").code == p.ErrorCode.BAD_REQUEST
        good = p.encode(p.Echo(text="x"))
        assert raw_error(client_session, key, good[: len(good) // 2]).code == p.ErrorCode.BAD_REQUEST
        assert raw_error(client_session, key, p.encode(p.Ack())).code == p.ErrorCode.BAD_REQUEST
        patched = good.replace(f'"version":"{p.VERSION}"'.encode(), b'"version":"9.0"')
        assert raw_error(client_session, key, patched).code == p.ErrorCode.UNSUPPORTED_VERSION
        late = p.encode(p.Echo(text="late"), deadline=time.time() - 1.0)
        assert raw_error(client_session, key, late).code == p.ErrorCode.TIMEOUT
        err = raw_error(client_session, key, bytes(p.MAX_MESSAGE_BYTES + 8))
        assert err.code == p.ErrorCode.TOO_LARGE
        with pytest.raises(RemoteError) as info:
            caller.call("echo", "echo", p.Echo(sleep_s=5.0), timeout=0.5)
        assert info.value.code in (p.ErrorCode.TIMEOUT, p.ErrorCode.UNAVAILABLE)
        assert caller.call("echo", "echo", p.Echo(text="still here"), expect=p.Echo).text == "still here"
        health = caller.call("echo", "health", p.HealthRequest(), expect=p.Health)
        assert health.protocol_version == p.VERSION and health.served >= 7


def test_handler_exception_becomes_internal_error_embedded(embedded_session):
    def boom(_: p.Echo, ctx) -> p.Echo:
        raise RuntimeError("kaboom")

    with Service(embedded_session, "boom", "e1", [Verb("echo", p.Echo, boom)]), Caller(embedded_session) as caller:
        wait_instances(caller, "boom", {"e1"})
        for _ in range(3):  # and keeps serving
            with pytest.raises(RemoteError) as info:
                caller.call("boom", "echo", p.Echo(text="x"), timeout=5.0)
            assert info.value.code == p.ErrorCode.INTERNAL and "kaboom" in info.value.message


def test_a_full_queue_answers_overloaded(embedded_session):
    config = NodeConfig(mode="embedded", workers=1, max_queue=1)
    with build_echo(BuildContext(embedded_session, "q1", config, Recorder(None))), Caller(embedded_session) as caller:
        wait_instances(caller, "echo", {"q1"})
        codes: list = []

        def call() -> None:
            try:
                caller.call("echo", "echo", p.Echo(sleep_s=1.0), timeout=10.0, attempts=1)
                codes.append("ok")
            except RemoteError as e:
                codes.append(e.code)
        threads = [threading.Thread(target=call) for _ in range(4)]
        for t in threads:
            t.start()
            time.sleep(0.05)
        for t in threads:
            t.join()
        assert codes.count("ok") >= 1 and p.ErrorCode.OVERLOADED in codes


def test_recorder_writes_one_recording_per_request(embedded_session, tmp_path):
    config = NodeConfig(mode="embedded")
    with build_echo(BuildContext(embedded_session, "r1", config, Recorder(tmp_path, strict=True))), \
            Caller(embedded_session) as c:
        wait_instances(c, "echo", {"r1"})
        c.call("echo", "echo", p.Echo(text="recorded"), request_id="req-42", record=True)  # part of a request
        c.call("echo", "echo", p.Echo(text="on its own"), request_id="req-43")  # a call on its own: not recorded
    assert sorted(d.name for d in tmp_path.iterdir()) == ["req-42"]
    rrd = tmp_path / "req-42" / "echo-r1.rrd"
    assert rrd.exists() and rrd.stat().st_size > 0
    rerun = Path(sys.executable).parent / "rerun"
    verify = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run([str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60)
    assert '"req-42"' in printed.stdout and '"stairgrasp"' in printed.stdout


def test_a_young_view_waits_for_the_instance_asked_for(router, client_session):
    """``Caller.is_live``: one instance's token already seen (an in-process adapter's) must not make another
    process's, arriving a moment later, look absent to a subscriber that is still young; an old subscriber's
    answer is final at once. Real Zenoh through a router: a second session declares its token 0.5 s late."""
    from stairgrasp.services.runtime import NodeConfig, open_session

    first = client_session.liveliness().declare_token(p.alive_key("adapter", "stair2"))
    with open_session(NodeConfig(mode="client", connect=(router,))) as other:
        caller = Caller(client_session, discovery_wait_s=3.0)
        late = threading.Timer(0.5, lambda: tokens.append(other.liveliness().declare_token(
            p.alive_key("adapter", "stair1"))))
        tokens: list = []
        late.start()
        try:
            t0 = time.monotonic()
            assert caller.is_live("adapter", "stair1")
            assert time.monotonic() - t0 < 2.9  # found when it came, not when the view came of age
            assert caller.instances("adapter") == ["stair1", "stair2"]
            time.sleep(max(0.0, 3.1 - (time.monotonic() - t0)))
            t1 = time.monotonic()
            assert not caller.is_live("adapter", "stair3") and time.monotonic() - t1 < 0.5  # of age: at once
        finally:
            late.cancel()
            for t in tokens:
                t.undeclare()
            first.undeclare()
            caller.close()
