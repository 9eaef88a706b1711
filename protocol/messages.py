"""The v1 wire messages: strict pydantic v2 models, bounded in every size.

Every model forbids unknown fields, refuses NaN and Inf, and is frozen. Arrays are ``ArraySpec`` fields that
travel in the binary layout of ``protocol.arrays``. Poses are ``Pose`` (position + quaternion in x, y, z, w
order) for single values and (N, 4, 4) row-major float64 arrays for batches. Units are SI.
"""

from __future__ import annotations

from enum import Enum
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .arrays import ArraySpec
from .errors import ErrorCode

__all__ = [
    "MAX_POINTS", "MAX_CANDIDATES", "MAX_PIXELS", "MAX_WAYPOINTS",
    "WireModel", "Pose", "Box", "Intrinsics", "SensorFrame", "PointCloud", "Plane", "Segment", "Scene",
    "Candidate", "Candidates", "FunnelStage", "Funnel", "Scores", "Trajectory", "Strategy", "TargetKind",
    "Target", "ApproachCone", "SearchMode", "GraspRequest", "Outcome", "RankedCandidate", "GraspResult",
    "Progress", "ErrorReply", "HandSpec", "RobotDescription", "Health", "HealthRequest", "RobotState",
    "Echo", "CaptureRequest", "Capture", "DescribeRequest", "ResetRequest", "ExecuteRequest",
    "ExecutionReport", "PerceiveRequest", "ExpandRequest", "PointRange", "ScoreRequest", "ProposeRequest",
    "PlanRequest", "Plan", "CancelRequest", "OutcomeReport", "Ack", "RehearseRequest", "Rehearsal", "MAX_REHEARSALS",
]

MAX_POINTS = 2_000_000  # points in one cloud (a 640 x 480 frame is 307 200)
MAX_PIXELS = 2048 * 2048  # depth pixels in one frame
MAX_CANDIDATES = 20_000  # the seed's search space is at most 672 x 20 = 13 440 (seed 000 section 6.1)
MAX_WAYPOINTS = 100_000
MAX_JOINTS = 64
MAX_REHEARSALS = 64  # grasps one rehearsal may try (each is a simulated trial of about half a second)
MAX_STANDOFF = 0.5  # [m] palm site to grasp point along out; far beyond any hand's reach
MAX_FEATURES = 256
MAX_NAME = 128
MAX_TEXT = 4096

Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME, pattern=r"^[A-Za-z0-9_.:\-]+$")]
Text = Annotated[str, Field(max_length=MAX_TEXT)]
Finite = float
NonNegative = Annotated[float, Field(ge=0.0)]
Vec3 = tuple[float, float, float]


