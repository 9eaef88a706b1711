"""Trials in parallel worker processes, each with its own embedded stairgrasp (all services + simulated STAIR 2).

A ``Trial`` names its scene (a validated ``Scene``: a scene document or a user mesh), its world seed and its
request. ``run_trials`` shards trials by index (trial i goes to worker i mod jobs); each worker opens one
embedded session with every service once (as ``stairgrasp demo`` does) and runs its share in order; results
are merged by trial index. Every trial resets the world to its own scene and seed and sends a request with its
own seed, so a result does not depend on which worker ran it: ``--jobs 1`` and ``--jobs 2`` give the same table.

Scenes are loaded through a worker-local reset (the worker owns its ``SimAdapter`` and calls its world's
``reset`` under the adapter's lock): the wire ``reset`` verb refuses mesh documents, and the benchmark's
scenes are ``Scene`` objects already. One trial kind per suite need:

- ``grasp``: reset, one ``grasp(execute=True)``; lifted, held, the chosen P(good), the failure stage; then
  the chosen grasp once more as a fast trial from the same reset (``fast_held``: the grasp's own quality
  apart from its execution along the planned path);
- ``declutter``: reset, then grasp until no object is left on the table or two grasps in a row failed
  (VGN/GIGA); a held object is taken out of the world (``SimWorld.remove_objects``), the arm goes home between
  grasps;
- ``ablation``: like ``grasp`` with the trial's search mode, and first the candidate set of that mode computed
  on the same capture as the services compute it (``clients/simloop.py``), ``sample`` of its candidates tried
  as fast trials from the same reset (the share of good candidates, seed 000 section 6.1).

A suite may judge its trials by another test than the adapter's default (``run_trials(trial=...)``, a
``TrialConfig``: it judges the executed grasps and the fast trials) and by a second test beside it
(``second_trial=...``): the executed plan (the request's trajectory, its pre-grasp and close pose) once more in
a second simulated robot reset to the same scene and seed, judged by that test (the record's ``second``: test,
executed, lifted, held, failure). The physics up to the close is the same, so both tests judge one grasp.
"""

from __future__ import annotations

import logging
import multiprocessing
import queue
import sys
import time
import traceback
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

__all__ = ["Trial", "BenchRunError", "BenchWorker", "Progress", "run_trials", "trial_seed"]

log = logging.getLogger(__name__)

REQUEST_TIMEOUT_S = 60.0


class BenchRunError(RuntimeError):
    """A benchmark worker failed (its traceback is in the message)."""


def trial_seed(seed: int, suite: str, index: int) -> tuple[np.random.Generator, int, int]:
    """Trial ``index`` of a suite under ``seed``: (object generator, world seed, request seed)."""
    stream = int.from_bytes(suite.encode()[:8].ljust(8, b"\0"), "little") % (2 ** 31)
    ss = np.random.SeedSequence([int(seed), stream, int(index)])
    obj, world, req = ss.spawn(3)
    return (np.random.default_rng(obj), int(world.generate_state(1)[0] % (2 ** 31)),
            int(req.generate_state(1)[0] % (2 ** 31)))


@dataclass(frozen=True)
class Trial:
    """One unit of work.

    Attributes:
        index: position in the suite's table (results are merged by it).
        scene: the ``Scene`` (``adapters/stair2/scene.py``) to reset to.
        world_seed: placement and camera-noise seed; request_seed: the grasp request's seed.
        strategy, search_mode: the request's.
        kind: ``grasp``, ``declutter`` or ``ablation`` (module docstring).
        tags: labels carried into the result (class, size, environment, ...).
        sample: ablation only: candidates tried to estimate the share of good ones.
    """

    index: int
    scene: Any
    world_seed: int
    request_seed: int
    strategy: str = "comparative"
    search_mode: str = "full"
    kind: str = "grasp"
    tags: tuple[tuple[str, str], ...] = ()
    sample: int = 10

    def __post_init__(self) -> None:
        if self.kind not in ("grasp", "declutter", "ablation"):
            raise ValueError(f"trial kind must be 'grasp', 'declutter' or 'ablation', got {self.kind!r}")
        if self.sample < 1:
            raise ValueError(f"sample must be >= 1, got {self.sample}")


