"""General inverse kinematics: palm position + approach direction by damped least squares.

The task has 5 constraints: the palm site's origin at a point (3) and its z axis (out) along a direction (2);
the roll about out is left free (the wrist roll is set afterwards, seed 000 section 4.1). With no direction
(``target_out=None``) only the position is constrained (the naive search: IK picks the orientation).

Each iteration takes the palm frame Jacobian from pinocchio (``LOCAL_WORLD_ALIGNED``), projects its angular
rows onto the plane normal to out (removing the free roll), and takes a Levenberg-Marquardt step
``dq = J^T (J J^T + lambda I)^-1 e`` with ``lambda = damping + error_damping |e|^2`` (after Sugihara 2011),
clamped to the joint limits (a joint at a limit that the step pushes outward is frozen for that step). Several
seeds (the given ones, then uniform random ones from a seeded RNG) give several distinct solutions where the
arm's redundancy allows. Works for any arm with >= 5 joints (a 5-joint arm reaches a point and a direction
only in part of its workspace).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model.errors import RobotModelError
from stairgrasp.services.robot_model.model import RobotModel
from stairgrasp.services.validation import require_at_least, require_non_negative, require_positive

__all__ = ["IKConfig", "solve_ik", "solve_ik_batch"]


@dataclass(frozen=True)
class IKConfig:
    """IK settings.

    Attributes:
        position_tolerance: palm position error accepted [m] (~1 mm).
        angle_tolerance: angle between out and the target direction accepted [rad] (~1 deg).
        max_iterations: iterations per seed.
        damping: base Levenberg-Marquardt damping [m^2].
        error_damping: damping added per squared task error (Sugihara's E_k = |e|^2 / 2 at 0.5).
        rotation_weight: metres of task error per radian of direction error.
        max_step: largest joint step per iteration (2-norm) [rad].
        n_random_seeds: random seeds tried after the given ones.
        max_solutions: stop after this many distinct solutions.
        distinct_distance: two solutions are distinct when their joint-space distance exceeds this [rad].
        stall_window, stall_ratio: give a seed up when the error has not fallen below ``stall_ratio`` times its
            value ``stall_window`` iterations earlier.
        rng_seed: seed of the random-seed generator.
    """

    position_tolerance: float = 1e-3
    angle_tolerance: float = float(np.deg2rad(1.0))
    max_iterations: int = 40
    damping: float = 1e-4
    error_damping: float = 0.1
    rotation_weight: float = 0.1
    max_step: float = 0.5
    n_random_seeds: int = 6
    max_solutions: int = 4
    distinct_distance: float = 0.3
    stall_window: int = 8
    stall_ratio: float = 0.9
    rng_seed: int = 0

    def __post_init__(self) -> None:
        require_positive(self, ("position_tolerance", "angle_tolerance", "damping", "error_damping",
                                "rotation_weight", "max_step", "distinct_distance", "stall_ratio"), RobotModelError)
        require_at_least(self, ("max_iterations", "max_solutions", "stall_window"), 1, RobotModelError)
        require_non_negative(self, ("n_random_seeds",), RobotModelError)


def _direction_errors(Z: np.ndarray, O: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vectors (K, 3) turning each z onto its out, and the angles (K,) between them [rad]."""
    C = np.cross(Z, O)
    s = np.sqrt(np.einsum("ki,ki->k", C, C))
    angle = np.arctan2(s, np.einsum("ki,ki->k", Z, O))
    W = C * (angle / np.maximum(s, 1e-12))[:, None]
    flipped = (s <= 1e-9) & (angle > 1.0)  # out opposite z: turn about any axis normal to z
    if flipped.any():
        for k in np.flatnonzero(flipped):
            perp = np.cross(Z[k], np.eye(3)[int(np.argmin(np.abs(Z[k])))])
            W[k] = perp / np.linalg.norm(perp) * angle[k]
    return W, angle


def solve_ik_batch(
    model: RobotModel,
    target_positions: np.ndarray,
    target_outs: np.ndarray | None,
    q_seeds: np.ndarray,
    config: IKConfig = IKConfig(),
    free: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One damped-least-squares run per row, all rows stepped together (the linear algebra is batched; the
    Jacobians come from pinocchio one configuration at a time).

    Args:
        target_positions: (B, 3) palm points [m]. target_outs: (B, 3) unit directions, or None (position only).
        q_seeds: (B, n_arm) starting configurations [rad].
        free: (n_arm,) bool, joints the solver may move (default all); the others keep their seed value.

    Returns:
        q (B, n_arm) [rad] and converged (B,) bool; rows that did not converge hold their last iterate.
    """
    m, d, fid = model.ik_model, model.ik_data, model.ik_palm_frame_id
    lo, hi, n = model.arm_lower, model.arm_upper, model.n_arm
    P_t = np.asarray(target_positions, dtype=np.float64).reshape(-1, 3)
    B = P_t.shape[0]
    O_t = None if target_outs is None else np.asarray(target_outs, dtype=np.float64).reshape(B, 3)
    q = np.clip(np.asarray(q_seeds, dtype=np.float64).reshape(B, n), lo, hi)
    mask = np.ones(n) if free is None else np.asarray(free, dtype=np.float64)
    rows = 3 if O_t is None else 6
    eye = np.eye(rows)
    active = np.ones(B, dtype=bool)
    converged = np.zeros(B, dtype=bool)
    history = np.full((config.max_iterations, B), np.inf)
    w_rot, tol_p2 = config.rotation_weight, config.position_tolerance**2
    for it in range(config.max_iterations):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        K = idx.size
        J6 = np.empty((K, 6, n))
        P = np.empty((K, 3))
        Z = np.empty((K, 3))
        for k, b in enumerate(idx):
            J6[k] = pin.computeFrameJacobian(m, d, q[b], fid, pin.LOCAL_WORLD_ALIGNED)
            M = d.oMf[fid]
            P[k] = M.translation
            Z[k] = M.rotation[:, 2]
        E = np.empty((K, rows))
        E[:, :3] = P_t[idx] - P
        done = np.einsum("ki,ki->k", E[:, :3], E[:, :3]) < tol_p2
        J = np.empty((K, rows, n))
        J[:, :3] = J6[:, :3]
        if O_t is not None:
            W, angle = _direction_errors(Z, O_t[idx])
            done &= angle < config.angle_tolerance
            Jw = J6[:, 3:]
            J[:, 3:] = w_rot * (Jw - Z[:, :, None] * np.einsum("ki,kij->kj", Z, Jw)[:, None, :])
            E[:, 3:] = w_rot * W
        converged[idx[done]] = True
        active[idx[done]] = False
        err2 = np.einsum("ki,ki->k", E, E)
        history[it, idx] = err2
        if it >= config.stall_window:
            stalled = ~done & (err2 > config.stall_ratio**2 * history[it - config.stall_window, idx])
            active[idx[stalled]] = False
        step = active[idx]
        if not step.any():
            continue
        idx, J, E, err2 = idx[step], J[step] * mask, E[step], err2[step]
        damping = (config.damping + config.error_damping * err2)[:, None, None] * eye
        Jt = np.swapaxes(J, 1, 2)
        dq = (Jt @ np.linalg.solve(J @ Jt + damping, E[:, :, None]))[:, :, 0]
        # active set: a joint at a limit that the step pushes outward is frozen for this step
        qi = q[idx]
        blocked = ((qi <= lo + 1e-9) & (dq < 0)) | ((qi >= hi - 1e-9) & (dq > 0))
        if blocked.any():
            J = J * ~blocked[:, None, :]
            Jt = np.swapaxes(J, 1, 2)
            dq = (Jt @ np.linalg.solve(J @ Jt + damping, E[:, :, None]))[:, :, 0]
        norms = np.sqrt(np.einsum("ki,ki->k", dq, dq))
        dq *= np.minimum(1.0, config.max_step / np.maximum(norms, 1e-12))[:, None]
        q[idx] = np.clip(qi + dq, lo, hi)
    return q, converged


def solve_ik(
    model: RobotModel,
    target_position: np.ndarray,
    target_out: np.ndarray | None = None,
    q_seeds: np.ndarray | None = None,
    config: IKConfig = IKConfig(),
    locked: dict[int, float] | None = None,
) -> list[np.ndarray]:
    """Arm configurations putting the palm at a point with out along a direction.

    Args:
        model: the robot (its IK data is used: one call at a time per model, see ``RobotModel.clone``).
        target_position: (3,) world point for the palm site's origin [m].
        target_out: (3,) world direction for the palm's z axis (normalised here), or None for position only.
        q_seeds: (S, n_arm) or (n_arm,) starting configurations [rad], tried first; then
            ``config.n_random_seeds`` uniform random ones inside the limits.
        config: tolerances, iterations, seeds.
        locked: q_arm index -> value [rad] of joints held fixed (e.g. the wrist roll).

    Returns:
        Up to ``config.max_solutions`` distinct q_arm (n_arm,) solutions inside the limits, in the order found;
        an empty list when none converged (never None).
    """
    p = np.asarray(target_position, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise RobotModelError(f"target_position must be a finite (3,) point, got {p!r}")
    out = None
    if target_out is not None:
        out = np.asarray(target_out, dtype=np.float64)
        n = float(np.linalg.norm(out)) if out.shape == (3,) else 0.0
        if not (np.isfinite(n) and n > 1e-9):
            raise RobotModelError(f"target_out must be a non-zero finite (3,) direction, got {target_out!r}")
        out = out / n
    free = np.ones(model.n_arm, dtype=bool)
    fixed = np.zeros(model.n_arm)
    for k, v in (locked or {}).items():
        if not 0 <= k < model.n_arm:
            raise RobotModelError(f"locked joint index {k} is outside 0..{model.n_arm - 1}")
        if not model.arm_lower[k] <= v <= model.arm_upper[k]:
            raise RobotModelError(f"locked value {v} of joint {k} is outside its limits "
                                  f"[{model.arm_lower[k]}, {model.arm_upper[k]}]")
        free[k], fixed[k] = False, v
    if float(np.linalg.norm(p - model.p_world_first_joint)) > model.reach:
        return []
    seeds = np.empty((0, model.n_arm)) if q_seeds is None else np.atleast_2d(np.asarray(q_seeds, dtype=np.float64))
    if seeds.shape[1] != model.n_arm:
        raise RobotModelError(f"q_seeds need {model.n_arm} columns, got shape {seeds.shape}")
    stages = [seeds]  # the given seeds first; random ones only when those give too few solutions
    if config.n_random_seeds:
        rng = np.random.default_rng(config.rng_seed)
        stages.append(rng.uniform(model.arm_lower, model.arm_upper, (config.n_random_seeds, model.n_arm)))
    solutions: list[np.ndarray] = []
    for stage in stages:
        if stage.shape[0] == 0 or len(solutions) >= config.max_solutions:
            continue
        stage = np.where(free, stage, fixed)
        B = stage.shape[0]
        q, ok = solve_ik_batch(model, np.tile(p, (B, 1)), None if out is None else np.tile(out, (B, 1)), stage,
                               config, free)
        for k in np.flatnonzero(ok):
            if len(solutions) < config.max_solutions and all(
                    np.linalg.norm(q[k] - s) > config.distinct_distance for s in solutions):
                sol = q[k].copy()
                sol.setflags(write=False)
                solutions.append(sol)
    return solutions
