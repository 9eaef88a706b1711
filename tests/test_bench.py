"""`stairgrasp bench`: every suite end to end on a tiny configuration (real MuJoCo, pinocchio, coal, Zenoh in
embedded mode), the JSON keys of DESIGN.md, and the same seed giving the same table for any number of jobs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from stairgrasp.clients.bench import SUITES, BenchOptions, run_suite
from stairgrasp.clients.catalogue import (CLUTTER_ENVIRONMENTS, DECLUTTER_LAYOUTS, ORTHOGONAL_OBJECTS,
                                         SINGLE_CLASSES, clutter_scene, declutter_scene, orthogonal_scene,
                                         single_scene)
from stairgrasp.clients.bench.runner import trial_seed

DESIGN_KEYS = ("suite", "robot", "strategy", "trials", "success_rate", "lift_rate", "per_object", "latency_ms")


def _run(suite: str, tmp: Path, **kw: object) -> dict:
    options = BenchOptions(suite=suite, json=str(tmp / f"{suite}.json"), out_dir=str(tmp / suite),
                           **kw)  # type: ignore[arg-type]
    result = run_suite(options)
    written = json.loads((tmp / f"{suite}.json").read_text())
    for key in DESIGN_KEYS:
        assert key in written, f"{suite}: JSON lacks {key!r}"
    assert {"p50", "p90"} <= set(written["latency_ms"])
    assert written["suite"] == suite and written["robot"] == "stair2"
    md = Path(result["files"]["markdown"]).read_text()
    assert md == result["markdown"] and md.startswith(f"## {suite}")
    assert Path(result["files"]["plot"]).stat().st_size > 1000  # a PNG was drawn
    return written


def _outcomes(result: dict) -> list[tuple]:
    return [(r["index"], r["held"], r["lifted"], r["failure"], r["p_good"], r.get("candidates"))
            for r in result["records"]]


def test_registry_lists_every_suite_and_exports_resolve() -> None:
    import importlib

    assert {"single", "clutter", "ablation", "selection-cv", "strategies", "orthogonal", "latency"} <= set(SUITES)
    for suite in SUITES.values():
        assert callable(importlib.import_module(suite).run)
    for module in [*SUITES.values(), *(f"stairgrasp.clients.bench.{m}" for m in ("runner", "report"))]:
        mod = importlib.import_module(module)
        for name in mod.__all__:
            assert hasattr(mod, name), f"{module}.__all__ names {name!r}, which it lacks"


def test_trial_seeds_are_reproducible_and_distinct() -> None:
    a, b = trial_seed(3, "single", 5), trial_seed(3, "single", 5)
    assert a[1:] == b[1:] and a[0].random() == b[0].random()
    seeds = {trial_seed(3, s, i)[1] for s in ("single", "clutter") for i in range(50)}
    assert len(seeds) == 100


def test_benchmark_objects_build_valid_scenes_with_the_seed_sizes() -> None:
    from stairgrasp.adapters.stair2.objects import build_parts, parts_bounds
    from stairgrasp.adapters.stair2.scene import place_objects, scene_from_dict

    rng = np.random.default_rng(7)
    limits = {"small": (0.0, 0.13), "medium": (0.16, 0.33), "large": (0.33, 1.0)}  # objects.py: hand-relative
    for cls in SINGLE_CLASSES:
        for _ in range(3):
            scene = scene_from_dict(single_scene(cls, rng))
            lo, hi = parts_bounds(build_parts(scene.objects[0].shape))
            extent = float(np.max(hi - lo))
            assert limits[cls.size][0] < extent <= limits[cls.size][1], (cls.name, extent)
            assert place_objects(scene, rng)
    docs = [clutter_scene(e, rng)[0] for e in CLUTTER_ENVIRONMENTS] + \
        [declutter_scene(lay, rng)[0] for lay in DECLUTTER_LAYOUTS] + \
        [orthogonal_scene(c, rng, 0.5) for c in ORTHOGONAL_OBJECTS]
    for doc in docs:
        scene = scene_from_dict(doc)
        assert all(o.friction <= 1.0 for o in scene.objects)
        assert len(place_objects(scene, rng)) == len(scene.objects)
    assert len(ORTHOGONAL_OBJECTS) == 19 and len(SINGLE_CLASSES) == 13
    assert {doc["objects"][0]["shape"]["type"] for doc in docs[-19:]} >= {"L", "C", "U", "tri_corner"}


@pytest.fixture(scope="module")
def single_result(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return _run("single", tmp_path_factory.mktemp("single"), trials=2, seed=4, jobs=1)


def test_single_end_to_end(single_result: dict) -> None:
    assert single_result["trials"] == 2 and len(single_result["records"]) == 2
    assert set(single_result["per_class"]) == {"ball", "apple"}
    held = [r["held"] for r in single_result["records"]]
    assert single_result["success_rate"] == pytest.approx(sum(held) / 2)
    for r in single_result["records"]:
        assert r["held"] or r["failure"]  # every failed trial names its stage
    # the same trials once more at pad friction 0.5: their own records, rate and column
    pad = single_result["records_pad"]
    assert len(pad) == 2 and [r["tags"] for r in pad] == [r["tags"] for r in single_result["records"]]
    assert single_result["success_rate_pad_0_5"] == pytest.approx(sum(bool(r["held"]) for r in pad) / 2)
    assert all("success_rate_pad_0_5" in g for g in single_result["per_class"].values())
    assert "held, pad friction 0.5" in single_result["markdown"]


def test_single_runs_ten_instances_a_class_by_default() -> None:
    from collections import Counter

    from stairgrasp.clients.bench.common import BenchOptions
    from stairgrasp.clients.bench.single import trials_for

    trials = trials_for(BenchOptions(suite="single"))
    counts = Counter(dict(t.tags)["class"] for t in trials)
    assert len(trials) == 130 and set(counts.values()) == {10} and len(counts) == 13
    assert all(t.scene.pad_friction is None for t in trials)  # the first pass: robot.xml's pad friction


def test_single_same_seed_same_table_with_two_jobs(tmp_path: Path, single_result: dict) -> None:
    again = _run("single", tmp_path, trials=2, seed=4, jobs=2)
    assert _outcomes(again) == _outcomes(single_result)
    assert again["markdown"].split("Request wall time")[0] == single_result["markdown"].split("Request wall time")[0]


def test_single_on_a_folder_of_meshes(tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    v = np.array([[x, y, z] for x in (0, 0.06) for y in (0, 0.08) for z in (0, 0.1)])
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    (meshes / "brick.obj").write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v)
                                      + "".join("f " + " ".join(map(str, f)) + "\n" for f in faces))
    result = _run("single", tmp_path, trials=1, objects=str(meshes))
    assert list(result["per_object"]) == ["brick"]


def test_single_with_rehearsal_from_the_command_line(tmp_path: Path) -> None:
    """``--rehearse K`` as a user types it: every request rehearses, the table reports how the copy fared."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "bench", "single", "--trials", "2",
                          "--seed", "4", "--rehearse", "3", "--pad-friction", "0", "--json", str(tmp_path / "s.json"),
                          "--out", str(tmp_path / "s")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "s.json").read_text())
    for r in result["records"]:
        assert 1 <= r["rehearsed"] <= 3 and "rehearse" in r["stage_ms"]
    summary = result["rehearsal"]
    assert summary["copy_held"] == sum(bool(r["rehearsal_held"]) for r in result["records"])
    assert "Rehearsal (`--rehearse 3`)" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "bench", "single", "--rehearse", "65"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--rehearse must be in [0, 64]" in bad.stderr


