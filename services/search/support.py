"""The support plane the fingertips may rest on: the distal finger links checked against the scene without the
plane's points and against the plane itself (issue #29 item 3).

The scene octree's cells are 1 cm (``floor(x / res)`` on world axes) and the table's points are noisy, so the
table's occupied cells reach up to about 1 cm above the real table top: a wrap preshape on a 3-5 cm object whose
fingertips rest on the table (which the physics lets them slide on while closing) is "in collision" with cells
above the table. With a ``FingertipSupport`` the search checks the distal links (``HandTable.distal``) against
``obstacle`` (the cloud less the plane's points) and the exact plane: a distal link may come down to
``tolerance`` below the plane at the close pose, never further; every other hand geom and the arm keep the
whole cloud's octree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stairgrasp.services.robot_model import Obstacle, RobotModelError, obstacle_from_points, support_plane_points
from stairgrasp.services.robot_model.voxels import ShapeTable

from .errors import SearchError

__all__ = ["FingertipSupport", "below_support", "fingertip_support"]


@dataclass(frozen=True)
class FingertipSupport:
    """Where the distal links may rest: on the plane ``normal . p = offset`` (``normal`` (3,) unit, up, [m]),
    at most ``tolerance`` [m] below it; ``obstacle`` is the scene's octree without the plane's points (None:
    nothing else is there)."""

    normal: np.ndarray
    offset: float
    obstacle: Obstacle
    tolerance: float

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=np.float64)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or abs(float(np.linalg.norm(n)) - 1.0) > 1e-6:
            raise SearchError(f"the support plane's normal must be a finite unit 3-vector, got {self.normal}")
        if not np.isfinite(self.offset):
            raise SearchError(f"the support plane's offset must be finite, got {self.offset}")
        if not (np.isfinite(self.tolerance) and self.tolerance >= 0):
            raise SearchError(f"the support tolerance must be >= 0 m, got {self.tolerance}")
        n.setflags(write=False)
        object.__setattr__(self, "normal", n)


def fingertip_support(points_world: np.ndarray, labels: np.ndarray, normal: np.ndarray, offset: float,
                      band: float, tolerance: float, resolution: float = 0.01) -> FingertipSupport:
    """The support of a perceived scene: points (N, 3) [m] with their segment labels (N,) (-1 = support or
    none) and the support plane (unit normal (3,), offset [m]). The plane's points are those labelled -1 at
    most ``band`` [m] above the plane or anywhere below it (the plane test refuses all that lies below); the
    rest (the objects, and unlabelled points higher up) make the octree at ``resolution`` [m]
    (``robot_model.support_plane_points``, planning's rule too)."""
    p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    try:
        plane = support_plane_points(p, labels, normal, offset, band)
    except RobotModelError as e:
        raise SearchError(str(e)) from None
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    rest = p[~plane]
    obstacle = obstacle_from_points(rest, resolution) if rest.shape[0] else None
    return FingertipSupport(n, float(offset), obstacle, float(tolerance))


def below_support(shapes: ShapeTable, shape: int, T_world_palm: np.ndarray, T_palm_geom: np.ndarray,
                  support: FingertipSupport) -> np.ndarray:
    """(R,) True where hand shape ``shape`` (an index into ``shapes``, ``hand_geom_ids`` order) placed at
    ``T_world_palm @ T_palm_geom`` (palm poses (R, 4, 4) at the close pose, the placement (4, 4) in the palm
    frame) reaches more than ``support.tolerance`` below the plane. The shape's lowest point is taken of its
    bound (``ShapeTable``: a box of half sides ``core`` around ``centre`` grown by the ball ``round``), exact for
    boxes, capsules and spheres and lower than the shape's for others (never passes a shape through the plane).
    Row by row in the same arithmetic whatever the number of rows (the batched and the single search agree)."""
    T = np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4)
    n_palm = np.sum(T[:, :3, :3] * support.normal[:, None], axis=1)  # (R, 3): the normal in the palm frame
    n_geom = np.sum(n_palm[:, :, None] * T_palm_geom[None, :3, :3], axis=1)  # (R, 3): in the shape's frame
    centre = T_palm_geom[:3, 3] + T_palm_geom[:3, :3] @ shapes.centre[shape]  # (3,) palm frame
    height = np.sum(T[:, :3, 3] * support.normal, axis=1) + np.sum(n_palm * centre, axis=1) - support.offset
    lowest = height - np.sum(np.abs(n_geom) * shapes.core[shape], axis=1) - shapes.round[shape]
    return lowest < -support.tolerance
