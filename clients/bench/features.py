"""``bench features``: selection-core speed: features + scores for 1000 candidates on a 25k-point cloud (goal
<= 10 ms), and the orthogonal / componentwise planners on one segment.

The features are the shipped model's set (``rank``: 56, with the boxes' segment labels and the candidates'
openings, standoffs and spreads, as the selection service computes them) scored by the shipped model, and the
seed's 19 for comparison. The compiled feature code
(numba, ``cache=True``) is loaded or compiled by a process's first call: that call's time is printed on its own
line, before the warm repeats. Each other line prints the median wall time and the least CPU time of the process
(all threads) over the repeats (the machine is shared: the CPU time is what the code costs, the wall time what a
caller saw). ``--workers 2`` runs the features on two threads.

The cloud is a SwissRanger-like frame (176 x 144 rays, 47.5 x 39.6 deg, seed 000 / ROBOT_FACTS) cast
analytically at a table with three boxes, so the local-region density is the real sensor's (seed 001 section 2:
"around 500 points" per region). Candidates: 50 palm poses about each of 20 grasp points on the boxes.

    stairgrasp bench features [--candidates 1000] [--repeats 7] [--workers 1]
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .common import BenchOptions, SuiteOption

__all__ = ["OPTIONS", "run"]

OPTIONS = (SuiteOption("--candidates", int, 1000, "candidates"),
           SuiteOption("--repeats", int, 7, "timed repeats"),
           SuiteOption("--workers", int, 1, "feature threads"))

BOXES = [  # (min corner, max corner) [m]
    (np.array([0.70, -0.15, 0.75]), np.array([0.80, -0.10, 0.95])),
    (np.array([0.85, 0.00, 0.75]), np.array([1.00, 0.08, 0.82])),
    (np.array([0.65, 0.12, 0.75]), np.array([0.72, 0.30, 0.85])),
]


def swissranger_cloud(width: int = 176, height: int = 144) -> np.ndarray:
    """Ray-cast (width * height) depth returns from a camera above and behind the table; world frame [m]."""
    eye = np.array([0.25, 0.0, 1.45])
    target = np.array([0.85, 0.0, 0.75])
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    u = np.tan(np.deg2rad(47.5 / 2)) * np.linspace(-1, 1, width)
    v = np.tan(np.deg2rad(39.6 / 2)) * np.linspace(-1, 1, height)
    uu, vv = np.meshgrid(u, v)
    d = fwd + uu[..., None] * right + vv[..., None] * up
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
    t_best = np.full(len(d), np.inf)
    t_table = (0.75 - eye[2]) / d[:, 2]  # the table top, large enough to fill the view
    t_best = np.where(t_table > 0, t_table, t_best)
    for lo, hi in BOXES:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - eye) / d, (hi - eye) / d
        t_near = np.minimum(t1, t2).max(axis=1)
        t_far = np.maximum(t1, t2).min(axis=1)
        hit = (t_near <= t_far) & (t_near > 0)
        t_best = np.where(hit & (t_near < t_best), t_near, t_best)
    rng = np.random.default_rng(0)
    t_best = t_best + rng.normal(0, 0.004, len(t_best))  # 4 mm range noise
    return eye + t_best[:, None] * d


def box_labels(cloud: np.ndarray) -> np.ndarray:
    """(N,) the segment label of each point: the box it lies on (0, 1, 2), or -1 (the table)."""
    labels = np.full(len(cloud), -1)
    for k, (lo, hi) in enumerate(BOXES):
        labels[np.all((cloud >= lo - 0.005) & (cloud <= hi + 0.005), axis=1) & (labels < 0)] = k
    return labels


def candidates(cloud: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n palm poses: 20 grasp points on the boxes, n / 20 random approaches each, palm 5 cm before the point."""
    on_box = np.zeros(len(cloud), dtype=bool)
    for lo, hi in BOXES:
        on_box |= np.all((cloud >= lo - 0.005) & (cloud <= hi + 0.005), axis=1)
    points = cloud[rng.choice(np.flatnonzero(on_box), size=20, replace=False)]
    from scipy.spatial.transform import Rotation

    R = Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()
    flip = np.where(R[:, 2, 2] > 0, -1.0, 1.0)[:, None]
    R[:, :, 1] *= flip  # flipping y and z together keeps a rotation ...
    R[:, :, 2] *= flip  # ... with out pointing down (an approach from above)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = points[np.arange(n) % 20] - 0.05 * R[:, :, 2]
    return T


class _Timing:
    """Median wall time and least process CPU time [ms] over the repeats."""

    def __init__(self, wall: list[float], cpu: list[float]) -> None:
        self.wall, self.cpu = float(np.median(wall)), float(np.min(cpu))

    def __format__(self, spec: str) -> str:
        return f"{self.wall:8.2f} ms wall {self.cpu:8.2f} ms cpu"