def test_clutter_end_to_end(tmp_path: Path) -> None:
    result = _run("clutter", tmp_path, trials=1, seed=1)
    (clutter,) = [r for r in result["records"] if r["tags"]["part"] == "clutter"]
    (round_,) = [r for r in result["records"] if r["tags"]["part"] == "declutter"]
    assert len(clutter["tags"]["classes"].split(",")) > 5  # seed 000 section 6.4: more than 5 objects
    assert round_["n_objects"] == 5
    attempts = round_["attempts"]
    # a round ends when the table is clear or after two failures in a row
    assert round_["cleared"] + round_["fell"] == 5 or [a["held"] for a in attempts[-2:]] == [False, False]
    assert set(result["declutter"]) == {"pile"}


def test_ablation_end_to_end(tmp_path: Path) -> None:
    result = _run("ablation", tmp_path, trials=1, seed=2)
    assert [r["search_mode"] for r in result["records"]] == ["naive", "roll", "full"]
    by_mode = {r["search_mode"]: r for r in result["records"]}
    # the searches nest: wrist roll adds candidates to the naive set, wrist directions add more
    assert by_mode["naive"]["n_candidates"] <= by_mode["roll"]["n_candidates"] <= by_mode["full"]["n_candidates"]
    for r in result["records"]:
        assert r["sampled"] <= min(10, r["n_candidates"]) and 0 <= r["sampled_good"] <= r["sampled"]
    assert isinstance(result["ordered"], bool)


