"""The hand's aperture across its closing direction, and an object's extent across it: the opening rule.

A grasp's opening is chosen so that the open fingers clear the object they are to close on (docs/architecture.md
"The grasp contract"): at the close pose the target's points within the fingers' reach at that opening
(palm-frame ``0 <= z <= fingertip_extension(opening)``, ``|y| <= half_width``) are projected on palm x, the
closing direction; the fingertips on each side of the palm (+x: F1/F2 on the BarrettHand, -x: F3; a fingertip
is the finger's distal link) must lie outside the points on that side by a clearance. The opening is then the most closed (smallest-aperture) one that clears and is free of the scene,
not the fully open hand whose flat fingers clear everything and grasp nothing.

Two forms of "clear" (``SearchConfig.aperture_rule``):

- ``reach`` (``object_extent``, ``finger_bounds``, ``first_clearing``): every point within the fingertips'
  reach against the distal links' innermost x anywhere along them. Simple, and over-strict where the links
  slope outwards: an open BarrettHand centred over a slab wider than the knuckle circle fails it although its
  fingertips hang outside the slab's edges.
- ``profile`` (``object_profile``, ``finger_profile``, ``first_clearing_profile``): depth by depth. Palm-frame
  depth (z) is cut into bins ``PROFILE_STEP`` deep; per bin, the object's largest x on each side, and the
  distal links' innermost x over the part of them that lies in that bin; the fingertips clear where, in every
  bin that holds some of a distal link, the link is outside the points of that bin and of every shallower bin
  by the clearance (the object is taken to be at least as wide beyond its points along out as at them: the
  camera does not see a ball's lower half or a box's far side, and the fingers must not close into them). Points
  shallower than the distal links (beside the inner links or the palm) are left to the collision checks that
  follow; an opening whose distal links cross the palm axis (``finger_bounds`` below the clearance) clears
  nothing, as in ``reach``, so points deeper than the fingertips never see the fingers closed under them.

Numpy on the robot model's hand placements; the extent's pass over (points x poses) is compiled with numba.
"""

from __future__ import annotations

import numba
import numpy as np

from stairgrasp.services.robot_model.model import RobotModel
from stairgrasp.services.robot_model.threads import split_rows

__all__ = ["PROFILE_STEP", "clearing_starts", "finger_bounds", "finger_profile", "fingertip_geoms", "local_points",
           "first_clearing", "first_clearing_profile", "object_extent", "object_profile", "profile_edges"]

PROFILE_STEP = 0.005  # [m] the depth bins of the profile rule


def fingertip_geoms(model: RobotModel) -> list[int]:
    """Positions (into ``hand_geom_ids``) of the distal finger links: the geoms moved by the most flexion joints
    (the BarrettHand's outer links; every finger link of a one-joint finger)."""
    flexion = np.flatnonzero(np.asarray(model.hand.q_open) != np.asarray(model.hand.q_closed))
    moved_by = model.hand_geom_joints()
    count = [len(set(moved_by[g]) & set(flexion.tolist())) for g in model.hand_geom_ids]
    top = max(count, default=0)
    return [j for j, c in enumerate(count) if c == top and c > 0]


def local_points(geometry) -> tuple[np.ndarray, float]:
    """A shape's core points (P, 3) in its own frame and the radius around them [m]: a capsule's two axis ends
    and radius, otherwise its local AABB's corners and 0."""
    half = getattr(geometry, "halfLength", None)
    radius = getattr(geometry, "radius", None)
    if half is not None and radius is not None and type(geometry).__name__ == "Capsule":
        return np.array([[0.0, 0.0, half], [0.0, 0.0, -half]]), float(radius)
    geometry.computeLocalAABB()
    lo, hi = np.asarray(geometry.aabb_local.min_), np.asarray(geometry.aabb_local.max_)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]), 0.0


