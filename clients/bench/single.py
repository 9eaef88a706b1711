"""``bench single``: one object at a random pose on the table, seed 000 Table 6.1 (13 novel classes, small /
medium / large; every trial a new instance; 10 instances a class by default, so one trial moves a class's rate
by 10 points), or ``--objects DIR`` (one user mesh a trial).

Every trial runs twice in the same run: with the hand's pad friction of robot.xml (0.8; the table's ``held``)
and again, same scene, seed and request, with the pad friction at ``--pad-friction`` (default 0.5; its own
column and ``success_rate_pad_0_5`` in the JSON): a grasp that holds only with the higher friction is fragile.
``--pad-friction 0`` skips the second pass."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .common import BenchOptions, SuiteOption
from ..catalogue import SINGLE_CLASSES, single_scene
from .report import base_result, group_rates, pct, write_outputs
from .runner import Trial, run_trials, trial_seed

__all__ = ["OPTIONS", "run", "SEED_TABLE_6_1", "trials_for", "pad_key"]

# seed 000 Table 6.1: class -> (prediction good, actual success) on the real STAIR 2 (150 trials)
SEED_TABLE_6_1: dict[str, tuple[float, float]] = {
    "ball": (0.80, 0.80), "apple": (0.90, 0.80), "gamepad": (0.85, 0.80), "CD container": (0.70, 0.60),
    "helmet": (1.00, 1.00), "ski boot": (0.80, 0.80), "plate bundle": (1.00, 0.80), "box": (0.90, 0.90),
    "robot arm link": (0.90, 0.80), "cardboard tube": (0.70, 0.65), "foam": (0.60, 0.60),
    "styrofoam": (0.80, 0.70), "coil of wire": (0.70, 0.70),
}
SEED_OVERALL = (0.813, 0.76)  # seed 000 section 6.3: prediction good 81.3%, success 76%
SEED_MEDIUM = (0.92, 0.86)
DEFAULT_TRIALS = 10 * len(SINGLE_CLASSES)  # 10 instances a class
OPTIONS = (SuiteOption("--pad-friction", float, 0.5, "the hand's pad friction of the second pass (0 skips it)"),)


def pad_key(pad: float) -> str:
    """The JSON key of the held rate at pad friction ``pad``: ``success_rate_pad_0_5`` for 0.5."""
    return "success_rate_pad_" + f"{pad:g}".replace(".", "_")


def _meshes(folder: str) -> list[Path]:
    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in (".obj", ".stl"))
    if not files:
        raise ValueError(f"--objects {folder}: no .obj or .stl files there")
    return files


def trials_for(options: BenchOptions, suite: str = "single") -> list[Trial]:
    """The suite's trials: trial i is class i mod 13 (or mesh i mod n), a new instance and placement."""
    from stairgrasp.adapters.stair2.scene import mesh_scene, scene_from_dict

    n = options.trials or DEFAULT_TRIALS
    meshes = _meshes(options.objects) if options.objects else None
    trials = []
    for i in range(n):
        rng, world_seed, request_seed = trial_seed(options.seed, suite, i)
        if meshes:
            path = meshes[i % len(meshes)]
            scene, tags = mesh_scene(path), (("class", path.stem), ("size", "-"))
        else:
            cls = SINGLE_CLASSES[i % len(SINGLE_CLASSES)]
            scene, tags = scene_from_dict(single_scene(cls, rng)), (("class", cls.name), ("size", cls.size))
        trials.append(Trial(i, scene, world_seed, request_seed, strategy=options.strategy, tags=tags))
    return trials


def rehearsal_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """How the rehearsal's verdicts fared: requests where a candidate held on the copy (``copy_held``), the
    share of those that held on the object (``precision``, None when none), how many held without one, the
    rehearse stage's p50 [ms] and the mean number of candidates tried."""
    with_copy = [r for r in records if r.get("rehearsal_held")]
    times = [r["stage_ms"]["rehearse"] for r in records if "rehearse" in r.get("stage_ms", {})]
    return {"copy_held": len(with_copy),
            "precision": sum(bool(r["held"]) for r in with_copy) / len(with_copy) if with_copy else None,
            "held_without": sum(bool(r["held"]) for r in records if not r.get("rehearsal_held")),
            "p50_ms": float(np.median(times)) if times else 0.0,
            "mean_rehearsed": float(np.mean([r.get("rehearsed") or 0 for r in records])) if records else 0.0}


