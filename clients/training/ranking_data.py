"""The ranking model's data at scale: labelled fast trials of the search's own candidates, one shard a scene.

Issue #28 item 3 (docs/training.md "The ranking model's data"). Each scene ``index`` of a seed:

1. the scene (``ranking_scene``): seven scenes in ten hold one object of ``shapes.BROAD_SHAPES`` (the 11
   training classes and the large, light, compliant, ring, shell and low ones; class ``index mod 16``); three
   in ten hold 3-8 objects drawn from the same classes, placed close together or touching (gap 0-2 cm,
   clutter placement); with ``classes="bulky"`` the classes are ``shapes.BULKY_SHAPES`` (class ``index mod
   19``). Never a benchmark class or builder. Its generators are the children of
   ``SeedSequence([seed, RANKING_STREAM, index])``;
2. capture -> perceive -> the search's candidates (mode ``full``), as the services compute them
   (``clients/simloop.py``);
3. candidates tried in the seeded order stratified over the grasp points (``simloop.stratified_order``), each as
   a fast trial from the same reset, until ``max_trials`` simulated trials (an unreachable pre-grasp is no
   trial and gets no label), or ``give_up_after`` trials without a held one. With a ``guide`` model, its
   ``guide_top`` best candidates (``simloop.score_candidates``, as the service ranks them) are tried first: the
   picks a ranker makes, the held ones and the near misses, are what a ranker must tell apart (hard examples, as
   an active learner collects them); the summary's ``guided_rows`` counts the shard's first rows that are those;
4. labels: ``held`` at the hand's pad friction (robot.xml's 0.8) and, for a held candidate, the same trial at
   pad friction ``low_pad_friction`` (0.5) in a second world of the same scene and seed: ``robust`` = held at
   both (Dex-Net's robustness label, here over the friction the bench's second pass uses). In clutter a label
   is "an object was held" (the clutter suites' test).

A shard (``shard_<index>.npz``, compressed, no pickles) keeps everything a feature needs, so that features can
be recomputed without simulating again: the cloud (float32, as on the wire), perception's per-point segment
labels, the support plane, the grasp points; and for every tried candidate its palm pose, joints, spread,
opening, standoff, grasp point, the trial's outcome (held, lifted, failure) and the robust label; plus the
``full`` features as the service computes them today and a JSON summary. A shard depends only on (seed, index,
config), so ``generate`` gives the same files for any ``jobs``, and skips the shards a folder already holds
(a run can be resumed; a shard of another configuration is refused).
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import multiprocessing
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CLASS_SETS", "FAILURES", "RANKING_STREAM", "RankingDataConfig", "RankingDataError", "Shard", "generate",
           "load_shard", "load_shards", "ranking_scene", "scene_shard"]

log = logging.getLogger(__name__)

RANKING_STREAM = 7
"""Seed-sequence branch of the ranking data's scenes (the selection data use 0, held-out sets 1)."""
FAILURES = ("", "pregrasp", "trajectory", "close", "lift", "shake")
"""A trial's failure stage, coded by its index (0 = none: held)."""
_FORMAT = "stairgrasp.selection.ranking-shard"
_VERSION = 1


CLASS_SETS = ("broad", "bulky")
"""The ``RankingDataConfig.classes`` names (``shapes.BROAD_SHAPES``, ``shapes.BULKY_SHAPES``)."""


class RankingDataError(ValueError):
    """A data request or a shard is malformed."""


