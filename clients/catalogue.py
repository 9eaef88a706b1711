"""The object catalogue: every object class the benchmarks and the training draw, built procedurally from the
scene format's shape primitives, and the scenes they are placed in.

Every class (``ObjectClass``) has a builder that takes a seeded ``numpy.random.Generator`` and returns a
scene-file object entry (a dict of ``adapters/stair2/scene.py``, without name and pose), so that every trial
draws a new instance of its class and the same seed draws the same one; the shapes' geometry (shape -> MuJoCo
parts) is the adapter's (``adapters/stair2/objects.py``). Lengths in metres, density in kg/m^3. The helmet is
a hollow shell with a rim, the coil of wire a ring (torus) with an open hole, foam and styrofoam have compliant
contacts (``FOAM_CONTACT``, ``STYROFOAM_CONTACT``), the U and tri-corner of seed 002 stand upright; objects
that are still simplified (a cardboard tube as a solid capsule, a gamepad as a box, a coil of cord as a solid
torus) carry an *effective* density: the real object's mass over the shape's volume (``_massive``); friction
stays at or below 1.0 (DESIGN.md).

- ``SINGLE_CLASSES``: the 13 novel classes of seed 000 Table 6.1 with its sizes (section 6.3: *small* fits in
  the hand, *medium* is about 1.5-3 times the hand, *large* is bigger). The BarrettHand's palm is about
  89 x 110 mm and its fingers reach about 10 cm (ROBOT_FACTS.md), so here small = largest extent <= 0.13 m,
  medium = 0.16-0.33 m, large = > 0.33 m. The seed took its large objects by their edges ("the edges where
  grasps can occur were naturally much thicker"), so each large stand-in offers an edge or a width this hand
  spans (docs/simulation.md "The large objects"): the cardboard tube 7-10 cm across, the soft foam block
  20-26 cm across its narrow side (the open hand squeezes it), the styrofoam block 15-20 cm across (within
  the open hand's wrap of a stiff block, about 23 cm), the coil of wire's 5.6-7 cm bundle at its rim (the
  fingertips wedge under a bundle that thick; the trial lifts a ring hanging from its rim until it is clear).
- ``CLUTTER_ENVIRONMENTS``: terrain-like (tubes, rocks, blocks) and kitchen-like (plates, bowls, cups) object
  pools of seed 000 Table 6.2, placed close or touching (section 6.4: "more than 5 objects").
- ``DECLUTTER_LAYOUTS``: ``pile`` and ``packed`` rounds of 5 objects in the style of VGN/GIGA.
- ``ORTHOGONAL_OBJECTS``: the 19 objects of seed 002 Table I (its indices 1-19), hand-sized.
- ``TRAINING_CLASSES``: the selection model's training classes (seed 001 section 4: plates, bowls, wooden
  blocks, cylindrical cups) with their instance ranges ``SIZE_RANGES``.
- ``NOVEL_CLASSES``: classes the grasp-point classifier never saw (its synthetic training scenes hold boxes,
  solid cylinders, plates and bowls): the perception-precision benchmark's test objects.

Scenes: ``scene_document`` (the ``table_box`` scene's table and region with given objects), the suites'
``single_scene``, ``clutter_scene``, ``declutter_scene``, ``orthogonal_scene``, and ``stream_scene`` (scene
``index`` of a seeded stream, one object of a cycled class: training, held-out and benchmark streams).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "CatalogueError",
    "ObjectClass",
    "SINGLE_CLASSES",
    "CLUTTER_ENVIRONMENTS",
    "DECLUTTER_LAYOUTS",
    "DECLUTTER_GAP",
    "ORTHOGONAL_OBJECTS",
    "SIZE_RANGES",
    "TRAINING_CLASSES",
    "NOVEL_CLASSES",
    "all_classes",
    "class_named",
    "scene_document",
    "volume",
    "single_scene",
    "clutter_scene",
    "declutter_scene",
    "orthogonal_scene",
    "stream_scene",
]

Builder = Callable[[np.random.Generator], dict[str, Any]]


class CatalogueError(ValueError):
    """An object or scene request is malformed (unknown class, bad count)."""


@dataclass(frozen=True)
class ObjectClass:
    """A class of objects: its name, size label (``small``/``medium``/``large`` or ``-``), and a builder drawing
    one instance from a generator (a scene-file object entry: shape, density, friction, maybe rgba; without name
    and pose, which the scene gives)."""

    name: str
    size: str
    build: Builder


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 4)


def _obj(shape: dict[str, Any], density: float, friction: float, rgba: tuple[float, ...]) -> dict[str, Any]:
    return {"shape": shape, "density": round(density, 1), "friction": round(friction, 3), "rgba": list(rgba)}


_DEFAULTS = {"plate": {"thickness": 0.012}, "bowl": {"wall": 0.006, "segments": 16},
             "cup": {"wall": 0.005, "segments": 16}, "L": {"width": 0.04, "thickness": 0.02}}


def volume(shape: dict[str, Any]) -> float:
    """Volume [m^3] of a scene-file shape as the simulator builds it (``objects.build_parts``)."""
    from stairgrasp.adapters.stair2.objects import ShapeSpec, analytic_volume, build_parts

    params = {**_DEFAULTS.get(shape["type"], {}), **{k: v for k, v in shape.items() if k != "type"}}
    params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    return analytic_volume(build_parts(ShapeSpec(shape["type"], tuple(params.items()))))


def _massive(shape: dict[str, Any], mass: float, friction: float, rgba: tuple[float, ...]) -> dict[str, Any]:
    """An object of a given mass [kg]: its effective density is mass / volume."""
    return _obj(shape, mass / volume(shape), friction, rgba)


# ------------------------------------------------------------------------------------------------------------
# seed 000 Table 6.1: 13 novel classes (none is a plate, bowl, block or cup of the training set)


def _ball(r: np.random.Generator) -> dict[str, Any]:  # a rubber ball, 6-9 cm
    return _obj({"type": "sphere", "radius": _u(r, 0.03, 0.045)}, _u(r, 300, 600), _u(r, 0.8, 1.0), (0.9, 0.2, 0.2, 1))


def _apple(r: np.random.Generator) -> dict[str, Any]:  # 7-9 cm, a little flattened, 0.8 g/cm^3
    a = _u(r, 0.035, 0.045)
    return _obj({"type": "ellipsoid", "radii": [a, round(a * _u(r, 0.92, 1.0), 4), round(a * _u(r, 0.85, 0.95), 4)]},
                _u(r, 750, 850), _u(r, 0.6, 0.8), (0.8, 0.1, 0.1, 1))


def _gamepad(r: np.random.Generator) -> dict[str, Any]:  # 0.2-0.3 kg plastic shell
    size = [_u(r, 0.10, 0.13), _u(r, 0.06, 0.08), _u(r, 0.035, 0.05)]
    return _massive({"type": "box", "size": size}, _u(r, 0.2, 0.3), _u(r, 0.6, 0.8), (0.15, 0.15, 0.15, 1))


def _cd_container(r: np.random.Generator) -> dict[str, Any]:  # a CD spindle: 12.5 cm across, 25-50 discs
    return _obj({"type": "cylinder", "radius": _u(r, 0.06, 0.065), "height": _u(r, 0.05, 0.09)},
                _u(r, 500, 900), _u(r, 0.5, 0.7), (0.7, 0.75, 0.85, 1))


def _helmet(r: np.random.Generator) -> dict[str, Any]:
    """A bicycle helmet: a hollow dome shell 24-28 x 18-22 x 11-13 cm (outer) with a 2-3 cm EPS wall, 0.3-0.45
    kg; half the instances rest on their rim (opening down, as set down after riding), half upturned
    (opening up, resting on the crown), so the rim and the inside are there to grasp as on the real one."""
    radii = [_u(r, 0.12, 0.14), _u(r, 0.09, 0.11), _u(r, 0.11, 0.13)]
    shape = {"type": "shell", "radii": radii, "wall": _u(r, 0.02, 0.03),
             "opening": "up" if r.uniform() < 0.5 else "down", "segments": 16}
    return _massive(shape, _u(r, 0.3, 0.45), _u(r, 0.6, 0.8), (0.2, 0.4, 0.9, 1))


def _ski_boot(r: np.random.Generator) -> dict[str, Any]:  # an L lying on its side: foot + shaft, 1-1.5 kg
    length, width, th = _u(r, 0.26, 0.30), _u(r, 0.07, 0.08), _u(r, 0.09, 0.11)
    return _massive({"type": "L", "length": length, "width": width, "thickness": th}, _u(r, 1.0, 1.5),
                    _u(r, 0.7, 0.9), (0.9, 0.9, 0.2, 1))


def _plate_bundle(r: np.random.Generator) -> dict[str, Any]:  # 5-8 stacked plastic plates, 0.6-1 kg
    radius, h = _u(r, 0.10, 0.12), _u(r, 0.03, 0.05)
    return _massive({"type": "cylinder", "radius": radius, "height": h}, _u(r, 0.6, 1.0), _u(r, 0.6, 0.8),
                    (0.95, 0.95, 0.95, 1))


def _box(r: np.random.Generator) -> dict[str, Any]:  # a cardboard box with contents, 0.4-0.8 kg
    size = [_u(r, 0.16, 0.22), _u(r, 0.10, 0.14), _u(r, 0.08, 0.14)]
    return _massive({"type": "box", "size": size}, _u(r, 0.4, 0.8), _u(r, 0.6, 0.8), (0.75, 0.6, 0.4, 1))


def _arm_link(r: np.random.Generator) -> dict[str, Any]:  # a hollow aluminium link, 0.6-1 kg
    shape = {"type": "capsule", "radius": _u(r, 0.035, 0.045), "length": _u(r, 0.16, 0.22)}
    return _massive(shape, _u(r, 0.6, 1.0), _u(r, 0.5, 0.7), (0.7, 0.7, 0.75, 1))


def _cardboard_tube(r: np.random.Generator) -> dict[str, Any]:  # a shipping tube 7-10 cm across, 0.2-0.35 kg
    shape = {"type": "capsule", "radius": _u(r, 0.035, 0.05), "length": _u(r, 0.34, 0.42)}
    return _massive(shape, _u(r, 0.2, 0.35), _u(r, 0.6, 0.8), (0.6, 0.45, 0.3, 1))


# compliant contacts (docs/simulation.md "Compliant objects"): MuJoCo solref (timeconst [s], dampratio) with its
# default solimp; measured under a finger-link-sized capsule: foam ~0.7 N/mm (14 mm at 10 N), styrofoam ~5 N/mm
# (2 mm at 10 N), MuJoCo's rigid default ~11 N/mm (0.9 mm)
FOAM_CONTACT = {"solref": [0.08, 1.0], "solimp": [0.9, 0.95, 0.001, 0.5, 2.0]}
STYROFOAM_CONTACT = {"solref": [0.03, 1.0], "solimp": [0.9, 0.95, 0.001, 0.5, 2.0]}


def _foam(r: np.random.Generator) -> dict[str, Any]:
    """A soft polyurethane foam block (25-40 kg/m^3, compliant): 34-42 cm long, 20-26 cm across its narrow side,
    6-12 cm thick, 0.10-0.52 kg; the open hand spans the narrow side and squeezes it."""
    return {**_obj({"type": "box", "size": [_u(r, 0.34, 0.42), _u(r, 0.2, 0.26), _u(r, 0.06, 0.12)]},
                   _u(r, 25, 40), _u(r, 0.8, 1.0), (0.95, 0.85, 0.4, 1)), "contact": FOAM_CONTACT}


def _styrofoam(r: np.random.Generator) -> dict[str, Any]:
    """An expanded-polystyrene packing block (15-30 kg/m^3, stiffly compliant): 36-45 cm long, 15-20 cm across
    its narrow side, 5-10 cm thick, 0.04-0.27 kg. Its narrow side is the edge the hand takes: within the open
    hand's wrap of a stiff block (about 23 cm; a slab 25-30 cm across, as before, admitted no grasp)."""
    return {**_obj({"type": "box", "size": [_u(r, 0.36, 0.45), _u(r, 0.15, 0.20), _u(r, 0.05, 0.10)]},
                   _u(r, 15, 30), _u(r, 0.5, 0.7), (0.98, 0.98, 0.98, 1)), "contact": STYROFOAM_CONTACT}