class WireModel(BaseModel):
    """Base of every wire message: strict, closed, finite, frozen."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True,
                              arbitrary_types_allowed=True)


# --- geometry -------------------------------------------------------------------------------------------------
class Pose(WireModel):
    """A rigid transform: position [m] and a unit quaternion in x, y, z, w order."""

    position: Vec3
    quat_xyzw: tuple[float, float, float, float]

    @field_validator("quat_xyzw")
    @classmethod
    def _unit(cls, q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        n = sum(c * c for c in q) ** 0.5
        if abs(n - 1.0) > 1e-3:
            raise ValueError(f"quat_xyzw must be a unit quaternion (norm {n:.6f})")
        return q if abs(n - 1.0) < 1e-12 else tuple(c / n for c in q)  # type: ignore[return-value]


class Box(WireModel):
    """An axis-aligned box in the world frame [m]."""

    lo: Vec3
    hi: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        if any(a >= b for a, b in zip(self.lo, self.hi)):
            raise ValueError("box needs lo < hi on every axis")
        return self


class Intrinsics(WireModel):
    """Pinhole intrinsics in pixels; OpenCV camera frame (x right, y down, z forward)."""

    width: Annotated[int, Field(ge=1, le=4096)]
    height: Annotated[int, Field(ge=1, le=4096)]
    fx: Annotated[float, Field(gt=0.0)]
    fy: Annotated[float, Field(gt=0.0)]
    cx: float
    cy: float

    @model_validator(mode="after")
    def _principal_point(self) -> "Intrinsics":
        if not (0.0 <= self.cx <= self.width and 0.0 <= self.cy <= self.height):
            raise ValueError("principal point must lie inside the image")
        return self


class RobotState(WireModel):
    """Joint positions of a robot, arm then hand, in the order of ``joint_names``."""

    joint_names: Annotated[list[Name], Field(max_length=MAX_JOINTS)]
    q: Annotated[np.ndarray, ArraySpec(("float64",), (None,), MAX_JOINTS)]

    @model_validator(mode="after")
    def _sizes(self) -> "RobotState":
        if len(self.joint_names) != self.q.shape[0]:
            raise ValueError("joint_names and q differ in length")
        return self


class SensorFrame(WireModel):
    """One depth frame: depth along the optical axis [m], 0 = no return."""

    depth: Annotated[np.ndarray, ArraySpec(("float32",), (None, None), MAX_PIXELS)]
    intrinsics: Intrinsics
    T_world_camera: Pose
    stamp: NonNegative  # [s] since the epoch or since the simulation started
    sensor: Name = "depth"

    @model_validator(mode="after")
    def _shape(self) -> "SensorFrame":
        if self.depth.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(f"depth shape {self.depth.shape} does not match intrinsics "
                             f"{self.intrinsics.height} x {self.intrinsics.width}")
        if (self.depth < 0).any():
            raise ValueError("depth must be non-negative (0 marks a missing return)")
        return self


class PointCloud(WireModel):
    """Points in the named frame [m]."""

    points: Annotated[np.ndarray, ArraySpec(("float32",), (None, 3), 3 * MAX_POINTS)]
    frame: Literal["world"] = "world"
    viewpoint: Pose | None = None  # T_world_sensor of the sensor that took it (z forward), when known


class Plane(WireModel):
    """The support plane n . p = offset [m], n a unit normal pointing up (away from the support)."""

    normal: Vec3
    offset: float

    @field_validator("normal")
    @classmethod
    def _unit(cls, n: Vec3) -> Vec3:
        big = max(abs(c) for c in n)  # scaled first: the squares of 1e300 overflow to inf
        if not big > 0 or sum((c / big) ** 2 for c in n) ** 0.5 * big < 1e-6:
            raise ValueError("plane normal must be non-zero")
        norm = big * sum((c / big) ** 2 for c in n) ** 0.5
        return n if abs(norm - 1.0) < 1e-12 else tuple(c / norm for c in n)  # type: ignore[return-value]


class Segment(WireModel):
    """One object segment of a scene; its points are those whose label equals ``id``."""

    id: Annotated[int, Field(ge=0, le=100_000)]
    n_points: Annotated[int, Field(ge=0, le=MAX_POINTS)]
    centroid: Vec3
    extent: Vec3  # [m] along the principal axes
    axes: tuple[Vec3, Vec3, Vec3]  # principal axes, rows, by decreasing variance


class Scene(WireModel):
    """A perceived scene: the cloud, the support plane, object segments and scored grasp points."""

    cloud: PointCloud
    labels: Annotated[np.ndarray, ArraySpec(("int32",), (None,), MAX_POINTS)]  # per point; -1 = support/none
    plane: Plane | None
    segments: Annotated[list[Segment], Field(max_length=10_000)]
    grasp_points: Annotated[np.ndarray, ArraySpec(("float32",), (None, 3), 3 * 1000)]
    grasp_scores: Annotated[np.ndarray, ArraySpec(("float32",), (None,), 1000)]
    grasp_segments: Annotated[np.ndarray, ArraySpec(("int32",), (None,), 1000)]
    model_hash: Annotated[str, Field(max_length=128)] = ""

    @model_validator(mode="after")
    def _sizes(self) -> "Scene":
        if self.labels.shape[0] != self.cloud.points.shape[0]:
            raise ValueError("labels must have one entry per cloud point")
        k = self.grasp_points.shape[0]
        if self.grasp_scores.shape[0] != k or self.grasp_segments.shape[0] != k:
            raise ValueError("grasp_points, grasp_scores and grasp_segments differ in length")
        return self


# --- search, selection, planning ------------------------------------------------------------------------------
class FunnelStage(WireModel):
    """One stage of the search funnel: how many went in, how many came out, why the rest were dropped."""

    name: Name
    count_in: Annotated[int, Field(ge=0)]
    count_out: Annotated[int, Field(ge=0)]
    reasons: Annotated[dict[Name, Annotated[int, Field(ge=0)]], Field(max_length=64)] = {}
    ms: NonNegative = 0.0


class Funnel(WireModel):
    stages: Annotated[list[FunnelStage], Field(max_length=64)] = []


class Candidate(WireModel):
    """One arm + hand grasp configuration; ``T_world_palm`` is the palm pose at which the hand closes, the palm
    site ``standoff`` [m] back along -out from the grasp point (the grasp contract, docs/architecture.md)."""

    q: Annotated[np.ndarray, ArraySpec(("float64",), (None,), MAX_JOINTS)]  # arm then hand joints
    T_world_palm: Pose
    spread: Name
    opening: Annotated[float, Field(ge=0.0, le=1.0)]
    standoff: Annotated[float, Field(ge=0.0, le=MAX_STANDOFF)]
    source_point: Annotated[int, Field(ge=-1)]  # index into the scene's grasp points; -1 = none
    score: Annotated[float, Field(ge=0.0, le=1.0)] | None = None


class Candidates(WireModel):
    """A batch of candidates, columnar. Row i of each array belongs to candidate i. ``T_world_palm`` is the palm
    pose at which the hand closes; ``standoff`` [m] the palm site's distance back along -out from the grasp
    point (or the object's extent), in [0, MAX_STANDOFF] (the grasp contract, docs/architecture.md)."""

    robot: Name
    joint_names: Annotated[list[Name], Field(max_length=MAX_JOINTS)]
    spreads: Annotated[list[Name], Field(max_length=16)]  # names indexed by ``spread``
    q: Annotated[np.ndarray, ArraySpec(("float64",), (None, None), MAX_CANDIDATES * MAX_JOINTS)]
    T_world_palm: Annotated[np.ndarray, ArraySpec(("float64",), (None, 4, 4), MAX_CANDIDATES * 16)]
    spread: Annotated[np.ndarray, ArraySpec(("uint8",), (None,), MAX_CANDIDATES)]
    opening: Annotated[np.ndarray, ArraySpec(("float32",), (None,), MAX_CANDIDATES)]
    standoff: Annotated[np.ndarray, ArraySpec(("float32",), (None,), MAX_CANDIDATES)]
    source_point: Annotated[np.ndarray, ArraySpec(("int32",), (None,), MAX_CANDIDATES)]
    funnel: Funnel = Funnel()

    @model_validator(mode="after")
    def _sizes(self) -> "Candidates":
        n = self.q.shape[0]
        if self.q.shape[1] != len(self.joint_names):
            raise ValueError("q has a column per joint name")
        for name in ("T_world_palm", "spread", "opening", "standoff", "source_point"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"{name} must have one row per candidate ({n})")
        if n and int(self.spread.max()) >= len(self.spreads):
            raise ValueError("spread index out of range of spreads")
        if n and ((self.opening < 0) | (self.opening > 1)).any():
            raise ValueError("opening must lie in [0, 1]")
        if n and not ((self.standoff >= 0) & (self.standoff <= MAX_STANDOFF)).all():
            raise ValueError(f"standoff must lie in [0, {MAX_STANDOFF}] m")
        return self

    def __len__(self) -> int:
        return int(self.q.shape[0])


class Scores(WireModel):
    """Selection's verdict: features per candidate, P(good) (seed 001) and the ranking.

    ``order`` lists every candidate index once, best first: by P(good) (ties in candidate order) for the model
    ranker, a seeded uniform permutation for the random one (which computes no features: ``feature_names`` is
    empty and ``features`` has no columns).
    """

    feature_names: Annotated[list[Name], Field(max_length=MAX_FEATURES)]
    features: Annotated[np.ndarray, ArraySpec(("float32",), (None, None), MAX_CANDIDATES * MAX_FEATURES)]
    p_good: Annotated[np.ndarray, ArraySpec(("float32",), (None,), MAX_CANDIDATES)]
    order: Annotated[np.ndarray, ArraySpec(("int32",), (None,), MAX_CANDIDATES)]  # candidate indices, best first
    model_hash: Annotated[str, Field(max_length=128)] = ""

    @model_validator(mode="after")
    def _sizes(self) -> "Scores":
        n = self.p_good.shape[0]
        if self.features.shape[0] != n:
            raise ValueError("one feature row per score")
        if self.features.shape[1] != len(self.feature_names):
            raise ValueError("one feature column per feature name")
        if self.p_good.size and ((self.p_good < 0) | (self.p_good > 1)).any():
            raise ValueError("p_good must lie in [0, 1]")
        if self.order.shape[0] != n:
            raise ValueError(f"order must have one entry per score ({n})")
        if n and not np.array_equal(np.sort(self.order), np.arange(n)):
            raise ValueError(f"order must be a permutation of range({n}): every candidate index once")
        return self


class Trajectory(WireModel):
    """Joint waypoints with their times from the start [s], strictly increasing."""

    joint_names: Annotated[list[Name], Field(max_length=MAX_JOINTS)]
    positions: Annotated[np.ndarray, ArraySpec(("float64",), (None, None), MAX_WAYPOINTS * MAX_JOINTS)]
    times: Annotated[np.ndarray, ArraySpec(("float64",), (None,), MAX_WAYPOINTS)]
    segments: Annotated[dict[Name, tuple[int, int]], Field(max_length=16)] = {}  # e.g. approach: (i0, i1)

    @model_validator(mode="after")
    def _sizes(self) -> "Trajectory":
        if self.positions.shape[1] != len(self.joint_names) or self.positions.shape[0] != self.times.shape[0]:
            raise ValueError("positions must be (len(times), len(joint_names))")
        if self.times.size > 1 and not (np.diff(self.times) > 0).all():
            raise ValueError("times must be strictly increasing")
        return self


# --- the request and its result -------------------------------------------------------------------------------
class Strategy(str, Enum):
    COMPARATIVE = "comparative"  # search + learned selection (seed 000)
    ORTHOGONAL = "orthogonal"  # seed 002 section II
    COMPONENTWISE = "componentwise"  # seed 002 section III
    RANDOM = "random"  # uniform among feasible candidates


class TargetKind(str, Enum):
    ANY = "any"
    OBJECT = "object"  # a segment id
    REGION = "region"  # a box: the segment with most points inside
    POINT = "point"  # the segment nearest a point


class Target(WireModel):
    kind: Annotated[TargetKind, Field(strict=False)] = TargetKind.ANY
    segment_id: Annotated[int, Field(ge=0)] | None = None
    region: Box | None = None
    point: Vec3 | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "Target":
        need = {TargetKind.OBJECT: "segment_id", TargetKind.REGION: "region", TargetKind.POINT: "point"}
        field = need.get(self.kind)
        if field is not None and getattr(self, field) is None:
            raise ValueError(f"target kind {self.kind.value!r} needs {field}")
        return self


class ApproachCone(WireModel):
    """Allowed approach directions: out within ``half_angle`` [rad] of ``axis`` (world frame)."""

    axis: Vec3
    half_angle: Annotated[float, Field(gt=0.0, le=3.1416)]


class SearchMode(str, Enum):
    NAIVE = "naive"
    ROLL = "roll"
    FULL = "full"


class GraspRequest(WireModel):
    """A client's request: pick something up."""

    robot: Name | None = None  # None = the only (or first) robot served
    strategy: Annotated[Strategy, Field(strict=False)] = Strategy.COMPARATIVE
    target: Target = Target()
    approach_cone: ApproachCone | None = None
    workspace: Box | None = None
    search_mode: Annotated[SearchMode, Field(strict=False)] = SearchMode.FULL
    time_budget_s: Annotated[float, Field(gt=0.0, le=600.0)] = 30.0
    execute: bool = False
    cloud: PointCloud | None = None  # a client-supplied cloud instead of capturing
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    planner: Literal["prm", "rrtconnect"] = "prm"
    # try the best this many candidates of the target on the adapter's simulated copy of the perceived object
    # before planning, and put the first that holds there first (0 = no rehearsal; docs/architecture.md)
    rehearse: Annotated[int, Field(ge=0, le=MAX_REHEARSALS)] = 0


class Outcome(WireModel):
    planned: bool
    executed: bool = False
    lifted: bool | None = None
    held: bool | None = None


class RankedCandidate(WireModel):
    index: Annotated[int, Field(ge=0)]
    score: Annotated[float, Field(ge=0.0, le=1.0)]
    status: Literal["chosen", "no_path", "not_tried", "skipped"] = "not_tried"
    rehearsed: bool | None = None  # held on the perceived copy (None: not rehearsed)
    palm: Pose | None = None  # its palm pose at close, world frame (the grasp contract); None from older servers


class GraspResult(WireModel):
    request_id: Name
    robot: Name
    strategy: Annotated[Strategy, Field(strict=False)]
    chosen: Candidate | None
    ranking: Annotated[list[RankedCandidate], Field(max_length=MAX_CANDIDATES)]
    trajectory: Trajectory | None
    funnel: Funnel
    stage_ms: Annotated[dict[Name, NonNegative], Field(max_length=32)]
    outcome: Outcome
    recording_id: Name
    message: Text = ""


class Progress(WireModel):
    request_id: Name
    stage: Name
    fraction: Annotated[float, Field(ge=0.0, le=1.0)]
    elapsed_s: NonNegative
    message: Text = ""


Detail = str | int | float | bool


class ErrorReply(WireModel):
    code: Annotated[ErrorCode, Field(strict=False)]
    message: Text
    stage: Name | None = None
    details: Annotated[dict[Name, Detail], Field(max_length=32)] = {}


class CancelRequest(WireModel):
    request_id: Name


class OutcomeReport(WireModel):
    """What really happened on the robot after a request (the coordinator's ``report_outcome`` verb): kept with the
    request's record, and what ``train selection --from-records`` learns from."""

    request_id: Name
    held: bool
    notes: Text = ""


class Ack(WireModel):
    ok: bool = True
    message: Text = ""


# --- robots ---------------------------------------------------------------------------------------------------
class HandSpec(WireModel):
    """A hand model as data (see ``stairgrasp.services.robot_model.hand.HandModel``)."""

    name: Name
    joint_names: Annotated[list[Name], Field(min_length=1, max_length=MAX_JOINTS)]
    spreads: Annotated[list[tuple[Name, float]], Field(min_length=1, max_length=16)]
    spread_gain: Annotated[list[float], Field(max_length=MAX_JOINTS)]
    q_open: Annotated[list[float], Field(max_length=MAX_JOINTS)]
    q_closed: Annotated[list[float], Field(max_length=MAX_JOINTS)]
    fingertip_extension_open: Annotated[float, Field(ge=0.0, le=1.0)]
    fingertip_extension_closed: Annotated[float, Field(ge=0.0, le=1.0)]
    grasp_sphere: tuple[float, float]
    region_sphere: tuple[float, float]
    opening_steps: Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]], Field(min_length=1, max_length=101)]
    palm_site: Name = "palm"
    flange_site: Name = "flange"
    extension_table: Annotated[list[tuple[float, float]], Field(max_length=101)] = []


