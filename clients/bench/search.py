"""``bench search``: the grasp search core on a box on the table, 20 grasp points, naive / roll / full.

Prints the process's first full search apart (numba's kernels are compiled, or loaded from its cache, on first
use), then the time per search (median and minimum over repeats: the machine is shared), the funnel, IK solves
per second (inside search and on random targets, closed-form and damped least squares) and collision checks
per second (one coal call at a time, and batched with the voxel pre-classification and the distance field).
``full`` runs twice: with the robot's closed-form IK (the default) and with DLS (``closed_form_ik=False``); and
once more with every collision check asked of coal (``full/exact``, no grid), whose candidates and funnel the
fast path must equal (the disagreements are counted). ``full/support`` is ``full`` with the table as the
scene's support plane (``search.support``: the fingertips checked against the box's points and the plane, as
the service does for a Scene with a plane), beside its own coal-only run. Numbers only: nothing here asserts a
time.

    stairgrasp bench search [--robot stair2|toy] [--repeats 3] [--seed 0]

``--robot toy`` is the test suite's toy arm (``tests/data``, a source checkout only).
"""

from __future__ import annotations

import json
import logging
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .common import BenchOptions, SuiteOption

if TYPE_CHECKING:
    from stairgrasp.services.robot_model import RobotModel

__all__ = ["OPTIONS", "run"]

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[2]  # the source checkout (the toy robot lives in tests/data)
OPTIONS = (SuiteOption("--repeats", int, 3, "searches per mode"),)
ROBOTS = ("stair2", "toy")


@dataclass(frozen=True)
class Scene:
    cloud: np.ndarray  # (N, 3) world points [m]
    grasp_points: np.ndarray  # (20, 3)


def load_robot(name: str) -> RobotModel:
    from stairgrasp.services.robot_model import RobotModel
    from stairgrasp.services.robot_model.hand import HandModel

    if name == "toy":
        data = ROOT / "tests" / "data"
        if not (data / "toy_arm.xml").is_file():
            raise ValueError(f"--robot toy needs the source checkout's tests/data ({data} is missing)")
        hand = HandModel.from_dict(json.loads((data / "toy_hand.json").read_text()))
        return RobotModel.from_mjcf(data / "toy_arm.xml", hand, [f"j{i}" for i in range(1, 8)],
                                    (0.0, -1.0, 0.0, 2.0, 0.0, 0.0, 0.0))
    from stairgrasp.adapters.stair2.robot import STAIR2

    # seeded from the working posture, as the services build it (services/robots.py)
    return RobotModel.from_mjcf(STAIR2.mjcf_path, STAIR2.hand, STAIR2.arm_joints, STAIR2.ready_q or STAIR2.home_q)


def box_scene(rng: np.random.Generator, table_z: float, centre_xy: tuple[float, float],
              size: tuple[float, float, float], density: float = 20000.0) -> Scene:
    """A box on a table seen from the robot's side: top, front (-x) and +y faces, and the table around it."""
    h = np.asarray(size) / 2
    c = np.array([centre_xy[0], centre_xy[1], table_z + h[2]])
    faces = []
    for axis, sign in ((2, 1), (0, -1), (1, 1)):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        n = int(4 * h[u_ax] * h[v_ax] * density) + 1
        p = np.zeros((n, 3))
        p[:, u_ax] = rng.uniform(-h[u_ax], h[u_ax], n)
        p[:, v_ax] = rng.uniform(-h[v_ax], h[v_ax], n)
        p[:, axis] = sign * h[axis]
        faces.append(p + c)
    box = np.vstack(faces)
    t = np.c_[rng.uniform(0.30, 1.0, 8000), rng.uniform(-0.5, 0.5, 8000), np.full(8000, table_z)]
    t = t[~np.all(np.abs(t[:, :2] - c[:2]) < h[:2], axis=1)]
    grasp = box[rng.choice(len(box), 20, replace=False)]
    return Scene(cloud=np.vstack((t, box)), grasp_points=grasp)


def ik_rate(model: RobotModel, rng: np.random.Generator, n: int = 200) -> dict[str, tuple[float, float]]:
    """(solves per second, success fraction) on FK-generated targets (reachable by construction): DLS one target
    at a time, and the closed-form solver (when the robot has one) on all targets in one call."""
    from stairgrasp.services.robot_model import IKConfig, solve_ik

    q = rng.uniform(model.arm_lower, model.arm_upper, (n, model.n_arm))
    targets = np.array([model.fk_arm(x) for x in q])
    cfg = IKConfig(max_solutions=1, n_random_seeds=2)
    t, ok = time.perf_counter(), 0
    for T in targets:
        ok += bool(solve_ik(model, T[:3, 3], T[:3, 2], model.home_q_arm, cfg))
    out = {"dls": (n / (time.perf_counter() - t), ok / n)}
    if model.closed_form_ik is not None:
        t = time.perf_counter()
        _, good = model.closed_form_ik.solve(targets[:, :3, 3], targets[:, :3, 2], np.tile(model.home_q_arm, (n, 1)))
        out["closed_form"] = (n / (time.perf_counter() - t), float(good.mean()))
    return out