def _coil_of_wire(r: np.random.Generator) -> dict[str, Any]:
    """A loosely hand-wound coil of cord lying flat: a torus 34-38 cm across, its bundle 5.6-7 cm thick, 0.8-1.3
    kg (effective density 230-630 kg/m^3: a cord of about 1.7 t/m^3 filling 15-35% of a loose bundle); the
    hole is open (a finger can go through it). The bundle at the rim is the edge the hand takes: the
    fingertips wedge under a bundle this thick (a 4-6 cm one slipped out of most grasps), and held there the
    ring hangs from the hand, which the trial lifts until the ring is clear of the table."""
    shape = {"type": "ring", "radius": _u(r, 0.17, 0.19), "tube_radius": _u(r, 0.028, 0.035), "segments": 20}
    return _massive(shape, _u(r, 0.8, 1.3), _u(r, 0.6, 0.8), (0.2, 0.2, 0.2, 1))


SINGLE_CLASSES: tuple[ObjectClass, ...] = (
    ObjectClass("ball", "small", _ball),
    ObjectClass("apple", "small", _apple),
    ObjectClass("gamepad", "small", _gamepad),
    ObjectClass("CD container", "small", _cd_container),
    ObjectClass("helmet", "medium", _helmet),
    ObjectClass("ski boot", "medium", _ski_boot),
    ObjectClass("plate bundle", "medium", _plate_bundle),
    ObjectClass("box", "medium", _box),
    ObjectClass("robot arm link", "medium", _arm_link),
    ObjectClass("cardboard tube", "large", _cardboard_tube),
    ObjectClass("foam", "large", _foam),
    ObjectClass("styrofoam", "large", _styrofoam),
    ObjectClass("coil of wire", "large", _coil_of_wire),
)
"""Seed 000 Table 6.1's classes and sizes, in its order."""

