"""``bench planning``: grasp-motion planning alone on the WAM, single-object scenes.

    stairgrasp bench planning [--scenes 20] [--planner prm|rrtconnect] [--seed 0]

Each scene is a table (1 cm point grid at z = 0.75 m) with one block (6 x 10 x 12 cm) at a random pose in the
demo's placement region; candidates come from the search (full mode) on the block's top centre, ranked as
search returned them; the arm starts at home. Timed: ``GraspPlanner.plan`` only (scene octrees and search
are built beforehand). Reports p50/p90 [ms] of

- cold: a fresh planner per scene (roadmap built, then queried);
- warm: one planner kept across all scenes (the roadmap built once, re-validated lazily per scene);

and the roadmap counters and how often a candidate below the best was used. Goal: warm p50 <= 50 ms.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .common import BenchOptions, SuiteOption

if TYPE_CHECKING:
    from stairgrasp.services.planning import GraspPlanner, PlanningScene

__all__ = ["OPTIONS", "run"]

OPTIONS = (SuiteOption("--scenes", int, 20, "scenes"),
           SuiteOption("--planner", str, "prm", "the planner", ("prm", "rrtconnect")))


def grid(lo, hi, step: float = 0.01) -> np.ndarray:
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def block_points(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A 6 x 10 x 12 cm block on the table at a random x, y, yaw: its points and its top centre."""
    c = np.array([rng.uniform(0.45, 0.80), rng.uniform(-0.30, 0.30), 0.75])
    local = grid((-0.03, -0.05, 0.01), (0.03, 0.05, 0.12))
    yaw = rng.uniform(-np.pi, np.pi)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    return local @ R.T + c, c + np.array([0, 0, 0.13])


def percentiles(ms: list[float]) -> str:
    if not ms:
        return "n/a"
    return (f"p50 {np.percentile(ms, 50):7.1f} ms  p90 {np.percentile(ms, 90):7.1f} ms  "
            f"p99 {np.percentile(ms, 99):7.1f} ms  (n={len(ms)})")


def agreement(planner: GraspPlanner, scene: PlanningScene, n_edges: int = 30, seed: int = 7) -> dict[str, float]:
    """Seeded random edges (arm states around the ready posture, random hand openings) in a scene: the batched
    check of all of them against coal state by state (``RobotModel.in_collision`` at every interpolated state,
    the same resolution); disagreements (edges, states) and the cost per state of each [ms]."""
    model, ck = planner.model, planner.checker
    rng = np.random.default_rng(seed)
    ready = np.clip(np.array([0.0, 0.8, 0.0, 1.6, 0.0, 0.7, 0.0]), model.arm_lower, model.arm_upper)
    edges = []
    for _ in range(n_edges):
        a = np.clip(ready + rng.normal(0.0, 0.6, model.n_arm), model.arm_lower, model.arm_upper)
        b = np.clip(a + rng.normal(0.0, 0.4, model.n_arm), model.arm_lower, model.arm_upper)
        q_hand = model.hand.joint_values("power", float(rng.uniform(0, 1)))
        edges.append((np.concatenate((a, q_hand)), np.concatenate((b, q_hand))))
    res = planner.config.resolution
    Q = np.vstack([ck.interpolate(a, b, res) for a, b in edges])
    t = time.perf_counter()
    batched_states = ck.valid(Q, scene.full)
    t_batched = time.perf_counter() - t
    batched_edges = ck.motions_valid(edges, res, scene.full)
    n = model.n_arm
    t = time.perf_counter()
    coal_states = np.array([not model.in_collision(model.q_full(q[:n], q[n:]), scene.full.obstacle) for q in Q])
    t_coal = time.perf_counter() - t
    bounds = np.cumsum([0] + [len(ck.interpolate(a, b, res)) for a, b in edges])
    coal_edges = np.array([coal_states[i:j].all() for i, j in zip(bounds[:-1], bounds[1:])])
    return {"edges": len(edges), "states": len(Q), "edge_disagreements": int(np.sum(batched_edges != coal_edges)),
            "state_disagreements": int(np.sum(batched_states != coal_states)),
            "valid_edges": int(coal_edges.sum()), "valid_states": int(coal_states.sum()),
            "batched_ms_per_state": t_batched * 1e3 / len(Q), "coal_ms_per_state": t_coal * 1e3 / len(Q)}


