"""World placements of every collision geom (and the palm's out axis) for many configurations at once.

The checker places every geom of every state it checks; pinocchio does that one configuration at a time, and
reading its 20 placements back into numpy costs more than the kinematics itself. When every joint of the model
is a one-degree-of-freedom revolute joint (the WAM and the BarrettHand are), ``GeomPlacer`` runs the same
forward kinematics in numpy over all states at once (``oMi[j] = oMi[parent] * jointPlacement[j] *
rot(axis, q)``, Rodrigues' formula); other models are placed by pinocchio state by state. Both give pinocchio's
placements to rounding (``tests/test_planning.py`` compares them).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model import RobotModel
from stairgrasp.services.robot_model.srs_ik import joint_axis

__all__ = ["GeomPlacer"]


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    """(3, 3) K with K v = axis x v."""
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


class GeomPlacer:
    """Places a robot's collision geoms (in ``collision_model`` order) at batches of full configurations."""

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        pm = model.model
        self._pm, self._data = pm, pm.createData()
        self._gm = model.collision_model
        self._gdata = self._gm.createData()
        objs = self._gm.geometryObjects
        self.n_geoms = len(objs)
        frame = pm.frames[model.palm_frame_id]
        self._palm_joint = int(frame.parentJoint)
        self._palm_z = np.asarray(frame.placement.rotation)[:, 2].copy()  # palm out axis in its joint's frame
        geom_joint = [int(o.parentJoint) for o in objs]
        chain: list[tuple] | None = []
        for j in range(1, pm.njoints):  # pinocchio numbers a joint after its parent
            axis = joint_axis(pm.joints[j])
            if axis is None or pm.joints[j].nq != 1:
                chain = None
                break
            M = pm.jointPlacements[j]
            K = _cross_matrix(axis)
            R = np.asarray(M.rotation)
            # R_parent R rot(axis, q), rot = I + sin q K + (1 - cos q) K^2: one product of the parent's rotation
            # with [R, R K, R K^2, t] (3, 10)
            chain.append((j, int(pm.parents[j]), np.hstack((R, R @ K, R @ K @ K, np.asarray(M.translation)[:, None])),
                          int(pm.joints[j].idx_q)))
        # per joint: the geoms it carries (and the palm's out axis) as one right factor [R_g..., t_g..., z] (3, k)
        self._carried: list[tuple[int, np.ndarray, np.ndarray, int]] = []
        for j in sorted(set(geom_joint) | {self._palm_joint}):
            ids = np.array([g for g in range(self.n_geoms) if geom_joint[g] == j], dtype=np.int64)
            Rs = [np.asarray(objs[int(g)].placement.rotation) for g in ids]
            ts = [np.asarray(objs[int(g)].placement.translation)[:, None] for g in ids]
            z = [self._palm_z[:, None]] if j == self._palm_joint else []
            self._carried.append((j, ids, np.hstack(Rs + ts + z) if Rs or z else np.zeros((3, 0)), len(z)))
        self._chain = chain

    @property
    def vectorised(self) -> bool:
        """Whether placements come from numpy kinematics (every joint revolute) rather than pinocchio."""
        return self._chain is not None

    def place(self, Q_full: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rotations (S, G, 3, 3), translations (S, G, 3) [m] of every geom and the palm's out axis (S, 3) in
        the world at full configurations Q_full (S, nq) [rad]."""
        Q = np.asarray(Q_full, dtype=np.float64).reshape(-1, self._pm.nq)
        if self._chain is None:
            return self._place_pinocchio(Q)
        S, G = Q.shape[0], self.n_geoms
        # states along the last axis: a rotation is held as its columns C[c, i, s] = R[i, c] of state s, so a
        # product with a fixed right factor F (3, k) is one (k, 3) @ (3, 3 S) product: (R F)[:, k] = P[k]
        C: list[np.ndarray] = [np.empty(0)] * self._pm.njoints
        t: list[np.ndarray] = [np.empty(0)] * self._pm.njoints
        C[0] = np.repeat(np.eye(3)[:, :, None], S, axis=2)
        t[0] = np.zeros((3, S))
        for j, parent, F, iq in self._chain:
            P = (F.T @ C[parent].reshape(3, -1)).reshape(10, 3, S)
            q = Q[:, iq]
            C[j] = P[0:3] + np.sin(q) * P[3:6] + (1.0 - np.cos(q)) * P[6:9]
            t[j] = t[parent] + P[9]
        C_geom = np.empty((G, 3, 3, S))
        t_geom = np.empty((G, 3, S))
        out = np.empty((3, S))
        for j, ids, F, has_palm in self._carried:
            P = (F.T @ C[j].reshape(3, -1)).reshape(-1, 3, S)
            k = len(ids)
            if k:
                C_geom[ids] = P[:3 * k].reshape(k, 3, 3, S)
                t_geom[ids] = P[3 * k:4 * k] + t[j]
            if has_palm:
                out[:] = P[-1]
        return (np.ascontiguousarray(C_geom.transpose(3, 0, 2, 1)), np.ascontiguousarray(t_geom.transpose(2, 0, 1)),
                np.ascontiguousarray(out.T))

    def _place_pinocchio(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        S = Q.shape[0]
        R = np.empty((S, self.n_geoms, 3, 3))
        t = np.empty((S, self.n_geoms, 3))
        out = np.empty((S, 3))
        fid = self.model.palm_frame_id
        for s in range(S):
            pin.forwardKinematics(self._pm, self._data, Q[s])
            pin.updateGeometryPlacements(self._pm, self._data, self._gm, self._gdata)
            out[s] = pin.updateFramePlacement(self._pm, self._data, fid).rotation[:, 2]
            for g, M in enumerate(self._gdata.oMg):
                R[s, g], t[s, g] = M.rotation, M.translation
        return R, t, out
