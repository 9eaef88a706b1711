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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["CONTACT_MARGIN", "STANDOFF_GAPS", "Candidate", "CandidateBatch", "Funnel", "standoff_grid"]

# the hand's checks at its close pose are made backed off this far along -out: one 1 cm octree cell, so that a
# hand resting on the cloud's surface is not counted inside the cell that holds the surface point [m]
CONTACT_MARGIN = 0.01

# the searched gaps between the palm side (palm, knuckles) and the surface at the close pose [m]: touching,
# 1.5, 2.5 and 3.5 cm back (docs/architecture.md "The standoff is searched": no single standoff fits every
# object; 2.5 cm since the fifth session: an open hand straddling a wide slab needs its fingertips below the top
# yet clear of the edges, bench single 38% -> 40% held)
STANDOFF_GAPS = (0.0, 0.015, 0.025, 0.035)


# the finger reach the gaps are made for: the BarrettHand's fingers (seed 001: "about 10 cm")
GAP_REFERENCE_REACH = 0.10


def standoff_grid(front_extent: float, gaps: tuple[float, ...] = STANDOFF_GAPS,
                  finger_reach: float | None = None) -> np.ndarray:
    """The searched standoffs [m] (G,): palm site to surface along out, for a hand whose palm side reaches
    ``front_extent`` [m] in front of the palm site (``RobotModel.hand_front_extent``, clipped at 0), one per
    gap between the palm side and the surface. For a hand whose fingertips reach less than
    ``GAP_REFERENCE_REACH`` out of the palm (``finger_reach`` [m], the most over its openings), the gaps shrink
    in proportion, so its fingers still reach past the surface by the same share of their length (STAIR 1's
    4 cm plates: 0, 6, 10, 14 mm); the BarrettHand's are the gaps as given."""
    g = np.asarray(gaps, dtype=np.float64)
    if finger_reach is not None and 0.0 < finger_reach < GAP_REFERENCE_REACH:
        g = g * (float(finger_reach) / GAP_REFERENCE_REACH)
    return max(0.0, float(front_extent)) + g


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


