"""``bench ceiling``: how far the selection model's pick falls short of the best its candidates could do (issue
#28 item 2).

The trials are ``bench single``'s (``single.trials_for``: one object of ``catalogue.SINGLE_CLASSES`` a trial,
the class cycle, a new instance and the same placement code; or, with ``--objects DIR``, one user mesh a
trial), drawn from the suite's own seed stream (``runner.trial_seed`` under the name ``ceiling``). Per trial,
without the services' network round trips but as they compute (``clients/simloop.py``):

1. the world's frame captured and perceived, the full search's candidates (``capture``, ``candidates``, mode
   ``full``), and their P(good) under the selection model (``score_candidates``; ``--selection-model`` or the
   shipped one), clipped and sent as float32 and ranked as the selection service ranks them
   (``ranking_by_score``: highest first, ties in candidate order);
2. fast trials on the true object (``try_candidates(..., fast=True)``, each from the same reset) of the model's
   top 5 and of ``--probe`` K candidates drawn stratified over the grasp points (``stratified_order`` with a
   generator seeded by the trial's request seed); a drawn candidate already tried among the top 5 is not tried
   again, its result counts for both;
3. with ``--repeat R``: each probed candidate tried R more times, each with the objects nudged by a few
   millimetres and degrees in the table plane (``--nudge-mm``, ``--nudge-deg``; a perception error's size). A
   grasp's outcome turns on millimetres one view does not show, so "any probed candidate held" counts lucky
   candidates; the nudged trials give each candidate a hold rate, and the *oracle top 1* is what a ranker that
   knew those rates would score on the un-nudged trial: the share of the ceiling a ranker can reach.

A candidate whose pre-grasp the trial cannot reach (failure ``pregrasp``: nothing was simulated) counts as
*not held* everywhere: in the top 1, the top 5, the drawn share, the ceiling and the AUC's labels. A trial whose
frame perception refuses (no support plane) has no candidates and counts as not held throughout.

Per class and overall: the model's top-1 held rate; any of its top 5 held; the share of drawn candidates that
hold (pooled over the trials); the *ceiling*, the share of trials where any probed candidate (top 5 or drawn)
holds; the per-scene AUC of the model's scores over the probed candidates (scenes with both labels only; their
mean); the *regret*, ceiling minus top 1; overall also top 1 / ceiling. The probe is a sample, so the ceiling is
a lower bound on the share of scenes with a good candidate. Numbers only; nothing is asserted.

    stairgrasp bench ceiling [--trials 130] [--seed S] [--probe 25] [--repeat 0] [--nudge-mm 3] [--nudge-deg 2]
        [--jobs J] [--selection-model F] [--json F] [--objects DIR]

The same seed gives the same records for any ``--jobs`` (spawned worker processes, each trial from its own
scene and seeds, merged by trial index).
"""

from __future__ import annotations

import functools
import math
import multiprocessing
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .common import BenchOptions, SuiteOption, percentiles
from .report import pct, write_outputs
from .runner import Progress, Trial
from .single import trials_for

__all__ = ["OPTIONS", "TOP", "ProbeTask", "probe_trial", "run", "summarise"]

TOP = 5  # the model's best candidates tried in every trial
OPTIONS = (SuiteOption("--probe", int, 25, "candidates drawn stratified over the grasp points and tried besides "
                                           "the model's top 5"),
           SuiteOption("--repeat", int, 0, "trials of every probed candidate again with the object nudged (the "
                                           "oracle's estimate of its hold rate; 0: none)"),
           SuiteOption("--nudge-mm", float, 3.0, "the nudges' largest shift in the table plane [mm]"),
           SuiteOption("--nudge-deg", float, 2.0, "the nudges' largest turn about the vertical [deg]"))


@dataclass(frozen=True)
class ProbeTask:
    """One trial's work for a worker process: the trial (scene, seeds, tags), the selection model file and the
    number of drawn candidates."""

    trial: Trial
    model_path: str
    probe: int
    repeat: int = 0
    nudge_m: float = 0.003
    nudge_rad: float = math.radians(2.0)

    def __post_init__(self) -> None:
        if self.probe < 0:
            raise ValueError(f"--probe must be >= 0 (candidates drawn besides the top {TOP}), got {self.probe}")
        if self.repeat < 0:
            raise ValueError(f"--repeat must be >= 0 (nudged trials a probed candidate), got {self.repeat}")
        if not (0.0 <= self.nudge_m <= 0.02 and 0.0 <= self.nudge_rad <= math.radians(10.0)):
            raise ValueError(f"--nudge-mm must be in [0, 20] and --nudge-deg in [0, 10], got "
                             f"{self.nudge_m * 1e3} mm, {math.degrees(self.nudge_rad)} deg")


