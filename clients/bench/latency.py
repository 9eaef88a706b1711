"""``bench latency``: whole requests (capture to trajectory, no execution) against `stairgrasp serve` in another
process through a router, on single-object scenes; the first (cold) request apart from the warm ones, each per
stage; the server's resident memory as requests go on; and how the search's cost grows with its work.

1. Requests: ``--trials`` (default 200) grasp requests, alternating ``table_box`` and ``table_kitchen`` resets;
   cold = the first request after the server started (compiled kernels and caches are built then), warm = the
   rest. Resident memory of the server after start, after request 1, 10, 100 and the last; the growth from
   request 100 to the last is the "flat once warm" figure (issue 13: under 10% from 100 to 1000).
2. Scaling (in this process, ``--repeats`` searches a point, median; 0 skips it): the search service's work
   for one request (the scene's octree from the wire cloud, then ``expand``, full mode) on a ``table_box``
   frame against the number of grasp points (5, 10, 20, 40: the first k of perception's top 40, taken 1 cm
   apart instead of the default 2.5 cm, which leaves about 25 on this frame's box) and against the
   cloud's size (every 4th, 2nd and every point, 20 grasp points); a table and ``latency_scaling.png``.
3. The batched checker against coal (with the scaling; ``checker_against_coal``): the search on the frame's first
   5 grasp points with the grid, distance field and compiled tests and with coal for every check, the
   candidates each keeps compared (the disagreements must be 0: the fast verdicts are exact); and checks per
   second of one hand geom, compiled against coal, on the same random poses.

Numbers only: nothing here asserts a time. Goals (issue 13): whole p50 <= 150 ms, p99 <= 400 ms; search p50
<= 50 ms; score p50 <= 10 ms; plan p50 <= 30 ms.

    stairgrasp bench latency [--trials 200] [--repeats 3] [--seed 0] [--out DIR]
"""

from __future__ import annotations

import logging
import statistics
import subprocess
import sys
import time
from pathlib import Path

from stairgrasp import protocol as p

from ..net import free_port, wait_port
from .common import BenchOptions, SuiteOption, percentiles

__all__ = ["OPTIONS", "run", "rss_mib", "search_scaling"]

log = logging.getLogger(__name__)
SCENES = ("table_box", "table_kitchen")
OPTIONS = (SuiteOption("--repeats", int, 3, "searches per scaling point (0: no scaling table)"),)
POINT_COUNTS = (5, 10, 20, 40)
CHECKED_POINTS = 5  # grasp points of the search run with coal for every check (part 3)
CLOUD_STRIDES = (4, 2, 1)
MEMORY_AT = (1, 10, 100)


