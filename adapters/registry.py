"""The robots an adapter can serve: a registry of frozen ``RobotEntry`` values (robot_descriptions.py style).

Each robot is one small module that defines its entry; the registry maps a name to ``"module:ATTRIBUTE"`` and
imports the module only when the robot is asked for, so importing this module does nothing else.

    >>> from stairgrasp.adapters.registry import get_robot, list_robots
    >>> list_robots()
    ('stair1', 'stair2')
    >>> get_robot("stair2").arm_joints
    ('j1', 'j2', 'j3', 'j4', 'j5', 'j6', 'j7')
"""

from __future__ import annotations

import importlib

from stairgrasp.services.robot_model.entry import RobotEntry, RobotEntryError

__all__ = ["RobotRegistryError", "UnknownRobotError", "get_robot", "list_robots"]


class RobotRegistryError(RobotEntryError):
    """A robot entry is malformed or a robot cannot be found."""


class UnknownRobotError(RobotRegistryError, KeyError):
    """No robot of that name is registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


# name -> "module:ATTRIBUTE", sorted by name (a test enforces it)
_ROBOTS: dict[str, str] = {
    "stair1": "stairgrasp.adapters.stair1.robot:STAIR1",
    "stair2": "stairgrasp.adapters.stair2.robot:STAIR2",
}


def list_robots() -> tuple[str, ...]:
    """Names of the registered robots, sorted."""
    return tuple(sorted(_ROBOTS))


def get_robot(name: str) -> RobotEntry:
    """The registered robot ``name``; raises ``UnknownRobotError`` naming the robots that exist."""
    try:
        target = _ROBOTS[name]
    except (KeyError, TypeError):
        raise UnknownRobotError(f"unknown robot {name!r}; registered robots: {', '.join(list_robots())}") from None
    module, attribute = target.split(":")
    entry = getattr(importlib.import_module(module), attribute)
    if not isinstance(entry, RobotEntry):
        raise RobotRegistryError(f"{target} is a {type(entry).__name__}, not a RobotEntry")
    return entry
