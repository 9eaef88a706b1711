"""``perceive``: one depth frame -> world cloud, support plane, object segments, top-20 grasp points, occupancy.

Pure: numpy in, numpy out. The stages are also callable one by one (cloud.py, plane.py, segment.py,
features.py, classifier.py, occupancy.py).
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .classifier import ClassifierConfig, GraspPointModel, GraspPoints, load_model, nms_top_k, segment_centres
from .cloud import Cloud, CloudConfig, Workspace, crop, depth_to_cloud, render_depth
from .errors import ConfigError
from .features import FeatureConfig, grasp_point_features
from .occupancy import Occupancy
from .plane import Plane, PlaneConfig, fit_support_plane
from .segment import Segment, SegmentConfig, SensorView, segment_objects

__all__ = [
    "DepthFrameLike",
    "PerceptionConfig",
    "SceneGeometry",
    "SceneResult",
    "default_model",
    "perceive",
    "perceive_geometry",
    "perceive_points",
    "query_mask",
    "score_points",
]

log = logging.getLogger(__name__)


class DepthFrameLike(Protocol):
    """What ``perceive`` reads from a frame (``adapters.stair2.camera.DepthFrame`` has these)."""

    depth: np.ndarray  # (H, W) [m]
    K: np.ndarray  # (3, 3)
    T_world_camera: np.ndarray  # (4, 4)


@dataclass(frozen=True)
class PerceptionConfig:
    """All perception settings. ``score_stride``: points are scored on every ``score_stride``-th pixel row
    and column (2 = a quarter of the object points, about 1 cm apart at 1 m, well under the 2.5 cm NMS radius);
    neighbourhood features still use every point. ``occupancy_resolution``: octree leaf [m]."""

    cloud: CloudConfig = CloudConfig()
    plane: PlaneConfig = PlaneConfig()
    segment: SegmentConfig = SegmentConfig()
    features: FeatureConfig = FeatureConfig()
    classifier: ClassifierConfig = ClassifierConfig()
    score_stride: int = 2
    occupancy_resolution: float = 0.01

    def __post_init__(self) -> None:
        if not (1 <= self.score_stride <= 8):
            raise ConfigError(f"score_stride must be in [1, 8], got {self.score_stride}")


@dataclass(frozen=True)
class SceneGeometry:
    """The geometric half of perception: the (cropped) cloud, its support plane, per-point segment id (-1 = not
    an object) and height above the plane [m], and the segments."""

    cloud: Cloud
    plane: Plane
    point_segment: np.ndarray
    heights: np.ndarray
    segments: tuple[Segment, ...]


@dataclass(frozen=True)
class SceneResult:
    """Everything perception returns for one frame.

    Attributes:
        cloud: world cloud (N points, float32) with pixels; plane; point_segment (N,); heights (N,);
        segments; grasp_points: the top-k (best first); scored_indices (M,) and scores (M,): every scored
        point and its P(graspable); occupancy: the collision world; timings_ms: per-stage wall time.
    """

    cloud: Cloud
    plane: Plane
    point_segment: np.ndarray
    heights: np.ndarray
    segments: tuple[Segment, ...]
    grasp_points: GraspPoints
    scored_indices: np.ndarray
    scores: np.ndarray
    occupancy: Occupancy
    timings_ms: dict[str, float] = field(default_factory=dict, compare=False)


@functools.lru_cache(maxsize=1)
def default_model() -> GraspPointModel:
    """The shipped grasp-point model, loaded once (on first use, not at import)."""
    return load_model(feature_names=FeatureConfig().names)


def _as_workspace(workspace: Workspace | tuple[np.ndarray, np.ndarray] | None) -> Workspace | None:
    if workspace is None or isinstance(workspace, Workspace):
        return workspace
    lo, hi = workspace
    return Workspace(np.asarray(lo), np.asarray(hi))


def perceive_geometry(
    depth: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    config: PerceptionConfig = PerceptionConfig(),
    workspace: Workspace | tuple[np.ndarray, np.ndarray] | None = None,
    timings_ms: dict[str, float] | None = None,
) -> SceneGeometry:
    """Depth -> cropped world cloud -> support plane -> segments (touching objects split apart, seen from the
    camera: ``segment.SensorView``)."""
    t0 = time.perf_counter()
    cloud = crop(depth_to_cloud(depth, K, T_world_camera, config.cloud), _as_workspace(workspace))
    t1 = time.perf_counter()
    plane = fit_support_plane(cloud.points_world, config.plane)
    t2 = time.perf_counter()
    view = SensorView(K, T_world_camera, cloud.pixels, cloud.image_shape)
    point_segment, segments, heights = segment_objects(cloud.points_world, plane, config.segment, view)
    t3 = time.perf_counter()
    if timings_ms is not None:
        timings_ms.update(cloud=(t1 - t0) * 1e3, plane=(t2 - t1) * 1e3, segment=(t3 - t2) * 1e3)
    return SceneGeometry(cloud, plane, point_segment, heights, segments)


def query_mask(cloud: Cloud, stride: int) -> np.ndarray:
    """(N,) bool: the points on pixels whose u and v are multiples of ``stride``."""
    return (cloud.pixels[:, 0] % stride == 0) & (cloud.pixels[:, 1] % stride == 0)


def score_points(
    geometry: SceneGeometry,
    depth: np.ndarray,
    K: np.ndarray,
    model: GraspPointModel,
    config: PerceptionConfig = PerceptionConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """P(graspable) of the object points on the scoring grid: (indices (M,) into the cloud, scores (M,))."""
    indices, X = grasp_point_features(
        geometry.cloud,
        geometry.point_segment,
        geometry.heights,
        geometry.segments,
        depth,
        K,
        config.features,
        query_mask(geometry.cloud, config.score_stride),
    )
    if indices.size == 0:
        return indices, np.zeros(0)
    return indices, model.predict_proba(X)


def _new_centres(geometry: SceneGeometry, indices: np.ndarray, p_scored: np.ndarray, best: np.ndarray,
                 cfg: ClassifierConfig) -> np.ndarray:
    """The segments' centre points (``segment_centres``, indices into ``indices``) no top-k point (``best``)
    is within ``cfg.nms_radius`` of."""
    centres = segment_centres(geometry.cloud.points_world, geometry.heights, geometry.point_segment,
                              geometry.segments, indices, cfg.top_band, cfg.centre_tolerance)
    if best.size == 0 or centres.size == 0:
        return centres
    d2 = np.sum((p_scored[centres, None, :] - p_scored[None, best, :]) ** 2, axis=2)
    return centres[np.min(d2, axis=1) >= cfg.nms_radius ** 2]


def perceive(
    frame: DepthFrameLike,
    config: PerceptionConfig = PerceptionConfig(),
    *,
    workspace: Workspace | tuple[np.ndarray, np.ndarray] | None = None,
    model: GraspPointModel | None = None,
) -> SceneResult:
    """Perceive one depth frame (module docstring). An empty table is not an error: it gives no segments and
    no grasp points. Raises a ``PerceptionError`` subclass on bad input or when there is no support plane."""
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    model = default_model() if model is None else model
    geometry = perceive_geometry(frame.depth, frame.K, frame.T_world_camera, config, workspace, timings)
    t0 = time.perf_counter()
    indices, scores = score_points(geometry, frame.depth, np.asarray(frame.K, dtype=np.float64), model, config)
    t1 = time.perf_counter()
    cfg = config.classifier
    p_scored = geometry.cloud.points_world[indices]
    if cfg.selection == "uniform":  # a seeded uniform draw over the scored object points (ClassifierConfig)
        keys = np.random.default_rng(cfg.uniform_seed).random(len(indices))
        best = nms_top_k(p_scored, keys, cfg.top_k, cfg.uniform_nms_radius, 0.0)
    else:
        best = nms_top_k(p_scored, scores, cfg.top_k, cfg.nms_radius, cfg.min_score)
    n_top = int(best.size)
    if cfg.centre_points and indices.size:
        best = np.concatenate((best, _new_centres(geometry, indices, p_scored, best, cfg)))
    chosen = indices[best]
    grasp_points = GraspPoints(
        p_scored[best].astype(np.float64),
        scores[best],
        geometry.point_segment[chosen].astype(np.int64),
        chosen,
        geometry.cloud.pixels[chosen],
        n_top,
    )
    for a in (grasp_points.points_world, grasp_points.scores, grasp_points.segment_ids, grasp_points.pixels,
              chosen, indices, scores):
        a.setflags(write=False)
    occupancy = Occupancy(geometry.cloud.points_world, geometry.point_segment, config.occupancy_resolution)
    t2 = time.perf_counter()
    timings.update(score=(t1 - t0) * 1e3, select=(t2 - t1) * 1e3, total=(t2 - t_start) * 1e3)
    log.debug("perceived %d points, %d segments, %d grasp points in %.1f ms", len(geometry.cloud),
              len(geometry.segments), len(grasp_points), timings["total"])
    return SceneResult(
        geometry.cloud,
        geometry.plane,
        geometry.point_segment,
        geometry.heights,
        geometry.segments,
        grasp_points,
        indices,
        scores,
        occupancy,
        timings,
    )


@dataclass(frozen=True)
class _RenderedFrame:
    depth: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray


def perceive_points(
    p_world: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    image_shape: tuple[int, int],
    config: PerceptionConfig = PerceptionConfig(),
    *,
    workspace: Workspace | tuple[np.ndarray, np.ndarray] | None = None,
    model: GraspPointModel | None = None,
) -> SceneResult:
    """``perceive`` for a client's own world cloud (N, 3) [m]: it is z-buffered (``cloud.render_depth``) into
    the image of the camera that took it (K (3, 3), T_world_camera (4, 4), image_shape (H, W)) first."""
    depth = render_depth(p_world, K, T_world_camera, image_shape, config.cloud)
    return perceive(_RenderedFrame(depth, np.asarray(K), np.asarray(T_world_camera)), config,
                    workspace=workspace, model=model)