# ------------------------------------------------------------------------------------------------------------
# seed 000 Table 6.2: cluttered terrain-like and kitchen-like scenes


def _long_tube(r: np.random.Generator) -> dict[str, Any]:
    shape = {"type": "capsule", "radius": _u(r, 0.02, 0.03), "length": _u(r, 0.14, 0.2)}
    return _massive(shape, _u(r, 0.1, 0.25), _u(r, 0.6, 0.8), (0.6, 0.6, 0.6, 1))


def _rock(r: np.random.Generator) -> dict[str, Any]:  # pumice-like light rocks (the hand lifts about 2 kg)
    a = _u(r, 0.03, 0.05)
    radii = [a, round(a * _u(r, 0.7, 0.95), 4), round(a * _u(r, 0.5, 0.8), 4)]
    return _obj({"type": "ellipsoid", "radii": radii}, _u(r, 800, 1500), _u(r, 0.7, 0.9), (0.45, 0.42, 0.4, 1))


def _block(r: np.random.Generator) -> dict[str, Any]:
    return _obj({"type": "box", "size": [_u(r, 0.04, 0.07), _u(r, 0.06, 0.12), _u(r, 0.04, 0.10)]},
                _u(r, 500, 700), _u(r, 0.6, 0.9), (0.8, 0.55, 0.3, 1))


