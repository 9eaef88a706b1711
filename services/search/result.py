"""Search results: candidates (feasible by construction), the funnel, and the contact margin the checks used."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from stairgrasp.services.robot_model.candidate import Candidate, Funnel

__all__ = ["SearchResult"]


@dataclass(frozen=True)
class SearchResult:
    """Candidates (a ``CandidateBatch`` from ``expand``, a tuple from the other strategies), the funnel, and the
    back-off along -out [m] the hand checks at the close pose used (``SearchConfig.contact_margin``)."""

    candidates: Sequence[Candidate]
    funnel: Funnel
    contact_margin: float