class BenchWorker:
    """Every service and the simulated robot on one embedded session (a context manager)."""

    def __init__(self, robot: str = "stair2", selection_model: str | None = None, rehearse: int = 0,
                 trial: Any = None, second_trial: Any = None, config: str | None = None) -> None:
        from stairgrasp.adapters.stair2.trials import TrialConfig

        if robot != "stair2":
            raise ValueError(f"the benchmark simulates robot 'stair2' only, got {robot!r}")
        for name, cfg in (("trial", trial), ("second_trial", second_trial)):
            if cfg is not None and not isinstance(cfg, TrialConfig):
                raise TypeError(f"{name} must be a TrialConfig or None, got {type(cfg).__name__}")
        self.robot = robot
        self.selection_model = selection_model
        self.rehearse = rehearse
        self.trial = trial  # how the adapter judges an executed grasp (None: its default)
        self.second_trial = second_trial  # a second test of the executed plan, in a second world (None: none)
        self.second: Any = None
        self.config = config  # a ``serve --config`` file whose ``services`` section configures the services
        self._stack = ExitStack()

    def __enter__(self) -> "BenchWorker":
        from stairgrasp.clients.client import GraspClient
        from stairgrasp.clients.demo import wait_for_services
        from stairgrasp.clients.wiring import DEFAULT_SERVICES, embedded_services
        from stairgrasp.services.recorder import Recorder
        from stairgrasp.services.runtime import NodeConfig, open_session
        from stairgrasp.adapters.stair2.service import SimAdapter, SimAdapterConfig
        from stairgrasp.services.selection.service import SelectionServiceConfig

        from stairgrasp.clients.wiring import load_service_configs

        config = NodeConfig(mode="embedded", workers=2)
        configs: dict[str, Any] = load_service_configs(self.config)  # the file's, then the bench's own on top
        if self.selection_model is not None:
            configs["selection"] = replace(configs.get("selection", SelectionServiceConfig()),
                                           model=Path(self.selection_model))
        if self.trial is not None:
            configs["adapter"] = replace(configs.get("adapter", SimAdapterConfig()), trial=self.trial)
        try:
            if self.second_trial is not None:
                self.second = SimAdapter(trial=self.second_trial)
                self._stack.callback(self.second.close)
            session = self._stack.enter_context(open_session(config))
            started = embedded_services(self._stack, session, config, Recorder(None), configs, instance="bench")
            self.adapter_service = started[list(DEFAULT_SERVICES).index("adapter")]
            self.client = self._stack.enter_context(GraspClient(session=session))
            wait_for_services(self.client.caller, tuple(DEFAULT_SERVICES), timeout=120.0)
        except BaseException:
            self._stack.close()
            raise
        self.adapter = self.adapter_service.adapter
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    # ------------------------------------------------------------------------------------------------------
    def reset(self, scene: Any, seed: int) -> None:
        with self.adapter.lock:
            self.adapter.world.reset(scene, seed=seed)

    def _grasp(self, trial: Trial, seed: int) -> tuple[dict[str, Any], Any]:
        """One request with execution: its record (JSON-friendly) and the ``GraspResult`` (None when the request
        failed)."""
        from stairgrasp.clients.client import GraspError

        world = self.adapter.world
        rec: dict[str, Any] = {"planned": False, "executed": False, "lifted": False, "held": False, "p_good": None,
                               "failure": None, "held_object": None, "stage_ms": {}, "candidates": None}
        t0 = time.perf_counter()
        try:
            result = self.client.grasp(strategy=trial.strategy, execute=True, timeout=REQUEST_TIMEOUT_S,
                                       robot=self.robot, seed=seed, search_mode=trial.search_mode,
                                       rehearse=self.rehearse)
        except GraspError as e:
            rec["failure"] = f"{e.stage or 'request'}: {e.code.value}"
            rec["failure_details"] = {k: v for k, v in e.details.items() if isinstance(v, (int, float, str, bool))}
            rec["total_ms"] = (time.perf_counter() - t0) * 1e3
            return rec, None
        rec["total_ms"] = (time.perf_counter() - t0) * 1e3
        o = result.outcome
        rec.update(planned=bool(o.planned), executed=bool(o.executed), lifted=bool(o.lifted), held=bool(o.held),
                   stage_ms=dict(result.stage_ms))
        if result.chosen is not None and result.chosen.score is not None:
            rec["p_good"] = float(result.chosen.score)
        if result.chosen is not None:  # what was executed: the hand configuration and the palm's standoff
            rec["chosen"] = {"spread": result.chosen.spread, "opening": float(result.chosen.opening),
                             "standoff": float(result.chosen.standoff)}
        if result.funnel.stages:
            rec["candidates"] = int(result.funnel.stages[-1].count_out)
        if self.rehearse:
            rec["rehearsed"] = sum(r.rehearsed is not None for r in result.ranking)
            rec["rehearsal_held"] = any(bool(r.rehearsed) for r in result.ranking)
        if not o.planned:
            rec["failure"] = "plan: unplanned (time budget)"
        elif not o.held:
            msg = result.message or ""
            rec["failure"] = "execute: " + (msg.split("failed at ", 1)[1] if "failed at " in msg else msg or "?")
        with self.adapter.lock:
            lowest = world.object_lowest_z()
            up = np.nonzero(lowest > world.table_top_z + 0.05)[0]
            if o.held and up.size:
                rec["held_object"] = world.object_names[int(up[np.argmax(lowest[up])])]
        return rec, result

    def _fast_check(self, trial: Trial, chosen: Any) -> bool | None:
        """Whether the chosen grasp holds in a fast trial (the arm placed at the pre-grasp, no trajectory) from
        the same reset: the grasp's own quality, apart from the execution along the planned path."""
        from types import SimpleNamespace

        from stairgrasp.clients.simloop import as_grasp, try_candidates

        if chosen is None:
            return None
        # the pre-grasp and approach as planning computes them from the candidate (no IK in the trial)
        grasp = as_grasp(SimpleNamespace(q_arm=np.asarray(chosen.q)[:self.adapter.n_arm], spread=chosen.spread,
                                         opening=float(chosen.opening)))
        with self.adapter.lock:
            (_, r), = try_candidates(self.adapter.world, trial.world_seed, [grasp], scene=trial.scene,
                                     config=self.trial)
        return bool(r.held)

    def _second_test(self, trial: Trial, result: Any) -> dict[str, Any] | None:
        """The executed plan once more in the second world, reset to the trial's scene and seed, judged by
        ``second_trial``: {test, executed, lifted, held, failure}; None without a plan to execute."""
        from stairgrasp import protocol as p
        from stairgrasp.services.recorder import NullLog
        from stairgrasp.services.runtime import CallContext

        traj = None if result is None else result.trajectory
        if traj is None or result.chosen is None or not {"approach", "close"} <= set(traj.segments):
            return None
        request = p.ExecuteRequest(trajectory=traj, approach_at=traj.segments["approach"][0],
                                   close_at=traj.segments["close"][0], spread=result.chosen.spread,
                                   opening=float(result.chosen.opening))
        ctx = CallContext("adapter", self.robot, "execute", f"bench-second-{trial.index}", None, NullLog())
        with self.second.lock:
            self.second.world.reset(trial.scene, seed=trial.world_seed)
        report = self.second.execute(request, ctx)
        failure = None if report.held else report.message.split("failed at ", 1)[-1]
        return {"test": self.second_trial.test, "executed": bool(report.executed), "lifted": bool(report.lifted),
                "held": bool(report.held), "failure": failure}

    def _take_out(self, names: list[str]) -> None:
        """Take objects out of the world, the arm home and the hand open; let things settle."""
        world = self.adapter.world
        with self.adapter.lock:
            world.remove_objects(names)
            world.set_hand(np.zeros(len(world.hand_joint_names)))
            world.set_arm(np.asarray(world.config.home_q_arm))
            world.step(int(round(0.4 / world.model.opt.timestep)))

    def _candidate_share(self, trial: Trial) -> dict[str, Any]:
        """The trial's search mode on a fresh capture: candidates, and the share held among ``sample`` of them."""
        from stairgrasp.clients.simloop import stair2_robot, stratified_order, try_candidates, world_candidates

        world = self.adapter.world
        with self.adapter.lock:
            world.reset(trial.scene, seed=trial.world_seed)
            _, cands = world_candidates(world, stair2_robot(), trial.search_mode)
            order = stratified_order(np.array([c.point_index for c in cands], dtype=int),
                                     np.random.default_rng(trial.request_seed))
            tried = good = unreachable = 0
            for _, r in try_candidates(world, trial.world_seed, cands, order):  # trial.sample >= 1
                if r.failure == "pregrasp":
                    unreachable += 1
                    continue
                tried += 1
                good += int(r.held)
                if tried >= trial.sample:
                    break
        return {"n_candidates": len(cands), "sampled": tried, "sampled_good": good, "unreachable": unreachable}

    def run(self, trial: Trial) -> dict[str, Any]:
        """Run one trial; its record (JSON-friendly) with ``index`` and ``tags``."""
        out: dict[str, Any] = {"index": trial.index, "tags": dict(trial.tags), "strategy": trial.strategy,
                               "search_mode": trial.search_mode, "world_seed": trial.world_seed}
        if trial.kind == "ablation":
            out.update(self._candidate_share(trial))
        if trial.kind in ("grasp", "ablation"):
            self.reset(trial.scene, trial.world_seed)
            rec, result = self._grasp(trial, trial.request_seed)
            out.update(rec, fast_held=self._fast_check(trial, None if result is None else result.chosen))
            if self.second is not None:
                out["second"] = self._second_test(trial, result) if rec["executed"] else None
            return out
        # declutter
        self.reset(trial.scene, trial.world_seed)
        world = self.adapter.world
        n = len(world.object_names)
        attempts: list[dict[str, Any]] = []
        removed: list[str] = []
        fails = 0
        while len(removed) < n and fails < 2 and len(attempts) < n + 4:
            rec, _ = self._grasp(trial, trial.request_seed + len(attempts))
            attempts.append(rec)
            gone = [rec["held_object"]] if rec["held"] and rec["held_object"] else []
            fails = 0 if gone else fails + 1
            with self.adapter.lock:  # objects knocked off the table leave the round too (VGN)
                lowest = world.object_lowest_z()
            fell = [nm for nm, z in zip(world.object_names, lowest)
                    if nm not in removed and nm not in gone and z < world.table_top_z - 0.05]
            self._take_out(gone + fell)
            removed += gone + fell
            if not gone and rec["held"]:
                log.warning("trial %d: held, but no object is above the table", trial.index)
        cleared = sum(1 for a in attempts if a["held"] and a["held_object"])
        out.update(n_objects=n, attempts=attempts, cleared=cleared, fell=len(removed) - cleared,
                   held=bool(cleared), lifted=any(a["lifted"] for a in attempts),
                   p_good=attempts[0]["p_good"] if attempts else None,
                   failure=None if cleared else attempts[0]["failure"],
                   stage_ms=attempts[0]["stage_ms"] if attempts else {},
                   total_ms=attempts[0].get("total_ms") if attempts else None)
        return out