def _plate(r: np.random.Generator) -> dict[str, Any]:
    return _obj({"type": "plate", "radius": _u(r, 0.08, 0.11), "thickness": _u(r, 0.015, 0.025)},
                _u(r, 900, 1200), _u(r, 0.6, 0.8), (0.95, 0.95, 0.92, 1))


def _bowl(r: np.random.Generator) -> dict[str, Any]:
    radius = _u(r, 0.06, 0.085)
    return _obj({"type": "bowl", "radius": radius, "height": _u(r, 0.05, 0.07),
                 "base_radius": round(radius * _u(r, 0.5, 0.65), 4), "wall": _u(r, 0.005, 0.007)},
                _u(r, 1000, 1800), _u(r, 0.6, 0.8), (0.85, 0.3, 0.25, 1))


def _cup(r: np.random.Generator) -> dict[str, Any]:
    return _obj({"type": "cup", "radius": _u(r, 0.035, 0.045), "height": _u(r, 0.08, 0.11),
                 "wall": _u(r, 0.004, 0.006)}, _u(r, 900, 1500), _u(r, 0.6, 0.8), (0.25, 0.6, 0.35, 1))


def _bottle(r: np.random.Generator) -> dict[str, Any]:  # a half-full plastic bottle
    return _obj({"type": "cylinder", "radius": _u(r, 0.03, 0.04), "height": _u(r, 0.12, 0.18)},
                _u(r, 350, 550), _u(r, 0.6, 0.8), (0.2, 0.5, 0.85, 1))


CLUTTER_ENVIRONMENTS: dict[str, tuple[ObjectClass, ...]] = {
    "terrain": (ObjectClass("long tube", "-", _long_tube), ObjectClass("rock", "-", _rock),
                ObjectClass("block", "-", _block)),
    "kitchen": (ObjectClass("plate", "-", _plate), ObjectClass("bowl", "-", _bowl), ObjectClass("cup", "-", _cup),
                ObjectClass("bottle", "-", _bottle)),
}
"""Object pools per environment; a scene draws from its pool round robin from a random start."""

DECLUTTER_LAYOUTS: dict[str, tuple[ObjectClass, ...]] = {
    # pile: mixed shapes, lying and rolling ones included, touching (gap 5 mm)
    "pile": (ObjectClass("block", "-", _block), ObjectClass("rock", "-", _rock),
             ObjectClass("long tube", "-", _long_tube), ObjectClass("bottle", "-", _bottle),
             ObjectClass("cup", "-", _cup)),
    # packed: upright boxes and cylinders side by side (gap 1.5 cm)
    "packed": (ObjectClass("block", "-", _block), ObjectClass("bottle", "-", _bottle), ObjectClass("cup", "-", _cup)),
}
DECLUTTER_GAP = {"pile": 0.005, "packed": 0.015}

# ------------------------------------------------------------------------------------------------------------
# seed 002 Table I: 19 hand-sized objects. Section II-C: "all objects considered were of appropriate size for the
# Barrett Hand, such that pinching or caging grasps would not be required" (IV-C: none "too small to be grasped
# by the BarrettHand power grasps"): every stand-in rests in a pose the hand wraps (tests/test_seed002_objects.py;
# docs/simulation.md "Seed 002's objects" gives each one's sizes, mass and why)


def _wood(kind: str) -> Builder:
    """A piece of the seed's constructed wood (objects 1, 2, 16, 17: "explicitly constructed to have
    appendages"): bars 14-18 cm long of 3.5-4.5 x 3-4 cm lumber, 500-700 kg/m^3."""
    def build(r: np.random.Generator) -> dict[str, Any]:
        return _obj({"type": kind, "length": _u(r, 0.14, 0.18), "width": _u(r, 0.035, 0.045),
                     "thickness": _u(r, 0.03, 0.04)}, _u(r, 500, 700), _u(r, 0.6, 0.8), (0.75, 0.55, 0.3, 1))
    return build


# seed 002 section II-C: objects "with significantly varying axis components in the axis perpendicular to the
# table were tested as separate objects" (the U apart from the C): the L stands on its foot, post up (III-A: "the
# 'foot' at the bottom of the object"; roll pi/2 turns its arm along y up); the C lies flat; the U stands on its
# base bar, arms up (roll pi/2); the tri-corner stands on the ends of its three bars, corner up (its diagonal
# (1, 1, 1) turned to -z: roll pi/4, then pitch pi - atan(1 / sqrt 2))
UPRIGHT_L = {"roll": round(np.pi / 2, 6), "pitch": 0.0}
UPRIGHT_U = {"roll": round(np.pi / 2, 6), "pitch": 0.0}
UPRIGHT_TRI_CORNER = {"roll": round(np.pi / 4, 6), "pitch": round(float(np.pi - np.arctan(1.0 / np.sqrt(2.0))), 6)}


