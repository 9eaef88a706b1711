"""The object features (services/selection/object_features.py) on hand-made clouds, degenerate clouds, and the
model file's feature-set check."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from stairgrasp.services.robot_model.hand import Sphere
from stairgrasp.services.robot_model.hand_geometry import HandGeometry
from stairgrasp.services.selection import (FEATURE_NAMES, OBJECT_FEATURE_NAMES, SelectionError, compute_features,
                                           feature_names, feature_set_config, load_model, save_model, train)
from stairgrasp.services.selection.service import SelectionHandler

GEOM = HandGeometry(grasp_sphere=Sphere(0.05, 0.05), region_sphere=Sphere(0.10, 0.10),
                    fingertip_extension_open=0.10, fingertip_extension_closed=0.06, hand_half_height=0.05)
FULL = feature_set_config("full")
COL = {n: 22 + i for i, n in enumerate(OBJECT_FEATURE_NAMES)}
BOX = np.array([0.06, 0.20, 0.10])  # [m] narrow along world x, wide along world y
TOP = np.array([0.6, 0.0, 0.80])  # the box's top centre


def _box_scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points on a box's faces (label 0) and a table patch below it (label -1)."""
    rng = np.random.default_rng(seed)
    pts = []
    for axis in range(3):
        for side in (-0.5, 0.5):
            p = rng.uniform(-0.5, 0.5, (400, 3)) * BOX
            p[:, axis] = side * BOX[axis]
            pts.append(p)
    box = np.concatenate(pts) + TOP - [0, 0, BOX[2] / 2]
    table = np.c_[rng.uniform(0.3, 0.9, 800), rng.uniform(-0.3, 0.3, 800), np.full(800, TOP[2] - BOX[2])]
    table = table[np.abs(table[:, 1]) > 0.12]  # not under the box
    return np.concatenate([box, table]), np.r_[np.zeros(len(box), int), -np.ones(len(table), int)]


def _top_grasp(closing: np.ndarray, offset: np.ndarray = np.zeros(3)) -> np.ndarray:
    """A palm 4 cm above the box's top, out = down, closing along ``closing`` (horizontal)."""
    z = np.array([0.0, 0.0, -1.0])
    x = closing / np.linalg.norm(closing)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = TOP + [0, 0, 0.04] + offset
    return T


def _features(T: np.ndarray, openings: np.ndarray | None = None, labels: bool = True) -> np.ndarray:
    cloud, lab = _box_scene()
    T = np.asarray(T).reshape(-1, 4, 4)
    return compute_features(cloud, T, GEOM, FULL, openings=np.zeros(len(T)) if openings is None else openings,
                            labels=lab if labels else None)


def test_full_names_are_seed_then_contact_normals_then_object_features() -> None:
    names = feature_names(FULL)
    assert names[:19] == FEATURE_NAMES and names[22:] == OBJECT_FEATURE_NAMES and len(names) == 36


def test_centred_vs_off_centre_grasp() -> None:
    x = np.array([1.0, 0.0, 0.0])
    centred, across, along = _features(np.stack([_top_grasp(x), _top_grasp(x, [0, 0.06, 0]),
                                                 _top_grasp(x, [0.02, 0, 0])]))
    assert centred[COL["centroid_offset_x"]] < 0.005 and centred[COL["centroid_offset_y"]] < 0.005
    assert abs(across[COL["centroid_offset_y"]] - 0.06) < 0.005 and across[COL["centroid_offset_x"]] < 0.005
    assert abs(along[COL["centroid_offset_x"]] - 0.02) < 0.005
    assert 0.05 < centred[COL["centroid_offset_z"]] < 0.12  # the box's centre is ahead of the palm


def test_narrow_vs_wide_axis() -> None:
    narrow, wide = _features(np.stack([_top_grasp(np.array([1.0, 0, 0])), _top_grasp(np.array([0, 1.0, 0]))]))
    assert abs(narrow[COL["segment_extent_x"]] - BOX[0]) < 0.01 and abs(wide[COL["segment_extent_x"]] - BOX[1]) < 0.02
    assert narrow[COL["closing_axis_1"]] < 0.1 and wide[COL["closing_axis_1"]] > 0.9  # e_1 = the box's long side
    for f in (narrow, wide):  # the approach (down) lies along the box's middle axis (its 10 cm height)
        assert f[COL["approach_axis_2"]] > 0.9


def test_extent_against_aperture() -> None:
    T = np.stack([_top_grasp(np.array([1.0, 0, 0])), _top_grasp(np.array([0, 1.0, 0])),
                  _top_grasp(np.array([1.0, 0, 0]))])
    f = _features(T, openings=np.array([0.0, 0.0, 0.8]))
    np.testing.assert_allclose(f[:, COL["aperture"]], [0.15, 0.15, 0.03], atol=1e-12)
    assert f[0, COL["extent_over_aperture"]] < 0.5  # 6 cm in a 15 cm aperture
    assert f[1, COL["extent_over_aperture"]] > 1.2  # 20 cm: wider than the hand
    assert f[2, COL["extent_over_aperture"]] > 1.5  # 6 cm in a nearly closed hand


