"""The selection model's training distribution: a broad procedural family of shapes, sizes, densities and
frictions, disjoint by construction from the benchmarks' classes.

None of these builders or ranges is a benchmark's (``clients/catalogue.py``: ``SINGLE_CLASSES`` and the other
families are test objects; their builders and ranges are not used here). Each class draws its dimensions from
wide ranges, mostly log-uniform (a size is as likely to halve as to double), so that one class covers small
hand-fitting objects and ones wider than the hand's aperture. Every class draws density log-uniform in
``DENSITY`` [kg/m^3] (foam to ceramic; the heaviest instances are too heavy to lift, which the model must learn
too) and friction uniform in ``FRICTION`` (at or below MuJoCo's 1.0, DESIGN.md). Lengths in metres, full
extents unless named radius (``adapters/stair2/objects.py``).

Classes (cycled by scene index, ``TRAINING_SHAPES``):

- ``box``: sides 3-20 cm each (cubes, bricks, tall posts, long bars);
- ``slab``: a thin box, 8-26 x 6-20 cm and 0.8-3 cm thick, lying flat (books, trays, boards);
- ``disc``: a plate, radius 4-13 cm, 1-3.5 cm thick;
- ``cylinder``: upright, radius 1.5-7 cm, 4-24 cm high (cans, bottles, posts);
- ``rod``: a capsule lying along x, radius 1.2-5 cm, straight part 3-22 cm;
- ``sphere``: radius 2-8 cm;
- ``ellipsoid``: semi-axes 1.5-9 cm each;
- ``L`` and ``U``: bars 6-26 cm long of cross-section 1.5-6 x 1.2-5 cm (widths below a third of the length);
- ``cup``: a hollow open cylinder, radius 2.5-7 cm, 4-17 cm high, wall 3-9 mm;
- ``bowl``: radius 4.5-13 cm, 2.5-10 cm high, base 35-80% of the radius, wall 3-10 mm.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from stairgrasp.clients.catalogue import ObjectClass

__all__ = ["DENSITY", "FRICTION", "SHAPE_RANGES", "TRAINING_SHAPES"]

DENSITY = (80.0, 2500.0)  # [kg/m^3], log-uniform
FRICTION = (0.3, 1.0)  # uniform

SHAPE_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "box": {"side": (0.03, 0.20)},
    "slab": {"long": (0.08, 0.26), "short": (0.06, 0.20), "thickness": (0.008, 0.03)},
    "disc": {"radius": (0.04, 0.13), "thickness": (0.01, 0.035)},
    "cylinder": {"radius": (0.015, 0.07), "height": (0.04, 0.24)},
    "rod": {"radius": (0.012, 0.05), "length": (0.03, 0.22)},
    "sphere": {"radius": (0.02, 0.08)},
    "ellipsoid": {"radius": (0.015, 0.09)},
    "L": {"length": (0.06, 0.26), "width": (0.015, 0.06), "thickness": (0.012, 0.05)},
    "U": {"length": (0.06, 0.26), "width": (0.015, 0.06), "thickness": (0.012, 0.05)},
    "cup": {"radius": (0.025, 0.07), "height": (0.04, 0.17), "wall": (0.003, 0.009)},
    "bowl": {"radius": (0.045, 0.13), "height": (0.025, 0.10), "base_fraction": (0.35, 0.8),
             "wall": (0.003, 0.010)},
}
"""Each class's dimension ranges [m] (module docstring)."""


def _log(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(np.exp(rng.uniform(np.log(lo), np.log(hi)))), 4)


def _lin(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 4)


def _shape(kind: str, rng: np.random.Generator) -> dict[str, Any]:
    r = SHAPE_RANGES[kind]
    if kind == "box":
        return {"type": "box", "size": [_log(rng, *r["side"]) for _ in range(3)]}
    if kind == "slab":
        return {"type": "box", "size": [_log(rng, *r["long"]), _log(rng, *r["short"]), _log(rng, *r["thickness"])]}
    if kind == "disc":
        return {"type": "plate", "radius": _log(rng, *r["radius"]), "thickness": _log(rng, *r["thickness"])}
    if kind == "cylinder":
        return {"type": "cylinder", "radius": _log(rng, *r["radius"]), "height": _log(rng, *r["height"])}
    if kind == "rod":
        return {"type": "capsule", "radius": _log(rng, *r["radius"]), "length": _log(rng, *r["length"])}
    if kind == "sphere":
        return {"type": "sphere", "radius": _log(rng, *r["radius"])}
    if kind == "ellipsoid":
        return {"type": "ellipsoid", "radii": [_log(rng, *r["radius"]) for _ in range(3)]}
    if kind in ("L", "U"):
        length, width = _log(rng, *r["length"]), _log(rng, *r["width"])
        # the bars must be longer than three widths (adapters/stair2/scene.py); a draw that is not keeps its
        # length and narrows its bars to length / 3.5
        return {"type": kind, "length": length, "width": width if length > 3 * width else round(length / 3.5, 4),
                "thickness": _log(rng, *r["thickness"])}
    if kind == "cup":
        radius = _log(rng, *r["radius"])
        return {"type": "cup", "radius": radius, "height": _log(rng, *r["height"]),
                "wall": min(_lin(rng, *r["wall"]), round(0.3 * radius, 4))}
    radius = _log(rng, *r["radius"])  # bowl
    return {"type": "bowl", "radius": radius, "height": _log(rng, *r["height"]),
            "base_radius": round(radius * _lin(rng, *r["base_fraction"]), 4), "wall": _lin(rng, *r["wall"])}


def _builder(kind: str) -> Callable[[np.random.Generator], dict[str, Any]]:
    def build(rng: np.random.Generator) -> dict[str, Any]:
        shape = _shape(kind, rng)
        return {"shape": shape, "density": round(_log(rng, *DENSITY), 1), "friction": _lin(rng, *FRICTION)}
    return build


# graspable-looking classes first: a short run (CI: 4 scenes) still sees held grasps
TRAINING_SHAPES: tuple[ObjectClass, ...] = tuple(
    ObjectClass(k, "-", _builder(k))
    for k in ("box", "cylinder", "sphere", "cup", "rod", "ellipsoid", "L", "slab", "bowl", "U", "disc"))
"""The training classes, cycled by scene index (module docstring)."""
