"""``stairgrasp serve`` and ``stairgrasp router``: long-running processes that stop cleanly on SIGTERM/SIGINT."""

from __future__ import annotations

import logging
import os
import re
import signal
import socket
import threading
import time
from collections.abc import Mapping
from contextlib import ExitStack
from typing import Any

from stairgrasp.clients.wiring import DEFAULT_SERVICES, get_service, start_services
from stairgrasp.services.recorder import Recorder
from stairgrasp.services.runtime import NodeConfig, open_session

__all__ = ["default_instance", "run_services", "run_router"]

log = logging.getLogger(__name__)


def default_instance() -> str:
    host = re.sub(r"[^A-Za-z0-9_.\-]", "-", socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


def _stop_event() -> threading.Event:
    stop = threading.Event()

    def handle(signum: int, _frame: Any) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGTERM, handle)
    signal.signal(signal.SIGINT, handle)
    return stop


def run_services(names: list[str], config: NodeConfig, ready: Any = None,
                 service_configs: Mapping[str, Any] | None = None) -> int:
    """Serve ``names`` (every default service when empty) with their component configs until a signal."""
    names = list(names) or list(DEFAULT_SERVICES)
    for name in names:
        get_service(name)  # unknown names fail before any session opens
    stop = _stop_event()
    recorder = Recorder(config.record, config.viewer)
    with open_session(config) as session, ExitStack() as stack:
        services = start_services(stack, session, names, config, recorder, config.instance or default_instance(),
                                  service_configs)
        if ready is not None:
            ready(services)
        log.info("serving %s; SIGTERM stops", ", ".join(names))
        while not stop.wait(0.2):
            pass
        t0 = time.monotonic()
    log.info("stopped in %.2f s", time.monotonic() - t0)
    return 0


def run_router(config: NodeConfig, ready: Any = None) -> int:
    stop = _stop_event()
    with open_session(config):
        if ready is not None:
            ready(None)
        log.info("router listening on %s", ", ".join(config.listen))
        while not stop.wait(0.2):
            pass
    return 0