def finger_bounds(model: RobotModel, spread: str, opening: float) -> np.ndarray:
    """(2,) [m]: how far the fingertips (distal links) on the +x side of the palm axis lie out along +x at their
    innermost, and the same on the -x side along -x, at this spread and opening (palm frame). A finger's side
    is where it points fully open (opening 0); a value < 0 means that side's fingertips cross the palm axis."""
    geoms = model.hand_geometries()
    fingers = fingertip_geoms(model)
    open_place = model.hand_placements(model.hand.joint_values(spread, 0.0))
    place = model.hand_placements(model.hand.joint_values(spread, opening))
    bounds = np.full(2, np.inf)
    for j in fingers:
        local, r = local_points(geoms[j])
        side = 0 if open_place[j, 0, 3] >= 0.0 else 1
        x = local @ place[j, 0, :3] + place[j, 0, 3]  # palm-frame x of the core points
        inner = float(np.min(x) if side == 0 else np.min(-x)) - r
        bounds[side] = min(bounds[side], inner)
    return np.where(np.isfinite(bounds), bounds, 0.0)


def object_extent(points_world: np.ndarray, T_world_palm: np.ndarray, reaches: np.ndarray, half_width: float,
                  bounds: np.ndarray | None = None, clearance: float = 0.0) -> np.ndarray:
    """(R, O, 2) [m]: the object's extent along +x and along -x of each palm pose (R, 4, 4) for each reach (O,)
    [m] -- the largest palm-frame +x and -x of the points (N, 3) [m] with ``0 <= z <= reach`` and
    ``|y| <= half_width``, and at least 0 where some point is not in reach (0 where none is); where every point
    is in reach, the largest +x and -x of the points themselves (one side's is < 0 when the whole object lies on
    the other side of the palm axis). With ``bounds`` (O, 2) (``finger_bounds`` per opening), openings whose
    fingertips cannot clear even an empty extent by ``clearance`` are skipped (their extent is reported as
    +inf).

    One pass over (points x poses) for all openings (compiled, ``_extent_pass``): each point in the band goes to
    the first reach (in increasing order) that holds it, and running maxima and counts over the sorted reaches
    give every reach its extent. The palm-frame coordinates are computed as the opening-by-opening rule computes
    them (the same products in numpy, the same subtractions in the kernel), so the values are the same bits (``tests/test_aperture.py`` keeps that rule as the reference)."""
    P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4)
    reaches = np.asarray(reaches, dtype=np.float64).reshape(-1)
    n_rows = T.shape[0]
    out = np.zeros((n_rows, reaches.size, 2))
    if bounds is not None:
        hopeless = np.any(np.asarray(bounds) < clearance, axis=1)
        out[:, hopeless] = np.inf
    else:
        hopeless = np.zeros(reaches.size, dtype=bool)
    active = np.flatnonzero(~hopeless)
    if P.shape[0] == 0 or n_rows == 0 or active.size == 0:
        return out
    order = active[np.argsort(reaches[active], kind="stable")]  # the openings to report, by increasing reach
    t, ax, ay, az = T[:, :3, 3], T[:, :3, 0], T[:, :3, 1], T[:, :3, 2]  # (R, 3): palm origin and axes
    # palm-frame coordinates (N, R) as the rule computes them (one product per axis, less the origin's)
    z, y, x = P @ az.T, P @ ay.T, P @ ax.T
    extent = np.empty((n_rows, order.size, 2))
    _extent_pass(z, y, x, np.sum(t * az, axis=1), np.sum(t * ay, axis=1), np.sum(t * ax, axis=1),
                 np.ascontiguousarray(reaches[order]), float(half_width), extent)
    out[:, order] = extent
    return out


