"""Search configuration and request constraints.

Defaults are seed 000 chapter 4: yaw in [-90, 90] deg and pitch in [0, 90] deg in 30 deg steps (section 4.2,
7 x 4 directions), wrist roll in 30 deg steps over [-165, 165] deg (12 values) and the openings 1.0 .. 0.0 by
0.1 (section 4.3, taken from ``HandModel.opening_steps``), the hand's spreads in ``HandModel.spreads`` order.
The palm's standoff from the surface is searched too (``standoff_gaps``; docs/architecture.md "The grasp
contract"): seed 000 puts the palm at the grasp point, which on a hand with knuckles in front of the palm puts
the knuckles inside the object.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from stairgrasp.services.robot_model import IKConfig
from stairgrasp.services.robot_model.candidate import CONTACT_MARGIN, STANDOFF_GAPS, standoff_grid
from stairgrasp.services.search.errors import SearchError
from stairgrasp.services.validation import require_finite, require_non_negative, require_positive

__all__ = ["Mode", "SearchConfig", "SearchConstraints"]

Mode = Literal["naive", "roll", "full"]


def _grid(lo_deg: float, hi_deg: float, step_deg: float) -> np.ndarray:
    n = int(np.floor((hi_deg - lo_deg) / step_deg + 1e-9)) + 1
    return np.deg2rad(lo_deg + step_deg * np.arange(n))


@dataclass(frozen=True)
class SearchConfig:
    """How far the search expands each grasp point.

    Modes (the seed's ablation, section 6.1):
      - ``naive``: position-only IK from the home seed (IK picks the orientation), wrist roll at mid-range:
        one arm configuration per point;
      - ``roll``: as naive, plus the wrist roll over ``roll_deg``: 12 arm configurations per point;
      - ``full``: yaw x pitch directions and wrist rolls: 7 x 4 x 12 arm configurations per point.
      Every mode tries each palm standoff of ``standoff_gaps`` and each spread (power, balanced) with the most
      closed collision-free opening whose fingertips clear the object (``aperture_clearance``), so at most
      2 / 24 / 672 candidates per point and standoff. (Seed 000's naive hand is "open spread, fingers fully
      open"; the BarrettHand's fully open fingers lie flat in the palm plane and hit the table at almost every
      grasp point, so the opening search is applied in every mode, as the issue asks.)

    Attributes:
        step_deg: grid step of yaw, pitch and roll [deg].
        yaw_deg, pitch_deg, roll_deg: (low, high) ranges, inclusive [deg].
        standoff_gaps: the searched gaps between the palm side (palm, knuckles) and the surface at the close
            pose [m]; the candidate's standoff (palm site to grasp point along out) is the palm side's reach
            in front of the palm site (``RobotModel.hand_front_extent``) plus the gap. Seed 002's proposals
            add the same standoffs to the seed's palmar distance (Algorithm 1).
        contact_margin: the hand is checked against the scene at its close pose backed off this far along
            -out [m] (one 1 cm octree cell: a hand resting on the surface is not inside it; coal octrees take
            no negative security margins).
        distinct_directions: in ``full`` mode, try each approach direction of the yaw x pitch grid once: at
            pitch 90 deg (straight down) every yaw gives the same direction, and the wrist rolls already turn
            the palm about it, so the other yaws would only repeat the first one's candidates (on a table_box
            frame 2658 of 6172 candidates were such exact repeats, arm configuration included); False keeps
            the whole grid, repeats and all.
        aperture_clearance: the fingertips must clear the target's points within their reach by this much
            on each side of the palm, across the closing direction, at the chosen opening [m] (one octree
            cell and the camera's noise; ``robot_model.aperture``).
        aperture_rule: how "the fingertips clear the target" is judged (``robot_model.aperture``): ``profile``
            (default) depth by depth, the distal links against the points at their own depth; ``reach``
            every point within the fingertips' reach against the links' innermost point (the rule before
            the fifth session; it rejects an open hand centred over anything wider than its knuckle circle).
        opening_relax: from the most closed opening that clears the object, at most this many opening steps
            towards open are tried for a collision-free hand (2: 0.2 of the opening range); the fingers then
            stay near the tightest aperture that clears, never open flat by default.
        max_object_points: the target's points used for the aperture rule, subsampled evenly [count].
        ik: IK settings for one solution per direction (warm-started from the point's previous solution).
        closed_form_ik: in ``full`` mode, solve the directions with the robot's closed-form IK when it has
            one (``RobotModel.closed_form_ik``: the WAM's spherical shoulder and wrist), the solution nearest
            the IK seed posture; False, or a robot without one, uses damped least squares (``ik``).
        grid_min_configs: from this many arm configurations (point x direction x roll) on, scene checks are
            pre-classified on a voxel grid of the octree (exact; it costs a few ms to build, so small
            searches ask coal directly). The answers are the same either way.
        fingertips_on_support: with a support plane in the request's scene, the distal finger links are checked
            against the scene without the plane's points and against the plane itself (``search.support``): a
            preshape's fingertips may rest on the table (the octree's 1 cm cells of the table's noisy points
            reach up to about 1 cm above it, which refused every wrap of a 3-5 cm object whose fingertips reach
            the table); False (the default: measured no better on seed 002's set, ``bench orthogonal`` 62% against
            64%, nor on ``bench single``, 65% both, for 3% more search time; docs/architecture.md): every hand
            geom against the whole scene, as without a plane.
        support_tolerance: how far below the support plane a distal link may reach at the close pose [m]: the
            perceived plane's error (0.3 mm on a STAIR 2 frame of seed 002's powerstrip: RANSAC and least squares
            over thousands of points with about 3 mm of noise each) and a margin, a fifth of the BarrettHand
            fingertip capsule's 10.5 mm radius: a tip that touches the table, never one under it.
        support_band: the support plane's points are those labelled -1 (support or none) at most this far above
            the plane [m] (perception's 1 cm plane margin and the camera's noise) or below it; the plane test
            stands for them.
        fingertips_land: seed 002's planners (``propose``; not the comparative search): at a palm pose over a
            target low enough that the fingertips come down on the support, the preshape is the most closed
            opening whose fingertips lie outside the target's sides across the closing axis (``pose.
            _landing_start``), and its distal links are checked against the scene without the plane's points and
            at most ``landing_depth`` below the plane: the fingers land on the table beside the object and slide
            along it onto its lower edges as the hand closes, as the hand-placed wraps of seed 002's low objects
            do (docs/architecture.md "Seed 002's planners"). The palm, knuckles, inner links and the arm keep the
            whole scene. Needs a plane in the Scene.
        landing_depth: how far below the support plane a landing preshape's distal links may reach at the close
            pose [m]: the table stops them on the way down and they bend back (the wraps that hold when placed by
            hand on seed 002's low objects put them 4-7 cm below it).
        landing_band: the target's sides are taken of its points at most this far from the palm's axis along
            the fingers' row [m] (about the hand's width), so that an arm of the object beside the hand does not
            widen them.
    """

    mode: Mode = "full"
    step_deg: float = 30.0
    yaw_deg: tuple[float, float] = (-90.0, 90.0)
    pitch_deg: tuple[float, float] = (0.0, 90.0)
    roll_deg: tuple[float, float] = (-165.0, 165.0)
    standoff_gaps: tuple[float, ...] = STANDOFF_GAPS
    contact_margin: float = CONTACT_MARGIN
    distinct_directions: bool = True
    aperture_clearance: float = 0.01
    aperture_rule: str = "profile"
    opening_relax: int = 2
    max_object_points: int = 256
    ik: IKConfig = field(default_factory=lambda: IKConfig(max_solutions=1, n_random_seeds=1))
    closed_form_ik: bool = True
    grid_min_configs: int = 1000
    fingertips_on_support: bool = False
    support_tolerance: float = 0.002
    support_band: float = 0.015
    fingertips_land: bool = True
    landing_depth: float = 0.08
    landing_band: float = 0.05

    def __post_init__(self) -> None:
        if self.mode not in ("naive", "roll", "full"):
            raise SearchError(f"mode must be 'naive', 'roll' or 'full', got {self.mode!r}")
        if self.aperture_rule not in ("profile", "reach"):
            raise SearchError(f"aperture_rule must be 'profile' or 'reach', got {self.aperture_rule!r}")
        require_positive(self, ("step_deg",), SearchError)
        require_finite(self, ("yaw_deg", "pitch_deg", "roll_deg"), SearchError)
        for name in ("yaw_deg", "pitch_deg", "roll_deg"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise SearchError(f"{name} must be (low, high) with low <= high, got {(lo, hi)}")
        require_non_negative(self, ("grid_min_configs", "contact_margin", "aperture_clearance", "opening_relax",
                                    "max_object_points", "support_tolerance", "support_band", "landing_depth",
                                    "landing_band"), SearchError)
        gaps = np.asarray(self.standoff_gaps, dtype=np.float64)
        if gaps.ndim != 1 or gaps.size == 0 or not np.all(np.isfinite(gaps)) or np.any(gaps < 0):
            raise SearchError(f"standoff_gaps must be one or more finite gaps >= 0 m, got {self.standoff_gaps}")

    def standoffs(self, front_extent: float, finger_reach: float | None = None) -> np.ndarray:
        """(G,) the searched standoffs [m]: palm site to surface along out (``candidate.standoff_grid``: the gaps
        scaled down for fingers reaching less than 10 cm, ``finger_reach`` [m])."""
        return standoff_grid(front_extent, tuple(self.standoff_gaps), finger_reach)

    @property
    def yaws(self) -> np.ndarray:
        """(7,) yaw values [rad] with the defaults."""
        return _grid(*self.yaw_deg, self.step_deg)

    @property
    def pitches(self) -> np.ndarray:
        """(4,) pitch values [rad] with the defaults."""
        return _grid(*self.pitch_deg, self.step_deg)

    @property
    def rolls(self) -> np.ndarray:
        """(12,) wrist roll values [rad] with the defaults."""
        return _grid(*self.roll_deg, self.step_deg)


@dataclass(frozen=True)
class SearchConstraints:
    """Constraints of one request.

    Attributes:
        approach_axis: (3,) world direction; out must lie within ``approach_half_angle`` [rad] of it.
        workspace_min, workspace_max: (3,) world box [m] the palm must lie in.
        target_segment: only grasp points with this segment id are expanded.
    """

    approach_axis: tuple[float, float, float] | None = None
    approach_half_angle: float = float(np.pi)
    workspace_min: tuple[float, float, float] | None = None
    workspace_max: tuple[float, float, float] | None = None
    target_segment: int | None = None

    def __post_init__(self) -> None:
        if self.approach_axis is not None:
            a = np.asarray(self.approach_axis, dtype=np.float64)
            if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
                raise SearchError(f"approach_axis must be a non-zero finite 3-vector, got {self.approach_axis}")
        if not 0.0 <= self.approach_half_angle <= np.pi:
            raise SearchError(f"approach_half_angle must be in [0, pi] rad, got {self.approach_half_angle}")
        if (self.workspace_min is None) != (self.workspace_max is None):
            raise SearchError("give both workspace_min and workspace_max, or neither")
        if self.workspace_min is not None:
            lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo <= hi):
                raise SearchError(f"workspace box needs (3,) corners with min <= max, got {lo}, {hi}")

    def in_cone(self, out: np.ndarray) -> bool:
        if self.approach_axis is None:
            return True
        a = np.asarray(self.approach_axis, dtype=np.float64)
        c = float(out @ a) / float(np.linalg.norm(a))
        return bool(np.arccos(np.clip(c, -1.0, 1.0)) <= self.approach_half_angle + 1e-12)

    def in_workspace(self, p: np.ndarray) -> bool:
        if self.workspace_min is None:
            return True
        return bool(np.all(p >= np.asarray(self.workspace_min)) and np.all(p <= np.asarray(self.workspace_max)))