@dataclass(frozen=True)
class RankingDataConfig:
    """How the data are generated (module docstring).

    Attributes:
        max_trials: simulated trials a scene at most; max_attempts: candidates tried at most (unreachable
            pre-grasps included); give_up_after: trials without a held one before a scene stops.
        clutter_share: the share of scenes with several objects (scene ``index mod 10 < 10 * share`` from
            the top: indices 7, 8, 9 of every ten at 0.3); objects: their number, inclusive range; gap: their
            placement gap range [m].
        low_pad_friction: the pad friction of the robustness trial (0 = no robustness trial).
        guide: a selection model file whose ``guide_top`` best candidates a scene tries first ("" = none; step 3).
        classes: the single objects' and the clutter's classes: ``"broad"`` (``shapes.BROAD_SHAPES``) or
            ``"bulky"`` (``shapes.BULKY_SHAPES``: those and the bulky solids).
    """

    max_trials: int = 40
    max_attempts: int = 120
    give_up_after: int = 20
    clutter_share: float = 0.3
    objects: tuple[int, int] = (3, 8)
    gap: tuple[float, float] = (0.0, 0.02)
    low_pad_friction: float = 0.5
    guide: str = ""
    guide_top: int = 10
    classes: str = "broad"

    def __post_init__(self) -> None:
        if self.classes not in CLASS_SETS:
            raise RankingDataError(f"classes must be one of {sorted(CLASS_SETS)}, got {self.classes!r}")
        if self.max_trials < 1 or self.max_attempts < self.max_trials or self.give_up_after < 1:
            raise RankingDataError(f"need max_trials >= 1, max_attempts >= max_trials, give_up_after >= 1: {self}")
        if not 0.0 <= self.clutter_share <= 1.0 or not 2 <= self.objects[0] <= self.objects[1] <= 10:
            raise RankingDataError(f"clutter_share in [0, 1] and objects within [2, 10]: {self}")
        if not 0.0 <= self.gap[0] <= self.gap[1] <= 0.05 or not 0.0 <= self.low_pad_friction <= 1.0:
            raise RankingDataError(f"gap within [0, 0.05] m and low_pad_friction in [0, 1]: {self}")
        if self.guide and not 1 <= self.guide_top <= self.max_attempts:
            raise RankingDataError(f"guide_top must be in [1, max_attempts]: {self}")
        if self.guide and not Path(self.guide).is_file():
            raise RankingDataError(f"guide model {self.guide!r} is not a file")

    def is_clutter(self, index: int) -> bool:
        return index % 10 >= 10 - round(10 * self.clutter_share)


@dataclass(frozen=True, eq=False)
class Shard:
    """One scene's data (module docstring); arrays as stored. ``k`` tried candidates, ``n`` cloud points.

    Attributes:
        cloud: (n, 3) float32 world points [m]; point_segment: (n,) int32 (-1 = support or none).
        plane: (4,) the support plane (normal (3,), offset [m]); grasp_points: (g, 3) [m].
        T_world_palm: (k, 4, 4); q: (k, n_arm + n_hand) [rad]; spread: (k,) names; opening: (k,);
        standoff: (k,) [m]; point_index: (k,) the grasp point; candidate: (k,) index in the search's list.
        held, lifted: (k,) int8 at robot.xml's pad friction; failure: (k,) int8 into ``FAILURES``;
        robust: (k,) int8, held at both frictions (-1: no robustness trial was run).
        X_full: (k, F) the ``full`` features as the service computes them at generation time.
        summary: scene, classes, counts, world seed, and the configuration.
    """

    cloud: np.ndarray
    point_segment: np.ndarray
    plane: np.ndarray
    grasp_points: np.ndarray
    T_world_palm: np.ndarray
    q: np.ndarray
    spread: np.ndarray
    opening: np.ndarray
    standoff: np.ndarray
    point_index: np.ndarray
    candidate: np.ndarray
    held: np.ndarray
    lifted: np.ndarray
    failure: np.ndarray
    robust: np.ndarray
    X_full: np.ndarray
    summary: dict[str, Any]

    @property
    def labelled(self) -> np.ndarray:
        """(k,) bool: the trials that simulated (an unreachable pre-grasp has no label)."""
        return self.failure != FAILURES.index("pregrasp")


_ARRAYS = ("cloud", "point_segment", "plane", "grasp_points", "T_world_palm", "q", "spread", "opening", "standoff",
           "point_index", "candidate", "held", "lifted", "failure", "robust", "X_full")


