"""Robot descriptions for the services: fetched from the robot's adapter, or built in, and turned into models.

Services are robot-agnostic: they learn a robot from its ``RobotDescription`` (the adapter's ``describe``
verb; for robots whose adapter is not running, the descriptions the deployment built in and handed to the
service at build time, ``BuildContext.builtin_robots``, so that a client-supplied cloud works without an
adapter). Models are cached by the description's hash; each worker thread gets its own
copy of the pinocchio/coal data (``RobotModel.clone``), which is not thread-safe.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from stairgrasp import protocol as p
from stairgrasp.services.robot_model.entry import RobotEntry
from stairgrasp.services.robot_model.hand import HandModel

if TYPE_CHECKING:  # for the annotations only
    from stairgrasp.services.robot_model import RobotModel
    from stairgrasp.services.runtime import Caller

__all__ = ["describe_entry", "LoadedRobot", "RobotCache", "description_hash"]

log = logging.getLogger(__name__)


def description_hash(mjcf: str, hand: dict, arm_joints: list[str], home_q: list[float],
                     velocity_limits: list[float], acceleration_limits: list[float],
                     ready_q: list[float] | None = None) -> str:
    blob = json.dumps({"mjcf": mjcf, "hand": hand, "arm_joints": arm_joints, "home_q": home_q,
                       "velocity_limits": velocity_limits, "acceleration_limits": acceleration_limits,
                       "ready_q": list(ready_q or [])},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def describe_entry(entry: RobotEntry) -> p.RobotDescription:
    """The wire description of a robot entry (an adapter's ``RobotEntry``)."""
    mjcf = entry.mjcf_path.read_text()
    hand = entry.hand.to_dict()
    fields = dict(arm_joints=list(entry.arm_joints), home_q=[float(x) for x in entry.home_q],
                  velocity_limits=[float(x) for x in entry.velocity_limits],
                  acceleration_limits=[float(x) for x in entry.acceleration_limits],
                  ready_q=[float(x) for x in entry.ready_q])
    return p.RobotDescription(robot=entry.name, mjcf=mjcf, hand=p.HandSpec.model_validate_json(json.dumps(hand)),
                              hash=description_hash(mjcf, hand, **fields), **fields)


@dataclass(frozen=True)
class LoadedRobot:
    description: p.RobotDescription
    hand: HandModel
    model: RobotModel  # this thread's copy


class RobotCache:
    """Robot name -> loaded model, per thread; descriptions come from adapters when they are live."""

    def __init__(self, caller: Caller | None = None,
                 builtin: Callable[[str], p.RobotDescription | None] | None = None) -> None:
        self.caller = caller  # None: built-in descriptions only
        self.builtin = builtin or (lambda robot: None)
        self._descriptions: dict[str, p.RobotDescription] = {}
        self._models: dict[str, RobotModel] = {}  # hash -> the master model
        self._lock = threading.Lock()
        self._local = threading.local()

    def description(self, robot: str, timeout: float = 5.0) -> p.RobotDescription:
        with self._lock:
            cached = self._descriptions.get(robot)
        if cached is not None:
            return cached
        desc: p.RobotDescription | None = None
        if self.caller is not None and self.caller.is_live("adapter", robot):
            desc = self.caller.call("adapter", "describe", p.DescribeRequest(), instance=robot, timeout=timeout,
                                    expect=p.RobotDescription)
        if desc is None:
            desc = self.builtin(robot)
        if desc is None:
            raise p.ProtocolError(p.ErrorCode.UNKNOWN_ROBOT, f"no adapter serves robot {robot!r} and it is not "
                                  "built in")
        with self._lock:
            self._descriptions[robot] = desc
        return desc

    def get(self, robot: str) -> LoadedRobot:
        from stairgrasp.services.robot_model import RobotModel

        desc = self.description(robot)
        per_thread: dict[str, LoadedRobot] = getattr(self._local, "robots", None) or {}
        self._local.robots = per_thread
        loaded = per_thread.get(desc.hash)
        if loaded is not None:
            return loaded
        hand = HandModel.from_dict(desc.hand.model_dump())
        with self._lock:
            master = self._models.get(desc.hash)
            if master is None:
                master = RobotModel.from_mjcf(desc.mjcf, hand, desc.arm_joints, home_q_arm=desc.ready_q or desc.home_q)
                self._models[desc.hash] = master
        loaded = LoadedRobot(desc, hand, master.clone())
        per_thread[desc.hash] = loaded
        return loaded

    def forget(self, robot: str) -> None:
        """Drop a cached description (an adapter swap: the next call fetches anew)."""
        with self._lock:
            self._descriptions.pop(robot, None)
