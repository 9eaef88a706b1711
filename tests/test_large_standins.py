"""The large classes of ``bench single`` (seed 000 Table 6.1: cardboard tube, foam, styrofoam, coil of wire) are
objects this hand can take: a hand-placed grasp holds every instance drawn. And the trial's lift-until-clear
rule (seed 000 section 3.2, "lifted up into the air, with no support underneath"): a ring hanging from its rim
counts as held only once lifted clear of the table, while an ordinary grasp still lifts 15 cm."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from stairgrasp.adapters.stair2.objects import parts_bounds
from stairgrasp.adapters.stair2.robot import STAIR2
from stairgrasp.adapters.stair2.scene import object_parts, scene_from_dict
from stairgrasp.adapters.stair2.trials import ArmKinematics, Grasp, TrialConfig, TrialResult, run_trial
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients.catalogue import SINGLE_CLASSES, class_named, scene_document, volume

from test_stair2_trials import _grasp_q, _top_down, world  # noqa: F401 (world: the one-box scene's fixture)

OBJECT_XY = (0.60, 0.0)  # where the object lies [m], in front of the arm
INSTANCES = (0, 1, 2)  # generator seeds of the instances tried
LARGE = tuple(c.name for c in SINGLE_CLASSES if c.size == "large")


@dataclass(frozen=True)
class HandPlaced:
    """A top-down power grasp closing along world x (``_top_down``) on an object lying at ``OBJECT_XY`` turned by
    ``yaw`` [rad] about z: the palm over the object's centre, or over its bundle on the rim nearest the robot
    (``at_rim``, a ring), ``gap`` [m] above the object's top, the fingers preshaped at ``opening`` (0 open .. 1
    closed)."""

    yaw: float
    gap: float
    opening: float
    at_rim: bool = False


GRASPS = {
    "cardboard tube": HandPlaced(math.pi / 2, 0.02, 0.5),  # the tube along world y: across it, at its middle
    "foam": HandPlaced(math.pi / 2, 0.02, 0.3),  # across the narrow side (the box's y, turned onto world x)
    "styrofoam": HandPlaced(math.pi / 2, 0.02, 0.3),
    "coil of wire": HandPlaced(0.0, 0.06, 0.3, at_rim=True),  # across the bundle, radially
}

# a ring of the coil's kind (34-38 cm across, bundle 5.6-7 cm): 36 cm across, bundle 6.2 cm thick, about 1.1 kg
RING = {"shape": {"type": "ring", "radius": 0.18, "tube_radius": 0.031, "segments": 20}, "density": 400.0,
        "friction": 0.7}
RING_GRASP = HandPlaced(0.0, 0.06, 0.3, at_rim=True)


def _world_with(entry: dict, how: HandPlaced) -> SimWorld:
    """A world (robot, table) holding ``entry`` as ``target`` at ``OBJECT_XY``, turned by ``how.yaw``."""
    doc = scene_document("large", [{"name": "target", **entry,
                                    "pose": {"x": OBJECT_XY[0], "y": OBJECT_XY[1], "yaw": how.yaw}}])
    return SimWorld.from_scene(scene_from_dict(doc), seed=0)


def _hand_placed(w: SimWorld, how: HandPlaced) -> Grasp:
    """The grasp ``how`` on the target as it rests now (its settled pose), arm joints by IK from the robot's
    ready pose."""
    obj = w.scene.objects[0]
    lo, hi = parts_bounds(object_parts(obj))
    p = w.object_poses()["target"][:3, 3] + np.array([0.0, 0.0, hi[2] - lo[2] + how.gap])  # over the top
    if how.at_rim:  # over the bundle's centre line, on the side towards the robot (-x)
        p[0] -= obj.shape.get("radius") - obj.shape.get("tube_radius")
    q, converged = ArmKinematics(w).solve(np.asarray(STAIR2.ready_q), _top_down(p))
    assert converged, f"no IK for the palm at {np.round(p, 3).tolist()}"
    return Grasp(q, "power", how.opening)


def _rise(r: TrialResult) -> float:
    """How high the palm rose above where the hand closed [m] (the pre-grasp was only 10 cm above it)."""
    return float(r.palm_path[:, 3].max() - r.T_world_palm_close[2, 3])


def _touches_table(w: SimWorld) -> bool:
    """Some object touches the table top now."""
    g = np.asarray(w.data.contact.geom[: w.data.ncon]).reshape(-1, 2)
    return bool(np.any(((g[:, 0] == w.table_geom) & (w.object_of_geom[g[:, 1]] >= 0))
                       | ((g[:, 1] == w.table_geom) & (w.object_of_geom[g[:, 0]] >= 0))))


@pytest.fixture(scope="module")
def ring_world():
    with _world_with(RING, RING_GRASP) as w:
        yield w


def test_every_large_class_has_a_hand_placed_grasp() -> None:
    assert set(LARGE) == set(GRASPS) == {"cardboard tube", "foam", "styrofoam", "coil of wire"}


@pytest.mark.parametrize("name", LARGE)
def test_the_large_standins_are_as_light_as_their_material(name: str) -> None:
    # (that they are large, longest extent > 0.33 m, is test_bench's seed-size test)
    cls = class_named(SINGLE_CLASSES, name)
    density = {"foam": (25.0, 40.0), "styrofoam": (15.0, 30.0)}  # polyurethane foam, expanded polystyrene
    for seed in range(20):
        entry = cls.build(np.random.default_rng(seed))
        if name in density:
            assert density[name][0] <= entry["density"] <= density[name][1]
        assert entry["density"] * volume(entry["shape"]) < 1.5  # mass [kg]: within the hand's load (2 kg a finger)


@pytest.mark.parametrize("name", LARGE)
def test_a_hand_placed_grasp_holds_every_instance_of_a_large_class(name: str) -> None:
    cls, how = class_named(SINGLE_CLASSES, name), GRASPS[name]
    outcomes = []
    for seed in INSTANCES:
        with _world_with(cls.build(np.random.default_rng(seed)), how) as w:
            r = run_trial(w, _hand_placed(w, how), fast=True)
            outcomes.append((seed, r.held, r.failure, round(r.clearance_shake, 3)))
    assert all(held for _, held, _, _ in outcomes), outcomes


def test_a_ring_held_by_its_rim_counts_as_held_only_once_lifted_clear(ring_world: SimWorld) -> None:
    w = ring_world
    grasp = _hand_placed(w, RING_GRASP)
    # lifted 15 cm and no further: the ring hangs from the hand, its far side still on the table
    w.reset(seed=0)
    short = run_trial(w, grasp, config=TrialConfig(max_lift_height=0.15), fast=True)
    assert not short.lifted and not short.held and short.failure == "lift"
    assert short.fingers_in_contact == 3 and short.clearance_lift < TrialConfig().min_clearance  # in the hand
    assert _touches_table(w)
    assert _rise(short) == pytest.approx(0.15, abs=0.01)
    # the default lifts on in 5 cm steps until the ring is clear: held, the palm well above 15 cm
    w.reset(seed=0)
    r = run_trial(w, grasp, fast=True)
    assert r.lifted and r.held and r.failure is None
    assert r.clearance_lift >= TrialConfig().min_clearance and not _touches_table(w)
    assert 0.15 + TrialConfig().lift_step - 0.01 < _rise(r) < TrialConfig().max_lift_height + 0.01


def test_an_ordinary_grasp_still_lifts_fifteen_centimetres(world: SimWorld) -> None:  # noqa: F811
    world.reset(seed=0)
    r = run_trial(world, Grasp(_grasp_q(world), spread="power", opening=0.5), fast=True)
    assert r.held and r.clearance_lift > 0.08  # the box is clear after the first 15 cm
    assert _rise(r) == pytest.approx(TrialConfig().lift_height, abs=0.01)