def test_labels_pick_the_target_segment_not_the_table() -> None:
    with_labels = _features(_top_grasp(np.array([1.0, 0, 0])))[0]
    local = _features(_top_grasp(np.array([1.0, 0, 0])), labels=False)[0]
    assert with_labels[COL["segment_log_points"]] == pytest.approx(np.log1p(2400))
    assert local[COL["segment_log_points"]] < with_labels[COL["segment_log_points"]]
    np.testing.assert_array_equal(with_labels[:22], local[:22])  # the 22 local features do not use labels


def test_no_segment_nearby_gives_the_documented_defaults() -> None:
    f = _features(_top_grasp(np.array([1.0, 0, 0]), [0, 0, 1.0]))[0]  # a metre above everything
    assert f[COL["centroid_offset_x"]] == f[COL["centroid_offset_y"]] == GEOM.region_sphere.radius
    assert f[COL["segment_extent_x"]] == 0.0 and f[COL["segment_log_points"]] == 0.0


def test_labels_must_match_the_cloud() -> None:
    cloud, lab = _box_scene()
    with pytest.raises(SelectionError, match="labels"):
        compute_features(cloud, _top_grasp(np.array([1.0, 0, 0]))[None], GEOM, FULL, openings=np.zeros(1),
                         labels=lab[:-1])


@settings(max_examples=40, deadline=None, derandomize=True)
@given(n=st.integers(0, 6), spread=st.sampled_from([0.0, 1e-12, 1e-3]), seed=st.integers(0, 2**16),
       labelled=st.booleans(), opening=st.floats(0.0, 1.0))
def test_degenerate_clouds_give_finite_features(n: int, spread: float, seed: int, labelled: bool,
                                                opening: float) -> None:
    rng = np.random.default_rng(seed)
    cloud = TOP + 0.03 * rng.normal(size=(1, 3)) + spread * rng.normal(size=(n, 3))  # n copies of ~one point
    labels = rng.integers(-1, 2, n) if labelled else None
    T = np.stack([_top_grasp(np.array([1.0, 0, 0])), _top_grasp(np.array([0, 1.0, 0]), [0, 0, -0.04])])
    f = compute_features(cloud, T, GEOM, FULL, openings=np.full(2, opening), labels=labels)
    assert f.shape == (2, 36) and np.all(np.isfinite(f))


@settings(max_examples=20, deadline=None, derandomize=True)
@given(pts=arrays(np.float64, (8, 3), elements=st.floats(-0.05, 0.05)))
def test_collinear_and_planar_segments_are_finite(pts: np.ndarray) -> None:
    for cloud in (pts, np.c_[pts[:, 0], pts[:, 0], pts[:, 0]], np.c_[pts[:, :2], np.zeros(8)]):
        f = compute_features(cloud + TOP, _top_grasp(np.array([1.0, 0, 0]), [0, 0, -0.05])[None], GEOM, FULL,
                             openings=np.zeros(1), labels=np.zeros(8, int))
        assert np.all(np.isfinite(f))


def _reference_object_features(cloud: np.ndarray, labels: np.ndarray, T: np.ndarray, openings: np.ndarray,
                               geom: HandGeometry = GEOM, aperture_open: float = 0.15,
                               tol: float = 1e-9) -> np.ndarray:
    """The object features one candidate at a time, as the module docstring reads (labels given): the target
    segment by the nearest labelled point, its percentiles by ``np.percentile``, its axes by ``np.linalg.eigh``."""
    on = np.flatnonzero(labels >= 0)
    rows = []
    for pose, opening in zip(T, openings):
        R, t = pose[:3, :3], pose[:3, 3]
        x, y, z = R[:, 0], R[:, 1], R[:, 2]
        f = np.zeros(14)
        f[0:2] = geom.region_sphere.radius
        aperture = aperture_open * (1.0 - opening)
        dist = np.linalg.norm(cloud[on] - (t + geom.grasp_sphere.extension * z), axis=1)
        if len(on) and dist.min() <= geom.region_sphere.radius:
            seg = cloud[labels == labels[on[np.argmin(dist)]]]
            d = seg.mean(axis=0) - t
            f[0], f[1], f[2] = abs(d @ x), abs(d @ y), d @ z
            for col, axis in ((3, x), (6, y)):
                lo, hi = np.percentile(seg @ axis, [2.0, 98.0])
                f[col] = hi - lo
            if len(seg) >= 3:
                w, V = np.linalg.eigh(np.cov(seg.T, bias=True))
                if w[2] - w[0] > tol**2:
                    f[7:10] = np.abs(z @ V[:, ::-1])
                    f[10:13] = np.abs(x @ V[:, ::-1])
            f[13] = np.log1p(len(seg))
        f[4] = aperture
        f[5] = f[3] / max(aperture, 0.01)
        rows.append(f)
    return np.array(rows).reshape(-1, 14)


