"""Closed-form IK for 7-joint arms with a spherical shoulder and a spherical wrist (the Barrett WAM).

The task is the search's: the palm origin at a point and its z axis (out) along a direction, the roll about
out left free (seed 000 section 4.1). On an arm whose joints 1-3 axes meet in a point S (the shoulder) and
whose joints 5-7 axes meet in a point W (the wrist centre), with the palm origin on the joint 7 axis and out
along it, position and orientation decouple (Singh & Claassens 2010): the wrist centre is ``W = p - L out``,
joint 4 alone sets ``|W - S|``, joints 1-3 turn the upper arm onto ``W - S`` (one free parameter, here q3),
joints 5-6 turn out onto the target, and joint 7 is the free roll. Every step is a Paden-Kahan subproblem in
the product-of-exponentials form of the zero configuration, so the WAM's elbow offsets (a3 = 0.045,
a4 = -0.045 m) need no special case.

The solver works on the numbers of the pinocchio model (axes and points at q = 0) and is used only when the
model has this structure (``SphericalWristIK.from_model`` returns None otherwise: the general
damped-least-squares solver in ``ik.py`` stays for other arms, e.g. a 5-joint Katana). The redundancy is
resolved towards a seed: q3 is held at the seed's value and the nearest (joint-space distance over joints
1-6) of the 2 elbow x 2 shoulder x 2 wrist branches, each angle wrapped by 2 pi into its limits, is taken;
when none is inside the limits, the nearest over a grid of q3 values. Every solution is checked against
pinocchio's forward kinematics (position and direction to 1e-6) before it is returned.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model.errors import RobotModelError
from stairgrasp.services.robot_model.srs_kernel import palm_poses, palm_rows, solve_rows

__all__ = ["chain_axes", "palms_at_targets", "SRSConfig", "SphericalWristIK", "joint_axis"]

log = logging.getLogger(__name__)

_CONCURRENCE_TOL = 1e-9  # [m] axes closer than this to a common point meet in it
_FK_TOL = 1e-6  # [m] and [rad]: a closed-form solution must agree with pinocchio's FK this well


@dataclass(frozen=True)
class SRSConfig:
    """Settings of the closed-form solver.

    Attributes:
        q3_samples: grid points of the redundancy parameter q3 over its range (the seed's q3 is added).
        seed_weights: None (all 1) or (6,) weights of joints 1-6 in the distance to the seed.
    """

    q3_samples: int = 13
    seed_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.q3_samples < 1:
            raise RobotModelError(f"SRSConfig.q3_samples must be >= 1, got {self.q3_samples}")
        if self.seed_weights is not None and (len(self.seed_weights) != 6 or min(self.seed_weights) < 0):
            raise RobotModelError(f"SRSConfig.seed_weights needs 6 values >= 0, got {self.seed_weights}")


def joint_axis(joint: pin.JointModel) -> np.ndarray | None:
    """Unit axis (3,) of a revolute joint in its own frame, None for other joints."""
    name = joint.shortname()
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return np.eye(3)["XYZ".index(name[-1])]
    if name == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=np.float64)
        return axis / np.linalg.norm(axis)
    return None


def _cross(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a (3,) x v (..., 3)."""
    out = np.empty(np.broadcast_shapes(v.shape, (3,)))
    out[..., 0] = a[1] * v[..., 2] - a[2] * v[..., 1]
    out[..., 1] = a[2] * v[..., 0] - a[0] * v[..., 2]
    out[..., 2] = a[0] * v[..., 1] - a[1] * v[..., 0]
    return out


def _rotate(axis: np.ndarray, angle: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (..., 3) rotated about a unit axis (3,) by angles (...) [rad] (Rodrigues, broadcasting)."""
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    return v * c + _cross(axis, v) * s + (v @ axis)[..., None] * axis * (1.0 - c)


def _angle_about(axis: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Angle (...) [rad] of the rotation about a unit axis (3,) taking x (..., 3) to y (..., 3) (subproblem 1)."""
    xp = x - (x @ axis)[..., None] * axis
    yp = y - (y @ axis)[..., None] * axis
    return np.arctan2(np.einsum("...i,...i->...", _cross(axis, xp), yp), np.einsum("...i,...i->...", xp, yp))


def _two_axes(a: np.ndarray, b: np.ndarray, x: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Paden-Kahan subproblem 2: angles t1, t2 with ``Rot(a, t1) Rot(b, t2) x = d`` for unit axes a, b (3,)
    through the origin and vectors x, d (..., 3) of equal length. Returns t1, t2 (..., 2) (the two branches)
    and valid (..., 2) bool."""
    c = float(a @ b)
    ab = np.cross(a, b)
    n2 = float(ab @ ab)
    ad, bx = d @ a, x @ b
    alpha = (ad - c * bx) / (1.0 - c * c)
    beta = (bx - c * ad) / (1.0 - c * c)
    g2 = (np.einsum("...i,...i->...", x, x) - alpha**2 - beta**2 - 2 * alpha * beta * c) / n2
    valid = g2 >= -1e-12
    g = np.sqrt(np.maximum(g2, 0.0))
    gs = np.stack((g, -g), axis=-1)  # (..., 2)
    z = (alpha[..., None, None] * a + beta[..., None, None] * b + gs[..., None] * ab)  # (..., 2, 3)
    t2 = _angle_about(b, x[..., None, :], z)
    t1 = _angle_about(a, z, d[..., None, :])
    return t1, t2, np.stack((valid, valid), axis=-1)


def _closest_point(points: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares common point (3,) of lines (point (L, 3), unit direction (L, 3)) and the largest
    distance [m] of a line from it."""
    A = np.zeros((3, 3))
    rhs = np.zeros(3)
    for o, u in zip(points, axes):
        P = np.eye(3) - np.outer(u, u)
        A += P
        rhs += P @ o
    c = np.linalg.lstsq(A, rhs, rcond=None)[0]
    dist = max(float(np.linalg.norm(np.cross(c - o, u))) for o, u in zip(points, axes))
    return c, dist


def chain_axes(ik_model: pin.Model, n: int) -> tuple[np.ndarray, np.ndarray, pin.Data] | None:
    """The world axes (n, 3) and a point on each (n, 3) of an arm-only model's ``n`` revolute joints at q = 0,
    with the model's data at q = 0 (frames placed); None unless the model is exactly such a chain (each
    joint the child of the one before, each a one-axis revolute joint)."""
    if ik_model.njoints != n + 1 or ik_model.nq != n:
        return None
    data = ik_model.createData()
    pin.framesForwardKinematics(ik_model, data, np.zeros(n))
    axes, origins = [], []
    for j in range(1, n + 1):
        local = joint_axis(ik_model.joints[j])
        if local is None or ik_model.parents[j] != j - 1:
            return None
        M = data.oMi[j]
        axes.append(M.rotation @ local)
        origins.append(M.translation.copy())
    return np.array(axes), np.array(origins), data


class SphericalWristIK:
    """The closed-form solver of one arm (immutable; thread-safe: it holds no pinocchio data).

    Built by ``from_model``; ``solve`` takes batches of targets.
    """

    def __init__(self, ik_model: pin.Model, palm_frame_id: int, axes: np.ndarray, origins: np.ndarray,
                 shoulder: np.ndarray, wrist: np.ndarray, z0: np.ndarray, wrist_to_palm: float,
                 lower: np.ndarray, upper: np.ndarray, config: SRSConfig = SRSConfig()) -> None:
        self._model = ik_model
        self._palm = palm_frame_id
        self.axes, self.origins = axes, origins  # (7, 3) unit axes and points on them at q = 0, world
        self.shoulder, self.wrist = shoulder, wrist  # (3,) S and W at q = 0 [m]
        self.z0 = z0  # (3,) palm z at q = 0
        self.wrist_to_palm = wrist_to_palm  # L [m]: palm = W + L out
        self.lower, self.upper = lower, upper
        self.config = config
        w = np.ones(6) if config.seed_weights is None else np.asarray(config.seed_weights, dtype=np.float64)
        self._weights = w
        # per joint 1-6, the multiples of 2 pi that can bring an angle in (-pi, pi] into the limits
        self._wraps = [np.array([2 * np.pi * k for k in (0, -1, 1, -2, 2)
                                 if lower[j] <= np.pi + 2 * np.pi * k and upper[j] >= -np.pi + 2 * np.pi * k])
                       for j in range(6)]
        self._wrap_table = np.zeros((6, 5))  # the same, padded, for the compiled solve
        for j, offsets in enumerate(self._wraps):
            self._wrap_table[j, :len(offsets)] = offsets
        self._n_wraps = np.array([len(o) for o in self._wraps], dtype=np.int64)
        data = ik_model.createData()
        pin.framesForwardKinematics(ik_model, data, np.zeros(7))
        self.p0 = data.oMf[palm_frame_id].translation.copy()  # (3,) palm origin at q = 0
        self.T0 = data.oMf[palm_frame_id].homogeneous.copy()  # (4, 4) palm pose at q = 0

    @classmethod
    def from_model(cls, ik_model: pin.Model, palm_frame_id: int, lower: np.ndarray, upper: np.ndarray,
                   config: SRSConfig = SRSConfig()) -> "SphericalWristIK | None":
        """The solver when the arm-only pinocchio model (7 revolute joints in chain order) has a spherical
        shoulder, a spherical wrist and the palm on the last axis; None otherwise."""
        chain = chain_axes(ik_model, 7)
        if chain is None:
            return None
        axes, origins, data = chain
        S, ds = _closest_point(origins[:3], axes[:3])
        W, dw = _closest_point(origins[4:], axes[4:])
        if ds > _CONCURRENCE_TOL or dw > _CONCURRENCE_TOL:
            return None
        palm = data.oMf[palm_frame_id]
        z0, p0 = palm.rotation[:, 2].copy(), palm.translation.copy()
        if np.linalg.norm(np.cross(z0, axes[6])) > 1e-9 or np.linalg.norm(np.cross(p0 - W, axes[6])) > 1e-9:
            return None
        if np.linalg.norm(np.cross(axes[0], axes[1])) < 1e-6 or np.linalg.norm(np.cross(axes[4], axes[5])) < 1e-6:
            return None
        L = float((p0 - W) @ z0)
        # the compiled check of each solution (``srs_kernel.palm_rows``, the product of exponentials of these
        # axes) must be pinocchio's forward kinematics: compared here on random configurations
        q_test = np.random.default_rng(0).uniform(-np.pi, np.pi, (32, 7))
        p_poe, z_poe = palm_rows(q_test, axes, origins, p0, z0)
        T_poe = palm_poses(q_test, axes, origins, palm.homogeneous.copy())
        for q, p, z, T in zip(q_test, p_poe, z_poe, T_poe):
            pin.framesForwardKinematics(ik_model, data, q)
            M = data.oMf[palm_frame_id]
            if np.linalg.norm(M.translation - p) > 1e-9 or np.linalg.norm(M.rotation[:, 2] - z) > 1e-9 \
                    or np.abs(M.homogeneous - T).max() > 1e-9:
                log.warning("closed-form IK: the product of exponentials disagrees with pinocchio; not used")
                return None
        log.debug("closed-form IK: shoulder %s, wrist %s, wrist to palm %.4f m", S, W, L)
        return cls(ik_model, palm_frame_id, axes, origins, S, W, z0, L, np.asarray(lower, np.float64),
                   np.asarray(upper, np.float64), config)

    def solve(self, target_positions: np.ndarray, target_outs: np.ndarray,
              q_seeds: np.ndarray, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Solutions near the seeds: q3 held at the seed's value when that reaches the target (the nearest of
        the 8 branches), else the nearest solution over the q3 grid; q7 is the seed's (clipped).

        Args:
            target_positions: (B, 3) palm points [m], world. target_outs: (B, 3) unit out directions.
            q_seeds: (B, 7) [rad].
            compiled: the numba form (``srs_kernel``, default) or the numpy form (``_solve``; the reference,
                the same solutions to rounding).

        Returns:
            q (B, 7) [rad] and ok (B,) bool (False: no solution inside the limits; that row holds the seed).
        """
        P = np.asarray(target_positions, dtype=np.float64).reshape(-1, 3)
        O = np.asarray(target_outs, dtype=np.float64).reshape(-1, 3)
        O = O / np.linalg.norm(O, axis=1, keepdims=True)
        seeds = np.clip(np.asarray(q_seeds, dtype=np.float64).reshape(-1, 7), self.lower, self.upper)
        grid = np.linspace(self.lower[2], self.upper[2], self.config.q3_samples)
        if compiled:
            q, ok = solve_rows(np.ascontiguousarray(P), np.ascontiguousarray(O), np.ascontiguousarray(seeds), grid,
                               np.ascontiguousarray(self.axes, dtype=np.float64), self.origins[3], self.shoulder,
                               self.wrist, self.z0, float(self.wrist_to_palm), self.lower, self.upper,
                               self._wrap_table, self._n_wraps, self._weights)
        else:
            q, ok, reachable = self._solve(P, O, seeds, seeds[:, 2:3])
            retry = np.flatnonzero(~ok & reachable)  # the wrist centre is in reach: try other q3 values
            if retry.size:
                q[retry], ok[retry], _ = self._solve(P[retry], O[retry], seeds[retry],
                                                     np.broadcast_to(grid, (retry.size, grid.size)))
        ok &= self._fk_agrees(q, P, O, ok, compiled)
        q[~ok] = seeds[~ok]
        return q, ok

    def _solve(self, P: np.ndarray, O: np.ndarray, seeds: np.ndarray,
               q3: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The solution nearest each seed over the q3 values (B, G) and the branches: q (B, 7), ok (B,), and
        whether the wrist centre is within the elbow's reach (B,)."""
        B = P.shape[0]
        a, S = self.axes, self.shoulder
        # wrist centre and joint 4 from |W - S| (subproblem 3): A cos q4 + B sin q4 = C
        Wt = P - self.wrist_to_palm * O  # (B, 3)
        dvec = Wt - S
        D2 = np.einsum("bi,bi->b", dvec, dvec)
        u, w, a4 = S - self.origins[3], self.wrist - self.origins[3], a[3]
        au, aw = float(a4 @ u), float(a4 @ w)
        A_ = float(u @ w) - au * aw
        B_ = float(u @ _cross(a4, w))
        C_ = 0.5 * (float(w @ w) + float(u @ u) - D2) - au * aw
        R_ = np.hypot(A_, B_)
        ratio = C_ / max(R_, 1e-12)
        ok4 = np.abs(ratio) <= 1.0 + 1e-12
        phi = np.arctan2(B_, A_)
        delta = np.arccos(np.clip(ratio, -1.0, 1.0))
        q4 = np.stack((phi + delta, phi - delta), axis=1)  # (B, 2)
        q4 = np.arctan2(np.sin(q4), np.cos(q4))  # into (-pi, pi], as the other angles
        W4 = self.origins[3] + _rotate(a4, q4, w)  # (B, 2, 3)
        x = W4 - S
        # joints 1-2 for each q3 (subproblem 2)
        y = _rotate(a[2], q3[:, None, :], x[:, :, None, :])  # (B, 2, G, 3)
        d = np.broadcast_to(dvec[:, None, None, :], y.shape)
        q1, q2, ok12 = _two_axes(a[0], a[1], y, d)  # (B, 2, G, 2)
        # wrist: joints 5-6 turn z0 onto (R1 R2 R3 R4)^T out (subproblem 2)
        v = _rotate(a[0], -q1, O[:, None, None, None, :])
        v = _rotate(a[1], -q2, v)
        v = _rotate(a[2], -q3[:, None, :, None], v)
        v = _rotate(a4, -q4[:, :, None, None], v)  # (B, 2, G, 2, 3)
        q5, q6, ok56 = _two_axes(a[4], a[5], np.broadcast_to(self.z0, v.shape), v)  # (B, 2, G, 2, 2)
        shape = q5.shape
        Q = np.empty(shape + (6,))
        Q[..., 0] = q1[..., None]
        Q[..., 1] = q2[..., None]
        Q[..., 2] = q3[:, None, :, None, None]
        Q[..., 3] = q4[:, :, None, None, None]
        Q[..., 4] = q5
        Q[..., 5] = q6
        valid = ok4[:, None, None, None, None] & ok12[..., None] & ok56
        # wrap each joint by 2 pi into its limits, nearest the seed (only joints whose range needs it)
        s6 = seeds[:, None, None, None, None, :6]
        for j, offsets in enumerate(self._wraps):
            qj = Q[..., j]
            if len(offsets) == 1:
                valid &= (qj >= self.lower[j] - 1e-12) & (qj <= self.upper[j] + 1e-12)
                continue
            cand = qj[..., None] + offsets
            inside = (cand >= self.lower[j] - 1e-12) & (cand <= self.upper[j] + 1e-12)
            gap = np.where(inside, np.abs(cand - s6[..., j:j + 1]), np.inf)
            pick = np.argmin(gap, axis=-1)[..., None]
            Q[..., j] = np.take_along_axis(cand, pick, axis=-1)[..., 0]
            valid &= np.isfinite(np.take_along_axis(gap, pick, axis=-1)[..., 0])
        cost = np.where(valid, np.einsum("...j,j->...", (Q - s6) ** 2, self._weights), np.inf)
        flat = cost.reshape(B, -1)
        best = np.argmin(flat, axis=1)
        ok = np.isfinite(flat[np.arange(B), best])
        q = seeds.copy()
        q[ok, :6] = np.clip(Q.reshape(B, -1, 6)[np.flatnonzero(ok), best[ok]], self.lower[:6], self.upper[:6])
        return q, ok, ok4

    def palm_poses(self, q: np.ndarray) -> np.ndarray:
        """Palm poses (B, 4, 4) at arm configurations q (B, 7): the compiled product of exponentials (checked
        against pinocchio's forward kinematics when the solver is built)."""
        return palm_poses(np.ascontiguousarray(np.asarray(q, dtype=np.float64).reshape(-1, 7)), self.axes,
                          self.origins, self.T0)

    def _fk_agrees(self, q: np.ndarray, P: np.ndarray, O: np.ndarray, ok: np.ndarray,
                   compiled: bool = True) -> np.ndarray:
        """(B,) True where the forward kinematics put the palm at the target to 1e-6 m and 1e-6 rad: the
        compiled product of exponentials (checked against pinocchio's in ``from_model``) or pinocchio's."""
        rows = np.flatnonzero(ok)
        if compiled:
            p, z = palm_rows(np.ascontiguousarray(q[rows]), self.axes, self.origins, self.p0, self.z0)
        else:
            p, z = np.empty((rows.size, 3)), np.empty((rows.size, 3))
            data = self._model.createData()
            for n, b in enumerate(rows):
                pin.framesForwardKinematics(self._model, data, q[b])
                M = data.oMf[self._palm]
                p[n], z[n] = M.translation, M.rotation[:, 2]
        return palms_at_targets(p, z, P, O, rows, q.shape[0], "closed-form IK")


def palms_at_targets(p: np.ndarray, z: np.ndarray, P: np.ndarray, O: np.ndarray, rows: np.ndarray, n: int,
                     solver: str, tol: float = _FK_TOL) -> np.ndarray:
    """(n,) True at ``rows`` whose forward kinematics (palm points p and out axes z, (R, 3) each) put the palm
    at its target (P, O (n, 3) rows) to ``tol`` [m, rad]; a row that does not is logged and dropped."""
    err_p = np.linalg.norm(p - P[rows], axis=1)
    err_a = np.arctan2(np.linalg.norm(np.cross(z, O[rows]), axis=1), np.einsum("ni,ni->n", z, O[rows]))
    agree = (err_p <= tol) & (err_a <= tol)
    for k in np.flatnonzero(~agree):
        log.warning("%s disagrees with FK (%.2e m, %.2e rad): solution dropped", solver, err_p[k], err_a[k])
    good = np.zeros(n, dtype=bool)
    good[rows[agree]] = True
    return good

