"""``bench trials``: simulated grasp trials per minute on one core, fast and full mode.

Each trial resets ``table_box`` with a new seed (the block at a random pose), finds a top-down grasp across
the block's narrow side from its true pose (palm 2 cm above the top, a DLS IK from a fixed seed), and runs
it. The IK is timed apart from the trials. Success rates are printed for information only: this is a speed
benchmark (the grasps come from ground truth, not from the pipeline).

    stairgrasp bench trials [--trials N] [--cpu K]

The process is pinned to core ``--cpu`` while it measures (and unpinned after).
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .common import BenchOptions, SuiteOption

if TYPE_CHECKING:
    from stairgrasp.adapters.stair2.trials import ArmKinematics
    from stairgrasp.adapters.stair2.world import SimWorld

__all__ = ["OPTIONS", "run"]

OPTIONS = (SuiteOption("--cpu", int, 0, "the core to pin to"),)
DEFAULT_TRIALS = 20

Q_SEED = np.array([0.0, 0.8, 0.0, 1.6, 0.0, 0.7, 0.0])


def top_down_grasp(world: SimWorld, kin: ArmKinematics) -> np.ndarray | None:
    """Arm q for a top-down palm over the block, closing across its narrow (x) side, or None."""
    T_obj = world.object_poses()["block"]
    size_z = 0.12
    for sign in (1.0, -1.0):
        x = sign * T_obj[:3, 0]
        x[2] = 0.0
        x /= np.linalg.norm(x)
        z = np.array([0.0, 0.0, -1.0])
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = T_obj[:3, 3] + [0.0, 0.0, size_z + 0.02]
        q, ok = kin.solve(Q_SEED, T, q_posture=Q_SEED, max_iter=300)
        if ok:
            return q
    return None


def _rate(n_trials: int, fast: bool) -> dict[str, float]:
    from stairgrasp.adapters.stair2.trials import ArmKinematics, Grasp, run_trial
    from stairgrasp.adapters.stair2.world import SimWorld

    with SimWorld.from_scene("table_box", seed=0) as world:
        kin = ArmKinematics(world)
        t_trials = t_ik = 0.0
        done = lifted = held = 0
        for i in range(n_trials):
            t0 = time.perf_counter()
            world.reset(seed=i)
            t1 = time.perf_counter()
            q = top_down_grasp(world, kin)
            t2 = time.perf_counter()
            t_ik += t2 - t1
            if q is None:
                continue
            r = run_trial(world, Grasp(q, "power", 0.5), fast=fast)
            t_trials += (t1 - t0) + (time.perf_counter() - t2)
            done += 1
            lifted += r.lifted
            held += r.held
    return {"trials": done, "per_minute": 60.0 * done / t_trials if t_trials > 0 else 0.0,
            "ik_ms": 1e3 * t_ik / n_trials,
            "lift_rate": lifted / max(done, 1), "held_rate": held / max(done, 1)}


def run(options: BenchOptions) -> dict[str, Any]:
    n_trials, cpu = options.trials or DEFAULT_TRIALS, options.param("cpu")
    pinned = hasattr(os, "sched_setaffinity")
    before = os.sched_getaffinity(0) if pinned else None
    if pinned:
        if cpu not in before:
            raise ValueError(f"--cpu {cpu}: this process may run on cores {sorted(before)} only")
        os.sched_setaffinity(0, {cpu})
    try:
        modes = {("fast" if fast else "full"): _rate(n_trials, fast) for fast in (True, False)}
    finally:
        if pinned:
            os.sched_setaffinity(0, before)
    lines = [f"{mode} mode: {s['per_minute']:.0f} trials/min on one core "
             f"({s['trials']} trials, reset + trial; IK {s['ik_ms']:.1f} ms apart), "
             f"lifted {s['lift_rate']:.0%}, held {s['held_rate']:.0%}" for mode, s in modes.items()]
    md = f"## trials ({n_trials} a mode, core {cpu})\n\n```\n" + "\n".join(lines) + "\n```\n"
    return {"trials": n_trials, "success_rate": None, "lift_rate": None,  # a speed benchmark: rates in "modes"
            "per_object": {}, "latency_ms": {"p50": None, "p90": None}, "modes": modes, "markdown": md}