def test_strategies_end_to_end(tmp_path: Path) -> None:
    result = _run("strategies", tmp_path, trials=1, seed=3)
    assert [r["strategy"] for r in result["records"]] == ["comparative", "orthogonal", "componentwise", "random"]
    assert len({r["world_seed"] for r in result["records"]}) == 1  # the same scene for every strategy


def test_orthogonal_end_to_end(tmp_path: Path) -> None:
    """Seed 002's planners (the suite's default) and, with ``--planners``, the server's default strategy on the
    same scenes: seed 002's objects are ones the project never trained on."""
    from stairgrasp.clients.bench.orthogonal import OPTIONS, _planners

    assert [o.default for o in OPTIONS if o.flag == "--planners"] == ["orthogonal,componentwise"]
    result = _run("orthogonal", tmp_path, trials=1, seed=5,
                  params=(("planners", "orthogonal,componentwise,comparative"),))
    assert [r["strategy"] for r in result["records"]] == ["orthogonal", "componentwise", "comparative"]
    assert set(result["per_object"]) == {"orthogonal", "componentwise", "comparative"}
    assert len({r["world_seed"] for r in result["records"]}) == 1  # one scene for every planner
    assert "| 17 tri-corner wood |" in result["markdown"] and "comparative: seed's test" in result["markdown"]
    for bad in ("orthogonal,orthogonal", "gpd", ""):
        with pytest.raises(ValueError, match="--planners"):
            _planners(bad)


def test_selection_cv_end_to_end(tmp_path: Path) -> None:
    data = tmp_path / "data"
    a = _run("selection-cv", tmp_path, trials=4, seed=0, params=(("data", str(data)),))
    assert len(list(data.glob("selection_*.npz"))) == 2  # the training and the held-out set, kept
    again = _run("selection-cv", tmp_path / "again", trials=4, seed=0, params=(("data", str(data)),))
    assert again["cv"] == a["cv"] and again["models"] == a["models"]  # the same data, loaded
    assert a["cv"] is not None and 2 <= a["cv"]["folds"] <= 10
    assert 0.0 <= a["cv"]["test_accuracy"] <= 1.0 and not math.isnan(a["cv"]["false_positive_rate"])
    good = sum(c["good"] for c in a["per_class"].values())
    bad = sum(c["bad"] for c in a["per_class"].values())
    assert a["samples"] == 2 * min(good, bad) and a["cv"]["folds"] == min(10, good, bad)  # balanced, as training
    assert a["cv_contact_normals"]["folds"] == a["cv"]["folds"]
    row = next(line for line in a["markdown"].splitlines() if line.startswith("| test accuracy |"))
    assert row.endswith("| 85% |")  # the seed's test accuracy beside ours