@functools.lru_cache(maxsize=4)
def _model(path: str) -> Any:
    """This process's selection model of ``path`` (loaded once a worker)."""
    from stairgrasp.services.selection import load_model

    return load_model(path)


def _auc(p_good: np.ndarray, held: np.ndarray) -> float | None:
    """The ROC AUC of scores (n,) on labels (n,) (``training.selection.holdout_metrics``'s); None without both
    labels."""
    from stairgrasp.clients.training.selection import holdout_metrics

    if held.all() or not held.any():
        return None
    return float(holdout_metrics(p_good, held.astype(int))["auc"])


def probe_trial(task: ProbeTask) -> dict[str, Any]:
    """One trial (module docstring, steps 1-2): its record (JSON-friendly), with ``index`` and ``tags``.

    ``top`` / ``drawn``: candidate indices (the top ``TOP`` by rank, the drawn ones in their stratified order),
    ``top_p_good`` their scores, ``top_held`` / ``drawn_held`` their outcomes; ``tried``: distinct candidates
    tried (``len(top) + len(drawn) - reused``); ``ms``: wall time of each step [ms]."""
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import capture, candidates, score_candidates, stair2_robot, stratified_order, \
        try_candidates
    from stairgrasp.services.perception import PerceptionError
    from stairgrasp.services.selection import ranking_by_score

    t = task.trial
    robot = stair2_robot()
    rec: dict[str, Any] = {"index": t.index, "tags": dict(t.tags), "world_seed": t.world_seed,
                           "request_seed": t.request_seed, "failure": None, "grasp_points": 0, "candidates": 0,
                           "top": [], "top_p_good": [], "top_held": [], "top1_failure": None, "top1_lifted": False,
                           "drawn": [], "drawn_held": [], "reused": 0, "tried": 0, "unreachable": 0, "auc": None,
                           "ms": {}}
    with SimWorld(t.scene, seed=t.world_seed) as world:
        t0 = time.perf_counter()
        try:
            view = capture(world)
        except PerceptionError as e:
            rec["failure"] = f"perceive: {e}"
            return _outcome(rec)
        t1 = time.perf_counter()
        cands = candidates(view, robot, "full")
        t2 = time.perf_counter()
        p_good = np.clip(score_candidates(view, cands, robot, _model(task.model_path)), 0.0, 1.0).astype(np.float32)
        t3 = time.perf_counter()
        top = [int(k) for k in ranking_by_score(p_good)[:TOP]]
        order = stratified_order(np.array([c.point_index for c in cands], dtype=int),
                                 np.random.default_rng(t.request_seed))
        drawn = [int(k) for k in order[:task.probe]]
        mine = set(top)
        results = dict(try_candidates(world, t.world_seed, cands, top + [k for k in drawn if k not in mine],
                                      fast=True))
        t4 = time.perf_counter()
        nudged = {k: _nudged_holds(world, t, cands, k, task) for k in sorted(results)} if task.repeat else {}
        t5 = time.perf_counter()
    held = {k: bool(r.held) and r.failure != "pregrasp" for k, r in results.items()}
    probed = sorted(results)
    if task.repeat:
        rec.update(probed=probed, probed_held=[held[k] for k in probed], nudged_held=[nudged[k] for k in probed],
                   repeat=task.repeat)
    rec.update(grasp_points=len(view.perception.grasp_points), candidates=len(cands), top=top,
               top_p_good=[float(p_good[k]) for k in top], top_held=[held[k] for k in top],
               drawn=drawn, drawn_held=[held[k] for k in drawn], reused=len(mine.intersection(drawn)),
               tried=len(results), unreachable=sum(r.failure == "pregrasp" for r in results.values()),
               auc=_auc(p_good[probed].astype(np.float64), np.array([held[k] for k in probed])),
               ms={"capture": (t1 - t0) * 1e3, "search": (t2 - t1) * 1e3, "score": (t3 - t2) * 1e3,
                   "trials": (t4 - t3) * 1e3, **({"nudged": (t5 - t4) * 1e3} if task.repeat else {})})
    if top:
        rec.update(top1_failure=results[top[0]].failure, top1_lifted=bool(results[top[0]].lifted))
    return _outcome(rec)