def _tilted(build: Builder, tilt: dict[str, float]) -> Builder:
    """A builder whose instances rest tilted (the scene format's pose roll / pitch; position and yaw stay the
    scene's)."""
    def tilted(r: np.random.Generator) -> dict[str, Any]:
        return {**build(r), "pose": dict(tilt)}
    return tilted


def _shape(shape: Callable[[np.random.Generator], dict[str, Any]], density: tuple[float, float],
           rgba: tuple[float, ...]) -> Builder:
    def build(r: np.random.Generator) -> dict[str, Any]:
        return _obj(shape(r), _u(r, *density), _u(r, 0.6, 0.8), rgba)
    return build


def _rod(p0: tuple[float, float], p1: tuple[float, float], width: float, height: float) -> list[list[float]]:
    """A rod lying on z = 0 from p0 to p1 [m] (x, y), its cross-section an octagon ``width`` across and ``height``
    tall (a rectangle with its edges cut at a quarter of the smaller side): a convex part's 16 vertices."""
    a, b = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]])
    c = 0.25 * min(width, height)
    w, h = width / 2.0, height
    section = [(-w, c), (-w + c, 0.0), (w - c, 0.0), (w, c), (w, h - c), (w - c, h), (-w + c, h), (-w, h - c)]
    return [[round(float(q[0] + u * n[0]), 5), round(float(q[1] + u * n[1]), 5), round(z, 5)]
            for q in (a, b) for u, z in section]


def _blob(centre: tuple[float, float], radii: tuple[float, float, float]) -> list[list[float]]:
    """An ellipsoid resting on z = 0 at ``centre`` (x, y) [m] with semi-axes ``radii`` [m]: a convex part of 38
    vertices (6 latitude rings of 6 and the poles)."""
    (x, y), (a, b, c) = centre, radii
    v = [[x, y, 0.0], [x, y, 2.0 * c]]
    for lat in np.linspace(-np.pi / 2, np.pi / 2, 8)[1:-1]:
        for lon in np.linspace(0.0, 2.0 * np.pi, 6, endpoint=False) + (lat * 3.0):
            v.append([x + a * np.cos(lat) * np.cos(lon), y + b * np.cos(lat) * np.sin(lon), c + c * np.sin(lat)])
    return [[round(float(q), 5) for q in p] for p in v]


def _phone(r: np.random.Generator) -> dict[str, Any]:
    """A cordless phone handset lying on its back: 15-18 x 4.8-5.4 cm, 3.2-3.8 cm thick, 0.13-0.18 kg (a
    smartphone 1 cm thick would need the pinch the seed rules out)."""
    shape = {"type": "box", "size": [_u(r, 0.048, 0.054), _u(r, 0.15, 0.18), _u(r, 0.032, 0.038)]}
    return _massive(shape, _u(r, 0.13, 0.18), _u(r, 0.6, 0.8), (0.1, 0.1, 0.15, 1))


def _slingshot(r: np.random.Generator) -> dict[str, Any]:
    """A hardwood slingshot lying flat: a handle 9-11 cm long, 2.6-3.2 cm across and as thick (a hand's grip),
    and a fork of two 7-9 cm arms 2-2.4 cm thick spread 25-35 deg either side; 650-800 kg/m^3 (0.08-0.13 kg)."""
    handle, grip = _u(r, 0.09, 0.11), _u(r, 0.026, 0.032)
    arm, bar, spread = _u(r, 0.07, 0.09), _u(r, 0.02, 0.024), np.radians(_u(r, 25.0, 35.0))
    tips = [(s * arm * float(np.sin(spread)), arm * float(np.cos(spread))) for s in (-1.0, 1.0)]
    parts = [_rod((0.0, -handle), (0.0, 0.0), grip, grip)] + [_rod((0.0, 0.0), t, bar, bar) for t in tips]
    return _obj({"type": "hulls", "parts": parts}, _u(r, 650, 800), _u(r, 0.6, 0.8), (0.55, 0.35, 0.2, 1))


def _plush_man(r: np.random.Generator) -> dict[str, Any]:
    """A stuffed plush man lying on his back, arms out: a torso 12-14 cm long, 9-10 cm across and 6-7 cm thick
    (its belly, part 0, 8-10 cm long below the chest the arms leave), a head 7.5-9 cm across, legs 7-9 cm and
    stubby arms 5-6.5 cm long, limbs 3-4 cm thick; fibre-filled fabric of 100-170 kg/m^3 (0.12-0.23 kg), soft as
    foam (``FOAM_CONTACT``), friction 0.7-0.9 (fabric)."""
    tl, tw, tt = _u(r, 0.12, 0.14), _u(r, 0.09, 0.10), _u(r, 0.06, 0.07)
    rh, leg, arm, limb = _u(r, 0.0375, 0.045), _u(r, 0.07, 0.09), _u(r, 0.05, 0.065), _u(r, 0.03, 0.04)
    chest = limb + 0.01  # the arms' width and a seam
    y_arm = tl / 2 - chest / 2
    parts = [_rod((0.0, -tl / 2), (0.0, tl / 2 - chest), tw, tt), _rod((0.0, tl / 2 - chest), (0.0, tl / 2), tw, tt),
             _blob((0.0, tl / 2 + rh), (rh, rh, rh))]
    parts += [_rod((s * tw / 4, -tl / 2), (s * tw / 4, -tl / 2 - leg), limb, limb) for s in (-1.0, 1.0)]
    parts += [_rod((s * tw / 2, y_arm), (s * (tw / 2 + arm), y_arm), limb * 0.9, limb * 0.9) for s in (-1.0, 1.0)]
    return {**_obj({"type": "hulls", "parts": parts}, _u(r, 100, 170), _u(r, 0.7, 0.9), (0.9, 0.7, 0.5, 1)),
            "contact": FOAM_CONTACT}