def _probes(result: dict) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "ms"} for r in result["records"]]  # wall times apart


def test_ceiling_is_the_same_for_any_jobs_and_its_counts_add_up(tmp_path: Path) -> None:
    """`bench ceiling`: single's classes and placement on the suite's own seeds; the model's top 5 and the drawn
    candidates tried, each result counted once; ceiling >= any of top 5 >= top 1 in every trial."""
    one = _run("ceiling", tmp_path / "one", trials=2, seed=0, jobs=1, params=(("probe", 4),))
    two = _run("ceiling", tmp_path / "two", trials=2, seed=0, jobs=2, params=(("probe", 4),))
    assert _probes(one) == _probes(two)
    assert one["per_class"] == two["per_class"] and one["overall"] == two["overall"]
    records = one["records"]
    assert [r["tags"]["class"] for r in records] == [c.name for c in SINGLE_CLASSES[:2]]
    assert [(r["world_seed"], r["request_seed"]) for r in records] == [trial_seed(0, "ceiling", i)[1:]
                                                                       for i in range(2)]
    for r in records:
        n = r["candidates"]
        assert n > 0 and r["failure"] is None
        assert len(r["top"]) == len(r["top_held"]) == min(5, n) and len(r["drawn"]) == len(r["drawn_held"]) == min(4, n)
        assert r["top_p_good"] == sorted(r["top_p_good"], reverse=True)
        both = set(r["top"]) & set(r["drawn"])
        assert r["reused"] == len(both) and r["tried"] == len(r["top"]) + len(r["drawn"]) - len(both)
        for k in both:  # tried once, counted in both
            assert r["top_held"][r["top"].index(k)] == r["drawn_held"][r["drawn"].index(k)]
        assert r["top1_held"] == r["top_held"][0] and r["top5_held"] == any(r["top_held"])
        assert r["drawn_good"] == sum(r["drawn_held"]) and r["ceiling"] == any(r["top_held"] + r["drawn_held"])
        assert r["ceiling"] >= r["top5_held"] >= r["top1_held"]
        assert 0 <= r["unreachable"] <= r["tried"]
        assert (r["auc"] is None) == (len(set(r["top_held"] + r["drawn_held"])) == 1)
    overall, groups = one["overall"], one["per_class"].values()
    for key in ("trials", "top1_held", "top5_held", "ceiling_held", "drawn", "drawn_good", "tried", "auc_scenes"):
        assert overall[key] == sum(g[key] for g in groups), key
    assert overall["drawn"] == sum(len(r["drawn"]) for r in records)
    assert overall["ceiling"] >= overall["top5_rate"] >= overall["top1_rate"]
    assert overall["regret"] == pytest.approx(overall["ceiling"] - overall["top1_rate"])
    assert one["success_rate"] == overall["top1_rate"] and one["probe"] == 4
    assert "| **all** |  | 2 |" in one["markdown"]