def _nudged_holds(world: Any, t: Trial, cands: Sequence[Any], k: int, task: ProbeTask) -> int:
    """How many of ``task.repeat`` fast trials of candidate ``k`` hold, each from the trial's reset with the
    objects nudged (``SimWorld.nudge_objects``) by a shift drawn uniformly in a disc of radius ``nudge_m`` and a
    turn uniform in +-``nudge_rad``, from a generator seeded by (request seed, k, repeat): the same for any
    ``--jobs``. An unreachable pre-grasp does not hold."""
    from stairgrasp.adapters.stair2.trials import TrialConfig, run_trial
    from stairgrasp.clients.simloop import as_grasp

    grasp = as_grasp(cands[k])
    n = 0
    for r in range(task.repeat):
        rng = np.random.default_rng([t.request_seed, k, r])
        radius, angle = task.nudge_m * math.sqrt(rng.random()), rng.uniform(0.0, 2.0 * math.pi)
        world.reset(seed=t.world_seed)
        world.nudge_objects(radius * math.cos(angle), radius * math.sin(angle),
                            rng.uniform(-task.nudge_rad, task.nudge_rad))
        res = run_trial(world, grasp, TrialConfig(), fast=True)
        n += bool(res.held) and res.failure != "pregrasp"
    return n


def _outcome(rec: dict[str, Any]) -> dict[str, Any]:
    """``rec`` with its verdicts: ``top1_held``, ``top5_held`` (any), ``drawn_good`` and ``ceiling`` (any probed
    candidate held); ``held`` = the top 1's (what the progress line counts). With nudged trials (``repeat``):
    ``oracle_held``, what a ranker that knew every probed candidate's nudged hold rate would score on this
    trial (the mean un-nudged outcome over the candidates of the highest rate: its expected top 1), ``robust``
    (some probed candidate held in every nudged trial) and ``top1_nudged`` (the model's top 1's nudged hold
    rate)."""
    top1 = bool(rec["top_held"][:1] == [True])
    rec.update(top1_held=top1, held=top1, top5_held=any(rec["top_held"]), drawn_good=sum(rec["drawn_held"]),
               ceiling=any(rec["top_held"]) or any(rec["drawn_held"]))
    if rec.get("repeat") and rec["probed"]:
        counts, base = np.array(rec["nudged_held"]), np.array(rec["probed_held"], dtype=float)
        best = counts == counts.max()
        rec.update(oracle_held=float(base[best].mean()), robust=bool((counts == rec["repeat"]).any()),
                   top1_nudged=float(counts[rec["probed"].index(rec["top"][0])] / rec["repeat"]))
    elif rec.get("repeat"):
        rec.update(oracle_held=0.0, robust=False, top1_nudged=0.0)
    return rec


