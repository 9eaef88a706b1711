"""``bench perceive``: perception latency on 176 x 144 synthetic SwissRanger frames (the perception training
scenes, cast by the adapter's camera), p50/p90 per stage [ms].

    stairgrasp bench perceive [--frames N] [--repeats R] [--seed S] [--perception-model F]

Goal: perceive() <= 20 ms per frame. The octree (built lazily by whoever first asks for the collision world)
is timed separately.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .common import BenchOptions, SuiteOption

__all__ = ["OPTIONS", "run"]

OPTIONS = (SuiteOption("--frames", int, 20, "frames"), SuiteOption("--repeats", int, 5, "repeats"),
           SuiteOption("--perception-model", str, "", "grasp-point model file (default: the shipped one)"))


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.clients.training.perception import random_scene
    from stairgrasp.services.perception import FeatureConfig, PerceptionConfig, default_model, load_model, perceive

    frames, repeats, seed = options.param("frames"), options.param("repeats"), options.seed
    if frames < 1 or repeats < 1:
        raise ValueError(f"--frames and --repeats must be >= 1, got {frames} and {repeats}")
    path = options.param("perception_model")
    model = load_model(path) if path else default_model()
    config = PerceptionConfig(features=FeatureConfig.for_names(model.feature_names))
    scenes = [random_scene(seed + i) for i in range(frames)]
    perceive(scenes[0], config, workspace=scenes[0].workspace, model=model)  # warm-up
    stages: dict[str, list[float]] = {}
    for _ in range(repeats):
        for scene in scenes:
            result = perceive(scene, config, workspace=scene.workspace, model=model)
            for k, v in result.timings_ms.items():
                stages.setdefault(k, []).append(v)
            t = time.perf_counter()
            result.occupancy.octree()
            stages.setdefault("octree (lazy)", []).append((time.perf_counter() - t) * 1e3)
    out = {k: {"p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90))} for k, v in stages.items()}
    rows = ["| stage | p50 [ms] | p90 [ms] |", "|---|---|---|"]
    rows += [f"| {k} | {v['p50']:.2f} | {v['p90']:.2f} |" for k, v in out.items()]
    md = (f"## perceive ({frames} frames x {repeats} repeats, 176 x 144, seed {seed})\n\n" + "\n".join(rows)
          + f"\n\n{len(model.feature_names)} features. Goal: perceive (total) <= 20 ms per frame.\n")
    return {"trials": frames * repeats, "success_rate": None, "lift_rate": None, "per_object": {},
            "latency_ms": out.get("total", {"p50": None, "p90": None}), "stage_ms": out, "markdown": md}