def rss_mib(pid: int) -> float:
    """Resident set size of a process [MiB] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def _requests(options: BenchOptions, n: int) -> dict:
    """``n`` grasp requests against a served stack in other processes (module docstring, part 1)."""
    from stairgrasp.clients.client import GraspClient, GraspError
    from stairgrasp.clients.demo import wait_for_services
    from stairgrasp.clients.wiring import DEFAULT_SERVICES

    cmd = [sys.executable, "-m", "stairgrasp.clients.cli"]
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(cmd + ["router", "--listen", ep], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    server = None
    totals: list[tuple[int, float]] = []  # (request number, ms)
    stages: list[tuple[int, dict[str, float]]] = []
    failures: dict[str, int] = {}
    memory: dict[str, float] = {}
    try:
        wait_port(port)
        server = subprocess.Popen(cmd + ["serve", "--connect", ep], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        with GraspClient(connect=ep) as client:
            wait_for_services(client.caller, tuple(DEFAULT_SERVICES), timeout=120)
            memory["after_start"] = rss_mib(server.pid)
            for i in range(n):
                scene = SCENES[i % len(SCENES)] if i % 2 == 0 else "table_box"
                client.caller.call("adapter", "reset", p.ResetRequest(scene=scene, seed=options.seed + i),
                                   instance=options.robot, timeout=30)
                t0 = time.perf_counter()
                try:
                    result = client.grasp(strategy=options.strategy, execute=False, timeout=60.0,
                                          robot=options.robot, seed=options.seed + i)
                    totals.append((i, (time.perf_counter() - t0) * 1e3))
                    stages.append((i, dict(result.stage_ms)))
                except GraspError as e:
                    failures[e.code.value] = failures.get(e.code.value, 0) + 1
                if i + 1 in MEMORY_AT or i + 1 == n:
                    memory[f"after_{i + 1}"] = rss_mib(server.pid)
    finally:
        for proc in (server, router):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()

    def split(rows: list[tuple[int, float]]) -> dict[str, dict[str, float]]:
        cold = [v for i, v in rows if i == 0]
        return {"cold": percentiles(cold), "warm": percentiles([v for i, v in rows if i > 0])}

    names = sorted({k for _, s in stages for k in s})
    per_stage = {k: split([(i, s[k]) for i, s in stages if k in s]) for k in names}
    out = {"latency": split(totals), "stage": per_stage, "memory_mib": memory, "failures": failures}
    if "after_100" in memory and n > 100:
        out["memory_growth_100_to_last"] = memory[f"after_{n}"] / memory["after_100"] - 1.0
    return out


def search_scaling(seed: int = 0, repeats: int = 3) -> dict:
    """The search service's time for one request [ms] (median of ``repeats``) on a ``table_box`` frame: octree
    from the wire cloud + ``expand`` in full mode, against the number of grasp points and the cloud's size
    (module docstring, part 2). Returns {"points": [{k, ms, candidates}], "cloud": [{points, ms, candidates}]}."""
    import numpy as np

    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import stair2_robot
    from stairgrasp.services.perception import ClassifierConfig, PerceptionConfig, perceive
    from stairgrasp.services.robot_model import obstacle_from_points
    from stairgrasp.services.search import SearchConfig, expand

    robot = stair2_robot()
    with SimWorld.from_scene("table_box", seed=seed) as world:
        frame = world.capture()
    # grasp points 1 cm apart (the default NMS radius, 2.5 cm, leaves about 25 on this frame's box)
    result = perceive(frame, PerceptionConfig(classifier=ClassifierConfig(top_k=max(POINT_COUNTS), nms_radius=0.01)))
    cloud = np.asarray(result.cloud.points_world, np.float32).astype(np.float64)  # as it travels on the wire
    labels = np.asarray(result.point_segment, np.int32)
    gp = result.grasp_points
    points, segments = np.asarray(gp.points_world, np.float32).astype(np.float64), np.asarray(gp.segment_ids)

    def timed(k: int, stride: int) -> tuple[float, int]:
        times, n = [], 0
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            obstacle = obstacle_from_points(cloud[::stride])
            found = expand(points[:k], obstacle, robot.model, config=SearchConfig(mode="full"),
                           segment_ids=segments[:k], cloud=cloud[::stride], labels=labels[::stride])
            times.append((time.perf_counter() - t0) * 1e3)
            n = len(found.candidates)
        return statistics.median(times), n

    timed(min(5, len(points)), 1)  # warm-up: the first search compiles kernels and builds per-model tables
    rows_k = []
    for k in POINT_COUNTS:
        if k > len(points):
            log.warning("perception gave %d grasp points on table_box: no row for %d", len(points), k)
            continue
        ms, n = timed(k, 1)
        rows_k.append({"grasp_points": k, "ms": ms, "candidates": n})
    rows_c = []
    k_cloud = min(20, len(points))
    for stride in CLOUD_STRIDES:
        ms, n = timed(k_cloud, stride)
        rows_c.append({"cloud_points": int(len(cloud[::stride])), "grasp_points": k_cloud, "ms": ms, "candidates": n})
    return {"points": rows_k, "cloud": rows_c, "repeats": max(1, repeats),
            "checker": checker_against_coal(robot.model, cloud, labels, points, segments, seed)}


def checker_against_coal(model, cloud, labels, points, segments, seed: int, k: int = CHECKED_POINTS) -> dict:
    """The batched checker against coal (module docstring, part 3): the search on the first ``k`` grasp points
    of the frame with the grid, distance field and compiled tests, and with coal asked every check, the
    candidates compared (disagreements: kept by one and not the other, by configuration); and checks per second,
    compiled against coal, on the same random hand poses in ``bench search``'s box scene
    (``search.collision_rates``)."""
    import numpy as np

    from stairgrasp.services.robot_model import obstacle_from_points
    from stairgrasp.services.search import SearchConfig, expand

    from .search import box_scene, collision_rates

    k = min(k, len(points))
    obstacle = obstacle_from_points(cloud)
    runs = {}
    configs = (("batched", SearchConfig(mode="full")), ("coal", SearchConfig(mode="full", grid_min_configs=10**9)))
    for name, cfg in configs:
        t0 = time.perf_counter()
        found = expand(points[:k], obstacle, model, config=cfg, segment_ids=segments[:k], cloud=cloud, labels=labels)
        runs[name] = (found, (time.perf_counter() - t0) * 1e3)

    def keys(found) -> set:
        c = found.candidates
        return {(int(c.point_index[i]), int(c.spread[i]), float(c.opening[i]), float(c.standoff[i]),
                 c.q_arm[i].tobytes()) for i in range(len(c))}

    fast, exact = keys(runs["batched"][0]), keys(runs["coal"][0])
    rates = collision_rates(model, obstacle_from_points(box_scene(np.random.default_rng(seed), 0.75, (0.55, 0.0),
                                                                  (0.06, 0.08, 0.12)).cloud, 0.01),
                            np.random.default_rng(seed))
    compiled = rates["hand_geom_classified_per_s (compiled grid + field + cube tests, grid built)"]
    return {"grasp_points": k, "batched_ms": runs["batched"][1], "coal_ms": runs["coal"][1],
            "batched_candidates": len(fast), "coal_candidates": len(exact),
            "kept_by_batched_only": len(fast - exact), "kept_by_coal_only": len(exact - fast),
            "coal_checks_per_s": rates["hand_geom_checks_per_s"], "compiled_checks_per_s": compiled,
            "ratio": compiled / rates["hand_geom_checks_per_s"],
            "left_to_coal_percent": rates["hand_geom_left_to_coal (compiled) [%]"]}


def _plot_scaling(scaling: dict, path: Path) -> Path | None:
    """Search time against grasp points and against cloud size, side by side; None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib is not installed: no plot written (pip install matplotlib)")
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    a.plot([r["grasp_points"] for r in scaling["points"]], [r["ms"] for r in scaling["points"]], "o-")
    a.set_xlabel("grasp points")
    a.set_ylabel("search [ms]")
    a.set_title("full cloud")
    b.plot([r["cloud_points"] for r in scaling["cloud"]], [r["ms"] for r in scaling["cloud"]], "o-")
    b.set_xlabel("cloud points")
    b.set_title(f"{scaling['cloud'][0]['grasp_points'] if scaling['cloud'] else 0} grasp points")
    for ax in (a, b):
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    fig.suptitle("search (octree + expand, full mode) on a table_box frame, median")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fmt(v: float) -> str:
    return "-" if v != v else (f"{v:.0f}" if v >= 100 else f"{v:.1f}")


