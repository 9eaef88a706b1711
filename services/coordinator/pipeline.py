"""The path of one grasp request (DESIGN.md "The path of one request"), over the services' verbs.

capture (or the client's cloud) -> perceive -> search (``expand``, or ``propose`` for seed 002's strategies)
-> selection's ranking (``score``: the model, or the random baseline; a proposal keeps the seed's order of its
palm targets and the model ranks each target's standoffs, spreads and openings) ->
rehearse (optional: the request's ``rehearse`` best candidates of the target tried on the adapter's simulated
copy of the perceived object; the first that holds there goes first) -> plan (falls back down the ranking) ->
execute (optional). Each stage's failure is a typed error naming the stage;
the time budget bounds the whole request; progress is published after every stage; a cancel stops the
request at the next stage boundary.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from stairgrasp import protocol as p

from ..convert import candidate_at, matrices_to_poses, merge_candidates
from ..recorder import NullLog, RequestLog
from ..robots import RobotCache
from ..runtime import Caller, RemoteError

__all__ = ["PipelineConfig", "Pipeline", "RequestState", "proposal_order"]


def proposal_order(target: np.ndarray, p_good: np.ndarray) -> np.ndarray:
    """The order of a seed 002 proposal's candidates: by their palm target (``target``, (n,): its index in the
    seed's order of preference), and within a target by the model's P(good) (``p_good``, (n,)), highest
    first; ties in candidate order."""
    return np.lexsort((np.arange(len(target)), -np.asarray(p_good, np.float64), np.asarray(target, np.int64)))

log = logging.getLogger(__name__)

STAGES = ("capture", "perceive", "search", "score", "rehearse", "plan", "execute")


@dataclass(frozen=True)
class PipelineConfig:
    """Margins of the time budget [s]: what each stage leaves for the stages after it."""

    min_stage_s: float = 0.5  # a stage gets at least this long, or the request times out
    plan_reserve_s: float = 0.2  # kept back from planning for the reply
    execute_timeout_s: float = 120.0  # simulated execution runs outside the planning budget
    execute_allowed: bool = True
    ranking_reported: int = 200  # the ranking in the result is cut to this many
    search_shards: int = 4  # one request's grasp points split over up to this many live search workers (1 = off)
    min_shard_points: int = 4  # a shard has at least this many grasp points
    records: str | None = None  # a directory: every request kept in its records database (services/records.py)
    records_max: int = 100_000  # records kept at most (the oldest go first)
    records_max_age_days: float = 0.0  # records older than this go (0 = no age limit)

    def __post_init__(self) -> None:
        if self.records_max < 1 or not self.records_max_age_days >= 0:
            raise ValueError(f"records_max must be >= 1 and records_max_age_days >= 0, got {self.records_max}, "
                             f"{self.records_max_age_days}")
        if not (1 <= self.search_shards <= 64 and self.min_shard_points >= 1):
            raise ValueError(f"search_shards must be in 1..64 and min_shard_points >= 1, got {self.search_shards}, "
                             f"{self.min_shard_points}")


@dataclass
class RequestState:
    request_id: str
    started: float = field(default_factory=time.monotonic)
    cancelled: threading.Event = field(default_factory=threading.Event)


Publish = Callable[[p.Progress], None]


class Pipeline:
    """Runs requests; thread-safe (one ``Caller`` shared by the coordinator's workers)."""

    def __init__(self, caller: Caller, config: PipelineConfig = PipelineConfig(),
                 robots: RobotCache | None = None) -> None:
        self.caller = caller
        self.config = config
        self.robots = robots if robots is not None else RobotCache(caller)  # descriptions only, no models
        # the shards' calls wait on the network, side by side (a pool shared by the coordinator's workers)
        self._shards = ThreadPoolExecutor(max_workers=4 * config.search_shards, thread_name_prefix="shard")

    def close(self) -> None:
        self._shards.shutdown(wait=False, cancel_futures=True)

    # --- helpers --------------------------------------------------------------------------------------------
    def _left(self, state: RequestState, budget: float) -> float:
        return budget - (time.monotonic() - state.started)

    def _check(self, state: RequestState, budget: float, stage: str) -> float:
        if state.cancelled.is_set():
            raise p.ProtocolError(p.ErrorCode.CANCELLED, f"cancelled before {stage}", stage=stage)
        left = self._left(state, budget)
        if left < self.config.min_stage_s:
            raise p.ProtocolError(p.ErrorCode.TIMEOUT, f"the time budget ran out before {stage} "
                                  f"({left:.2f} s left)", {"budget_s": budget}, stage=stage)
        return left

    def _call(self, service: str, verb: str, message: p.WireModel, timeout: float, state: RequestState,
              expect: type[p.WireModel], stage: str, instance: str | None = None) -> p.WireModel:
        try:
            return self.caller.call(service, verb, message, timeout=timeout, request_id=state.request_id,
                                    expect=expect, instance=instance, record=True)
        except RemoteError as e:
            raise p.ProtocolError(e.code, f"{stage}: {e.message}", e.details, stage=stage) from None

    def _expand(self, expand: p.ExpandRequest, timeout: float, state: RequestState) -> p.Candidates:
        """The search's ``expand``, its grasp points split into contiguous shards over the live search workers
        (at most ``search_shards``, each at least ``min_shard_points``), shard i first to worker i, then to any
        worker if that one is gone or full; the shards merged in order (``merge_candidates``), so the candidates
        are one worker's, in its order."""
        k = int(expand.scene.grasp_points.shape[0])
        workers = self.caller.instances("search") if self.config.search_shards > 1 else []
        n = min(len(workers), self.config.search_shards, k // self.config.min_shard_points)
        if n <= 1:
            return self._call("search", "expand", expand, timeout, state, p.Candidates, "search")
        bounds = np.linspace(0, k, n + 1).round().astype(int)
        fields = {name: getattr(expand, name) for name in ("scene", "robot", "mode", "target", "approach_cone",
                                                            "workspace")}
        shards = [p.ExpandRequest(**fields, points=p.PointRange(start=int(a), stop=int(b)))
                  for a, b in zip(bounds[:-1], bounds[1:])]
        end = time.monotonic() + timeout

        def one(i: int) -> p.Candidates:
            try:
                return self.caller.call("search", "expand", shards[i], timeout=max(0.0, end - time.monotonic()),
                                        request_id=state.request_id, expect=p.Candidates, instance=workers[i],
                                        attempts=1, record=True)
            except RemoteError as e:
                if e.code not in (p.ErrorCode.UNAVAILABLE, p.ErrorCode.OVERLOADED):
                    raise
                log.info("search shard %d: %s/%s %s; sent to another worker", i, "search", workers[i], e.code.value)
            return self.caller.call("search", "expand", shards[i], timeout=max(0.0, end - time.monotonic()),
                                    request_id=state.request_id, expect=p.Candidates, record=True)

        try:
            parts = list(self._shards.map(one, range(n)))
        except RemoteError as e:
            raise p.ProtocolError(e.code, f"search: {e.message}", e.details, stage="search") from None
        merged = merge_candidates(parts)
        log.debug("search in %d shards over %s: %d candidates", n, workers[:n], len(merged))
        return merged

    def robot_for(self, request: p.GraspRequest) -> str:
        if request.robot is not None:
            return request.robot
        live = self.caller.instances("adapter")
        if live:
            return live[0]
        raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "no robot named and no adapter is live; name the robot "
                              "(e.g. robot='stair2') when sending your own cloud", stage="capture")

    # --- the request ----------------------------------------------------------------------------------------
    def run(self, request: p.GraspRequest, state: RequestState, publish: Publish,
            rlog: RequestLog | NullLog, trace: dict[str, p.WireModel] | None = None) -> p.GraspResult:
        """The request's whole path. ``trace``, when given, receives each stage's reply as it arrives (``capture``:
        the Capture or the RobotState, ``perceive``: the Scene, ``search``: the Candidates, ``score``: the Scores,
        ``plan``: the Plan, ``execute``: the ExecutionReport): what a request record keeps."""
        budget = request.time_budget_s
        stage_ms: dict[str, float] = {}

        def progress(stage: str, fraction: float, message: str) -> None:
            publish(p.Progress(request_id=state.request_id, stage=stage, fraction=fraction,
                               elapsed_s=time.monotonic() - state.started, message=message[:4000]))
            rlog.text(f"{stage}: {message}")

        def timed(stage: str, fn: Callable[[], p.WireModel]) -> p.WireModel:
            t0 = time.perf_counter()
            try:
                reply = fn()
                if trace is not None:
                    trace[stage] = reply
                return reply
            finally:
                stage_ms[stage] = (time.perf_counter() - t0) * 1e3
                rlog.scalar(f"timings/{stage}", stage_ms[stage])

        robot = self.robot_for(request)

        # capture, or the client's own cloud
        left = self._check(state, budget, "capture")
        adapter_live = self.caller.is_live("adapter", robot)
        start: p.RobotState | None = None
        if request.cloud is None:
            if not adapter_live:
                raise p.ProtocolError(p.ErrorCode.UNAVAILABLE, f"no live adapter for robot {robot!r} to capture "
                                      "from; send a cloud or start the adapter", stage="capture")
            capture = timed("capture", lambda: self._call("adapter", "capture", p.CaptureRequest(), left, state,
                                                          p.Capture, "capture", instance=robot))
            start = capture.state
            perceive = p.PerceiveRequest(frame=capture.frame, workspace=request.workspace)
            progress("capture", 0.1, f"captured a {capture.frame.intrinsics.width} x "
                     f"{capture.frame.intrinsics.height} depth frame")
        else:
            if adapter_live:
                start = timed("capture", lambda: self._call("adapter", "state", p.CaptureRequest(), left, state,
                                                            p.RobotState, "capture", instance=robot))
            perceive = p.PerceiveRequest(cloud=request.cloud, workspace=request.workspace)
            progress("capture", 0.1, f"using the client's cloud of {request.cloud.points.shape[0]} points")

        # perceive
        left = self._check(state, budget, "perceive")
        scene = timed("perceive", lambda: self._call("perception", "perceive", perceive, left, state, p.Scene,
                                                     "perceive"))
        if scene.grasp_points.shape[0] == 0:
            raise p.ProtocolError(p.ErrorCode.NO_GRASP_POINTS, "perception found no grasp points "
                                  f"({len(scene.segments)} segments, {scene.cloud.points.shape[0]} points)",
                                  stage="perceive")
        progress("perceive", 0.3, f"{scene.cloud.points.shape[0]} points, {len(scene.segments)} objects, "
                 f"{scene.grasp_points.shape[0]} grasp points")

        # candidates
        left = self._check(state, budget, "search")
        if request.strategy in (p.Strategy.COMPARATIVE, p.Strategy.RANDOM):
            expand = p.ExpandRequest(scene=scene, robot=robot, mode=request.search_mode, target=request.target,
                                     approach_cone=request.approach_cone, workspace=request.workspace)
            candidates = timed("search", lambda: self._expand(expand, left, state))
        else:
            propose = p.ProposeRequest(scene=scene, robot=robot, strategy=request.strategy.value,
                                       target=request.target, seed=request.seed)
            candidates = timed("search", lambda: self._call("search", "propose", propose, left, state,
                                                            p.Candidates, "search"))
        n = len(candidates)
        if n == 0:
            raise p.ProtocolError(p.ErrorCode.NO_CANDIDATES, f"no feasible arm + hand configuration "
                                  f"({request.strategy.value}, {request.search_mode.value})",
                                  _funnel_details(candidates.funnel), stage="search")
        progress("search", 0.5, f"{n} feasible candidates")

        # ranking
        left = self._check(state, budget, "score")
        ranker = "random" if request.strategy == p.Strategy.RANDOM else "model"
        score = p.ScoreRequest(cloud=scene.cloud, candidates=candidates, robot=robot, ranker=ranker,
                               seed=request.seed, labels=scene.labels)
        scores = timed("score", lambda: self._call("selection", "score", score, left, state, p.Scores, "score"))
        p_good = np.asarray(scores.p_good, dtype=np.float64)
        order = np.asarray(scores.order, dtype=np.int64)
        if request.strategy not in (p.Strategy.COMPARATIVE, p.Strategy.RANDOM):
            # a proposal keeps the seed's order of its palm targets (``source_point``: the target's index); the
            # model orders the standoffs, spreads and openings of each target (docs/architecture.md "Seed 002's
            # planners")
            order = proposal_order(np.asarray(candidates.source_point, dtype=np.int64), p_good)
        progress("score", 0.6, f"best P(good) {p_good[order[0]]:.2f}")

        # rehearse (optional)
        rehearsed: dict[int, bool] = {}
        if request.rehearse > 0:
            left = self._check(state, budget, "rehearse")
            order, rehearsed = self._rehearse(request, robot, scene, candidates, order, adapter_live, left, state,
                                              timed)
            held = [i for i, h in rehearsed.items() if h]
            progress("rehearse", 0.65, f"{len(rehearsed)} candidates rehearsed on the perceived copy: "
                     + (f"candidate {held[0]} held, ranked first" if held else "none held, ranking kept"))

        # plan
        left = self._check(state, budget, "plan")
        if start is None:
            start = self._home_state(robot, candidates)
        plan_budget = max(self.config.min_stage_s, left - self.config.plan_reserve_s)
        plan_req = p.PlanRequest(robot=robot, cloud=scene.cloud, labels=scene.labels, plane=scene.plane,
                                 target_segment=_target_segment(scene, candidates, order), start=start,
                                 candidates=candidates, order=order.astype(np.int32), planner=request.planner,
                                 time_budget_s=min(600.0, plan_budget), seed=request.seed)
        try:
            plan = timed("plan", lambda: self._call("planning", "plan", plan_req, left, state, p.Plan, "plan"))
        except p.ProtocolError as e:
            if e.code != p.ErrorCode.TIMEOUT:
                raise
            # the budget ran out while planning: return the best answer found so far, unplanned
            best = int(order[0])
            progress("plan", 1.0, "time budget ran out while planning; best-ranked candidate returned unplanned")
            return p.GraspResult(
                request_id=state.request_id, robot=robot, strategy=request.strategy,
                chosen=candidate_at(candidates, best, float(p_good[best])),
                ranking=_ranking(order, p_good, None, self.config.ranking_reported, rehearsed,
                                 np.asarray(candidates.T_world_palm)),
                trajectory=None, funnel=candidates.funnel, stage_ms=stage_ms, outcome=p.Outcome(planned=False),
                recording_id=state.request_id, message=f"time budget ran out while planning: {e.message}"[:4000])
        progress("plan", 0.8, f"path to candidate {plan.chosen} ({len(plan.tried)} tried), "
                 f"{plan.trajectory.times[-1]:.1f} s long")

        chosen = candidate_at(candidates, plan.chosen, float(p_good[plan.chosen]))
        ranking = _ranking(order, p_good, plan, self.config.ranking_reported, rehearsed,
                           np.asarray(candidates.T_world_palm))

        # execute
        outcome = p.Outcome(planned=True)
        message = ""
        if request.execute:
            if not self.config.execute_allowed:
                raise p.ProtocolError(p.ErrorCode.FORBIDDEN, "execution is disabled on this deployment",
                                      stage="execute")
            if state.cancelled.is_set():
                raise p.ProtocolError(p.ErrorCode.CANCELLED, "cancelled before execute", stage="execute")
            if not adapter_live:
                raise p.ProtocolError(p.ErrorCode.UNAVAILABLE, f"no live adapter for {robot!r} to execute on",
                                      stage="execute")
            spread = candidates.spreads[int(candidates.spread[plan.chosen])]
            # the planner's own pre-grasp and approach: the adapter drives them guarded and solves no IK
            execute = p.ExecuteRequest(trajectory=plan.trajectory, approach_at=plan.approach_at,
                                       close_at=plan.close_at, spread=spread,
                                       opening=float(candidates.opening[plan.chosen]))
            report = timed("execute", lambda: self._call("adapter", "execute", execute,
                                                         self.config.execute_timeout_s, state,
                                                         p.ExecutionReport, "execute", instance=robot))
            outcome = p.Outcome(planned=True, executed=report.executed, lifted=report.lifted, held=report.held)
            message = report.message
            progress("execute", 1.0, f"lifted={report.lifted} held={report.held} "
                     f"(standoff {1e3 * float(candidates.standoff[plan.chosen]):.0f} mm, {report.message})")
        else:
            progress("plan", 1.0, "planned (not executed)")

        rlog.transform("world/chosen_palm", candidates.T_world_palm[plan.chosen])
        _log_charts(rlog, candidates.funnel, stage_ms)
        return p.GraspResult(request_id=state.request_id, robot=robot, strategy=request.strategy, chosen=chosen,
                             ranking=ranking, trajectory=plan.trajectory, funnel=candidates.funnel,
                             stage_ms=stage_ms, outcome=outcome, recording_id=state.request_id, message=message)

    def _rehearse(self, request: p.GraspRequest, robot: str, scene: p.Scene, candidates: p.Candidates,
                  order: np.ndarray, adapter_live: bool, left: float, state: RequestState,
                  timed: Callable[[str, Callable[[], p.WireModel]], p.WireModel]) -> tuple[np.ndarray, dict[int, bool]]:
        """The ranking with the first candidate that held on the adapter's copy of the target moved to the
        front, and {candidate: held} of those rehearsed (the best ``request.rehearse`` of the target segment,
        in ranking order, until one holds)."""
        if not adapter_live:
            raise p.ProtocolError(p.ErrorCode.UNAVAILABLE, f"rehearsal runs on the robot's adapter and none is "
                                  f"live for {robot!r}; send rehearse=0", stage="rehearse")
        if scene.plane is None:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "rehearsal needs the support plane under the object "
                                  "and perception found none", stage="rehearse")
        seg = _target_segment(scene, candidates, order)
        if seg is None:
            return order, {}
        src = np.asarray(candidates.source_point, np.int64)[order]
        ok = (src >= 0) & (src < scene.grasp_segments.shape[0])
        seg_of = np.full(order.shape[0], -1, np.int64)
        seg_of[ok] = np.asarray(scene.grasp_segments, np.int64)[src[ok]]
        chosen = order[seg_of == seg][: request.rehearse]
        points = np.asarray(scene.cloud.points)[np.asarray(scene.labels) == seg]
        if points.shape[0] < 4:
            return order, {}
        n_arm = len(self.robots.description(robot).arm_joints)
        rehearse = p.RehearseRequest(points=points, plane=scene.plane,
                                     q_arm=np.asarray(candidates.q, np.float64)[chosen, :n_arm],
                                     spread=[candidates.spreads[int(candidates.spread[i])] for i in chosen],
                                     opening=np.asarray(candidates.opening, np.float32)[chosen])
        # the adapter stops before its deadline with what it tried; planning keeps its share of the budget
        limit = max(self.config.min_stage_s, left - 2 * self.config.min_stage_s - self.config.plan_reserve_s)
        report = timed("rehearse", lambda: self._call("adapter", "rehearse", rehearse, limit, state, p.Rehearsal,
                                                      "rehearse", instance=robot))
        rehearsed = {int(chosen[k]): bool(h) for k, h in enumerate(report.held)}
        first = next((i for i, h in rehearsed.items() if h), None)
        if first is not None:
            order = np.concatenate([[first], order[order != first]]).astype(order.dtype)
        return order, rehearsed

    def _home_state(self, robot: str, candidates: p.Candidates) -> p.RobotState:
        """No adapter: plan from the robot's home pose (hand open), from its description."""
        try:
            desc = self.robots.description(robot)
        except p.ProtocolError as e:
            raise p.ProtocolError(e.code, e.message, e.details, stage="plan") from None
        n_arm = len(desc.arm_joints)
        q = np.zeros(len(candidates.joint_names))
        q[:n_arm] = desc.home_q
        return p.RobotState(joint_names=list(candidates.joint_names), q=q)


