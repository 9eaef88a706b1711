"""Touching objects apart (issue #28 item 6): the split stage of ``segment.py`` on simulated SwissRanger frames.

Every frame is a ``SimWorld`` capture through its time-of-flight camera (seeded noise), with the geom each ray hit
as ground truth. The pairs touch (or stand 1 cm apart) where the camera sees the contact obliquely: a crease or a
step between them, or the gap. Faces flush with each other (two boxes of one height side by side, fronts in one
plane) or a contact plane seen edge on show little or no boundary in a depth frame and mostly stay one segment
(the segment module's docstring); no test asks otherwise.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
import pytest

from stairgrasp.adapters.stair2.scene import scene_from_dict
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.clients.catalogue import scene_document
from stairgrasp.services.perception import (
    ConfigError,
    InvalidDepthError,
    PerceptionConfig,
    PerceptionError,
    SegmentConfig,
    perceive,
    perceive_geometry,
)
from stairgrasp.services.perception.segment import SensorView, SplitConfig, segment_objects

COARSE = PerceptionConfig(segment=SegmentConfig(split=SplitConfig(enabled=False)))


def _box(sx: float, sy: float, sz: float) -> dict:
    return {"type": "box", "size": [sx, sy, sz]}


def _cylinder(radius: float, height: float) -> dict:
    return {"type": "cylinder", "radius": radius, "height": height}


def _half_width(shape: dict, yaw: float, u: np.ndarray) -> float:
    """Half the footprint's width along the unit direction u (2,) [m] (box: its support function)."""
    if shape["type"] == "cylinder":
        return shape["radius"]
    hx, hy = shape["size"][0] / 2.0, shape["size"][1] / 2.0
    return hx * abs(u @ (math.cos(yaw), math.sin(yaw))) + hy * abs(u @ (-math.sin(yaw), math.cos(yaw)))


def _pair(a: dict, b: dict, gap: float, along_deg: float, rng: np.random.Generator) -> list[dict]:
    """Objects a and b (shapes) side by side as the camera (looking along +x) sees them: b next to a in the
    direction ``along_deg`` from +x (90: straight beside it; 75: a little further away too, so that the camera
    sees the contact obliquely), ``gap`` [m] between their footprints, the pair turned by a seeded +-0.25 rad and
    moved +-2 cm."""
    turn = float(rng.uniform(-0.25, 0.25))
    centre = np.array([0.62, 0.0]) + rng.uniform(-0.02, 0.02, 2)
    phi = math.radians(along_deg) + turn
    u = np.array([math.cos(phi), math.sin(phi)])
    distance = _half_width(a, turn, u) + _half_width(b, turn, -u) + gap
    pa = centre - 0.5 * distance * u
    pb = centre + 0.5 * distance * u
    return [{"name": name, "shape": shape, "density": 600.0, "friction": 0.8,
             "pose": {"x": round(float(p[0]), 5), "y": round(float(p[1]), 5), "yaw": round(turn, 5)}}
            for name, shape, p in (("a", a, pa), ("b", b, pb))]


def _single(shape: dict, rng: np.random.Generator) -> list[dict]:
    x, y = 0.62 + rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05)
    yaw = float(rng.uniform(-math.pi, math.pi))
    return [{"name": "a", "shape": shape, "density": 600.0, "friction": 0.8,
             "pose": {"x": round(float(x), 5), "y": round(float(y), 5), "yaw": round(yaw, 5)}}]


def _capture(objects: list[dict], seed: int):
    """(frame, truth (H, W) int: the object each pixel's ray hit first, -1 for anything else) after settling."""
    scene = scene_from_dict(scene_document("touching", objects))
    with SimWorld.from_scene(scene, seed=seed) as world:
        world.step(200)
        mujoco.mj_forward(world.model, world.data)
        frame, geom, _ = world.camera.capture_with_truth(world.data)
        truth = np.where(geom >= 0, world.object_of_geom[np.maximum(geom, 0)], -1)
    return frame, truth


def _owners(geometry, truth: np.ndarray) -> list[tuple[int, float]]:
    """Per segment: (the object most of its points hit, that share of its points)."""
    hit = truth[geometry.cloud.pixels[:, 1], geometry.cloud.pixels[:, 0]]
    out = []
    for seg in geometry.segments:
        ids, counts = np.unique(hit[seg.indices], return_counts=True)
        out.append((int(ids[np.argmax(counts)]), float(counts.max() / counts.sum())))
    return out


PAIRS = {  # shapes, gap [m], direction [deg]
    # 10 and 7 cm tall, 6 and 9 cm deep: the lower box's top meets the taller one's side in a crease
    "two boxes touching": (_box(0.06, 0.08, 0.10), _box(0.09, 0.08, 0.07), 0.0, 75.0),
    "box against a cylinder": (_box(0.06, 0.08, 0.10), _cylinder(0.035, 0.12), 0.0, 75.0),
    "two cylinders touching": (_cylinder(0.035, 0.12), _cylinder(0.04, 0.09), 0.0, 75.0),
    "box 1 cm from a smaller box": (_box(0.08, 0.10, 0.10), _box(0.04, 0.05, 0.05), 0.01, 95.0),
}
SEEDS = (0, 1, 2)


@functools.lru_cache(maxsize=None)
def _pair_frame(name: str, seed: int):
    a, b, gap, along = PAIRS[name]
    return _capture(_pair(a, b, gap, along, np.random.default_rng(seed)), seed)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", list(PAIRS))
