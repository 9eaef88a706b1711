"""Grasp candidates: one feasible arm + hand configuration, and the funnel that says how a batch was made.

The internal counterpart of the wire ``Candidates`` message, shared by the services that make candidates
(search), score them (selection) and plan to them (planning); ``stairgrasp.services.convert`` converts between
the two at the services' edge.

The grasp contract (docs/architecture.md "The grasp contract"): ``T_world_palm`` is the palm pose at which the
hand closes, ``standoff`` included: the palm site lies ``standoff`` [m] back along -out from the grasp point
(comparative search) or from the object's extent along out (seed 002's palmar distance). That one pose is what
search checks, planning plans to and an adapter executes. Every hand-against-scene check at (and near) the
close pose backs the hand off by the same small ``CONTACT_MARGIN`` (the octree's 1 cm cells: a hand touching
the surface must not count as inside it), and nothing more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["CONTACT_MARGIN", "STANDOFF_GAPS", "Candidate", "Funnel", "standoff_grid"]

# the hand's checks at its close pose are made backed off this far along -out: one 1 cm octree cell, so that a
# hand resting on the cloud's surface is not counted inside the cell that holds the surface point [m]
CONTACT_MARGIN = 0.01

# the searched gaps between the palm side (palm, knuckles) and the surface at the close pose [m]: touching,
# 1.5, 2.5 and 3.5 cm back (docs/architecture.md "The standoff is searched": no single standoff fits every
# object; 2.5 cm since the fifth session: an open hand straddling a wide slab needs its fingertips below the top
# yet clear of the edges, bench single 38% -> 40% held)
STANDOFF_GAPS = (0.0, 0.015, 0.025, 0.035)


def standoff_grid(front_extent: float, gaps: tuple[float, ...] = STANDOFF_GAPS) -> np.ndarray:
    """The searched standoffs [m] (G,): palm site to surface along out, for a hand whose palm side reaches
    ``front_extent`` [m] in front of the palm site (``RobotModel.hand_front_extent``, clipped at 0), one per
    gap between the palm side and the surface."""
    return max(0.0, float(front_extent)) + np.asarray(gaps, dtype=np.float64)


@dataclass(frozen=True)
class Candidate:
    """One feasible grasp configuration.

    Attributes:
        q_arm: (n_arm,) [rad], read-only.  q_hand: (n_hand,) hand joint values, read-only.
        T_world_palm: (4, 4) the palm pose at which the hand closes (the standoff included), read-only.
        spread: spread name.  opening: 0 open .. 1 closed.
        point_index: index of the source grasp point (or palm target) in the request.
        standoff: palm site to the grasp point (or the object's extent) along out [m], >= 0.
    """

    q_arm: np.ndarray
    q_hand: np.ndarray
    T_world_palm: np.ndarray
    spread: str
    opening: float
    point_index: int
    standoff: float = 0.0

    def __post_init__(self) -> None:
        for a in (self.q_arm, self.q_hand, self.T_world_palm):
            a.setflags(write=False)
        if not (math.isfinite(self.standoff) and self.standoff >= 0.0):
            raise ValueError(f"standoff must be a finite length >= 0 m, got {self.standoff}")

    @property
    def q(self) -> np.ndarray:
        """(n_arm + n_hand,) arm then hand joints [rad]: the configuration vector's order."""
        return np.concatenate((self.q_arm, self.q_hand))


@dataclass(frozen=True)
class Funnel:
    """Counts by stage and reason, and milliseconds per stage.

    Units counted: ``targets``, ``outside_workspace``, ``other_segment`` per grasp point; ``directions``,
    ``outside_approach_cone`` per (point, direction) -- one direction per point in naive/roll; ``standoffs``
    (palm poses: in-cone directions x the standoff grid) and ``ik_failed`` per (point, direction, standoff);
    ``arm_configs``, ``out_of_limits``, ``arm_in_collision`` per (point, direction, standoff, roll)
    (``ik_failed`` also counts a roll whose locked-roll re-solve failed, on arms where the roll moves the
    palm); ``too_wide`` (no opening's fingertips clear the object across the closing direction),
    ``no_free_opening`` and ``kept`` per (point, direction, standoff, roll, spread). ``ms_*``: wall time per
    stage.
    """

    targets: int = 0
    outside_workspace: int = 0
    other_segment: int = 0
    directions: int = 0
    outside_approach_cone: int = 0
    standoffs: int = 0
    ik_failed: int = 0
    arm_configs: int = 0
    out_of_limits: int = 0
    arm_in_collision: int = 0
    too_wide: int = 0
    no_free_opening: int = 0
    kept: int = 0
    ms_ik: float = 0.0
    ms_arm_collision: float = 0.0
    ms_hand_collision: float = 0.0
    ms_total: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
