"""A planned grasp executed through the WAM driver on the simulated puck bus (real MuJoCo, python-can's virtual
bus, the 500 Hz loop): the plan's stages run, the palm reaches the candidate's close pose, the block is held (up
10 cm after the lift and the hold), a low guard stops the approach at contact, and malformed plans are refused
before any motion."""

from __future__ import annotations

import can
import numpy as np
import pytest

from stairgrasp.adapters.stair2.robot import STAIR2
from stairgrasp.adapters.stair2.world import SimWorld
from stairgrasp.adapters.wam.control import ControlLoop
from stairgrasp.adapters.wam.driver import WamDriver, WamError
from stairgrasp.adapters.wam.execute import execute_grasp
from stairgrasp.adapters.wam.puck_bus import SimulatedPuckBus
from stairgrasp.clients.simloop import as_grasp, stair2_robot, stratified_order, try_candidates, world_candidates
from stairgrasp.services.planning import PlanningConfig
from stairgrasp.services.planning.approach import cartesian_chain
from stairgrasp.services.planning.timing import time_parameterise


@pytest.fixture(scope="module")
def plan():
    """A power-grasp candidate of the table_box scene that holds in a fast trial, 0.3 rad inside every joint
    limit, and its plan: the approach chain from the pre-grasp and the 15 cm lift, timed at half the limits."""
    robot = stair2_robot()
    model = robot.model
    with SimWorld.from_scene("table_box", seed=0) as world:
        world.reset(seed=0)
        _, cands = world_candidates(world, robot, "full")
        lo, hi = model.model.lowerPositionLimit[:7], model.model.upperPositionLimit[:7]
        ok = [c for c in cands if c.spread == "power" and np.all(c.q_arm - lo > 0.3) and np.all(hi - c.q_arm > 0.3)]
        order = stratified_order(np.array([c.point_index for c in ok]), np.random.default_rng(0))
        chosen = next(ok[order[k]] for k, r in try_candidates(world, 0, [ok[j] for j in order[:30]]) if r.held)
    g = as_grasp(chosen)
    cfg = PlanningConfig()
    lift = cartesian_chain(model, g.q_arm, np.array([0.0, 0.0, 1.0]), cfg.lift_height, cfg.approach_step,
                           cfg.max_ik_jump)
    P, T, idx = time_parameterise(np.vstack([g.approach, lift[1:]]), 0.5 * np.array(STAIR2.velocity_limits),
                                  0.5 * np.array(STAIR2.acceleration_limits), 0.01)
    return chosen, g, P, T, int(idx[len(g.approach) - 1])


def _rig(chosen, g, channel, start=None):
    """The world with the arm at ``start`` (default: the pre-grasp), set before the bus's thread steps it: MuJoCo's
    data must not be written from here while that thread runs ``mj_step`` (a crash, not an error)."""
    world = SimWorld.from_scene("table_box", seed=0)
    world.reset(seed=0)
    world.set_arm(g.approach[0] if start is None else start)
    world.set_hand(np.asarray(chosen.q_hand))  # the pre-shape (the hand's M command is not built)
    sim = SimulatedPuckBus(world, channel).start()
    host = can.Bus(interface="virtual", channel=channel)
    driver = WamDriver(host, timeout=0.3)
    driver.wake()
    loop = ControlLoop(driver, deadline_tolerance=float("inf"))  # lockstep bus: lateness does not move it
    loop.start()
    return world, sim, host, driver, loop


def _close(world, sim, host, loop):
    loop.stop()
    host.shutdown()
    sim.stop()
    world.close()