def test_ceiling_nudged_trials_reproduce_without_a_nudge_and_the_oracle_picks_the_most_robust(tmp_path: Path) -> None:
    """`bench ceiling --repeat`: with a nudge of 0 mm and 0 deg every repeat is the un-nudged trial again (the
    trials are deterministic); with the default nudge the records are the same for any --jobs, each candidate's
    nudged holds lie in [0, repeat], the oracle scores the mean un-nudged outcome of the candidates with the most
    nudged holds, and the figures add up."""
    still = _run("ceiling", tmp_path / "still", trials=2, seed=0, jobs=1,
                 params=(("probe", 3), ("repeat", 2), ("nudge_mm", 0.0), ("nudge_deg", 0.0)))
    for r in still["records"]:
        assert r["nudged_held"] == [2 * h for h in r["probed_held"]]
        assert r["oracle_held"] == (1.0 if any(r["probed_held"]) else 0.0) == float(r["ceiling"])
    one = _run("ceiling", tmp_path / "one", trials=2, seed=0, jobs=1, params=(("probe", 3), ("repeat", 2)))
    two = _run("ceiling", tmp_path / "two", trials=2, seed=0, jobs=2, params=(("probe", 3), ("repeat", 2)))
    assert _probes(one) == _probes(two)
    for r in one["records"]:
        counts = np.array(r["nudged_held"])
        assert r["probed"] == sorted(set(r["top"]) | set(r["drawn"])) and 0 <= counts.min() <= counts.max() <= 2
        best = counts == counts.max()
        assert r["oracle_held"] == pytest.approx(np.mean(np.array(r["probed_held"])[best]))
        assert r["robust"] == bool((counts == 2).any())
        assert r["top1_nudged"] == counts[r["probed"].index(r["top"][0])] / 2
    overall = one["overall"]
    assert overall["oracle_rate"] == pytest.approx(np.mean([r["oracle_held"] for r in one["records"]]))
    assert overall["oracle_rate"] <= overall["ceiling"]
    assert "### nudged trials (2 a probed candidate" in one["markdown"]
    assert "oracle_rate" not in _run("ceiling", tmp_path / "plain", trials=1, seed=0, jobs=1,
                                     params=(("probe", 2),))["overall"]


def test_the_bench_takes_a_deployments_service_config(tmp_path: Path) -> None:
    """``--config FILE`` as ``serve`` reads it: the services section configures the bench's services (a search
    with the one standoff gap 1.5 cm shows in every chosen candidate's standoff; recorded in the JSON's
    options); a bad file or a suite without services is refused with exit code 2 before any trial."""
    import subprocess
    import sys

    from stairgrasp.clients.simloop import stair2_robot

    cfg = tmp_path / "node.json"
    cfg.write_text(json.dumps({"services": {"search": {"standoff_gaps": [0.015]},
                                            "planning": {"preshape_at_pregrasp": True}}}))
    out = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "bench", "single", "--trials", "2",
                          "--pad-friction", "0", "--config", str(cfg), "--json", str(tmp_path / "s.json"),
                          "--out", str(tmp_path / "s")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "s.json").read_text())
    assert result["options"]["config"] == str(cfg)
    front = stair2_robot().model.hand_front_extent()  # the knuckles' reach in front of the palm site
    chosen = [r["chosen"] for r in result["records"]]
    assert len(chosen) == 2 and all(abs(c["standoff"] - front - 0.015) < 1e-6 for c in chosen)  # the one gap
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"services": {"planning": {"preshape_at_pregrasp": "yes"}}}))
    for args, message in ((["single", "--config", str(bad)], "preshape_at_pregrasp"),
                          (["search", "--config", str(cfg)], "--config configures the services")):
        r = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "bench", *args], capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 2 and message in r.stderr, r.stderr


def test_ceiling_from_the_command_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "bench", "ceiling", "--trials", "2",
                          "--probe", "3", "--repeat", "1", "--nudge-mm=1.5", "--json", "ceiling.json"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("## ceiling (2 trials, seed 0, the model's top 5 + 3 drawn a trial")
    assert "### nudged trials (1 a probed candidate, the object shifted up to 1.5 mm and turned up to 2.0 deg)" \
        in out.stdout
    result = json.loads((tmp_path / "ceiling.json").read_text())
    assert result["suite"] == "ceiling" and result["trials"] == 2
    assert result["options"]["params"] == [["probe", 3], ["repeat", 1], ["nudge_mm", 1.5], ["nudge_deg", 2.0]]
    assert all(len(r["nudged_held"]) == len(r["probed"]) for r in result["records"])
    assert all(len(r["drawn"]) <= 3 for r in result["records"]) and set(result["per_class"]) == {"ball", "apple"}
    assert (tmp_path / "bench-results" / "ceiling" / "ceiling.md").read_text() == result["markdown"]


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="trials"):
        BenchOptions(suite="single", trials=0)
    with pytest.raises(ValueError, match="jobs"):
        BenchOptions(suite="single", jobs=0)
    with pytest.raises(ValueError, match="rehearse"):
        BenchOptions(suite="single", rehearse=-1)
    with pytest.raises(ValueError, match="unknown suite"):
        run_suite(BenchOptions(suite="nope"))



