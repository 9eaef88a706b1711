"""``bench orthogonal``: seed 002's test. The 19 objects of its Table I (built procedurally; objects 1, 2, 16
and 17 are the L-, C-, U- and tri-corner wood shapes), each at 5 random orientations in the table plane x 2
trials (section II-C), for the orthogonal and the componentwise planners.

The suite's criterion is the seed's own success test (section II-C step 8: "the object was raised up and
lowered down over the course of ten seconds"; ``TrialConfig(test="raise_lower")``: 15 cm up in 5 s, 10 cm down
in 5 s, held = still in the hand and off the table at the end). Beside it, today's lift and shake
(``lift_shake``, every other suite's test) judges the same executed plan in a second world reset to the same
scene and seed (``runner.run_trials(second_trial=...)``)."""

from __future__ import annotations

import math
from typing import Any

from stairgrasp.adapters.stair2.trials import TrialConfig

from .common import BenchOptions, SuiteOption
from ..catalogue import ORTHOGONAL_OBJECTS, orthogonal_scene
from .report import base_result, group_rates, pct, write_outputs
from .runner import Trial, run_trials, trial_seed

__all__ = ["run", "OPTIONS", "PLANNERS", "SEED_002", "SEED_TEST", "OUR_TEST"]

PLANNERS = ("orthogonal", "componentwise")
STRATEGIES = ("orthogonal", "componentwise", "comparative", "random")  # what --planners may name
OPTIONS = (SuiteOption("--planners", str, ",".join(PLANNERS),
                       "the search strategies run on seed 002's objects, comma-separated (orthogonal, componentwise, "
                       "comparative: the server's default, random); each on the same scenes and seeds"),)
ORIENTATIONS, REPEATS = 5, 2  # seed 002 section II-C: "tested twice at five randomly selected orientations"
SEED_TEST = TrialConfig(test="raise_lower")  # the suite's criterion (seed 002 section II-C step 8)
OUR_TEST = TrialConfig()  # lift 15 cm, hold, shake: beside it, on the same executed plan
# seed 002 section II-D / III-C: success by object index for the orthogonal planner (13 objects at 100%; 2, 3,
# 6, 7 at 70-90%, object 2 at 90%; 16 and 17 at 0%); componentwise 98.4% overall with 16 and 17 at 100%
SEED_002 = {"orthogonal": {1: "100%", 2: "90%", 3: "70-90%", 6: "70-90%", 7: "70-90%", 16: "0%", 17: "0%"},
            "componentwise": {16: "100%", 17: "100%"}}
SEED_OVERALL = {"orthogonal": "~87% (13 x 100%, 4 x 70-90%, 2 x 0%)", "componentwise": "98.4%"}


def _second_rates(records: list[dict[str, Any]]) -> tuple[float | None, dict[str, int]]:
    """Today's test on the records' executed plans: the held rate over all records (a trial with nothing
    executed is not held) and its failures by stage."""
    if not records:
        return None, {}
    second = [r.get("second") or {} for r in records]
    fails: dict[str, int] = {}
    for r, s in zip(records, second):
        if not s.get("held"):  # the second world's stage, or what stopped the request before execution
            stage = f"execute: {s['failure']}" if s.get("failure") else r.get("failure") or "?"
            fails[stage] = fails.get(stage, 0) + 1
    return sum(bool(s.get("held")) for s in second) / len(records), fails


