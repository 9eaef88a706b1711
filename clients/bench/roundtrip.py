"""``bench roundtrip``: loopback round trip between two processes, and the memory of encoding a cloud.

    stairgrasp bench roundtrip [--n 500]

Starts `stairgrasp serve echo` in another process and calls it (1) directly, peer to peer (the service in
peer mode, listening), and (2) through a `stairgrasp router` process (the service a client of it); reports
p50/p90 for a small message and for a 25 000-point float32 cloud (both ways: the echo returns the cloud), and
the peak extra memory of encode + decode in multiples of the array's size (the goal: at most two copies held).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

from stairgrasp import protocol as p

from ..net import free_port, wait_port
from .common import BenchOptions, SuiteOption

__all__ = ["OPTIONS", "run"]

OPTIONS = (SuiteOption("--n", int, 500, "calls per measurement"),)


def _measure(caller: Any, message: p.WireModel, n: int) -> tuple[float, float]:
    for _ in range(20):
        caller.call("echo", "echo", message)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        caller.call("echo", "echo", message)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.percentile(times, 50)), float(np.percentile(times, 90))


def _encode_memory(cloud: p.PointCloud) -> float:
    tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    data = p.encode(cloud)
    back = p.decode(data).message
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    del back
    return peak / cloud.points.nbytes


def _wait_for_echo(caller: Any) -> None:
    while not caller.instances("echo"):
        time.sleep(0.05)


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.services.runtime import Caller, NodeConfig, open_session

    n = options.param("n")
    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    small = p.Echo(text="ping")
    cloud = p.PointCloud(points=np.random.default_rng(0).normal(size=(25_000, 3)).astype(np.float32))
    big = p.Echo(cloud=cloud)
    cmd = [sys.executable, "-m", "stairgrasp.clients.cli"]
    quiet: dict[str, Any] = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    rows = []

    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        peer = Path(tmp) / "peer.json"  # services are clients of a router unless their node config says peer
        peer.write_text(json.dumps({"mode": "peer"}))
        svc = subprocess.Popen(cmd + ["serve", "echo", "--config", str(peer), "--listen", f"tcp/127.0.0.1:{port}",
                                      "--instance", "direct"], **quiet)
        try:
            wait_port(port)
            with open_session(NodeConfig(mode="peer", connect=(f"tcp/127.0.0.1:{port}",))) as s, Caller(s) as c:
                _wait_for_echo(c)
                rows.append(("peer to peer", *_measure(c, small, n), *_measure(c, big, n)))
        finally:
            svc.terminate()
            svc.wait()

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(cmd + ["router", "--listen", ep], **quiet)
    try:
        wait_port(port)
        svc = subprocess.Popen(cmd + ["serve", "echo", "--connect", ep, "--instance", "routed"], **quiet)
        try:
            with open_session(NodeConfig(mode="client", connect=(ep,))) as s, Caller(s) as c:
                _wait_for_echo(c)
                rows.append(("through a router", *_measure(c, small, n), *_measure(c, big, n)))
        finally:
            svc.terminate()
            svc.wait()
    finally:
        router.terminate()
        router.wait()

    t0 = time.perf_counter()
    for _ in range(200):
        p.decode(p.encode(cloud))
    codec_ms = (time.perf_counter() - t0) / 200 * 1e3
    memory = _encode_memory(cloud)
    table = ["| path | small p50 [ms] | small p90 [ms] | 25k cloud p50 [ms] | 25k cloud p90 [ms] |",
             "|---|---|---|---|---|"]
    table += [f"| {name} | {a:.3f} | {b:.3f} | {c_:.3f} | {d:.3f} |" for name, a, b, c_, d in rows]
    md = (f"## roundtrip ({n} calls per measurement)\n\n" + "\n".join(table)
          + f"\n\nencode + decode of a 25k-point cloud in one process: {codec_ms:.3f} ms; "
          f"peak extra memory {memory:.2f} x the array's size.\n")
    paths = {name: {"small_p50": a, "small_p90": b, "cloud_p50": c_, "cloud_p90": d} for name, a, b, c_, d in rows}
    return {"trials": n, "success_rate": None, "lift_rate": None, "per_object": {},
            "latency_ms": {"p50": rows[0][1], "p90": rows[0][2]}, "paths": paths, "codec_ms": codec_ms,
            "encode_memory_x": memory, "markdown": md}
