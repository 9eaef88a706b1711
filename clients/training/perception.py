"""Training the grasp-point classifier (seed 000 chapter 3) on synthetic scenes labelled by a geometric proxy.

Seed 000 trained on hand-labelled patches; here labels come from ``graspable_proxy``, a documented geometric
stand-in that simulated grasp trials are to validate (``stairgrasp bench perception-precision`` reports how
often the top-20 points lead to a held grasp). ``rebuild_shipped_model`` regenerates the perception service's
``model/grasp_points.json`` deterministically (wired to ``stairgrasp train perception``); the model's format,
loading and scoring stay in the service (``services/perception/classifier.py``).

The synthetic scenes: a table with random boxes, solid cylinders, plates and bowls (fixed primitives, each a
dense surface sample as its ground truth), cast by the adapter's time-of-flight camera
(``adapters/stair2/camera.py``) in a ``StaticWorld`` with the training sensor model ``SYNTHETIC_CAMERA``
(176 x 144, about 47.5 x 39.6 deg, 4 mm noise on the z-depth, 2% random dropout; ROBOT_FACTS.md "Sensors").
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from stairgrasp.adapters.stair2.camera import ToFConfig, camera_pose_looking_at
from stairgrasp.adapters.stair2.objects import Part
from stairgrasp.adapters.stair2.world import StaticWorld
from stairgrasp.services.perception.classifier import SHIPPED_MODEL_PATH, GraspPointModel, save_model
from stairgrasp.services.perception.cloud import Workspace
from stairgrasp.services.perception.core import PerceptionConfig, perceive_geometry, query_mask
from stairgrasp.services.perception.errors import ConfigError, PerceptionError
from stairgrasp.services.perception.features import grasp_point_features

__all__ = [
    "MODEL_VERSION",
    "SYNTHETIC_CAMERA",
    "TABLE_TOP_Z",
    "Dataset",
    "ProxyConfig",
    "SceneObject",
    "SyntheticScene",
    "build_dataset",
    "graspable_proxy",
    "label_scene_points",
    "random_objects",
    "random_scene",
    "rebuild_shipped_model",
    "render_scene",
    "sample_box_surface",
    "sample_cylinder_surface",
    "synthetic_training_scenes",
    "TRIAL_C",
    "TRIAL_LABELS",
    "train",
    "train_on_trials",
]

log = logging.getLogger(__name__)

MODEL_VERSION = "1.0.0"

TABLE_TOP_Z = 0.75
TABLE_CENTRE_XY = (0.75, 0.0)
TABLE_HALF_XY = (0.35, 0.5)

SYNTHETIC_CAMERA = ToFConfig(noise_on="depth", noise_sigma=0.004, dropout=0.02, min_range=0.0, max_range=19.0,
                             min_cos_incidence=0.0)
"""The training scenes' sensor: the SwissRanger's image and field of view, 4 mm noise on the z-depth, 2% of
the returns lost at random, every hit returned (no range or grazing-angle limits)."""


# ----------------------------------------------------------------------------------------------------------
# synthetic scenes


@dataclass(frozen=True)
class SceneObject:
    """One object: ``kind`` (box, cylinder, plate, bowl), ``geoms`` as (type, size (3,), pos (3,), yaw) tuples in
    the world frame, and ``surface_world`` (M, 3), a dense sample of its surface [m]."""

    kind: str
    geoms: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float], float], ...]
    surface_world: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """Mean of the surface sample (3,) [m]."""
        return self.surface_world.mean(axis=0)


@dataclass(frozen=True)
class SyntheticScene:
    """A depth frame with its truth. ``depth``, ``K``, ``T_world_camera`` are a depth frame's (``perceive``
    takes the scene as its frame).

    Attributes:
        depth: (H, W) float32 [m], 0 where invalid (noisy, with dropout).
        depth_clean: (H, W) float32, the noise-free cast.
        object_image: (H, W) int32, the object index hit by each pixel; -1 for table, floor or nothing.
        objects: the scene's objects, indexed as in ``object_image``.
        workspace: a box around the table top.
    """

    depth: np.ndarray
    depth_clean: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    object_image: np.ndarray
    objects: tuple[SceneObject, ...]
    workspace: Workspace


def sample_box_surface(size, pos, yaw: float, rng: np.random.Generator, density: float) -> np.ndarray:
    """Uniform samples (M, 3) [m] of the surface of a box (half sizes ``size``, centre ``pos``, yaw about z),
    ``density`` points per m^2."""
    h = np.asarray(size, float)
    areas = 8.0 * np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]])  # face pair areas
    out = []
    for axis in range(3):
        n = max(int(areas[axis] * density), 8)
        uv = rng.uniform(-1.0, 1.0, size=(n, 3)) * h
        uv[:, axis] = np.where(rng.random(n) < 0.5, -h[axis], h[axis])
        out.append(uv)
    return _place(np.concatenate(out), pos, yaw)


def sample_cylinder_surface(size, pos, yaw: float, rng: np.random.Generator, density: float) -> np.ndarray:
    """Uniform samples (M, 3) [m] of a z-axis cylinder's surface (``size`` = (radius, half height)), ``density``
    points per m^2."""
    r, hh = size[0], size[1]
    n_side = max(int(2 * np.pi * r * 2 * hh * density), 8)
    n_cap = max(int(2 * np.pi * r * r * density), 8)
    a = rng.uniform(0, 2 * np.pi, n_side)
    side = np.stack((r * np.cos(a), r * np.sin(a), rng.uniform(-hh, hh, n_side)), axis=1)
    rr = r * np.sqrt(rng.random(n_cap))
    b = rng.uniform(0, 2 * np.pi, n_cap)
    cap = np.stack((rr * np.cos(b), rr * np.sin(b), np.where(rng.random(n_cap) < 0.5, -hh, hh)), axis=1)
    return _place(np.concatenate((side, cap)), pos, yaw)


def _place(p_local: np.ndarray, pos, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return p_local @ R.T + np.asarray(pos, float)


def _object_geoms(kind: str, xy, yaw: float, rng: np.random.Generator):
    z0 = TABLE_TOP_Z
    if kind == "box":
        hx, hy = rng.uniform(0.02, 0.15, 2)
        hz = rng.uniform(0.015, 0.12)
        return [("box", (hx, hy, hz), (xy[0], xy[1], z0 + hz), yaw)], max(hx, hy) * np.sqrt(2)
    if kind == "cylinder":
        r, hz = rng.uniform(0.025, 0.08), rng.uniform(0.03, 0.12)
        return [("cylinder", (r, hz, 0.0), (xy[0], xy[1], z0 + hz), yaw)], r
    if kind == "plate":
        r, hz = rng.uniform(0.08, 0.13), rng.uniform(0.01, 0.0125)
        return [("cylinder", (r, hz, 0.0), (xy[0], xy[1], z0 + hz), yaw)], r
    # bowl: a bottom disc and a ring of thin wall boxes
    r, hz, t = rng.uniform(0.06, 0.12), rng.uniform(0.025, 0.045), 0.004
    geoms = [("cylinder", (r * 0.6, 0.002, 0.0), (xy[0], xy[1], z0 + 0.002), yaw)]
    n = 16
    half_len = r * np.tan(np.pi / n) + t
    for k in range(n):
        a = yaw + 2 * np.pi * k / n
        geoms.append(("box", (t, half_len, hz), (xy[0] + r * np.cos(a), xy[1] + r * np.sin(a), z0 + hz), a))
    return geoms, r + t


def random_objects(rng: np.random.Generator, n_objects: int) -> list[tuple[str, list]]:
    """Up to ``n_objects`` non-overlapping random objects on the table: (kind, geoms) pairs."""
    kinds = ("box", "box", "cylinder", "plate", "bowl")
    placed: list[tuple[np.ndarray, float]] = []
    objects = []
    for _ in range(40 * n_objects):
        if len(objects) == n_objects:
            break
        kind = kinds[rng.integers(len(kinds))]
        xy = np.array(TABLE_CENTRE_XY) + rng.uniform(-1.0, 1.0, 2) * (0.2, 0.3)
        geoms, radius = _object_geoms(kind, xy, rng.uniform(-np.pi, np.pi), rng)
        if all(np.linalg.norm(xy - c) > radius + rc + 0.06 for c, rc in placed):
            placed.append((xy, radius))
            objects.append((kind, geoms))
    return objects


def _part(kind: str, size, pos, yaw: float) -> Part:
    """A (type, size, pos, yaw) geom as a world-frame part of a ``StaticWorld`` (cylinders: radius, half height)."""
    return Part(kind, tuple(size if kind == "box" else size[:2]), tuple(pos),
                (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)))


def render_scene(
    objects: list[tuple[str, list]],
    T_world_camera: np.ndarray,
    rng: np.random.Generator,
    camera: ToFConfig = SYNTHETIC_CAMERA,
    surface_density: float = 40000.0,
) -> SyntheticScene:
    """Cast a table (top at z = 0.75 m) on a floor plus ``objects`` (from ``random_objects``) with the adapter's
    camera (noise from ``rng``), then sample each object's surface (also from ``rng``)."""
    cx, cy = TABLE_CENTRE_XY
    hx, hy = TABLE_HALF_XY
    parts = [[_part(k, s, p, y) for k, s, p, y in geoms] for _, geoms in objects]
    with StaticWorld(parts, TABLE_CENTRE_XY, TABLE_HALF_XY, TABLE_TOP_Z) as world:
        shot = world.capture(T_world_camera, camera, rng)
    scene_objects = []
    for kind, geoms in objects:
        samples = [
            (sample_box_surface if k == "box" else sample_cylinder_surface)(s, p, y, rng, surface_density)
            for k, s, p, y in geoms
        ]
        surface = np.concatenate(samples)
        surface.setflags(write=False)
        scene_objects.append(SceneObject(kind, tuple((k, tuple(s), tuple(p), y) for k, s, p, y in geoms), surface))
    workspace = Workspace(
        np.array([cx - hx, cy - hy, TABLE_TOP_Z - 0.1]), np.array([cx + hx, cy + hy, TABLE_TOP_Z + 0.6])
    )
    frame = shot.frame
    return SyntheticScene(np.asarray(frame.depth), shot.depth_clean, np.asarray(frame.K),
                          np.asarray(frame.T_world_camera), shot.object_image, tuple(scene_objects), workspace)


