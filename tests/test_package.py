"""The package's face: every __all__ resolves, every package folder ships, README commands exist and run."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOP = {"protocol": "stairgrasp.protocol", "services": "stairgrasp.services", "adapters": "stairgrasp.adapters",
       "clients": "stairgrasp.clients"}


def package_dirs() -> list[str]:
    out = []
    for folder, dotted in TOP.items():
        for init in sorted((ROOT / folder).rglob("__init__.py")):
            rel = init.parent.relative_to(ROOT / folder)
            out.append(".".join([dotted, *rel.parts]) if rel.parts else dotted)
    return out


def data_dirs() -> list[str]:
    """Folders of shipped data inside the packages (model/, scenes/): listed too, or setuptools warns."""
    out = []
    for folder, dotted in TOP.items():
        for d in sorted(p for p in (ROOT / folder).rglob("*") if p.is_dir()):
            rel = d.relative_to(ROOT / folder)
            if "__pycache__" in rel.parts or (d / "__init__.py").exists():
                continue
            if any(f.is_file() for f in d.iterdir()):
                out.append(".".join([dotted, *rel.parts]))
    return out


def test_every_package_folder_is_in_the_distribution():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert set(package_dirs()) | set(data_dirs()) == listed


@pytest.mark.parametrize("module", package_dirs())
def test_all_resolves(module):
    mod = importlib.import_module(module)
    for name in getattr(mod, "__all__", []):
        assert hasattr(mod, name), f"{module}.__all__ names {name!r}, which does not exist"


def test_quick_start_is_two_commands_and_ci_runs_the_second():
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start.*?```\n(.*?)```", readme, re.S)
    assert block, "README has a Quick start code block"
    commands = [line for line in block.group(1).splitlines() if line.strip()]
    assert commands == ["bash scripts/demo.sh", "bash scripts/test.sh"]
    for command in commands:
        assert (ROOT / command.split()[1]).exists()
    assert "scripts/test.sh" in (ROOT / ".ci" / "run").read_text()


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stairgrasp.clients.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_every_subcommand_has_help():
    top = cli("--help")
    assert top.returncode == 0
    names = re.findall(r"^    (\w+)\s", top.stdout, re.M)
    assert {"demo", "serve", "router", "schema"} <= set(names)
    for name in names:
        out = cli(name, "--help")
        assert out.returncode == 0 and "usage: stairgrasp" in out.stdout, name


def test_cli_rejects_bad_input_with_a_clear_error(tmp_path):
    out = cli("serve", "no-such-service", "--connect", "tcp/127.0.0.1:1")
    assert out.returncode == 2 and "unknown service" in out.stderr
    bad = tmp_path / "bad.json"
    bad.write_text('{"mode": "peer", "surprise": 1}')
    out = cli("serve", "echo", "--config", str(bad))
    assert out.returncode == 2 and "surprise" in out.stderr
    out = cli("serve", "echo", "--connect", "not-an-endpoint")
    assert out.returncode == 2 and "endpoint" in out.stderr


def test_robot_fk_takes_negative_joint_values_as_typed():
    """`--q -0.5,1,...` as a user types it: argparse alone would read the vector as an unknown option."""
    out = cli("robot", "fk", "stair2", "--q", "-0.5,1,0,1.5,0,0.3,0", "--json")
    assert out.returncode == 0, out.stderr
    reply = json.loads(out.stdout)
    assert reply["robot"] == "stair2" and len(reply["T_base_frame"]) == 4
    out = cli("robot", "fk", "stair2", "--q", "-0.5,1")
    assert out.returncode == 2 and "needs 7 values" in out.stderr
    out = cli("robot", "fk", "stair2", "--q", "-x")
    assert out.returncode == 2 and "Traceback" not in out.stderr