ORTHOGONAL_OBJECTS: tuple[ObjectClass, ...] = (
    ObjectClass("1 L-shaped wood", "-", _tilted(_wood("L"), UPRIGHT_L)),
    ObjectClass("2 C-shaped wood", "-", _wood("C")),
    ObjectClass("3 pitcher", "-", _shape(lambda r: {"type": "cup", "radius": _u(r, 0.045, 0.055),
                                                    "height": _u(r, 0.14, 0.18), "wall": 0.005}, (900, 1200),
                                         (0.85, 0.85, 0.95, 1))),
    ObjectClass("4 tea box", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.06, 0.07), _u(r, 0.12, 0.14),
                                                                             _u(r, 0.07, 0.08)]}, (150, 250),
                                         (0.3, 0.6, 0.3, 1))),
    ObjectClass("5 soap bottle", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.045, 0.055),
                                                                                 _u(r, 0.07, 0.09),
                                                                                 _u(r, 0.16, 0.2)]}, (700, 1000),
                                             (0.9, 0.6, 0.8, 1))),
    ObjectClass("6 camera pouch", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.10, 0.12),
                                                                                  _u(r, 0.07, 0.09),
                                                                                  _u(r, 0.04, 0.05)]}, (300, 500),
                                              (0.1, 0.1, 0.1, 1))),
    ObjectClass("7 plush man", "-", _plush_man),
    ObjectClass("8 wine glass", "-", _shape(lambda r: {"type": "cup", "radius": _u(r, 0.035, 0.04),
                                                       "height": _u(r, 0.15, 0.19), "wall": 0.004}, (2200, 2500),
                                            (0.85, 0.9, 0.95, 1))),
    ObjectClass("9 tripod", "-", _shape(lambda r: {"type": "capsule", "radius": _u(r, 0.025, 0.03),
                                                   "length": _u(r, 0.2, 0.25)}, (500, 700), (0.2, 0.2, 0.2, 1))),
    ObjectClass("10 slingshot", "-", _slingshot),
    ObjectClass("11 wide box", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.08, 0.1), _u(r, 0.18, 0.22),
                                                                               _u(r, 0.06, 0.08)]}, (150, 300),
                                           (0.8, 0.3, 0.2, 1))),
    ObjectClass("12 generic box", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.06, 0.08),
                                                                                  _u(r, 0.09, 0.12),
                                                                                  _u(r, 0.08, 0.1)]}, (200, 400),
                                              (0.6, 0.5, 0.8, 1))),
    ObjectClass("13 phone", "-", _phone),
    ObjectClass("14 tall box", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.05, 0.06), _u(r, 0.07, 0.09),
                                                                               _u(r, 0.18, 0.22)]}, (200, 350),
                                           (0.9, 0.8, 0.3, 1))),
    ObjectClass("15 powerstrip", "-", _shape(lambda r: {"type": "box", "size": [_u(r, 0.05, 0.06), _u(r, 0.25, 0.3),
                                                                                 _u(r, 0.035, 0.045)]},
                                             (600, 900), (0.95, 0.95, 0.95, 1))),
    ObjectClass("16 U-shaped wood", "-", _tilted(_wood("U"), UPRIGHT_U)),
    ObjectClass("17 tri-corner wood", "-", _tilted(_wood("tri_corner"), UPRIGHT_TRI_CORNER)),
    ObjectClass("18 full beer can", "-", _shape(lambda r: {"type": "cylinder", "radius": 0.033,
                                                           "height": _u(r, 0.115, 0.123)}, (950, 1050),
                                                (0.8, 0.7, 0.2, 1))),
    ObjectClass("19 coil of wire", "-", lambda r: _massive({"type": "ring", "radius": _u(r, 0.07, 0.08),
                                                           "tube_radius": _u(r, 0.02, 0.025), "segments": 16},
                                                          _u(r, 0.4, 0.6), _u(r, 0.6, 0.8), (0.2, 0.2, 0.2, 1))),
)
"""Seed 002 Table I (index and name), each in a resting pose the BarrettHand wraps (docs/simulation.md "Seed
002's objects"): the L upright on its foot; the C flat; the U upright on its base bar; the tri-corner corner
up; a cordless phone handset, a slingshot (a handle and a fork) and a plush man (torso, head, limbs;
compliant) as convex parts; the coil of wire a flat ring the hand takes whole."""

# ------------------------------------------------------------------------------------------------------------
# the selection model's training classes (seed 001 section 4) and the perception benchmark's novel classes

