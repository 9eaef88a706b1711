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

``BROAD_SHAPES`` adds what the benchmarks have and the 11 lack (issue #28; the ranking model's data,
``ranking_data.py``), each with its own ranges, none a benchmark builder:

- ``big_box``: a large box, its longest side 30-50 cm, the others 4-30 and 3-15 cm, light (density log-uniform
  ``LIGHT_DENSITY``: foams, cardboard, wood), lying on its largest face 60% of the time; 40% of them
  compliant (``COMPLIANT``: MuJoCo solref timeconst log-uniform 0.01-0.1 s, damping ratio 1, the default solimp);
- ``tube``: a lying capsule 25-50 cm long, radius 1.5-6 cm, density 100-1500 kg/m^3 (posters, pipes, rolls);
- ``ring``: a torus lying flat, radius 5-22 cm, its bundle radius 0.8-3.5 cm (under half the radius),
  density 300-3000 kg/m^3 (hoses, cables, rubber rings): a finger can go through the hole;
- ``shell``: a hollow half-ellipsoid, semi-axes 6-18, 6-18 and 4-14 cm, wall 3-8 mm, open down (a helmet, a
  cover) or up (a basin);
- ``low``: a low wide object, 1.2-5 cm high: a box 8-35 x 5-25 cm or a disc of radius 5-18 cm.

``BULKY_SHAPES`` adds solids whose sides a hand's palm meets while its 12 cm fingers fall short of the far side
(issue #28, third session: the broad data's side approaches hold 45-56% because cups, bowls and thin shells
offer rims, and the model carries those odds over to bulky solids, on which side grasps fail), each with its own
ranges, none a benchmark builder:

- ``block``: a box every side of which is 8-28 cm (log-uniform), density log-uniform 60-1200 kg/m^3 (packed
  cartons, crates, bricks of foam or wood);
- ``thick_L``: an L or a U (half each) of thick bars: 14-36 cm long, bars 5-12 cm wide and 4-13 cm thick
  (boots, brackets, furniture parts), density log-uniform 100-1200 kg/m^3;
- ``thick_shell``: a hollow half-ellipsoid, semi-axes 7-18, 7-18 and 5-15 cm, wall 1.2-4 cm (moulded foam,
  padded covers, thick plastic), density log-uniform 30-800 kg/m^3, open up or down.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from stairgrasp.clients.catalogue import ObjectClass

__all__ = ["BROAD_SHAPES", "BULKY_SHAPES", "COMPLIANT", "DENSITY", "FRICTION", "LIGHT_DENSITY", "SHAPE_RANGES", "TRAINING_SHAPES"]

DENSITY = (80.0, 2500.0)  # [kg/m^3], log-uniform
FRICTION = (0.3, 1.0)  # uniform
LIGHT_DENSITY = (15.0, 600.0)  # [kg/m^3], log-uniform: the large boxes (foams to light wood)
COMPLIANT = {"share": 0.4, "timeconst": (0.01, 0.1)}  # large boxes with soft contacts: share, solref [s]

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
    "big_box": {"long": (0.30, 0.50), "mid": (0.04, 0.30), "short": (0.03, 0.15)},
    "tube": {"radius": (0.015, 0.06), "length": (0.25, 0.50), "density": (100.0, 1500.0)},
    "ring": {"radius": (0.05, 0.22), "tube_radius": (0.008, 0.035), "density": (300.0, 3000.0)},
    "shell": {"radius": (0.06, 0.18), "height": (0.04, 0.14), "wall": (0.003, 0.008)},
    "low": {"long": (0.08, 0.35), "short": (0.05, 0.25), "radius": (0.05, 0.18), "height": (0.012, 0.05)},
    "block": {"side": (0.08, 0.28), "density": (60.0, 1200.0)},
    "thick_L": {"length": (0.14, 0.36), "width": (0.05, 0.12), "thickness": (0.04, 0.13), "density": (100.0, 1200.0)},
    "thick_shell": {"radius": (0.07, 0.18), "height": (0.05, 0.15), "wall": (0.012, 0.04), "density": (30.0, 800.0)},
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


