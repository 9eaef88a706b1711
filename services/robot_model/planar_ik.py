"""Closed-form inverse kinematics of a 5-joint planar-wrist arm (the Katana 6M180 type): palm position and out
direction (5 constraints; the last joint, the roll about out, is free).

The arm, detected from its pinocchio model (``PlanarWristIK.from_model``): joint 1 turns the arm's plane about
its axis a1; joints 2-4 have parallel axes perpendicular to a1 (shoulder, elbow and wrist pitch, the plane's
normal), joint 2's axis meets a1 (the shoulder S); joint 5 turns the palm about its own out axis, which meets
joint 4's axis (the wrist W) and holds the palm site. So the palm's out direction and the wrist lie in the arm's
plane: an out direction with a component along the plane's normal (once joint 1 has put the wrist in the plane)
cannot be taken at all (``reachable``), whatever the joint limits. For the others:

1. the wrist target ``W_t = p - L out`` (L = |palm - W| at q = 0);
2. joint 1 turns the plane's normal n (joint 2's axis) perpendicular to ``W_t - S``: q1 and q1 + pi (the arm
   reaching over its base) -- when ``W_t`` is on a1 it is turned perpendicular to out instead;
3. in the plane, angles from a1 towards ``n x a1``: the elbow's two branches of the two-link triangle
   (shoulder-elbow, elbow-wrist) give q3 and q2; q4 brings the palm's out onto the target's;
4. each angle wrapped by 2 pi into its limits nearest the seed; of the up to four solutions, the one nearest the
   seed; q5 is the seed's (the search sets the roll itself).

Every solution is checked by pinocchio's forward kinematics (1e-6 m, 1e-6 rad) before it is returned.
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model.srs_ik import chain_axes, palms_at_targets

__all__ = ["PlanarWristIK"]

log = logging.getLogger(__name__)

_GEOMETRY_TOL = 1e-9  # [m, rad] the model's axes must be this close to the structure above
_PLANE_TOL = 1e-7  # out directions whose component along the plane's normal is larger cannot be taken
_FK_TOL = 1e-6  # [m, rad] a solution must put the palm this close to its target


class PlanarWristIK:
    """The closed-form solver of one 5-joint planar-wrist arm (immutable, thread-safe: it holds no pinocchio
    data). Built by ``from_model``; ``solve`` takes batches of targets, ``reachable`` tells the out directions the
    arm can take at all."""

    def __init__(self, ik_model: pin.Model, palm_frame_id: int, axes: np.ndarray, origins: np.ndarray,
                 shoulder: np.ndarray, elbow: np.ndarray, wrist: np.ndarray, p0: np.ndarray, z0: np.ndarray,
                 T0: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        self._model = ik_model
        self._palm = palm_frame_id
        self.axes, self.origins = axes, origins  # (5, 3) unit axes and points on them at q = 0, world
        self.shoulder, self.elbow, self.wrist = shoulder, elbow, wrist  # (3,) S, E, W at q = 0 [m]
        self.p0, self.z0, self.T0 = p0, z0, T0  # palm origin, out and pose at q = 0
        self.wrist_to_palm = float(np.linalg.norm(p0 - wrist))
        self.lower, self.upper = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
        a1, n0 = axes[0], axes[1]
        self._fwd0 = np.cross(n0, a1)  # joint 1 at 0: where a1 turns under + rotations about n ("forward")
        l1, l2 = elbow - shoulder, wrist - elbow
        self._len1, self._len2 = float(np.linalg.norm(l1)), float(np.linalg.norm(l2))
        # the zero pose's angles in its plane, from a1 towards forward: the two links and the palm's out
        self._alpha1 = float(np.arctan2(l1 @ self._fwd0, l1 @ a1))
        self._alpha2 = float(np.arctan2(l2 @ self._fwd0, l2 @ a1))
        self._psi_z0 = float(np.arctan2(z0 @ self._fwd0, z0 @ a1))

    @classmethod
    def from_model(cls, ik_model: pin.Model, palm_frame_id: int, lower: np.ndarray,
                   upper: np.ndarray) -> "PlanarWristIK | None":
        """The solver when the arm-only pinocchio model (5 revolute joints in chain order) has the structure of
        the module docstring; None otherwise."""
        chain = chain_axes(ik_model, 5)
        if chain is None:
            return None
        axes, origins, data = chain
        a1, n = axes[0], axes[1]
        if abs(float(a1 @ n)) > _GEOMETRY_TOL:
            return None
        if any(np.linalg.norm(np.cross(n, axes[k])) > _GEOMETRY_TOL for k in (2, 3)):
            return None
        # the points where the pitch axes cross the plane of joint 1's axis (the arm's plane at q = 0)
        def on_plane(k: int) -> np.ndarray:
            return origins[k] - float((origins[k] - origins[0]) @ n) * n

        S, E, W = on_plane(1), on_plane(2), on_plane(3)
        if np.linalg.norm(np.cross(S - origins[0], a1)) > _GEOMETRY_TOL:  # joint 2's axis does not meet a1
            return None
        palm = data.oMf[palm_frame_id]
        z0, p0 = palm.rotation[:, 2].copy(), palm.translation.copy()
        a5 = axes[4]
        if np.linalg.norm(np.cross(z0, a5)) > _GEOMETRY_TOL or abs(float(a5 @ n)) > _GEOMETRY_TOL:
            return None
        if np.linalg.norm(np.cross(p0 - origins[4], a5)) > _GEOMETRY_TOL \
                or np.linalg.norm(np.cross(W - origins[4], a5)) > _GEOMETRY_TOL:  # palm or wrist off joint 5's axis
            return None
        if abs(float((p0 - origins[0]) @ n)) > _GEOMETRY_TOL:
            return None
        solver = cls(ik_model, palm_frame_id, axes, origins, S, E, W, p0, z0, palm.homogeneous.copy(), lower, upper)
        # the solver's own check: random reachable targets from random configurations come back
        q_test = np.random.default_rng(0).uniform(solver.lower, solver.upper, (32, 5))
        T = solver.palm_poses(q_test)
        q, ok = solver.solve(T[:, :3, 3], T[:, :3, 2], q_test)
        if not np.all(ok):
            log.warning("planar-wrist IK: %d of 32 random palm poses not solved; not used", int(np.sum(~ok)))
            return None
        log.debug("planar-wrist IK: shoulder %s, elbow %s, wrist %s, wrist to palm %.4f m", S, E, W,
                  solver.wrist_to_palm)
        return solver

    def _normal(self, q1: np.ndarray) -> np.ndarray:
        """(..., 3) the plane's normal (joint 2's axis) at joint 1 angles q1 (...)."""
        c, s = np.cos(q1)[..., None], np.sin(q1)[..., None]
        return c * self.axes[1] + s * np.cross(self.axes[0], self.axes[1])

    def reachable(self, target_positions: np.ndarray, target_outs: np.ndarray) -> np.ndarray:
        """(B,) True where the out direction (B, 3) lies in the plane joint 1 can turn the arm into for a palm
        at the position (B, 3) [m]: the directions the arm can take at all (reach and limits aside)."""
        P = np.asarray(target_positions, dtype=np.float64).reshape(-1, 3)
        O = np.asarray(target_outs, dtype=np.float64).reshape(-1, 3)
        O = O / np.linalg.norm(O, axis=1, keepdims=True)
        q1 = self._plane_angles(P, O)[:, 0]
        return np.abs(np.einsum("bi,bi->b", O, self._normal(q1))) <= _PLANE_TOL

    def _plane_angles(self, P: np.ndarray, O: np.ndarray) -> np.ndarray:
        """(B, 2) joint 1 angles that put the wrist target in the arm's plane (q1, q1 + pi); from the out
        direction where the wrist target is on joint 1's axis."""
        a1, n0, fwd0 = self.axes[0], self.axes[1], self._fwd0
        v = P - self.wrist_to_palm * O - self.shoulder
        v = v - np.einsum("bi,i->b", v, a1)[:, None] * a1  # the part off joint 1's axis
        use_out = np.linalg.norm(v, axis=1) < 1e-9
        v[use_out] = (O - np.einsum("bi,i->b", O, a1)[:, None] * a1)[use_out]
        # n(q1) . v = cos q1 (n0 . v) - sin q1 (fwd0 . v) = 0, with "forward" (n x a1) along v
        q1 = np.arctan2(v @ n0, v @ fwd0)
        return np.stack((q1, q1 + np.pi), axis=1)

    def solve(self, target_positions: np.ndarray, target_outs: np.ndarray,
              q_seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solutions nearest the seeds (q5 the seed's, clipped).

        Args:
            target_positions: (B, 3) palm points [m], world. target_outs: (B, 3) unit out directions.
            q_seeds: (B, 5) [rad].

        Returns:
            q (B, 5) [rad] and ok (B,) bool (False: the direction cannot be taken, the wrist is out of reach, or
            no solution is inside the limits; that row holds the seed).
        """
        P = np.asarray(target_positions, dtype=np.float64).reshape(-1, 3)
        O = np.asarray(target_outs, dtype=np.float64).reshape(-1, 3)
        O = O / np.linalg.norm(O, axis=1, keepdims=True)
        seeds = np.clip(np.asarray(q_seeds, dtype=np.float64).reshape(-1, 5), self.lower, self.upper)
        B = P.shape[0]
        a1 = self.axes[0]
        t = P - self.wrist_to_palm * O - self.shoulder  # shoulder to the wrist target
        L1, L2 = self._len1, self._len2
        cos_in = (L1 ** 2 + L2 ** 2 - np.einsum("bi,bi->b", t, t)) / (2 * L1 * L2)  # the elbow's inner angle
        reach = np.abs(cos_in) <= 1.0 + 1e-12
        gamma = np.arccos(np.clip(cos_in, -1.0, 1.0))
        Q1 = self._plane_angles(P, O)  # (B, 2)
        cand = np.full((B, 2, 2, 5), np.nan)  # (target, q1 branch, elbow branch, joint)
        for i in range(2):
            q1 = Q1[:, i]
            n = self._normal(q1)  # (B, 3)
            fwd = np.cross(n, a1)  # rotating a1 about n by +t turns it towards fwd
            ok = reach & (np.abs(np.einsum("bi,bi->b", O, n)) <= _PLANE_TOL)
            # plane angles, measured from a1 towards fwd (joint 1 turns the zero-pose links with the plane)
            psi_t = np.arctan2(np.einsum("bi,bi->b", t, fwd), t @ a1)
            psi_d = np.arctan2(np.einsum("bi,bi->b", O, fwd), O @ a1)
            for e, sign in enumerate((1.0, -1.0)):
                beta = sign * (np.pi - gamma)  # link 2's angle relative to link 1
                q3 = beta + self._alpha1 - self._alpha2
                q2 = psi_t - self._alpha1 - np.arctan2(L2 * np.sin(beta), L1 + L2 * np.cos(beta))
                q4 = psi_d - self._psi_z0 - q2 - q3
                cand[ok, i, e] = np.stack((q1, q2, q3, q4, seeds[:, 4]), axis=1)[ok]
        # each angle by 2 pi into its limits, nearest the seed; then the nearest solution
        offsets = np.array([0.0, -2 * np.pi, 2 * np.pi, -4 * np.pi, 4 * np.pi])
        wrapped = np.arctan2(np.sin(cand[..., :4]), np.cos(cand[..., :4]))[..., None] + offsets  # (B, 2, 2, 4, 5)
        inside = (wrapped >= self.lower[:4, None] - 1e-12) & (wrapped <= self.upper[:4, None] + 1e-12)
        gap = np.where(inside, np.abs(wrapped - seeds[:, None, None, :4, None]), np.inf)
        pick = np.argmin(gap, axis=-1)
        best_gap = np.take_along_axis(gap, pick[..., None], axis=-1)[..., 0]  # (B, 2, 2, 4)
        angles = np.take_along_axis(wrapped, pick[..., None], axis=-1)[..., 0]
        valid = np.all(np.isfinite(best_gap), axis=-1) & np.isfinite(cand[..., 0])
        cost = np.where(valid, np.sum(best_gap ** 2, axis=-1), np.inf).reshape(B, 4)
        best = np.argmin(cost, axis=1)
        ok = np.isfinite(cost[np.arange(B), best])
        q = seeds.copy()
        rows = np.flatnonzero(ok)
        q[rows, :4] = np.clip(angles.reshape(B, 4, 4)[rows, best[rows]], self.lower[:4], self.upper[:4])
        ok &= self._fk_agrees(q, P, O, ok)
        q[~ok] = seeds[~ok]
        return q, ok

    def palm_poses(self, q: np.ndarray) -> np.ndarray:
        """Palm poses (B, 4, 4) at arm configurations q (B, 5) (pinocchio's forward kinematics)."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, 5)
        data = self._model.createData()
        out = np.empty((q.shape[0], 4, 4))
        for n, x in enumerate(q):
            pin.framesForwardKinematics(self._model, data, x)
            out[n] = data.oMf[self._palm].homogeneous
        return out

    def _fk_agrees(self, q: np.ndarray, P: np.ndarray, O: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """(B,) True where pinocchio's forward kinematics put the palm at the target to ``_FK_TOL``."""
        rows = np.flatnonzero(ok)
        T = self.palm_poses(q[rows])
        return palms_at_targets(T[:, :3, 3], T[:, :3, 2], P, O, rows, q.shape[0], "planar-wrist IK", _FK_TOL)
