"""The hand model: the small, data-only interface every hand implements.

A hand is described entirely by numbers so that it can travel on the wire inside a ``RobotDescription`` and
the services stay robot-agnostic. Each hand joint is a linear map of the spread value and the opening::

    q_j = spread_gain_j * spread + q_open_j + opening * (q_closed_j - q_open_j)

opening 0 = fully open, 1 = fully closed (seed 000 section 4.3). Coupled joints (the BarrettHand's outer
links at 1/3 of the inner) are expressed through their ``q_closed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["HandError", "HandModel", "Sphere"]


class HandError(ValueError):
    """A hand model or a request of it is malformed."""


@dataclass(frozen=True)
class Sphere:
    """A sphere on the palm's out axis: centre at ``extension`` metres from the palm, radius in metres."""

    extension: float
    radius: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.extension) and np.isfinite(self.radius) and self.radius > 0):
            raise HandError(f"sphere needs a finite extension and a positive radius, got {self}")


@dataclass(frozen=True)
class HandModel:
    """A hand described by data.

    Attributes:
        name: hand name, e.g. ``"barretthand_bh8_280"``.
        joint_names: the hand's joints in the MJCF, in order.
        spreads: spread name -> spread value [rad for the BarrettHand, m for a gripper with no spread: 0].
            Search tries them in this order.
        spread_gain: per joint, the coefficient on the spread value.
        q_open, q_closed: per joint, the value at opening 0 and at opening 1 [rad or m].
        fingertip_extension_open, fingertip_extension_closed: distance along out from the palm to the
            fingertips at opening 0 and 1 [m]; linear in between unless ``extension_table`` is given.
        extension_table: optional (opening, extension [m]) samples, interpolated linearly; for hands whose
            reach is not monotonic in the opening (the BarrettHand's fingers open flat: reach peaks mid-way).
        grasp_sphere, region_sphere: seed 000 section 5.2 spheres, scaled to this hand.
        opening_steps: the openings search tries, closed first (seed 000 section 4.3: 1.0 .. 0.0 by 0.1).
        palm_site, flange_site: MJCF site names of the palm frame and the arm flange.
    """

    name: str
    joint_names: tuple[str, ...]
    spreads: tuple[tuple[str, float], ...]
    spread_gain: tuple[float, ...]
    q_open: tuple[float, ...]
    q_closed: tuple[float, ...]
    fingertip_extension_open: float
    fingertip_extension_closed: float
    grasp_sphere: Sphere
    region_sphere: Sphere
    opening_steps: tuple[float, ...] = field(default=tuple(round(1.0 - 0.1 * i, 10) for i in range(11)))
    palm_site: str = "palm"
    flange_site: str = "flange"
    extension_table: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if n == 0:
            raise HandError("a hand needs at least one joint")
        for label in ("spread_gain", "q_open", "q_closed"):
            if len(getattr(self, label)) != n:
                raise HandError(f"{label} has {len(getattr(self, label))} entries, hand has {n} joints")
        if not self.spreads:
            raise HandError("a hand needs at least one spread")
        if len({s for s, _ in self.spreads}) != len(self.spreads):
            raise HandError("spread names must be unique")
        if not all(0.0 <= o <= 1.0 for o in self.opening_steps) or not self.opening_steps:
            raise HandError("opening steps must lie in [0, 1]")
        if self.extension_table and (len(self.extension_table) < 2 or not all(
                0.0 <= o <= 1.0 and 0.0 <= e < 1.0 for o, e in self.extension_table)):
            raise HandError("extension_table needs >= 2 (opening in [0, 1], extension in [0, 1) m) samples")

    @property
    def spread_names(self) -> tuple[str, ...]:
        return tuple(s for s, _ in self.spreads)

    def spread_value(self, spread: str) -> float:
        for name, value in self.spreads:
            if name == spread:
                return value
        raise HandError(f"unknown spread {spread!r}; this hand has {self.spread_names}")

    def joint_values(self, spread: str, opening: float) -> np.ndarray:
        """Hand joint values for a named spread and an opening in [0, 1]. Shape (len(joint_names),)."""
        if not 0.0 <= opening <= 1.0:
            raise HandError(f"opening must be in [0, 1], got {opening}")
        s = self.spread_value(spread)
        q_open = np.asarray(self.q_open)
        return np.asarray(self.spread_gain) * s + q_open + opening * (np.asarray(self.q_closed) - q_open)

    def fingertip_extension(self, opening: float) -> float:
        """Distance along out from the palm to the fingertips at this opening [m]."""
        if not 0.0 <= opening <= 1.0:
            raise HandError(f"opening must be in [0, 1], got {opening}")
        if self.extension_table:
            table = sorted(self.extension_table)
            return float(np.interp(opening, [o for o, _ in table], [e for _, e in table]))
        a, b = self.fingertip_extension_open, self.fingertip_extension_closed
        return a + opening * (b - a)

    @property
    def max_fingertip_extension(self) -> float:
        """The greatest reach of the fingertips over all openings [m]."""
        if self.extension_table:
            return max(e for _, e in self.extension_table)
        return max(self.fingertip_extension_open, self.fingertip_extension_closed)

    def to_dict(self) -> dict:
        """Plain data for the wire (``protocol.HandSpec``)."""
        return {
            "name": self.name,
            "joint_names": list(self.joint_names),
            "spreads": [[n, v] for n, v in self.spreads],
            "spread_gain": list(self.spread_gain),
            "q_open": list(self.q_open),
            "q_closed": list(self.q_closed),
            "fingertip_extension_open": self.fingertip_extension_open,
            "fingertip_extension_closed": self.fingertip_extension_closed,
            "grasp_sphere": [self.grasp_sphere.extension, self.grasp_sphere.radius],
            "region_sphere": [self.region_sphere.extension, self.region_sphere.radius],
            "opening_steps": list(self.opening_steps),
            "palm_site": self.palm_site,
            "flange_site": self.flange_site,
            "extension_table": [[o, e] for o, e in self.extension_table],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "HandModel":
        try:
            return cls(
                name=str(d["name"]),
                joint_names=tuple(str(j) for j in d["joint_names"]),
                spreads=tuple((str(n), float(v)) for n, v in d["spreads"]),
                spread_gain=tuple(float(x) for x in d["spread_gain"]),
                q_open=tuple(float(x) for x in d["q_open"]),
                q_closed=tuple(float(x) for x in d["q_closed"]),
                fingertip_extension_open=float(d["fingertip_extension_open"]),
                fingertip_extension_closed=float(d["fingertip_extension_closed"]),
                grasp_sphere=Sphere(*map(float, d["grasp_sphere"])),
                region_sphere=Sphere(*map(float, d["region_sphere"])),
                opening_steps=tuple(float(x) for x in d["opening_steps"]),
                palm_site=str(d.get("palm_site", "palm")),
                flange_site=str(d.get("flange_site", "flange")),
                extension_table=tuple((float(o), float(e)) for o, e in d.get("extension_table", ())),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise HandError(f"malformed hand model: {e}") from e