class RobotDescription(WireModel):
    """What a service needs to reason about a robot: its MJCF, hand model and limits, with a content hash."""

    robot: Name
    mjcf: Annotated[str, Field(min_length=1, max_length=4 * 1024 * 1024)]
    hand: HandSpec
    arm_joints: Annotated[list[Name], Field(min_length=1, max_length=MAX_JOINTS)]
    home_q: Annotated[list[float], Field(max_length=MAX_JOINTS)]
    velocity_limits: Annotated[list[Annotated[float, Field(gt=0.0)]], Field(max_length=MAX_JOINTS)]
    acceleration_limits: Annotated[list[Annotated[float, Field(gt=0.0)]], Field(max_length=MAX_JOINTS)]
    hash: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    ready_q: Annotated[list[float], Field(max_length=MAX_JOINTS)] = []  # IK seed posture; [] = home_q

    @model_validator(mode="after")
    def _sizes(self) -> "RobotDescription":
        n = len(self.arm_joints)
        if not (len(self.home_q) == len(self.velocity_limits) == len(self.acceleration_limits) == n):
            raise ValueError("home_q, velocity_limits and acceleration_limits need one entry per arm joint")
        if self.ready_q and len(self.ready_q) != n:
            raise ValueError("ready_q needs one entry per arm joint (or none)")
        return self


