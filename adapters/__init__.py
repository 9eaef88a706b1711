"""stairgrasp adapters: one subpackage per robot (layer 3 of 4: protocol <- services <- adapters).

An adapter implements the contracts of ``stairgrasp.services.robot_model`` (its ``RobotEntry`` with a hand
model and one MJCF for MuJoCo and pinocchio/coal) and serves the ``adapter`` verbs (capture, state, execute,
describe, reset) with the shared runtime. ``registry.py`` finds a robot's entry by name. ``stair2/`` is the
MuJoCo-simulated STAIR 2 (WAM + BarrettHand, ToF camera, scenes, trials). Nothing here imports ``clients``.
"""
