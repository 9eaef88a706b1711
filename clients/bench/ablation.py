"""``bench ablation``: seed 000 section 6.1, the search with components removed: ``naive`` (one IK solution a
grasp point), ``roll`` (+ 12 wrist rolls), ``full`` (+ 7 x 4 wrist directions). On training-like objects
(plates, bowls, blocks, cups; a held-out scene stream) as the seed did: per mode the mean candidate count, the
share of good candidates (``sample`` candidates a scene tried as fast trials from the same reset: held = good),
and the success of a full request with that mode."""

from __future__ import annotations

from typing import Any

import numpy as np

from .common import BenchOptions
from .report import base_result, group_rates, pct, write_outputs
from .runner import Trial, run_trials, trial_seed

__all__ = ["run", "MODES", "SEED_SECTION_6_1"]

MODES = ("naive", "roll", "full")
# seed 000 section 6.1: mode -> (candidates, share good, success)
SEED_SECTION_6_1 = {"naive": ("~5 (<= 20)", "~30% (1-2 good)", "< 50%"), "roll": ("~100", "~30%", "> 70%"),
                    "full": ("~1000", "slightly < 30%", "~ +5% over roll")}
DEFAULT_SCENES = 12
SAMPLE = 10  # candidates tried per scene and mode
ABLATION_STREAM = 11  # scene stream of training_scene (clients/training/selection_data.py); training uses 0


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.clients.training.selection_data import training_scene

    n = options.trials or DEFAULT_SCENES
    trials = []
    for i in range(n):
        scene, world_seed = training_scene(options.seed, i, stream=ABLATION_STREAM)
        _, _, request_seed = trial_seed(options.seed, "ablation", i)
        for m, mode in enumerate(MODES):
            trials.append(Trial(i * len(MODES) + m, scene, world_seed, request_seed, strategy=options.strategy,
                                search_mode=mode, kind="ablation", sample=SAMPLE,
                                tags=(("mode", mode), ("class", scene.objects[0].name), ("scene", str(i)))))
    records = run_trials(trials, options.jobs, options.robot, options.selection_model,
                         rehearse=options.rehearse, label="ablation", config=options.config)
    per_mode = group_rates(records, "mode")
    rows = ["| mode | scenes | mean candidates | good among sampled | scenes with no good sampled | lifted | held | "
            "seed 000: candidates | seed 000: good | seed 000: success |", "|---|---|---|---|---|---|---|---|---|---|"]
    for mode in MODES:
        rs = [r for r in records if r["search_mode"] == mode]
        g = per_mode[mode]
        sampled = sum(r["sampled"] for r in rs)
        good = sum(r["sampled_good"] for r in rs)
        g.update(mean_candidates=float(np.mean([r["n_candidates"] for r in rs])),
                 share_good=good / sampled if sampled else None, sampled=sampled,
                 scenes_without_good=sum(1 for r in rs if r["sampled_good"] == 0))
        s = SEED_SECTION_6_1[mode]
        rows.append(f"| {mode} | {len(rs)} | {g['mean_candidates']:.0f} | {pct(g['share_good'])} of {sampled} | "
                    f"{g['scenes_without_good']} | {pct(g['lift_rate'])} | {pct(g['success_rate'])} | {s[0]} | "
                    f"{s[1]} | {s[2]} |")
    succ = [per_mode[m]["success_rate"] or 0.0 for m in MODES]
    ordered = succ[0] < succ[1] <= succ[2]
    result = base_result(records, len(records))
    fails = {m: per_mode[m]["failures"] for m in MODES}
    md = (f"## ablation ({options.strategy}, {n} scenes x {len(MODES)} modes, {SAMPLE} candidates sampled a "
          f"scene and mode, seed {options.seed})\n\n" + "\n".join(rows)
          + f"\n\nFailures by mode and stage: {fails}.\nGoal: naive < roll <= full in success: "
          + ("met" if ordered else "not met") + f" ({' / '.join(pct(s) for s in succ)}).\n")
    result.update(per_object=per_mode, per_class=per_mode, ordered=ordered, records=records, markdown=md)
    write_outputs(options, result, per_mode, "search ablation: held by mode",
                  series={"held": {m: per_mode[m]["success_rate"] for m in MODES},
                          "good among sampled": {m: per_mode[m]["share_good"] for m in MODES}})
    return result
