"""Features of seed 001 section 3 on constructed clouds: hand-computed values, invariances, degenerate cases, and
the fast implementation against a slow, straightforward one (one candidate at a time, a full SVD)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from stairgrasp.services.robot_model.hand import HandError, HandModel, Sphere
from stairgrasp.services.robot_model.hand_geometry import HandGeometry
from stairgrasp.services.selection import (CONTACT_NORMAL_NAMES, FEATURE_NAMES, CloudIndex, FeatureConfig,
                                           SelectionError, compute_features, feature_names)

GEOM = HandGeometry(grasp_sphere=Sphere(0.05, 0.05), region_sphere=Sphere(0.10, 0.10),
                    fingertip_extension_open=0.10, fingertip_extension_closed=0.06, hand_half_height=0.05)
COL = {name: i for i, name in enumerate(FEATURE_NAMES)}

# Tiny cloud in the palm frame (x = closing, y = vertical, z = out), with its membership worked out by hand:
#        point                 region  grasp  edge   height
TINY = np.array([
    [0.00, 0.00, 0.05],     # yes     yes    yes    0      (not above the centre)
    [0.00, 0.07, 0.10],     # yes     no     no     +0.07  strictly above the hand
    [0.00, -0.06, 0.04],    # yes     no     yes    -0.06  strictly below the hand
    [0.02, 0.01, 0.15],     # yes     no     no     +0.01
    [0.00, 0.00, 0.25],     # no (0.15 from the region centre)
    [0.03, 0.02, 0.06],     # yes     yes    yes    +0.02
])


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _plane_by_hand(points_palm: np.ndarray) -> np.ndarray:
    """Seed 001 section 3.2 metrics by a full SVD of the centred N x 3 matrix (h = palm x)."""
    _, s, vt = np.linalg.svd(points_palm - points_palm.mean(axis=0), full_matrices=False)
    sim = np.abs(vt[:, 0])
    return np.concatenate([sim, ((s[0] - s) / (s[0] - s[2]) - sim) ** 2])


def _reference_features(cloud: np.ndarray, T_world_palm: np.ndarray, geom: HandGeometry, openings: np.ndarray,
                        contact_points: int = 10, tol: float = 1e-9) -> np.ndarray:
    """Seed 001 section 3 (and seed 000 section 5.3.4) for one candidate at a time, as the module docstring reads."""
    with threadpool_limits(1, "blas"):  # thousands of tiny BLAS calls: threads only add waiting
        return _reference_rows(cloud, T_world_palm, geom, openings, contact_points, tol)


def _reference_rows(cloud: np.ndarray, T_world_palm: np.ndarray, geom: HandGeometry, openings: np.ndarray,
                    contact_points: int, tol: float) -> np.ndarray:
    r, rg, hh = geom.region_sphere.radius, geom.grasp_sphere.radius, geom.hand_half_height
    rows = []
    for T, opening in zip(T_world_palm, openings):
        R, t = T[:3, :3], T[:3, 3]
        c = t + geom.region_sphere.extension * R[:, 2]
        g = t + geom.grasp_sphere.extension * R[:, 2]
        in_region = np.linalg.norm(cloud - c, axis=1) <= r
        in_grasp = np.linalg.norm(cloud - g, axis=1) <= rg
        L = (cloud[in_region] - c) @ R  # palm frame about the region centre
        edge = L[L[:, 2] < geom.fingertip_extension(opening) - geom.region_sphere.extension]

        def evenness(P: np.ndarray) -> list[float]:
            above, below = np.sum(P[:, 1] > hh), np.sum(P[:, 1] < -hh)
            centre = abs(0.5 - np.sum(P[:, 1] > 0) / len(P)) if len(P) else 0.5
            return [centre, abs(0.5 - above / (above + below)) if above + below else 0.5]

        def plane(P: np.ndarray) -> list[float]:
            if len(P) < 3:
                return [0.0] * 3 + [1.0] * 3
            _, sv, vt = np.linalg.svd(P - P.mean(axis=0))
            if sv[0] - sv[2] <= tol:
                return [0.0] * 3 + [1.0] * 3
            sim = np.abs(vt[:, 0])
            return [*sim, *(((sv[0] - sv) / (sv[0] - sv[2]) - sim) ** 2)]

        def contact_normal(P: np.ndarray, axis: int, sign: float) -> float:
            P = P[np.argsort(sign * P[:, axis])[:contact_points]]
            if len(P) < 3:
                return 0.0
            _, sv, vt = np.linalg.svd(P - P.mean(axis=0))
            return abs(vt[2, axis]) if sv[1] > tol else 0.0

        grasp_in_region = L[in_grasp[in_region]]
        rows.append([len(L), in_grasp.sum(), len(edge), *evenness(L), *evenness(edge), *plane(L), *plane(edge),
                     *(contact_normal(grasp_in_region, a, sg) for a, sg in ((0, 1.0), (0, -1.0), (2, 1.0)))])
    return np.array(rows, dtype=float).reshape(-1, 22)


def _scene(rng: np.random.Generator, n_points: int, n_targets: int, per_target: int) -> tuple[np.ndarray, ...]:
    """A table with boxes (noisy surface points) and palm poses approaching grasp points on them from above."""
    table = np.c_[rng.uniform(-0.3, 0.3, (n_points, 2)), rng.normal(0.0, 0.003, n_points)]
    lo = rng.uniform(-0.15, 0.1, (3, 3)) * [1, 1, 0]
    hi = lo + rng.uniform(0.04, 0.15, (3, 3))
    box_points = []
    for a, b in zip(lo, hi):
        p = rng.uniform(a, b, (n_points // 3, 3))
        face = rng.integers(0, 3, len(p))
        p[np.arange(len(p)), face] = np.where(rng.random(len(p)) < 0.5, a[face], b[face])
        box_points.append(p + rng.normal(0, 0.002, p.shape))
    cloud = np.concatenate([table, *box_points])
    # Off the cloud points: a point exactly on the palm axis has height 0 up to rounding (+-1e-18), which either
    # implementation may count as above or below the centre.
    targets = cloud[rng.choice(np.arange(n_points, len(cloud)), n_targets, replace=False)]
    targets += rng.normal(0.0, 0.001, targets.shape)
    R = Rotation.random(n_targets * per_target, random_state=int(rng.integers(1 << 31))).as_matrix()
    flip = np.where(R[:, 2, 2] > 0, -1.0, 1.0)[:, None]
    R[:, :, 1] *= flip
    R[:, :, 2] *= flip
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = np.repeat(targets, per_target, axis=0) - 0.05 * R[:, :, 2]
    return cloud, T, rng.uniform(0.0, 1.0, len(T))


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_features_equal_the_straightforward_computation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cloud, T, openings = _scene(rng, 1500, 5, 10)
    slow = _reference_features(cloud, T, GEOM, openings)
    assert slow[:, 0].min() > 20  # the regions are not empty: the comparison has something to compare
    index = CloudIndex(cloud)
    # Results do not depend on the tests' origins (tiny groups, one group) or the threads.
    for config in (FeatureConfig(contact_normals=True),
                   FeatureConfig(contact_normals=True, group_cell=0.01, workers=2),
                   FeatureConfig(contact_normals=True, group_cell=1.0, workers=3)):
        fast = compute_features(index, T, GEOM, config, openings=openings)
        _assert_close_to_reference(fast, slow)
    # Threads split the candidates; each row is computed the same way, so the bits are the same.
    one = compute_features(index, T, GEOM, FeatureConfig(contact_normals=True), openings=openings)
    np.testing.assert_array_equal(
        compute_features(index, T, GEOM, FeatureConfig(contact_normals=True, workers=4), openings=openings), one)
    # A row that repeats the previous one's region reuses its gathered points and region moments: the same bits
    # as the row it repeats (the groups' origins, means over other candidates, move by a rounding: the values
    # by about 1e-15).
    twice = compute_features(index, np.repeat(T, 2, axis=0), GEOM, FeatureConfig(contact_normals=True),
                             openings=np.repeat(openings, 2))
    np.testing.assert_array_equal(twice[1::2], twice[::2])
    np.testing.assert_allclose(twice[::2], one, rtol=0, atol=1e-12)


def test_jacobi_eigensolver_matches_numpy_eigh() -> None:
    from stairgrasp.services.selection.features import _eigh3

    rng = np.random.default_rng(4)
    X = rng.normal(size=(400, 10, 3)) * rng.uniform(1e-4, 0.1, (400, 1, 3))
    A = np.einsum("mki,mkj->mij", X, X)
    A[:50] = np.diag([2.0, 1.0, 1.0]) * rng.uniform(0.5, 2.0, (50, 1, 1))  # repeated eigenvalues
    A[50:100] = np.einsum("mi,mj->mij", X[50:100, 0], X[50:100, 0])  # rank 1
    A[100] = 0.0
    w_ref, V_ref = np.linalg.eigh(A)
    for k in range(len(A)):
        M, w, V = A[k].copy(), np.empty(3), np.empty((3, 3))
        _eigh3(M, w, V)
        scale = max(abs(w_ref[k]).max(), 1e-300)
        np.testing.assert_allclose(w, w_ref[k], rtol=0, atol=1e-14 * scale)
        np.testing.assert_allclose(V.T @ V, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(A[k] @ V, V * w, rtol=0, atol=1e-13 * scale)
        gaps = np.diff(w_ref[k]) > 1e-6 * scale  # distinct eigenvalues: the same vectors up to sign
        for i in range(3):
            if (i == 0 or gaps[i - 1]) and (i == 2 or gaps[i]):
                np.testing.assert_allclose(np.abs(V[:, i]), np.abs(V_ref[k][:, i]), atol=1e-9)


def _assert_close_to_reference(fast: np.ndarray, slow: np.ndarray, ties: np.ndarray | None = None) -> None:
    """The fast features against the one-candidate-at-a-time reference: counts and evenness exactly (``ties``
    (M,): candidates with a region point within 1e-12 m of the palm's height 0, where either side is the
    rounding's; their centre evenness may differ by one point), the plane and contact terms within 1e-9 (1e-6
    for a region or edge of exactly 3 points, whose third singular value is rounding noise)."""
    np.testing.assert_array_equal(fast[:, :3], slow[:, :3])
    exact = [COL["region_evenness_strict"], COL["edge_evenness_strict"]]
    np.testing.assert_array_equal(fast[:, exact], slow[:, exact])
    for col, count in ((COL["region_evenness_centre"], 0), (COL["edge_evenness_centre"], 2)):
        gap = np.abs(fast[:, col] - slow[:, col])
        off = gap > 0
        if ties is not None:
            off &= ~(ties & (gap <= 1.0 / np.maximum(slow[:, count], 1) + 1e-12))
        assert not off.any(), f"column {col} differs at candidates {np.flatnonzero(off)[:10]}"
    three = (slow[:, 0] == 3) | (slow[:, 2] == 3)
    np.testing.assert_allclose(fast[~three, 7:], slow[~three, 7:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast[three, 7:], slow[three, 7:], rtol=0, atol=1e-6)


def test_fast_features_equal_the_straightforward_computation_for_other_hands() -> None:
    rng = np.random.default_rng(7)
    cloud, T, openings = _scene(rng, 1500, 4, 10)
    # A grasp sphere that sticks out of the region sphere, and a narrow hand.
    geom = HandGeometry(grasp_sphere=Sphere(0.02, 0.06), region_sphere=Sphere(0.12, 0.07),
                        fingertip_extension_open=0.13, fingertip_extension_closed=0.05, hand_half_height=0.02)
    assert not geom.grasp_inside_region
    config = FeatureConfig(contact_normals=True)
    _assert_close_to_reference(compute_features(cloud, T, geom, config, openings=openings),
                               _reference_features(cloud, T, geom, openings))


def test_fast_features_equal_the_straightforward_computation_on_a_captured_frame() -> None:
    """A real frame (table_box, perception's cloud and grasp points) and the search's candidates: every
    candidate's grasp point lies on its palm axis (height 0 up to rounding), the case the tests' arithmetic is
    kept for."""
    from stairgrasp.adapters.stair2.scene import load_scene
    from stairgrasp.adapters.stair2.world import SimWorld
    from stairgrasp.clients.simloop import candidates, capture, stair2_robot

    robot = stair2_robot()
    with SimWorld(load_scene("table_box"), seed=0) as world:
        view = capture(world)
    cands = candidates(view, robot, "full")
    # 150 consecutive candidates in the search's order: rolls, spreads and openings of one approach follow each
    # other, so rows reuse the previous row's region and contact normals
    start = int(np.random.default_rng(0).integers(0, max(len(cands) - 150, 1)))
    rows = np.arange(start, min(start + 150, len(cands)))
    T = np.array([cands[i].T_world_palm for i in rows], dtype=float).reshape(-1, 4, 4)
    openings = np.array([cands[i].opening for i in rows], dtype=float)
    cloud = np.asarray(view.cloud, np.float64)
    geom = HandGeometry.from_hand(robot.hand)
    fast = compute_features(cloud, T, geom, FeatureConfig(contact_normals=True), openings=openings)
    slow = _reference_features(cloud, T, geom, openings)
    assert slow[:, 0].min() > 50
    ties = np.zeros(len(T), dtype=bool)
    for m, pose in enumerate(T):
        L = (cloud - pose[:3, 3] - geom.region_sphere.extension * pose[:3, 2]) @ pose[:3, :3]  # palm frame
        ties[m] = np.any((np.abs(L[:, 1]) < 1e-12) & (np.linalg.norm(L, axis=1) <= geom.region_sphere.radius))
    assert ties.mean() > 0.9  # the grasp point: the comparison does see the boundary case
    _assert_close_to_reference(fast, slow, ties)


@pytest.mark.parametrize("cell", [0.005, 0.03, 0.5])
def test_cloud_index_finds_exactly_the_points_in_each_ball(cell: float) -> None:
    rng = np.random.default_rng(5)
    cloud = rng.uniform(-0.3, 0.4, (3000, 3)) * [1.0, 2.0, 0.5]
    centres = rng.uniform(-0.5, 0.6, (40, 3))
    radii = rng.uniform(0.0, 0.4, 40)
    index = CloudIndex(cloud, cell=cell)
    idx, lens = index.query_radius(centres, radii)
    inside = np.linalg.norm(cloud[None] - centres[:, None], axis=2) <= radii[:, None]
    np.testing.assert_array_equal(lens, inside.sum(axis=1))
    np.testing.assert_array_equal(index.count_radius(centres, radii), lens)
    for q, hits in enumerate(np.split(idx, np.cumsum(lens)[:-1])):
        assert set(hits.tolist()) == set(np.flatnonzero(inside[q]).tolist())


def test_feature_names_follow_seed_001() -> None:
    assert len(FEATURE_NAMES) == 19 == len(set(FEATURE_NAMES))
    assert FEATURE_NAMES[:3] == ("count_region", "count_grasp", "count_edge")
    assert feature_names(FeatureConfig(contact_normals=True)) == FEATURE_NAMES + CONTACT_NORMAL_NAMES


def test_tiny_cloud_matches_hand_computed_values() -> None:
    f = compute_features(TINY, np.eye(4)[None], GEOM)[0]
    assert f.shape == (19,)
    np.testing.assert_array_equal(f[:3], [5, 2, 3])
    assert f[COL["region_evenness_centre"]] == pytest.approx(abs(0.5 - 3 / 5))   # above: p2, p4, p6
    assert f[COL["region_evenness_strict"]] == pytest.approx(0.0)                 # one above, one below
    assert f[COL["edge_evenness_centre"]] == pytest.approx(abs(0.5 - 1 / 3))     # edge p1, p3, p6; above p6
    assert f[COL["edge_evenness_strict"]] == pytest.approx(0.5)                   # edge: none above, p3 below
    region = TINY[[0, 1, 2, 3, 5]]
    np.testing.assert_allclose(f[7:13], _plane_by_hand(region), atol=1e-9)
    np.testing.assert_allclose(f[13:19], _plane_by_hand(TINY[[0, 2, 5]]), atol=1e-9)


def test_features_do_not_depend_on_the_world_frame_or_chunking() -> None:
    rng = np.random.default_rng(3)
    cloud_palm = rng.uniform(-0.1, 0.25, size=(400, 3))
    poses_palm = [_pose(Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix(), rng.normal(0, 0.02, 3))
                  for _ in range(5)]
    T_palm = np.stack(poses_palm)
    f_palm = compute_features(cloud_palm, T_palm, GEOM)
    T_world_frame = _pose(Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix(), np.array([0.7, -0.2, 0.9]))
    cloud_world = cloud_palm @ T_world_frame[:3, :3].T + T_world_frame[:3, 3]
    f_world = compute_features(cloud_world, T_world_frame @ T_palm, GEOM, FeatureConfig(workers=2))
    np.testing.assert_allclose(f_world, f_palm, atol=1e-8)


def test_edge_region_follows_the_opening() -> None:
    index = CloudIndex(TINY)
    T = np.repeat(np.eye(4)[None], 2, axis=0)
    f = compute_features(index, T, GEOM, openings=np.array([0.0, 1.0]))
    # Closed fingertips reach 0.06: the edge keeps p1 (0.05) and p3 (0.04), loses p6 (0.06, not below).
    np.testing.assert_array_equal(f[:, COL["count_edge"]], [3, 2])


def test_plate_normal_across_the_hand_gives_ideal_directions() -> None:
    rng = np.random.default_rng(0)
    # A plate in the palm's y-z plane: its normal is the closing direction h.
    plate = np.c_[rng.normal(0, 0.002, 300), rng.uniform(-0.1, 0.1, 300), rng.uniform(0.0, 0.2, 300)]
    f = compute_features(plate, np.eye(4)[None], GEOM)[0]
    assert f[COL["region_similarity_u3"]] > 0.99 and f[COL["region_similarity_u1"]] < 0.05
    assert f[COL["region_ideal_diff_u1"]] < 1e-3 and f[COL["region_ideal_diff_u3"]] < 1e-3
    # Rotate the plate so that h lies in its face: the worst case for u1 or u2.
    along = plate[:, [1, 0, 2]]
    g = compute_features(along, np.eye(4)[None], GEOM)[0]
    assert g[COL["region_similarity_u3"]] < 0.05
    assert g[COL["region_ideal_diff_u3"]] > 0.9


def test_empty_hand_has_zero_counts_and_defined_values() -> None:
    far = np.array([[5.0, 5.0, 5.0], [5.1, 5.0, 5.0]])
    for cloud in (far, np.zeros((0, 3))):
        f = compute_features(cloud, np.eye(4)[None], GEOM, FeatureConfig(contact_normals=True))[0]
        np.testing.assert_array_equal(f[:3], 0.0)
        np.testing.assert_array_equal(f[3:7], 0.5)          # evenness: nothing to count = worst
        np.testing.assert_array_equal(f[7:10], 0.0)         # similarity undefined -> 0
        np.testing.assert_array_equal(f[10:13], 1.0)        # difference from ideal -> worst
        np.testing.assert_array_equal(f[19:], 0.0)


def test_two_points_and_identical_points_are_degenerate() -> None:
    for cloud in (TINY[:2], np.tile([[0.0, 0.01, 0.08]], (10, 1))):
        f = compute_features(cloud, np.eye(4)[None], GEOM)[0]
        np.testing.assert_array_equal(f[7:10], 0.0)
        np.testing.assert_array_equal(f[10:13], 1.0)


def test_contact_normals_see_a_wall_facing_the_palm() -> None:
    rng = np.random.default_rng(1)
    wall = np.c_[rng.uniform(-0.03, 0.03, 200), rng.uniform(-0.03, 0.03, 200), np.full(200, 0.04)]
    f = compute_features(wall, np.eye(4)[None], GEOM, FeatureConfig(contact_normals=True))[0]
    assert f.shape == (22,)
    assert f[19 + CONTACT_NORMAL_NAMES.index("contact_normal_palm_out")] == pytest.approx(1.0, abs=1e-6)
    tilted = wall @ Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix().T + [0.0, 0.0, 0.0]
    g = compute_features(tilted, np.eye(4)[None], GEOM, FeatureConfig(contact_normals=True))[0]
    assert g[21] == pytest.approx(np.cos(0.5), abs=1e-6)


def test_hand_geometry_from_hand_model() -> None:
    hand = HandModel(name="test", joint_names=("j",), spreads=(("power", 0.0),), spread_gain=(0.0,),
                     q_open=(0.0,), q_closed=(1.0,), fingertip_extension_open=0.1,
                     fingertip_extension_closed=0.06, grasp_sphere=Sphere(0.05, 0.05),
                     region_sphere=Sphere(0.1, 0.1))
    g = HandGeometry.from_hand(hand)
    assert g == GEOM and g.grasp_inside_region
    np.testing.assert_allclose(g.fingertip_extension(np.array([0.0, 0.5, 1.0])), [0.1, 0.08, 0.06])
    with pytest.raises(HandError, match="hand_half_height"):
        HandGeometry.from_hand(hand, hand_half_height=0.0)
    with pytest.raises(HandError, match="openings"):
        g.fingertip_extension(1.5)


def test_bad_inputs_are_rejected_with_reasons() -> None:
    with pytest.raises(SelectionError, match="shape"):
        compute_features(np.zeros((4, 2)), np.eye(4)[None], GEOM)
    with pytest.raises(SelectionError, match="orthonormal"):
        compute_features(TINY, (2.0 * np.eye(4))[None], GEOM)
    with pytest.raises(SelectionError, match="openings"):
        compute_features(TINY, np.eye(4)[None], GEOM, openings=np.array([1.5]))
    with pytest.raises(SelectionError, match="finite"):
        compute_features(np.array([[np.nan, 0, 0]]), np.eye(4)[None], GEOM)
    with pytest.raises(SelectionError, match="cell"):
        CloudIndex(TINY, cell=0.0)
    with pytest.raises(SelectionError, match="group_cell"):
        FeatureConfig(group_cell=-1.0)
    with pytest.raises(SelectionError, match="workers"):
        FeatureConfig(workers=-1)


def test_cloud_index_handles_far_queries_and_huge_clouds() -> None:
    index = CloudIndex(np.array([[0.0, 0.0, 0.0], [1e7, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    idx, lens = index.query_radius(np.array([[0.0, 0.0, 1e30], [1e7, 0.0, 0.0], [0.25, 0.0, 0.0]]), 0.3)
    np.testing.assert_array_equal(lens, [0, 1, 2])
    assert set(idx.tolist()) == {0, 1, 2}


coords = st.floats(-0.25, 0.25, allow_nan=False, width=32)


@settings(max_examples=60, deadline=None)
@given(
    points=st.lists(st.tuples(coords, coords, coords), min_size=0, max_size=40),
    rotvecs=st.lists(st.tuples(coords, coords, coords), min_size=1, max_size=4),
    duplicate=st.booleans(),
    opening=st.floats(0.0, 1.0),
)
def test_features_are_finite_and_bounded(points, rotvecs, duplicate, opening) -> None:
    cloud = np.array(points, dtype=float).reshape(-1, 3)
    if duplicate and len(cloud):
        cloud = np.repeat(cloud[:1], 5, axis=0)
    T = np.stack([_pose(Rotation.from_rotvec(np.array(r) * 10).as_matrix(), np.array(r) * 0.1) for r in rotvecs])
    f = compute_features(cloud, T, GEOM, FeatureConfig(contact_normals=True), openings=np.full(len(T), opening))
    assert f.shape == (len(T), 22) and np.all(np.isfinite(f))
    assert np.all(f[:, 1] <= f[:, 0]) and np.all(f[:, 2] <= f[:, 0])
    assert np.all((f[:, 3:7] >= 0) & (f[:, 3:7] <= 0.5))
    assert np.all((f[:, 7:] >= 0) & (f[:, 7:] <= 1.0 + 1e-9))