def random_scene(seed: int, n_objects: int | None = None, camera: ToFConfig = SYNTHETIC_CAMERA) -> SyntheticScene:
    """One random table scene, deterministic in ``seed``: 1-4 objects, a camera jittered about
    (0.05, 0, 1.45) m looking at the table centre."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5)) if n_objects is None else n_objects
    objects = random_objects(rng, n)
    eye = np.array([0.05, 0.0, 1.45]) + rng.uniform(-1.0, 1.0, 3) * (0.05, 0.15, 0.1)
    target = np.array([TABLE_CENTRE_XY[0], TABLE_CENTRE_XY[1], TABLE_TOP_Z]) + rng.uniform(-0.05, 0.05, 3)
    return render_scene(objects, camera_pose_looking_at(eye, target), rng, camera)


# ----------------------------------------------------------------------------------------------------------
# labels, data, training
@dataclass(frozen=True)
class ProxyConfig:
    """The graspability proxy's numbers.

    Attributes:
        aperture: widest object the BarrettHand closes across [m] (about 15 cm between opposed fingers).
        top_band: a point must lie within this of the object's top [m] (a hand reaches tops and top edges).
        max_extent: objects wider than this horizontally are "too large" [m].
        slab: half-width of the finger plane swept through the point [m].
        band: half-height of the surface band around the point's height [m].
        n_directions: horizontal closing directions tried, over 180 degrees.
    """

    aperture: float = 0.15
    top_band: float = 0.05
    max_extent: float = 0.30
    slab: float = 0.01
    band: float = 0.02
    n_directions: int = 8

    def __post_init__(self) -> None:
        if min(self.aperture, self.top_band, self.max_extent, self.slab, self.band) <= 0 or self.n_directions < 1:
            raise ConfigError(f"proxy lengths must be positive and n_directions >= 1, got {self}")


def graspable_proxy(p_world: np.ndarray, surface_world: np.ndarray, config: ProxyConfig = ProxyConfig()) -> np.ndarray:
    """Is a hand centred at each point able to close on the object? (N,) bool. THE LABEL PROXY.

    A point p on an object (whose surface is sampled densely by ``surface_world`` (M, 3), world z up, the object
    standing on its lowest point) is positive when all hold:

    1. the object is not too large: its horizontal extent (max over 8 directions) <= ``max_extent``;
    2. p is near the top: height(p) >= top - ``top_band``;
    3. the object's local width fits the hand: for some horizontal direction d, the surface points in the
       finger slab through p along d (within ``slab`` of the line, within ``band`` of p's height) span at most
       ``aperture`` along d.

    This is a geometric stand-in for hand labels; simulated grasp trials validate it (see module docstring).
    """
    p = np.asarray(p_world, dtype=np.float64)
    s = np.asarray(surface_world, dtype=np.float64)
    out = np.zeros(p.shape[0], dtype=bool)
    if p.shape[0] == 0 or s.shape[0] == 0:
        return out
    angles = np.pi * np.arange(config.n_directions) / config.n_directions
    d = np.stack((np.cos(angles), np.sin(angles)), axis=1)  # (D, 2) closing directions
    d_perp = np.stack((-d[:, 1], d[:, 0]), axis=1)
    proj = s[:, :2] @ d.T
    if float((proj.max(axis=0) - proj.min(axis=0)).max()) > config.max_extent:
        return out
    z_top = float(s[:, 2].max())
    candidates = np.flatnonzero(p[:, 2] >= z_top - config.top_band)
    order = np.argsort(s[:, 2])
    sz = s[order, 2]
    for i in candidates:
        lo, hi = np.searchsorted(sz, (p[i, 2] - config.band, p[i, 2] + config.band))
        if hi - lo == 0:
            continue
        rel = s[order[lo:hi], :2] - p[i, :2]
        along, across = rel @ d.T, rel @ d_perp.T  # (B, D)
        in_slab = np.abs(across) < config.slab
        span = np.where(in_slab, along, -np.inf).max(axis=0) - np.where(in_slab, along, np.inf).min(axis=0)
        out[i] = bool(np.any(in_slab.any(axis=0) & (span <= config.aperture)))
    return out


def label_scene_points(
    scene: SyntheticScene, cloud_pixels: np.ndarray, p_world: np.ndarray, config: ProxyConfig = ProxyConfig()
) -> np.ndarray:
    """Proxy labels (N,) bool of cloud points (pixels (N, 2) (u, v), points (N, 3)) of a synthetic scene:
    a point is judged against the true surface of the object its pixel hit; table/floor points are negative."""
    obj = scene.object_image[cloud_pixels[:, 1], cloud_pixels[:, 0]]
    labels = np.zeros(p_world.shape[0], dtype=bool)
    for k, o in enumerate(scene.objects):
        sel = np.flatnonzero(obj == k)
        if sel.size:
            labels[sel] = graspable_proxy(p_world[sel], o.surface_world, config)
    return labels


@dataclass(frozen=True)
class Dataset:
    """X (M, F) features, y (M,) bool proxy labels, groups (M,) scene index (for grouped CV)."""

    X: np.ndarray
    y: np.ndarray
    groups: np.ndarray


def synthetic_training_scenes(seed: int, n: int) -> list[SyntheticScene]:
    """``n`` random table scenes (boxes, cylinders, plates, bowls), deterministic in ``seed``; per-point labels
    come from ``label_scene_points`` (the proxy) over each scene's true object surfaces."""
    if n < 1:
        raise ConfigError(f"need at least one scene, got n={n}")
    rng = np.random.default_rng(seed)
    return [random_scene(int(s)) for s in rng.integers(0, 2**31 - 1, size=n)]


def build_dataset(
    scenes: Iterable[SyntheticScene],
    config: PerceptionConfig = PerceptionConfig(),
    proxy: ProxyConfig = ProxyConfig(),
) -> Dataset:
    """Run perception's geometry and features on each scene exactly as ``perceive`` does and label the scored
    points by the proxy. Scenes where perception fails (no support plane, nothing in the workspace) are skipped
    with a warning."""
    xs, ys, gs = [], [], []
    for g, scene in enumerate(scenes):
        try:
            geo = perceive_geometry(scene.depth, scene.K, scene.T_world_camera, config, scene.workspace)
        except PerceptionError as e:
            log.warning("training scene %d skipped: %s", g, e)
            continue
        idx, X = grasp_point_features(
            geo.cloud, geo.point_segment, geo.heights, geo.segments, scene.depth, scene.K, config.features,
            query_mask(geo.cloud, config.score_stride),
        )
        if idx.size == 0:
            continue
        xs.append(X)
        ys.append(label_scene_points(scene, geo.cloud.pixels[idx], geo.cloud.points_world[idx], proxy))
        gs.append(np.full(idx.size, g))
    if not xs:
        raise ConfigError("no usable training scene: every scene failed perception or had no object")
    return Dataset(np.concatenate(xs), np.concatenate(ys), np.concatenate(gs))


def train(
    dataset: Dataset,
    feature_names: tuple[str, ...] | None = None,
    C: float = 1.0,
    seed: int = 0,
    metadata: dict | None = None,
    labels: str = "training.graspable_proxy",
) -> GraspPointModel:
    """Fit ``Pipeline(StandardScaler, LogisticRegression)`` (class-balanced, lbfgs: deterministic) and return it
    as a ``GraspPointModel``; ``labels`` names where the labels came from (the file's metadata)."""
    names = PerceptionConfig().features.names if feature_names is None else tuple(feature_names)
    if dataset.X.shape[1] != len(names):
        raise ConfigError(f"dataset has {dataset.X.shape[1]} features, names list {len(names)}")
    y = dataset.y.astype(int)
    if np.unique(y).size < 2:
        raise ConfigError("training labels are all one class; need positives and negatives")
    pipe = Pipeline(
        [
            ("scale", StandardScaler()),
            ("logistic", LogisticRegression(C=C, class_weight="balanced", max_iter=2000, random_state=seed)),
        ]
    )
    pipe.fit(dataset.X, y)
    scaler, logistic = pipe.named_steps["scale"], pipe.named_steps["logistic"]
    scale = np.where(scaler.scale_ > 0, scaler.scale_, 1.0)
    accuracy = float(pipe.score(dataset.X, y))
    meta = {
        "seed": seed,
        "C": C,
        "n_samples": int(y.size),
        "positive_share": round(float(y.mean()), 6),
        "train_accuracy": round(accuracy, 6),
        "labels": labels,
        **(metadata or {}),
    }
    return GraspPointModel(
        names, scaler.mean_, scale, logistic.coef_[0], float(logistic.intercept_[0]), MODEL_VERSION, meta
    )


TRIAL_LABELS = "training.perception_trials.point_outcomes"
"""The ``labels`` metadata of a model trained on trial outcomes."""

TRIAL_C = 0.1
"""Inverse L2 strength of the trial-trained model (a few thousand correlated points, 53 features)."""


def train_on_trials(dataset, C: float = TRIAL_C, seed: int = 0, metadata: dict | None = None) -> GraspPointModel:
    """Fit the grasp-point model on a ``perception_trials.TrialDataset`` (label: the point leads to a held grasp).
    The features are rounded to float32 first, so that the fit does not depend on the last bits of a
    platform's float64 arithmetic."""
    X = np.asarray(dataset.X, dtype=np.float32).astype(np.float64)
    meta = {"n_scenes": dataset.meta["n_scenes"], "scene_seed": dataset.meta["seed"],
            "stream": dataset.meta["stream"], "classes": dataset.meta["classes"],
            "label_config": dataset.meta["config"],
            "with_candidates_share": round(float(np.mean(dataset.with_candidates)), 6), **(metadata or {})}
    return train(Dataset(X, dataset.y.astype(bool), dataset.scene_ids), dataset.feature_names, C=C, seed=seed,
                 metadata=meta, labels=TRIAL_LABELS)


def rebuild_shipped_model(
    out: str | Path | None = None, seed: int = 0, n_scenes: int = 60, config: PerceptionConfig = PerceptionConfig(),
    jobs: int = 1, labels: str = "proxy", trial_config=None,
) -> GraspPointModel:
    """Regenerate a model deterministically (same seed, same bytes, any ``jobs``) and write it to ``out``
    (default: the shipped path). ``labels``: ``proxy`` (``graspable_proxy`` on ``n_scenes`` synthetic scenes:
    the shipped model, with the default arguments) or ``trials`` (simulated trials, ``perception_trials``, on
    ``n_scenes`` scenes; give ``config`` the features, e.g. ``FeatureConfig(patch_half_widths=(1, 3, 7, 15),
    shape=True)``; measured and not shipped, docs/training.md). Returns the model."""
    if labels == "trials":
        from .perception_trials import TrialLabelConfig, generate_trial_dataset

        data = generate_trial_dataset(seed, n_scenes, jobs, config.features,
                                      TrialLabelConfig() if trial_config is None else trial_config)
        model = train_on_trials(data, seed=seed)
    elif labels == "proxy":
        dataset = build_dataset(synthetic_training_scenes(seed, n_scenes), config)
        model = train(dataset, config.features.names, seed=seed, metadata={"n_scenes": n_scenes, "scene_seed": seed})
    else:
        raise ConfigError(f"labels must be 'trials' or 'proxy', got {labels!r}")
    save_model(model, SHIPPED_MODEL_PATH if out is None else out)
    return model