def _in_order(fn: Callable[[Any], dict[str, Any]], tasks: Sequence[Any], jobs: int) -> Iterator[dict[str, Any]]:
    """``fn`` of each task, in task order: in this process (``jobs`` 1) or on ``jobs`` spawned workers (as
    ``training.selection_data.generate_selection_dataset`` runs its scenes)."""
    if jobs == 1 or len(tasks) <= 1:
        yield from map(fn, tasks)
        return
    with multiprocessing.get_context("spawn").Pool(min(jobs, len(tasks))) as pool:
        yield from pool.imap(fn, tasks, chunksize=1)  # imap keeps the task order


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def summarise(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The figures of a group of trial records: trials; ``top1_rate``, ``top5_rate``, ``ceiling`` (shares of
    the trials); ``drawn``, ``drawn_good``, ``drawn_share`` (pooled over the trials); ``auc`` (mean of the
    per-scene AUCs, None when no scene has both labels) over ``auc_scenes``; ``regret`` = ceiling - top 1;
    ``top1_over_ceiling``; counts of tried candidates, unreachable pre-grasps, perception failures and the top
    1's failure stages."""
    n = len(records)
    top1 = sum(r["top1_held"] for r in records)
    ceiling = sum(r["ceiling"] for r in records)
    drawn = sum(len(r["drawn"]) for r in records)
    drawn_good = sum(r["drawn_good"] for r in records)
    aucs = [r["auc"] for r in records if r["auc"] is not None]
    return {"trials": n, "top1_held": top1, "top1_rate": _rate(top1, n),
            "top5_held": sum(r["top5_held"] for r in records),
            "top5_rate": _rate(sum(r["top5_held"] for r in records), n),
            "top1_lift_rate": _rate(sum(r["top1_lifted"] for r in records), n),
            "drawn": drawn, "drawn_good": drawn_good, "drawn_share": _rate(drawn_good, drawn),
            "ceiling_held": ceiling, "ceiling": _rate(ceiling, n),
            "regret": _rate(ceiling - top1, n), "top1_over_ceiling": _rate(top1, ceiling),
            "auc": float(np.mean(aucs)) if aucs else None, "auc_scenes": len(aucs),
            "candidates_mean": float(np.mean([r["candidates"] for r in records])) if records else None,
            "tried": sum(r["tried"] for r in records), "unreachable": sum(r["unreachable"] for r in records),
            "perception_failures": sum(r["failure"] is not None for r in records),
            "top1_failures": dict(Counter(r["top1_failure"] or "no candidate" for r in records
                                          if not r["top1_held"])),
            **_oracle_summary(records, ceiling)}


def _oracle_summary(records: Sequence[dict[str, Any]], ceiling: int) -> dict[str, Any]:
    """With nudged trials: ``oracle_rate`` (mean ``oracle_held``; a trial perception refused scores 0),
    ``oracle_over_ceiling``, ``robust_ceiling`` (share of trials with a candidate that held in every nudged
    trial) and ``top1_nudged_rate`` (the model's top 1's mean nudged hold rate); nothing without."""
    if not any(r.get("repeat") for r in records):
        return {}
    n = len(records)
    oracle = sum(r.get("oracle_held", 0.0) for r in records)
    return {"oracle_rate": oracle / n, "oracle_over_ceiling": _rate(oracle, ceiling),
            "robust_ceiling": sum(r.get("robust", False) for r in records) / n,
            "top1_nudged_rate": sum(r.get("top1_nudged", 0.0) for r in records) / n}


def _row(name: str, size: str, g: dict[str, Any]) -> str:
    auc = "-" if g["auc"] is None else f"{g['auc']:.2f} ({g['auc_scenes']})"
    regret = "-" if g["regret"] is None else f"{100.0 * g['regret']:.0f} pts"
    return (f"| {name} | {size} | {g['trials']} | {pct(g['top1_rate'])} | {pct(g['top5_rate'])} | "
            f"{g['drawn_good']}/{g['drawn']} ({pct(g['drawn_share'])}) | {pct(g['ceiling'])} | {regret} | {auc} |")


def _oracle_markdown(overall: dict[str, Any], per_class: dict[str, dict[str, Any]], options: BenchOptions) -> str:
    """The nudged trials' paragraph and table (empty without ``--repeat``)."""
    if "oracle_rate" not in overall:
        return ""
    rows = ["| class | top-1 held | top 1's nudged hold rate | oracle top 1 | ceiling | robust ceiling |",
            "|---|---|---|---|---|---|"]
    for c, g in [*per_class.items(), ("**all**", overall)]:
        rows.append(f"| {c} | {pct(g['top1_rate'])} | {pct(g['top1_nudged_rate'])} | {pct(g['oracle_rate'])} | "
                    f"{pct(g['ceiling'])} | {pct(g['robust_ceiling'])} |")
    ratio = overall["oracle_over_ceiling"]
    return (f"\n### nudged trials ({options.param('repeat')} a probed candidate, the object shifted up to "
            f"{options.param('nudge_mm')} mm and turned up to {options.param('nudge_deg')} deg)\n\n"
            + "\n".join(rows)
            + f"\n\nOracle top 1 / ceiling: {'-' if ratio is None else f'{ratio:.2f}'}. Oracle top 1 = what a "
            "ranker that knew each probed candidate's hold rate under the nudges (and nothing of the un-nudged "
            "trial) would score: the mean un-nudged outcome of the candidates with the most nudged holds. Robust "
            "ceiling = trials where a probed candidate held in every nudged trial.\n")


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    if options.robot != "stair2":
        raise ValueError(f"bench ceiling simulates robot 'stair2' only, got {options.robot!r}")
    if options.strategy != "comparative" or options.rehearse:
        raise ValueError("bench ceiling ranks by the selection model (--strategy comparative) and runs no "
                         f"requests (--rehearse 0); got --strategy {options.strategy}, --rehearse {options.rehearse}")
    probe = int(options.param("probe"))
    model_path = options.selection_model or str(SHIPPED_MODEL_PATH)
    _model(model_path)  # an unreadable model file fails here, before any worker starts
    repeat = int(options.param("repeat"))
    tasks = [ProbeTask(t, model_path, probe, repeat, float(options.param("nudge_mm")) * 1e-3,
                       math.radians(float(options.param("nudge_deg"))))
             for t in trials_for(options, suite="ceiling")]
    bar = Progress("ceiling", len(tasks))
    t0 = time.perf_counter()
    records = []
    for rec in _in_order(probe_trial, tasks, options.jobs):
        records.append(rec)
        bar.update(rec)
    wall = time.perf_counter() - t0
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(r["tags"]["class"], []).append(r)
    per_class = {c: {"size": rs[0]["tags"]["size"], **summarise(rs)} for c, rs in groups.items()}
    overall = summarise(records)
    rows = ["| class | size | trials | top-1 held | any of top 5 held | drawn that hold | ceiling | regret | "
            "AUC (scenes) |", "|---|---|---|---|---|---|---|---|---|"]
    rows += [_row(c, g["size"], g) for c, g in per_class.items()]
    rows.append(_row("**all**", "", overall))
    fails = ", ".join(f"{k} {v}" for k, v in sorted(overall["top1_failures"].items(), key=lambda kv: -kv[1]))
    ratio = overall["top1_over_ceiling"]
    before_trials = percentiles([r["ms"]["capture"] + r["ms"]["search"] + r["ms"]["score"] for r in records
                                 if r["ms"]])
    md = (f"## ceiling ({len(records)} trials, seed {options.seed}, the model's top {TOP} + {probe} drawn a trial; "
          f"model {model_path})\n\n" + "\n".join(rows)
          + f"\n\nTop 1 / ceiling: {'-' if ratio is None else f'{ratio:.2f}'}. Top-1 held = the model's best "
          f"candidate holds in a fast trial on the true object; any of top {TOP} = one of its best {TOP} does; "
          f"drawn that hold = of the {probe} candidates a trial drawn stratified over the grasp points; ceiling = "
          f"trials where any probed candidate (top {TOP} or drawn) holds; regret = ceiling - top 1; AUC = mean "
          "over the scenes with both labels of the per-scene AUC of the model's scores over the probed candidates. "
          f"Unreachable pre-grasps count as not held: {overall['unreachable']} of {overall['tried']} candidates "
          f"tried. Top-1 failure stages: {fails or 'none'}. Perception refused {overall['perception_failures']} "
          f"frames. {overall['candidates_mean'] or 0:.0f} candidates a trial on average. Capture + search + score "
          f"p50 {before_trials['p50']:.0f} ms (a worker's first includes loading the compiled kernels); {wall:.0f} s "
          f"wall with {options.jobs} job(s).\n" + _oracle_markdown(overall, per_class, options))
    result: dict[str, Any] = {
        "trials": len(records), "probe": probe, "top": TOP, "selection_model": model_path,
        "success_rate": overall["top1_rate"], "lift_rate": overall["top1_lift_rate"],
        "overall": overall, "per_class": per_class, "per_object": per_class, "records": records,
        "latency_ms": before_trials, "wall_s": wall, "markdown": md}
    series = {"top-1 held": {c: g["top1_rate"] for c, g in per_class.items()},
              f"any of top {TOP}": {c: g["top5_rate"] for c, g in per_class.items()},
              "ceiling": {c: g["ceiling"] for c, g in per_class.items()}}
    write_outputs(options, result, per_class, "selection model against the ceiling of its candidates", series)
    return result
