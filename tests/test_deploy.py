"""Split deployments as a user runs them: a router, and services in separate `stairgrasp serve` processes.

Each service process joins as a client of the router (docs/architecture.md "Processes and sessions"); a
worker started later is found by liveliness and receives calls; `--config FILE` sets component configs.
"""

from __future__ import annotations

import json
import subprocess
import time

import pytest

from conftest import stairgrasp_cmd
from stairgrasp import protocol as p
from stairgrasp.clients import GraspClient
from stairgrasp.clients.demo import wait_for_services
from stairgrasp.clients.wiring import DEFAULT_SERVICES, SERVICES, get_service, load_service_configs
from stairgrasp.services.runtime import ConfigError, config_hash
from stairgrasp.services.runtime.dataclass_io import dataclass_from_json, dataclass_to_json
from stairgrasp.services.search import SearchConfig


def _request(router: str, *extra: str) -> dict:
    out = subprocess.run(stairgrasp_cmd("request", "--connect", router, "--json", *extra), capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0, out.stdout + out.stderr
    return json.loads(out.stdout)


def _served(client: GraspClient, service: str) -> dict[str, int]:
    return {h.instance: h.served for h in client.health(service)}


def test_every_service_in_its_own_process(procs, router):
    """The coordinator in one process and each other service in its own, through a router: whole requests;
    a second search worker started later in its own process receives calls."""
    for name in DEFAULT_SERVICES:
        procs.start("serve", name, "--connect", router, "--instance", f"{name}-1")
    with GraspClient(connect=router) as client:
        wait_for_services(client.caller, tuple(DEFAULT_SERVICES), timeout=180)
        reply = _request(router)
        assert reply["outcome"]["planned"] is True and reply["robot"] == "stair2"
        # a rehearsed request, as a user types it: the coordinator asks the adapter's process to rehearse
        rehearsed = _request(router, "--rehearse", "2")
        assert rehearsed["outcome"]["planned"] is True and rehearsed["stage_ms"]["rehearse"] > 0
        assert 1 <= sum(r["rehearsed"] is not None for r in rehearsed["ranking"]) <= 2

        procs.start("serve", "search", "--connect", router, "--instance", "search-2")
        end = time.monotonic() + 120
        while len(client.caller.instances("search")) < 2 and time.monotonic() < end:
            time.sleep(0.1)
        assert client.caller.instances("search") == ["search-1", "search-2"]
        before = _served(client, "search")
        assert before.get("search-2", 0) <= 1  # health calls only
        for seed in (1, 2, 3):
            assert _request(router, "--seed", str(seed))["outcome"]["planned"] is True
        after = _served(client, "search")
        # the coordinator's caller found the late worker and spread expand calls over both
        assert after["search-2"] - before["search-2"] >= 2  # at least one expand (+ this health call)
        assert after["search-1"] - before["search-1"] >= 2


def test_a_peer_without_a_listener_is_not_what_serve_opens(procs, router, tmp_path):
    """`serve --connect` opens a client session: a peer with no listener behind a router is unreachable from
    other processes (measured: no liveliness token seen), so the CLI does not make one."""
    from stairgrasp.clients.cli import build_parser, _node_config

    args = build_parser().parse_args(["serve", "search", "--connect", router])
    assert _node_config(args, "client", default_connect=[router]).mode == "client"
    procs.start("serve", "echo", "--connect", router, "--instance", "e1")
    with GraspClient(connect=router) as client:
        wait_for_services(client.caller, ("echo",), timeout=60)
        reply = client.caller.call("echo", "echo", p.Echo(text="hi"), expect=p.Echo, timeout=10)
        assert reply.text == "hi"


def test_serve_config_sets_component_configs(procs, router, tmp_path):
    conf = tmp_path / "node.json"
    conf.write_text(json.dumps({"mode": "client", "connect": [router], "workers": 1,
                                "services": {"search": {"yaw_deg": [-45, 45.0], "ik": {"max_solutions": 2}}}}))
    configs = load_service_configs(conf)
    search = configs["search"]
    assert search.yaw_deg == (-45.0, 45.0) and search.ik.max_solutions == 2
    # a nested object changes only what it names: the rest of the default IK config stays
    assert search.ik.n_random_seeds == SearchConfig().ik.n_random_seeds and search.pitch_deg == SearchConfig().pitch_deg
    procs.start("serve", "search", "--config", str(conf), "--instance", "cfg")
    with GraspClient(connect=router) as client:
        wait_for_services(client.caller, ("search",), timeout=120)
        (health,) = client.health("search")
        assert health.config_hash == config_hash(configs["search"]) != config_hash(SearchConfig())


@pytest.mark.parametrize("services, message", [
    ({"search": {"no_such_field": 1}}, "unknown field(s) no_such_field"),
    ({"search": {"yaw_deg": "wide"}}, "services.search.yaw_deg"),
    ({"search": {"yaw_deg": [float("nan"), 1.0]}}, "services.search.yaw_deg"),
    ({"search": {"step_deg": -5.0}}, "services.search"),
    ({"search": {"ik": {"max_solutions": 1.5}}}, "services.search.ik.max_solutions"),
    ({"nope": {}}, "unknown service 'nope'"),
    ({"search": []}, "an object of SearchConfig fields"),
])
def test_a_bad_services_section_is_a_clear_error(tmp_path, services, message):
    conf = tmp_path / "node.json"
    conf.write_text(json.dumps({"mode": "client", "connect": ["tcp/127.0.0.1:1"], "services": services}))
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_service_configs(conf)
    out = subprocess.run(stairgrasp_cmd("serve", "search", "--config", str(conf)), capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2 and "error:" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_every_component_config_round_trips_through_json(name):
    """What `--config` can say about a service is all of its component config: every field reads back."""
    config_type = get_service(name).config_type
    default = config_type()
    assert dataclass_from_json(config_type, json.loads(json.dumps(dataclass_to_json(default)))) == default
