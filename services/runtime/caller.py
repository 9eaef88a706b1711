"""Calling services: find live instances by liveliness, pick one, turn silence into ``unavailable`` (or
``forbidden`` when a live instance's query was dropped by the router's access control)."""

from __future__ import annotations

import itertools
import logging
import threading
import time
from typing import Any

import zenoh

from stairgrasp import protocol as p

__all__ = ["RemoteError", "Caller"]

log = logging.getLogger(__name__)

# A get that ends with no reply before SILENT_EARLY of its timeout was answered by the network, not by the
# clock: the queryable went away (a crashed worker: ``unavailable``) or a router's access control dropped the
# query (measured with zenoh 1.10: the querier's get ends at once with no reply; ``forbidden``). The two are
# told apart by watching the instance's liveliness token for DENIED_RECHECK_S [s].
SILENT_EARLY = 0.8
DENIED_RECHECK_S = 0.4


class RemoteError(p.ProtocolError):
    """A service answered with an error, or no instance answered at all."""

    def __init__(self, code: p.ErrorCode, message: str, details: dict | None = None, stage: str | None = None,
                 service: str = "", instance: str = "") -> None:
        super().__init__(code, message, details, stage)
        self.service, self.instance = service, instance

    @classmethod
    def from_reply(cls, reply: p.ErrorReply, service: str, instance: str) -> "RemoteError":
        return cls(reply.code, reply.message, dict(reply.details), reply.stage, service, instance)


class _Instances:
    """The live instances of one service, kept by a liveliness subscriber (history on)."""

    def __init__(self, session: Any, service: str) -> None:
        self.service = service
        self.alive: set[str] = set()
        self.lock = threading.Lock()
        self.created = time.monotonic()
        pattern = p.alive_pattern(service)
        self.sub = session.liveliness().declare_subscriber(pattern, self._on_sample, history=True)
        # the history arrives asynchronously: seed the set once synchronously
        for reply in session.liveliness().get(pattern, timeout=1.0):
            if reply.ok is not None:
                self._add(str(reply.ok.key_expr))

    def _add(self, key: str) -> None:
        parsed = p.keys.parse_alive_key(key)
        if parsed and parsed[0] == self.service:
            with self.lock:
                self.alive.add(parsed[1])

    def _on_sample(self, sample: Any) -> None:
        parsed = p.keys.parse_alive_key(str(sample.key_expr))
        if not parsed or parsed[0] != self.service:
            return
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.alive.discard(parsed[1])
            else:
                self.alive.add(parsed[1])

    def snapshot(self) -> list[str]:
        with self.lock:
            return sorted(self.alive)

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception as e:
            log.debug("undeclare liveliness subscriber: %s", e)


