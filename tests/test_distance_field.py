"""The distance-field checks (``robot_model.distance_field``) and what search builds on them: bounds that hold
against a brute-force distance to the octree's cubes, sphere sets that cover and fill their shapes, shape
verdicts that never contradict coal (whole grids, region grids, coarsened grids), batched placements equal to
pinocchio's, and a search whose candidates and funnel are exactly the coal-only search's."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from test_robot_model import _cloud, stair2  # noqa: F401 (the fixture)
from test_search import route_counts

from stairgrasp.services.robot_model import RobotModel, obstacle_from_points
from stairgrasp.services.robot_model.distance_field import DistanceField, SphereTable, sphere_cover
from stairgrasp.services.robot_model.voxels import FREE, HIT, UNKNOWN, ShapeTable, VoxelGrid

SHAPES = [coal.Box(0.11, 0.089, 0.08), coal.Box(0.05, 0.025, 0.024), coal.Capsule(0.0115, 0.047),
          coal.Capsule(0.0105, 0.029), coal.Sphere(0.04), coal.Cylinder(0.04, 0.05)]


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(40)
    obstacle = obstacle_from_points(_cloud(rng), 0.01)
    boxes = np.asarray(obstacle.collisionGeometry().toBoxes())
    boxes = boxes[boxes[:, 4] >= boxes[:, 5]]
    return obstacle, boxes


def _cube_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Exact distance (M,) from points (M, 3) to the union of the octree's occupied cubes (brute force)."""
    out = np.empty(len(points))
    half = boxes[:, 3] / 2
    for m, p in enumerate(points):
        gap = np.maximum(0.0, np.abs(p[None, :] - boxes[:, :3]) - half[:, None])
        out[m] = np.sqrt(np.min(np.sum(gap * gap, axis=1)))
    return out


