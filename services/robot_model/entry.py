"""The robot entry: what an adapter tells the services about its robot (the contract services consume).

An adapter defines one frozen ``RobotEntry`` per robot (``adapters/<robot>/robot.py``) and the package's
registry (``stairgrasp.adapters.registry``) finds it by name; ``stairgrasp.services.robots.describe_entry``
turns it into the wire ``RobotDescription`` that services learn the robot from.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

from stairgrasp.services.robot_model.hand import HandModel
from stairgrasp.services.validation import require_finite, require_positive

__all__ = ["RobotEntry", "RobotEntryError"]


class RobotEntryError(ValueError):
    """A robot entry is malformed."""


@dataclass(frozen=True)
class RobotEntry:
    """A robot description: the MJCF (single source of truth for MuJoCo and pinocchio + coal) and its data.

    Attributes:
        name: registry key, e.g. ``"stair2"``.
        mjcf_path: absolute path of the robot's MJCF file.
        hand: the hand model (joint names, spreads, openings, palm site).
        arm_joints: arm joint names in chain order (MJCF hinge names).
        home_q: (len(arm_joints),) home configuration [rad].
        velocity_limits: per arm joint [rad/s].
        acceleration_limits: per arm joint [rad/s^2].
        description: human-readable summary (sources of the numbers).
        base_body: the MJCF body whose frame is the arm's base (DH frame 0 for the WAM).
        ready_q: (len(arm_joints),) a working posture that seeds inverse kinematics (hand in front of the
            robot, joints well inside their limits); empty = seed from ``home_q``. The home pose of a
            folded arm is a poor seed: solutions found from it hug the joint limits.
    """

    name: str
    mjcf_path: pathlib.Path
    hand: HandModel
    arm_joints: tuple[str, ...]
    home_q: tuple[float, ...]
    velocity_limits: tuple[float, ...]
    acceleration_limits: tuple[float, ...]
    description: str = ""
    base_body: str = "base"
    ready_q: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.name or not self.name.isidentifier():
            raise RobotEntryError(f"robot name must be a non-empty identifier, got {self.name!r}")
        if not isinstance(self.mjcf_path, pathlib.Path) or not self.mjcf_path.is_absolute():
            raise RobotEntryError(f"mjcf_path must be an absolute pathlib.Path, got {self.mjcf_path!r}")
        n = len(self.arm_joints)
        if n == 0 or len(set(self.arm_joints)) != n:
            raise RobotEntryError(f"arm_joints must be non-empty and unique, got {self.arm_joints}")
        if self.ready_q and len(self.ready_q) != n:
            raise RobotEntryError(f"ready_q has {len(self.ready_q)} entries, the arm has {n} joints")
        for label in ("home_q", "velocity_limits", "acceleration_limits"):
            if len(getattr(self, label)) != n:
                raise RobotEntryError(f"{label} has {len(getattr(self, label))} entries, the arm has {n} joints")
        require_finite(self, ("home_q",), RobotEntryError)
        require_positive(self, ("velocity_limits", "acceleration_limits"), RobotEntryError)
        if set(self.arm_joints) & set(self.hand.joint_names):
            raise RobotEntryError("arm and hand joint names overlap")

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Arm then hand joints: the configuration vector's order (the MJCF's qpos order)."""
        return self.arm_joints + self.hand.joint_names