def _broad_shape(kind: str, rng: np.random.Generator) -> dict[str, Any]:
    """A shape of the classes ``BROAD_SHAPES`` adds (module docstring)."""
    r = SHAPE_RANGES[kind]
    if kind == "big_box":
        long, mid, short = (_log(rng, *r[k]) for k in ("long", "mid", "short"))
        short, mid = sorted((short, mid))
        size = [long, mid, short] if rng.random() < 0.6 else [float(v) for v in rng.permutation([long, mid, short])]
        return {"type": "box", "size": size}
    if kind == "tube":
        return {"type": "capsule", "radius": _log(rng, *r["radius"]), "length": _lin(rng, *r["length"])}
    if kind == "ring":
        radius = _log(rng, *r["radius"])
        return {"type": "ring", "radius": radius, "tube_radius": min(_log(rng, *r["tube_radius"]),
                                                                      round(0.45 * radius, 4))}
    if kind == "block":
        return {"type": "box", "size": [_log(rng, *r["side"]) for _ in range(3)]}
    if kind == "thick_L":
        length, width = _log(rng, *r["length"]), _log(rng, *r["width"])
        return {"type": "L" if rng.random() < 0.5 else "U", "length": length,
                "width": width if length > 3 * width else round(length / 3.5, 4), "thickness": _log(rng, *r["thickness"])}
    if kind in ("shell", "thick_shell"):
        radii = [_log(rng, *r["radius"]), _log(rng, *r["radius"]), _log(rng, *r["height"])]
        return {"type": "shell", "radii": radii, "wall": min(_lin(rng, *r["wall"]), round(0.4 * min(radii), 4)),
                "opening": "down" if rng.random() < 0.5 else "up"}
    if rng.random() < 0.5:  # low
        return {"type": "box", "size": [_log(rng, *r["long"]), _log(rng, *r["short"]), _log(rng, *r["height"])]}
    return {"type": "plate", "radius": _log(rng, *r["radius"]), "thickness": _log(rng, *r["height"])}


def _builder(kind: str) -> Callable[[np.random.Generator], dict[str, Any]]:
    def build(rng: np.random.Generator) -> dict[str, Any]:
        shape = _shape(kind, rng)
        return {"shape": shape, "density": round(_log(rng, *DENSITY), 1), "friction": _lin(rng, *FRICTION)}
    return build


def _broad_builder(kind: str) -> Callable[[np.random.Generator], dict[str, Any]]:
    def build(rng: np.random.Generator) -> dict[str, Any]:
        shape = _broad_shape(kind, rng)
        density = SHAPE_RANGES[kind].get("density", LIGHT_DENSITY if kind == "big_box" else DENSITY)
        entry = {"shape": shape, "density": round(_log(rng, *density), 1), "friction": _lin(rng, *FRICTION)}
        if kind == "big_box" and rng.random() < COMPLIANT["share"]:
            entry["contact"] = {"solref": [_log(rng, *COMPLIANT["timeconst"]), 1.0],
                                "solimp": [0.9, 0.95, 0.001, 0.5, 2.0]}
        return entry
    return build


# graspable-looking classes first: a short run (CI: 4 scenes) still sees held grasps
TRAINING_SHAPES: tuple[ObjectClass, ...] = tuple(
    ObjectClass(k, "-", _builder(k))
    for k in ("box", "cylinder", "sphere", "cup", "rod", "ellipsoid", "L", "slab", "bowl", "U", "disc"))
"""The training classes, cycled by scene index (module docstring)."""

BROAD_SHAPES: tuple[ObjectClass, ...] = TRAINING_SHAPES + tuple(
    ObjectClass(k, "-", _broad_builder(k)) for k in ("big_box", "tube", "ring", "shell", "low"))
"""The 11 training classes and the large, light, compliant, ring, shell and low ones (module docstring): the
ranking model's data (``ranking_data.py``)."""

BULKY_SHAPES: tuple[ObjectClass, ...] = BROAD_SHAPES + tuple(
    ObjectClass(k, "-", _broad_builder(k)) for k in ("block", "thick_L", "thick_shell"))
"""``BROAD_SHAPES`` and the bulky solids (module docstring): the ranking data's ``classes="bulky"``."""
