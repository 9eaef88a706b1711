"""The componentwise orthogonal grasp planner (seed 002 section III).

1. Draw ``n_subsets`` random subsets of ``subset_size`` points (seed 002: 60 subsets of 3) and fit each a 3-D
   line: its principal axis through its centroid.
2. Repeat until no model is eliminated:
   let each point be "captured" by the model with the least squared distance; drop the models capturing
   fewer than ``prune_ratio`` (seed 002: 1/4) of the best model's count; refit each survivor to its captured
   points (our choice, so that a model is the principal axis of the points it explains) and merge highly
   similar models (see ``_merge``; the merged model is refitted to the union of their points).
3. The best model (most points) gives the component. Its points may include spurious pieces of other
   subcomponents crossed by the line; these are removed by self-tuning spectral clustering (seed 002 citing
   Zelnik-Manor & Perona): groups smaller than ``prune_ratio`` of the largest group are dropped (the same
   ratio, so the clean-up adds no free parameter; a clean elongated bar that spectral clustering splits into
   comparable pieces keeps all of them).
4. The orthogonal planner runs on the cleaned points.

Everything is seeded and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stairgrasp.services.robot_model.hand_geometry import HandGeometry

from .errors import SearchError
from .orthogonal import OrthogonalConfig, PalmTarget, orthogonal_grasps
from .spectral import SpectralConfig, self_tuning_spectral

__all__ = ["Component", "ComponentwiseConfig", "LineModel", "best_component", "componentwise_grasps",
           "line_models"]


@dataclass(frozen=True)
class ComponentwiseConfig:
    """Settings (seed 002 section III.B defaults; ``merge_*`` are ours, the seed gives none).

    Attributes:
        subset_size: points per RANSAC subset (seed: 3).
        n_subsets: subsets drawn (seed: 60).
        prune_ratio: models capturing fewer than this fraction of the best are dropped (seed: 1/4).
        merge_angle: largest angle between merged model directions [rad] (20 deg).
        merge_distance: least centroid-to-other-line reach for merging [m] (2 cm, about a bar's half-width
            for BarrettHand-sized parts; a model's own thickness widens it).
        max_iterations: cap on the merge / capture / prune rounds.
        refit: refit each model to its captured points every round (True, our choice: without it, the
            3-point lines stay noisy and many parallel ones survive, each holding a slab of one bar).
        spectral: the clean-up's settings; orthogonal: the final planner's.
    """

    subset_size: int = 3
    n_subsets: int = 60
    prune_ratio: float = 0.25
    merge_angle: float = float(np.deg2rad(20.0))
    merge_distance: float = 0.02
    max_iterations: int = 100
    refit: bool = True
    spectral: SpectralConfig = field(default_factory=SpectralConfig)
    orthogonal: OrthogonalConfig = field(default_factory=OrthogonalConfig)

    def __post_init__(self) -> None:
        if self.subset_size < 2 or self.n_subsets < 1 or self.max_iterations < 1:
            raise SearchError("need subset_size >= 2, n_subsets >= 1 and max_iterations >= 1")
        if not 0.0 < self.prune_ratio < 1.0:
            raise SearchError(f"prune_ratio must lie in (0, 1), got {self.prune_ratio}")
        if not (0.0 <= self.merge_angle <= np.pi / 2 and self.merge_distance >= 0.0):
            raise SearchError("merge_angle must lie in [0, pi/2] rad and merge_distance be >= 0 m")


@dataclass(frozen=True)
class LineModel:
    """A 3-D line: ``centroid`` (3,) [m] and unit ``direction`` (3,)."""

    centroid: np.ndarray
    direction: np.ndarray


@dataclass(frozen=True)
class Component:
    """The chosen subcomponent.

    Attributes:
        points: (K, 3) cleaned component points [m]; indices: (K,) their rows in the input.
        line: the best line model.
        models: all surviving line models; labels: (N,) the model capturing each input point.
    """

    points: np.ndarray
    indices: np.ndarray
    line: LineModel
    models: tuple[LineModel, ...]
    labels: np.ndarray


def _fit_line(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    return c, vt[0]


def _sq_dist(points: np.ndarray, centroids: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Squared point-to-line distances (N, L)."""
    d = points[:, None, :] - centroids[None, :, :]
    along = np.einsum("nli,li->nl", d, directions)
    return np.maximum(np.einsum("nli,nli->nl", d, d) - along**2, 0.0)


def _merge(points: np.ndarray, supports: list[np.ndarray], config: ComponentwiseConfig
           ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Merge similar models (greedy, largest support first); returns centroids, directions and supports.

    Two lines are similar when their directions differ by less than ``merge_angle`` and each centroid lies
    within ``max(merge_distance, thickness)`` of the other line, ``thickness`` being the larger RMS distance
    of the two models' own points from their line (so that parallel slabs of one thick bar merge).
    """
    order = sorted(range(len(supports)), key=lambda i: -len(supports[i]))
    cos_max = np.cos(config.merge_angle)
    groups: list[list[int]] = []
    reps: list[tuple[np.ndarray, np.ndarray, float]] = []
    for i in order:
        c, d = _fit_line(points[supports[i]])
        rms = float(np.sqrt(np.mean(_sq_dist(points[supports[i]], c[None], d[None]))))
        for g, (rc, rd, rrms) in zip(groups, reps):
            if abs(d @ rd) < cos_max:
                continue
            reach = max(config.merge_distance, rms, rrms) ** 2
            if max(_sq_dist(c[None], rc[None], rd[None])[0, 0], _sq_dist(rc[None], c[None], d[None])[0, 0]) <= reach:
                g.append(i)
                break
        else:
            groups.append([i])
            reps.append((c, d, rms))
    merged = [np.unique(np.concatenate([supports[i] for i in g])) for g in groups]
    fitted = [_fit_line(points[s]) for s in merged]
    return np.array([f[0] for f in fitted]), np.array([f[1] for f in fitted]), merged


def line_models(points_world: np.ndarray, config: ComponentwiseConfig = ComponentwiseConfig(), seed: int = 0
                ) -> tuple[tuple[LineModel, ...], np.ndarray]:
    """Steps 1-2: the surviving line models and the (N,) index of the model capturing each point."""
    p = np.asarray(points_world, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise SearchError(f"componentwise planner needs finite (N, 3) points, got shape {p.shape}")
    if len(p) < max(config.subset_size, 3):
        raise SearchError(f"componentwise planner needs >= {max(config.subset_size, 3)} points, got {len(p)}")
    rng = np.random.default_rng(seed)
    supports = [rng.choice(len(p), size=config.subset_size, replace=False) for _ in range(config.n_subsets)]
    centroids, directions, supports = _merge(p, supports, config)
    for _ in range(config.max_iterations):
        labels = np.argmin(_sq_dist(p, centroids, directions), axis=1)
        counts = np.bincount(labels, minlength=len(supports))
        keep = counts >= config.prune_ratio * counts.max()
        if config.refit:
            # A model capturing fewer than 2 points cannot define a line.
            keep &= counts >= 2
            supports = [np.flatnonzero(labels == i) for i in np.flatnonzero(keep)]
            centroids, directions, supports = _merge(p, supports, config)
        else:
            centroids, directions = centroids[keep], directions[keep]
            supports = [s for s, k in zip(supports, keep) if k]
        if keep.all():
            break
    labels = np.argmin(_sq_dist(p, centroids, directions), axis=1)
    models = tuple(LineModel(c, d) for c, d in zip(centroids, directions))
    return models, labels


def best_component(points_world: np.ndarray, config: ComponentwiseConfig = ComponentwiseConfig(), seed: int = 0
                   ) -> Component:
    """Steps 1-3: the best model's points after the spectral clean-up."""
    p = np.asarray(points_world, dtype=float)
    models, labels = line_models(p, config, seed)
    counts = np.bincount(labels, minlength=len(models))
    best = int(np.argmax(counts))
    captured = np.flatnonzero(labels == best)
    groups = self_tuning_spectral(p[captured], config.spectral, seed).labels
    sizes = np.bincount(groups)
    kept = captured[sizes[groups] >= config.prune_ratio * sizes.max()]
    return Component(points=p[kept], indices=kept, line=models[best], models=models, labels=labels)


def componentwise_grasps(points_world: np.ndarray, hand_geom: HandGeometry,
                         config: ComponentwiseConfig = ComponentwiseConfig(), seed: int = 0,
                         support: tuple[np.ndarray, float] | None = None) -> tuple[Component, list[PalmTarget]]:
    """The component and the orthogonal planner's targets on it (see ``orthogonal_grasps``; ``support``: the
    support plane the component's points are completed down to)."""
    component = best_component(points_world, config, seed)
    return component, orthogonal_grasps(component.points, hand_geom, config.orthogonal, support)