class Health(WireModel):
    service: Name
    instance: Name
    package_version: Name
    protocol_version: Name
    model_hashes: Annotated[dict[Name, Annotated[str, Field(max_length=128)]], Field(max_length=16)] = {}
    config_hash: Annotated[str, Field(max_length=128)] = ""
    uptime_s: NonNegative = 0.0
    in_flight: Annotated[int, Field(ge=0)] = 0
    served: Annotated[int, Field(ge=0)] = 0


class HealthRequest(WireModel):
    pass


class Echo(WireModel):
    """The diagnostic ``echo`` service's message: returned as sent (latency and codec benchmarks)."""

    text: Text = ""
    cloud: PointCloud | None = None
    sleep_s: Annotated[float, Field(ge=0.0, le=60.0)] = 0.0  # the echo service waits this long first


# --- verb requests --------------------------------------------------------------------------------------------
class CaptureRequest(WireModel):
    pass


class Capture(WireModel):
    frame: SensorFrame
    state: RobotState


class DescribeRequest(WireModel):
    pass


class ResetRequest(WireModel):
    scene: Annotated[str, Field(max_length=1024 * 1024)]  # a scene name or a scene document (JSON text)
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class ExecuteRequest(WireModel):
    """Execute a planned grasp: follow ``trajectory`` to the pre-grasp at ``approach_at``, then the approach
    waypoints up to ``close_at`` as a guarded move (stopping at the first palm or knuckle contact), close the
    hand there, lift and hold. The adapter solves no IK: the waypoints are the planner's."""

    trajectory: Trajectory
    approach_at: Annotated[int, Field(ge=0)]  # waypoint index of the pre-grasp, where the guarded approach starts
    close_at: Annotated[int, Field(ge=0)]  # waypoint index at which the hand closes (the candidate's pose)
    spread: Name
    opening: Annotated[float, Field(ge=0.0, le=1.0)]

    @model_validator(mode="after")
    def _order(self) -> "ExecuteRequest":
        if self.approach_at > self.close_at:
            raise ValueError("approach_at must not come after close_at")
        return self