def _planners(value: str) -> tuple[str, ...]:
    planners = tuple(p.strip() for p in str(value).split(","))
    if any(p not in STRATEGIES for p in planners) or len(set(planners)) != len(planners):
        raise ValueError(f"--planners must name distinct strategies of {', '.join(STRATEGIES)}, got {value!r}")
    return planners


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.adapters.stair2.scene import scene_from_dict

    planners = _planners(options.param("planners"))
    n = options.trials or len(ORTHOGONAL_OBJECTS) * ORIENTATIONS * REPEATS  # trials a planner
    docs: dict[int, list[dict[str, Any]]] = {}
    trials = []
    for t in range(n):
        j, rep = t % len(ORTHOGONAL_OBJECTS), t // len(ORTHOGONAL_OBJECTS)
        cls = ORTHOGONAL_OBJECTS[j]
        if j not in docs:  # one instance of the object; one random placement per orientation
            rng, _, _ = trial_seed(options.seed, "orthogonal-object", j)
            docs[j] = [orthogonal_scene(cls, rng, yaw) for yaw in rng.uniform(-math.pi, math.pi, ORIENTATIONS)]
        o = (rep // REPEATS) % ORIENTATIONS
        _, ws, rs = trial_seed(options.seed, "orthogonal", t)
        scene = scene_from_dict(docs[j][o])
        for k, planner in enumerate(planners):
            trials.append(Trial(t * len(planners) + k, scene, ws, rs, strategy=planner,
                                tags=(("planner", planner), ("object", cls.name), ("orientation", str(o)))))
    records = run_trials(trials, options.jobs, options.robot, options.selection_model,
                         rehearse=options.rehearse, label="orthogonal", trial=SEED_TEST, second_trial=OUR_TEST,
                         config=options.config)
    by_planner = {pl: [r for r in records if r["strategy"] == pl] for pl in planners}
    per_planner = group_rates(records, "planner")
    per_object = {pl: group_rates(by_planner[pl], "object") for pl in planners}
    ours_fails = {}
    for pl in planners:  # today's lift and shake on the same executed plans, beside the seed's test
        per_planner[pl]["lift_shake_rate"], ours_fails[pl] = _second_rates(by_planner[pl])
        for name, g in per_object[pl].items():
            g["lift_shake_rate"] = _second_rates([r for r in by_planner[pl] if r["tags"]["object"] == name])[0]
    rows = ["| object | " + " | ".join(f"{pl}: seed's test | {pl}: lift & shake | seed 002 {pl}" for pl in planners)
            + " |", "|---|" + "---|---|---|" * len(planners)]
    for j, cls in enumerate(ORTHOGONAL_OBJECTS):
        cells = []
        for pl in planners:
            g = per_object[pl].get(cls.name)
            default = "100%" if pl == "orthogonal" else "~100%"
            cells += ([f"{pct(g['success_rate'])} of {g['trials']}", pct(g["lift_shake_rate"])] if g else ["-", "-"])
            cells.append(SEED_002[pl].get(j + 1, default) if pl in SEED_002 else "-")
        rows.append(f"| {cls.name} | " + " | ".join(cells) + " |")
    rows.append("| **all** | " + " | ".join(f"{pct(per_planner[pl]['success_rate'])} | "
                                             f"{pct(per_planner[pl]['lift_shake_rate'])} | {SEED_OVERALL.get(pl, '-')}"
                                             for pl in planners) + " |")
    rows.append("| chosen grasp holds (fast trial, seed's test) | " + " | ".join(
        f"{pct(per_planner[pl]['fast_held_rate'])} | - | -" for pl in planners) + " |")
    fails = {pl: per_planner[pl]["failures"] for pl in planners}
    result = base_result(records, len(records))
    result["criterion"] = SEED_TEST.test
    result["lift_shake_rate"] = _second_rates(records)[0]
    md = (f"## orthogonal (seed 002 Table I, {n} trials a planner, object t mod 19 at orientation "
          f"(t div 19) div {REPEATS} of {ORIENTATIONS}; seed 002: {ORIENTATIONS} x {REPEATS} an object; "
          f"seed {options.seed})\n\n" + "\n".join(rows)
          + "\n\nSeed's test (the suite's criterion; seed 002 section II-C: \"the object was raised up and lowered "
          f"down over the course of ten seconds\"): after the close the palm rises {SEED_TEST.lift_height * 100:.0f}"
          f" cm in {SEED_TEST.raise_s:g} s (on until the object is clear), the object in the hand and clear of the "
          f"table at the top, then comes down {SEED_TEST.lower_height * 100:.0f} cm in {SEED_TEST.lower_s:g} s; held "
          "= still in the hand and off the table at the end. Lift & shake = today's test of every other suite "
          f"(lift {OUR_TEST.lift_height * 100:.0f} cm, hold {OUR_TEST.hold_s:g} s, shake), on the same executed plan "
          "in a second world reset to the same scene and seed. Failures by planner and stage, seed's test: "
          f"{fails}; lift & shake: {ours_fails}.\nGoal: componentwise >= 95% including the U and tri-corner "
          "shapes.\n")
    result.update(per_object=per_object, per_class=per_object, per_planner=per_planner, records=records,
                  markdown=md, strategy="+".join(planners))
    write_outputs(options, result, {c.name: {} for c in ORTHOGONAL_OBJECTS},
                  "seed 002 objects: held (seed's test) by planner",
                  series={pl: {o: g["success_rate"] for o, g in per_object[pl].items()} for pl in planners})
    return result
