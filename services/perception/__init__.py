"""Perception: depth frame -> world cloud -> support plane -> object segments -> top-20 grasp points + occupancy.

A pure core (numpy in, numpy out; no Zenoh, pydantic or Rerun). Seeds: seed 000 chapter 3 (the grasp-point
classifier), seed 002 section II (segmentation by a workspace region).

Decisions others rely on:

- ``perceive(frame, config, workspace=, model=)`` reads ``frame.depth`` (H, W) [m], ``frame.K`` (3, 3) and
  ``frame.T_world_camera`` (4, 4) (``adapters.stair2.camera.DepthFrame`` fits); ``perceive_points`` takes a
  client's own world cloud plus the pose/intrinsics/size of the camera that took it.
- An empty table is not an error (no segments, no grasp points). Failures are ``PerceptionError`` subclasses,
  each with a stable ``code``: empty_frame, invalid_depth, bad_intrinsics, bad_pose, bad_workspace,
  empty_workspace, too_many_points (above 2**21 pixels or points), no_support_plane, bad_model, bad_config.
- Grasp points are the global top 20 over all segments (seed 000 sec. 3.2), >= 2.5 cm apart, best first, each
  with its segment id; points are scored on every 2nd pixel row and column (``score_stride``).
- Occupancy: ``result.occupancy.collision_object()`` (everything, table included) is for the palm and the arm;
  ``collision_object(exclude_segment=target)`` drops the target's points, for the fingers, which may touch it.
- The classifier's labels are a geometric proxy (``graspable_proxy`` in ``clients/training/perception.py``)
  to be validated by simulated trials; ``stairgrasp train perception`` regenerates ``model/grasp_points.json``
  deterministically. Training (scikit-learn) and its synthetic scenes (MuJoCo) live in the clients; this
  package holds the model's format, loading and scoring (numpy only).
"""

from .classifier import (
    SHIPPED_MODEL_PATH,
    ClassifierConfig,
    GraspPointModel,
    GraspPoints,
    load_model,
    nms_top_k,
    save_model,
    segment_centres,
)
from .cloud import (
    Cloud,
    CloudConfig,
    Workspace,
    crop,
    depth_to_cloud,
    render_depth,
    validate_intrinsics,
    validate_pose,
)
from .core import (
    DepthFrameLike,
    PerceptionConfig,
    SceneGeometry,
    SceneResult,
    default_model,
    perceive,
    perceive_geometry,
    perceive_points,
    score_points,
)
from .errors import (
    ConfigError,
    EmptyFrameError,
    EmptyWorkspaceError,
    IntrinsicsError,
    InvalidDepthError,
    ModelError,
    NoSupportPlaneError,
    PerceptionError,
    PoseError,
    TooManyPointsError,
    WorkspaceError,
)
from .features import FEATURE_NAMES, FeatureConfig, grasp_point_features
from .occupancy import Occupancy
from .plane import Plane, PlaneConfig, fit_support_plane
from .segment import Segment, SegmentConfig, segment_objects

__all__ = [
    "FEATURE_NAMES",
    "SHIPPED_MODEL_PATH",
    "ClassifierConfig",
    "Cloud",
    "CloudConfig",
    "ConfigError",
    "DepthFrameLike",
    "EmptyFrameError",
    "EmptyWorkspaceError",
    "FeatureConfig",
    "GraspPointModel",
    "GraspPoints",
    "IntrinsicsError",
    "InvalidDepthError",
    "ModelError",
    "NoSupportPlaneError",
    "Occupancy",
    "PerceptionConfig",
    "PerceptionError",
    "Plane",
    "PlaneConfig",
    "PoseError",
    "SceneGeometry",
    "SceneResult",
    "Segment",
    "SegmentConfig",
    "TooManyPointsError",
    "Workspace",
    "WorkspaceError",
    "crop",
    "default_model",
    "depth_to_cloud",
    "fit_support_plane",
    "grasp_point_features",
    "load_model",
    "nms_top_k",
    "segment_centres",
    "perceive",
    "perceive_geometry",
    "perceive_points",
    "render_depth",
    "save_model",
    "score_points",
    "segment_objects",
    "validate_intrinsics",
    "validate_pose",
]
