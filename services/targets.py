"""Request constraints at the wire edge: which segment of a perceived scene a request's target names."""

from __future__ import annotations

import numpy as np

from stairgrasp import protocol as p

__all__ = ["resolve_target", "proposal_segment"]


def resolve_target(scene: p.Scene, target: p.Target) -> int | None:
    """The segment id a target names (None = any). Raises ``bad_request`` when it names nothing in the scene."""
    if target.kind == p.TargetKind.ANY:
        return None
    ids = {s.id for s in scene.segments}
    if target.kind == p.TargetKind.OBJECT:
        if target.segment_id not in ids:
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, f"segment {target.segment_id} is not in the scene "
                                  f"(segments: {sorted(ids)})", stage="search")
        return int(target.segment_id)
    points = np.asarray(scene.cloud.points)
    labels = np.asarray(scene.labels)
    on_objects = labels >= 0
    if not on_objects.any():
        raise p.ProtocolError(p.ErrorCode.NO_GRASP_POINTS, "the scene has no object to target", stage="search")
    if target.kind == p.TargetKind.REGION:
        lo, hi = np.array(target.region.lo), np.array(target.region.hi)
        inside = on_objects & np.all((points >= lo) & (points <= hi), axis=1)
        if not inside.any():
            raise p.ProtocolError(p.ErrorCode.BAD_REQUEST, "no object point lies inside the target region",
                                  stage="search")
        return int(np.bincount(labels[inside]).argmax())
    d = np.linalg.norm(points[on_objects] - np.asarray(target.point), axis=1)
    return int(labels[on_objects][int(d.argmin())])


def proposal_segment(scene: p.Scene, target: p.Target) -> int:
    """The segment a seed 002 proposal plans on: the one the target names, else the largest that holds a grasp
    point, else the largest. Raises ``no_grasp_points`` when the scene has no object segment.

    The largest, not the one of the best grasp point: the seed's planners take an object's principal axes, and
    perception's split stage cuts a plush toy's limbs or a slingshot's fork off as segments of their own, on
    which the grasp-point classifier's best point often lies (bench orthogonal: the plush man planned on a
    41-point hand, docs/architecture.md "Seed 002's planners")."""
    segment = resolve_target(scene, target)
    if segment is not None:
        return segment
    with_points = set(np.asarray(scene.grasp_segments).tolist())
    candidates = [s for s in scene.segments if s.id in with_points] or list(scene.segments)
    if candidates:
        return max(candidates, key=lambda s: s.n_points).id
    raise p.ProtocolError(p.ErrorCode.NO_GRASP_POINTS, "the scene has no object segment", stage="propose")
