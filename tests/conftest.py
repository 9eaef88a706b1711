"""Shared fixtures: real processes on loopback (a router, services), free ports, an embedded session."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from stairgrasp.clients.net import free_port, wait_port

sys.path.insert(0, str(Path(__file__).parent))




def stairgrasp_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "stairgrasp.clients.cli", *args]


class Procs:
    """Processes started by a test; all are killed at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, env: dict | None = None) -> subprocess.Popen:
        proc = subprocess.Popen(stairgrasp_cmd(*args), env={**os.environ, **(env or {})},
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            proc.communicate(timeout=10)


@pytest.fixture
def procs() -> Iterator[Procs]:
    p = Procs()
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def router(procs: Procs) -> str:
    """A real `stairgrasp router` process on a free loopback port; yields its endpoint."""
    port = free_port()
    procs.start("router", "--listen", f"tcp/127.0.0.1:{port}")
    wait_port(port)
    return f"tcp/127.0.0.1:{port}"


@pytest.fixture
def client_session(router: str):
    from stairgrasp.services.runtime import NodeConfig, open_session

    with open_session(NodeConfig(mode="client", connect=(router,))) as session:
        yield session


@pytest.fixture
def embedded_session():
    from stairgrasp.services.runtime import NodeConfig, open_session

    with open_session(NodeConfig(mode="embedded")) as session:
        yield session


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config) -> None:
    """Leave with pytest's own status once everything is reported. Zenoh's (Rust) and OMPL's native threads
    can outlive the tests' sessions, and a forced unwind through them during interpreter teardown aborts the
    process ("FATAL: exception not rethrown"), which would turn a passed run into a failed exit code."""
    if _EXIT_STATUS:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])


def mujoco_and_pinocchio(path: str):
    """A robot MJCF loaded both ways: (MuJoCo model, its data), (pinocchio model, its data, collision model)."""
    import mujoco
    import pinocchio as pin

    m = mujoco.MjModel.from_xml_path(path)
    model = pin.buildModelFromMJCF(path)
    return (m, mujoco.MjData(m)), (model, model.createData(), pin.buildGeomFromMJCF(model, path,
                                                                                     pin.GeometryType.COLLISION))


@pytest.fixture(scope="module")
def mjcf_models(request):
    """``mujoco_and_pinocchio`` of the test module's ``PATH`` (a robot MJCF)."""
    return mujoco_and_pinocchio(str(request.module.PATH))


@pytest.fixture(scope="module")
def mj(mjcf_models):
    """(MuJoCo model, data) of the test module's ``PATH``."""
    return mjcf_models[0]


@pytest.fixture(scope="module")
def pinm(mjcf_models):
    """(pinocchio model, data, collision model) of the test module's ``PATH``."""
    return mjcf_models[1]
