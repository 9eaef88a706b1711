"""The opening rule's object extent (``robot_model.aperture.object_extent``) equals the straightforward rule, bit
for bit: seeded random poses, points and reaches (boundaries and ties included), and the calls a search makes
on a box scene, whose candidates and funnel are the same with either. The depth-by-depth rule (``profile``, the
default): its object profile equals a per-bin reference bit for bit, the finger profile agrees with the
fingertip bounds and with the hand's own capsules, it never clears an opening whose distal link sits inside the
points at its depth, and it lets an open hand straddle a slab that the reach rule turns away."""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest

from stairgrasp.clients.simloop import stair2_robot
from stairgrasp.services.robot_model import obstacle_from_points
from stairgrasp.services.robot_model import aperture
from stairgrasp.services.robot_model.aperture import (finger_bounds, finger_profile, first_clearing,
                                                      first_clearing_profile, object_extent, object_profile,
                                                      profile_edges)
from stairgrasp.services.search.openings import HandTable
from stairgrasp.services.search import SearchConfig

expand_module = importlib.import_module("stairgrasp.services.search.expand")


def reference_object_extent(points_world: np.ndarray, T_world_palm: np.ndarray, reaches: np.ndarray,
                            half_width: float, bounds: np.ndarray | None = None,
                            clearance: float = 0.0) -> np.ndarray:
    """The rule opening by opening (the implementation before the one-pass version), kept as the reference."""
    P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4)
    reaches = np.asarray(reaches, dtype=np.float64).reshape(-1)
    out = np.zeros((T.shape[0], reaches.size, 2))
    if bounds is not None:
        hopeless = np.any(np.asarray(bounds) < clearance, axis=1)
        out[:, hopeless] = np.inf
    else:
        hopeless = np.zeros(reaches.size, dtype=bool)
    if P.shape[0] == 0 or T.shape[0] == 0:
        return out
    t = T[:, :3, 3]
    axes = [T[:, :3, k] for k in range(3)]  # (R, 3) each: palm x, y, z in the world
    x, y, z = (P @ a.T - np.sum(t * a, axis=1)[None, :] for a in axes)  # (N, R) palm-frame coordinates
    band = (z >= 0.0) & (np.abs(y) <= half_width)
    for o in np.flatnonzero(~hopeless):
        inside = band & (z <= reaches[o])
        out[:, o, 0] = np.max(np.where(inside, x, 0.0), axis=0)
        out[:, o, 1] = np.max(np.where(inside, -x, 0.0), axis=0)
    return out


def _rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, a, b, c = q.T
    return np.stack([np.stack([1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)], -1),
                     np.stack([2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)], -1),
                     np.stack([2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)], -1)], 1)


