"""``stairgrasp train perception|selection``: rebuild the shipped models deterministically."""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "cmd_train"]


def cmd_train(args: argparse.Namespace) -> int:
    if args.what == "data":
        return _cmd_data(args)
    if args.what == "ranker":
        return _cmd_ranker(args)
    if args.what == "perception" and args.from_records:
        raise ValueError("--from-records trains the selection model, not perception")
    if args.records_weight < 1:
        raise ValueError("--records-weight must be at least 1")
    if args.from_records:  # before any simulation: a directory with no database is refused at once
        from stairgrasp.services.records import RecordStore

        RecordStore(args.from_records, readonly=True).close()
    if args.what == "perception":
        from stairgrasp.clients.training.perception import rebuild_shipped_model
        from stairgrasp.services.perception.classifier import SHIPPED_MODEL_PATH

        out = Path(args.out) if args.out else SHIPPED_MODEL_PATH
        model = rebuild_shipped_model(out, seed=args.seed, n_scenes=args.scenes or 60)
        meta = model.metadata
        print(f"grasp-point model {model.version}: {len(model.feature_names)} features; "
              f"trained on {meta.get('n_scenes')} synthetic scenes (seed {args.seed})")
    else:
        from stairgrasp.clients.training.selection import train_selection

        out = train_selection(out=Path(args.out) if args.out else None, seed=args.seed, n_scenes=args.scenes,
                              jobs=args.jobs, report=sys.stdout, model=args.model,
                              data_dir=Path(args.data) if args.data else None,
                              config=_dataset_config(args),
                              records=Path(args.from_records) if args.from_records else None,
                              records_weight=args.records_weight,
                              **({} if args.holdout is None else {"n_holdout": args.holdout}))
    print(f"wrote {out} (sha256 {hashlib.sha256(Path(out).read_bytes()).hexdigest()[:16]})")
    return 0


def _cmd_data(args: argparse.Namespace) -> int:
    """``train data --out DIR``: the ranking model's labelled trials, a shard a scene (``ranking_data.py``)."""
    from stairgrasp.clients.training.ranking_data import RankingDataConfig, RankingDataError, generate

    if not args.out:
        raise SystemExit("stairgrasp train data: --out DIR is required (the shards' folder, outside the repository)")
    try:
        kw: dict[str, Any] = {} if args.max_trials is None else {"max_trials": args.max_trials}
        kw["classes"] = args.classes
        if args.guide:
            kw.update(guide=str(Path(args.guide).resolve()), guide_top=args.guide_top)
        config = RankingDataConfig(**kw)
        summaries = generate(Path(args.out), seed=args.seed, n_scenes=args.scenes or 1200, jobs=args.jobs,
                             config=config, first=args.first)
    except RankingDataError as e:
        raise SystemExit(f"stairgrasp train data: {e}") from None
    trials = sum(s.get("trials", 0) for s in summaries)
    held = sum(s.get("held", 0) for s in summaries)
    robust = sum(s.get("robust", 0) for s in summaries)
    failed = sum(1 for s in summaries if "error" in s)
    print(f"{len(summaries)} scenes in {args.out}: {trials} labelled trials, {held} held, {robust} robust; "
          f"{failed} scenes without trials (perception or placement failed)")
    return 0


def _cmd_ranker(args: argparse.Namespace) -> int:
    """``train ranker --data DIR``: the tree ensemble from the shards (``ranker.py``), to the shipped file by
    default, with its held-out set beside it and the logistic ``seed`` model (``seed.json``)."""
    from stairgrasp.clients.training.ranker import RankerConfig, train_ranker
    from stairgrasp.services.selection.service import SHIPPED_MODEL_PATH

    if not args.data:
        raise SystemExit("stairgrasp train ranker: --data DIR is required (the shards of 'stairgrasp train data')")
    out = Path(args.out) if args.out else SHIPPED_MODEL_PATH
    try:
        config = RankerConfig(label=args.label, max_iter=args.trees, learning_rate=args.learning_rate)
        path, _ = train_ranker([Path(d) for d in args.data.split(",")], out, seed=args.seed, jobs=args.jobs, config=config,
                               report=sys.stdout, seed_model=out.with_name("seed.json") if not args.out else None,
                               records=Path(args.from_records) if args.from_records else None,
                               records_weight=args.records_weight,
                               ensemble_with=[Path(f) for f in args.ensemble_with.split(",")] if args.ensemble_with
                               else ())
    except ValueError as e:
        raise SystemExit(f"stairgrasp train ranker: {e}") from None
    print(f"wrote {path} (sha256 {hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]})")
    return 0


