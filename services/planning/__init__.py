"""Grasp motion planning: a kept lazy roadmap (or OMPL RRTConnect) in arm joint space, coal collision checks,
the approach / close / lift chain, shortcutting and time parameterisation (seed 000 section 3.2).

Pure core: numpy in, numpy out; no Zenoh, pydantic or Rerun.
"""

from stairgrasp.services.planning.approach import PoseIKConfig, approach_chain, cartesian_chain, solve_pose_ik
from stairgrasp.services.planning.checker import CollisionChecker, bisection_order
from stairgrasp.services.planning.config import PlannerName, PlanningConfig
from stairgrasp.services.planning.errors import NoPathError, PlanningError
from stairgrasp.services.planning.ompl_planner import plan_rrtconnect
from stairgrasp.services.planning.plan import SEGMENTS, Attempt, GraspPlanner, PlanResult, plan_grasp
from stairgrasp.services.planning.roadmap import Roadmap, RoadmapStats
from stairgrasp.services.planning.scene import PlanningScene, SceneObstacle
from stairgrasp.services.planning.timing import piece_duration, time_parameterise

__all__ = [
    "SEGMENTS",
    "Attempt",
    "CollisionChecker",
    "GraspPlanner",
    "NoPathError",
    "PlanResult",
    "PlannerName",
    "PlanningConfig",
    "PlanningError",
    "PlanningScene",
    "PoseIKConfig",
    "Roadmap",
    "RoadmapStats",
    "SceneObstacle",
    "approach_chain",
    "bisection_order",
    "cartesian_chain",
    "piece_duration",
    "plan_grasp",
    "plan_rrtconnect",
    "solve_pose_ik",
    "time_parameterise",
]
