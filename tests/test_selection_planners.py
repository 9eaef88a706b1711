"""The orthogonal and componentwise planners (seed 002) and the random baseline."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import stairgrasp.services.selection as selection
from stairgrasp.services.robot_model.hand import Sphere
from stairgrasp.services.selection import (ComponentwiseConfig, HandGeometry, OrthogonalConfig, SelectionError,
                                           best_component, componentwise_grasps, line_models, orthogonal_grasps,
                                           principal_axes, random_choice, random_ranking, stack_poses)

GEOM = HandGeometry(grasp_sphere=Sphere(0.05, 0.05), region_sphere=Sphere(0.10, 0.10),
                    fingertip_extension_open=0.10, fingertip_extension_closed=0.06, hand_half_height=0.05)


def _box(rng, centre, R, size, n=3000) -> np.ndarray:
    """Points filling a box of edge lengths ``size`` (3,) [m] with axes the columns of R."""
    return centre + rng.uniform(-0.5, 0.5, (n, 3)) * size @ R.T


def _bar(rng, a, b, width, n) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + (b - a) * rng.uniform(0, 1, (n, 1)) + rng.uniform(-width / 2, width / 2, (n, 3))


def test_all_names_resolve() -> None:
    for name in selection.__all__:
        assert getattr(selection, name) is not None


def test_box_is_approached_along_its_second_axis_closing_across_its_thinnest() -> None:
    rng = np.random.default_rng(0)
    yaw = 0.4
    R = Rotation.from_euler("z", yaw).as_matrix()
    # Columns of R: the box's x (middle, 10 cm), y (thin, 5 cm) axes; world z is the long, 20 cm axis.
    centre = np.array([0.6, 0.1, 0.85])
    pts = _box(rng, centre, R, np.array([0.10, 0.05, 0.20]))
    targets = orthogonal_grasps(pts, GEOM)
    first = targets[0].T_world_palm
    x, y, out = first[:3, 0], first[:3, 1], first[:3, 2]
    middle, thin, long = R[:, 0], R[:, 1], np.array([0.0, 0.0, 1.0])
    assert targets[0].axis_order == (0, 1, 2)
    assert abs(out @ middle) > 0.99                        # approach along the second axis
    assert abs(x @ thin) > 0.99                            # fingers close across the thinnest dimension
    assert y @ long > 0.99                                 # hand Y on the first axis, vertical up
    away = np.r_[centre[:2] / np.linalg.norm(centre[:2]), 0.0]  # horizontal, from the base at the origin
    assert out @ away > 0                                   # from the robot's side
    # Palmar distance (seed 002 Algorithm 1): the palm sits at the box's extent, 5 cm from its middle.
    assert targets[0].palmar_distance == pytest.approx(0.05, abs=0.003)
    np.testing.assert_allclose(first[:3, 3], centre - 0.05 * out, atol=0.005)
    np.testing.assert_allclose(first[:3, :3].T @ first[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(first[:3, :3]) == pytest.approx(1.0)


def test_alternatives_switch_the_approach_axis_and_never_come_from_below() -> None:
    rng = np.random.default_rng(1)
    pts = _box(rng, np.array([0.6, 0.0, 0.85]), np.eye(3), np.array([0.10, 0.05, 0.20]))
    targets = orthogonal_grasps(pts, GEOM)
    poses = stack_poses(targets)
    assert poses.shape == (len(targets), 4, 4)
    assert np.all(poses[:, 2, 2] <= OrthogonalConfig().max_out_up)
    approach_axes = [t.axis_order[1] for t in targets]
    assert approach_axes[0] == 1 and approach_axes[1] != 1     # the first fallback approaches along another axis
    pa = principal_axes(pts)
    # Approaching along the vertical long axis: only from above survives.
    from_long = [t for t in targets if t.axis_order[1] == 0]
    assert from_long and all(t.T_world_palm[:3, 2] @ pa.axes[0] * np.sign(pa.axes[0][2]) < -0.99 for t in from_long)
    # Approaching back towards the robot (from the far side) is discarded.
    assert all(t.T_world_palm[0, 2] > -0.5 for t in targets)
    with pytest.raises(SelectionError, match="points"):
        orthogonal_grasps(pts[:2], GEOM)


def _purity(labels_true: np.ndarray, chosen: np.ndarray) -> tuple[float, int]:
    counts = np.bincount(labels_true[chosen])
    return counts.max() / counts.sum(), int(np.argmax(counts))


def _shapes():
    rng = np.random.default_rng(5)
    L = [_bar(rng, [0.50, 0.0, 0.8], [0.75, 0.0, 0.8], 0.03, 600),
         _bar(rng, [0.50, 0.015, 0.8], [0.50, 0.2, 0.8], 0.03, 480)]
    U = [_bar(rng, [0.50, 0.0, 0.8], [0.74, 0.0, 0.8], 0.03, 500),
         _bar(rng, [0.50, 0.02, 0.8], [0.50, 0.2, 0.8], 0.03, 400),
         _bar(rng, [0.74, 0.02, 0.8], [0.74, 0.2, 0.8], 0.03, 400)]
    dirs = {"L": [np.array([1.0, 0, 0]), np.array([0, 1.0, 0])],
            "U": [np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 1.0, 0])]}
    return {"L": L, "U": U}, dirs


@pytest.mark.parametrize("shape", ["L", "U"])
def test_componentwise_splits_bent_shapes_into_their_bars(shape: str) -> None:
    bars, dirs = _shapes()
    pts = np.concatenate(bars[shape])
    truth = np.concatenate([np.full(len(b), i) for i, b in enumerate(bars[shape])])
    for seed in (0, 1):
        models, labels = line_models(pts, seed=seed)
        # Every bar is explained by a line model along it.
        for i, bar in enumerate(bars[shape]):
            on_bar = [m for m in models if abs(m.direction @ dirs[shape][i]) > np.cos(np.deg2rad(15))
                      and np.linalg.norm(m.centroid - bar.mean(axis=0)) < 0.1]
            assert on_bar, f"{shape} bar {i} has no line model along it (seed {seed})"
        comp = best_component(pts, seed=seed)
        purity, bar = _purity(truth, comp.indices)
        assert purity >= 0.85
        axis = principal_axes(comp.points).axes[0]
        assert abs(axis @ dirs[shape][bar]) > np.cos(np.deg2rad(15))
        # The grasp is planned on that bar: the palm closes across it, not across the whole shape.
        _, targets = componentwise_grasps(pts, GEOM, seed=seed)
        mid = targets[0].midpoint_world
        assert np.linalg.norm(mid - bars[shape][bar].mean(axis=0)) < 0.06


def test_componentwise_is_deterministic_for_a_seed() -> None:
    bars, _ = _shapes()
    pts = np.concatenate(bars["U"])
    a, b = best_component(pts, seed=4), best_component(pts, seed=4)
    np.testing.assert_array_equal(a.indices, b.indices)
    with pytest.raises(SelectionError, match="prune_ratio"):
        ComponentwiseConfig(prune_ratio=1.5)


def test_orthogonal_on_the_whole_U_misses_while_componentwise_hits_material() -> None:
    bars, _ = _shapes()
    pts = np.concatenate(bars["U"])
    whole = orthogonal_grasps(pts, GEOM)[0]
    _, parts = componentwise_grasps(pts, GEOM, seed=0)
    def material_near(p: np.ndarray) -> int:
        return int(np.sum(np.linalg.norm(pts - p, axis=1) < 0.03))
    # The U's centroid is empty space (seed 002 section III.A); the component's midpoint is on a bar.
    assert material_near(whole.midpoint_world) == 0
    assert material_near(parts[0].midpoint_world) > 20


def test_random_baseline_is_uniform_over_feasible_and_seeded() -> None:
    feasible = np.zeros(20, dtype=bool)
    feasible[[2, 5, 11, 17]] = True
    picks = [random_choice(feasible, seed=s) for s in range(400)]
    assert set(picks) == {2, 5, 11, 17}
    counts = np.bincount(picks, minlength=20)[[2, 5, 11, 17]]
    assert counts.min() > 60  # expected 100 each
    assert random_choice(feasible, seed=9) == random_choice(feasible, seed=9)
    ranking = random_ranking(feasible, seed=1)
    assert sorted(ranking.tolist()) == [2, 5, 11, 17]
    with pytest.raises(SelectionError, match="no feasible"):
        random_choice(np.zeros(3, dtype=bool))
