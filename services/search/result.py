"""Search results: candidates (feasible by construction), the funnel, and the standoff the checks used."""

from __future__ import annotations

from dataclasses import dataclass

from stairgrasp.services.robot_model.candidate import Candidate, Funnel

__all__ = ["SearchResult"]


@dataclass(frozen=True)
class SearchResult:
    """Candidates, the funnel, and the standoff [m] the hand checks used (see ``SearchConfig``)."""

    candidates: tuple[Candidate, ...]
    funnel: Funnel
    hand_standoff: float
