"""``bench strategies``: comparative vs orthogonal vs componentwise vs random on the same scenes (one novel
object of seed 000 Table 6.1 a scene; the same placement and camera noise for every strategy)."""

from __future__ import annotations

from typing import Any

from .common import BenchOptions
from ..catalogue import SINGLE_CLASSES, single_scene
from .report import base_result, group_rates, pct, write_outputs
from .runner import Trial, run_trials, trial_seed

__all__ = ["run", "STRATEGIES"]

STRATEGIES = ("comparative", "orthogonal", "componentwise", "random")
# seed 001 section 4: comparative 75% on 20 attempts vs "roughly 50%" choosing at random from the candidates;
# seed 002: componentwise 98.4% on its own objects
SEED_NOTES = {"comparative": "75% (seed 001, 20 trials)", "random": "~50% (seed 001)",
              "orthogonal": "see `bench orthogonal`", "componentwise": "98.4% (seed 002, its objects)"}
DEFAULT_SCENES = 13


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.adapters.stair2.scene import scene_from_dict

    n = options.trials or DEFAULT_SCENES
    trials = []
    for i in range(n):
        rng, ws, rs = trial_seed(options.seed, "strategies", i)
        cls = SINGLE_CLASSES[i % len(SINGLE_CLASSES)]
        scene = scene_from_dict(single_scene(cls, rng))
        for k, strategy in enumerate(STRATEGIES):
            trials.append(Trial(i * len(STRATEGIES) + k, scene, ws, rs, strategy=strategy,
                                tags=(("strategy", strategy), ("class", cls.name), ("size", cls.size))))
    records = run_trials(trials, options.jobs, options.robot, options.selection_model,
                         rehearse=options.rehearse, label="strategies", config=options.config)
    per_strategy = group_rates(records, "strategy")
    classes = list(dict.fromkeys(r["tags"]["class"] for r in records))
    matrix = {s: {c: group_rates([r for r in records if r["strategy"] == s and r["tags"]["class"] == c], "class")
                  .get(c, {}).get("success_rate") for c in classes} for s in STRATEGIES}
    rows = ["| strategy | scenes | chosen grasp holds (fast trial) | lifted | held | seed |",
            "|---|---|---|---|---|---|"]
    for s in STRATEGIES:
        g = per_strategy[s]
        rows.append(f"| {s} | {g['trials']} | {pct(g['fast_held_rate'])} | {pct(g['lift_rate'])} | "
                    f"{pct(g['success_rate'])} | {SEED_NOTES[s]} |")
    crow = ["| class | " + " | ".join(STRATEGIES) + " |", "|---|" + "---|" * len(STRATEGIES)]
    for c in classes:
        crow.append(f"| {c} | " + " | ".join(pct(matrix[s][c]) for s in STRATEGIES) + " |")
    fails = {s: per_strategy[s]["failures"] for s in STRATEGIES}
    result = base_result(records, len(records))
    md = (f"## strategies ({n} scenes, each with every strategy, seed {options.seed})\n\n" + "\n".join(rows)
          + "\n\nHeld by class:\n\n" + "\n".join(crow) + f"\n\nFailures by strategy and stage: {fails}.\n")
    result.update(per_object=per_strategy, per_class=per_strategy, by_class=matrix, records=records, markdown=md,
                  strategy="all")
    write_outputs(options, result, {c: {} for c in classes}, "held by class and strategy", series=matrix)
    return result