def _funnel_details(funnel: p.Funnel) -> dict[str, int]:
    out: dict[str, int] = {}
    for stage in funnel.stages:
        for reason, count in stage.reasons.items():
            if len(out) < 30:
                out[reason] = count
    return out


def _target_segment(scene: p.Scene, candidates: p.Candidates, order: np.ndarray) -> int | None:
    k = int(candidates.source_point[order[0]])
    if 0 <= k < scene.grasp_segments.shape[0]:
        seg = int(scene.grasp_segments[k])
        return seg if seg >= 0 else None
    return None


def _log_charts(rlog: RequestLog | NullLog, funnel: p.Funnel, stage_ms: dict[str, float]) -> None:
    """The funnel (candidates kept at each stage, in order) and the stage timings as bar charts, and what each
    bar is in the request log (a bar chart has no labels)."""
    if not rlog.enabled:
        return
    import rerun as rr

    rlog.raw("charts/funnel", rr.BarChart([s.count_out for s in funnel.stages]), static=True)
    stages = [s for s in STAGES if s in stage_ms]
    rlog.raw("charts/stage_ms", rr.BarChart([stage_ms[s] for s in stages]), static=True)
    rlog.text("funnel bars: " + ", ".join(f"{s.name} {s.count_out} of {s.count_in}" for s in funnel.stages))
    rlog.text("stage bars [ms]: " + ", ".join(f"{s} {stage_ms[s]:.0f}" for s in stages))


def _ranking(order: np.ndarray, p_good: np.ndarray, plan: p.Plan | None, limit: int,
             rehearsed: dict[int, bool], T_world_palm: np.ndarray) -> list[p.RankedCandidate]:
    status = {} if plan is None else {t.index: t.status for t in plan.tried}
    if plan is not None:
        status[plan.chosen] = "chosen"
    top = np.asarray(order[:limit], dtype=np.int64)
    return [p.RankedCandidate(index=int(i), score=float(min(1.0, max(0.0, p_good[i]))),
                              status=status.get(int(i), "not_tried"), rehearsed=rehearsed.get(int(i)), palm=palm)
            for i, palm in zip(top, matrices_to_poses(np.asarray(T_world_palm)[top]))]