def _random_poses(rng: np.random.Generator, points: np.ndarray, n: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    R = Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()
    R[: n // 2] = R[0]  # half the candidates share their axes (the search's spreads and standoffs)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = points[rng.integers(0, len(points), n)] - 0.05 * R[:, :, 2]
    return T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_object_features_equal_the_straightforward_computation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cloud, lab = _box_scene(seed)
    # a second object: a cylinder's side beside the box, and a few points of a third segment
    angle, height = rng.uniform(0, 2 * np.pi, 700), rng.uniform(0.0, 0.12, 700)
    cyl = np.c_[0.3 + 0.04 * np.cos(angle), 0.25 + 0.04 * np.sin(angle), TOP[2] - BOX[2] + height]
    few = TOP + [0.0, -0.3, 0.0] + 0.01 * rng.normal(size=(2, 3))
    cloud = np.concatenate([cloud, cyl, few])
    lab = np.r_[lab, np.ones(len(cyl), int), np.full(len(few), 2)]
    targets = np.concatenate([cloud[rng.choice(len(cloud), 30)], few])
    T = _random_poses(rng, targets, 400)
    openings = rng.uniform(0.0, 1.0, len(T))
    fast = compute_features(cloud, T, GEOM, FULL, openings=openings, labels=lab)[:, 22:]
    slow = _reference_object_features(cloud, lab, T, openings)
    assert (slow[:, 13] > 0).sum() > 100 and len(np.unique(slow[:, 13])) >= 3  # several targets, all sizes
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)


def test_object_features_equal_the_straightforward_computation_on_a_captured_frame() -> None:
    from stairgrasp.adapters.stair2.scene import load_scene
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import candidates, capture, stair2_robot, wire_features

    robot = stair2_robot()
    with SimWorld(load_scene("table_clutter"), seed=0) as world:
        view = capture(world)
    cands = candidates(view, robot, "full")
    T = np.array([c.T_world_palm for c in cands], dtype=float).reshape(-1, 4, 4)
    openings = np.array([c.opening for c in cands], dtype=float)
    labels = np.asarray(view.perception.point_segment, np.int32)
    fast = wire_features(view.cloud, T, openings, robot.hand, feature_set="full", labels=labels)[:, 22:]
    rows = np.random.default_rng(0).choice(len(T), min(len(T), 300), replace=False)
    cloud = np.asarray(view.cloud, np.float32).astype(np.float64)
    slow = _reference_object_features(cloud, labels, T[rows], np.asarray(openings[rows], np.float32).astype(float),
                                      HandGeometry.from_hand(robot.hand))
    assert len(np.unique(labels[labels >= 0])) >= 2 and (slow[:, 13] > 0).mean() > 0.9
    np.testing.assert_allclose(fast[rows], slow, rtol=0, atol=1e-12)


def _tiny_model(feature_set: str):
    from stairgrasp.services.selection import feature_names_of

    names = feature_names_of(feature_set)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, len(names)))
    return train(X, (X[:, 0] > 0).astype(int), feature_names=names, feature_set=feature_set)


def test_model_file_names_its_feature_set_and_the_service_computes_it(tmp_path) -> None:
    for name, width in (("seed", 19), ("full", 36)):
        path = tmp_path / f"{name}.json"
        save_model(_tiny_model(name), path)
        assert json.loads(path.read_text())["feature_set"] == name
        handler = SelectionHandler(robots=None, model_path=path)  # type: ignore[arg-type]
        assert len(feature_names(handler.features)) == width
        assert load_model(path).feature_set == name


def test_service_refuses_a_model_whose_features_it_does_not_compute(tmp_path) -> None:
    doc = _tiny_model("seed").to_dict()
    for bad, match in (({"feature_set": "vision"}, "unknown feature set"),
                       ({"feature_set": "full"}, "feature set 'full' has features")):
        path = tmp_path / "bad.json"
        import hashlib

        content = {**doc, **bad}
        canon = json.dumps(content, sort_keys=True, separators=(",", ":")).encode()
        path.write_text(json.dumps({**content, "sha256": hashlib.sha256(canon).hexdigest()}))
        with pytest.raises(SelectionError, match=match):
            SelectionHandler(robots=None, model_path=path)  # type: ignore[arg-type]
    with pytest.raises(SelectionError, match="no feature set computes"):
        train(np.random.default_rng(0).normal(size=(20, 5)), np.arange(20) % 2, feature_names=tuple("abcde"))
