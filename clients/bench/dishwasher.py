"""``bench dishwasher --robot stair1``: STAIR 1 unloading the dishwasher's lower rack, seed 000 Table 6.3.

Every trial is a new rack (``adapters/stair1/dishwasher.py``: three plates standing in its slots, a bowl and
a mug on its tine-free side, placed from the trial's seed) behind ``adapter:stair1``; trial i asks for an object
of class i mod 3 (plate, bowl, mug; the plates in turn) by a point target at its top (as a user points at what
to take out), and one request captures, perceives, searches, scores, plans and executes (a trial: follow the
plan, close, lift, hold 2 s, shake); it holds when that object is held. The request names the rack's volume as
its workspace (a user asks for the dishwasher, not the floor around it). The services are the
deployment's, in process (as ``stairgrasp demo`` runs them); the selection model is the shipped one (trained
with the BarrettHand's features: a model for the gripper is issue #14's). Trials run one after another
(``--jobs`` is not used: the suite is short).

Table 6.3's classes are plate, bowl and mug.
"""

from __future__ import annotations

import re
import time
from contextlib import ExitStack
from typing import Any

from .common import BenchOptions
from .report import base_result, group_rates, pct, write_outputs
from .runner import trial_seed

__all__ = ["DEFAULT_TRIALS", "SEED_TABLE_6_3", "run"]

# seed 000 Table 6.3 (STAIR 1, 50 trials): class -> (prediction good, actual success)
SEED_TABLE_6_3: dict[str, tuple[float, float]] = {"plate": (1.00, 0.85), "bowl": (0.80, 0.75), "mug": (0.80, 0.60)}
CLASSES = ("plate", "bowl", "mug")
DEFAULT_TRIALS = 30  # 10 a class: one trial moves a class's rate by 10 points
WORKSPACE = ((0.10, -0.30, 0.10), (0.70, 0.30, 0.60))  # [m] the rack's volume in the robot's world frame


def _object_of(message: str) -> str:
    """The object a STAIR 1 trial's message names ("held mug0", "failed at lift: bowl0 did not ..."); "" none."""
    m = re.match(r"(?:held |failed at \w+: )(\w+)", message)
    return m.group(1) if m and m.group(1) != "the" else ""


def _failure(message: str, target: str) -> str:
    m = re.match(r"failed at (\w+)", message)
    if m:
        return f"execute: {m.group(1)}"
    if message.startswith("held ") and _object_of(message) != target:
        return "execute: another object"
    return "execute: ?"


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp import protocol as p
    from stairgrasp.clients import GraspClient, GraspError
    from stairgrasp.clients.demo import wait_for_services
    from stairgrasp.clients.wiring import DEFAULT_SERVICES, start_services
    from stairgrasp.services.recorder import Recorder
    from stairgrasp.services.runtime import NodeConfig, open_session

    if options.robot != "stair1":
        raise ValueError(f"the dishwasher suite is STAIR 1's (--robot stair1), got --robot {options.robot}")
    n = options.trials or DEFAULT_TRIALS
    names = [s for s in DEFAULT_SERVICES if s != "adapter"] + ["adapter:stair1"]
    config = NodeConfig(mode="embedded", workers=2)
    workspace = p.Box(lo=WORKSPACE[0], hi=WORKSPACE[1])
    records: list[dict[str, Any]] = []
    with open_session(config) as session, ExitStack() as stack:
        started = start_services(stack, session, names, config, Recorder(None), "bench-dishwasher")
        world = started[names.index("adapter:stair1")].adapter.world  # where the objects are: the targets
        with GraspClient(session=session) as client:
            wait_for_services(client.caller, tuple(names), timeout=120.0)
            for i in range(n):
                _, rack_seed, request_seed = trial_seed(options.seed, "dishwasher", i)
                client.caller.call("adapter", "reset", p.ResetRequest(scene="dishwasher", seed=rack_seed),
                                   timeout=60.0, instance="stair1")
                cls = CLASSES[i % len(CLASSES)]
                of_class = [k for k, c in enumerate(world.object_classes) if c == cls]
                k = of_class[(i // len(CLASSES)) % len(of_class)]
                name = world.objects[k].name
                target = p.Target(kind="point", point=tuple(float(x) for x in world.object_top(k)))
                t0 = time.perf_counter()
                record: dict[str, Any] = {"index": i, "tags": {"class": cls}, "object": name,
                                          "rack_seed": rack_seed, "held": False, "lifted": False, "p_good": None,
                                          "failure": None}
                try:
                    r = client.grasp(strategy=options.strategy, execute=True, timeout=120.0, robot="stair1",
                                     seed=request_seed, workspace=workspace, target=target)
                    got = _object_of(r.message) == name  # the trial names the object the plates closed on
                    held = bool(r.outcome.held) and got
                    record.update(held=held, lifted=bool(r.outcome.lifted) and got,
                                  p_good=None if r.chosen is None else r.chosen.score,
                                  failure=None if held else _failure(r.message, name),
                                  stage_ms=dict(r.stage_ms), message=r.message)
                except GraspError as e:
                    record.update(failure=f"{e.stage or '?'}: {e.code.value}", message=str(e))
                record["total_ms"] = (time.perf_counter() - t0) * 1e3
                records.append(record)
    per_class = group_rates(records, "class")
    result = base_result(records, len(records))
    result["per_class"] = per_class
    result["per_object"] = per_class
    result["records"] = records
    preds = [r["p_good"] > 0.5 for r in records if r.get("p_good") is not None]
    result["prediction_good"] = sum(preds) / len(records) if records else None
    rows = ["| class | trials | prediction good | lifted | held | seed 000: prediction good "
            "| seed 000: actual success |",
            "|---|---|---|---|---|---|---|"]
    for c, (seed_pred, seed_success) in SEED_TABLE_6_3.items():
        g = per_class.get(c)
        if g is None:
            rows.append(f"| {c} | 0 | - | - | - | {pct(seed_pred)} | {pct(seed_success)} |")
        else:
            rows.append(f"| {c} | {g['trials']} | {pct(g['prediction_good'])} | {pct(g['lift_rate'])} | "
                        f"{pct(g['success_rate'])} | {pct(seed_pred)} | {pct(seed_success)} |")
    fails = ", ".join(f"{k} {v}" for k, v in sorted(result["failures"].items(), key=lambda kv: -kv[1]))
    lat = result["latency_ms"]
    result["markdown"] = (
        f"## dishwasher (STAIR 1, {options.strategy}, {len(records)} trials, seed {options.seed})\n\n"
        + "\n".join(rows)
        + "\n\nEach trial a new rack (three plates standing in its slots, a bowl and a mug); the request points at one "
          "object of the trial's class, captures the rack, plans and executes (close, lift 15 cm, hold 2 s, shake); "
          "held = that object held. Prediction good = the chosen grasp's P(good) > 0.5 (the "
          "shipped selection model, trained with the BarrettHand's features). Failures by stage: "
        + (fails or "none") + f". Request wall time incl. execution: p50 {lat['p50']:.0f} ms, p90 {lat['p90']:.0f} ms."
        + "\nGoal (issue #14): held >= 85% for every class.\n")
    write_outputs(options, result, per_class, "dishwasher (STAIR 1): held by class",
                  {"held": {c: g["success_rate"] for c, g in per_class.items()},
                   "seed 000": {c: SEED_TABLE_6_3[c][1] for c in per_class if c in SEED_TABLE_6_3}})
    return result