def ranking_scene(seed: int, index: int, config: RankingDataConfig = RankingDataConfig()) -> tuple[Any, int, list[str]]:
    """Scene ``index`` of the seed's ranking data: (``Scene``, world seed, the objects' class names)."""
    from stairgrasp.adapters.stair2.scene import SceneError, place_objects, scene_from_dict
    from stairgrasp.clients.catalogue import scene_document
    from stairgrasp.clients.training.shapes import BROAD_SHAPES, BULKY_SHAPES

    shapes = BULKY_SHAPES if config.classes == "bulky" else BROAD_SHAPES
    object_seq, world_seq = np.random.SeedSequence([int(seed), RANKING_STREAM, int(index)]).spawn(2)
    rng = np.random.default_rng(object_seq)
    world_seed = int(world_seq.generate_state(1)[0])
    if not config.is_clutter(index):
        cls = shapes[index % len(shapes)]
        doc = scene_document(f"rank_{seed}_{index}", [{"name": cls.name, **cls.build(rng)}])
        return scene_from_dict(doc), world_seed, [cls.name]
    n = int(rng.integers(config.objects[0], config.objects[1] + 1))
    picked = [shapes[int(k)] for k in rng.integers(len(shapes), size=n)]
    objs = [{"name": f"{c.name}_{k}", **c.build(rng)} for k, c in enumerate(picked)]
    gap = round(float(rng.uniform(*config.gap)), 4)
    while True:  # objects that do not fit the region are left out, the last drawn first
        scene = scene_from_dict(scene_document(f"rank_{seed}_{index}_x{len(objs)}", objs, mode="clutter", gap=gap))
        try:
            place_objects(scene, np.random.default_rng(world_seed))
            return scene, world_seed, [c.name for c in picked[:len(objs)]]
        except SceneError:
            if len(objs) <= 2:
                raise
            objs = objs[:-1]


def scene_shard(seed: int, index: int, config: RankingDataConfig = RankingDataConfig()) -> Shard:
    """Generate, try and label the candidates of one scene (module docstring, steps 1-4)."""
    import dataclasses

    from stairgrasp.adapters.stair2.scene import SceneError
    from stairgrasp.adapters.stair2.world import SimWorld, WorldError
    from stairgrasp.clients.simloop import candidates, capture, stair2_robot, stratified_order, try_candidates
    from stairgrasp.services.perception import PerceptionError

    robot = stair2_robot()
    summary: dict[str, Any] = {"seed": int(seed), "scene": int(index), "world_seed": 0,
                               "config": _config_dict(config)}
    try:
        scene, world_seed, classes = ranking_scene(seed, index, config)
        summary.update(classes=classes, world_seed=world_seed,
                       **{"class": classes[0] if len(classes) == 1 else "clutter"})
        world = SimWorld(scene, seed=world_seed)
    except (SceneError, WorldError) as e:  # e.g. large objects that do not fit the region
        log.warning("ranking scene %d: %s", index, e)
        return _empty_shard({**summary, "error": f"scene: {e}"}, robot)
    low = None
    with world:
        try:
            view = capture(world)
        except PerceptionError as e:
            return _empty_shard({**summary, "error": f"perception: {e}"}, robot)
        if len(view.perception.grasp_points) == 0:  # the search would refuse an empty request
            return _empty_shard({**summary, "error": "perception: no grasp points"}, robot)
        cands = candidates(view, robot, "full")
        order = stratified_order(np.array([c.point_index for c in cands], dtype=int),
                                 np.random.default_rng(world_seed))
        guided: list[int] = []
        if config.guide:
            guided = _guided(view, cands, robot, config)
            picked = set(guided)
            order = np.array(guided + [int(k) for k in order if int(k) not in picked], dtype=int)
        rows: list[tuple[int, int, int, int, int]] = []  # candidate, held, lifted, failure, robust
        trials = held_count = 0
        try:
            for k, r in try_candidates(world, world_seed, cands, order[:config.max_attempts]):
                failure = FAILURES.index(r.failure or "")
                robust = -1
                if r.failure != "pregrasp":
                    trials += 1
                    held_count += int(r.held)
                if r.held and config.low_pad_friction > 0:
                    if low is None:
                        low = SimWorld(dataclasses.replace(scene, pad_friction=config.low_pad_friction),
                                       seed=world_seed)
                    (_, r_low), = try_candidates(low, world_seed, cands, [k])
                    robust = int(r_low.held)
                rows.append((k, int(r.held), int(r.lifted), failure, robust))
                if trials >= config.max_trials or (held_count == 0 and trials >= config.give_up_after):
                    break
        finally:
            if low is not None:
                low.close()
        summary.update(candidates=len(cands), grasp_points=len(view.perception.grasp_points), attempts=len(rows),
                       trials=trials, held=held_count,
                       robust=sum(1 for r in rows if r[4] == 1),
                       **({"guided_rows": min(len(guided), len(rows)), "guide_sha256": _guide_digest(config.guide)}
                          if config.guide else {}))
        return _shard(view, cands, rows, robot, summary)


