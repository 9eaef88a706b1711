"""The ``perception`` service: verb ``perceive`` (PerceiveRequest -> Scene). A thin edge over ``core``."""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stairgrasp import protocol as p

from ..convert import intrinsics_to_K, pose_to_matrix
from ..runtime import BuildContext, CallContext, Service, Verb
from .classifier import SHIPPED_MODEL_PATH, load_model
from .cloud import Workspace
from .core import PerceptionConfig, SceneResult, perceive, perceive_points
from .features import FeatureConfig
from .errors import PerceptionError

__all__ = ["CONFIG", "PerceptionHandler", "PerceptionServiceConfig", "build", "virtual_camera", "scene_to_wire"]

log = logging.getLogger(__name__)

_CODES = {"too_many_points": p.ErrorCode.TOO_LARGE, "no_support_plane": p.ErrorCode.NO_GRASP_POINTS,
          "bad_model": p.ErrorCode.INTERNAL}
VIRTUAL_SIZE = (240, 320)  # (H, W) of the virtual camera a client cloud is rendered into


class _Frame:
    def __init__(self, depth: np.ndarray, K: np.ndarray, T: np.ndarray) -> None:
        self.depth, self.K, self.T_world_camera = depth, K, T


def virtual_camera(points: np.ndarray, viewpoint: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(K, T_world_camera) of a camera that sees all of a client's cloud.

    With the sensor's pose known, that pose; else a view from above and in front of the robot (the robot at
    the world origin facing +x, as STAIR's camera looks), 0.8 m back from the cloud's centroid. The focal
    length is fitted so every point projects inside the image.
    """
    centroid = points.mean(axis=0)
    if viewpoint is None:
        horizontal = centroid[:2] / max(np.linalg.norm(centroid[:2]), 1e-6)
        eye = centroid + 0.8 * np.array([-horizontal[0] * 0.6, -horizontal[1] * 0.6, 0.8])
        z = centroid - eye
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([0.0, -1.0, 0.0])
        y = np.cross(z, x)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, y, z])
        T[:3, 3] = eye
        # back off along the view axis until every point lies at least 10 cm in front of the eye
        depth = (points - eye) @ z
        if depth.min() < 0.1:
            T[:3, 3] = eye - (0.1 - depth.min()) * z
    else:
        T = viewpoint
    p_cam = (points - T[:3, 3]) @ T[:3, :3]
    front = p_cam[:, 2] > 1e-3
    if not front.any():
        raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "no point of the cloud lies in front of its viewpoint")
    h, w = VIRTUAL_SIZE
    tan = np.abs(p_cam[front, :2] / p_cam[front, 2:3]).max(axis=0) * 1.05 + 1e-6
    f = float(min((w / 2) / tan[0], (h / 2) / tan[1]))
    K = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
    return K, T


def scene_to_wire(result: SceneResult, model_hash: str) -> p.Scene:
    cloud = p.PointCloud(points=np.asarray(result.cloud.points_world, np.float32))
    plane = p.Plane(normal=tuple(map(float, result.plane.normal)), offset=float(result.plane.offset))
    segments = [p.Segment(id=int(s.id), n_points=int(len(s.indices)), centroid=tuple(map(float, s.centroid)),
                          extent=tuple(map(float, s.extent)),
                          axes=tuple(tuple(map(float, s.axes[:, i])) for i in range(3)))  # type: ignore[arg-type]
                for s in result.segments]
    g = result.grasp_points
    return p.Scene(cloud=cloud, labels=np.asarray(result.point_segment, np.int32), plane=plane, segments=segments,
                   grasp_points=np.asarray(g.points_world, np.float32).reshape(-1, 3),
                   grasp_scores=np.clip(np.asarray(g.scores, np.float32), 0, 1),
                   grasp_segments=np.asarray(g.segment_ids, np.int32), model_hash=model_hash)


@dataclass(frozen=True)
class PerceptionServiceConfig:
    """The perception service's component config: the core's settings and the grasp-point model file
    (None = the shipped model, ``stairgrasp train perception`` rebuilds it)."""

    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    model: Path | None = None


CONFIG = PerceptionServiceConfig


class PerceptionHandler:
    def __init__(self, config: PerceptionServiceConfig = PerceptionServiceConfig()) -> None:
        self.config = config.perception
        path = SHIPPED_MODEL_PATH if config.model is None else Path(config.model)
        self.model = load_model(path, feature_names=FeatureConfig().names)
        self.model_hash = hashlib.sha256(path.read_bytes()).hexdigest()

    def warm_up(self) -> float:
        """Perceive a small made-up cloud (a table and two boxes side by side) once, so that loading or compiling
        the compiled stages (the segments' split, ``segment.py``) happens when the service is built, not inside
        a request's budget; returns [ms]."""
        t0 = time.perf_counter()
        rng = np.random.default_rng(0)
        table = np.column_stack([rng.uniform(0.4, 0.9, 6000), rng.uniform(-0.3, 0.3, 6000), np.full(6000, 0.75)])
        boxes = [np.column_stack([rng.uniform(x0, x0 + 0.06, 800), rng.uniform(-0.04, 0.04, 800),
                                  np.full(800, 0.75 + h)]) for x0, h in ((0.6, 0.10), (0.66, 0.06))]
        points = np.vstack([table, *boxes])
        K, T = virtual_camera(points, None)
        try:
            perceive_points(points, K, T, VIRTUAL_SIZE, self.config, model=self.model)
        except PerceptionError as e:  # the kernels ran all the same as far as the cloud took them
            log.debug("perception warm-up: %s", e)
        return (time.perf_counter() - t0) * 1e3

    def perceive(self, request: p.PerceiveRequest, ctx: CallContext) -> p.Scene:
        workspace = None if request.workspace is None else Workspace(np.array(request.workspace.lo),
                                                                     np.array(request.workspace.hi))
        try:
            if request.frame is not None:
                frame = request.frame
                K, T = intrinsics_to_K(frame.intrinsics), pose_to_matrix(frame.T_world_camera)
                result = perceive(_Frame(np.asarray(frame.depth), K, T), self.config, workspace=workspace,
                                  model=self.model)
                ctx.log.depth("camera/depth", frame.depth, K)
            else:
                points = np.asarray(request.cloud.points, np.float64)
                if points.shape[0] == 0:
                    raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "the cloud is empty")
                viewpoint = None if request.cloud.viewpoint is None else pose_to_matrix(request.cloud.viewpoint)
                K, T = virtual_camera(points, viewpoint)
                result = perceive_points(points, K, T, VIRTUAL_SIZE, self.config, workspace=workspace,
                                         model=self.model)
        except PerceptionError as e:
            raise p.ProtocolError(_CODES.get(e.code, p.ErrorCode.BAD_REQUEST), str(e),
                                  {"perception_code": e.code}, stage="perceive") from None
        scene = scene_to_wire(result, self.model_hash)
        self._log(ctx, result, T)
        return scene

    def _log(self, ctx: CallContext, result: SceneResult, T_world_camera: np.ndarray) -> None:
        if not ctx.log.enabled:
            return
        pts = result.cloud.points_world
        labels = result.point_segment
        palette = np.array([[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
                            [145, 30, 180], [70, 240, 240], [240, 50, 230]], np.uint8)
        colors = np.where(labels[:, None] >= 0, palette[np.maximum(labels, 0) % len(palette)], 150).astype(np.uint8)
        ctx.log.transform("world/camera", T_world_camera, axis_length=0.1)
        ctx.log.points("world/cloud", pts, colors=colors, radii=0.003)
        plane = result.plane
        support = pts[np.asarray(plane.inliers, bool)] if np.shape(plane.inliers) == (len(pts),) else pts[:0]
        if len(support):
            ctx.log.points("world/support_plane", support, colors=[120, 170, 230], radii=0.002)
            ctx.log.arrows("world/support_plane_normal", support.mean(axis=0)[None], 0.1 * np.asarray(plane.normal)[None],
                           colors=[120, 170, 230])
        for s in result.segments:
            ctx.log.boxes(f"world/segments/{s.id}", centers=s.centroid[None], half_sizes=(s.extent / 2)[None])
        g = result.grasp_points
        if len(g.scores):
            score = np.clip(np.asarray(g.scores), 0, 1)
            colors = np.stack([255 * (1 - score), 255 * score, 40 * np.ones_like(score)], 1).astype(np.uint8)
            ctx.log.points("world/grasp_points", g.points_world, colors=colors, radii=0.01,
                           labels=[f"{v:.2f}" for v in score])
        for stage, ms in result.timings_ms.items():
            ctx.log.scalar(f"timings/perceive/{stage}", ms)


def build(ctx: BuildContext, config: PerceptionServiceConfig = PerceptionServiceConfig()) -> Service:
    handler = PerceptionHandler(config)
    log.debug("perception: compiled kernels warmed in %.0f ms", handler.warm_up())  # not on the first request
    return Service(ctx.session, "perception", ctx.instance, [Verb("perceive", p.PerceiveRequest, handler.perceive)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   model_hashes={"grasp_points": handler.model_hash})
