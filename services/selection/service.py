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

__all__ = ["CONFIG", "HAND_MODELS_DIR", "SHIPPED_MODEL_PATH", "SelectionHandler", "SelectionServiceConfig", "build",
           "hand_model_paths"]

log = logging.getLogger(__name__)
SHIPPED_MODEL_PATH = Path(__file__).parent / "model" / "selection.json"
HAND_MODELS_DIR = Path(__file__).parent / "model" / "hands"
"""Shipped models of hands other than the default model's: ``<hand name>.json`` (``stairgrasp train selection
--robot ROBOT``); held-out sets beside them end in ``_holdout.json``."""


@dataclass(frozen=True)
class SelectionServiceConfig:
    """The selection service's component config: the model file (None = the shipped one, rebuilt by
    ``stairgrasp train selection``) and the feature tuning settings (workers, blocks). Which features are
    computed is the model file's ``feature_set`` (``features.FEATURE_SETS``), not this config: the service
    refuses a model whose feature set or names it does not compute.

    ``hand_models``: models of particular hands (None = every ``HAND_MODELS_DIR/<hand>.json``); each file's
    metadata names the hand it was trained for (``hand``), and a request whose robot has that hand (its
    description's hand model name) is scored by it; any other hand by ``model``."""

    model: Path | None = None
    features: FeatureConfig = field(default_factory=FeatureConfig)
    hand_models: tuple[Path, ...] | None = None


CONFIG = SelectionServiceConfig


@dataclass(frozen=True)
class _Model:
    """A loaded model, its file's hash and the feature configuration it is computed with."""

    model: object
    hash: str
    features: FeatureConfig


def _load(path: Path, features: FeatureConfig) -> _Model:
    model = load_model(path)
    config = feature_set_config(model.feature_set, features)
    if tuple(model.feature_names) != tuple(feature_names(config)):
        raise SelectionError(f"the model at {path} expects features {model.feature_names}, the service computes "
                             f"{feature_names(config)} for its feature set {model.feature_set!r}")
    return _Model(model, hashlib.sha256(Path(path).read_bytes()).hexdigest(), config)


def hand_model_paths(directory: Path = HAND_MODELS_DIR) -> tuple[Path, ...]:
    """The hand models shipped in ``directory`` (not their held-out sets), sorted."""
    if not directory.is_dir():
        return ()
    return tuple(sorted(f for f in directory.glob("*.json") if not f.name.endswith("_holdout.json")))


class SelectionHandler:
    def __init__(self, robots: RobotCache, model_path: Path = SHIPPED_MODEL_PATH,
                 features: FeatureConfig = FeatureConfig(), hand_models: tuple[Path, ...] | None = None) -> None:
        self.robots = robots
        default = _load(model_path, features)
        self.model, self.model_hash, self.features = default.model, default.hash, default.features
        self._default = default
        self.by_hand: dict[str, _Model] = {}
        for path in hand_model_paths() if hand_models is None else hand_models:
            m = _load(Path(path), features)
            hand = (m.model.metadata or {}).get("hand")
            if not isinstance(hand, str) or not hand:
                raise SelectionError(f"the hand model at {path} does not name its hand (metadata 'hand')")
            if hand in self.by_hand:
                raise SelectionError(f"two models for hand {hand!r}: {path} and another")
            self.by_hand[hand] = m

    def model_for(self, hand: str) -> _Model:
        """The model that scores a robot with hand ``hand`` (its name): the hand's own, else the default."""
        return self.by_hand.get(hand, self._default)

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
        for m in (self._default, *self.by_hand.values()):
            X = compute_features(CloudIndex(cloud), T, geom, m.features, openings=np.array([0.2, 0.4]),
                                 labels=np.zeros(len(cloud), np.int32), standoffs=np.zeros(2),
                                 spread_share=np.zeros(2))
            score(m.model, X)
        return (time.perf_counter() - t0) * 1e3

    def score(self, request: p.ScoreRequest, ctx: CallContext) -> p.Scores:
        if request.ranker == "random":
            return self._random(request)
        robot = self.robots.get(request.robot)
        chosen = self.model_for(robot.hand.name)
        c = request.candidates
        names = list(feature_names(chosen.features))
        if len(c) == 0:
            return p.Scores(feature_names=names, features=np.zeros((0, len(names)), np.float32),
                            p_good=np.zeros(0, np.float32), order=np.zeros(0, np.int32), model_hash=chosen.hash)
        t0 = time.perf_counter()
        geom = HandGeometry.from_hand(robot.hand)
        X = compute_features(CloudIndex(np.asarray(request.cloud.points, np.float64)), np.asarray(c.T_world_palm),
                             geom, chosen.features, openings=np.asarray(c.opening, np.float64),
                             labels=None if request.labels is None else np.asarray(request.labels),
                             standoffs=np.asarray(c.standoff, np.float64),
                             spread_share=_spread_shares(robot.hand.spread_names, c.spreads, c.spread))
        p_good = np.clip(score(chosen.model, X), 0.0, 1.0)
        sent = p_good.astype(np.float32)
        order = ranking_by_score(sent)  # the order of the scores as sent: the argsort a receiver would compute
        ms = (time.perf_counter() - t0) * 1e3
        ctx.log.scalar("timings/score", ms)
        if ctx.log.enabled:
            colors = np.stack([255 * (1 - p_good), 255 * p_good, np.full_like(p_good, 60)], 1).astype(np.uint8)
            ctx.log.points("world/candidates/scored", c.T_world_palm[:, :3, 3], colors=colors, radii=0.006)
            best = int(np.argmax(p_good))
            _log_top_hands(ctx, np.asarray(c.T_world_palm), p_good, order[:TOP_HANDS], geom)
            ctx.log.text("best candidate features: " + ", ".join(f"{n}={v:.3g}" for n, v in zip(names, X[best])))
        return p.Scores(feature_names=names, features=X.astype(np.float32), p_good=sent,
                        order=order.astype(np.int32), model_hash=chosen.hash)

    def _random(self, request: p.ScoreRequest) -> p.Scores:
        """The random baseline: P(good) 0.5 for every candidate, a seeded uniform order; no features, no model."""
        n = len(request.candidates)
        order = random_ranking(np.ones(n, dtype=bool), request.seed)
        return p.Scores(feature_names=[], features=np.zeros((n, 0), np.float32), p_good=np.full(n, 0.5, np.float32),
                        order=order.astype(np.int32), model_hash="")


