"""Seed 002's proposals as search strategies: palm poses from the target's points, made into candidates through
search's funnel.

- ``orthogonal`` (seed 002 section II, ``orthogonal.py``): palm poses from the principal axes of the target's
  points, in order of preference;
- ``componentwise`` (section III, ``componentwise.py``): the orthogonal planner on the best line-like
  subcomponent of the points (RANSAC line models cleaned by self-tuning spectral clustering, ``spectral.py``).

The poses then go through ``configure_poses`` (IK, the wrist roll onto the closing axis, the arm check, the
smallest collision-free opening per spread), so a proposal's candidates are feasible by the same rules as
``expand``'s and come in the strategy's order of preference. Seeded and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModel
from stairgrasp.services.robot_model.hand_geometry import HandGeometry

from .componentwise import Component, ComponentwiseConfig, componentwise_grasps
from .config import SearchConfig
from .errors import SearchError
from .orthogonal import OrthogonalConfig, PalmTarget, orthogonal_grasps, stack_poses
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
    return Proposal(targets=tuple(targets), component=component, result=result)
