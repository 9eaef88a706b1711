"""Forward kinematics of a revolute chain for many configurations, compiled with numba
(``RobotModel._placements``: the geoms' world placements for the batched collision checks).

Per configuration, joints parents first: ``R_j = R_parent @ R_place @ rot(axis, q)`` by Rodrigues
(``rot = I + sin q K + (1 - cos q) K^2``, K the axis's cross-product matrix), ``t_j = t_parent + R_parent @
t_place``; a geom's placement is its joint's times the geom's placement in the joint frame. The same
arithmetic as pinocchio's to rounding (``tests/test_distance_field.py`` compares them).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["chain_placements"]


@numba.njit(cache=True, nogil=True)
def chain_placements(Q: np.ndarray, parent: np.ndarray, R_place: np.ndarray, t_place: np.ndarray, K: np.ndarray,
                     iq: np.ndarray, geom_joint: np.ndarray, R_geom: np.ndarray, t_geom: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover (compiled)
    """World rotations (B, G, 3, 3) and translations (B, G, 3) of geoms at configurations Q (B, nq). The chain
    (J joints, parents first): ``parent`` (J,) index into the chain (-1: the world), joint placements
    ``R_place`` (J, 3, 3), ``t_place`` (J, 3), axes' cross-product matrices ``K`` (J, 3, 3), index into q
    ``iq`` (J,); per geom its joint's index into the chain ``geom_joint`` (G,) (-1: the world) and its
    placement in the joint frame ``R_geom`` (G, 3, 3), ``t_geom`` (G, 3)."""
    B, J, G = Q.shape[0], parent.shape[0], geom_joint.shape[0]
    R = np.empty((B, G, 3, 3))
    t = np.empty((B, G, 3))
    Rj = np.empty((J + 1, 3, 3))  # slot J: the world
    tj = np.empty((J + 1, 3))
    R0 = np.empty((3, 3))
    K2 = np.empty((J, 3, 3))
    for j in range(J):
        K2[j] = K[j] @ K[j]
    for b in range(B):
        Rj[J] = np.eye(3)
        tj[J] = 0.0
        for j in range(J):
            p = parent[j] if parent[j] >= 0 else J
            Rp, tp = Rj[p], tj[p]
            for r in range(3):
                for c in range(3):
                    R0[r, c] = Rp[r, 0] * R_place[j, 0, c] + Rp[r, 1] * R_place[j, 1, c] + Rp[r, 2] * R_place[j, 2, c]
            q = Q[b, iq[j]]
            s, v = np.sin(q), 1.0 - np.cos(q)
            for r in range(3):
                for c in range(3):
                    RK = R0[r, 0] * K[j, 0, c] + R0[r, 1] * K[j, 1, c] + R0[r, 2] * K[j, 2, c]
                    RK2 = R0[r, 0] * K2[j, 0, c] + R0[r, 1] * K2[j, 1, c] + R0[r, 2] * K2[j, 2, c]
                    Rj[j, r, c] = R0[r, c] + s * RK + v * RK2
                tj[j, r] = tp[r] + Rp[r, 0] * t_place[j, 0] + Rp[r, 1] * t_place[j, 1] + Rp[r, 2] * t_place[j, 2]
        for g in range(G):
            j = geom_joint[g] if geom_joint[g] >= 0 else J
            for r in range(3):
                for c in range(3):
                    R[b, g, r, c] = (Rj[j, r, 0] * R_geom[g, 0, c] + Rj[j, r, 1] * R_geom[g, 1, c]
                                     + Rj[j, r, 2] * R_geom[g, 2, c])
                t[b, g, r] = (tj[j, r] + Rj[j, r, 0] * t_geom[g, 0] + Rj[j, r, 1] * t_geom[g, 1]
                              + Rj[j, r, 2] * t_geom[g, 2])
    return R, t