def collision_rates(model: RobotModel, obstacle, rng: np.random.Generator, n: int = 2000) -> dict[str, float]:
    """Checks per second: one hand geom vs the octree (coal, and batched through the voxel grid), the whole
    arm (obstacle + self; one at a time and batched), the whole hand (one at a time)."""
    from stairgrasp.services.robot_model.voxels import ShapeTable, VoxelGrid

    qs = [model.q_full(rng.uniform(model.arm_lower, model.arm_upper)) for _ in range(n)]
    T_palm_geom = model.hand_placements(model.hand.joint_values(model.hand.spread_names[0], 0.5))
    Ts = [model.fk(q, "palm") for q in qs]
    out = {}
    t = time.perf_counter()
    for T in Ts:
        model.hand_geom_hits(T, T_palm_geom[0], 0, obstacle, 0.015)
    out["hand_geom_checks_per_s"] = n / (time.perf_counter() - t)
    t = time.perf_counter()
    grid = VoxelGrid.from_obstacle(obstacle)
    shapes = ShapeTable(model.hand_geometries(), spacing=0.01)
    T = np.array(Ts) @ T_palm_geom[0]
    R_geom, t_geom = T[:, :3, :3], T[:, :3, 3] - 0.015 * np.array(Ts)[:, :3, 2]
    shapes.classify(grid, np.zeros(n, dtype=np.int64), R_geom, t_geom)
    out["hand_geom_classified_per_s (grid, incl. build)"] = n / (time.perf_counter() - t)
    t = time.perf_counter()
    fielded = grid.with_distance()
    verdict = shapes.classify(fielded, np.zeros(n, dtype=np.int64), R_geom, t_geom)
    unsure = np.flatnonzero(verdict == 2)
    verdict[unsure] = shapes.refine(fielded, np.zeros(unsure.size, dtype=np.int64), R_geom[unsure], t_geom[unsure])
    out["hand_geom_classified_per_s (grid + distance field, incl. build)"] = n / (time.perf_counter() - t)
    out["hand_geom_left_to_coal (grid + field) [%]"] = 100.0 * float(np.mean(verdict == 2))
    ids = np.zeros(n, dtype=np.int64)
    shapes.verdicts(fielded, ids[:1], R_geom[:1], t_geom[:1])  # compiled on first use: not timed
    shapes.cubes(fielded, ids[:1], R_geom[:1], t_geom[:1])
    t = time.perf_counter()
    verdict = shapes.verdicts(fielded, ids, R_geom, t_geom)
    unsure = np.flatnonzero(verdict == 2)
    verdict[unsure] = shapes.cubes(fielded, ids[unsure], R_geom[unsure], t_geom[unsure])
    out["hand_geom_classified_per_s (compiled grid + field + cube tests, grid built)"] = n / (time.perf_counter() - t)
    out["hand_geom_left_to_coal (compiled) [%]"] = 100.0 * float(np.mean(verdict == 2))
    out["compiled / coal checks per s [ratio]"] = (out["hand_geom_classified_per_s (compiled grid + field + cube "
                                                   "tests, grid built)"] / out["hand_geom_checks_per_s"])
    t = time.perf_counter()
    for q in qs:
        model.arm_in_collision(q, obstacle)
    out["arm_checks_per_s"] = n / (time.perf_counter() - t)
    t = time.perf_counter()
    model.arm_collisions(np.array(qs), obstacle, grid)
    out["arm_checks_per_s (batched)"] = n / (time.perf_counter() - t)
    t = time.perf_counter()
    for q in qs:
        model.hand_in_collision(q, obstacle, 0.015)
    out["hand_checks_per_s"] = n / (time.perf_counter() - t)
    return out


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.services.robot_model import obstacle_from_points
    from stairgrasp.services.search import SearchConfig, expand, fingertip_support

    robot, repeats, seed = options.robot, options.param("repeats"), options.seed
    if robot not in ROBOTS:
        raise ValueError(f"bench search: --robot {robot!r}; allowed: {', '.join(ROBOTS)}")
    if repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {repeats}")
    rng = np.random.default_rng(seed)
    model = load_robot(robot)
    table_z = 0.75 if robot == "stair2" else 0.70
    scene = box_scene(rng, table_z, (0.55, 0.0), (0.06, 0.08, 0.12))
    t = time.perf_counter()
    obstacle = obstacle_from_points(scene.cloud, 0.01)
    lines = [f"robot {robot}: {len(scene.cloud)} cloud points, octree in {(time.perf_counter() - t) * 1e3:.1f} ms, "
             f"closed-form IK: {model.closed_form_ik is not None}"]
    # the process's first search: the compiled kernels (numba, robot_model) are compiled or loaded from their
    # cache, the hand table built; reported apart from the timed repeats below
    t = time.perf_counter()
    expand(scene.grasp_points, obstacle, model, config=SearchConfig(mode="full"))
    first_ms = (time.perf_counter() - t) * 1e3
    lines.append(f"first full search in this process (kernels compiled or loaded from numba's cache): "
                 f"{first_ms:.0f} ms")
    # the table as the support plane, labelled as perception would (-1: within 1 cm of the table)
    cfg = SearchConfig()
    labels = np.where(scene.cloud[:, 2] - table_z > 0.01, 0, -1)
    support = fingertip_support(scene.cloud, labels, np.array([0.0, 0.0, 1.0]), table_z, cfg.support_band,
                                cfg.support_tolerance)
    runs = [("naive", SearchConfig(mode="naive"), None), ("roll", SearchConfig(mode="roll"), None),
            ("full", SearchConfig(mode="full"), None),
            ("full/dls", SearchConfig(mode="full", closed_form_ik=False), None),
            ("full/support", SearchConfig(mode="full"), support)]
    modes: dict[str, Any] = {}
    for label, cfg, on in runs:
        times, result = [], None
        for _ in range(repeats):
            t = time.perf_counter()
            result = expand(scene.grasp_points, obstacle, model, config=cfg, support=on)
            times.append((time.perf_counter() - t) * 1e3)
        f = result.funnel
        n_ik = f.directions - (f.outside_approach_cone if cfg.mode == "full" else 0)
        funnel = {k: v for k, v in f.as_dict().items() if not k.startswith("ms_")}
        modes[label] = {"median_ms": statistics.median(times), "min_ms": min(times),
                        "candidates": len(result.candidates), "funnel": funnel}
        lines.append(f"{label:8s}: {statistics.median(times):7.1f} ms median, {min(times):7.1f} min (of {repeats})"
                     f"  candidates {len(result.candidates):5d}"
                     f"  ik {f.ms_ik:.0f} ms ({n_ik / max(f.ms_ik, 1e-9) * 1e3:.0f} solves/s)"
                     f"  arm {f.ms_arm_collision:.0f} ms  hand {f.ms_hand_collision:.0f} ms")
        lines.append(f"          funnel {funnel}")
    # the exact path: every check asked of coal; the fast path's candidates and funnel must be its
    t = time.perf_counter()
    exact = expand(scene.grasp_points, obstacle, model, config=SearchConfig(mode="full", grid_min_configs=10**9))
    exact_ms = (time.perf_counter() - t) * 1e3
    fast = expand(scene.grasp_points, obstacle, model, config=SearchConfig(mode="full"))
    keys = [[(c.point_index, c.spread, c.opening, c.standoff, c.q_arm.tobytes(), c.q_hand.tobytes())
             for c in r.candidates] for r in (fast, exact)]
    disagreements = len(set(keys[0]) ^ set(keys[1]))
    n_spreads = len(model.hand.spread_names)  # the grid's route asks the palm's roll core before the arm
    same_funnel = fast.funnel.route_counts(n_spreads) == exact.funnel.route_counts(n_spreads)
    modes["full/exact"] = {"ms": exact_ms, "candidates": len(exact.candidates), "disagreements": disagreements,
                           "same_order": keys[0] == keys[1], "same_funnel": same_funnel}
    lines.append(f"full/exact (coal for every check): {exact_ms:7.1f} ms (once)  candidates {len(exact.candidates)}"
                 f"  disagreements with full: {disagreements}  same order: {keys[0] == keys[1]}"
                 f"  same funnel: {same_funnel}")
    exact = expand(scene.grasp_points, obstacle, model, config=SearchConfig(mode="full", grid_min_configs=10**9),
                   support=support)
    fast = expand(scene.grasp_points, obstacle, model, config=SearchConfig(mode="full"), support=support)
    keys = [[(c.point_index, c.spread, c.opening, c.standoff, c.q_arm.tobytes(), c.q_hand.tobytes())
             for c in r.candidates] for r in (fast, exact)]
    disagreements = len(set(keys[0]) ^ set(keys[1]))
    modes["full/support/exact"] = {"candidates": len(exact.candidates), "disagreements": disagreements,
                                   "same_order": keys[0] == keys[1]}
    lines.append(f"full/support/exact (coal for every check): candidates {len(exact.candidates)}"
                 f"  disagreements with full/support: {disagreements}  same order: {keys[0] == keys[1]}")
    ik = ik_rate(model, rng)
    for name, (rate, ok) in ik.items():
        lines.append(f"IK ({name}) on random reachable targets: {rate:.0f} solves/s, {ok:.0%} solved")
    collisions = collision_rates(model, obstacle, rng)
    for k, v in collisions.items():
        lines.append(f"{k}: {v:.0f}" if v >= 10 else f"{k}: {v:.2f}")
    md = f"## search ({robot}, {repeats} repeats, seed {seed})\n\n```\n" + "\n".join(lines) + "\n```\n"
    full = modes["full"]
    return {"trials": repeats, "success_rate": None, "lift_rate": None, "per_object": {},
            "latency_ms": {"p50": full["median_ms"], "p90": None}, "first_call_ms": first_ms, "modes": modes,
            "ik": {k: {"solves_per_s": r, "solved": ok} for k, (r, ok) in ik.items()}, "collisions": collisions,
            "markdown": md}