def _ms(fn, repeats: int) -> tuple[_Timing, object]:
    wall, cpu, out = [], [], None
    fn()  # warm-up (first-call allocations, BLAS pool discovery)
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    return _Timing(wall, cpu), out


def run(options: BenchOptions) -> dict[str, Any]:
    from stairgrasp.services.robot_model.hand import Sphere
    from stairgrasp.services.robot_model.hand_geometry import HandGeometry
    from stairgrasp.services.search import best_component, orthogonal_grasps
    from stairgrasp.services.selection import (CloudIndex, FeatureConfig, compute_features, feature_set_config,
                                               load_model, score)
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    n_candidates, repeats, workers = options.param("candidates"), options.param("repeats"), options.param("workers")
    if n_candidates < 20 or repeats < 1 or workers < 1:
        raise ValueError(f"need --candidates >= 20, --repeats >= 1 and --workers >= 1, got {n_candidates}, "
                         f"{repeats}, {workers}")
    rng = np.random.default_rng(1)
    geom = HandGeometry(grasp_sphere=Sphere(0.05, 0.05), region_sphere=Sphere(0.10, 0.10),
                        fingertip_extension_open=0.10, fingertip_extension_closed=0.06, hand_half_height=0.05)
    cloud = swissranger_cloud()
    labels = box_labels(cloud)
    T = candidates(cloud, n_candidates, rng)
    openings = rng.uniform(0.0, 1.0, len(T))
    extra = {"standoffs": rng.uniform(0.0, 0.04, len(T)), "spread_share": rng.integers(0, 3, len(T)) / 2.0}
    model = load_model(SHIPPED_MODEL_PATH)
    shipped = feature_set_config(model.feature_set, FeatureConfig(workers=workers))
    seed = FeatureConfig(workers=workers)

    def features(cloud_or_index: Any) -> np.ndarray:
        return compute_features(cloud_or_index, T, geom, shipped, openings=openings, labels=labels, **extra)

    t0, c0 = time.perf_counter(), time.process_time()
    compute_features(cloud, T[:20], geom, shipped, openings=openings[:20], labels=labels,
                     **{k: v[:20] for k, v in extra.items()})  # loads or compiles
    score(model, np.zeros((2, len(model.feature_names))))
    first = _Timing([(time.perf_counter() - t0) * 1e3], [(time.process_time() - c0) * 1e3])
    t_index, index = _ms(lambda: CloudIndex(cloud), repeats)
    t_seed, _ = _ms(lambda: compute_features(index, T, geom, seed, openings=openings), repeats)
    t_feat, F = _ms(lambda: features(index), repeats)
    t_score, _ = _ms(lambda: score(model, F), repeats)
    t_all, _ = _ms(lambda: score(model, features(cloud)), repeats)
    lo, hi = BOXES[0]
    segment = cloud[np.all((cloud >= lo - 0.005) & (cloud <= hi + 0.005), axis=1)]
    t_orth, targets = _ms(lambda: orthogonal_grasps(segment, geom), repeats)
    t_comp, _ = _ms(lambda: best_component(segment, seed=0), max(1, repeats // 3))
    lines = [f"cloud {len(cloud)} points, {len(T)} candidates, region points mean {F[:, 0].mean():.0f} "
             f"(max {F[:, 0].max():.0f})",
             f"first call (20 cand.) {first}   (numba: loads the cached code, or compiles it)",
             f"index build           {t_index}",
             f"features seed (19)    {t_seed}",
             f"features {model.feature_set} ({F.shape[1]})    {t_feat}   (the shipped model's set, prebuilt index)",
             f"score                 {t_score}   (the shipped model: {type(model).__name__})",
             f"index+features+score  {t_all}   (goal <= 10 ms)",
             f"orthogonal planner    {t_orth}  ({len(segment)} segment points, {len(targets)} targets)",
             f"componentwise segment {t_comp}"]
    timings = {"first_call": first, "index": t_index, "features_seed": t_seed, "features": t_feat,
               "score": t_score, "index_features_score": t_all, "orthogonal": t_orth, "componentwise": t_comp}
    md = (f"## features ({n_candidates} candidates, {repeats} repeats, {workers} worker(s))\n\n```\n"
          + "\n".join(lines) + "\n```\n")
    return {"trials": repeats, "success_rate": None, "lift_rate": None, "per_object": {},
            "latency_ms": {"p50": t_all.wall, "p90": None},
            "timings_ms": {k: {"wall": t.wall, "cpu": t.cpu} for k, t in timings.items()}, "markdown": md}