def test_touching_pair_is_split_into_its_two_objects(name: str, seed: int) -> None:
    frame, truth = _pair_frame(name, seed)
    assert np.bincount(truth[truth >= 0], minlength=2).min() >= 60  # both in view
    geometry = perceive_geometry(frame.depth, frame.K, frame.T_world_camera)
    owners = _owners(geometry, truth)
    assert len(owners) == 2, owners
    assert sorted(o for o, _ in owners) == [0, 1], owners
    assert min(share for _, share in owners) >= 0.9, owners


@pytest.mark.parametrize("name", list(PAIRS))
def test_the_voxel_stage_alone_joins_the_pairs(name: str) -> None:
    """The frames above are the case the split is for: without it, the pair is one segment (in most of them: a
    1 cm gap falls between two voxels now and then)."""
    joined = 0
    for seed in SEEDS:
        frame, truth = _pair_frame(name, seed)
        coarse = perceive_geometry(frame.depth, frame.K, frame.T_world_camera, COARSE)
        joined += len(coarse.segments) == 1 and _owners(coarse, truth)[0][1] < 0.9
    assert joined >= len(SEEDS) - 1


SINGLES = {
    "box": _box(0.07, 0.12, 0.09),
    "cylinder": _cylinder(0.045, 0.14),
    "bowl": {"type": "bowl", "radius": 0.08, "height": 0.065, "base_radius": 0.045, "wall": 0.006},
    "cup": {"type": "cup", "radius": 0.042, "height": 0.10, "wall": 0.005},
    "ring": {"type": "ring", "radius": 0.10, "tube_radius": 0.02},
    "L-shaped bar": {"type": "L", "length": 0.17, "width": 0.04, "thickness": 0.035},
}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", list(SINGLES))
def test_a_single_object_stays_one_segment(name: str, seed: int) -> None:
    frame, truth = _capture(_single(SINGLES[name], np.random.default_rng(100 + seed)), seed)
    geometry = perceive_geometry(frame.depth, frame.K, frame.T_world_camera)
    owners = _owners(geometry, truth)
    assert len(owners) == 1, owners
    assert owners[0][0] == 0 and owners[0][1] >= 0.97
    # and it holds the whole object: every point of it above the support
    hit = truth[geometry.cloud.pixels[:, 1], geometry.cloud.pixels[:, 0]]
    above = np.count_nonzero((hit == 0) & (geometry.heights > SegmentConfig().plane_margin))
    assert above >= 60 and geometry.segments[0].n_points >= 0.98 * above


@pytest.fixture(scope="module")
def pair_frame():
    return _pair_frame("box against a cylinder", 0)


def test_split_is_deterministic_and_grasp_points_follow_it(pair_frame) -> None:
    frame, truth = pair_frame
    first, again = perceive(frame), perceive(frame)
    np.testing.assert_array_equal(first.point_segment, again.point_segment)
    assert len(first.segments) == 2
    # every grasp point lies on the segment it names, and that segment is one object
    gp = first.grasp_points
    np.testing.assert_array_equal(first.point_segment[gp.point_indices], gp.segment_ids)
    hit = truth[first.cloud.pixels[:, 1], first.cloud.pixels[:, 0]]
    for sid in np.unique(gp.segment_ids):
        ids, counts = np.unique(hit[first.segments[sid].indices], return_counts=True)
        assert counts.max() / counts.sum() >= 0.9


def test_no_view_or_disabled_split_keeps_the_coarse_segments(pair_frame) -> None:
    frame, _ = pair_frame
    geometry = perceive_geometry(frame.depth, frame.K, frame.T_world_camera, COARSE)
    p = geometry.cloud.points_world
    without_view = segment_objects(p, geometry.plane)
    np.testing.assert_array_equal(without_view[0], geometry.point_segment)
    view = SensorView(frame.K, frame.T_world_camera, geometry.cloud.pixels, geometry.cloud.image_shape)
    disabled = segment_objects(p, geometry.plane, COARSE.segment, view)
    np.testing.assert_array_equal(disabled[0], geometry.point_segment)
    split = segment_objects(p, geometry.plane, SegmentConfig(), view)
    assert len(split[1]) == 2 and len(disabled[1]) == 1
    # the split only divides coarse segments: each new segment lies inside one old one
    for seg in split[1]:
        assert np.unique(geometry.point_segment[seg.indices]).size == 1


def test_bad_split_settings_and_views_are_refused(pair_frame) -> None:
    for bad in ({"window": 0}, {"radius": 0.0}, {"link": 0.001}, {"max_cut_affinity": 1.5}, {"min_part": 0},
                {"concavity_scale": 0.0}, {"max_depth": 9}, {"occlusion_margin": -0.01}):
        with pytest.raises(ConfigError):
            SplitConfig(**bad)
    assert issubclass(ConfigError, PerceptionError)
    frame, _ = pair_frame
    geometry = perceive_geometry(frame.depth, frame.K, frame.T_world_camera, COARSE)
    pixels, shape = geometry.cloud.pixels, geometry.cloud.image_shape
    with pytest.raises(InvalidDepthError):
        SensorView(frame.K, frame.T_world_camera, pixels.astype(np.float32), shape)
    with pytest.raises(InvalidDepthError):
        SensorView(frame.K, frame.T_world_camera, pixels + np.array([shape[1], 0]), shape)
    with pytest.raises(InvalidDepthError):
        segment_objects(geometry.cloud.points_world, geometry.plane, SegmentConfig(),
                        SensorView(frame.K, frame.T_world_camera, pixels[:-1], shape))
