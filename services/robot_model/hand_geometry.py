"""The few hand numbers selection's features and search's seed 002 proposals need, taken from a
:class:`~stairgrasp.services.robot_model.hand.HandModel`.

Palm frame (seed 000 section 5.2, DESIGN.md conventions): z = out (approach), x = horizontal (the closing
direction across the hand), y = vertical. "Extension" is the coordinate along out from the palm, "height" the
coordinate along vertical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stairgrasp.services.robot_model.hand import HandError, HandModel, Sphere
from stairgrasp.services.validation import require_positive

__all__ = ["HandGeometry"]


@dataclass(frozen=True)
class HandGeometry:
    """Frozen hand geometry for features and planners (errors are ``HandError``).

    Attributes:
        grasp_sphere: the grasp sphere on the out axis (BarrettHand: extension 5 cm, radius 5 cm).
        region_sphere: the local region on the out axis (BarrettHand: extension 10 cm, radius 10 cm: "10 cm about
            the hand tip", seed 001 section 2).
        fingertip_extension_open, fingertip_extension_closed: fingertip extension at opening 0 and 1 [m].
        hand_half_height: half the hand's extent along the palm's vertical axis [m]; a point is "strictly
            above/below the hand" when its height exceeds this (seed 001 section 3.1). Defaults to the grasp
            sphere radius, the hand's graspable half-width (seed 000 section 5.2).
    """

    grasp_sphere: Sphere
    region_sphere: Sphere
    fingertip_extension_open: float
    fingertip_extension_closed: float
    hand_half_height: float

    def __post_init__(self) -> None:
        require_positive(self, ("fingertip_extension_open", "fingertip_extension_closed", "hand_half_height"),
                         HandError)

    @classmethod
    def from_hand(cls, hand: HandModel, hand_half_height: float | None = None) -> "HandGeometry":
        """Take the spheres and fingertip extensions from a hand model."""
        return cls(
            grasp_sphere=hand.grasp_sphere,
            region_sphere=hand.region_sphere,
            fingertip_extension_open=float(hand.fingertip_extension_open),
            fingertip_extension_closed=float(hand.fingertip_extension_closed),
            hand_half_height=float(hand.grasp_sphere.radius if hand_half_height is None else hand_half_height),
        )

    def fingertip_extension(self, opening: np.ndarray | float) -> np.ndarray:
        """Fingertip extension [m] at openings in [0, 1] (0 = fully open); shape of ``opening``."""
        opening = np.asarray(opening, dtype=float)
        if not np.all((opening >= 0.0) & (opening <= 1.0)):
            raise HandError("openings must lie in [0, 1] (0 = fully open, 1 = closed)")
        a, b = self.fingertip_extension_open, self.fingertip_extension_closed
        return a + opening * (b - a)

    @property
    def grasp_inside_region(self) -> bool:
        """Whether the grasp sphere lies inside the region sphere (then one neighbour query serves both)."""
        g, r = self.grasp_sphere, self.region_sphere
        return abs(g.extension - r.extension) + g.radius <= r.radius + 1e-12