@numba.njit(cache=True, nogil=True)
def _extent_pass(z: np.ndarray, y: np.ndarray, x: np.ndarray, tz: np.ndarray, ty: np.ndarray, tx: np.ndarray,
                 sorted_reach: np.ndarray, half_width: float, out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """``object_extent``'s pass: per pose r (R,), every point i (N,) whose palm-frame z = ``z[i, r] - tz[r]`` is
    in [0, reach] and |y| <= ``half_width`` goes to the first of the increasing reaches (n,) that holds it; the
    running maxima of x and -x and the running count over the reaches give ``out`` (R, n, 2) (at least 0 where
    some point is not yet held)."""
    n_points, n_rows = z.shape
    n = sorted_reach.size
    top = sorted_reach[n - 1]
    acc = np.full((n_rows, n, 2), -np.inf)
    held = np.zeros((n_rows, n), dtype=np.int64)
    for i in range(n_points):  # points outer, poses inner: the (N, R) arrays are read in memory order
        for r in range(n_rows):
            zz = z[i, r] - tz[r]
            if zz < 0.0 or zz > top:
                continue
            if abs(y[i, r] - ty[r]) > half_width:
                continue
            xx = x[i, r] - tx[r]
            k = 0
            while sorted_reach[k] < zz:  # the first reach >= z (searchsorted, side left)
                k += 1
            if xx > acc[r, k, 0]:
                acc[r, k, 0] = xx
            if -xx > acc[r, k, 1]:
                acc[r, k, 1] = -xx
            held[r, k] += 1
    for r in range(n_rows):
        e0, e1, count = -np.inf, -np.inf, 0
        for k in range(n):
            e0 = max(e0, acc[r, k, 0])
            e1 = max(e1, acc[r, k, 1])
            count += held[r, k]
            if count < n_points:  # a point out of reach counts as 0 on both sides
                out[r, k, 0], out[r, k, 1] = max(e0, 0.0), max(e1, 0.0)
            else:
                out[r, k, 0], out[r, k, 1] = e0, e1


def first_clearing(extent: np.ndarray, bounds: np.ndarray, clearance: float) -> np.ndarray:
    """(R,) index into the openings (in the order of ``bounds`` (O, 2), closed towards open) of the first
    opening whose fingertips clear the extent (R, O, 2) at that opening by ``clearance`` [m] on both sides;
    -1 where none does."""
    ok = np.all(np.asarray(bounds)[None, :, :] >= np.asarray(extent) + clearance, axis=2)  # (R, O)
    return np.where(ok.any(axis=1), np.argmax(ok, axis=1), -1)


def profile_edges(max_depth: float, step: float = PROFILE_STEP) -> np.ndarray:
    """(B + 1,) depth bin edges [m] from 0 past ``max_depth`` in ``step`` steps."""
    n = int(np.ceil(max(max_depth, step) / step)) + 1
    return step * np.arange(n + 1, dtype=np.float64)


def finger_profile(model: RobotModel, spread: str, opening: float, edges: np.ndarray) -> np.ndarray:
    """(B, 2) [m]: per depth bin [edges[b], edges[b + 1]) of the palm frame (z = out), the innermost x of the
    distal links on the +x side of the palm axis (along +x) and on the -x side (along -x) over their parts in
    that bin; +inf in bins no distal link reaches (side as in ``finger_bounds``). A capsule is its axis sampled
    every millimetre or so, each sample standing for the ball of the radius around it; any other shape is its
    local AABB taken as one block over its whole depth range (coarser, never less strict)."""
    edges = np.asarray(edges, dtype=np.float64)
    geoms = model.hand_geometries()
    open_place = model.hand_placements(model.hand.joint_values(spread, 0.0))
    place = model.hand_placements(model.hand.joint_values(spread, opening))
    profile = np.full((edges.size - 1, 2), np.inf)
    for j in fingertip_geoms(model):
        local, r = local_points(geoms[j])
        side = 0 if open_place[j, 0, 3] >= 0.0 else 1
        sign = 1.0 if side == 0 else -1.0
        if r > 0.0:  # a capsule: its axis densely sampled
            n = max(2, int(np.ceil(np.linalg.norm(local[0] - local[1]) / 0.001)) + 1)
            core = local[1] + np.linspace(0.0, 1.0, n)[:, None] * (local[0] - local[1])
            x = sign * (core @ place[j, 0, :3] + place[j, 0, 3]) - r
            z = core @ place[j, 2, :3] + place[j, 2, 3]
            lo, hi = z - r, z + r
        else:  # a block: its innermost x over its whole depth range
            x_all = sign * (local @ place[j, 0, :3] + place[j, 0, 3])
            z_all = local @ place[j, 2, :3] + place[j, 2, 3]
            x, lo, hi = np.array([x_all.min()]), np.array([z_all.min()]), np.array([z_all.max()])
        for b in range(edges.size - 1):
            inside = (hi >= edges[b]) & (lo < edges[b + 1])
            if inside.any():
                profile[b, side] = min(profile[b, side], float(x[inside].min()))
    return profile


def object_profile(points_world: np.ndarray, T_world_palm: np.ndarray, edges: np.ndarray,
                   half_width: float, accumulate: bool = False) -> np.ndarray:
    """(R, B, 2) [m]: per palm pose (R, 4, 4) and depth bin [edges[b], edges[b + 1]) (uniform bins from 0), the
    largest palm-frame +x and -x of the points (N, 3) [m] in that bin with ``|y| <= half_width``; -inf in bins
    without points. Points behind the palm (z < 0) or below the last edge are not counted. ``accumulate``:
    each bin takes the largest of its own and every shallower bin's (``np.maximum.accumulate`` along depth)."""
    P = np.ascontiguousarray(np.asarray(points_world, dtype=np.float64).reshape(-1, 3))
    T = np.ascontiguousarray(np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4))
    edges = np.asarray(edges, dtype=np.float64)
    out = np.full((T.shape[0], edges.size - 1, 2), -np.inf)
    if P.shape[0] == 0 or T.shape[0] == 0:
        return out
    step = float(edges[1] - edges[0])

    def run(lo: int, hi: int) -> np.ndarray:
        _profile_pass(P, T[lo:hi], step, float(half_width), bool(accumulate), out[lo:hi])
        return out[lo:hi]

    split_rows(T.shape[0], run)
    return out


