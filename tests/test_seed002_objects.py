"""Seed 002's 19 objects (its Table I, ``ORTHOGONAL_OBJECTS``) are what the seed says they were: "of appropriate
size for the Barrett Hand, such that pinching or caging grasps would not be required" (section II-C), so a wrap
placed by hand holds every object; and the seed's own success test, "the object was raised up and lowered down
over the course of ten seconds" (``TrialConfig(test="raise_lower")``), judges beside today's lift and shake."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from stairgrasp.adapters.stair2.objects import parts_bounds
from stairgrasp.adapters.stair2.robot import STAIR2
from stairgrasp.adapters.stair2.scene import object_parts, scene_from_dict
from stairgrasp.adapters.stair2.trials import (TRIAL_TESTS, ArmKinematics, Grasp, TrialConfig, TrialError,
                                               TrialResult, run_trial)
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients.catalogue import ORTHOGONAL_OBJECTS, class_named, scene_document, volume

from test_bench import _run
from test_large_standins import OBJECT_XY, _rise
from test_stair2_trials import _top_down

INSTANCES = (0, 1, 2)  # generator seeds of the instances tried
SEED_TEST = TrialConfig(test="raise_lower")
NAMES = tuple(c.name for c in ORTHOGONAL_OBJECTS)


@dataclass(frozen=True)
class Wrap:
    """A top-down power grasp closing along world x (``_top_down``) on an object at ``OBJECT_XY`` turned by ``yaw``
    [rad] about z: the palm over the centre of the object's footprint, or of its convex part ``part`` (the L's
    post, an arm of the upright U, the slingshot's handle, the plush man's belly), ``gap`` [m] above the object's
    top, the fingers preshaped at ``opening`` (0 open .. 1 closed)."""

    yaw: float
    gap: float
    opening: float
    part: int | None = None


ACROSS = math.pi / 2  # the object's y onto world x: the hand closes across the object's y
WRAPS = {
    "1 L-shaped wood": Wrap(0.0, 0.02, 0.3, part=1),  # its post, upright over the foot
    "2 C-shaped wood": Wrap(0.0, 0.02, 0.3),  # lying flat: around both arms
    "3 pitcher": Wrap(0.0, 0.02, 0.3),
    "4 tea box": Wrap(0.0, 0.02, 0.5),  # across its 6-7 cm side
    "5 soap bottle": Wrap(0.0, 0.02, 0.3),
    "6 camera pouch": Wrap(ACROSS, 0.02, 0.4),  # across its 7-9 cm side
    "7 plush man": Wrap(0.0, 0.02, 0.45, part=0),  # the torso below the arms (its belly), across it
    "8 wine glass": Wrap(0.0, 0.02, 0.3),
    "9 tripod": Wrap(ACROSS, 0.02, 0.5),  # across the folded legs
    "10 slingshot": Wrap(0.0, 0.015, 0.6, part=0),  # the handle
    "11 wide box": Wrap(0.0, 0.02, 0.5),
    "12 generic box": Wrap(0.0, 0.02, 0.5),
    "13 phone": Wrap(0.0, 0.02, 0.5),  # the handset on its back, across its width
    "14 tall box": Wrap(0.0, 0.02, 0.3),
    "15 powerstrip": Wrap(0.0, 0.02, 0.5),  # across its width
    "16 U-shaped wood": Wrap(ACROSS, 0.01, 0.3, part=1),  # one upright arm, across the U's depth
    "17 tri-corner wood": Wrap(0.0, 0.02, 0.3),  # the corner
    "18 full beer can": Wrap(0.0, 0.02, 0.3),
    "19 coil of wire": Wrap(0.0, 0.02, 0.3),  # the whole coil, across its diameter
}


def _world_with(entry: dict, yaw: float) -> SimWorld:
    """A world (robot, table) holding ``entry`` as ``target`` at ``OBJECT_XY`` turned by ``yaw``, in the class's
    resting tilt (its ``pose`` roll / pitch)."""
    pose = {**entry.get("pose", {}), "x": OBJECT_XY[0], "y": OBJECT_XY[1], "yaw": yaw}
    doc = scene_document("seed002", [{"name": "target", **entry, "pose": pose}])
    return SimWorld.from_scene(scene_from_dict(doc), seed=0)


def _hand_placed(w: SimWorld, how: Wrap) -> Grasp:
    """The wrap ``how`` on the target as it rests now (its settled pose and its parts' sizes), arm joints by IK
    from the robot's ready pose."""
    parts = object_parts(w.scene.objects[0])
    lo, hi = parts_bounds(parts)
    p_lo, p_hi = (lo, hi) if how.part is None else parts_bounds(parts[how.part:how.part + 1])
    T = w.object_poses()["target"]
    p = T[:3, :3] @ np.array([(p_lo[0] + p_hi[0]) / 2, (p_lo[1] + p_hi[1]) / 2, 0.0]) + T[:3, 3]
    p[2] = T[2, 3] + hi[2] - lo[2] + how.gap  # over the object's top
    q, converged = ArmKinematics(w).solve(np.asarray(STAIR2.ready_q), _top_down(p))
    assert converged, f"no IK for the palm at {np.round(p, 3).tolist()}"
    return Grasp(q, "power", how.opening)


def _try(name: str, seed: int, config: TrialConfig) -> TrialResult:
    cls, how = class_named(ORTHOGONAL_OBJECTS, name), WRAPS[name]
    with _world_with(cls.build(np.random.default_rng(seed)), how.yaw) as w:
        return run_trial(w, _hand_placed(w, how), config=config, fast=True)


def test_every_seed_002_object_has_a_hand_placed_wrap() -> None:
    assert set(WRAPS) == set(NAMES) and len(NAMES) == 19
    assert [int(n.split()[0]) for n in NAMES] == list(range(1, 20))  # the seed's indices, in its order


@pytest.mark.parametrize("name", NAMES)
def test_the_seed_002_objects_are_hand_sized_and_as_heavy_as_their_material(name: str) -> None:
    cls = class_named(ORTHOGONAL_OBJECTS, name)
    for seed in range(10):
        entry = cls.build(np.random.default_rng(seed))
        scene = scene_from_dict(scene_document("t", [{"name": "target", **entry}]))
        lo, hi = parts_bounds(object_parts(scene.objects[0]))
        mass = entry["density"] * volume(entry["shape"])  # [kg]
        assert 0.05 < mass < 0.8, (seed, mass)  # household objects, well within the hand's load
        assert entry["friction"] <= 0.9
        assert max(hi - lo) < 0.33  # the hand wraps it or a part of it (seed 000: "medium" is up to 3 hands)
        assert hi[2] - lo[2] >= 0.026  # tall enough for the fingertips to close on its sides (no pinch)


def test_the_seed_002_poses_are_the_ones_the_seed_describes() -> None:
    def rest(name: str) -> tuple[np.ndarray, np.ndarray]:
        entry = class_named(ORTHOGONAL_OBJECTS, name).build(np.random.default_rng(0))
        scene = scene_from_dict(scene_document("t", [{"name": "target", **entry}]))
        lo, hi = parts_bounds(object_parts(scene.objects[0]))
        return hi - lo, entry["shape"]

    (l_size, l_shape), (c_size, c_shape), (u_size, u_shape) = (rest(n) for n in NAMES[:2] + NAMES[15:16])
    assert l_size[2] == pytest.approx(l_shape["length"]) and l_shape["type"] == "L"  # the post up, on its foot
    assert c_size[2] == pytest.approx(c_shape["thickness"]) and c_shape["type"] == "C"  # lying flat
    assert u_size[2] == pytest.approx(u_shape["length"]) and u_shape["type"] == "U"  # on its base bar, arms up


def test_the_upright_l_rests_on_its_foot_after_settling() -> None:
    entry = class_named(ORTHOGONAL_OBJECTS, NAMES[0]).build(np.random.default_rng(0))
    with _world_with(entry, 0.7) as w:
        w.step(500)  # 1 s more after the reset's settling
        T = w.object_poses()["target"]
        assert T[2, 2] > 0.99  # still standing as placed
        assert w.object_lowest_z()[0] - w.table_top_z == pytest.approx(0.0, abs=0.003)
        assert np.linalg.norm(w.data.cvel[w._obj_body[0]]) < 1e-2


@pytest.mark.parametrize("name", NAMES)
def test_a_hand_placed_wrap_holds_every_seed_002_object_by_both_tests(name: str) -> None:
    outcomes = []
    for seed in INSTANCES:
        for config in (SEED_TEST, TrialConfig()):
            r = _try(name, seed, config)
            outcomes.append((seed, r.test, r.held, r.failure, round(r.clearance_shake, 3)))
    assert all(held for _, _, held, _, _ in outcomes), outcomes


def test_the_seed_test_raises_fifteen_centimetres_and_lowers_ten_over_ten_seconds() -> None:
    seed_test = _try("5 soap bottle", 0, SEED_TEST)
    ours = _try("5 soap bottle", 0, TrialConfig())
    assert seed_test.test == "raise_lower" and ours.test == "lift_shake"
    assert seed_test.held and seed_test.lifted and seed_test.failure is None
    assert seed_test.clearance_lift > 0.12  # at the top: about 15 cm up, less the slack of the grasp
    assert seed_test.clearance_shake == pytest.approx(seed_test.clearance_lift - 0.10, abs=0.01)  # 10 cm down
    assert _rise(seed_test) == pytest.approx(0.15, abs=0.01)
    end_up = seed_test.palm_path[-1, 3] - seed_test.T_world_palm_close[2, 3]
    assert 0.0 < end_up < 0.06  # it ends about 5 cm above where the hand closed
    assert seed_test.sim_time > ours.sim_time + 6.0  # 5 s up, 5 s down instead of a 1 s lift, hold and shake


def test_the_seed_test_fails_a_grasp_that_holds_nothing() -> None:
    cls = class_named(ORTHOGONAL_OBJECTS, "18 full beer can")
    with _world_with(cls.build(np.random.default_rng(0)), 0.0) as w:
        T = w.object_poses()["target"]
        q, ok = ArmKinematics(w).solve(np.asarray(STAIR2.ready_q), _top_down(T[:3, 3] + [0.0, 0.15, 0.14]))
        assert ok
        r = run_trial(w, Grasp(q, "power", 0.3), config=SEED_TEST, fast=True)  # 15 cm beside the can
    assert not r.lifted and not r.held and r.failure == "close" and r.object is None


def test_the_trial_test_option_is_validated() -> None:
    assert TRIAL_TESTS == ("lift_shake", "raise_lower") and TrialConfig().test == "lift_shake"
    for bad, match in (({"test": "shake"}, "test must be one of"), ({"test": None}, "test must be one of"),
                       ({"raise_s": 0.0}, "raise_s"), ({"lower_s": -1.0}, "lower_s"),
                       ({"lower_height": -0.01}, "lower_height"),
                       ({"test": "raise_lower", "lower_height": 0.2}, "below where the hand closed")):
        with pytest.raises(TrialError, match=match):
            TrialConfig(**bad)
    assert TrialConfig(lift_height=0.001).lower_height == 0.10  # today's test never lowers: no constraint there


def test_bench_orthogonal_judges_by_the_seed_test_with_ours_beside_it(tmp_path: Path) -> None:
    result = _run("orthogonal", tmp_path, trials=1, seed=0)  # object 1, one trial a planner
    assert result["criterion"] == "raise_lower"
    for r in result["records"]:  # today's test judged the executed plan again in the second world
        assert r["second"] is None or (r["second"]["test"] == "lift_shake" and r["second"]["executed"])
        if r["second"] is not None and not r["second"]["held"]:
            assert r["second"]["failure"]
    for pl, g in result["per_planner"].items():
        held = [bool((r["second"] or {}).get("held")) for r in result["records"] if r["strategy"] == pl]
        assert g["lift_shake_rate"] == sum(held) / len(held)
        assert set(result["per_object"][pl]["1 L-shaped wood"]) >= {"success_rate", "lift_shake_rate"}
    header = result["markdown"].splitlines()[2]
    assert "orthogonal: seed's test | orthogonal: lift & shake | seed 002 orthogonal" in header
    assert "raised up and lowered down" in result["markdown"]