TOP_HANDS = 5  # the best candidates drawn as hands in a request's recording


def _spread_shares(hand_spreads: tuple[str, ...], wire_spreads: list[str], index: np.ndarray) -> np.ndarray:
    """(M,) each candidate's spread (``index`` into the request's ``wire_spreads`` names) as its index among the
    hand's spreads over the last index: the grasp features' ``spread_share`` (``grasp_features.py``). A spread
    name the hand does not have is a ``bad_request``."""
    position = {n: i for i, n in enumerate(hand_spreads)}
    unknown = [n for n in wire_spreads if n not in position]
    if unknown:
        raise p.ProtocolError(p.ErrorCode.BAD_REQUEST,
                              f"spreads {unknown} are not the robot hand's {list(hand_spreads)}", stage="selection")
    share = np.array([position[n] for n in wire_spreads], dtype=np.float64) / max(1, len(hand_spreads) - 1)
    return share[np.asarray(index, dtype=np.int64)] if len(share) else np.zeros(len(index))


def _log_top_hands(ctx: CallContext, T_world_palm: np.ndarray, p_good: np.ndarray, top: np.ndarray,
                   geom: HandGeometry) -> None:
    """The best candidates as hands in the recording (``world/candidates/top/<rank>``): the palm frame, a box of
    the hand's half-height across the palm and its fingertip extension along out, and a label with P(good)."""
    import rerun as rr

    h, reach = float(geom.hand_half_height), float(geom.fingertip_extension_open)
    for rank, i in enumerate(np.asarray(top, np.int64).tolist()):
        T = T_world_palm[i]
        ctx.log.raw(f"world/candidates/top/{rank}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
                    rr.Boxes3D(centers=[[0.0, 0.0, reach / 2]], half_sizes=[[h, h / 2, reach / 2]],
                               labels=[f"#{rank} candidate {i}: P(good) {p_good[i]:.2f}"],
                               colors=[[int(255 * (1 - p_good[i])), int(255 * p_good[i]), 60]]),
                    rr.Arrows3D(origins=[[0.0, 0.0, 0.0]], vectors=[[0.0, 0.0, reach]], colors=[[80, 160, 255]]))


def build(ctx: BuildContext, config: SelectionServiceConfig = SelectionServiceConfig()) -> Service:
    caller = Caller(ctx.session)
    handler = SelectionHandler(RobotCache(caller, ctx.builtin_robots),
                               SHIPPED_MODEL_PATH if config.model is None else Path(config.model), config.features,
                               config.hand_models)
    log.debug("selection: compiled kernels warmed in %.0f ms", handler.warm_up())  # not on the first request
    return Service(ctx.session, "selection", ctx.instance,
                   [Verb("score", p.ScoreRequest, handler.score)],
                   workers=ctx.node.workers, max_queue=ctx.node.max_queue, recorder=ctx.recorder,
                   model_hashes={"selection": handler.model_hash,
                                 **{f"selection:{h}": m.hash for h, m in handler.by_hand.items()}},
                   closers=[caller.close])
