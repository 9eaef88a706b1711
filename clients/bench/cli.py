"""``stairgrasp bench SUITE``: the command line of the benchmark suites."""

from __future__ import annotations

import argparse

from .common import CONFIGURED_SUITES, SUITES, BenchOptions, SuiteOption, run_suite, suite_options

__all__ = ["add_parser", "cmd_bench"]


def _own_options() -> dict[str, list[tuple[str, SuiteOption]]]:
    """Flag -> [(suite, option)] over every suite's own options."""
    flags: dict[str, list[tuple[str, SuiteOption]]] = {}
    for suite in SUITES:
        for o in suite_options(suite):
            flags.setdefault(o.flag, []).append((suite, o))
    return flags


def cmd_bench(args: argparse.Namespace) -> int:
    if args.trials is not None and args.trials < 1:
        raise ValueError("--trials must be at least 1")
    if args.jobs < 1:
        raise ValueError("--jobs must be at least 1")
    mine = {o.name for o in suite_options(args.suite)}
    params = []
    for flag, owners in _own_options().items():
        name = owners[0][1].name
        if hasattr(args, name):  # given on the command line (absent flags are not set)
            if name not in mine:
                raise ValueError(f"{flag} is an option of {', '.join(s for s, _ in owners)}, not of {args.suite}")
            params.append((name, getattr(args, name)))
    options = BenchOptions(suite=args.suite, robot=args.robot, objects=args.objects, trials=args.trials,
                           seed=args.seed, strategy=args.strategy, json=args.json, jobs=args.jobs,
                           out_dir=args.out, selection_model=args.selection_model, rehearse=args.rehearse,
                           config=args.config, params=tuple(params))
    result = run_suite(options)
    print(result.get("markdown", ""))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark suite",
                       description="Run one benchmark suite and print its table. Suites: "
                                   + ", ".join(sorted(SUITES)) + ". The same seed gives the same table.")
    p.add_argument("suite", choices=sorted(SUITES))
    p.add_argument("--robot", default="stair2")
    p.add_argument("--objects", metavar="DIR", help="a folder of .obj/.stl meshes (metres), one object a file")
    p.add_argument("--trials", type=int, default=None, help="trials (requests) to run; default per suite")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--strategy", default="comparative",
                   choices=["comparative", "orthogonal", "componentwise", "random"])
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--jobs", type=int, default=1, help="parallel worker processes")
    p.add_argument("--out", metavar="DIR", help="directory for the markdown table and the plot")
    p.add_argument("--selection-model", metavar="FILE",
                   help="score with this selection model file instead of the shipped one")
    p.add_argument("--config", metavar="FILE",
                   help="a serve --config file: its services section configures the bench's services as it would "
                        "a deployment's (suites that send requests: " + ", ".join(sorted(CONFIGURED_SUITES)) + ")")
    p.add_argument("--rehearse", type=int, default=0, metavar="K",
                   help="each request rehearses its best K candidates on the adapter's copy of the perceived "
                        "object before planning (the request's rehearse field; 0 = none, the server default)")
    own = p.add_argument_group("options of single suites", "each names its suites and their defaults")
    for flag, owners in _own_options().items():
        first = owners[0][1]
        where = "; ".join(f"{s}: {o.help}, default {o.default}" for s, o in owners)
        own.add_argument(flag, type=first.type, choices=first.choices, default=argparse.SUPPRESS,
                         metavar=None if first.choices else first.name.upper(), help=where)
    p.set_defaults(func=cmd_bench)