@functools.lru_cache(maxsize=2)
def _guide_model(path: str) -> Any:
    from stairgrasp.services.selection import load_model

    return load_model(path)


@functools.lru_cache(maxsize=2)
def _guide_digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _guided(view: Any, cands: Sequence[Any], robot: Any, config: RankingDataConfig) -> list[int]:
    """The guide model's ``guide_top`` best of ``cands``, best first (the service's order: ties by index)."""
    from stairgrasp.clients.simloop import score_candidates
    from stairgrasp.services.selection import ranking_by_score

    p = score_candidates(view, cands, robot, _guide_model(config.guide))
    return [int(k) for k in ranking_by_score(p)[:config.guide_top]]


def _config_dict(config: RankingDataConfig) -> dict[str, Any]:
    d = json.loads(json.dumps(asdict(config)))  # tuples as lists, as read back
    if not config.guide:  # unguided data keep the configuration they were written with
        d.pop("guide"), d.pop("guide_top")
    if config.classes == "broad":  # so do data of the broad classes
        d.pop("classes")
    return d


def _empty_shard(summary: dict[str, Any], robot: Any) -> Shard:
    from stairgrasp.services.selection import feature_names, feature_set_config

    nq = robot.model.n_arm + robot.model.n_hand
    f = len(feature_names(feature_set_config("full")))
    z = np.zeros(0)
    return Shard(np.zeros((0, 3), np.float32), np.zeros(0, np.int32), np.zeros(4), np.zeros((0, 3)),
                 np.zeros((0, 4, 4)), np.zeros((0, nq)), np.zeros(0, "<U16"), z, z, np.zeros(0, np.int32),
                 np.zeros(0, np.int32), np.zeros(0, np.int8), np.zeros(0, np.int8), np.zeros(0, np.int8),
                 np.zeros(0, np.int8), np.zeros((0, f)), {**summary, "candidates": 0, "trials": 0, "held": 0})


def _shard(view: Any, cands: Sequence[Any], rows: list[tuple[int, int, int, int, int]], robot: Any,
           summary: dict[str, Any]) -> Shard:
    from stairgrasp.clients.simloop import wire_features

    idx = np.array([r[0] for r in rows], dtype=np.int32)
    chosen = [cands[int(k)] for k in idx]
    T = np.array([c.T_world_palm for c in chosen], np.float64).reshape(-1, 4, 4)
    opening = np.array([c.opening for c in chosen], np.float64)
    labels = np.asarray(view.perception.point_segment, np.int32)
    X = wire_features(view.cloud, T, opening, robot.hand, feature_set="full", labels=labels)
    plane = view.perception.plane
    col = np.array(rows, dtype=np.int64).reshape(-1, 5)
    return Shard(
        cloud=np.asarray(view.cloud, np.float32), point_segment=labels,
        plane=np.concatenate([np.asarray(plane.normal, np.float64), [float(plane.offset)]]),
        grasp_points=np.asarray(view.perception.grasp_points.points_world, np.float64).reshape(-1, 3),
        T_world_palm=T, q=np.array([c.q for c in chosen], np.float64).reshape(len(chosen), -1),
        spread=np.array([c.spread for c in chosen], dtype="<U16"), opening=opening,
        standoff=np.array([c.standoff for c in chosen], np.float64),
        point_index=np.array([c.point_index for c in chosen], np.int32), candidate=idx,
        held=col[:, 1].astype(np.int8), lifted=col[:, 2].astype(np.int8), failure=col[:, 3].astype(np.int8),
        robust=col[:, 4].astype(np.int8), X_full=X, summary=summary)