def test_the_plan_runs_and_the_palm_reaches_the_close_pose(plan) -> None:
    chosen, g, P, T, close_at = plan
    world, sim, host, driver, loop = _rig(chosen, g, "wam-exec-1")
    try:
        poses = []
        orig = driver.hand_command

        def at_close(name, *a, **k):
            if name == "C":
                poses.append(world.data.site("palm").xpos.copy())
            return orig(name, *a, **k)

        driver.hand_command = at_close
        z0 = world.object_positions()[0, 2]
        run = execute_grasp(loop, driver, T, P, 0, close_at, guard_torque=30.0, open_hand=False)
        assert run.stages == ["transit", "approach", "close", "lift"] and not run.stopped_at_contact
        assert np.linalg.norm(poses[0] - chosen.T_world_palm[:3, 3]) < 0.005  # the grasp contract: this pose
        assert loop.fault is None
        # held: the block is 10 cm or more up after the lift and the 2 s hold, the fingers stopped on it
        assert world.object_positions()[0, 2] - z0 > 0.10
        assert all(c < 0.9 * 195000 for c in run.finger_counts)  # 195000 counts = 140 deg, closed on nothing
    finally:
        _close(world, sim, host, loop)


def test_a_low_guard_stops_the_approach_at_contact(plan) -> None:
    chosen, g, P, T, close_at = plan
    world, sim, host, driver, loop = _rig(chosen, g, "wam-exec-2")
    try:
        run = execute_grasp(loop, driver, T, P, 0, close_at, guard_torque=12.0, open_hand=False)
        assert run.stopped_at_contact and run.stages[-1] == "lift"
    finally:
        _close(world, sim, host, loop)


def test_malformed_plans_are_refused_before_any_motion(plan) -> None:
    chosen, g, P, T, close_at = plan
    world, sim, host, driver, loop = _rig(chosen, g, "wam-exec-3")
    try:
        q0 = loop.q.copy()
        for kwargs, match in (({"spread": 4.0}, "spread"), ({"approach_at": 5, "close_at": 2}, "approach_at"),
                              ({"preshape_at": 3}, "preshape_at")):
            args = {"approach_at": 0, "close_at": close_at, **kwargs}
            with pytest.raises(WamError, match=match):
                execute_grasp(loop, driver, T, P, args.pop("approach_at"), args.pop("close_at"), **args)
        far = P.copy()
        far[:, 0] += 0.3
        with pytest.raises(WamError, match="starts"):
            execute_grasp(loop, driver, T, far, 0, close_at)
        assert np.max(np.abs(loop.q - q0)) < 0.003
    finally:
        _close(world, sim, host, loop)


def test_the_hand_pre_shapes_where_the_plan_does(plan) -> None:
    """A plan that pre-shapes at the end of its transit (``preshape_at``: the planner does so when the hand
    cannot take the preshape at the start) moves the spread and opens the fingers only once the arm is there,
    then approaches, closes and lifts as before."""
    chosen, g, P, T, close_at = plan
    start = g.approach[0] + np.array([0.15, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    W, Tw, _ = time_parameterise(np.vstack((start, g.approach[0])), 0.5 * np.array(STAIR2.velocity_limits),
                                 0.5 * np.array(STAIR2.acceleration_limits), 0.01)
    k = len(W) - 1  # the transit's end: the pre-grasp
    Q, times = np.vstack((W, P[1:])), np.concatenate((Tw, Tw[-1] + T[1:] - T[0]))
    world, sim, host, driver, loop = _rig(chosen, g, "wam-exec-4", start=start)
    try:
        at_spread = []
        orig = driver.move_spread

        def spread(angle):
            at_spread.append(loop.q.copy())
            return orig(angle)

        driver.move_spread = spread
        run = execute_grasp(loop, driver, times, Q, k, k + close_at, guard_torque=30.0, preshape_at=k)
        assert run.stages == ["open", "transit", "approach", "close", "lift"] and loop.fault is None
        assert len(at_spread) == 1 and np.abs(at_spread[0] - g.approach[0]).max() < 0.02  # at the pre-grasp
        assert np.abs(at_spread[0] - start).max() > 0.1  # not at the start
    finally:
        _close(world, sim, host, loop)
