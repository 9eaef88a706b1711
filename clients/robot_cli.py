"""``stairgrasp robot list | fk ROBOT --q Q1,...,Qn [--frame flange|palm] [--json] | describe ROBOT``.

The lead hooks ``add_parser(subparsers)`` into the ``stairgrasp`` command line; each ``cmd_*`` takes the
parsed namespace and returns the exit code (0 ok, 2 bad input). FK is pinocchio on the robot's MJCF, reported
in the arm's base frame (``RobotEntry.base_body``; the DH base frame for the WAM).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from stairgrasp.adapters.registry import RobotRegistryError, get_robot, list_robots
from stairgrasp.services.robot_model.entry import RobotEntry

__all__ = ["RobotCliError", "add_parser", "cmd_describe", "cmd_fk", "cmd_list", "forward_kinematics", "parse_q"]

EXIT_OK, EXIT_USAGE = 0, 2


class RobotCliError(ValueError):
    """A command-line argument is malformed or out of range."""


def _load_model(robot: RobotEntry):
    import pinocchio as pin  # heavy: only when a command needs it

    model = pin.buildModelFromMJCF(str(robot.mjcf_path))
    return pin, model


def parse_q(text: str, robot: RobotEntry) -> np.ndarray:
    """Parse ``"q1,...,qn"`` [rad] for the arm joints; checks count, finiteness and the MJCF joint limits."""
    try:
        q = np.array([float(v) for v in text.split(",")], dtype=float)
    except ValueError as e:
        raise RobotCliError(f"--q must be comma-separated numbers, got {text!r}") from e
    n = len(robot.arm_joints)
    if q.shape != (n,):
        raise RobotCliError(f"--q needs {n} values for {robot.name} ({', '.join(robot.arm_joints)}), got {q.size}")
    if not np.all(np.isfinite(q)):
        raise RobotCliError(f"--q values must be finite, got {text!r}")
    _, model = _load_model(robot)
    for k, (name, value) in enumerate(zip(robot.arm_joints, q)):
        jid = model.getJointId(name)
        lo, hi = model.lowerPositionLimit[model.idx_qs[jid]], model.upperPositionLimit[model.idx_qs[jid]]
        if not lo <= value <= hi:
            raise RobotCliError(f"q[{k}] = {value} for joint {name} is outside its limits [{lo}, {hi}] rad")
    return q


def forward_kinematics(robot: RobotEntry, q_arm: np.ndarray, frame: str) -> np.ndarray:
    """``T_base_frame`` (4, 4) for the arm at ``q_arm`` [rad] (hand joints at 0), frame a site or body name."""
    pin, model = _load_model(robot)
    if not model.existFrame(frame):
        raise RobotCliError(f"{robot.name} has no frame {frame!r}")
    q = pin.neutral(model)
    for name, value in zip(robot.arm_joints, q_arm):
        q[model.idx_qs[model.getJointId(name)]] = value
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    T_world_base = data.oMf[model.getFrameId(robot.base_body)].homogeneous
    T_world_frame = data.oMf[model.getFrameId(frame)].homogeneous
    return np.linalg.solve(T_world_base, T_world_frame)


def _robot_or_error(name: str) -> RobotEntry:
    try:
        return get_robot(name)
    except RobotRegistryError as e:
        raise RobotCliError(str(e)) from e


def cmd_list(args: argparse.Namespace) -> int:
    """Print the registered robots, one a line (or a JSON list with ``--json``)."""
    names = list_robots()
    if getattr(args, "json", False):
        print(json.dumps({"robots": list(names)}))
    else:
        for name in names:
            print(name)
    return EXIT_OK


def cmd_fk(args: argparse.Namespace) -> int:
    """Print the flange or palm pose in the base frame; ``--json`` prints ``{robot, frame, T_base_frame}``."""
    try:
        robot = _robot_or_error(args.robot)
        frame = robot.hand.flange_site if args.frame == "flange" else robot.hand.palm_site
        q = parse_q(args.q, robot)
        T = forward_kinematics(robot, q, frame)
    except RobotCliError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    if args.json:
        print(json.dumps({"robot": robot.name, "frame": args.frame, "T_base_frame": T.tolist()}))
    else:
        print(f"{robot.name} {args.frame} in the base frame:")
        print(np.array2string(T, precision=6, suppress_small=True))
    return EXIT_OK


def cmd_describe(args: argparse.Namespace) -> int:
    """Print a robot's entry: joints, home, limits, hand model, MJCF path (``--json`` for machine reading)."""
    try:
        robot = _robot_or_error(args.robot)
    except RobotCliError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    pin, model = _load_model(robot)
    limits = {}
    for name in robot.joint_names:
        i = model.idx_qs[model.getJointId(name)]
        limits[name] = [float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])]
    info = {
        "robot": robot.name,
        "description": robot.description,
        "mjcf_path": str(robot.mjcf_path),
        "arm_joints": list(robot.arm_joints),
        "home_q": list(robot.home_q),
        "velocity_limits": list(robot.velocity_limits),
        "acceleration_limits": list(robot.acceleration_limits),
        "joint_limits": limits,
        "hand": robot.hand.to_dict(),
    }
    if getattr(args, "json", False):
        print(json.dumps(info))
    else:
        print(f"{robot.name}: {robot.description}")
        print(f"  MJCF: {robot.mjcf_path}")
        for k, name in enumerate(robot.arm_joints):
            lo, hi = limits[name]
            print(
                f"  {name}: [{lo:+.3f}, {hi:+.3f}] rad  home {robot.home_q[k]:+.3f}  "
                f"v {robot.velocity_limits[k]:.2f} rad/s  a {robot.acceleration_limits[k]:.2f} rad/s^2"
            )
        h = robot.hand
        print(f"  hand {h.name}: joints {', '.join(h.joint_names)}")
        print(f"    spreads {', '.join(f'{n}={math.degrees(v):.0f} deg' for n, v in h.spreads)}")
        print(
            f"    fingertip extension {h.fingertip_extension_open:.4f} m open, "
            f"{h.fingertip_extension_closed:.4f} m closed"
        )
    return EXIT_OK


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``robot list | fk | describe`` under an existing ``add_subparsers()`` object."""
    robot = subparsers.add_parser("robot", help="robot descriptions: list, forward kinematics, describe")
    sub = robot.add_subparsers(dest="robot_command", required=True)
    p = sub.add_parser("list", help="registered robots")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("fk", help="flange/palm pose in the base frame for arm joint angles")
    p.add_argument("robot")
    p.add_argument("--q", required=True, help="arm joint angles [rad], comma-separated")
    p.add_argument("--frame", choices=("flange", "palm"), default="flange")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fk)
    p = sub.add_parser("describe", help="joints, limits and hand model of a robot")
    p.add_argument("robot")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_describe)
    return robot


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="stairgrasp")
    add_parser(_parser.add_subparsers(dest="command", required=True))
    _args = _parser.parse_args()
    sys.exit(_args.func(_args))