def _rolled_poses(rng: np.random.Generator, n_solutions: int, rolls: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(n_solutions * len(rolls), 4, 4): palm poses near ``centre``, each turned about its own z by every roll,
    solution-major (as the search's rows are)."""
    R = _rotations(rng, n_solutions)
    t = centre + rng.normal(scale=0.08, size=(n_solutions, 3))
    c, s = np.cos(rolls), np.sin(rolls)
    Rz = np.zeros((len(rolls), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    T = np.tile(np.eye(4), (n_solutions, len(rolls), 1, 1))
    T[:, :, :3, :3] = R[:, None] @ Rz[None]
    T[:, :, :3, 3] = t[:, None]
    return T.reshape(-1, 4, 4)


def _assert_same(points, T, reaches, half_width, bounds=None, clearance=0.0) -> np.ndarray:
    got = object_extent(points, T, reaches, half_width, bounds, clearance)
    want = reference_object_extent(points, T, reaches, half_width, bounds, clearance)
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)  # exact: no tolerance
    return got


@pytest.mark.parametrize("seed", range(8))
def test_random_poses_points_and_reaches_give_the_same_extent(seed: int) -> None:
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-0.5, 0.5, 3)
    points = centre + rng.normal(scale=rng.uniform(0.02, 0.12), size=(int(rng.integers(1, 300)), 3))
    T = _rolled_poses(rng, int(rng.integers(1, 40)), np.deg2rad(np.arange(-165.0, 166.0, 30.0)), centre)
    n_open = int(rng.integers(1, 14))
    reaches = rng.uniform(0.0, 0.15, n_open)
    reaches[rng.random(n_open) < 0.2] = reaches[0]  # ties
    half_width = float(rng.uniform(0.01, 0.08))
    _assert_same(points, T, reaches, half_width)
    bounds = rng.uniform(-0.04, 0.12, (n_open, 2))
    extent = _assert_same(points, T, reaches, half_width, bounds, 0.01)
    want = reference_object_extent(points, T, reaches, half_width, bounds, 0.01)
    np.testing.assert_array_equal(first_clearing(extent, bounds, 0.01), first_clearing(want, bounds, 0.01))


def test_points_on_the_band_and_reach_boundaries_are_held_as_the_rule_holds_them() -> None:
    reaches = np.array([0.02, 0.05, 0.05, 0.01, 0.08])
    hw = 0.05
    # palm frame = world: coordinates exact, so the inclusive bounds (z = 0, z = reach, |y| = half width) count
    points = np.array([[0.03, 0.0, 0.0], [-0.04, hw, 0.05], [0.07, -hw, 0.02], [-0.09, 0.0, 0.08],
                       [0.2, 0.0, -1e-12], [0.2, hw + 1e-12, 0.01], [0.3, 0.0, 0.08 + 1e-12], [0.0, 0.0, 0.01],
                       [-0.0, 0.01, 0.03]])
    T = np.stack([np.eye(4), np.eye(4)])
    T[1, :3, 3] = [0.01, 0.0, -0.01]
    got = _assert_same(points, T, reaches, hw)
    np.testing.assert_array_equal(got[0, :, 0], [0.07, 0.07, 0.07, 0.03, 0.07])
    np.testing.assert_array_equal(got[0, :, 1], [0.0, 0.04, 0.04, 0.0, 0.09])


def test_every_point_in_reach_gives_the_points_own_extent_even_below_zero() -> None:
    rng = np.random.default_rng(2)
    T = _rolled_poses(rng, 4, np.deg2rad(np.arange(-165.0, 166.0, 30.0)), np.zeros(3))
    # points on the +x side of the first pose, all within its reach and band: its -x extent is < 0 there
    points = (T[0, :3, :3] @ np.c_[rng.uniform(0.01, 0.03, 20), rng.uniform(-0.02, 0.02, 20),
                                   rng.uniform(0.0, 0.04, 20)].T).T + T[0, :3, 3]
    reaches = np.array([0.02, 0.05, 0.1])
    got = _assert_same(points, T, reaches, 0.05)
    assert np.all(got[0, 1:, 1] < 0.0) and np.all(got[0, 1:, 0] > 0.0) and got[0, 0, 1] == 0.0


def test_empty_inputs_hopeless_openings_and_no_bounds() -> None:
    rng = np.random.default_rng(11)
    T = _rolled_poses(rng, 3, np.array([0.0, 0.5]), np.zeros(3))
    points = rng.normal(scale=0.05, size=(50, 3))
    reaches = np.array([0.03, 0.06, 0.09])
    hopeless = np.array([[0.0, 0.05], [0.05, 0.05], [-np.inf, -np.inf]])
    all_hopeless = np.full((3, 2), -np.inf)
    for P, TT, b in ((np.zeros((0, 3)), T, None), (points, np.zeros((0, 4, 4)), None), (np.zeros((0, 3)), T, hopeless),
                     (points, T, hopeless), (points, T, all_hopeless), (points, T, None), (points[:1], T[:1], None)):
        _assert_same(P, TT, reaches, 0.05, b, 0.01)
    _assert_same(points, T, np.zeros(0), 0.05)
    assert np.all(np.isinf(object_extent(points, T, reaches, 0.05, all_hopeless, 0.01)))


def _same_candidate(a, b) -> bool:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if np.shape(x) != np.shape(y) or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def _box_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A captured-like scene: a 6 x 9 x 12 cm box's visible faces (label 0) on a table (label -1), as a camera
    in front of it sees them (noisy surface points), and three grasp points on it."""
    c, h, table_z = np.array([0.60, 0.02, 0.75]), np.array([0.03, 0.045, 0.06]), 0.75
    faces = []
    for axis, sign, n in ((2, 1, 900), (0, -1, 900), (1, -1, 600)):
        u, v = [a for a in range(3) if a != axis]
        p = np.zeros((n, 3))
        p[:, u], p[:, v] = rng.uniform(-h[u], h[u], n), rng.uniform(-h[v], h[v], n)
        p[:, axis] = sign * h[axis]
        faces.append(p + c + [0.0, 0.0, h[2]])
    box = np.vstack(faces) + rng.normal(scale=0.001, size=(2400, 3))
    tab = np.c_[rng.uniform(0.35, 0.95, 4000), rng.uniform(-0.4, 0.4, 4000), np.full(4000, table_z)]
    tab = tab[~np.all(np.abs(tab[:, :2] - c[:2]) <= h[:2], axis=1)]
    cloud = np.vstack((box, tab))
    labels = np.r_[np.zeros(len(box), np.int32), np.full(len(tab), -1, np.int32)]
    points = c + np.array([[0.0, 0.0, 2 * h[2]], [0.01, 0.02, 2 * h[2]], [0.0, -0.01, 2 * h[2]]])
    return cloud, labels, points


def test_a_search_makes_the_same_calls_answers_candidates_and_funnel_with_the_reference(monkeypatch) -> None:
    robot = stair2_robot()
    cloud, labels, points = _box_scene(np.random.default_rng(5))
    obstacle = obstacle_from_points(cloud, 0.01)
    cfg = SearchConfig(pitch_deg=(45.0, 90.0), aperture_rule="reach")
    calls = []

    def recording(*args, **kwargs):
        calls.append((args, kwargs))
        return object_extent(*args, **kwargs)

    def search(extent_fn):
        monkeypatch.setattr(aperture, "object_extent", extent_fn)
        return expand_module.expand(points, obstacle, robot.model, cfg, segment_ids=np.zeros(3, np.int32),
                                    cloud=cloud, labels=labels)

    new = search(recording)
    old = search(reference_object_extent)
    assert calls and new.candidates, new.funnel
    assert sum(np.asarray(a[1]).reshape(-1, 16).shape[0] for a, _ in calls) > 100  # many palm poses per call
    for args, kwargs in calls:
        np.testing.assert_array_equal(object_extent(*args, **kwargs), reference_object_extent(*args, **kwargs))
    assert len(new.candidates) == len(old.candidates)
    assert all(_same_candidate(a, b) for a, b in zip(new.candidates, old.candidates))
    untimed = {f: 0.0 for f in dataclasses.asdict(new.funnel) if f.startswith("ms_")}
    assert dataclasses.replace(new.funnel, **untimed) == dataclasses.replace(old.funnel, **untimed)
    assert new.contact_margin == old.contact_margin


def reference_object_profile(points_world: np.ndarray, T_world_palm: np.ndarray, edges: np.ndarray,
                             half_width: float) -> np.ndarray:
    """The profile bin by bin, in numpy (the coordinates computed as ``object_profile`` computes them)."""
    P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4)
    out = np.full((T.shape[0], edges.size - 1, 2), -np.inf)
    if P.shape[0] == 0 or T.shape[0] == 0:
        return out
    t = T[:, :3, 3]

    def along(a: np.ndarray) -> np.ndarray:  # (N, R): the points' coordinate along the axes a (R, 3), in order
        ta = t[:, 0] * a[:, 0] + t[:, 1] * a[:, 1] + t[:, 2] * a[:, 2]
        return (P[:, 0:1] * a[:, 0] + P[:, 1:2] * a[:, 1] + P[:, 2:3] * a[:, 2]) - ta

    x, y, z = (along(T[:, :3, k]) for k in range(3))
    step = edges[1] - edges[0]
    with np.errstate(invalid="ignore"):
        b = np.where(z >= 0.0, np.floor(z / step), -1).astype(np.int64)
    band = (np.abs(y) <= half_width) & (b >= 0) & (b < edges.size - 1)
    for k in range(edges.size - 1):
        inside = band & (b == k)
        out[:, k, 0] = np.max(np.where(inside, x, -np.inf), axis=0)
        out[:, k, 1] = np.max(np.where(inside, -x, -np.inf), axis=0)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_the_object_profile_equals_the_per_bin_rule(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    centre = rng.uniform(-0.5, 0.5, 3)
    points = centre + rng.normal(scale=rng.uniform(0.02, 0.12), size=(int(rng.integers(1, 300)), 3))
    T = _rolled_poses(rng, int(rng.integers(1, 30)), np.deg2rad(np.arange(-165.0, 166.0, 30.0)), centre)
    edges = profile_edges(float(rng.uniform(0.03, 0.2)))
    half_width = float(rng.uniform(0.01, 0.08))
    reference = reference_object_profile(points, T, edges, half_width)
    np.testing.assert_array_equal(object_profile(points, T, edges, half_width), reference)
    np.testing.assert_array_equal(object_profile(points, T, edges, half_width, accumulate=True),
                                  np.maximum.accumulate(reference, axis=1))
    assert np.all(np.isneginf(object_profile(np.zeros((0, 3)), T, edges, half_width)))


@pytest.fixture(scope="module")
def hand_table():
    model = stair2_robot().model
    return model, HandTable.of(model, model.hand.spread_names, model.hand.opening_steps)


def test_the_finger_profile_agrees_with_the_bounds_and_with_the_capsules(hand_table) -> None:
    model, table = hand_table
    geoms = model.hand_geometries()
    tips = aperture.fingertip_geoms(model)
    for spread in model.hand.spread_names:
        for o, opening in enumerate(model.hand.opening_steps):
            prof = table.profiles[spread][o]
            if (spread, opening) not in table.entries:  # outside the joint limits: never clears
                assert np.all(np.isneginf(prof))
                continue
            bounds = finger_bounds(model, spread, opening)
            # the innermost over all bins is the links' innermost point (the bounds): nothing looser, nothing lost
            np.testing.assert_allclose(np.min(prof, axis=0), bounds, atol=1e-12)
            # every surface point of a distal link lies at or outside its bin's value on its side
            place = model.hand_placements(model.hand.joint_values(spread, opening))
            open_place = model.hand_placements(model.hand.joint_values(spread, 0.0))
            rng = np.random.default_rng(o)
            for j in tips:
                g = geoms[j]
                u = rng.normal(size=(400, 3))
                u /= np.linalg.norm(u, axis=1, keepdims=True)
                along = rng.uniform(-g.halfLength, g.halfLength, 400)
                local = np.c_[np.zeros(400), np.zeros(400), along] + g.radius * u  # capsule surface
                p = local @ place[j, :3, :3].T + place[j, :3, 3]
                side = 0 if open_place[j, 0, 3] >= 0.0 else 1
                x = p[:, 0] if side == 0 else -p[:, 0]
                b = np.floor(p[:, 2] / (table.edges[1] - table.edges[0])).astype(int)
                ok = (b >= 0) & (b < prof.shape[0])
                assert np.all(x[ok] >= prof[b[ok], side] - 1e-9)


def test_the_profile_rule_never_clears_a_link_inside_the_points_at_its_depth(hand_table) -> None:
    model, table = hand_table
    rng = np.random.default_rng(7)
    clearance = 0.01
    for _ in range(30):
        T = _rolled_poses(rng, 5, np.deg2rad(np.arange(-165.0, 166.0, 30.0)), np.zeros(3))
        points = rng.normal(scale=rng.uniform(0.02, 0.1), size=(200, 3)) + rng.normal(scale=0.05, size=3)
        starts = aperture.clearing_starts(points, T, table, model.hand.spread_names, model.hand.grasp_sphere.radius,
                                          "profile", clearance)
        prof = np.maximum.accumulate(object_profile(points, T, table.edges, model.hand.grasp_sphere.radius), axis=1)
        for r, s in zip(*np.nonzero(starts >= 0)):
            spread, o = model.hand.spread_names[s], starts[r, s]
            fingers = table.profiles[spread][o]
            # every bin: the link outside the points at its depth and in front of it
            assert np.all(fingers >= prof[r] + clearance)
            assert np.all(table.bounds[spread][o] >= clearance)  # and the links do not cross the palm axis
            # and every more closed opening fails one of the two
            for o2 in range(o):
                f2, b2 = table.profiles[spread][o2], table.bounds[spread][o2]
                assert not (np.all(f2 >= prof[r] + clearance) and np.all(b2 >= clearance))
    assert first_clearing_profile(np.full((2, table.edges.size - 1, 2), -np.inf), table.profiles["power"],
                                  np.full_like(table.bounds["power"], -np.inf), clearance).tolist() == [-1, -1]


def test_an_open_hand_straddles_a_slab_the_reach_rule_turns_away(hand_table) -> None:
    """A 22 cm wide, 8 cm thick slab (the foam class's narrow side), the palm centred over it 1.5 cm above
    the knuckles' reach: the fully open fingers hang beside its edges. The reach rule compares the links'
    innermost point (level with the palm) to the slab's edge and finds no opening; the profile rule clears the
    open hand, and coal agrees that its fingers touch nothing."""
    model, table = hand_table
    rng = np.random.default_rng(3)
    half = np.array([0.11, 0.18, 0.04])
    top = rng.uniform(-half[:2], half[:2], (3000, 2))
    side = rng.uniform(-1, 1, (2000, 3)) * half
    side[:1000, 0] = np.sign(side[:1000, 0]) * half[0]
    side[1000:, 1] = np.sign(side[1000:, 1]) * half[1]
    slab = np.vstack((np.c_[top, np.full(3000, half[2])], side)) + [0.6, 0.0, 0.79]
    gap = 0.015
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # out = down, closing across the slab's narrow (x) side
    T[:3, 3] = [0.6, 0.0, 0.83 + model.hand_front_extent() + gap]
    half_width = model.hand.grasp_sphere.radius
    reach = aperture.clearing_starts(slab, T[None], table, model.hand.spread_names, half_width, "reach", 0.01)
    prof = aperture.clearing_starts(slab, T[None], table, model.hand.spread_names, half_width, "profile", 0.01)
    power = model.hand.spread_names.index("power")
    assert reach[0, power] == -1
    assert prof[0, power] >= 0
    opening = model.hand.opening_steps[prof[0, power]]
    obstacle = obstacle_from_points(slab, 0.01)
    placements = model.hand_placements(model.hand.joint_values("power", opening))
    assert not any(model.hand_geom_hits(T, placements[j], j, obstacle, 0.0) for j in range(len(placements)))


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_clearing_equals_the_array_rule(seed: int) -> None:
    rng = np.random.default_rng(40 + seed)
    n_rows, n_open, n_bins = int(rng.integers(1, 60)), int(rng.integers(1, 12)), int(rng.integers(1, 30))
    profile = rng.uniform(-0.05, 0.15, (n_rows, n_bins, 2))
    profile[rng.random(profile.shape) < 0.4] = -np.inf  # empty bins
    fingers = rng.uniform(0.0, 0.16, (n_open, n_bins, 2))
    fingers[rng.random(fingers.shape) < 0.5] = np.inf  # bins no link reaches
    bounds = rng.uniform(-0.02, 0.12, (n_open, 2))
    bounds[rng.random(n_open) < 0.2] = -np.inf  # outside the joint limits
    ok = np.all(fingers[None] >= profile[:, None] + 0.01, axis=(2, 3)) & np.all(bounds >= 0.01, axis=1)[None]
    want = np.where(ok.any(axis=1), np.argmax(ok, axis=1), -1)
    np.testing.assert_array_equal(first_clearing_profile(profile, fingers, bounds, 0.01), want)
