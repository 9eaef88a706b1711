"""Robot model: pinocchio kinematics + coal collision built from one MJCF, a general IK, the closed-form IK of
spherical-shoulder / spherical-wrist arms (the WAM), and an exact pre-classification of shapes against octrees
(numpy, and numba kernels: ``compiled`` lists them).

Shared by search and planning. Pure core: numpy in, numpy out; no Zenoh, pydantic or Rerun.
"""

from stairgrasp.services.robot_model.errors import RobotModelError
from stairgrasp.services.robot_model.ik import IKConfig, solve_ik, solve_ik_batch
from stairgrasp.services.robot_model.model import (
    CollisionReport,
    Obstacle,
    RobotModel,
    obstacle_from_points,
    support_plane_points,
)
from stairgrasp.services.robot_model.srs_ik import SphericalWristIK, SRSConfig
from stairgrasp.services.robot_model.voxels import ShapeTable, VoxelGrid

__all__ = [
    "CollisionReport",
    "IKConfig",
    "Obstacle",
    "RobotModel",
    "RobotModelError",
    "SRSConfig",
    "ShapeTable",
    "SphericalWristIK",
    "VoxelGrid",
    "obstacle_from_points",
    "solve_ik",
    "solve_ik_batch",
    "support_plane_points",
]