def _dataset_config(args: argparse.Namespace) -> object:
    from stairgrasp.clients.training.selection_data import DatasetConfig, DatasetError

    kw: dict[str, object] = {"objects_per_scene": args.objects_per_scene, "robot": args.robot}
    if args.max_trials is not None:
        kw.update(max_trials=args.max_trials, give_up_after=min(args.max_trials, DatasetConfig.give_up_after))
    try:
        return DatasetConfig(**kw)  # type: ignore[arg-type]
    except DatasetError as e:
        raise SystemExit(f"stairgrasp train selection: {e}") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="rebuild a shipped model (perception or selection)",
                       description="Rebuild a shipped model deterministically from simulated data. "
                                   "perception: the grasp-point classifier (synthetic scenes, geometric labels). "
                                   "selection: the candidate-scoring logistic model (labels from simulated "
                                   "grasp trials, 10-fold cross-validation reported).")
    p.add_argument("what", choices=["perception", "selection", "data", "ranker"],
                   help="data: the ranking model's labelled trials at scale, a shard a scene, into --out DIR; "
                        "ranker: the shipped ranking model (gradient-boosted trees as JSON) from --data DIR")
    p.add_argument("--label", choices=["held", "robust"], default="robust",
                   help="ranker: learn 'held' (at the hand's pad friction) or 'robust' (held at it and at 0.5)")
    p.add_argument("--trees", type=int, default=200, metavar="N",
                   help="ranker: boosting rounds, one tree each (default 200; an ensemble's members share the "
                        "scoring budget: 5,000 candidates in <= 20 ms takes about 400 trees here)")
    p.add_argument("--learning-rate", type=float, default=0.05, metavar="LR",
                   help="ranker: the boosting's shrinkage in (0, 1] (default 0.05; fewer trees want a larger one)")
    p.add_argument("--first", type=int, default=0, metavar="I",
                   help="data: the first scene index (shards of a run can be made in parts)")
    p.add_argument("--out", metavar="FILE", help="where to write the model (default: the shipped file)")
    p.add_argument("--seed", type=int, default=0, help="the seed; the same seed gives the same file")
    p.add_argument("--scenes", type=int, default=None, help="number of training scenes (default per model)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes for simulated trials (selection)")
    p.add_argument("--holdout", type=int, default=None,
                   help="selection: held-out scenes of another seed stream (default 12; 0 = none)")
    p.add_argument("--model", choices=["seed", "full"], default="full",
                   help="selection: the feature set of the saved model (seed = seed 001's 19 features, full = "
                        "with the contact normals and the object features; both are evaluated)")
    p.add_argument("--data", metavar="DIR",
                   help="ranker: the shards' folder (or several, comma-separated); selection: keep the generated datasets in DIR and reuse them when the seed, scene "
                        "counts and configuration match (refit without simulating again)")
    p.add_argument("--objects-per-scene", type=int, default=1, metavar="K",
                   help="selection: training (and held-out) scenes of K objects placed close together, 1-6 "
                        "(default 1: one object a scene)")
    p.add_argument("--robot", choices=["stair2", "stair1"], default="stair2",
                   help="selection: whose trials label the data (stair2: the WAM and BarrettHand at the table; "
                        "stair1: the Katana and parallel-plate gripper, the same objects on the tine-free rack). "
                        "The model is for that robot's hand: by default stair2's is the service's default model, "
                        "another's is written to services/selection/model/hands/<hand>.json, which the selection "
                        "service uses for requests of a robot with that hand")
    p.add_argument("--max-trials", type=int, default=None, metavar="N",
                   help="selection: simulated trials a scene at most (default 30)")
    p.add_argument("--guide", metavar="FILE",
                   help="data: a selection model whose best candidates each scene tries first (hard examples for "
                        "the next ranker; copy the shipped model aside first, as retraining overwrites it)")
    p.add_argument("--classes", choices=["broad", "bulky"], default="broad",
                   help="data: the objects' classes: broad (the 16 of shapes.BROAD_SHAPES) or bulky (those and "
                        "bulky solids: blocks 8-28 cm, thick L and U bars, thick-walled shells)")
    p.add_argument("--ensemble-with", metavar="FILE[,FILE]",
                   help="ranker: write the average of the model fitted on --data and these tree models (fitted on "
                        "other data; the shipped model is such an ensemble, docs/training.md)")
    p.add_argument("--guide-top", type=int, default=10, metavar="K",
                   help="data: how many of the --guide model's best candidates a scene tries first (default 10)")
    p.add_argument("--from-records", metavar="DIR",
                   help="selection, ranker: add the robot's real outcomes reported to the coordinator (its records "
                        "directory): each reported request's chosen candidate, labelled by the report")
    p.add_argument("--records-weight", type=int, default=5, metavar="W",
                   help="selection: each real outcome counts W times against one simulated trial (default 5)")
    p.set_defaults(func=cmd_train)
