"""Grasp search: candidates -- feasible arm + hand configurations -- and the funnel that made them.

Two kinds of strategy, one funnel: ``expand`` turns 3-D grasp points into candidates over wrist directions,
rolls, spreads and openings (seed 000 chapter 4); ``propose`` runs seed 002's orthogonal or componentwise
planner on the target's points and configures its palm poses (``configure_poses``). The candidate type is
``stairgrasp.services.robot_model.candidate.Candidate``, shared with selection and planning.

Pure core: numpy in, numpy out; no Zenoh, pydantic or Rerun.
"""

from stairgrasp.services.search.componentwise import (Component, ComponentwiseConfig, LineModel, best_component,
                                                      componentwise_grasps, line_models)
from stairgrasp.services.search.config import Mode, SearchConfig, SearchConstraints
from stairgrasp.services.search.directions import approach_direction, azimuth, yaw_pitch
from stairgrasp.services.search.errors import SearchError
from stairgrasp.services.search.expand import expand
from stairgrasp.services.search.orthogonal import (OrthogonalConfig, PalmTarget, PrincipalAxes, orthogonal_grasps,
                                                   principal_axes, slide_targets, stack_poses)
from stairgrasp.services.search.pose import configure_poses
from stairgrasp.services.search.propose import PROPOSAL_STRATEGIES, Proposal, ProposalStrategy, propose
from stairgrasp.services.search.result import SearchResult
from stairgrasp.services.search.spectral import SpectralConfig, SpectralResult, self_tuning_spectral
from stairgrasp.services.search.support import FingertipSupport, below_support, fingertip_support

__all__ = [
    "PROPOSAL_STRATEGIES",
    "Component",
    "ComponentwiseConfig",
    "FingertipSupport",
    "LineModel",
    "Mode",
    "OrthogonalConfig",
    "PalmTarget",
    "PrincipalAxes",
    "Proposal",
    "ProposalStrategy",
    "SearchConfig",
    "SearchConstraints",
    "SearchError",
    "SearchResult",
    "SpectralConfig",
    "SpectralResult",
    "approach_direction",
    "azimuth",
    "below_support",
    "best_component",
    "componentwise_grasps",
    "configure_poses",
    "expand",
    "fingertip_support",
    "line_models",
    "orthogonal_grasps",
    "principal_axes",
    "slide_targets",
    "propose",
    "self_tuning_spectral",
    "stack_poses",
    "yaw_pitch",
]