@numba.njit(cache=True, nogil=True)
def _profile_pass(P: np.ndarray, T: np.ndarray, step: float, half_width: float, accumulate: bool,
                  out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """``object_profile``'s pass: per pose r (R,) and point i (N,), the point's palm-frame bin
    ``floor(z / step)`` takes the running maxima of x and -x (``out`` (R, B, 2), -inf on entry), then, if
    ``accumulate``, the running maxima along depth."""
    n_points = P.shape[0]
    n_rows, n_bins = out.shape[0], out.shape[1]
    for r in range(n_rows):
        ax0, ax1, ax2 = T[r, 0, 0], T[r, 1, 0], T[r, 2, 0]
        ay0, ay1, ay2 = T[r, 0, 1], T[r, 1, 1], T[r, 2, 1]
        az0, az1, az2 = T[r, 0, 2], T[r, 1, 2], T[r, 2, 2]
        t0, t1, t2 = T[r, 0, 3], T[r, 1, 3], T[r, 2, 3]
        tz = t0 * az0 + t1 * az1 + t2 * az2
        ty = t0 * ay0 + t1 * ay1 + t2 * ay2
        tx = t0 * ax0 + t1 * ax1 + t2 * ax2
        for i in range(n_points):
            p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
            zz = (p0 * az0 + p1 * az1 + p2 * az2) - tz
            if zz < 0.0:
                continue
            b = int(zz / step)
            if b >= n_bins:
                continue
            if abs((p0 * ay0 + p1 * ay1 + p2 * ay2) - ty) > half_width:
                continue
            xx = (p0 * ax0 + p1 * ax1 + p2 * ax2) - tx
            if xx > out[r, b, 0]:
                out[r, b, 0] = xx
            if -xx > out[r, b, 1]:
                out[r, b, 1] = -xx
        if accumulate:
            for b in range(1, n_bins):
                out[r, b, 0] = max(out[r, b, 0], out[r, b - 1, 0])
                out[r, b, 1] = max(out[r, b, 1], out[r, b - 1, 1])


def first_clearing_profile(profile: np.ndarray, fingers: np.ndarray, bounds: np.ndarray,
                           clearance: float) -> np.ndarray:
    """(R,) index into the openings (closed towards open) of the first opening whose distal links clear the
    object's ``profile`` (R, B, 2) in every depth bin they occupy (``fingers`` (O, B, 2), ``finger_profile``
    per opening) by ``clearance`` [m], among the openings whose links do not cross the palm axis (``bounds``
    (O, 2) >= ``clearance``, ``finger_bounds`` per opening; -inf for openings outside the joint limits);
    -1 where none does. The same answer as ``all(fingers[None] >= profile[:, None] + clearance, axis=(2, 3))``
    and the first True (compiled, ``_clearing_pass``: the bins each opening's links occupy, stopping at the
    first that fails)."""
    profile = np.ascontiguousarray(profile, dtype=np.float64)
    fingers = np.ascontiguousarray(fingers, dtype=np.float64)
    usable = np.all(np.asarray(bounds) >= clearance, axis=1)  # (O,)
    bins, starts = _occupied_bins(fingers)
    out = np.full(profile.shape[0], -1, dtype=np.int64)
    _clearing_pass(profile, fingers, usable, bins, starts, float(clearance), out)
    return out


def _occupied_bins(fingers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The depth bins each opening's links occupy (``fingers`` (O, B, 2)), flat, and where each opening's
    start (O + 1,); kept for the last few finger tables (a search asks the same table per grasp point)."""
    key = (fingers.shape, fingers.tobytes())
    hit = _BINS.get(key)
    if hit is None:
        occupied = [np.flatnonzero(np.any(np.isfinite(fingers[o]), axis=1)) for o in range(fingers.shape[0])]
        starts = np.cumsum([0] + [len(b) for b in occupied]).astype(np.int64)
        bins = np.concatenate(occupied).astype(np.int64) if occupied else np.zeros(0, np.int64)
        if len(_BINS) >= 16:
            _BINS.pop(next(iter(_BINS)))
        hit = _BINS[key] = (bins, starts)
    return hit


_BINS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


@numba.njit(cache=True, nogil=True)
def _clearing_pass(profile: np.ndarray, fingers: np.ndarray, usable: np.ndarray, bins: np.ndarray,
                   starts: np.ndarray, clearance: float, out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """``first_clearing_profile``'s loop: per row, the openings in order; an opening clears when, in each bin
    its links occupy (``bins[starts[o]:starts[o + 1]]``), both sides' link value is >= the row's value +
    ``clearance`` (a -inf profile value always passes, a +inf link value too)."""
    n_rows = profile.shape[0]
    n_open = fingers.shape[0]
    for r in range(n_rows):
        for o in range(n_open):
            if not usable[o]:
                continue
            ok = True
            for k in range(starts[o], starts[o + 1]):
                b = bins[k]
                if fingers[o, b, 0] < profile[r, b, 0] + clearance or fingers[o, b, 1] < profile[r, b, 1] + clearance:
                    ok = False
                    break
            if ok:
                out[r] = o
                break


def clearing_starts(points_world: np.ndarray, T_world_palm: np.ndarray, table: object, spreads: tuple[str, ...],
                    half_width: float, rule: str, clearance: float) -> np.ndarray:
    """(R, S) index into the table's openings of the most closed opening at which the fingertips clear the
    target's points (N, 3) [m] at each palm pose (R, 4, 4), per spread; -1 where none does. ``table``: the
    search's ``HandTable`` (``bounds``, ``reaches``, and for ``rule == "profile"`` ``edges`` and
    ``profiles``); ``rule``: ``profile`` or ``reach`` (module docstring)."""
    T = np.asarray(T_world_palm, dtype=np.float64).reshape(-1, 4, 4)
    start = np.full((T.shape[0], len(spreads)), -1, dtype=np.int64)
    if rule == "profile":
        # what lies beyond the points along out is unseen (the far side, the part below an object's widest
        # section): take it as at least as wide as the points in front of it
        edges = table.edges  # type: ignore[attr-defined]
        profile = object_profile(points_world, T, edges, half_width, accumulate=True)
        for s, spread in enumerate(spreads):
            start[:, s] = first_clearing_profile(profile, table.profiles[spread],  # type: ignore[attr-defined]
                                                 table.bounds[spread], clearance)  # type: ignore[attr-defined]
        return start
    if rule != "reach":
        raise ValueError(f"aperture rule must be 'profile' or 'reach', got {rule!r}")
    # one extent for all spreads: at every opening some spread's fingertips could clear (the larger bounds per
    # side); an opening that cannot clear for a spread fails that spread's test whatever its extent
    bounds_any = np.max(np.stack([table.bounds[spread] for spread in spreads]), axis=0)  # type: ignore[attr-defined]
    reaches = table.reaches  # type: ignore[attr-defined]
    extent = object_extent(points_world, T, reaches, half_width, bounds_any, clearance)
    for s, spread in enumerate(spreads):
        start[:, s] = first_clearing(extent, table.bounds[spread], clearance)  # type: ignore[attr-defined]
    return start