SIZE_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    # lengths [m], density [kg/m^3], friction (MuJoCo's sliding coefficient, <= 1.0)
    # plates: thicker than the 12 mm default; at 12 mm no candidate clears the table (search finds none)
    "plate": {"radius": (0.07, 0.12), "thickness": (0.015, 0.025), "density": (800.0, 1200.0)},
    "bowl": {"radius": (0.055, 0.09), "height": (0.045, 0.08), "base_fraction": (0.5, 0.65),
             "wall": (0.005, 0.008), "density": (1000.0, 2400.0)},
    "block": {"x": (0.04, 0.08), "y": (0.06, 0.14), "z": (0.05, 0.14), "density": (500.0, 800.0)},
    "cup": {"radius": (0.03, 0.05), "height": (0.07, 0.12), "wall": (0.004, 0.006), "density": (900.0, 2400.0)},
    "all": {"friction": (0.5, 0.9)},
}
"""Instance ranges of the training classes: plastic plates, plastic to ceramic bowls and cups, wooden blocks."""


def _training(kind: str) -> Builder:
    def build(rng: np.random.Generator) -> dict[str, Any]:
        r = SIZE_RANGES[kind]
        if kind == "plate":
            shape = {"type": "plate", "radius": _u(rng, *r["radius"]), "thickness": _u(rng, *r["thickness"])}
        elif kind == "bowl":
            radius = _u(rng, *r["radius"])
            shape = {"type": "bowl", "radius": radius, "height": _u(rng, *r["height"]),
                     "base_radius": round(radius * _u(rng, *r["base_fraction"]), 4), "wall": _u(rng, *r["wall"])}
        elif kind == "block":
            shape = {"type": "box", "size": [_u(rng, *r["x"]), _u(rng, *r["y"]), _u(rng, *r["z"])]}
        else:
            shape = {"type": "cup", "radius": _u(rng, *r["radius"]), "height": _u(rng, *r["height"]),
                     "wall": _u(rng, *r["wall"])}
        return {"shape": shape, "density": _u(rng, *r["density"]),
                "friction": _u(rng, *SIZE_RANGES["all"]["friction"])}
    return build


TRAINING_CLASSES: tuple[ObjectClass, ...] = tuple(ObjectClass(k, "-", _training(k))
                                                  for k in ("plate", "bowl", "block", "cup"))
"""The selection model's training classes (seed 001 section 4: plates, bowls, cylindrical cups, wooden blocks;
seed 000 section 5.4 the first three), drawn from ``SIZE_RANGES``, cycled by scene index."""

_NOVEL_SHAPES: dict[str, Callable[[np.random.Generator], dict[str, Any]]] = {
    "cup": lambda r: {"type": "cup", "radius": _u(r, 0.03, 0.05), "height": _u(r, 0.07, 0.12)},
    "L": lambda r: {"type": "L", "length": _u(r, 0.14, 0.2), "width": _u(r, 0.03, 0.045),
                    "thickness": _u(r, 0.02, 0.04)},
    "U": lambda r: {"type": "U", "length": _u(r, 0.14, 0.2), "width": _u(r, 0.03, 0.045),
                    "thickness": _u(r, 0.02, 0.04)},
    "capsule": lambda r: {"type": "capsule", "radius": _u(r, 0.02, 0.035), "length": _u(r, 0.08, 0.16)},
    "ellipsoid": lambda r: {"type": "ellipsoid", "radii": [_u(r, 0.03, 0.05), _u(r, 0.04, 0.07),
                                                           _u(r, 0.03, 0.05)]},
    "sphere": lambda r: {"type": "sphere", "radius": _u(r, 0.03, 0.045)},
}


def _novel(kind: str) -> Builder:
    def build(rng: np.random.Generator) -> dict[str, Any]:  # plastic, or wood for the bars; density drawn first
        density = _u(rng, 500.0, 800.0) if kind in ("L", "U") else _u(rng, 300.0, 1100.0)
        return {"shape": _NOVEL_SHAPES[kind](rng), "density": density, "friction": _u(rng, 0.5, 0.9)}
    return build


NOVEL_CLASSES: tuple[ObjectClass, ...] = tuple(ObjectClass(k, "-", _novel(k)) for k in _NOVEL_SHAPES)
"""Classes the grasp-point classifier never saw (cup, L, U, capsule, ellipsoid, sphere), cycled by scene index
in the perception-precision benchmark."""


def all_classes() -> dict[str, tuple[ObjectClass, ...]]:
    """Every class of the catalogue by family (``single``, ``clutter:<env>``, ``declutter:<layout>``,
    ``orthogonal``, ``training``, ``novel``)."""
    return {"single": SINGLE_CLASSES, **{f"clutter:{k}": v for k, v in CLUTTER_ENVIRONMENTS.items()},
            **{f"declutter:{k}": v for k, v in DECLUTTER_LAYOUTS.items()}, "orthogonal": ORTHOGONAL_OBJECTS,
            "training": TRAINING_CLASSES, "novel": NOVEL_CLASSES}


def class_named(classes: tuple[ObjectClass, ...], name: str) -> ObjectClass:
    """The class called ``name`` in a family. Raises ``CatalogueError`` naming the allowed ones."""
    for c in classes:
        if c.name == name:
            return c
    raise CatalogueError(f"unknown object class {name!r}; allowed: {[c.name for c in classes]}")


