"""The simulated SwissRanger-like time-of-flight camera of STAIR 2.

STAIR carries a SwissRanger on the robot frame that returns a 144 x 176 array of time-of-flight depths (seed 000
section 3.1); ROBOT_FACTS.md "Sensors" gives about 47.5 x 39.6 degrees of field of view (SR3000) and about 4 mm
of range noise (1 sigma). Surfaces seen at grazing angles or out of range return nothing.

Camera frame convention (OpenCV): x right, y down, z forward (the optical axis). A pixel ``(u, v)`` (column,
row) sees the ray ``((u - cx) / fx, (v - cy) / fy, 1)`` in the camera frame; ``depth[v, u]`` is the z
coordinate of the hit in metres (z-depth, not ray length), 0 where there is no return. ``T_world_camera`` maps
camera coordinates into the world: ``p_world = T_world_camera @ [p_camera, 1]``.

All rays of a frame are cast at once with ``mujoco.mj_multiRay`` (no OpenGL); MuJoCo returns the surface normal
at each hit, which gives the incidence angle for the grazing-angle dropout.

Two noise models (``ToFConfig.noise_on``): ``"range"`` (the simulated STAIR 2) adds the noise along the ray to
the measured range, as a time-of-flight sensor measures it; ``"depth"`` (the perception training scenes) casts
rays with a unit camera-z component, so the cast returns the z-depth itself, and adds the noise to it in
float32. Either may lose returns at random (``dropout``, one uniform draw per pixel after the noise).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import mujoco
import numpy as np

__all__ = [
    "CameraError",
    "DepthFrame",
    "ToFCamera",
    "ToFConfig",
    "back_project",
    "NOISE_MODELS",
    "camera_pose_looking_at",
    "intrinsics",
    "pixel_rays_camera",
    "ranges_to_depth",
]

log = logging.getLogger(__name__)

NOISE_MODELS = ("range", "depth")


class CameraError(ValueError):
    """A camera configuration or a request of the camera is malformed."""


@dataclass(frozen=True)
class ToFConfig:
    """SwissRanger SR3000-like sensor (ROBOT_FACTS.md "Sensors"; seed 000 section 3.1).

    Attributes:
        width, height: image size [pixels] (176 x 144).
        fov_x_deg, fov_y_deg: full field of view [deg] (47.5 x 39.6).
        noise_sigma: range noise, 1 sigma, along the ray [m] (0.004).
        min_range, max_range: returns nearer or farther than these are dropped [m] (0.3 .. 5.0).
        min_cos_incidence: returns whose |cos(angle between ray and surface normal)| is below this are dropped
            (grazing angles; 0.15 is about 81 degrees from the normal).
        see_robot: if False, pixels whose first hit is a robot geom are invalid (the robot is self-filtered,
            it still occludes what is behind it, as on the real sensor).
        noise_on: ``"range"``: Gaussian noise on the range along the ray (float64); ``"depth"``: on the z-depth,
            in float32, rays cast with unit camera-z component (module docstring).
        dropout: probability that a return is lost at random, per pixel (0: none, and nothing is drawn).
    """

    width: int = 176
    height: int = 144
    fov_x_deg: float = 47.5
    fov_y_deg: float = 39.6
    noise_sigma: float = 0.004
    min_range: float = 0.3
    max_range: float = 5.0
    min_cos_incidence: float = 0.15
    see_robot: bool = False
    noise_on: str = "range"
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not (self.width > 0 and self.height > 0):
            raise CameraError(f"image size must be positive, got {self.width} x {self.height}")
        for name in ("fov_x_deg", "fov_y_deg"):
            v = getattr(self, name)
            if not 0.0 < v < 180.0:
                raise CameraError(f"{name} must be in (0, 180) degrees, got {v}")
        if not (self.noise_sigma >= 0.0 and np.isfinite(self.noise_sigma)):
            raise CameraError(f"noise_sigma must be finite and >= 0, got {self.noise_sigma}")
        if not 0.0 <= self.min_range < self.max_range:
            raise CameraError(f"need 0 <= min_range < max_range, got {self.min_range} .. {self.max_range}")
        if not 0.0 <= self.min_cos_incidence < 1.0:
            raise CameraError(f"min_cos_incidence must be in [0, 1), got {self.min_cos_incidence}")
        if self.noise_on not in NOISE_MODELS:
            raise CameraError(f"noise_on must be one of {NOISE_MODELS}, got {self.noise_on!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise CameraError(f"dropout must be in [0, 1), got {self.dropout}")


@dataclass(frozen=True)
class DepthFrame:
    """One depth image.

    Attributes:
        depth: (H, W) float32 z-depth in the camera frame [m]; 0 = no return.
        K: (3, 3) pinhole intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] [pixels].
        T_world_camera: (4, 4) camera pose in the world (OpenCV camera axes: x right, y down, z forward).
        stamp: simulation time of the capture [s].
    """

    depth: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    stamp: float

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth, dtype=np.float32)
        K = np.asarray(self.K, dtype=np.float64)
        T = np.asarray(self.T_world_camera, dtype=np.float64)
        if depth.ndim != 2:
            raise CameraError(f"depth must be (H, W), got shape {depth.shape}")
        if K.shape != (3, 3) or T.shape != (4, 4):
            raise CameraError(f"K must be (3, 3) and T_world_camera (4, 4), got {K.shape} and {T.shape}")
        for name, arr in (("depth", depth), ("K", K), ("T_world_camera", T)):
            arr = arr.copy()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def points_world(self) -> np.ndarray:
        """The valid pixels back-projected into the world frame. Shape (N, 3) [m]."""
        return back_project(self.depth, self.K, self.T_world_camera)


def intrinsics(config: ToFConfig) -> np.ndarray:
    """Pinhole intrinsics for the configured image size and field of view. Shape (3, 3) [pixels].

    The principal point is the image centre in pixel-centre coordinates (pixel (0, 0) spans -0.5 .. 0.5).
    """
    fx = 0.5 * config.width / np.tan(np.radians(config.fov_x_deg) / 2.0)
    fy = 0.5 * config.height / np.tan(np.radians(config.fov_y_deg) / 2.0)
    cx = (config.width - 1) / 2.0
    cy = (config.height - 1) / 2.0
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def pixel_rays_camera(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unnormalised pixel rays ``((u - cx) / fx, (v - cy) / fy, 1)`` in the camera frame. Shape (H, W, 3)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def ranges_to_depth(ranges: np.ndarray, rays_camera: np.ndarray) -> np.ndarray:
    """Ray lengths [m] (H, W) along unnormalised pixel rays (H, W, 3) -> z-depth [m] (H, W)."""
    return ranges / np.linalg.norm(rays_camera, axis=-1)


def back_project(depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """Valid (depth > 0) pixels of a z-depth image (H, W) [m] -> world points (N, 3) [m]."""
    height, width = depth.shape
    rays = pixel_rays_camera(K, width, height)
    valid = depth > 0
    p_camera = rays[valid] * depth[valid][:, None].astype(np.float64)
    return p_camera @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]


def camera_pose_looking_at(p_world_camera: np.ndarray, p_world_target: np.ndarray) -> np.ndarray:
    """OpenCV camera pose at ``p_world_camera`` whose optical axis points at ``p_world_target``, image x
    horizontal (no roll). Shape (4, 4). The axis must not be vertical."""
    eye = np.asarray(p_world_camera, dtype=np.float64)
    z = np.asarray(p_world_target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        raise CameraError("the optical axis is vertical: the image x axis is undefined")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


@dataclass
class ToFCamera:
    """Casts a time-of-flight frame in a MuJoCo world.

    Args:
        model: the compiled world.
        T_world_camera: (4, 4) fixed camera pose (OpenCV axes).
        config: sensor parameters.
        robot_geoms: (ngeom,) bool, True for the robot's own geoms (used when ``config.see_robot`` is False).
        rng: seeded generator for the range noise.
    """

    model: mujoco.MjModel
    T_world_camera: np.ndarray
    config: ToFConfig = field(default_factory=ToFConfig)
    robot_geoms: np.ndarray | None = None
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
            raise CameraError("T_world_camera must be a (4, 4) rigid transform")
        self.T_world_camera = T
        if self.robot_geoms is None:
            self.robot_geoms = np.zeros(self.model.ngeom, dtype=bool)
        self.robot_geoms = np.asarray(self.robot_geoms, dtype=bool)
        if self.robot_geoms.shape != (self.model.ngeom,):
            raise CameraError(f"robot_geoms must have shape ({self.model.ngeom},), got {self.robot_geoms.shape}")
        self.K = intrinsics(self.config)
        self._rays_camera = pixel_rays_camera(self.K, self.config.width, self.config.height)  # (H, W, 3)
        self._ray_length = np.linalg.norm(self._rays_camera, axis=-1)  # (H, W): |ray| per unit z-depth
        unit_camera = self._rays_camera / self._ray_length[..., None]
        self._unit_world = np.ascontiguousarray(unit_camera.reshape(-1, 3) @ T[:3, :3].T)  # (H*W, 3)
        if self.config.noise_on == "depth":  # unit camera-z rays: the cast distance is the z-depth
            self._cast_world = np.ascontiguousarray(self._rays_camera.reshape(-1, 3) @ T[:3, :3].T)
        else:  # unit rays: the cast distance is the range
            self._cast_world = self._unit_world
        n = self._unit_world.shape[0]
        self._geomid = np.empty(n, dtype=np.int32)
        self._dist = np.empty(n, dtype=np.float64)
        self._normal = np.empty(3 * n, dtype=np.float64)

    def _cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distances along the cast vectors (H, W) (ranges, or z-depths for ``noise_on == "depth"``; -1 = no
        hit), hit geom ids (H, W), |cos incidence| (H, W)."""
        n = self._unit_world.shape[0]
        mujoco.mj_multiRay(
            self.model, data, self.T_world_camera[:3, 3].copy(), self._cast_world.reshape(-1), None, True, -1,
            self._geomid, self._dist, self._normal, n, self.config.max_range + 1.0,
        )
        normals = self._normal.reshape(-1, 3)
        cos_incidence = np.abs(np.einsum("ij,ij->i", normals, self._unit_world))
        shape = (self.config.height, self.config.width)
        return self._dist.reshape(shape).copy(), self._geomid.reshape(shape).copy(), cos_incidence.reshape(shape)

    def cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free ray cast: ray lengths (H, W) [m, -1 = no hit], hit geom ids (H, W), |cos incidence| (H, W).

        ``data`` must have current kinematics (``mj_forward`` or a step since the last state change).
        """
        dist, geomid, cos_incidence = self._cast(data)
        if self.config.noise_on == "depth":
            dist = np.where(geomid >= 0, dist * self._ray_length, -1.0)
        return dist, geomid, cos_incidence

    def capture(self, data: mujoco.MjData) -> DepthFrame:
        """A noisy frame with dropouts (no hit, out of range, grazing angle, robot pixels if filtered, random)."""
        return self.capture_with_truth(data)[0]

    def capture_with_truth(self, data: mujoco.MjData) -> tuple[DepthFrame, np.ndarray, np.ndarray]:
        """``capture`` and its ground truth: the geom each pixel's ray hit first (H, W) int32 (-1 = nothing)
        and the noise-free z-depth of every hit (H, W) float32 [m] (0 = no hit), before noise and dropouts."""
        cfg = self.config
        dist, geomid, cos_incidence = self._cast(data)
        hit = geomid >= 0
        if cfg.noise_on == "depth":
            ranges = np.where(hit, dist * self._ray_length, -1.0)
            clean = np.where(hit, dist, 0.0).astype(np.float32)
        else:
            ranges = dist
            clean = np.where(hit, ranges_to_depth(ranges, self._rays_camera), 0.0).astype(np.float32)
        valid = hit & (ranges >= cfg.min_range) & (ranges <= cfg.max_range) & (cos_incidence >= cfg.min_cos_incidence)
        if not cfg.see_robot:
            valid &= ~self.robot_geoms[np.where(hit, geomid, 0)]
        if cfg.noise_on == "depth":
            noisy = (clean + self.rng.normal(0.0, cfg.noise_sigma, size=clean.shape).astype(np.float32)
                     if cfg.noise_sigma > 0 else clean)
            depth = np.where(valid, noisy, np.float32(0.0)).astype(np.float32)
        else:
            noisy = (ranges + self.rng.normal(0.0, cfg.noise_sigma, size=ranges.shape) if cfg.noise_sigma > 0
                     else ranges)
            depth = np.where(valid, ranges_to_depth(noisy, self._rays_camera), 0.0).astype(np.float32)
        if cfg.dropout > 0:
            depth[self.rng.random(depth.shape) < cfg.dropout] = 0.0
        log.debug("ToF frame: %d of %d pixels valid", int((depth > 0).sum()), depth.size)
        frame = DepthFrame(depth=depth, K=self.K, T_world_camera=self.T_world_camera, stamp=float(data.time))
        return frame, geomid.astype(np.int32), clean