def run(options: BenchOptions) -> dict:
    n = options.trials or 200
    repeats = int(options.param("repeats"))
    if repeats < 0:
        raise ValueError(f"--repeats must be >= 0, got {repeats}")
    req = _requests(options, n)
    rows = ["| stage | cold [ms] | warm p50 | warm p90 | warm p99 |", "|---|---|---|---|---|"]

    def row(name: str, s: dict) -> str:
        w = s["warm"]
        return f"| {name} | {_fmt(s['cold']['p50'])} | {_fmt(w['p50'])} | {_fmt(w['p90'])} | {_fmt(w['p99'])} |"

    rows.append(row("whole request (client wall time)", req["latency"]))
    rows += [row(k, v) for k, v in req["stage"].items()]
    mem = ", ".join(f"{k.replace('_', ' ')} {v:.0f} MiB" for k, v in req["memory_mib"].items())
    growth = req.get("memory_growth_100_to_last")
    md = (f"## latency ({options.strategy}, {n} requests, single-object scenes, no execution)\n\n"
          + "\n".join(rows) + f"\n\nResident memory of `stairgrasp serve`: {mem}"
          + (f"; growth from request 100 to {n}: {100 * growth:+.1f}%" if growth is not None else "") + ".\n"
          + (f"Failures: {req['failures']}.\n" if req["failures"] else ""))
    scaling = None
    if repeats > 0:
        scaling = search_scaling(options.seed, repeats)
        md += ("\n### search against its work (table_box frame, full mode, octree included, median of "
               f"{scaling['repeats']})\n\n| grasp points | cloud points | candidates | search [ms] |\n|---|---|---|---|\n")
        c = scaling["checker"]
        md_checker = (f"\nBatched checker against coal (part 3): the search on {c['grasp_points']} grasp points of "
                      f"the frame {c['batched_ms']:.0f} ms batched, {c['coal_ms']:.0f} ms with coal for every check; "
                      f"candidates {c['batched_candidates']} vs {c['coal_candidates']}, kept by one only: "
                      f"{c['kept_by_batched_only']} / {c['kept_by_coal_only']}. Hand geom checks on the same random "
                      f"poses (`bench search`'s box scene): {c['compiled_checks_per_s']:.0f}/s compiled (grid, field, "
                      f"cube tests; {c['left_to_coal_percent']:.2f}% left to coal) vs {c['coal_checks_per_s']:.0f}/s "
                      f"coal, ratio {c['ratio']:.1f}.\n")
        full_cloud = scaling["cloud"][-1]["cloud_points"] if scaling["cloud"] else 0
        md += "".join(f"| {r['grasp_points']} | {full_cloud} | {r['candidates']} | {_fmt(r['ms'])} |\n"
                      for r in scaling["points"])
        md += "".join(f"| {r['grasp_points']} | {r['cloud_points']} | {r['candidates']} | {_fmt(r['ms'])} |\n"
                      for r in scaling["cloud"])
        md += md_checker
        out_dir = Path(options.out_dir or Path("bench-results") / "latency")
        png = _plot_scaling(scaling, out_dir / "latency_scaling.png")
        if png is not None:
            md += f"\nPlot: {png}\n"
    md += "\nGoals (issue 13): whole p50 <= 150 ms, p99 <= 400 ms; search p50 <= 50 ms; score <= 10 ms; plan <= 30 ms.\n"
    return {"trials": n, "latency_ms": req["latency"]["warm"], "cold_ms": req["latency"]["cold"]["p50"],
            "stage_ms": req["stage"], "memory_mib": req["memory_mib"],
            "memory_growth_100_to_last": growth, "scaling": scaling, "failures": req["failures"],
            "success_rate": None, "lift_rate": None, "per_object": {}, "markdown": md}
