"""World placements of every collision geom (and the palm's out axis) for many configurations at once.

The checker places every geom of every state it checks; pinocchio does that one configuration at a time, and
reading its 20 placements back into numpy costs more than the kinematics itself. When every joint of the model
is a one-degree-of-freedom revolute joint (the WAM and the BarrettHand are), ``GeomPlacer`` runs the compiled
revolute-chain forward kinematics of the robot model (``robot_model.chain_fk.chain_placements``) over all
states, with the palm frame as one more "geom" (its rotation's third column is the out axis); other models are
placed by pinocchio state by state. Both give pinocchio's placements to rounding (``tests/test_planning.py``
compares them).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stairgrasp.services.robot_model import RobotModel
from stairgrasp.services.robot_model.chain_fk import chain_placements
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
        joints = list(range(1, pm.njoints))  # pinocchio numbers a joint after its parent
        axes = [joint_axis(pm.joints[j]) for j in joints]
        self._packed: tuple[np.ndarray, ...] | None = None
        if all(a is not None for a in axes) and all(pm.joints[j].nq == 1 for j in joints):
            frames = [(o.parentJoint, o.placement) for o in objs] + [(frame.parentJoint, frame.placement)]
            self._packed = (  # the chain (joint j at index j - 1, the world at -1) and the geoms' frames
                np.array([pm.parents[j] - 1 for j in joints], dtype=np.int64),
                np.array([np.asarray(pm.jointPlacements[j].rotation) for j in joints]).reshape(-1, 3, 3),
                np.array([np.asarray(pm.jointPlacements[j].translation) for j in joints]).reshape(-1, 3),
                np.array([_cross_matrix(a) for a in axes]).reshape(-1, 3, 3),
                np.array([pm.joints[j].idx_q for j in joints], dtype=np.int64),
                np.array([j - 1 for j, _ in frames], dtype=np.int64),
                np.array([np.asarray(M.rotation) for _, M in frames]).reshape(-1, 3, 3),
                np.array([np.asarray(M.translation) for _, M in frames]).reshape(-1, 3))

    @property
    def vectorised(self) -> bool:
        """Whether placements come from the compiled chain kinematics (every joint revolute), not pinocchio."""
        return self._packed is not None

    def place(self, Q_full: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rotations (S, G + 1, 3, 3), translations (S, G + 1, 3) [m] of every geom, then the palm frame, and
        the palm's out axis (S, 3) in the world at full configurations Q_full (S, nq) [rad]."""
        Q = np.ascontiguousarray(np.asarray(Q_full, dtype=np.float64).reshape(-1, self._pm.nq))
        if self._packed is None:
            return self._place_pinocchio(Q)
        R, t = chain_placements(Q, *self._packed)
        return R, t, R[:, -1, :, 2]

    def _place_pinocchio(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        S, G = Q.shape[0], self.n_geoms
        R = np.empty((S, G + 1, 3, 3))
        t = np.empty((S, G + 1, 3))
        fid = self.model.palm_frame_id
        for s in range(S):
            pin.forwardKinematics(self._pm, self._data, Q[s])
            pin.updateGeometryPlacements(self._pm, self._data, self._gm, self._gdata)
            M = pin.updateFramePlacement(self._pm, self._data, fid)
            R[s, G], t[s, G] = M.rotation, M.translation
            for g, Mg in enumerate(self._gdata.oMg):
                R[s, g], t[s, g] = Mg.rotation, Mg.translation
        return R, t, R[:, G, :, 2]
