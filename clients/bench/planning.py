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
    return f"p50 {np.percentile(ms, 50):7.1f} ms  p90 {np.percentile(ms, 90):7.1f} ms  (n={len(ms)})"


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
    cases = []
    for _ in range(n_scenes):
        block, top = block_points(rng)
        labels = np.concatenate((np.zeros(len(table), int), np.ones(len(block), int)))
        scene = PlanningScene.from_points(np.vstack((table, block)), labels, 1)
        found = expand(top[None, :], scene.full.obstacle, model, config=SearchConfig()).candidates
        if found:
            cases.append((scene, found))
    config = PlanningConfig(planner=planner_name, seed=seed)
    kept = GraspPlanner(model, robot.velocity_limits, robot.acceleration_limits, config)
    cold, warm, fallbacks, failures = [], [], 0, 0
    for scene, found in cases:
        for planner, out in ((GraspPlanner(model, robot.velocity_limits, robot.acceleration_limits, config), cold),
                             (kept, warm)):
            t = time.perf_counter()
            try:
                plan = planner.plan(PlanningScene(scene.full, scene.without_target), start_q, found)
            except NoPathError:
                failures += out is warm
                continue
            out.append((time.perf_counter() - t) * 1e3)
            fallbacks += (out is warm) and plan.rank > 0
    lines = [f"planner {planner_name}: {len(cases)} scenes with candidates of {n_scenes}",
             f"  cold (fresh roadmap): {percentiles(cold)}",
             f"  warm (kept roadmap):  {percentiles(warm)}"]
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
    md = f"## planning ({planner_name}, {n_scenes} scenes, seed {seed})\n\n```\n" + "\n".join(lines) + "\n```\n"

    def stats(ms: list[float]) -> dict[str, float | None]:
        if not ms:
            return {"p50": None, "p90": None, "n": 0}
        return {"p50": float(np.percentile(ms, 50)), "p90": float(np.percentile(ms, 90)), "n": len(ms)}

    return {"trials": len(cases), "success_rate": None, "lift_rate": None, "per_object": {},
            "latency_ms": stats(warm), "cold_ms": stats(cold), "warm_ms": stats(warm), "fallbacks": fallbacks,
            "failures": failures, "markdown": md}