# ------------------------------------------------------------------------------------------------------------
# scenes


def scene_document(name: str, objects: list[dict[str, Any]], mode: str = "separate", gap: float = 0.03,
                   region: tuple[tuple[float, float], tuple[float, float]] | None = None) -> dict[str, Any]:
    """A scene document on the ``table_box`` scene's table and region (or ``region`` = ((x lo, hi), (y lo, hi))
    [m]) with the given object entries (named ``o0``, ``o1``, ... unless named)."""
    from stairgrasp.adapters.stair2.scene import load_scene

    base = load_scene("table_box")
    t, pl = base.table, base.placement
    (x, y) = region if region is not None else (pl.x_range, pl.y_range)
    objs = [{"name": o.get("name", f"o{i}"), "pose": o.get("pose", "random"),
             **{k: v for k, v in o.items() if k not in ("name", "pose")}} for i, o in enumerate(objects)]
    return {"name": name,
            "table": {"center": list(t.center), "size": list(t.size), "height": t.height, "thickness": t.thickness,
                      "friction": t.friction},
            "placement": {"region": {"x": list(x), "y": list(y)}, "mode": mode, "gap": gap},
            "objects": objs}


def single_scene(cls: ObjectClass, rng: np.random.Generator) -> dict[str, Any]:
    """One object of ``cls`` at a random pose (seed 000 section 6.3)."""
    return scene_document(f"single_{cls.name.replace(' ', '_')}", [{"name": "target", **cls.build(rng)}])


def clutter_scene(environment: str, rng: np.random.Generator, n_objects: int = 6) -> tuple[dict[str, Any],
                                                                                            list[str]]:
    """``n_objects`` (> 5, seed 000 section 6.4) of an environment's pool placed close or touching (gap 2 cm).
    Returns (document, class name of each object)."""
    if environment not in CLUTTER_ENVIRONMENTS:
        raise CatalogueError(f"unknown environment {environment!r}; allowed: {sorted(CLUTTER_ENVIRONMENTS)}")
    if not 2 <= n_objects <= 10:
        raise CatalogueError(f"n_objects must be in [2, 10], got {n_objects}")
    pool = CLUTTER_ENVIRONMENTS[environment]
    start = int(rng.integers(len(pool)))
    classes = [pool[(start + k) % len(pool)] for k in range(n_objects)]
    objs = [{"name": f"o{k}", **c.build(rng)} for k, c in enumerate(classes)]
    return scene_document(f"clutter_{environment}", objs, mode="clutter", gap=0.02), [c.name for c in classes]


def declutter_scene(layout: str, rng: np.random.Generator, n_objects: int = 5) -> tuple[dict[str, Any], list[str]]:
    """A declutter round's ``n_objects`` (5 as in VGN/GIGA) in a ``pile`` or ``packed`` layout, in a smaller
    region (0.45-0.70 x -0.15-0.15 m) so that they crowd. Returns (document, class names)."""
    if layout not in DECLUTTER_LAYOUTS:
        raise CatalogueError(f"unknown layout {layout!r}; allowed: {sorted(DECLUTTER_LAYOUTS)}")
    pool = DECLUTTER_LAYOUTS[layout]
    classes = [pool[int(k)] for k in rng.integers(len(pool), size=n_objects)]
    objs = [{"name": f"o{k}", **c.build(rng)} for k, c in enumerate(classes)]
    doc = scene_document(f"declutter_{layout}", objs, mode="clutter", gap=DECLUTTER_GAP[layout],
                         region=((0.45, 0.72), (-0.18, 0.18)))
    return doc, [c.name for c in classes]


def orthogonal_scene(cls: ObjectClass, rng: np.random.Generator, yaw: float) -> dict[str, Any]:
    """One seed 002 object at orientation ``yaw`` [rad] about z, at a random spot of the central region."""
    entry = cls.build(rng)
    obj = {"name": "target", **entry, "pose": {**entry.get("pose", {}), "x": _u(rng, 0.52, 0.68),
                                               "y": _u(rng, -0.15, 0.15), "yaw": round(float(yaw), 4)}}
    return scene_document(f"orthogonal_{cls.name.split()[0]}", [obj])


def stream_scene(seed: int, stream: int, index: int, classes: tuple[ObjectClass, ...],
                 name: str) -> tuple[Any, int]:
    """Scene ``index`` of a seed's ``stream``: (``Scene`` named ``name`` with one object of class
    ``classes[index % len]``, named after its class, at a random pose on the ``table_box`` table and region;
    world seed). The object generator and the world seed are the two children of ``SeedSequence([seed, stream,
    index])``, so streams (training, held-out sets, benchmarks) are independent."""
    from stairgrasp.adapters.stair2.scene import scene_from_dict

    if not classes:
        raise CatalogueError("stream_scene needs at least one class")
    object_seq, world_seq = np.random.SeedSequence([int(seed), int(stream), int(index)]).spawn(2)
    cls = classes[index % len(classes)]
    obj = {"name": cls.name, **cls.build(np.random.default_rng(object_seq))}
    return scene_from_dict(scene_document(name, [obj])), int(world_seq.generate_state(1)[0])