def test_latency_end_to_end(tmp_path: Path) -> None:
    """Against `stairgrasp serve` in another process, through a router; the cold request apart from the warm
    ones; then the search's scaling table and plot."""
    result = run_suite(BenchOptions(suite="latency", trials=2, json=str(tmp_path / "latency.json"),
                                    out_dir=str(tmp_path), params=(("repeats", 1),)))
    written = json.loads((tmp_path / "latency.json").read_text())
    for key in DESIGN_KEYS:
        assert key in written
    cold_done = result["cold_ms"] == result["cold_ms"]  # not nan: the first request was answered
    assert result["latency_ms"].get("n", 0) + int(cold_done) + sum(result["failures"].values()) == 2
    assert {"after_start", "after_1", "after_2"} <= set(result["memory_mib"])
    assert "search" in result["stage_ms"] and {"cold", "warm"} <= set(result["stage_ms"]["search"])
    scaling = result["scaling"]
    assert [r["grasp_points"] for r in scaling["points"]] == [5, 10, 20, 40]
    counts = [r["candidates"] for r in scaling["points"]]
    assert counts == sorted(counts) and counts[0] > 0  # more grasp points, never fewer candidates
    assert [r["cloud_points"] for r in scaling["cloud"]] == sorted(r["cloud_points"] for r in scaling["cloud"])
    assert all(r["ms"] > 0 for r in scaling["points"] + scaling["cloud"])
    assert (tmp_path / "latency_scaling.png").stat().st_size > 0
    assert "| 40 |" in result["markdown"]
    checker = scaling["checker"]  # the batched checker keeps exactly what coal keeps, and says how much faster
    assert checker["batched_candidates"] == checker["coal_candidates"] > 0
    assert checker["kept_by_batched_only"] == checker["kept_by_coal_only"] == 0
    assert checker["compiled_checks_per_s"] > 0 and checker["coal_checks_per_s"] > 0
    assert "Batched checker against coal" in result["markdown"]


MICRO = {  # the micro-benchmarks at their smallest: each runs, and says what it measured
    "roundtrip": ({"n": 5}, {}),
    "throughput": ({"search_workers": "2", "clients": 2, "duration": 3.0}, {}),
    "ros2": ({"n": 2}, {}),
    "perceive": ({"frames": 1, "repeats": 1}, {}),
    "search": ({"repeats": 1}, {}),
    "features": ({"candidates": 40, "repeats": 1}, {}),
    "planning": ({"scenes": 1}, {}),
    "trials": ({}, {"trials": 1}),
    "perception-precision": ({"scenes": 1, "tries": 1}, {}),
}


