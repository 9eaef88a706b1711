"""Node configuration: how a process joins the Zenoh network. Read from ``--config FILE`` (JSON) and flags."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

__all__ = ["ConfigError", "NodeConfig", "load_node_config"]

Mode = Literal["embedded", "peer", "client", "router"]


class ConfigError(ValueError):
    """A configuration file or flag is invalid."""


class _NodeFile(BaseModel):
    """The file format of ``--config``; see deploy/*.json."""

    model_config = ConfigDict(extra="forbid", strict=True)
    mode: Mode = "client"
    connect: Annotated[list[Annotated[str, Field(max_length=256)]], Field(max_length=32)] = []
    listen: Annotated[list[Annotated[str, Field(max_length=256)]], Field(max_length=32)] = []
    instance: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")] | None = None
    workers: Annotated[int, Field(ge=1, le=64)] = 2
    max_queue: Annotated[int, Field(ge=1, le=10_000)] = 64
    record: str | None = None
    viewer: str | None = None
    execute_allowed: bool = True
    zenoh: dict[str, Any] = {}  # raw zenoh settings, key path -> JSON value (e.g. {"transport/...": ...})
    # component configs per service name, read by stairgrasp.clients.wiring.load_service_configs
    services: dict[str, dict[str, Any]] = {}


@dataclass(frozen=True)
class NodeConfig:
    """How to open the Zenoh session of this process and serve its services.

    ``embedded``: an in-process peer with no listener and no scouting (demo, most tests); ``client``: join the
    network through the router(s) in ``connect`` (what services and clients do: every service a client of
    its host's router); ``peer``: mesh with other peers, which needs a ``listen`` endpoint they can reach;
    ``router``: a Python session in router mode, listening on ``listen``. Multicast scouting is always off:
    endpoints are explicit.
    """

    mode: Mode = "embedded"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    instance: str | None = None
    workers: int = 2
    max_queue: int = 64
    record: str | None = None
    viewer: str | None = None
    execute_allowed: bool = True
    zenoh: tuple[tuple[str, str], ...] = field(default=())  # (key path, JSON5 value)

    def __post_init__(self) -> None:
        for ep in (*self.connect, *self.listen):
            if "/" not in ep or not ep.split("/", 1)[0] in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream"):
                raise ConfigError(f"endpoint {ep!r} must look like tcp/HOST:PORT")
        if self.mode == "embedded" and (self.connect or self.listen):
            raise ConfigError("embedded mode has no network: drop --connect/--listen or choose peer/client")
        if self.mode == "client" and not self.connect:
            raise ConfigError("client mode needs at least one --connect endpoint")

    def with_overrides(self, **kw: Any) -> "NodeConfig":
        return replace(self, **{k: v for k, v in kw.items() if v is not None})

    def zenoh_config(self):
        import zenoh

        conf = zenoh.Config()
        mode = "peer" if self.mode == "embedded" else self.mode
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.mode in ("peer", "embedded"):
            conf.insert_json5("scouting/gossip/enabled", "false" if self.mode == "embedded" else "true")
        for key, value in self.zenoh:
            conf.insert_json5(key, value)
        return conf


def load_node_config(path: str | Path | None, **overrides: Any) -> NodeConfig:
    """Read a node config file (JSON) and apply command-line overrides (None = not given)."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            raw = json.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"config file {p} does not exist") from None
        except (OSError, ValueError) as e:
            raise ConfigError(f"config file {p} is not readable JSON: {e}") from None
        try:
            parsed = _NodeFile.model_validate(raw)
        except ValidationError as e:
            first = e.errors()[0]
            raise ConfigError(f"config file {p}: {'.'.join(map(str, first['loc']))}: {first['msg']}") from None
        data = parsed.model_dump(exclude={"services"})
        data["connect"] = tuple(data["connect"])
        data["listen"] = tuple(data["listen"])
        data["zenoh"] = tuple((k, json.dumps(v)) for k, v in data["zenoh"].items())
    for key, value in overrides.items():
        if value is not None:
            data[key] = tuple(value) if isinstance(value, list) else value
    try:
        return NodeConfig(**data)
    except TypeError as e:
        raise ConfigError(str(e)) from None