def _rows(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` as (n, k) float64 (k from its last axis; an empty batch may come as a flat empty array)."""
    a = np.asarray(a, dtype=np.float64)
    return a.reshape(n, a.shape[-1] if a.ndim == 2 else (a.size // n if n else 0))


class CandidateBatch(Sequence[Candidate]):
    """Candidates held as one array per field (row i is candidate i): what search makes and the wire carries.
    A read-only sequence of ``Candidate``; a row becomes a ``Candidate`` only when it is read, so a batch of
    thousands costs no per-candidate objects on its way to the wire or through a planner that reads its first
    few.

    Args:
        q_arm: (N, n_arm) [rad].  q_hand: (N, n_hand).  T_world_palm: (N, 4, 4).
        spreads: the spread names; ``spread`` (N,) indexes them.
        opening: (N,).  point_index: (N,).  standoff: (N,) [m], finite and >= 0.
    """

    __slots__ = ("q_arm", "q_hand", "T_world_palm", "spreads", "spread", "opening", "point_index", "standoff")

    def __init__(self, q_arm: np.ndarray, q_hand: np.ndarray, T_world_palm: np.ndarray, spreads: Sequence[str],
                 spread: np.ndarray, opening: np.ndarray, point_index: np.ndarray, standoff: np.ndarray) -> None:
        n = len(opening)
        self.q_arm, self.q_hand = _rows(q_arm, n), _rows(q_hand, n)
        self.T_world_palm = np.asarray(T_world_palm, dtype=np.float64).reshape(n, 4, 4)
        self.spreads = tuple(spreads)
        self.spread = np.asarray(spread, dtype=np.int64).reshape(n)
        self.opening = np.asarray(opening, dtype=np.float64).reshape(n)
        self.point_index = np.asarray(point_index, dtype=np.int64).reshape(n)
        self.standoff = np.asarray(standoff, dtype=np.float64).reshape(n)
        if not np.all(np.isfinite(self.standoff) & (self.standoff >= 0.0)):
            raise ValueError("standoffs must be finite lengths >= 0 m")
        if n and (self.spread.min() < 0 or self.spread.max() >= len(self.spreads)):
            raise ValueError(f"spread indices must index the {len(self.spreads)} spreads")
        for a in (self.q_arm, self.q_hand, self.T_world_palm, self.spread, self.opening, self.point_index,
                  self.standoff):
            a.setflags(write=False)

    @classmethod
    def of(cls, candidates: Sequence[Candidate], spreads: Sequence[str]) -> "CandidateBatch":
        """The batch of these candidates (a batch is returned as it is)."""
        if isinstance(candidates, CandidateBatch):
            return candidates
        n = len(candidates)
        spreads = tuple(spreads)
        return cls(np.array([c.q_arm for c in candidates]), np.array([c.q_hand for c in candidates]),
                   np.array([c.T_world_palm for c in candidates]).reshape(n, 4, 4), spreads,
                   np.array([spreads.index(c.spread) for c in candidates], np.int64),
                   np.array([c.opening for c in candidates], np.float64),
                   np.array([c.point_index for c in candidates], np.int64),
                   np.array([c.standoff for c in candidates], np.float64))

    def __len__(self) -> int:
        return len(self.opening)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        i = range(len(self))[i]  # negative indices, IndexError
        return Candidate(q_arm=self.q_arm[i], q_hand=self.q_hand[i], T_world_palm=self.T_world_palm[i],
                         spread=self.spreads[int(self.spread[i])], opening=float(self.opening[i]),
                         point_index=int(self.point_index[i]), standoff=float(self.standoff[i]))

    def __iter__(self) -> Iterator[Candidate]:
        return (self[i] for i in range(len(self)))

    def q(self) -> np.ndarray:
        """(N, n_arm + n_hand) arm then hand joints."""
        return np.hstack((self.q_arm, self.q_hand))


@dataclass(frozen=True)
class Funnel:
    """Counts by stage and reason, and milliseconds per stage.

    Units counted: ``targets``, ``outside_workspace``, ``other_segment`` per grasp point; ``directions``,
    ``outside_approach_cone`` per (point, direction) -- one direction per point in naive/roll; ``standoffs``
    (palm poses: in-cone directions x the standoff grid), ``unreachable_direction`` (an out direction the arm
    cannot take at any joint values: a 5-joint arm's closed-form IK, whose out must lie in the arm's plane) and
    ``ik_failed`` (the rest IK did not solve) per (point, direction, standoff);
    ``arm_configs``, ``out_of_limits``, ``arm_in_collision`` per (point, direction, standoff, roll)
    (``ik_failed`` also counts a roll whose locked-roll re-solve failed, on arms where the roll moves the
    palm); ``palm_side_collision`` (the palm or a knuckle hits the scene at the close pose: judged first),
    ``too_wide`` (no opening's fingertips clear the object across the closing direction),
    ``no_free_opening`` and ``kept`` per (point, direction, standoff, roll, spread). A configuration is counted
    at the first check that rejects it, in the order checked: with a scene grid the palm's roll core
    (``search.openings.palm_core_hits``: the palm side hits at every roll, counted ``palm_side_collision`` for
    each spread) comes before the arm, so the split between ``arm_in_collision`` and ``palm_side_collision``
    depends on the route while ``palm_side_collision + len(spreads) * arm_in_collision`` and the candidates do
    not. ``ms_*``: wall time per stage.
    """

    targets: int = 0
    outside_workspace: int = 0
    other_segment: int = 0
    directions: int = 0
    outside_approach_cone: int = 0
    standoffs: int = 0
    unreachable_direction: int = 0
    ik_failed: int = 0
    arm_configs: int = 0
    out_of_limits: int = 0
    arm_in_collision: int = 0
    palm_side_collision: int = 0
    too_wide: int = 0
    no_free_opening: int = 0
    kept: int = 0
    ms_ik: float = 0.0
    ms_arm_collision: float = 0.0
    ms_hand_collision: float = 0.0
    ms_total: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def route_counts(self, n_spreads: int) -> dict[str, float]:
        """The counts that do not depend on the route the checks took (with or without a scene grid): the
        ``ms_*`` times left out, ``arm_in_collision`` and ``palm_side_collision`` as one count per
        (configuration, spread), ``palm_side_or_arm``."""
        d = {k: v for k, v in self.as_dict().items() if not k.startswith("ms_")}
        d["palm_side_or_arm"] = d.pop("palm_side_collision") + n_spreads * d.pop("arm_in_collision")
        return d
