"""The ``selection`` service: verb ``score`` (Candidates -> P(good) and the ranking, best first): the logistic
model on local point-cloud features (seed 001), or the random baseline."""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stairgrasp import protocol as p

from ..robot_model.hand import Sphere
from ..robot_model.hand_geometry import HandGeometry
from ..robots import RobotCache
from ..runtime import BuildContext, CallContext, Caller, Service, Verb
from .errors import SelectionError
from .features import CloudIndex, FeatureConfig, compute_features, feature_names, feature_set_config
from .model import load_model, score
from .ranking import random_ranking, ranking_by_score

__all__ = ["CONFIG", "SHIPPED_MODEL_PATH", "SelectionHandler", "SelectionServiceConfig", "build"]

log = logging.getLogger(__name__)
SHIPPED_MODEL_PATH = Path(__file__).parent / "model" / "selection.json"


@dataclass(frozen=True)
class SelectionServiceConfig:
    """The selection service's component config: the model file (None = the shipped one, rebuilt by
    ``stairgrasp train selection``) and the feature tuning settings (workers, blocks). Which features are
    computed is the model file's ``feature_set`` (``features.FEATURE_SETS``), not this config: the service
    refuses a model whose feature set or names it does not compute."""

    model: Path | None = None
    features: FeatureConfig = field(default_factory=FeatureConfig)


CONFIG = SelectionServiceConfig


class SelectionHandler:
    def __init__(self, robots: RobotCache, model_path: Path = SHIPPED_MODEL_PATH,
                 features: FeatureConfig = FeatureConfig()) -> None:
        self.robots = robots
        self.model = load_model(model_path)
        self.model_hash = hashlib.sha256(Path(model_path).read_bytes()).hexdigest()
        self.features = feature_set_config(self.model.feature_set, features)
        if tuple(self.model.feature_names) != tuple(feature_names(self.features)):
            raise SelectionError(f"the model at {model_path} expects features {self.model.feature_names}, "
                                 f"the service computes {feature_names(self.features)} for its feature set "
                                 f"{self.model.feature_set!r}")

    def warm_up(self) -> float:
        """Run the feature kernels (compiled, numba) once on a small made-up scene and hand, so that loading or
        compiling them happens when the service is built, not inside a request's budget; returns [ms]."""
        t0 = time.perf_counter()
        rng = np.random.default_rng(0)
        cloud = rng.normal(scale=0.03, size=(200, 3)) + np.array([0.6, 0.0, 0.8])
        T = np.repeat(np.eye(4)[None], 2, axis=0)
        T[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # palm down over the points
        T[:, :3, 3] = [[0.6, 0.0, 0.86], [0.61, 0.01, 0.86]]
        geom = HandGeometry(Sphere(0.05, 0.05), Sphere(0.10, 0.10), 0.01, 0.10, 0.05)  # BarrettHand-like sizes
        compute_features(CloudIndex(cloud), T, geom, self.features, openings=np.array([0.2, 0.4]),
                         labels=np.zeros(len(cloud), np.int32))
        return (time.perf_counter() - t0) * 1e3

    def score(self, request: p.ScoreRequest, ctx: CallContext) -> p.Scores:
        if request.ranker == "random":
            return self._random(request)
        robot = self.robots.get(request.robot)
        c = request.candidates
        names = list(feature_names(self.features))
        if len(c) == 0:
            return p.Scores(feature_names=names, features=np.zeros((0, len(names)), np.float32),
                            p_good=np.zeros(0, np.float32), order=np.zeros(0, np.int32), model_hash=self.model_hash)
        t0 = time.perf_counter()
        geom = HandGeometry.from_hand(robot.hand)
        X = compute_features(CloudIndex(np.asarray(request.cloud.points, np.float64)), np.asarray(c.T_world_palm),
                             geom, self.features, openings=np.asarray(c.opening, np.float64),
                             labels=None if request.labels is None else np.asarray(request.labels))
        p_good = np.clip(score(self.model, X), 0.0, 1.0)
        sent = p_good.astype(np.float32)
        order = ranking_by_score(sent)  # the order of the scores as sent: the argsort a receiver would compute
        ms = (time.perf_counter() - t0) * 1e3
        ctx.log.scalar("timings/score", ms)
        if ctx.log.enabled:
            colors = np.stack([255 * (1 - p_good), 255 * p_good, np.full_like(p_good, 60)], 1).astype(np.uint8)
            ctx.log.points("world/candidates/scored", c.T_world_palm[:, :3, 3], colors=colors, radii=0.006)
            best = int(np.argmax(p_good))
            ctx.log.text("best candidate features: " + ", ".join(f"{n}={v:.3g}" for n, v in zip(names, X[best])))
        return p.Scores(feature_names=names, features=X.astype(np.float32), p_good=sent,
                        order=order.astype(np.int32), model_hash=self.model_hash)

    def _random(self, request: p.ScoreRequest) -> p.Scores:
        """The random baseline: P(good) 0.5 for every candidate, a seeded uniform order; no features, no model."""
        n = len(request.candidates)
        order = random_ranking(np.ones(n, dtype=bool), request.seed)
        return p.Scores(feature_names=[], features=np.zeros((n, 0), np.float32), p_good=np.full(n, 0.5, np.float32),
                        order=order.astype(np.int32), model_hash="")


def build(ctx: BuildContext, config: SelectionServiceConfig = SelectionServiceConfig()) -> Service:
    caller = Caller(ctx.session)
    handler = SelectionHandler(RobotCache(caller, ctx.builtin_robots),
                               SHIPPED_MODEL_PATH if config.model is None else Path(config.model), config.features)
    log.debug("selection: compiled kernels warmed in %.0f ms", handler.warm_up())  # not on the first request
    return Service(ctx.session, "selection", ctx.instance,
                   [Verb("score", p.ScoreRequest, handler.score)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   model_hashes={"selection": handler.model_hash}, closers=[caller.close])
