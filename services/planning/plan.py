"""The grasp motion for a ranked list of candidates: transit, approach, close, lift, with fall-back.

For each candidate, best first (seed 000 section 3.2: "If such a path cannot be found, the next best
configuration is chosen as the goal, and so on until a plan is found"), within a per-candidate and a total
time budget:

1. approach: full-pose IK nodes every ``approach_step`` from the grasp back along -out to the pre-grasp
   (``pregrasp_distance``), same palm orientation, fingers at the candidate's opening. The contact zone is the
   part of the approach where the fingers can reach the target: palm within the fingers' reach along out at
   the candidate's opening (``CollisionChecker.finger_reach``) plus ``contact_margin`` of the grasp. Outside
   it everything is checked against the whole scene. Inside it the fingers are checked against the scene
   without the target's points (they are meant to touch, and at the BarrettHand's 10 cm reach they already
   brush it at the pre-grasp; with the request's support plane the distal links without the plane's points
   either: the fingertips may rest on the table, ``PlanningConfig.fingertips_on_support``; so in the lift), the palm
   against the whole scene, both backed off ``hand_standoff`` along -out (by default search's contact margin,
   ``robot_model.candidate.CONTACT_MARGIN``, so the grasp itself passes), the arm against everything. The
   grasp node is the candidate's own q_arm: the close pose search checked, standoff included (the grasp
   contract, docs/architecture.md); the approach chain is the one adapters execute, guarded;
2. lift: full-pose IK nodes straight up ``lift_height`` from the grasp; arm and hand (at the candidate's
   opening: the fingers stop on the object) against the scene without the target, which moves with the hand;
   hand backed off as in the contact zone (the fingers may rest on the table at the grasp);
3. transit: start -> pre-grasp with the hand fixed at the candidate's opening (after an in-place pre-shape of
   the hand if the start's differs), or, when the hand cannot take the preshape at the start (at the WAM's
   home a balanced spread strikes the upper arm) and ``preshape_at_pregrasp``, with the start's hand and an
   in-place pre-shape at the pre-grasp: the kept lazy roadmap (``planner="prm"``, RRTConnect when it has no path
   and ``prm_fallback_rrtconnect``) or RRTConnect, then random shortcutting;
4. close: the hand from the candidate's opening to closed (1.0) at the grasp; not collision-checked (the
   fingers close until they meet the object, the TorqueSwitch stops them).

Approach and lift nodes are merged into joint-space lines while every node stays within ``merge_tolerance``
of the line; every line of the final motion (transit, approach, lift) is motion-checked at ``resolution``.
The whole motion is then time-parameterised (``timing``) within the description's joint limits, each segment
starting and ending at rest.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from stairgrasp.services.planning.approach import approach_chain, cartesian_chain, solve_pose_ik
from stairgrasp.services.planning.checker import CollisionChecker
from stairgrasp.services.planning.config import PlannerName, PlanningConfig
from stairgrasp.services.planning.errors import NoPathError, PlanningError
from stairgrasp.services.planning.ompl_planner import plan_rrtconnect
from stairgrasp.services.planning.roadmap import Roadmap
from stairgrasp.services.planning.scene import PlanningScene, SceneObstacle
from stairgrasp.services.planning.timing import time_parameterise
from stairgrasp.services.robot_model import Obstacle, RobotModel
from stairgrasp.services.robot_model.candidate import CONTACT_MARGIN, Candidate

__all__ = ["Attempt", "GraspPlanner", "PlanResult", "SEGMENTS", "plan_grasp"]

log = logging.getLogger(__name__)

SEGMENTS = ("transit", "approach", "close", "lift")


@dataclass(frozen=True)
class Attempt:
    """One candidate tried: its rank (0 = best), its grasp point, and the outcome.

    ``reason``: ``"ok"``, ``"approach_ik"``, ``"approach_collision"``, ``"pregrasp_collision"``, ``"lift_ik"``,
    ``"lift_collision"``, ``"preshape_collision"``, ``"no_path"``, ``"timeout"``.
    """

    rank: int
    point_index: int
    reason: str
    detail: str = ""
    ms: float = 0.0


@dataclass(frozen=True)
class PlanResult:
    """A planned grasp motion.

    Attributes:
        joint_names: arm then hand joints (the columns of ``positions``).
        positions: (T, n_arm + n_hand) [rad], read-only; row 0 is the start, the last row is lifted.
        times: (T,) [s] from 0, increasing, read-only.
        segments: (name, start, stop) sample ranges, half-open, in order transit, approach, close, lift.
        close_index: sample index where the fingers start closing (the grasp pose).
        candidate: the candidate planned to; rank: its index in the ranking given.
        attempts: every candidate tried, in order (the last one is the success).
        planner: "prm" or "rrtconnect" (the one that found the transit).
        ms_total: planning time [ms].
    """

    joint_names: tuple[str, ...]
    positions: np.ndarray
    times: np.ndarray
    segments: tuple[tuple[str, int, int], ...]
    close_index: int
    candidate: Candidate
    rank: int
    attempts: tuple[Attempt, ...]
    planner: str
    ms_total: float

    def __post_init__(self) -> None:
        for a in (self.positions, self.times):
            a.setflags(write=False)

    def segment(self, name: str) -> tuple[int, int]:
        """(start, stop) sample range of a segment."""
        for n, a, b in self.segments:
            if n == name:
                return a, b
        raise PlanningError(f"unknown segment {name!r}; segments are {SEGMENTS}")


_COLLIDES = np.zeros((0, 0))  # ``GraspPlanner._checked``: a motion between two nodes of the path collides


@dataclass
class _Failure(Exception):
    reason: str
    detail: str = ""


@dataclass(frozen=True)
class _Request:
    """The settings of one ``plan`` call: the transit planner and the seed of its random choices."""

    planner: PlannerName
    seed: int


@dataclass
class _Zone:
    """Which obstacles a part of the motion is checked against."""

    arm: SceneObstacle
    hand: SceneObstacle  # the fingers (and the palm unless ``palm`` is given)
    standoff: float
    palm: SceneObstacle | None = None
    tips: SceneObstacle | None = None  # the distal finger links (default ``hand``)


@dataclass
class GraspPlanner:
    """The planner of one robot, kept across requests (its roadmap is built once and reused).

    Attributes:
        model: the robot (not thread-safe: one planner per worker).
        velocity_limits, acceleration_limits: (n_arm,) arm joint limits [rad/s, rad/s^2] (the description's).
        config: planning settings; the planner name, seed and time budget are defaults each ``plan`` call may
            override (the config itself never changes).
    """

    model: RobotModel
    velocity_limits: Sequence[float]
    acceleration_limits: Sequence[float]
    config: PlanningConfig = field(default_factory=PlanningConfig)

    def __post_init__(self) -> None:
        n, h = self.model.n_arm, self.model.n_hand
        v = np.asarray(self.velocity_limits, dtype=np.float64)
        a = np.asarray(self.acceleration_limits, dtype=np.float64)
        if v.shape != (n,) or a.shape != (n,) or not (np.all(v > 0) and np.all(a > 0)):
            raise PlanningError(f"velocity and acceleration limits must be ({n},) and > 0, got {v} and {a}")
        cfg = self.config
        self.vmax = np.concatenate((v, np.full(h, cfg.hand_velocity_limit)))
        self.amax = np.concatenate((a, np.full(h, cfg.hand_acceleration_limit)))
        self.checker = CollisionChecker(self.model)
        solve_pose_ik(self.model, self.model.fk_arm(self.model.home_q_arm), self.model.home_q_arm)  # compiled once
        self.hand_standoff = CONTACT_MARGIN if cfg.hand_standoff is None else cfg.hand_standoff  # [m]
        self._roadmap: Roadmap | None = None
        self.joint_names = tuple(self.model.arm_joints) + tuple(self.model.hand.joint_names)

    @property
    def roadmap(self) -> Roadmap:
        """The kept roadmap (built on first use, sampled with ``config.seed`` when built here)."""
        return self._roadmap_for(self.config.seed)

    def _roadmap_for(self, seed: int) -> Roadmap:
        """The kept roadmap; built on first use, its samples seeded by that use's seed."""
        if self._roadmap is None:
            c = self.config
            self._roadmap = Roadmap(self.checker, c.roadmap_size, c.roadmap_neighbours, c.resolution, seed)
        return self._roadmap

    # ------------------------------------------------------------------------------------------- plan
    def plan(self, scene: PlanningScene | Obstacle, start_q: np.ndarray, candidates: Sequence[Candidate], *,
             planner: PlannerName | None = None, seed: int | None = None,
             time_budget: float | None = None) -> PlanResult:
        """Plan to the best reachable candidate.

        Args:
            scene: a ``PlanningScene`` (cloud + labels), or a bare coal obstacle (no target separation).
            start_q: (n_arm + n_hand,) current joints [rad], arm then hand.
            candidates: in ranked order, best first.
            planner: ``"prm"`` or ``"rrtconnect"`` for this call (None = ``config.planner``).
            seed: seed of this call's shortcutting and OMPL, and of the roadmap if this call builds it
                (None = ``config.seed``).
            time_budget: time allowed over all candidates tried [s] (None = ``config.total_time``); each
                candidate gets at most ``config.candidate_time`` of it.

        Raises:
            NoPathError: no candidate was reachable; ``attempts`` lists what was tried and why it failed.
            PlanningError: a malformed input (start state, planner name, budget).
        """
        t0 = time.monotonic()
        cfg, model, ck = self.config, self.model, self.checker
        request = _Request(cfg.planner if planner is None else planner, cfg.seed if seed is None else int(seed))
        total_time = cfg.total_time if time_budget is None else float(time_budget)
        if request.planner not in ("prm", "rrtconnect"):
            raise PlanningError(f"planner must be 'prm' or 'rrtconnect', got {request.planner!r}")
        if not (np.isfinite(total_time) and total_time > 0):
            raise PlanningError(f"time_budget must be > 0 s, got {time_budget}")
        if not isinstance(scene, PlanningScene):
            scene = PlanningScene.from_obstacle(scene)
        n_arm = model.n_arm
        q0 = np.asarray(start_q, dtype=np.float64)
        if q0.shape != (n_arm + model.n_hand,) or not np.all(np.isfinite(q0)):
            raise PlanningError(f"start_q must be finite ({n_arm + model.n_hand},) arm + hand joints, got {q0.shape}")
        if not model.within_limits(model.q_full(q0[:n_arm], q0[n_arm:]), tol=1e-6):
            raise PlanningError(f"start_q {q0.round(4).tolist()} is outside the joint limits")
        if not candidates:
            raise NoPathError("no candidates to plan to")
        if not ck.valid(q0[None, :], scene.full)[0]:
            raise NoPathError("the start configuration is in collision with the scene or itself")
        rng = np.random.default_rng(request.seed)
        deadline = t0 + total_time
        attempts: list[Attempt] = []
        for rank, cand in enumerate(candidates):
            now = time.monotonic()
            if now >= deadline:
                break
            try:
                positions, times, segments, close, used = self._plan_one(
                    scene, q0, cand, min(deadline, now + cfg.candidate_time), rng, request)
            except _Failure as f:
                attempts.append(Attempt(rank, cand.point_index, f.reason, f.detail, (time.monotonic() - now) * 1e3))
                log.debug("candidate %d: %s %s", rank, f.reason, f.detail)
                continue
            attempts.append(Attempt(rank, cand.point_index, "ok", "", (time.monotonic() - now) * 1e3))
            return PlanResult(self.joint_names, positions, times, segments, close, cand, rank, tuple(attempts),
                              used, (time.monotonic() - t0) * 1e3)
        left = len(candidates) - len(attempts)
        msg = "no candidate reachable"
        if left:
            msg += f" ({left} not tried: the {total_time} s budget was spent)"
        raise NoPathError(msg, tuple(attempts))

    def _plan_one(self, scene: PlanningScene, q0: np.ndarray, cand: Candidate, deadline: float,
                  rng: np.random.Generator, request: _Request):
        cfg, model, ck = self.config, self.model, self.checker
        n_arm = model.n_arm
        q_hand = np.asarray(cand.q_hand, dtype=np.float64)
        q_closed = model.hand.joint_values(cand.spread, 1.0)
        full = _Zone(scene.full, scene.full, 0.0)
        contact = _Zone(scene.full, scene.without_target, self.hand_standoff, scene.full, scene.on_support)
        lifted = _Zone(scene.without_target, scene.without_target, self.hand_standoff, None, scene.on_support)
        out = np.asarray(cand.T_world_palm)[:3, 2]

        # 1. approach (solved from the grasp back to the pre-grasp, then reversed): the nodes and the merged
        #    lines of each zone checked in one batch per zone
        chain = approach_chain(model, cand.q_arm, cfg.pregrasp_distance, cfg.approach_step, cfg.max_ik_jump)
        if chain is None:
            raise _Failure("approach_ik", "no continuous full-pose IK from the grasp back to the pre-grasp")
        k = len(chain) - 1
        back = cfg.pregrasp_distance * (k - np.arange(k + 1)) / max(k, 1)  # distance from the grasp [m]
        far = back > ck.finger_reach(q_hand) + cfg.contact_margin + 1e-9  # the first n_far nodes
        nodes = np.hstack((chain, np.tile(q_hand, (len(chain), 1))))
        n_far = int(far.sum())
        far_ok, far_path = self._checked(nodes[:n_far], nodes[:n_far] if n_far else None, full)
        near_ok, near_path = self._checked(nodes[n_far:], nodes[n_far - 1:] if n_far else nodes, contact)
        node_ok = np.concatenate((far_ok, near_ok))
        if not node_ok[0]:
            raise _Failure("pregrasp_collision", "the pre-grasp configuration collides")
        if not node_ok.all():
            raise _Failure("approach_collision", "an approach step collides")
        if far_path is _COLLIDES or near_path is _COLLIDES:
            raise _Failure("approach_collision", "a motion between two IK steps collides")
        approach = near_path if far_path is None else np.vstack((far_path, near_path[1:]))

        # 2. lift
        lchain = cartesian_chain(model, cand.q_arm, np.array([0.0, 0.0, 1.0]), cfg.lift_height, cfg.approach_step,
                                 cfg.max_ik_jump) if cfg.lift_height > 0 else cand.q_arm[None, :]
        if lchain is None:
            raise _Failure("lift_ik", "no continuous full-pose IK for the straight lift")
        lnodes = np.hstack((lchain, np.tile(q_hand, (len(lchain), 1))))
        lift_ok, lift = self._checked(lnodes[1:], lnodes, lifted)
        if not lift_ok.all():
            raise _Failure("lift_collision", "a lift step collides with the scene without the target")
        if lift is _COLLIDES:
            raise _Failure("lift_collision", "a motion between two IK steps collides")
        lift[:, n_arm:] = q_closed

        # 3. transit
        if time.monotonic() >= deadline:
            raise _Failure("timeout", "the candidate's time was spent before the transit")
        transit_start, transit_hand, transit_end = [q0], q_hand, []
        if not np.allclose(q0[n_arm:], q_hand, atol=1e-9):
            shaped = np.concatenate((q0[:n_arm], q_hand))
            (shaped_ok,), (moved_ok,) = ck.check(shaped[None, :], [(q0, shaped)], cfg.resolution, full.arm, full.hand,
                                                 full.standoff, full.palm)
            if shaped_ok and moved_ok:
                transit_start.append(shaped)
            elif not cfg.preshape_at_pregrasp:
                raise _Failure("preshape_collision", "the hand cannot take the candidate's opening at the start")
            else:  # the hand keeps its start shape through the transit and takes the preshape at the pre-grasp
                pre_start, pre_shaped = np.concatenate((chain[0], q0[n_arm:])), nodes[0]
                (start_ok,), (moved_ok,) = ck.check(pre_start[None, :], [(pre_start, pre_shaped)], cfg.resolution,
                                                    full.arm, full.hand, full.standoff, full.palm)
                if not (start_ok and moved_ok):
                    raise _Failure("preshape_collision", "the hand can take the candidate's opening neither at the "
                                   "start nor at the pre-grasp")
                transit_hand, transit_end = q0[n_arm:], [pre_shaped]
        path, planner = self._transit(scene, q0[:n_arm], chain[0], transit_hand, deadline, rng, request)
        transit = np.vstack(transit_start + [np.concatenate((q, transit_hand)) for q in path[1:]] + transit_end)

        # 4. close, then time: segments meet at a shared sample, which starts the later segment
        close = np.vstack((nodes[-1], np.concatenate((nodes[-1, :n_arm], q_closed))))
        positions, times, starts = [], [], []
        t_end, count = 0.0, 0
        for W in (transit, approach, close, lift):
            P, T, _ = time_parameterise(W, self.vmax, self.amax, cfg.sample_dt)
            starts.append(max(count - 1, 0))
            if positions:
                P, T = P[1:], T[1:]
            positions.append(P)
            times.append(T + t_end)
            count += len(P)
            if len(T):
                t_end = float(times[-1][-1])
        bounds = starts + [count]
        segments = tuple((name, bounds[i], bounds[i + 1]) for i, name in enumerate(SEGMENTS))
        return np.vstack(positions), np.concatenate(times), segments, starts[2], planner

    # ------------------------------------------------------------------------------------------ helpers
    def _motion(self, zone: _Zone) -> Callable[[np.ndarray, np.ndarray], bool]:
        res = self.config.resolution
        return lambda a, b: self.checker.motion_valid(a, b, res, zone.arm, zone.hand, zone.standoff, zone.palm)

    def _lines(self, nodes: np.ndarray) -> list[tuple[int, int]]:
        """Greedy: the longest joint-space lines (i, j) through equally spaced nodes (N, n) that stay within
        ``merge_tolerance`` of every node between, from node 0 to node N - 1."""
        tol, ck = self.config.merge_tolerance, self.checker
        lines, i, N = [], 0, len(nodes)
        while i < N - 1:
            j = i + 1
            while j + 1 < N:
                s = (np.arange(i + 1, j + 2) - i)[:, None] / (j + 1 - i)
                line = nodes[i] + s * (nodes[j + 1] - nodes[i])
                if np.max(ck.distance(line[:-1], nodes[i + 1:j + 2][:-1])) > tol:
                    break
                j += 1
            lines.append((i, j))
            i = j
        return lines

    def _checked(self, states: np.ndarray, path: np.ndarray | None,
                 zone: _Zone) -> tuple[np.ndarray, np.ndarray | None]:
        """In one batch: whether each state (S, n) is valid (S,), and the merged waypoints of the node sequence
        ``path`` (N, n) (``_lines``; a line whose motion collides is replaced by its unit pieces, checked in a
        second batch), ``_COLLIDES`` when a motion between two successive nodes collides, None without a path.
        The pieces are not tried when a state is invalid (the caller fails then)."""
        ck, res = self.checker, self.config.resolution
        lines = [] if path is None else self._lines(path)
        ok, line_ok = ck.check(states, [(path[i], path[j]) for i, j in lines], res, zone.arm, zone.hand,
                               zone.standoff, zone.palm, zone.tips)
        if path is None:
            return ok, None
        pieces = [m for (i, j), good in zip(lines, line_ok) if not good and j > i + 1 for m in range(i + 1, j + 1)]
        piece_ok: dict[int, bool] = {}
        if pieces and ok.all():
            _, good = ck.check(states[:0], [(path[m - 1], path[m]) for m in pieces], res, zone.arm, zone.hand,
                               zone.standoff, zone.palm, zone.tips)
            piece_ok = dict(zip(pieces, good.tolist()))
        way = [path[0]]
        for (i, j), good in zip(lines, line_ok):
            if good:
                way.append(path[j])
            elif j > i + 1 and all(piece_ok.get(m, False) for m in range(i + 1, j + 1)):
                way.extend(path[i + 1:j + 1])
            else:
                return ok, _COLLIDES
        return ok, np.stack(way)

    def _transit(self, scene: PlanningScene, start: np.ndarray, goal: np.ndarray, q_hand: np.ndarray,
                 deadline: float, rng: np.random.Generator, request: _Request) -> tuple[np.ndarray, str]:
        cfg, ck = self.config, self.checker
        path, planner = None, request.planner
        if request.planner == "prm":
            path = self._roadmap_for(request.seed).query(start, goal, q_hand, scene, deadline)
        if path is None and (request.planner == "rrtconnect" or cfg.prm_fallback_rrtconnect):
            planner = "rrtconnect"
            path = plan_rrtconnect(ck, start, goal, q_hand, scene.full, cfg.resolution,
                                   deadline - time.monotonic(), request.seed)
            if path is not None:
                path = self._repair(path, q_hand, scene)
        if path is None:
            if time.monotonic() >= deadline:
                raise _Failure("timeout", "no transit path within the candidate's time")
            raise _Failure("no_path", "no collision-free transit from the start to the pre-grasp")
        return self._shortcut(path, q_hand, scene, rng), planner

    def _repair(self, path: np.ndarray, q_hand: np.ndarray, scene: PlanningScene) -> np.ndarray | None:
        """RRTConnect's pieces re-checked with the weighted-L1 resolution; None if one fails."""
        motion = self._motion(_Zone(scene.full, scene.full, 0.0))
        full = [np.concatenate((q, q_hand)) for q in path]
        return path if all(motion(a, b) for a, b in zip(full[:-1], full[1:])) else None

    def _shortcut(self, path: np.ndarray, q_hand: np.ndarray, scene: PlanningScene,
                  rng: np.random.Generator) -> np.ndarray:
        """Random shortcutting: join two random waypoints directly when that motion is valid. A pair found
        invalid is not tried again; the start-goal pair was tried by the roadmap's query."""
        motion = self._motion(_Zone(scene.full, scene.full, 0.0))
        P = [np.asarray(q) for q in path]
        failed: set[bytes] = {np.concatenate((P[0], P[-1])).tobytes()}
        for _ in range(self.config.shortcut_iterations):
            if len(P) < 3:
                break
            i, j = sorted(rng.choice(len(P), 2, replace=False))
            if j - i < 2:
                continue
            key = np.concatenate((P[i], P[j])).tobytes()
            if key in failed:
                continue
            if motion(np.concatenate((P[i], q_hand)), np.concatenate((P[j], q_hand))):
                P = P[:i + 1] + P[j:]
            else:
                failed.add(key)
        return np.stack(P)


def plan_grasp(
    model: RobotModel,
    scene: PlanningScene | Obstacle,
    start_q: np.ndarray,
    candidates: Sequence[Candidate],
    config: PlanningConfig = PlanningConfig(),
    *,
    velocity_limits: Sequence[float],
    acceleration_limits: Sequence[float],
    planner: GraspPlanner | None = None,
) -> PlanResult:
    """Plan a grasp motion to the best reachable candidate (see ``GraspPlanner.plan``).

    Pass a kept ``planner`` to reuse its roadmap across requests (it must be for this model); without one a
    fresh planner (and roadmap) is made.
    """
    if planner is None:
        planner = GraspPlanner(model, velocity_limits, acceleration_limits, config)
    elif planner.model is not model:
        raise PlanningError("the planner given was made for another robot model")
    return planner.plan(scene, start_q, candidates)
