"""Perception on frames of the simulated STAIR 2 (adapters.stair2: SimWorld + its time-of-flight camera)."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.services.perception import perceive


@pytest.mark.parametrize("seed", [0, 1])
def test_kitchen_scene_objects_are_found_on_the_table(seed: int) -> None:
    with SimWorld.from_scene("table_kitchen", seed=seed) as world:
        world.step(300)  # let the objects settle
        frame = world.capture()
        positions = world.object_positions()
        table_z = world.table_top_z
    result = perceive(frame)
    assert result.plane.offset == pytest.approx(table_z, abs=0.005) and result.plane.tilt < np.deg2rad(1.0)
    assert len(result.segments) == len(positions)
    centroids = np.array([s.centroid for s in result.segments])
    d_xy = np.linalg.norm(centroids[:, None, :2] - positions[None, :, :2], axis=2)
    assert sorted(np.argmin(d_xy, axis=1).tolist()) == list(range(len(positions)))
    assert d_xy.min(axis=1).max() < 0.03
    gp = result.grasp_points
    assert 0 < gp.n_top <= 20 and len(gp) <= gp.n_top + len(result.segments) and np.all(gp.segment_ids >= 0)
    assert np.all(result.heights[gp.point_indices] > 0.01)  # on objects, above the table
