"""The shared service runtime: sessions from config, services with worker pools, callers, error replies."""

from .build import BuildContext, BuiltinRobots, no_builtin_robots
from .caller import Caller, RemoteError
from .config import ConfigError, NodeConfig, load_node_config
from .node import open_session
from .service import CallContext, Service, Verb, config_hash, package_version

__all__ = ["BuildContext", "BuiltinRobots", "no_builtin_robots", "Caller", "RemoteError", "ConfigError", "NodeConfig", "load_node_config", "open_session",
           "CallContext", "Service", "Verb", "config_hash", "package_version"]