# ----------------------------------------------------------------------------------------------------------
# parallel execution


class Progress:
    """A progress line rewritten on a stream (stderr): done / total, held so far, elapsed and remaining time."""

    def __init__(self, label: str, total: int, stream: TextIO | None = None) -> None:
        self.label, self.total, self.done, self.held = label, total, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()

    def update(self, record: dict[str, Any]) -> None:
        self.done += 1
        self.held += int(bool(record.get("held")))
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done)
        width = 24
        bar = "#" * int(width * self.done / max(1, self.total))
        self.stream.write(f"\r{self.label} [{bar:<{width}}] {self.done}/{self.total} held {self.held} "
                          f"{el:5.0f} s elapsed, ~{eta:4.0f} s left")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def _worker_main(trials: list[Trial], robot: str, selection_model: str | None, outbox: Any,
                 rehearse: int = 0, trial: Any = None, second_trial: Any = None, config: str | None = None) -> None:
    logging.basicConfig(level=logging.WARNING)
    try:
        with BenchWorker(robot, selection_model, rehearse, trial, second_trial, config) as worker:
            for t in trials:
                outbox.put(("ok", worker.run(t)))
    except BaseException:
        outbox.put(("error", traceback.format_exc()))


def run_trials(trials: list[Trial], jobs: int = 1, robot: str = "stair2", selection_model: str | None = None,
               label: str = "bench", progress: bool = True, rehearse: int = 0, trial: Any = None,
               second_trial: Any = None, config: str | None = None) -> list[dict[str, Any]]:
    """Run trials on ``jobs`` workers (spawned processes; in this process when ``jobs == 1``); the records in
    trial-index order. ``rehearse``: every request's ``rehearse`` field. ``trial``: the ``TrialConfig`` that
    judges the executed grasps and the fast trials (None: the default test); ``second_trial``: a second test of
    each executed plan in a second world (the records' ``second``; module docstring). ``config``: a ``serve
    --config`` file whose ``services`` section configures every worker's services (``selection_model`` and
    ``trial`` override its selection model and adapter trial)."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    indices = [t.index for t in trials]
    if len(set(indices)) != len(indices):
        raise ValueError("trial indices must be unique")
    bar = Progress(label, len(trials)) if progress else None
    records: list[dict[str, Any]] = []
    if jobs == 1 or len(trials) <= 1:
        with BenchWorker(robot, selection_model, rehearse, trial, second_trial, config) as worker:
            for t in trials:
                records.append(worker.run(t))
                if bar:
                    bar.update(records[-1])
        return sorted(records, key=lambda r: r["index"])
    ctx = multiprocessing.get_context("spawn")
    inbox = ctx.Queue()
    shards = [[t for k, t in enumerate(trials) if k % jobs == w] for w in range(min(jobs, len(trials)))]
    procs = [ctx.Process(target=_worker_main, args=(s, robot, selection_model, inbox, rehearse, trial,
                                                    second_trial, config), daemon=True) for s in shards]
    for pr in procs:
        pr.start()
    try:
        while len(records) < len(trials):
            try:
                status, payload = inbox.get(timeout=5.0)
            except queue.Empty:  # no record for a while: check that the workers are alive
                dead = [pr for pr in procs if not pr.is_alive() and pr.exitcode not in (0, None)]
                if dead:
                    raise BenchRunError(f"a benchmark worker died with exit code {dead[0].exitcode}") from None
                continue
            if status == "error":
                raise BenchRunError(f"a benchmark worker failed:\n{payload}")
            records.append(payload)
            if bar:
                bar.update(payload)
    finally:
        for pr in procs:
            pr.join(timeout=30)
            if pr.is_alive():
                pr.terminate()
    return sorted(records, key=lambda r: r["index"])