class ExecutionReport(WireModel):
    executed: bool
    lifted: bool
    held: bool
    message: Text = ""


class RehearseRequest(WireModel):
    """Try grasps on a simulated copy of the perceived object (the adapter's rehearsal, docs/architecture.md).

    ``points``: the target segment's cloud, world frame [m]; ``plane``: the perceived support plane. Row i of
    ``q_arm`` (the arm joints at the close pose [rad]), ``spread`` and ``opening`` is grasp i; grasps are tried
    in order, each from the same reset, and ``stop_at_first_held`` ends the rehearsal at the first that holds.
    """

    points: Annotated[np.ndarray, ArraySpec(("float32",), (None, 3), 3 * MAX_POINTS)]
    plane: Plane
    q_arm: Annotated[np.ndarray, ArraySpec(("float64",), (None, None), MAX_REHEARSALS * MAX_JOINTS)]
    spread: Annotated[list[Name], Field(min_length=1, max_length=MAX_REHEARSALS)]
    opening: Annotated[np.ndarray, ArraySpec(("float32",), (None,), MAX_REHEARSALS)]
    stop_at_first_held: bool = True

    @model_validator(mode="after")
    def _sizes(self) -> "RehearseRequest":
        k = len(self.spread)
        if self.q_arm.ndim != 2 or self.q_arm.shape[0] != k or self.opening.shape[0] != k:
            raise ValueError(f"q_arm, spread and opening must have one row per grasp ({k})")
        if ((self.opening < 0) | (self.opening > 1)).any():
            raise ValueError("opening must lie in [0, 1]")
        if self.points.shape[0] < 4:
            raise ValueError("a copy needs at least 4 points of the target")
        return self