class Caller:
    """Calls verbs of services on a session; thread-safe.

    Picks the instance with the fewest calls in flight from this caller (ties: round robin). An instance
    that gives no reply, or answers ``unavailable`` or ``overloaded`` (its queue full), is skipped and the next one
    tried, up to ``attempts``; when none answered and one was overloaded, the answer is ``overloaded``.
    When no instance is known yet (a session opened a moment ago), the first attempt waits up to
    ``discovery_wait_s`` for one to show before answering ``unavailable``. A live instance whose query a
    router's access control dropped is ``forbidden`` and not retried elsewhere (``_denied``).
    """

    def __init__(self, session: Any, discovery_wait_s: float = 2.0) -> None:
        self.session = session
        self.discovery_wait_s = discovery_wait_s  # how long a first call waits for a live instance to show
        self._services: dict[str, _Instances] = {}
        self._in_flight: dict[tuple[str, str], int] = {}
        self._rr = itertools.count()
        self._lock = threading.Lock()

    def __enter__(self) -> "Caller":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        with self._lock:
            for inst in self._services.values():
                inst.close()
            self._services.clear()

    def instances(self, service: str) -> list[str]:
        """The live instances of ``service``, sorted. A subscriber younger than ``discovery_wait_s`` that knows
        none yet is waited for (until it finds one or comes of age): through a router, the tokens of other
        processes can arrive a moment after the subscriber is declared, and "none live" must not be answered
        from a view that is not complete yet. An older subscriber's answer is final at once."""
        inst = self._subscriber(service)
        found = inst.snapshot()
        while not found and time.monotonic() - inst.created < self.discovery_wait_s:
            time.sleep(0.05)
            found = inst.snapshot()
        return found

    def is_live(self, service: str, instance: str) -> bool:
        """Whether ``instance`` of ``service`` is live. As ``instances``, a young subscriber is waited for until
        it sees that instance or comes of age: one process's token (an in-process adapter's) arriving first must
        not make another process's look absent (a request naming a robot whose adapter runs elsewhere)."""
        inst = self._subscriber(service)
        while instance not in inst.snapshot():
            if time.monotonic() - inst.created >= self.discovery_wait_s:
                return False
            time.sleep(0.05)
        return True

    def _subscriber(self, service: str) -> "_Instances":
        with self._lock:
            inst = self._services.get(service)
        if inst is None:
            created = _Instances(self.session, service)
            with self._lock:
                inst = self._services.setdefault(service, created)
            if inst is not created:
                created.close()
        return inst

    def call(self, service: str, verb: str, message: p.WireModel, *, timeout: float = 10.0,
             request_id: str | None = None, instance: str | None = None,
             expect: type[p.WireModel] | None = None, attempts: int = 3, record: bool = False) -> p.WireModel:
        """Send ``message`` to ``service``'s ``verb`` and return the decoded reply; raise ``RemoteError``.
        ``record``: the call is part of a grasp request, so the service records it (the coordinator's calls)."""
        request_id = request_id or p.new_request_id()
        end = time.monotonic() + timeout
        tried: list[str] = []
        last: RemoteError | None = None
        for _ in range(max(1, attempts)):
            left = end - time.monotonic()
            if left <= 0:
                break
            choices = [instance] if instance else [i for i in self.instances(service) if i not in tried]
            if not choices and not tried:
                choices = self._await_instances(service, min(self.discovery_wait_s, max(0.0, left)))
            if not choices:
                break
            chosen = self._pick(service, choices)
            tried.append(chosen)
            try:
                return self._call_one(service, chosen, verb, message, left, request_id, expect, record)
            except RemoteError as e:
                if e.code not in (p.ErrorCode.UNAVAILABLE, p.ErrorCode.OVERLOADED) or instance:
                    raise
                # an overloaded instance is alive: its answer is kept unless another instance does better
                if last is None or last.code != p.ErrorCode.OVERLOADED:
                    last = e
                log.info("%s/%s %s (%s); trying another instance", service, chosen, e.code.value, e.message)
        if last is not None:
            raise last
        raise RemoteError(p.ErrorCode.UNAVAILABLE if time.monotonic() < end else p.ErrorCode.TIMEOUT,
                          f"no live instance of {service!r} answered {verb!r}" + (f" (tried {tried})" if tried else ""),
                          {"service": service, "verb": verb}, stage=service, service=service)

    def _await_instances(self, service: str, wait_s: float) -> list[str]:
        """A session opened a moment ago may not have learnt the live tokens yet: poll briefly."""
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            time.sleep(0.05)
            found = self.instances(service)
            if found:
                return found
        return []

    def _pick(self, service: str, choices: list[str]) -> str:
        with self._lock:
            start = next(self._rr) % len(choices)
            rotated = choices[start:] + choices[:start]
            return min(rotated, key=lambda i: self._in_flight.get((service, i), 0))

    def _call_one(self, service: str, instance: str, verb: str, message: p.WireModel, timeout: float,
                  request_id: str, expect: type[p.WireModel] | None, record: bool = False) -> p.WireModel:
        key = p.service_key(service, instance, verb)
        payload = p.encode(message, request_id, deadline=time.time() + timeout, record=record)
        slot = (service, instance)
        with self._lock:
            self._in_flight[slot] = self._in_flight.get(slot, 0) + 1
        started = time.monotonic()
        try:
            replies = self.session.get(key, payload=payload, timeout=timeout)
            for reply in replies:
                if reply.ok is not None:
                    try:
                        return p.decode(reply.ok.payload.to_bytes(), expect=expect).message
                    except p.ProtocolError as e:
                        raise RemoteError(p.ErrorCode.INTERNAL, f"{service}/{instance} sent a bad reply: {e.message}",
                                          stage=service, service=service, instance=instance) from None
                err = reply.err
                try:
                    decoded = p.decode(err.payload.to_bytes(), expect=p.ErrorReply).message
                except p.ProtocolError:
                    raise RemoteError(p.ErrorCode.UNAVAILABLE,
                                      f"{service}/{instance}: {err.payload.to_string()[:200]}",
                                      stage=service, service=service, instance=instance) from None
                raise RemoteError.from_reply(decoded, service, instance)
        finally:
            with self._lock:
                self._in_flight[slot] -= 1
        if time.monotonic() - started < SILENT_EARLY * timeout and self._denied(service, instance, key):
            raise RemoteError(p.ErrorCode.FORBIDDEN,
                              f"{service}/{instance} is live and serves {verb!r}, but the query got no reply at all: "
                              "the router's access control (Zenoh access_control: this session's certificate "
                              f"common name may not send 'query' on {key}) most likely dropped it",
                              {"service": service, "instance": instance, "verb": verb, "key": key}, stage=service,
                              service=service, instance=instance)
        raise RemoteError(p.ErrorCode.UNAVAILABLE, f"{service}/{instance} gave no reply to {verb!r}",
                          {"service": service, "instance": instance, "verb": verb}, stage=service,
                          service=service, instance=instance)

    def _denied(self, service: str, instance: str, key: str) -> bool:
        """After a get that ended early with no reply: was the query dropped by the router's access control?

        An instance that crashed or stopped also ends a get early (its queryable goes), but its liveliness
        token goes with it. So: for ``DENIED_RECHECK_S``, the instance must stay in the liveliness view and a
        queryable on ``key`` must be known to this session (a querier's matching status: Zenoh tells a session
        of the queryables it may reach; an ACL that drops the query does not hide the declaration). A live
        instance that does not serve the verb has no matching queryable: ``unavailable``, not ``forbidden``.
        """
        try:
            querier = self.session.declare_querier(key)
        except Exception as e:  # a session closing under the call: no verdict
            log.debug("declare querier on %s: %s", key, e)
            return False
        try:
            end = time.monotonic() + DENIED_RECHECK_S
            matching = False
            while True:
                if instance not in self.instances(service):
                    return False
                matching = matching or bool(querier.matching_status.matching)
                if time.monotonic() >= end:
                    return matching
                time.sleep(0.05)
        finally:
            try:
                querier.undeclare()
            except Exception as e:  # a closed session has undeclared it already
                log.debug("undeclare querier: %s", e)