def _poses(rng: np.random.Generator, n: int, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    R = np.array([pin.Quaternion(*q / np.linalg.norm(q)).toRotationMatrix() for q in rng.normal(size=(n, 4))])
    return R, rng.uniform(lo, hi, (n, 3))


def _coal_truth(obstacle, ids, R, t) -> np.ndarray:
    request, result = coal.CollisionRequest(), coal.CollisionResult()
    octree, tf = obstacle.collisionGeometry(), obstacle.getTransform()
    truth = np.empty(len(ids), dtype=bool)
    for m in range(len(ids)):
        result.clear()
        truth[m] = coal.collide(SHAPES[ids[m]], coal.Transform3s(R[m], t[m]), octree, tf, request, result)
    return truth


def test_bounds_hold_against_the_exact_distance_to_the_cubes(scene) -> None:
    obstacle, boxes = scene
    rng = np.random.default_rng(41)
    grid = VoxelGrid.from_obstacle(obstacle)
    region = VoxelGrid.from_obstacle(obstacle, (np.array([0.5, -0.1, 0.7]), np.array([0.7, 0.1, 0.95])))
    assert not region.complete and region.unknown.any() and not region.unknown.all()
    points = np.vstack((rng.uniform([0.25, -0.35, 0.65], [0.95, 0.35, 1.2], (1500, 3)),
                        boxes[rng.choice(len(boxes), 300), :3] + rng.normal(0.0, 0.01, (300, 3)),
                        rng.uniform([-1.0, -1.0, 0.0], [2.0, 1.0, 2.0], (200, 3))))  # far outside
    truth = _cube_distance(points, boxes)
    for g in (grid, region):
        field = g.with_distance().distance
        lower, upper, cheap = field.lower(points), field.upper(points), field.upper(points, exact=False)
        assert np.all(lower <= truth + 1e-12)
        if g is grid:  # the upper bounds use the grid's own cubes: on a region grid, the truth may be nearer
            assert np.all(upper >= truth - 1e-12) and np.all(cheap >= upper - 1e-12)
            near = truth < 0.05
            assert np.mean(truth[near] - lower[near]) < 0.012  # about a cell of slack near the surface
    inside = boxes[:, :3]  # every occupied node's centre: distance 0 both ways
    field = grid.with_distance().distance
    assert np.all(field.lower(inside) == 0.0) and np.all(field.upper(inside) == 0.0)
    empty = DistanceField.from_occupancy(np.zeros((3, 3, 3), bool), np.zeros(3), 0.01)
    assert np.all(np.isinf(empty.lower(points[:5]))) and np.all(np.isinf(empty.upper(points[:5])))


@pytest.mark.parametrize("shape", range(len(SHAPES)))
def test_outer_spheres_cover_and_inner_spheres_fill_the_shape(shape: int) -> None:
    g = SHAPES[shape]
    c_out, r_out, c_in, r_in = sphere_cover(g, 0.01)
    rng = np.random.default_rng(42 + shape)
    lo, hi = _local_box(g)
    p = rng.uniform(lo, hi, (20000, 3))
    p = p[_inside(g, p)]
    d = np.linalg.norm(p[:, None, :] - c_out[None], axis=-1)
    assert np.all(np.any(d <= r_out[None, :] + 1e-12, axis=1))  # every point of the shape in an outer sphere
    assert len(c_in) >= 1
    u = rng.normal(size=(len(c_in), 200, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    rim = c_in[:, None, :] + (r_in[:, None, None] - 1e-9) * u  # points on the inner spheres
    assert np.all(_inside(g, rim.reshape(-1, 3)))


def _local_box(g) -> tuple[np.ndarray, np.ndarray]:
    g.computeLocalAABB()
    return np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)


def _inside(g, p: np.ndarray) -> np.ndarray:
    if isinstance(g, coal.Box):
        return np.all(np.abs(p) <= np.asarray(g.halfSide), axis=1)
    if isinstance(g, coal.Sphere):
        return np.linalg.norm(p, axis=1) <= g.radius
    if isinstance(g, coal.Capsule):
        z = np.clip(p[:, 2], -g.halfLength, g.halfLength)
        return np.linalg.norm(p - np.c_[np.zeros((len(p), 2)), z], axis=1) <= g.radius
    return (np.hypot(p[:, 0], p[:, 1]) <= g.radius) & (np.abs(p[:, 2]) <= g.halfLength)  # cylinder


def test_verdicts_never_contradict_coal_on_random_poses(scene) -> None:
    """Whole grid with its field (classify, then refine), a region grid with its field, a coarsened grid: no
    FREE that coal finds in contact, no HIT that it finds free; each decides more than the voxel tests alone."""
    obstacle, _ = scene
    rng = np.random.default_rng(43)
    n = 3000
    ids = rng.integers(0, len(SHAPES), n)
    R, t = _poses(rng, n, [0.45, -0.15, 0.68], [0.75, 0.15, 1.05])
    truth = _coal_truth(obstacle, ids, R, t)
    table = ShapeTable(SHAPES, spacing=0.01)
    grid = VoxelGrid.from_obstacle(obstacle)
    region = VoxelGrid.from_obstacle(obstacle, (np.array([0.5, -0.1, 0.7]), np.array([0.7, 0.1, 0.95])))
    decided = {}
    for name, g in (("voxels", grid), ("field", grid.with_distance()), ("region", region.with_distance()),
                    ("coarse", VoxelGrid.from_obstacle(obstacle, coarsen=4))):
        verdict = table.classify(g, ids, R, t)
        if g.distance is not None:
            m = np.flatnonzero(verdict == UNKNOWN)
            verdict[m] = table.refine(g, ids[m], R[m], t[m])
        assert not np.any(truth[verdict == FREE]), name
        assert np.all(truth[verdict == HIT]), name
        decided[name] = int(np.count_nonzero(verdict != UNKNOWN))
    assert decided["field"] > decided["voxels"] + 300
    assert decided["region"] > 600 and decided["coarse"] > 500, decided
    assert not np.any(table.classify(VoxelGrid.from_obstacle(obstacle, coarsen=4), ids, R, t) == HIT)
    # the sphere tests alone, on the same poses
    spheres = SphereTable(SHAPES, 0.01)
    field = grid.with_distance().distance
    free, hit = spheres.frees(field, ids, R, t), spheres.hits(field, ids, R, t)
    assert not np.any(truth[free]) and np.all(truth[hit]) and free.sum() > 500 and hit.sum() > 500


def test_batched_placements_equal_pinocchio(stair2: RobotModel) -> None:
    rng = np.random.default_rng(44)
    Q = np.array([stair2.q_full(rng.uniform(stair2.arm_lower, stair2.arm_upper),
                                stair2.hand.joint_values("balanced", rng.uniform())) for _ in range(40)])
    ids = list(range(len(stair2.geom_names)))
    R, t = stair2._placements(Q, ids)
    R_pin, t_pin = stair2._placements_pinocchio(Q, ids)
    np.testing.assert_allclose(R, R_pin, atol=1e-12)
    np.testing.assert_allclose(t, t_pin, atol=1e-12)


def _keys(candidates) -> list[tuple]:
    return [(c.point_index, c.spread, c.opening, c.standoff, c.q_arm.tobytes(), c.q_hand.tobytes(),
             c.T_world_palm.tobytes()) for c in candidates]


def test_search_with_the_field_keeps_exactly_the_coal_candidates(stair2: RobotModel) -> None:
    """The bench's box scene (``bench search``), 6 of its grasp points: the search through the grid and its
    distance field keeps the same candidates in the same order, with the same funnel, as the search that asks
    coal every check."""
    from stairgrasp.clients.bench.search import box_scene
    from stairgrasp.services.search import SearchConfig, expand

    scene = box_scene(np.random.default_rng(0), 0.75, (0.55, 0.0), (0.06, 0.08, 0.12))
    obstacle = obstacle_from_points(scene.cloud, 0.01)
    points = scene.grasp_points[:6]
    fast = expand(points, obstacle, stair2, config=SearchConfig(mode="full", grid_min_configs=0))
    exact = expand(points, obstacle, stair2, config=SearchConfig(mode="full", grid_min_configs=10**9))
    assert _keys(fast.candidates) == _keys(exact.candidates) and fast.candidates
    counts = [route_counts(r.funnel) for r in (fast, exact)]
    assert counts[0] == counts[1] and counts[0]["no_free_opening"] > counts[0]["kept"]


def test_kernels_split_over_threads_give_the_one_thread_answers(stair2: RobotModel, monkeypatch) -> None:
    """``robot_model.threads``: a search whose batched kernels run in parts on two and three threads keeps the
    one-thread search's candidates bit for bit; the parts come back in order."""
    from stairgrasp.clients.bench.search import box_scene
    from stairgrasp.services.robot_model import threads
    from stairgrasp.services.search import SearchConfig, expand

    scene = box_scene(np.random.default_rng(1), 0.75, (0.55, 0.0), (0.06, 0.08, 0.12))
    obstacle = obstacle_from_points(scene.cloud, 0.01)
    points = scene.grasp_points[:8]
    runs = []
    for n in ("1", "2", "3"):
        monkeypatch.setenv("STAIRGRASP_KERNEL_THREADS", n)
        assert threads.kernel_threads() == int(n)
        runs.append(expand(points, obstacle, stair2, config=SearchConfig(mode="full", grid_min_configs=0)))
    for r in runs[1:]:
        np.testing.assert_array_equal(r.candidates.q_arm, runs[0].candidates.q_arm)
        np.testing.assert_array_equal(r.candidates.T_world_palm, runs[0].candidates.T_world_palm)
        np.testing.assert_array_equal(r.candidates.opening, runs[0].candidates.opening)
    assert len(runs[0].candidates) > 100
    parts = []
    out = threads.split_rows(10 * threads.MIN_ROWS, lambda lo, hi: parts.append((lo, hi)) or np.arange(lo, hi))
    np.testing.assert_array_equal(out, np.arange(10 * threads.MIN_ROWS))
    assert len(parts) == min(3 * threads.PARTS_PER_THREAD, 10) and sorted(parts)[0][0] == 0
    monkeypatch.setenv("STAIRGRASP_KERNEL_THREADS", "0")
    with pytest.raises(ValueError, match="STAIRGRASP_KERNEL_THREADS"):
        threads.kernel_threads()


def _near_contact_cases(scene, seed: int):
    """4000 random shape poses, half moved to touch the scene's boxes, with coal's verdicts, a shape table, the
    whole grid with its field and a region grid: the cases the exact pre-checks are judged on."""
    obstacle, boxes = scene
    rng = np.random.default_rng(seed)
    n = 4000
    ids = rng.integers(0, len(SHAPES), n)
    R, t = _poses(rng, n, [0.45, -0.15, 0.68], [0.75, 0.15, 1.05])
    near = rng.random(n) < 0.5
    t[near] = boxes[rng.choice(len(boxes), int(near.sum())), :3] + rng.normal(0.0, 0.02, (int(near.sum()), 3))
    truth = _coal_truth(obstacle, ids, R, t)
    table = ShapeTable(SHAPES, spacing=0.01)
    grid = VoxelGrid.from_obstacle(obstacle).with_distance()
    region = VoxelGrid.from_obstacle(obstacle, (np.array([0.5, -0.1, 0.7]), np.array([0.7, 0.1, 0.95])))
    return obstacle, ids, R, t, truth, table, grid, region


def test_cube_verdicts_never_contradict_coal_near_contact(scene) -> None:
    """The exact cube tests (``ShapeTable.cubes``, for what the field leaves to coal): on random poses, half of
    them moved to touch the scene (a shape centred near an occupied cube), on the whole grid and on a region
    grid, no FREE that coal finds in contact, no HIT that it finds free; they decide most of what the field
    could not; cylinders (not handled) and a coarsened grid decide nothing."""
    obstacle, ids, R, t, truth, table, grid, region = _near_contact_cases(scene, 45)
    decided = {}
    for name, g in (("grid", grid), ("region", region)):
        verdict = table.cubes(g, ids, R, t)
        assert not np.any(truth[verdict == FREE]), name
        assert np.all(truth[verdict == HIT]), name
        assert np.all(verdict[ids == 5] == UNKNOWN), name  # the cylinder
        decided[name] = (int(np.count_nonzero(verdict == FREE)), int(np.count_nonzero(verdict == HIT)))
    assert min(decided["grid"]) > 500 and min(decided["region"]) > 50, decided
    verdict = table.cubes(grid, ids, R, t)
    field = table.classify(grid, ids, R, t)
    m = np.flatnonzero(field == UNKNOWN)
    field[m] = table.refine(grid, ids[m], R[m], t[m])
    open_ = (field == UNKNOWN) & (ids != 5)
    assert open_.sum() > 100 and np.mean(verdict[open_] != UNKNOWN) > 0.8  # most of what the field left open
    assert np.all(table.cubes(VoxelGrid.from_obstacle(obstacle, coarsen=4), ids, R, t) == UNKNOWN)


def test_compiled_verdicts_are_the_numpy_tests_and_never_contradict_coal(scene) -> None:
    """``ShapeTable.verdicts`` (classify then refine in one compiled pass) on random poses, half of them near
    contact, whole and region grids: the numpy tests' verdicts (but for a placement's rounding at a cell
    boundary), never a FREE or HIT against coal; a coarsened grid goes the numpy way (FREE only)."""
    obstacle, ids, R, t, truth, table, grid, region = _near_contact_cases(scene, 46)
    for name, g in (("grid", grid), ("region", region.with_distance())):
        got = table.verdicts(g, ids, R, t)
        want = table.classify(g, ids, R, t)
        m = np.flatnonzero(want == UNKNOWN)
        want[m] = table.refine(g, ids[m], R[m], t[m])
        assert np.mean(got == want) > 0.999, name
        assert not np.any(truth[got == FREE]) and np.all(truth[got == HIT]), name
        assert np.count_nonzero(got == FREE) > 100 and np.count_nonzero(got == HIT) > 300, name
    coarse = VoxelGrid.from_obstacle(obstacle, coarsen=4)
    np.testing.assert_array_equal(table.verdicts(coarse, ids, R, t), table.classify(coarse, ids, R, t))


def _tree_cells(octree: coal.OcTree) -> set[tuple[int, int, int]]:
    """Every occupied leaf cell of the tree (pruned nodes split), read with ``toBoxes``."""
    from stairgrasp.services.robot_model.voxels import octree_cells

    cells = octree_cells(octree)  # a bare tree: always walked
    out = set()
    for lo, n in zip(cells.lo.tolist(), cells.n_side.tolist()):
        out.update((lo[0] + i, lo[1] + j, lo[2] + k) for i in range(n) for j in range(n) for k in range(n))
    return out


def test_cells_from_the_points_are_the_trees_cells() -> None:
    """``cells_from_points`` (what ``octree_cells`` reads for an obstacle ``obstacle_from_points`` built) gives
    the tree's own leaf cells: a scene cloud, points on cell faces (multiples of the resolution, float32
    rounding), a filled block (pruned nodes), points beyond octomap's 16-bit key range (dropped)."""
    from stairgrasp.services.robot_model.voxels import cells_from_points, octree_cells

    rng = np.random.default_rng(41)
    block = np.stack(np.meshgrid(*[np.arange(8) * 0.01 + 0.005] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    clouds = [_cloud(rng), np.round(rng.uniform(-1, 1, (5000, 3)), 2),
              rng.uniform(-1, 1, (5000, 3)).astype(np.float32).astype(np.float64), block + 0.32,
              np.vstack((rng.uniform(-1, 1, (300, 3)), [[400.0, 0.0, 0.0], [-327.69, 0.0, 0.0]]))]
    for res in (0.01, 0.02):
        for points in clouds:
            obstacle = obstacle_from_points(points, res)
            mine = cells_from_points(points, res)
            assert np.all(mine.n_side == 1) and np.array_equal(mine.hi, mine.lo + 1)
            truth = _tree_cells(obstacle.collisionGeometry())
            assert set(map(tuple, mine.lo.tolist())) == truth and len(mine.lo) == len(truth)
            read = octree_cells(obstacle)  # the registered points, not the tree
            np.testing.assert_array_equal(read.lo, mine.lo)
    assert len(_tree_cells(obstacle_from_points(block + 0.32, 0.01).collisionGeometry())) == 512
    moved = obstacle_from_points(clouds[0], 0.01)
    moved.setTransform(coal.Transform3s(np.eye(3), np.array([0.1, 0.0, 0.0])))
    assert octree_cells(moved) is None  # a moved obstacle is not read from its points