class Rehearsal(WireModel):
    """What a rehearsal found: per grasp tried (in the request's order; fewer than asked when it stopped at
    the first that held) whether the copy was lifted and held, the failed stage ("" when held); the copy's
    assumed mass [kg]."""

    held: Annotated[list[bool], Field(max_length=MAX_REHEARSALS)]
    lifted: Annotated[list[bool], Field(max_length=MAX_REHEARSALS)]
    failure: Annotated[list[Annotated[str, Field(max_length=MAX_NAME)]], Field(max_length=MAX_REHEARSALS)]
    mass: NonNegative
    message: Text = ""

    @model_validator(mode="after")
    def _sizes(self) -> "Rehearsal":
        if not len(self.held) == len(self.lifted) == len(self.failure):
            raise ValueError("held, lifted and failure must have one entry per grasp tried")
        return self


class PerceiveRequest(WireModel):
    frame: SensorFrame | None = None
    cloud: PointCloud | None = None
    workspace: Box | None = None

    @model_validator(mode="after")
    def _one(self) -> "PerceiveRequest":
        if (self.frame is None) == (self.cloud is None):
            raise ValueError("give exactly one of frame and cloud")
        return self


class PointRange(WireModel):
    """Grasp points ``start`` (included) to ``stop`` (excluded) of a scene: one shard of a search."""

    start: Annotated[int, Field(ge=0)]
    stop: Annotated[int, Field(ge=1)]

    @model_validator(mode="after")
    def _ordered(self) -> "PointRange":
        if self.stop <= self.start:
            raise ValueError("a point range needs start < stop")
        return self


