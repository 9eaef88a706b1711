"""``bench clutter``: seed 000 Table 6.2 (more than 5 objects placed close or touching, terrain-like and
kitchen-like scenes; success = any object held), and declutter rounds in the style of VGN/GIGA (5 objects,
``pile`` and ``packed``; grasp until the table is clear or two grasps in a row failed)."""

from __future__ import annotations

from typing import Any

from .common import BenchOptions
from ..catalogue import CLUTTER_ENVIRONMENTS, DECLUTTER_LAYOUTS, clutter_scene, declutter_scene
from .report import base_result, group_rates, pct, write_outputs
from .runner import Trial, run_trials, trial_seed

__all__ = ["run", "SEED_TABLE_6_2"]

# seed 000 Table 6.2 (40 trials): (environment, object class) -> (prediction good, actual success)
SEED_TABLE_6_2: dict[tuple[str, str], tuple[float, float]] = {
    ("terrain", "long tube"): (0.875, 0.75), ("terrain", "rock"): (1.0, 0.75),
    ("kitchen", "plate"): (0.875, 0.75), ("kitchen", "bowl"): (0.75, 0.75),
}
SEED_OVERALL = 0.75
DEFAULT_TRIALS = 20
N_OBJECTS = 6  # "more than 5" (seed 000 section 6.4)


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.adapters.stair2.scene import scene_from_dict

    n = options.trials or DEFAULT_TRIALS
    rounds = max(1, n // 2)
    envs, layouts = list(CLUTTER_ENVIRONMENTS), list(DECLUTTER_LAYOUTS)
    trials = []
    for i in range(n):
        rng, ws, rs = trial_seed(options.seed, "clutter", i)
        env = envs[i % len(envs)]
        doc, classes = clutter_scene(env, rng, N_OBJECTS)
        trials.append(Trial(i, scene_from_dict(doc), ws, rs, strategy=options.strategy,
                            tags=(("environment", env), ("classes", ",".join(classes)), ("part", "clutter"))))
    for k in range(rounds):
        rng, ws, rs = trial_seed(options.seed, "declutter", k)
        layout = layouts[k % len(layouts)]
        doc, classes = declutter_scene(layout, rng)
        trials.append(Trial(n + k, scene_from_dict(doc), ws, rs, strategy=options.strategy, kind="declutter",
                            tags=(("layout", layout), ("classes", ",".join(classes)), ("part", "declutter"))))
    records = run_trials(trials, options.jobs, options.robot, options.selection_model,
                         rehearse=options.rehearse, label="clutter", config=options.config)
    clutter = [r for r in records if r["tags"]["part"] == "clutter"]
    declutter = [r for r in records if r["tags"]["part"] == "declutter"]

    # which class was grasped: the held object's class in its scene
    for r in clutter:
        classes = r["tags"]["classes"].split(",")
        r["held_class"] = classes[int(r["held_object"][1:])] if r.get("held_object") else None
    per_env = group_rates(clutter, "environment")
    result = base_result(clutter, len(clutter))
    grasped: dict[str, dict[str, int]] = {}
    for r in clutter:
        if r["held_class"]:
            e = grasped.setdefault(r["tags"]["environment"], {})
            e[r["held_class"]] = e.get(r["held_class"], 0) + 1
    rows = ["| environment | trials | prediction good | lifted | held (any object) | classes held | "
            "seed 000 (class: prediction good / success) |", "|---|---|---|---|---|---|---|"]
    for env, g in per_env.items():
        seed = "; ".join(f"{c}: {pct(v[0])} / {pct(v[1])}" for (e, c), v in SEED_TABLE_6_2.items() if e == env)
        held = ", ".join(f"{c} {k}" for c, k in sorted(grasped.get(env, {}).items())) or "-"
        rows.append(f"| {env} | {g['trials']} | {pct(g['prediction_good'])} | {pct(g['lift_rate'])} | "
                    f"{pct(g['success_rate'])} | {held} | {seed} |")
    rows.append(f"| **all** | {len(clutter)} | | {pct(result['lift_rate'])} | {pct(result['success_rate'])} | | "
                f"{pct(SEED_OVERALL)} success over 40 trials |")

    # declutter: grasp success = held / attempts, declutter rate = objects cleared / objects
    per_layout: dict[str, dict[str, Any]] = {}
    for r in declutter:
        d = per_layout.setdefault(r["tags"]["layout"], {"rounds": 0, "objects": 0, "attempts": 0, "cleared": 0,
                                                        "fell": 0, "failures": {}})
        d["rounds"] += 1
        d["objects"] += r["n_objects"]
        d["attempts"] += len(r["attempts"])
        d["cleared"] += r["cleared"]
        d["fell"] += r["fell"]
        for a in r["attempts"]:
            if not a["held"]:
                d["failures"][a["failure"] or "?"] = d["failures"].get(a["failure"] or "?", 0) + 1
    for d in per_layout.values():
        d["grasp_success_rate"] = d["cleared"] / d["attempts"] if d["attempts"] else None
        d["declutter_rate"] = d["cleared"] / d["objects"] if d["objects"] else None
    drows = ["| layout | rounds | objects | grasps | held | fell off | grasp success | declutter rate |",
             "|---|---|---|---|---|---|---|---|"]
    for lay, d in per_layout.items():
        drows.append(f"| {lay} | {d['rounds']} | {d['objects']} | {d['attempts']} | {d['cleared']} | {d['fell']} | "
                     f"{pct(d['grasp_success_rate'])} | {pct(d['declutter_rate'])} |")
    fails = ", ".join(f"{k} {v}" for k, v in sorted(result["failures"].items(), key=lambda kv: -kv[1]))
    dfails = {}
    for d in per_layout.values():
        for k, v in d["failures"].items():
            dfails[k] = dfails.get(k, 0) + v
    md = (f"## clutter ({options.strategy}, {len(clutter)} scenes of {N_OBJECTS} objects, seed {options.seed})\n\n"
          + "\n".join(rows) + f"\n\nFailures by stage: {fails or 'none'}.\n\n"
          f"### declutter ({len(declutter)} rounds of 5 objects, VGN/GIGA style)\n\n" + "\n".join(drows)
          + f"\n\nFailed grasps by stage: {', '.join(f'{k} {v}' for k, v in dfails.items()) or 'none'}."
          "\nGoal on this simulator: clutter held >= 90%.\n")
    result.update(per_object=per_env, per_class=per_env, grasped_classes=grasped, declutter=per_layout,
                  records=records, markdown=md)
    write_outputs(options, result, {**per_env, **{f"declutter {k}": {"success_rate": v["declutter_rate"]}
                                                  for k, v in per_layout.items()}}, "clutter")
    return result
