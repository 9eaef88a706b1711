"""Grasp candidates: one feasible arm + hand configuration, and the funnel that says how a batch was made.

The internal counterpart of the wire ``Candidates`` message, shared by the services that make candidates
(search), score them (selection) and plan to them (planning); ``stairgrasp.services.convert`` converts between
the two at the services' edge. ``hand_standoff`` is the rule every hand-against-scene check of a grasp uses,
so that a candidate search kept also passes planning's checks at its grasp.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["SURFACE_MARGIN", "Candidate", "Funnel", "hand_standoff"]

# one 1 cm octree cell and half a cell (docs/architecture.md "The palm rests on the surface it grasps") [m]
SURFACE_MARGIN = 0.015


def hand_standoff(front_extent: float, surface_margin: float = SURFACE_MARGIN) -> float:
    """How far the hand is backed off along -out for its obstacle checks [m]: the palm side's reach in front
    of the palm site (``RobotModel.hand_front_extent``, clipped at 0) plus ``surface_margin`` [m]."""
    return max(0.0, front_extent) + surface_margin


@dataclass(frozen=True)
class Candidate:
    """One feasible grasp configuration.

    Attributes:
        q_arm: (n_arm,) [rad], read-only.  q_hand: (n_hand,) hand joint values, read-only.
        T_world_palm: (4, 4) palm pose, read-only.
        spread: spread name.  opening: 0 open .. 1 closed.
        point_index: index of the source grasp point (or palm target) in the request.
    """

    q_arm: np.ndarray
    q_hand: np.ndarray
    T_world_palm: np.ndarray
    spread: str
    opening: float
    point_index: int

    def __post_init__(self) -> None:
        for a in (self.q_arm, self.q_hand, self.T_world_palm):
            a.setflags(write=False)

    @property
    def q(self) -> np.ndarray:
        """(n_arm + n_hand,) arm then hand joints [rad]: the configuration vector's order."""
        return np.concatenate((self.q_arm, self.q_hand))


@dataclass(frozen=True)
class Funnel:
    """Counts by stage and reason, and milliseconds per stage.

    Units counted: ``targets``, ``outside_workspace``, ``other_segment`` per grasp point; ``directions``,
    ``outside_approach_cone``, ``ik_failed`` per (point, direction) -- one direction per point in naive/roll;
    ``arm_configs``, ``out_of_limits``, ``arm_in_collision`` per (point, direction, roll) (``ik_failed`` also
    counts a roll whose locked-roll re-solve failed, on arms where the roll moves the palm);
    ``no_free_opening`` and ``kept`` per (point, direction, roll, spread). ``ms_*``: wall time per stage.
    """

    targets: int = 0
    outside_workspace: int = 0
    other_segment: int = 0
    directions: int = 0
    outside_approach_cone: int = 0
    ik_failed: int = 0
    arm_configs: int = 0
    out_of_limits: int = 0
    arm_in_collision: int = 0
    no_free_opening: int = 0
    kept: int = 0
    ms_ik: float = 0.0
    ms_arm_collision: float = 0.0
    ms_hand_collision: float = 0.0
    ms_total: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
