"""``bench latency``: a whole request (capture to trajectory, no execution) against `stairgrasp serve` in
another process through a router, on single-object scenes; per-stage breakdown; the server's resident memory
after 10 and after all requests (DESIGN.md goals: p50 <= 300 ms, p99 <= 1 s, planning p50 <= 50 ms, memory
under 1.5 GiB and not growing)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from stairgrasp import protocol as p

from ..net import free_port, wait_port
from .common import BenchOptions, percentiles

__all__ = ["run", "rss_mib"]

SCENES = ("table_box", "table_kitchen")


def rss_mib(pid: int) -> float:
    """Resident set size of a process [MiB] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")




def run(options: BenchOptions) -> dict:
    from stairgrasp.clients.client import GraspClient, GraspError
    from stairgrasp.clients.demo import wait_for_services
    from stairgrasp.clients.wiring import DEFAULT_SERVICES

    n = options.trials or 200
    cmd = [sys.executable, "-m", "stairgrasp.clients.cli"]
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(cmd + ["router", "--listen", ep], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    server = None
    try:
        wait_port(port)
        server = subprocess.Popen(cmd + ["serve", "--connect", ep], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        totals: list[float] = []
        stages: dict[str, list[float]] = {}
        failures: dict[str, int] = {}
        memory: dict[str, float] = {}
        with GraspClient(connect=ep) as client:
            wait_for_services(client.caller, tuple(DEFAULT_SERVICES), timeout=120)
            memory["after_start"] = rss_mib(server.pid)
            for i in range(n):
                scene = SCENES[i % len(SCENES)] if i % 2 == 0 else "table_box"
                client.caller.call("adapter", "reset", p.ResetRequest(scene=scene, seed=options.seed + i),
                                   instance=options.robot, timeout=30)
                t0 = time.perf_counter()
                try:
                    result = client.grasp(strategy=options.strategy, execute=False, timeout=30.0,
                                          robot=options.robot, seed=options.seed + i)
                    totals.append((time.perf_counter() - t0) * 1e3)
                    for stage, ms in result.stage_ms.items():
                        stages.setdefault(stage, []).append(ms)
                except GraspError as e:
                    failures[e.code.value] = failures.get(e.code.value, 0) + 1
                if i + 1 == 10:
                    memory["after_10"] = rss_mib(server.pid)
            memory[f"after_{n}"] = rss_mib(server.pid)
    finally:
        for proc in (server, router):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
    lat = percentiles(totals)
    per_stage = {k: percentiles(v) for k, v in stages.items()}
    rows = ["| stage | p50 [ms] | p90 [ms] | p99 [ms] |", "|---|---|---|---|"]
    rows.append(f"| whole request (client wall time) | {lat['p50']:.0f} | {lat['p90']:.0f} | {lat['p99']:.0f} |")
    for k, v in per_stage.items():
        rows.append(f"| {k} | {v['p50']:.1f} | {v['p90']:.1f} | {v['p99']:.1f} |")
    mem = ", ".join(f"{k.replace('_', ' ')} {v:.0f} MiB" for k, v in memory.items())
    md = (f"## latency ({options.strategy}, {n} requests, single-object scenes, no execution)\n\n"
          + "\n".join(rows) + f"\n\nResident memory of `stairgrasp serve`: {mem}.\n"
          + (f"Failures: {failures}.\n" if failures else "")
          + "Goals: p50 <= 300 ms, p99 <= 1 s, planning p50 <= 50 ms, memory < 1.5 GiB and flat.\n")
    return {"trials": n, "latency_ms": lat, "stage_ms": per_stage, "memory_mib": memory, "failures": failures,
            "success_rate": None, "lift_rate": None, "per_object": {}, "markdown": md}
