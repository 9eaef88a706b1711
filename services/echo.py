"""The diagnostic ``echo`` service: returns what it is sent (round-trip and codec benchmarks, smoke tests)."""

from __future__ import annotations

import time
from dataclasses import dataclass

from stairgrasp import protocol as p

from .runtime import BuildContext, CallContext, Service, Verb

__all__ = ["EchoConfig", "CONFIG", "build"]


@dataclass(frozen=True)
class EchoConfig:
    """The echo service has nothing to configure."""


CONFIG = EchoConfig


def _echo(message: p.Echo, ctx: CallContext) -> p.Echo:
    if message.sleep_s:
        end = time.monotonic() + message.sleep_s
        while time.monotonic() < end:  # sleep in slices so a deadline is honoured
            ctx.check("echo")
            time.sleep(min(0.05, max(0.0, end - time.monotonic())))
    ctx.log.text(f"echo {message.text!r}")
    return message


def build(ctx: BuildContext, config: EchoConfig = EchoConfig()) -> Service:
    return Service(ctx.session, "echo", ctx.instance, [Verb("echo", p.Echo, _echo)], workers=ctx.node.workers,
                   max_queue=ctx.node.max_queue, recorder=ctx.recorder)
