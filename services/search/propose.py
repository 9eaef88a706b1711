"""Seed 002's proposals as search strategies: palm poses from the target's points, made into candidates through
search's funnel.

- ``orthogonal`` (seed 002 section II, ``orthogonal.py``): palm poses from the principal axes of the target's
  points, in order of preference;
- ``componentwise`` (section III, ``componentwise.py``): the orthogonal planner on the best line-like
  subcomponent of the points (RANSAC line models cleaned by self-tuning spectral clustering, ``spectral.py``).

The poses then go through ``configure_poses`` (IK, the wrist roll onto the closing axis, the arm check, the
smallest collision-free opening per spread), so a proposal's candidates are feasible by the same rules as
``expand``'s and come in the strategy's order of preference. A target without a feasible configuration that
comes before the first one with one is slid along its hand Y axis (``orthogonal.slide_targets``); its slid
versions follow it in the list (every one tried, as the funnel counts them), the first target whose slides give
candidates ending the sliding. Seeded and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModel
from stairgrasp.services.robot_model.candidate import Candidate, Funnel
from stairgrasp.services.robot_model.hand_geometry import HandGeometry

from .componentwise import Component, ComponentwiseConfig, componentwise_grasps
from .config import SearchConfig
from .errors import SearchError
from .orthogonal import (OrthogonalConfig, PalmTarget, complete_to_support, orthogonal_grasps, slide_targets,
                         stack_poses)
from .pose import configure_poses
from .result import SearchResult
from .support import FingertipSupport

__all__ = ["PROPOSAL_STRATEGIES", "Proposal", "ProposalStrategy", "propose"]

ProposalStrategy = Literal["orthogonal", "componentwise"]
PROPOSAL_STRATEGIES: tuple[str, ...] = ("orthogonal", "componentwise")


@dataclass(frozen=True)
class Proposal:
    """What a strategy proposed.

    Attributes:
        targets: the palm targets, in the strategy's order of preference.
        component: the subcomponent the componentwise strategy planned on (None for orthogonal).
        result: the candidates (``point_index`` = the index of the candidate's target) and the funnel.
    """

    targets: tuple[PalmTarget, ...]
    component: Component | None
    result: SearchResult

    @property
    def poses(self) -> np.ndarray:
        """(P, 4, 4) the targets' palm poses, in order."""
        return stack_poses(list(self.targets))


def propose(points_world: np.ndarray, obstacle: Obstacle, model: RobotModel, strategy: ProposalStrategy,
            config: SearchConfig = SearchConfig(), seed: int = 0,
            orthogonal: OrthogonalConfig = OrthogonalConfig(),
            componentwise: ComponentwiseConfig = ComponentwiseConfig(),
            support: tuple[np.ndarray, float] | None = None,
            fingertips: FingertipSupport | None = None) -> Proposal:
    """Candidates proposed by a seed 002 strategy for one object.

    Args:
        points_world: (N, 3) the target object's points [m].
        obstacle: the whole scene (a coal octree of the cloud), or None.
        model: robot model (not thread-safe: one per worker).
        strategy: ``"orthogonal"`` or ``"componentwise"``.
        config: search settings for ``configure_poses`` (IK, hand standoff).
        seed: the componentwise strategy's random subsets and spectral subsample.
        orthogonal: the orthogonal planner's settings, which both strategies end in; its
            ``base_position_world`` is set from the robot's base (``componentwise.orthogonal`` is replaced).
        componentwise: the componentwise strategy's settings.
        support: the support plane (unit normal (3,), offset [m]) the planners complete the points down to
            (``OrthogonalConfig.column_layers``), or None.
        fingertips: the support plane the distal links may rest on in ``configure_poses`` (``search.support``),
            or None.

    Raises:
        SearchError: the strategy is unknown, or its planner cannot plan on these points (too few, not finite).
    """
    if strategy not in PROPOSAL_STRATEGIES:
        raise SearchError(f"strategy must be one of {PROPOSAL_STRATEGIES}, got {strategy!r}")
    geom = HandGeometry.from_hand(model.hand)
    ortho = replace(orthogonal, base_position_world=tuple(map(float, model.T_world_base[:3, 3])))
    component: Component | None = None
    if strategy == "orthogonal":
        targets = orthogonal_grasps(points_world, geom, ortho, support)
    else:
        component, targets = componentwise_grasps(points_world, geom, replace(componentwise, orthogonal=ortho),
                                                  seed=seed, support=support)
    result = configure_poses(stack_poses(targets), obstacle, model, config, object_points=points_world,
                             support=fingertips)
    if ortho.slide_steps:
        planned_on = points_world if component is None else component.points
        targets, result = _with_slides(targets, result, planned_on, obstacle, model, config, ortho, support,
                                       points_world, fingertips)
    return Proposal(targets=tuple(targets), component=component, result=result)


def _with_slides(targets: list[PalmTarget], result: SearchResult, planned_on: np.ndarray, obstacle: Obstacle,
                 model: RobotModel, config: SearchConfig, ortho: OrthogonalConfig,
                 support: tuple[np.ndarray, float] | None, object_points: np.ndarray,
                 fingertips: FingertipSupport | None) -> tuple[list[PalmTarget], SearchResult]:
    """The targets with the slid versions of those without candidates before the first with some (module
    docstring), and the result with the candidates re-indexed onto the new list; the funnel counts both passes."""
    feasible = {c.point_index for c in result.candidates}
    first = min(feasible) if feasible else len(targets)
    if first == 0:  # the seed's first target fits: nothing to slide
        return targets, result
    completed = complete_to_support(planned_on, support, ortho.column_cell, ortho.column_layers)  # once for all
    out: list[PalmTarget] = []
    index: dict[int, int] = {}
    extra: list[Candidate] = []
    funnel = result.funnel
    found = False
    for i, t in enumerate(targets):
        index[i] = len(out)
        out.append(t)
        if i >= first or found:
            continue
        slid = slide_targets(completed, t, ortho)
        if not slid:
            continue
        more = configure_poses(stack_poses(slid), obstacle, model, config, object_points=object_points,
                               support=fingertips)
        funnel = _add(funnel, more.funnel)
        base = len(out)
        out.extend(slid)  # every target tried is listed, as the funnel counts it
        extra.extend(replace(c, point_index=base + c.point_index) for c in more.candidates)
        found = bool(more.candidates)
    cands = tuple(replace(c, point_index=index[c.point_index]) for c in result.candidates)
    merged = tuple(sorted(extra + list(cands), key=lambda c: c.point_index))
    return out, replace(result, candidates=merged, funnel=funnel)


def _add(a: Funnel, b: Funnel) -> Funnel:
    """Two funnels' counts and times summed."""
    return replace(a, **{f.name: getattr(a, f.name) + getattr(b, f.name) for f in fields(a)})
