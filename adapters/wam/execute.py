"""A planned grasp executed through the WAM driver: the grasp contract (docs/architecture.md) on the real arm.

``execute_grasp`` takes the planner's waypoints as an adapter's ``execute`` verb receives them (arm columns, their
times, the indices where the approach starts and the hand closes) and runs them on a running ``ControlLoop``:

1. the pre-shape: with ``open_hand`` the hand opens fully (``O``); without, it stays as it is (a caller that put
   it at the plan's pre-shape). Moving the fingers to the plan's opening needs the hand's position command
   (``M`` to ``DP``), which is not built (nor simulated by the puck bus): fully open fingers reach out flat and
   can strike what a partly closed pre-shape clears. The spread goes to the plan's (``DP`` then ``M`` on the
   spread puck) with the fingers' opening, before the transit or, when the plan pre-shapes at its waypoint
   ``preshape_at`` (the planner does so at the pre-grasp when the hand cannot take the preshape at the start:
   at the WAM's home a spread finger strikes the upper arm), once the arm is there; a spread outside [0, pi]
   is refused before any motion, ``WamError("invalid")``;
2. transit: the waypoints up to ``approach_at``, tracked by the loop's PD with gravity compensated;
3. the approach: the waypoints from ``approach_at`` to ``close_at`` as a guarded move (the loop holds where the
   arm is when the PD effort passes ``guard_torque``: the palm met something);
4. the hand closes (``C``) for ``close_s``;
5. the lift: the rest of the waypoints, then ``hold_s`` of holding.

What the arm reports (``GraspRun``): whether each stage ran, whether the approach stopped at contact, and the
finger pucks' positions after the hold (a finger stopped short of closed is on something); whether the object is
held is the caller's judgement (the simulated bus's world knows; a real cell needs a camera or the fingers).
A fault of the loop (a silent puck, bus-off, limits) ends the run with that ``WamError``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .control import ControlLoop
from .driver import WamDriver, WamError

__all__ = ["GraspRun", "execute_grasp"]

START_TOLERANCE = 0.05  # [rad] the plan must start where the arm is
FINGERS = (11, 12, 13)  # the finger pucks (14 is the spread's)
LEAD = 0.05  # [s] each piece of the plan starts this long after it is given (from the loop's setpoint)


@dataclass
class GraspRun:
    """What an executed grasp did: the stages reached, the approach's contact stop and the fingers' counts."""

    stages: list[str] = field(default_factory=list)
    stopped_at_contact: bool = False
    finger_counts: tuple[int, ...] = ()


def _wait(loop: ControlLoop, seconds: float | None = None, timeout: float = 120.0) -> None:
    """Until the trajectory is done (``seconds`` None) or ``seconds`` of the loop's own time passed (its cycles:
    on the lockstep simulated bus, simulated time, so a slow machine waits as long in the world); raises the
    loop's fault. ``timeout`` [s of wall time] bounds either."""
    t0, start = time.monotonic(), loop.loop_time
    while loop.running:
        if seconds is None and loop.trajectory_done or seconds is not None and loop.loop_time - start >= seconds:
            break
        if time.monotonic() - t0 > timeout:
            raise WamError("deadline", f"the loop did not get through {seconds or 'the trajectory'} within "
                           f"{timeout} s")
        time.sleep(0.005)
    if loop.fault is not None:
        raise loop.fault
    if not loop.running:
        raise WamError("not_running", "the control loop stopped")


def execute_grasp(loop: ControlLoop, driver: WamDriver, times: np.ndarray, q_arm: np.ndarray, approach_at: int,
                  close_at: int, spread: float = 0.0, guard_torque: float = 12.0, close_s: float = 1.5,
                  hold_s: float = 2.0, open_s: float = 1.0, open_hand: bool = True,
                  preshape_at: int = 0) -> GraspRun:
    """Run the planned grasp (module docstring). ``times`` (N,) [s], ``q_arm`` (N, 7) [rad]; ``spread`` [rad] the
    plan's BarrettHand spread; ``preshape_at`` the waypoint (0 .. ``approach_at``) where the hand takes it.
    Raises ``WamError`` (``invalid`` before any motion for a malformed plan or a spread outside [0, pi]; the
    loop's fault during it)."""
    t = np.asarray(times, dtype=np.float64)
    q = np.asarray(q_arm, dtype=np.float64)
    if t.ndim != 1 or q.shape != (len(t), 7) or len(t) < 2 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise WamError("invalid", f"the plan must be (N >= 2,) times and (N, 7) finite joints, got {t.shape}, "
                       f"{q.shape}")
    if np.any(np.diff(t) <= 0) or not 0 <= preshape_at <= approach_at <= close_at < len(t):
        raise WamError("invalid", "times must increase and 0 <= preshape_at <= approach_at <= close_at < N")
    if not (np.isfinite(spread) and 0.0 <= spread <= np.pi):
        raise WamError("invalid", f"spread must be in [0, pi] rad, got {spread}")
    if np.max(np.abs(q[0] - loop.q)) > START_TOLERANCE:
        raise WamError("invalid", f"the plan starts {np.max(np.abs(q[0] - loop.q)):.3f} rad from the arm's state")
    run = GraspRun()

    def follow(a: int, b: int, guard: float | None = None) -> None:
        if b > a:  # each piece starts LEAD s from now, from the loop's setpoint (the loop adds that row)
            loop.follow(t[a:b + 1] - t[a] + LEAD, q[a:b + 1], guard_torque=guard)
            _wait(loop)

    follow(0, preshape_at)  # to where the plan pre-shapes (nothing when it does so at the start)
    if open_hand:
        driver.move_spread(spread)
        driver.hand_command("O", pucks=FINGERS)
        _wait(loop, open_s)
        run.stages.append("open")
    follow(preshape_at, approach_at)
    run.stages.append("transit")
    follow(approach_at, close_at, guard_torque)
    run.stages.append("approach")
    run.stopped_at_contact = bool(loop.guard_tripped)
    driver.hand_command("C", pucks=FINGERS)  # the fingers only: C on the spread puck turns the spread to 180 deg
    _wait(loop, close_s)
    run.stages.append("close")
    if close_at + 1 < len(t):  # the lift from where the arm is: short of the close pose if the guard stopped it
        lift = q[close_at:] + (loop.q - q[close_at])
        loop.follow(t[close_at:] - t[close_at] + LEAD, lift)
        _wait(loop)
    _wait(loop, hold_s)
    run.stages.append("lift")
    run.finger_counts = tuple(int(driver.get(n, "P")) for n in (11, 12, 13))
    return run
