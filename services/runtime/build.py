"""What a service's ``build`` is given: the one shape every service is constructed through.

Every service module defines ``build(ctx: BuildContext, config: <its config> = <default>) -> Service`` and a
module-level ``CONFIG`` naming its component config type (a frozen dataclass), so that the wiring module
(``stairgrasp.clients.wiring``) can start any service by name and ``stairgrasp serve --config FILE`` can set
each service's component config from the file's ``services`` section. Services never import adapters: the
robot descriptions built into this deployment arrive here, as ``builtin_robots``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from stairgrasp import protocol as p

from ..recorder import Recorder
from .config import NodeConfig

__all__ = ["BuildContext", "BuiltinRobots", "no_builtin_robots"]

# robot name -> its wire description, or None when this deployment has no such robot built in
BuiltinRobots = Callable[[str], "p.RobotDescription | None"]


def no_builtin_robots(robot: str) -> p.RobotDescription | None:
    """A deployment with no robot descriptions of its own: every robot must come from a live adapter."""
    return None


@dataclass(frozen=True)
class BuildContext:
    """The session a service serves on, its instance name, this process's node config and recorder, and the
    robot descriptions this deployment carries (used when a robot's adapter is not live, e.g. a client's
    own cloud; ``stairgrasp.services.robots.RobotCache`` asks the live adapter first)."""

    session: Any
    instance: str
    node: NodeConfig
    recorder: Recorder
    builtin_robots: BuiltinRobots = no_builtin_robots
