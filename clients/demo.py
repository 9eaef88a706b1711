"""``stairgrasp demo``: every service and the simulated STAIR 2 in one process, one grasp, a short summary."""

from __future__ import annotations

import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from stairgrasp import protocol as p
from stairgrasp.adapters.stair2.service import SimAdapterConfig
from stairgrasp.clients.client import GraspClient, GraspError
from stairgrasp.services.recorder import Recorder
from stairgrasp.clients.wiring import DEFAULT_SERVICES, embedded_services
from stairgrasp.services.runtime import Caller, NodeConfig, open_session

__all__ = ["run_demo", "wait_for_services"]

DEFAULT_SCENE = "table_box"


def wait_for_services(caller: Caller, names: tuple[str, ...], timeout: float = 30.0) -> None:
    """Wait until every service of ``names`` has a live instance (``adapter:ROBOT``: the adapter serving that
    robot)."""
    def up(name: str) -> bool:
        service, _, instance = name.partition(":")
        live = caller.instances(service)
        return instance in live if instance else bool(live)

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(up(n) for n in names):
            return
        time.sleep(0.05)
    missing = [n for n in names if not up(n)]
    raise RuntimeError(f"services did not come up: {missing}")


class _ProgressLine:
    """One status line, rewritten in place on a terminal, one line per stage otherwise."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def __call__(self, progress: p.Progress) -> None:
        text = f"[{progress.elapsed_s:5.1f} s] {progress.stage:<8} {progress.message}"
        if self.tty:
            self.stream.write("\r\033[K" + text[:150])
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")


def summary(result: p.GraspResult, record: Path | None) -> str:
    stages = {s.name: s for s in result.funnel.stages}
    lines = [f"request {result.request_id} on {result.robot} ({result.strategy.value})"]
    if "targets" in stages:
        t, d, a, h = (stages.get(k) for k in ("targets", "directions", "arm", "hand"))
        sd = stages.get("standoffs")
        ik = f"{sd.count_in} palm poses (directions x standoffs) -> {sd.count_out} IK solutions" if sd else \
            f"{d.count_out} IK solutions"
        lines.append(f"  search: {t.count_in} grasp points -> {d.count_out} directions -> {ik} -> "
                     f"{a.count_out} collision-free arm configurations -> {h.count_out} candidates")
    if result.chosen is not None:
        c = result.chosen
        pos = ", ".join(f"{v:.3f}" for v in c.T_world_palm.position)
        rank = next((k for k, r in enumerate(result.ranking) if r.status == "chosen"), None)
        lines.append(f"  chosen: rank {rank + 1 if rank is not None else '?'} of {len(result.ranking)} shown, "
                     f"P(good) = {c.score:.2f}, spread {c.spread}, opening {c.opening:.1f}, "
                     f"standoff {1e3 * c.standoff:.0f} mm, palm at ({pos}) m")
        rehearsed = [r for r in result.ranking if r.rehearsed is not None]
        if rehearsed:
            held = [r.index for r in rehearsed if r.rehearsed]
            lines.append(f"  rehearsed: {len(rehearsed)} candidates on the perceived copy; "
                         + (f"candidate {held[0]} held there and was planned first" if held else "none held there"))
        tried = sum(1 for r in result.ranking if r.status != "not_tried")
        lines.append(f"  planned: {result.outcome.planned} after {tried} tried; "
                     f"trajectory {result.trajectory.times[-1]:.1f} s" if result.trajectory else
                     f"  planned: {result.outcome.planned}")
    o = result.outcome
    if o.executed:
        lines.append(f"  executed in simulation: lifted = {o.lifted}, held through the shake = {o.held}")
    lines.append("  stage ms: " + ", ".join(f"{k} {v:.0f}" for k, v in result.stage_ms.items()))
    if record is not None:
        lines.append(f"  recording: {record / result.recording_id}/*.rrd  "
                     f"(open with: .venv/bin/rerun {record / result.recording_id}/*.rrd)")
    return "\n".join(lines)


def run_demo(scene: str = DEFAULT_SCENE, record: str | None = None, seed: int = 0, strategy: str = "comparative",
             out: Any = sys.stdout, rehearse: int = 0) -> int:
    """Plan and execute one grasp in simulation; 0 when the object is held."""
    record_dir = Path(record) if record else None
    config = NodeConfig(mode="embedded", workers=2)
    recorder = Recorder(record_dir)
    with open_session(config) as session, ExitStack() as stack:
        embedded_services(stack, session, config, recorder, {"adapter": SimAdapterConfig(scene=scene, seed=seed)})
        with GraspClient(session=session) as client:
            wait_for_services(client.caller, tuple(DEFAULT_SERVICES))
            progress = _ProgressLine(out)
            try:
                result = client.grasp(strategy=strategy, execute=True, timeout=60.0, on_progress=progress,
                                      robot="stair2", seed=seed, rehearse=rehearse)
            except GraspError as e:
                progress.done()
                print(f"no grasp: {e.code.value} at {e.stage}: {e.message}", file=out)
                return 1
            progress.done()
    print(summary(result, record_dir), file=out)
    return 0 if result.outcome.held else 1