def shard_path(directory: Path, index: int) -> Path:
    return Path(directory) / f"shard_{int(index):05d}.npz"


def save_shard(shard: Shard, path: Path) -> None:
    """Write ``shard`` (an ``.npz`` of its arrays and its summary as JSON) atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps({"format": _FORMAT, "version": _VERSION,
                                                         **shard.summary})),
                            **{k: getattr(shard, k) for k in _ARRAYS})
    tmp.replace(path)


def load_shard(path: Path) -> Shard:
    """A shard written by ``save_shard``; ``RankingDataError`` if the file is not one or is inconsistent."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in _ARRAYS}
    except (OSError, ValueError, KeyError, RecursionError) as e:
        raise RankingDataError(f"{path}: not a ranking shard ({e})") from None
    if not isinstance(meta, dict) or meta.pop("format", None) != _FORMAT or meta.pop("version", None) != _VERSION:
        raise RankingDataError(f"{path}: not a ranking shard of format {_FORMAT!r} version {_VERSION}")
    k = len(arrays["held"])
    per_row = ("T_world_palm", "q", "spread", "opening", "standoff", "point_index", "candidate", "lifted",
               "failure", "robust", "X_full")
    if any(len(arrays[a]) != k for a in per_row) or arrays["T_world_palm"].shape[1:] != (4, 4) \
            or len(arrays["point_segment"]) != len(arrays["cloud"]) or arrays["plane"].shape != (4,):
        raise RankingDataError(f"{path}: arrays of inconsistent lengths")
    for a in ("cloud", "T_world_palm", "q", "opening", "standoff", "X_full"):
        if not np.all(np.isfinite(arrays[a])):
            raise RankingDataError(f"{path}: {a} is not finite")
    if not (np.isin(arrays["held"], (0, 1)).all() and np.isin(arrays["robust"], (-1, 0, 1)).all()
            and ((arrays["failure"] >= 0) & (arrays["failure"] < len(FAILURES))).all()):
        raise RankingDataError(f"{path}: labels out of range")
    return Shard(**arrays, summary=meta)


def _job(args: tuple[int, int, RankingDataConfig, str]) -> tuple[int, dict[str, Any]]:
    seed, index, config, directory = args
    shard = scene_shard(seed, index, config)
    save_shard(shard, shard_path(Path(directory), index))
    return index, shard.summary


def generate(directory: Path, seed: int = 0, n_scenes: int = 1000, jobs: int = 1,
             config: RankingDataConfig = RankingDataConfig(), first: int = 0) -> list[dict[str, Any]]:
    """Write the shards of scenes ``first .. first + n_scenes - 1`` of a seed into ``directory`` (``jobs``
    spawned worker processes), skipping those already there (checked to be of this seed and configuration).
    Returns the scenes' summaries in scene order."""
    if n_scenes < 1 or jobs < 1 or first < 0:
        raise RankingDataError(f"need n_scenes >= 1, jobs >= 1, first >= 0; got {n_scenes}, {jobs}, {first}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    want = _config_dict(config)
    summaries: dict[int, dict[str, Any]] = {}
    todo = []
    for i in range(first, first + n_scenes):
        path = shard_path(directory, i)
        if path.exists():
            s = load_shard(path).summary
            if s.get("seed") != seed or s.get("config") != want:
                raise RankingDataError(f"{path} is of another seed or configuration; use another folder")
            summaries[i] = s
        else:
            todo.append((int(seed), i, config, str(directory)))
    if todo:
        log.info("ranking data: %d scenes to generate, %d already there", len(todo), len(summaries))
        if jobs == 1:
            done = map(_job, todo)
            summaries.update(done)
        else:
            with multiprocessing.get_context("spawn").Pool(jobs) as pool:
                for i, s in pool.imap_unordered(_job, todo, chunksize=1):
                    summaries[i] = s
    return [summaries[i] for i in sorted(summaries)]


def load_shards(directory: Path) -> list[Shard]:
    """Every shard in ``directory``, in scene order."""
    paths = sorted(Path(directory).glob("shard_*.npz"))
    if not paths:
        raise RankingDataError(f"{directory}: no ranking shards (shard_*.npz)")
    return [load_shard(p) for p in paths]