@pytest.mark.parametrize("suite", sorted(MICRO))
def test_micro_benchmarks_run_with_their_options(suite: str, tmp_path: Path) -> None:
    import os

    params, kw = MICRO[suite]
    if suite == "trials":
        params = {"cpu": min(os.sched_getaffinity(0))}
    before = os.sched_getaffinity(0)
    result = run_suite(BenchOptions(suite=suite, json=str(tmp_path / "out.json"), params=tuple(params.items()),
                                    **kw))  # type: ignore[arg-type]
    assert os.sched_getaffinity(0) == before  # `trials` pins itself to one core while it measures, then unpins
    written = json.loads((tmp_path / "out.json").read_text())
    for key in DESIGN_KEYS:
        assert key in written, f"{suite}: JSON lacks {key!r}"
    assert written["options"]["params"]  # every option recorded, defaults filled in
    assert result["markdown"].startswith(f"## {suite}")
    if suite == "search":  # the fast path keeps exactly what coal alone keeps
        exact = result["modes"]["full/exact"]
        assert exact["disagreements"] == 0 and exact["same_order"] and exact["same_funnel"]
    if suite == "throughput":  # two search workers shared the requests; every process's memory was read
        (row,) = result["rows"]
        assert row["search_workers"] == 2 and row["ends"].get("ok", 0) >= 2
        assert row["requests"] == sum(row["ends"].values())
        assert set(row["rss_mib"]) == {"router", "services", "search-1", "search-2"}
    if suite == "ros2":  # both paths measured, each call answered
        assert result["ros2_ms"]["n"] == result["grasp_client_ms"]["n"] == 2
    if suite == "perception-precision":
        sets = result["sets"]
        assert sets["perceive"]["points"] > 0 and 0 <= sets["perceive"]["held"] <= sets["perceive"]["points"]
        assert set(result["per_class"]) == {"cup"}  # scene 0 holds the first novel class


def test_suite_options_are_checked() -> None:
    with pytest.raises(ValueError, match="takes no option frames"):
        run_suite(BenchOptions(suite="single", params=(("frames", 2),)))
    with pytest.raises(ValueError, match="allowed: prm, rrtconnect"):
        run_suite(BenchOptions(suite="planning", params=(("planner", "astar"),)))


def test_the_command_line_routes_suite_options() -> None:
    import subprocess
    import sys

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", "bench", *args], capture_output=True,
                              text=True, timeout=300)

    out = cli("perceive", "--frames", "1", "--repeats", "1", "--seed", "3")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("## perceive (1 frames x 1 repeats, 176 x 144, seed 3)")
    out = cli("single", "--frames", "2")
    assert out.returncode == 2 and "--frames is an option of perceive, not of single" in out.stderr
    assert "--tries" in cli("--help").stdout


def test_dishwasher_end_to_end(tmp_path: Path) -> None:
    """`bench dishwasher --robot stair1`: STAIR 1's adapter and every service in process, a rack unloaded one
    object a trial in the rack seed's order; seed 000 Table 6.3's layout, its numbers beside, ``per_class``;
    other robots are refused."""
    options = BenchOptions(suite="dishwasher", robot="stair1", trials=3, seed=0, json=str(tmp_path / "dw.json"),
                           out_dir=str(tmp_path / "dw"))
    result = run_suite(options)
    written = json.loads((tmp_path / "dw.json").read_text())
    for key in DESIGN_KEYS + ("per_class",):
        assert key in written, key
    assert written["robot"] == "stair1" and written["trials"] == 3
    records = written["records"]
    rack_seed = trial_seed(0, "dishwasher", 0)[1]
    assert all(r["rack"] == 0 and r["rack_seed"] == rack_seed for r in records)  # one rack, five objects
    objects = ["plate0", "plate1", "plate2", "bowl0", "mug0"]
    asked = [r["object"] for r in records]
    assert len(set(asked)) == 3  # each object asked for once
    if not any(r["failure"] == "execute: another object" for r in records):  # nothing else came out
        assert asked == [objects[k] for k in np.random.default_rng(rack_seed).permutation(5)[:3]]
    assert set(written["per_class"]) == {r["tags"]["class"] for r in records}
    assert all(r["failure"] is None or r["failure"].split(":")[0] in ("execute", "search", "plan", "perceive")
               for r in records)
    md = result["markdown"]
    assert md.startswith("## dishwasher") and "| 85% |" in md and "| 75% |" in md
    for c in {"plate", "bowl", "mug"} - set(written["per_class"]):
        assert f"| {c} | 0 |" in md
    assert Path(result["files"]["plot"]).stat().st_size > 1000
    with pytest.raises(ValueError, match="stair1"):
        run_suite(BenchOptions(suite="dishwasher", robot="stair2", trials=1))