class ExpandRequest(WireModel):
    """Expand the scene's grasp points into candidates; ``points`` = only those grasp points (a shard: the
    coordinator splits one request's points over the live search workers), with the candidates' ``source_point``
    still indices into the whole scene's grasp points."""

    scene: Scene
    robot: Name
    mode: Annotated[SearchMode, Field(strict=False)] = SearchMode.FULL
    target: Target = Target()
    approach_cone: ApproachCone | None = None
    workspace: Box | None = None
    points: PointRange | None = None

    @model_validator(mode="after")
    def _points_in_scene(self) -> "ExpandRequest":
        if self.points is not None and self.points.stop > self.scene.grasp_points.shape[0]:
            raise ValueError(f"points {self.points.start}..{self.points.stop} beyond the scene's "
                             f"{self.scene.grasp_points.shape[0]} grasp points")
        return self


class ScoreRequest(WireModel):
    """Rank candidates: ``model`` scores them on the cloud's local features (seed 001); ``random`` is the
    baseline, a permutation seeded by ``seed`` (the cloud is then not looked at)."""

    cloud: PointCloud
    candidates: Candidates
    robot: Name
    ranker: Literal["model", "random"] = "model"
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    labels: Annotated[np.ndarray, ArraySpec(("int32",), (None,), MAX_POINTS)] | None = None  # per cloud point;
    # -1 = support/none (a Scene's labels): the object features' target segments; None = local stand-in

    @model_validator(mode="after")
    def _labels_match(self) -> "ScoreRequest":
        if self.labels is not None and self.labels.shape[0] != self.cloud.points.shape[0]:
            raise ValueError("labels must have one entry per cloud point")
        return self


class ProposeRequest(WireModel):
    scene: Scene
    robot: Name
    strategy: Literal["orthogonal", "componentwise"]
    target: Target = Target()
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class PlanRequest(WireModel):
    robot: Name
    cloud: PointCloud
    labels: Annotated[np.ndarray, ArraySpec(("int32",), (None,), MAX_POINTS)] | None = None
    target_segment: int | None = None
    plane: Plane | None = None  # the support plane: the fingertips may rest on it near the grasp (None: no support)
    start: RobotState
    candidates: Candidates
    order: Annotated[np.ndarray, ArraySpec(("int32",), (None,), MAX_CANDIDATES)]  # best first
    planner: Literal["prm", "rrtconnect"] = "prm"
    time_budget_s: Annotated[float, Field(gt=0.0, le=600.0)] = 10.0
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class Plan(WireModel):
    chosen: Annotated[int, Field(ge=0)]  # index into the candidates
    trajectory: Trajectory
    approach_at: Annotated[int, Field(ge=0)]  # waypoint index of the pre-grasp (the approach's start)
    close_at: Annotated[int, Field(ge=0)]  # waypoint index of the close pose (the approach's end)
    tried: Annotated[list[RankedCandidate], Field(max_length=MAX_CANDIDATES)]
    ms: NonNegative

    @model_validator(mode="after")
    def _order(self) -> "Plan":
        if self.approach_at > self.close_at:
            raise ValueError("approach_at must not come after close_at")
        return self
