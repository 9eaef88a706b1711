"""Planning configuration.

Defaults: a probabilistic roadmap with fall-back down the ranking (seed 000 section 3.2: "If such a path cannot be
found, the next best configuration is chosen as the goal, and so on until a plan is found"); RRTConnect, the
bidirectional RRT of seed 002, as the option. Pre-grasp 10 cm back along out, 1 cm approach steps and a 15 cm
lift are the brief's numbers (DESIGN.md "a trial": the object is lifted 15 cm).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from stairgrasp.services.planning.errors import PlanningError
from stairgrasp.services.validation import require_at_least, require_non_negative, require_positive

__all__ = ["PlannerName", "PlanningConfig"]

PlannerName = Literal["prm", "rrtconnect"]


@dataclass(frozen=True)
class PlanningConfig:
    """How a grasp motion is planned.

    Attributes:
        planner: ``"prm"`` (a lazy roadmap kept across requests, the default) or ``"rrtconnect"`` (OMPL); a
            request may name another (``GraspPlanner.plan(..., planner=...)``).
        candidate_time: time allowed per candidate [s] (IK chains + transit planning).
        total_time: time allowed for the whole request over all candidates tried [s]; a request may give
            its own budget (``GraspPlanner.plan(..., time_budget=...)``).
        roadmap_size: roadmap vertices (uniform samples in the joint limits).
        roadmap_neighbours: k of the k-nearest-neighbour roadmap graph.
        prm_fallback_rrtconnect: when the roadmap has no valid path, try RRTConnect in the candidate's time left.
        fingertips_on_support: with the request's support plane (``PlanRequest.plane``), the distal finger links
            are checked in the approach's contact zone and the lift against the scene without the target and
            without the plane's points (``PlanningScene.on_support``): near the grasp the fingertips may rest on
            the table, as search's landing preshapes of seed 002's planners put them (``SearchConfig.
            fingertips_land``; without it the planner refused every one of them at the approach). How deep they
            go is search's to bound, at the close pose, where the approach ends and the lift starts.
        support_band: the plane's points are those labelled -1 (support or none) at most this far above it [m]
            (search's ``support_band``).
        preshape_at_pregrasp: when the hand cannot take the candidate's preshape at the start (at the WAM's home
            the balanced spread's finger 1 strikes the upper arm, so every balanced candidate fails there with
            ``preshape_collision``), keep the start's hand through the transit and pre-shape in place at the
            pre-grasp instead (docs/architecture.md "Where the hand pre-shapes"). Off by default: measured
            2026-12-25 (seed 0), it lets the ranking's balanced picks through and they hold less often than the
            power ones the fall-back took: ``bench single`` 62% against 65% (coil of wire 20% against 60%),
            ``bench orthogonal`` 59% / 58% against 64% / 60% (the phone 0 of 10 against 10 of 10) -- the
            selection model over-rates the balanced spread on low objects (docs/results.md).
        resolution: motion-check step: the bound on any robot point's travel between two checked states [m]
            (the weighted-L1 joint metric, see ``checker``; 2 cm keeps the WAM's palm steps under 1 cm).
        pregrasp_distance: pre-grasp palm distance back along out from the grasp [m].
        approach_step: Cartesian step of the approach and lift IK chains [m].
        lift_height: palm travel straight up after the grasp [m].
        contact_margin: the approach's contact zone is where the palm is within the fingers' reach along out
            (at the candidate's opening) plus this of the grasp; there the fingers are checked against the scene
            without the target's points, the palm against all of it, both backed off ``hand_standoff`` [m].
        hand_standoff: hand back-off along -out in the contact zone and the lift [m]; None = search's contact
            margin (``robot_model.candidate.CONTACT_MARGIN``, 1 cm), so a candidate search kept passes at its
            close pose. Pass ``SearchResult.contact_margin`` to match a search made with other settings.
        merge_tolerance: approach/lift IK nodes are merged into one joint-space line while every node lies
            within this weighted-L1 distance of it [m].
        max_ik_jump: largest joint change between successive approach/lift IK nodes [rad].
        shortcut_iterations: random shortcut attempts on the transit path.
        hand_velocity_limit, hand_acceleration_limit: for the hand's pre-shape and close [rad/s, rad/s^2]
            (chosen: the BH8 closes 140 deg in about 1 s).
        sample_dt: the trajectory's sample period [s].
        octree_resolution: leaf size of the scene octrees built from points [m].
        seed: seed of the roadmap samples, shortcutting and OMPL; a request may give its own
            (``GraspPlanner.plan(..., seed=...)``; the kept roadmap is sampled with the seed of its first use).
    """

    planner: PlannerName = "prm"
    candidate_time: float = 1.0
    total_time: float = 5.0
    roadmap_size: int = 400
    roadmap_neighbours: int = 10
    prm_fallback_rrtconnect: bool = True
    preshape_at_pregrasp: bool = False
    fingertips_on_support: bool = True
    support_band: float = 0.015
    resolution: float = 0.02
    pregrasp_distance: float = 0.10
    approach_step: float = 0.01
    lift_height: float = 0.15
    contact_margin: float = 0.02
    hand_standoff: float | None = None
    merge_tolerance: float = 0.003
    max_ik_jump: float = 0.25
    shortcut_iterations: int = 40
    hand_velocity_limit: float = 2.0
    hand_acceleration_limit: float = 8.0
    sample_dt: float = 0.01
    octree_resolution: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        if self.planner not in ("prm", "rrtconnect"):
            raise PlanningError(f"planner must be 'prm' or 'rrtconnect', got {self.planner!r}")
        require_positive(self, ("candidate_time", "total_time", "resolution", "approach_step", "merge_tolerance",
                                "max_ik_jump", "hand_velocity_limit", "hand_acceleration_limit", "sample_dt",
                                "octree_resolution"), PlanningError)
        if self.hand_standoff is not None:
            require_non_negative(self, ("hand_standoff",), PlanningError)
        require_non_negative(self, ("pregrasp_distance", "lift_height", "contact_margin", "shortcut_iterations",
                                    "support_band"),
                             PlanningError)
        require_at_least(self, ("roadmap_size",), 2, PlanningError)
        require_at_least(self, ("roadmap_neighbours",), 1, PlanningError)
