"""Which self-collision pairs may touch, from sphere sets, compiled with numba (``RobotModel._spheres_meet``).

A pair (geom a, geom b) at a configuration may touch only when the geoms' bounding spheres meet and some
sphere of a's cover meets some sphere of b's (``distance_field.sphere_cover``: their union contains the geom),
each test with 1 um of slack; where neither meets, the pair is certainly apart and pinocchio is not asked.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["pairs_meet"]

_SLACK = 1e-6  # [m]


@numba.njit(cache=True, nogil=True)
def pairs_meet(R: np.ndarray, t: np.ndarray, pos_a: np.ndarray, pos_b: np.ndarray, ids_a: np.ndarray,
               ids_b: np.ndarray, centre: np.ndarray, radius: np.ndarray, cover_c: np.ndarray,
               cover_r: np.ndarray, cover_at: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """(B,) True where any pair p may touch: geoms ``ids_a[p]`` / ``ids_b[p]`` (into the per-geom bounding spheres
    ``centre`` (n, 3) in the geom frame, ``radius`` (n,) and covers ``cover_c/r[cover_at[g]:cover_at[g + 1]]``)
    placed at R (B, G, 3, 3), t (B, G, 3) [m] at positions ``pos_a[p]`` / ``pos_b[p]``."""
    n_rows, n_pairs = R.shape[0], pos_a.shape[0]
    out = np.zeros(n_rows, dtype=np.bool_)
    pa = np.empty(3)
    pb = np.empty(3)
    for r in range(n_rows):
        for p in range(n_pairs):
            ga, gb, ia, ib = pos_a[p], pos_b[p], ids_a[p], ids_b[p]
            Ra, Rb, ta, tb = R[r, ga], R[r, gb], t[r, ga], t[r, gb]
            d2 = 0.0
            for k in range(3):
                u = (ta[k] + Ra[k, 0] * centre[ia, 0] + Ra[k, 1] * centre[ia, 1] + Ra[k, 2] * centre[ia, 2]
                     - tb[k] - Rb[k, 0] * centre[ib, 0] - Rb[k, 1] * centre[ib, 1] - Rb[k, 2] * centre[ib, 2])
                d2 += u * u
            reach = radius[ia] + radius[ib] + _SLACK
            if d2 > reach * reach:
                continue
            meet = False
            for sa in range(cover_at[ia], cover_at[ia + 1]):
                for k in range(3):
                    pa[k] = ta[k] + Ra[k, 0] * cover_c[sa, 0] + Ra[k, 1] * cover_c[sa, 1] + Ra[k, 2] * cover_c[sa, 2]
                for sb in range(cover_at[ib], cover_at[ib + 1]):
                    e2 = 0.0
                    for k in range(3):
                        u = pa[k] - (tb[k] + Rb[k, 0] * cover_c[sb, 0] + Rb[k, 1] * cover_c[sb, 1]
                                     + Rb[k, 2] * cover_c[sb, 2])
                        e2 += u * u
                    reach = cover_r[sa] + cover_r[sb] + _SLACK
                    if e2 <= reach * reach:
                        meet = True
                        break
                if meet:
                    break
            if meet:
                out[r] = True
                break
    return out