def run(options: BenchOptions) -> dict[str, Any]:
    pad = float(options.param("pad_friction"))
    if not 0.0 <= pad <= 1.0:
        raise ValueError(f"--pad-friction must be in [0, 1] (0 skips the second pass), got {pad}")
    trials = trials_for(options)
    n = len(trials)
    second = [dataclasses.replace(t, index=n + t.index, scene=dataclasses.replace(t.scene, pad_friction=pad))
              for t in trials] if pad > 0.0 else []
    both = run_trials(trials + second, options.jobs, options.robot, options.selection_model,
                      rehearse=options.rehearse, label="single", config=options.config)
    records, records_pad = both[:n], both[n:]
    per_class = group_rates(records, "class")
    per_size = group_rates(records, "size")
    key = pad_key(pad)
    pad_groups = {"class": group_rates(records_pad, "class"), "size": group_rates(records_pad, "size")}
    for groups, tag in ((per_class, "class"), (per_size, "size")):
        for name, g in groups.items():
            g[key] = pad_groups[tag][name]["success_rate"] if records_pad else None
    result = base_result(records, len(records))
    result["pad_friction_second_pass"] = pad if records_pad else None
    result[key] = base_result(records_pad, len(records_pad))["success_rate"] if records_pad else None
    preds = [r["p_good"] > 0.5 for r in records if r.get("p_good") is not None]
    result["prediction_good"] = sum(preds) / len(records) if records else None
    rows = ["| class | size | trials | prediction good | chosen grasp holds (fast trial) | lifted | held | "
            f"held, pad friction {pad:g} | seed 000: prediction good | seed 000: actual success |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    size_of = {r["tags"]["class"]: r["tags"]["size"] for r in records}
    for c, g in per_class.items():
        seed = SEED_TABLE_6_1.get(c)
        rows.append(f"| {c} | {size_of[c]} | {g['trials']} | {pct(g['prediction_good'])} | "
                    f"{pct(g['fast_held_rate'])} | {pct(g['lift_rate'])} | "
                    f"{pct(g['success_rate'])} | {pct(g[key])} | "
                    f"{pct(seed[0]) if seed else '-'} | {pct(seed[1]) if seed else '-'} |")
    for s, g in per_size.items():
        seed = SEED_MEDIUM if s == "medium" else None
        rows.append(f"| **all {s}** | {s} | {g['trials']} | {pct(g['prediction_good'])} | "
                    f"{pct(g['fast_held_rate'])} | {pct(g['lift_rate'])} | "
                    f"{pct(g['success_rate'])} | {pct(g[key])} | "
                    f"{pct(seed[0]) if seed else '-'} | {pct(seed[1]) if seed else '-'} |")
    rows.append(f"| **all** | | {len(records)} | {pct(result['prediction_good'])} | "
                f"{pct(result['fast_held_rate'])} | {pct(result['lift_rate'])} | "
                f"{pct(result['success_rate'])} | {pct(result[key])} | "
                f"{pct(SEED_OVERALL[0])} | {pct(SEED_OVERALL[1])} |")
    fails = ", ".join(f"{k} {v}" for k, v in sorted(result["failures"].items(), key=lambda kv: -kv[1]))
    lat = result["latency_ms"]
    md = (f"## single ({options.strategy}, {len(records)} trials, seed {options.seed}"
          + (f", meshes from {options.objects}" if options.objects else "") + ")\n\n" + "\n".join(rows)
          + "\n\nPrediction good = the chosen grasp's P(good) > 0.5 (comparative only; the seed's column is the "
          "share that looked good in its simulator). Chosen grasp holds (fast trial) = the same grasp from the same "
          "reset with the arm placed at the pre-grasp instead of driven along the planned path. Held, pad friction "
          f"{pad:g} = the same trials again with the hand's pad friction at {pad:g} instead of robot.xml's 0.8."
          f" Failures by stage: "
          f"{fails or 'none'}. Request wall time incl. execution: p50 {lat['p50']:.0f} ms, p90 {lat['p90']:.0f} ms."
          "\nGoal on this simulator: held >= 90%.\n")
    if options.rehearse:
        result["rehearsal"] = rehearsal_summary(records)
        r = result["rehearsal"]
        md += (f"\nRehearsal (`--rehearse {options.rehearse}`): a candidate held on the perceived copy in "
               f"{r['copy_held']} of {len(records)} requests, and {pct(r['precision'])} of those held on the object "
               f"({r['held_without']} of the {len(records) - r['copy_held']} others held); rehearse stage p50 "
               f"{r['p50_ms']:.0f} ms, {r['mean_rehearsed']:.1f} candidates tried a request.\n")
    result.update(per_object=per_class, per_class=per_class, per_size=per_size, records=records,
                  records_pad=records_pad, markdown=md)
    series = {"held": {c: g["success_rate"] for c, g in per_class.items()}}
    if records_pad:
        series[f"held, pad {pad:g}"] = {c: g[key] for c, g in per_class.items()}
    write_outputs(options, result, per_class, f"single objects ({options.strategy})", series)
    return result
