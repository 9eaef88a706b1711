"""What every suite shares: options, the suite registry, the JSON/markdown outputs.

A suite is a module with ``run(options) -> dict`` (the JSON of DESIGN.md plus ``markdown``, the table the CLI
prints). Suites with options of their own (the micro-benchmarks: ``--frames``, ``--repeats``, ...) declare them
as ``OPTIONS`` (``SuiteOption``s); ``run_suite`` checks the given ones and fills in the defaults, and the suite
reads them with ``options.param(name)``.
"""

from __future__ import annotations

import importlib
import json
import platform
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from stairgrasp.protocol import MAX_REHEARSALS

__all__ = ["BenchOptions", "SUITES", "SuiteOption", "run_suite", "suite_options", "machine", "write_json",
           "percentiles"]

# suite name -> module defining run(options) -> dict (the JSON of DESIGN.md)
SUITES: dict[str, str] = {
    "latency": "stairgrasp.clients.bench.latency",
    "single": "stairgrasp.clients.bench.single",
    "clutter": "stairgrasp.clients.bench.clutter",
    "ablation": "stairgrasp.clients.bench.ablation",
    "selection-cv": "stairgrasp.clients.bench.selection_cv",
    "strategies": "stairgrasp.clients.bench.strategies",
    "orthogonal": "stairgrasp.clients.bench.orthogonal",
    "dishwasher": "stairgrasp.clients.bench.dishwasher",
    "ceiling": "stairgrasp.clients.bench.ceiling",
    # micro-benchmarks: one part of the system at a time, numbers only
    "roundtrip": "stairgrasp.clients.bench.roundtrip",
    "throughput": "stairgrasp.clients.bench.throughput",
    "ros2": "stairgrasp.clients.bench.ros2",
    "perceive": "stairgrasp.clients.bench.perceive",
    "search": "stairgrasp.clients.bench.search",
    "features": "stairgrasp.clients.bench.features",
    "planning": "stairgrasp.clients.bench.planning",
    "trials": "stairgrasp.clients.bench.trials",
    "perception-precision": "stairgrasp.clients.bench.perception_precision",
}


@dataclass(frozen=True)
class SuiteOption:
    """An option of one suite: its flag (``--frames``), type, default, help and allowed values (None = any)."""

    flag: str
    type: type
    default: Any
    help: str
    choices: tuple[Any, ...] | None = None

    @property
    def name(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")


def suite_options(suite: str) -> tuple[SuiteOption, ...]:
    """The options of a suite beyond the common ones (``OPTIONS`` of its module; none for most suites)."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; suites: {', '.join(sorted(SUITES))}")
    return tuple(getattr(importlib.import_module(SUITES[suite]), "OPTIONS", ()))


CONFIGURED_SUITES = frozenset({"single", "clutter", "ablation", "strategies", "orthogonal"})  # run_trials' suites


@dataclass(frozen=True)
class BenchOptions:
    suite: str
    robot: str = "stair2"
    objects: str | None = None
    trials: int | None = None
    seed: int = 0
    strategy: str = "comparative"
    json: str | None = None
    jobs: int = 1
    out_dir: str | None = None  # markdown + PNG go here (default: bench-results/<suite>)
    selection_model: str | None = None  # a selection model file instead of the shipped one
    rehearse: int = 0  # the requests' ``rehearse`` (candidates tried on the perceived copy first)
    config: str | None = None  # a ``serve --config`` file: its ``services`` section configures the bench's services
    params: tuple[tuple[str, Any], ...] = ()  # the suite's own options (name, value); ``run_suite`` fills defaults

    def param(self, name: str) -> Any:
        """The value of one of the suite's own options (``run_suite`` has filled in the defaults)."""
        values = dict(self.params)
        if name not in values:
            raise ValueError(f"suite {self.suite!r} has no option {name!r}; given: {sorted(values)}")
        return values[name]

    def __post_init__(self) -> None:
        if self.trials is not None and self.trials < 1:
            raise ValueError(f"trials must be at least 1, got {self.trials}")
        if self.jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {self.jobs}")
        if not 0 <= self.rehearse <= MAX_REHEARSALS:
            raise ValueError(f"--rehearse must be in [0, {MAX_REHEARSALS}] (candidates a request rehearses), "
                             f"got {self.rehearse}")
        if self.strategy not in ("comparative", "orthogonal", "componentwise", "random"):
            raise ValueError(f"strategy {self.strategy!r}; allowed: comparative, orthogonal, componentwise, random")


def machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine()}


def percentiles(values: list[float]) -> dict[str, float]:
    import numpy as np

    if not values:
        return {"p50": float("nan"), "p90": float("nan"), "p99": float("nan")}
    a = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
            "p99": float(np.percentile(a, 99)), "mean": float(a.mean()), "n": int(a.size)}


def write_json(path: str | Path, data: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=2, sort_keys=True, default=float) + "\n")


def run_suite(options: BenchOptions) -> dict:
    declared = {o.name: o for o in suite_options(options.suite)}
    given = dict(options.params)
    unknown = sorted(set(given) - set(declared))
    if unknown:
        allowed = ", ".join(o.flag for o in declared.values()) or "none"
        raise ValueError(f"suite {options.suite!r} takes no option {', '.join(unknown)}; its own options: {allowed}")
    for name, value in given.items():
        o = declared[name]
        if o.choices is not None and value not in o.choices:
            raise ValueError(f"{o.flag} {value!r}; allowed: {', '.join(map(str, o.choices))}")
    options = replace(options, params=tuple((n, given.get(n, o.default)) for n, o in declared.items()))
    if options.config is not None:
        from stairgrasp.clients.wiring import load_service_configs

        if options.suite not in CONFIGURED_SUITES:
            raise ValueError(f"--config configures the services of the suites that send requests through them "
                             f"({', '.join(sorted(CONFIGURED_SUITES))}), not {options.suite!r}")
        load_service_configs(options.config)  # checked here, before any worker starts (ConfigError: exit 2)
    module = importlib.import_module(SUITES[options.suite])
    result = module.run(options)
    result.setdefault("suite", options.suite)
    result.setdefault("robot", options.robot)
    result.setdefault("strategy", options.strategy)
    result.setdefault("options", asdict(options))
    result.setdefault("machine", machine())
    if options.json:
        write_json(options.json, result)
    return result
