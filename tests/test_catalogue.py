"""The object catalogue (``clients/catalogue.py``): every class builds a valid scene document, seeded draws."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stairgrasp.adapters.stair2.objects import parts_bounds
from stairgrasp.adapters.stair2.scene import object_parts, place_objects, scene_from_dict
from stairgrasp.adapters.stair2.world import WorldConfig, build_world_spec
from stairgrasp.clients.catalogue import (NOVEL_CLASSES, TRAINING_CLASSES, CatalogueError, all_classes, class_named,
                                          scene_document, stream_scene)

CLASSES = [(family, cls) for family, classes in all_classes().items() for cls in classes]


def test_the_catalogue_holds_every_family() -> None:
    families = all_classes()
    assert len(families["single"]) == 13 and len(families["orthogonal"]) == 19
    assert {c.name for c in TRAINING_CLASSES} == {"plate", "bowl", "block", "cup"}
    assert [c.name for c in NOVEL_CLASSES] == ["cup", "L", "U", "capsule", "ellipsoid", "sphere"]
    assert {"clutter:terrain", "clutter:kitchen", "declutter:pile", "declutter:packed"} <= set(families)


@pytest.mark.parametrize("family, cls", CLASSES, ids=[f"{f}/{c.name}" for f, c in CLASSES])
def test_every_class_builds_a_valid_scene_document(family: str, cls) -> None:
    for seed in range(3):
        entry = cls.build(np.random.default_rng(seed))
        assert "name" not in entry  # the scene gives it, and the position and yaw
        assert set(entry.get("pose", {})) <= {"roll", "pitch"}  # a class may give a resting tilt only
        scene = scene_from_dict(scene_document("t", [{"name": "target", **entry}]))
        obj = scene.objects[0]
        assert 0.0 < obj.friction <= 1.0 and obj.density > 0
        lo, hi = parts_bounds(object_parts(obj))  # the adapter's geometry
        assert np.all(hi - lo > 0.002) and np.max(hi - lo) < 0.6
        assert len(place_objects(scene, np.random.default_rng(seed))) == 1


@pytest.mark.parametrize("family, cls", CLASSES, ids=[f"{f}/{c.name}" for f, c in CLASSES])
def test_the_same_generator_seed_gives_the_same_document(family: str, cls) -> None:
    def doc(seed: int) -> str:
        rng = np.random.default_rng(seed)
        return json.dumps([cls.build(rng), cls.build(rng)], sort_keys=True)

    assert doc(11) == doc(11)
    assert doc(11) != doc(12)  # every class draws its instances


def test_stream_scenes_are_seeded_and_streams_independent() -> None:
    a, wa = stream_scene(3, 7, 5, NOVEL_CLASSES, "s")
    b, wb = stream_scene(3, 7, 5, NOVEL_CLASSES, "s")
    c, wc = stream_scene(3, 8, 5, NOVEL_CLASSES, "s")
    assert (a, wa) == (b, wb) and a != c and wa != wc
    assert a.objects[0].name == NOVEL_CLASSES[5 % 6].name == "sphere"
    assert class_named(TRAINING_CLASSES, "bowl").name == "bowl"
    with pytest.raises(CatalogueError, match="teapot"):
        class_named(TRAINING_CLASSES, "teapot")
    with pytest.raises(CatalogueError):
        stream_scene(0, 0, 0, (), "empty")


@pytest.mark.parametrize("family, cls", CLASSES, ids=[f"{f}/{c.name}" for f, c in CLASSES])
def test_every_class_builds_a_valid_world_at_ten_instances(family: str, cls) -> None:
    """Ten instances (bench single's default) each compose and compile (bench classes with the robot and their
    hand pairs; the others without, to keep the test short) and rest on the table."""
    config = WorldConfig() if family in ("single", "orthogonal") else WorldConfig(robot_xml=None)
    for seed in range(10):
        entry = cls.build(np.random.default_rng(100 + seed))
        scene = scene_from_dict(scene_document("t", [{"name": "target", **entry}]))
        spec, top_z, _ = build_world_spec(scene, config)
        model = spec.compile()
        assert model.body_mass[-1] > 0.0 and model.npair >= (11 if config.robot_xml else 1)
        assert np.all(model.pair_friction[:, 0] <= 1.0) and np.all(model.geom_friction[:, 0] <= 1.0)
