"""STAIR 1: a Katana 6M180-like 5-DOF arm with a parallel-plate gripper (robot description and hand model)."""

from stairgrasp.adapters.stair1.robot import MJCF_PATH, PARALLEL_GRIPPER, STAIR1

__all__ = ["MJCF_PATH", "PARALLEL_GRIPPER", "STAIR1"]