def timed_states(planner: GraspPlanner, scene: PlanningScene, n: int = 300) -> float:
    """The checker's cost per state [ms] on random arm states in a scene."""
    model = planner.model
    rng = np.random.default_rng(1)
    q_arm = rng.uniform(model.arm_lower, model.arm_upper, (n, model.n_arm))
    Q = np.hstack((q_arm, np.tile(model.hand.joint_values("power", 0.5), (n, 1))))
    t = time.perf_counter()
    planner.checker.valid(Q, scene.full)
    return (time.perf_counter() - t) * 1e3 / n


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.adapters.registry import get_robot
    from stairgrasp.services.planning import GraspPlanner, NoPathError, PlanningConfig, PlanningScene
    from stairgrasp.services.robot_model import RobotModel
    from stairgrasp.services.search import SearchConfig, expand

    n_scenes, planner_name, seed = options.param("scenes"), options.param("planner"), options.seed
    if n_scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {n_scenes}")
    robot = get_robot("stair2")
    home = np.clip(np.array(robot.home_q), -np.inf, 3.0)  # the entry's J4 3.13 exceeds the MJCF's 3.1 limit
    model = RobotModel.from_mjcf(robot.mjcf_path, robot.hand, robot.arm_joints, home)
    start_q = np.concatenate((home, robot.hand.joint_values("power", 0.0)))
    rng = np.random.default_rng(seed)
    table = grid((0.35, -0.6, 0.75), (1.15, 0.6, 0.75))
    cases, scene_ms = [], []
    for _ in range(n_scenes):
        block, top = block_points(rng)
        labels = np.concatenate((np.zeros(len(table), int), np.ones(len(block), int)))
        t = time.perf_counter()
        scene = PlanningScene.from_points(np.vstack((table, block)), labels, 1)
        scene_ms.append((time.perf_counter() - t) * 1e3)
        found = expand(top[None, :], scene.full.obstacle, model, config=SearchConfig()).candidates
        if found:
            cases.append((scene, found))
    config = PlanningConfig(planner=planner_name, seed=seed)
    kept = GraspPlanner(model, robot.velocity_limits, robot.acceleration_limits, config)
    cold, warm, fallbacks, failures = [], [], 0, 0
    states, coal_calls, warm_cpu = [], [], []
    for scene, found in cases:
        for planner, out in ((GraspPlanner(model, robot.velocity_limits, robot.acceleration_limits, config), cold),
                             (kept, warm)):
            ck = planner.checker
            counts = (ck.n_states_checked, ck.n_narrow_phase)
            t, c = time.perf_counter(), time.process_time()
            try:
                plan = planner.plan(PlanningScene(scene.full, scene.without_target), start_q, found)
            except NoPathError:
                failures += out is warm
                continue
            out.append((time.perf_counter() - t) * 1e3)
            fallbacks += (out is warm) and plan.rank > 0
            if out is warm:
                warm_cpu.append((time.process_time() - c) * 1e3)
                states.append(ck.n_states_checked - counts[0])
                coal_calls.append(ck.n_narrow_phase - counts[1])
    lines = [f"planner {planner_name}: {len(cases)} scenes with candidates of {n_scenes}",
             f"  cold (fresh roadmap): {percentiles(cold)}",
             f"  warm (kept roadmap):  {percentiles(warm)}",
             f"  warm, CPU time (this process; less sensitive to other load): {percentiles(warm_cpu)}",
             f"  scene build per request (not in the above): {percentiles(scene_ms)}"]
    if states:
        lines.append(f"  warm plan: {np.median(states):.0f} states checked, {np.median(coal_calls):.0f} coal calls "
                     f"(medians)")
    if config.planner == "prm" and cases:
        rm = kept.roadmap
        lines.append(f"  kept roadmap: {rm.stats}")
        # why lazy: OMPL's (non-lazy) PRM would validate every edge of a roadmap this size for each new scene
        states = int(np.sum(np.ceil(rm.lengths / config.resolution)))
        per_state = timed_states(kept, cases[-1][0])
        lines.append(f"  eager re-validation per scene: {len(rm.edges)} edges, {states} states, "
                     f"~{states * per_state:.0f} ms at {per_state * 1e3:.0f} us/state "
                     f"(lazy: {rm.stats.edge_checks / max(rm.stats.queries, 1):.1f} edges/query)")
    lines.append(f"  warm plans to a lower-ranked candidate: {fallbacks}; no plan: {failures}")
    agree = agreement(kept, cases[-1][0]) if cases else None
    if agree:
        lines.append(f"  agreement on {agree['edges']} random edges ({agree['states']} states, "
                     f"{agree['valid_edges']} edges / {agree['valid_states']} states free) in the last scene: "
                     f"{agree['edge_disagreements']} edge and {agree['state_disagreements']} state disagreements "
                     f"with coal state by state; {agree['batched_ms_per_state'] * 1e3:.0f} us/state batched vs "
                     f"{agree['coal_ms_per_state'] * 1e3:.0f} us/state coal")
    md = f"## planning ({planner_name}, {n_scenes} scenes, seed {seed})\n\n```\n" + "\n".join(lines) + "\n```\n"

    def stats(ms: list[float]) -> dict[str, float | None]:
        if not ms:
            return {"p50": None, "p90": None, "p99": None, "n": 0}
        return {"p50": float(np.percentile(ms, 50)), "p90": float(np.percentile(ms, 90)),
                "p99": float(np.percentile(ms, 99)), "n": len(ms)}

    return {"trials": len(cases), "success_rate": None, "lift_rate": None, "per_object": {},
            "latency_ms": stats(warm), "cold_ms": stats(cold), "warm_ms": stats(warm), "warm_cpu_ms": stats(warm_cpu), "scene_ms": stats(scene_ms),
            "states_checked": float(np.median(states)) if states else None,
            "coal_calls": float(np.median(coal_calls)) if coal_calls else None, "agreement": agree,
            "fallbacks": fallbacks, "failures": failures, "markdown": md}
