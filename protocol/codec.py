"""The binary frame every message travels in.

Layout (all integers little-endian)::

    bytes 0-3    magic b"SGW1"
    bytes 4-7    u32 E: length of the envelope JSON
    bytes 8-11   u32 B: length of the body JSON
    E bytes      envelope JSON: {"protocol": "stairgrasp", "version": "1.0", "kind": "SensorFrame",
                                  "request_id": "...", "deadline": 1765560000.0 | null}
    B bytes      body JSON: the message of that kind; its array fields are ArrayRefs (protocol.arrays)
    0-7 bytes    zero padding to a multiple of 8 from the start of the frame
    ...          the blob section: the arrays, each at its ArrayRef offset (8-byte aligned)

The envelope is read first and checked alone: another protocol or another major version is refused with
``unsupported_version`` before the body is looked at. Minor versions are compatible in both directions only
for the kinds and fields both sides know (unknown fields are refused: ``extra="forbid"``).
"""

from __future__ import annotations

import json
import struct
import uuid
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field, ValidationError

from . import messages as m
from .arrays import ALIGN, BlobWriter
from .errors import ErrorCode, ProtocolError

__all__ = ["PROTOCOL", "VERSION", "MAGIC", "MAX_MESSAGE_BYTES", "KINDS", "Envelope", "Decoded",
           "encode", "decode", "new_request_id", "error_from_validation"]

PROTOCOL = "stairgrasp"
VERSION = "1.2"  # 1.1: the envelope's ``record``; 1.2: ``PlanRequest.plane``
MAJOR = 1
MAGIC = b"SGW1"
_PREFIX = struct.Struct("<4sII")
MAX_ENVELOPE_BYTES = 4096
MAX_BODY_BYTES = 8 * 1024 * 1024
MAX_MESSAGE_BYTES = 128 * 1024 * 1024

KINDS: dict[str, type[m.WireModel]] = {
    cls.__name__: cls
    for cls in (
        m.SensorFrame, m.PointCloud, m.Scene, m.Candidate, m.Candidates, m.Scores, m.Trajectory,
        m.GraspRequest, m.GraspResult, m.Progress, m.ErrorReply, m.RobotDescription, m.Health,
        m.HealthRequest, m.RobotState, m.Echo, m.CaptureRequest, m.Capture, m.DescribeRequest,
        m.ResetRequest, m.ExecuteRequest, m.ExecutionReport, m.PerceiveRequest, m.ExpandRequest,
        m.ScoreRequest, m.ProposeRequest, m.PlanRequest, m.Plan, m.CancelRequest, m.Ack, m.RehearseRequest,
        m.Rehearsal, m.OutcomeReport,
    )
}


class Envelope(m.WireModel):
    protocol: Literal["stairgrasp"]
    version: str = Field(pattern=r"^\d{1,3}\.\d{1,3}$")
    kind: str = Field(min_length=1, max_length=64)
    request_id: str = Field(min_length=1, max_length=m.MAX_NAME, pattern=r"^[A-Za-z0-9_.:\-]+$")
    deadline: float | None = None  # [s] since the epoch; past it the reply is a ``timeout`` error
    record: bool = False  # part of a grasp request: the receiver records its handling (a call on its own is not)


@dataclass(frozen=True)
class Decoded:
    envelope: Envelope
    message: m.WireModel


def new_request_id() -> str:
    return uuid.uuid4().hex


def encode(message: m.WireModel, request_id: str | None = None, deadline: float | None = None,
           record: bool = False) -> bytes:
    """Serialise a message into one frame. Each array is copied once, into the returned bytes. ``record``: the
    message is part of a grasp request, and the service that handles it records what it does."""
    kind = type(message).__name__
    if kind not in KINDS:
        raise ProtocolError(ErrorCode.INTERNAL, f"{kind} is not a wire message kind")
    envelope = Envelope(protocol=PROTOCOL, version=VERSION, kind=kind,
                        request_id=request_id or new_request_id(), deadline=deadline, record=record)
    writer = BlobWriter()
    body = message.model_dump_json(context={"blobs": writer}).encode()
    head = envelope.model_dump_json().encode()
    start = _PREFIX.size + len(head) + len(body)
    pad = (-start) % ALIGN
    return b"".join([_PREFIX.pack(MAGIC, len(head), len(body)), head, body, bytes(pad), *writer.parts])


def decode(data: bytes | bytearray | memoryview, expect: type[m.WireModel] | tuple[type, ...] | None = None) -> Decoded:
    """Parse and validate one frame; raises ``ProtocolError`` with the right code for every bad input."""
    view = memoryview(data).cast("B") if not isinstance(data, bytes) else memoryview(data)
    n = len(view)
    if n > MAX_MESSAGE_BYTES:
        raise ProtocolError(ErrorCode.TOO_LARGE, f"message of {n} bytes exceeds {MAX_MESSAGE_BYTES}")
    if n < _PREFIX.size:
        raise ProtocolError(ErrorCode.BAD_REQUEST, f"not a stairgrasp message: {n} bytes is shorter than its prefix")
    magic, head_len, body_len = _PREFIX.unpack_from(view, 0)
    if magic != MAGIC:
        raise ProtocolError(ErrorCode.BAD_REQUEST, f"not a stairgrasp message: magic {bytes(magic)!r}")
    if head_len > MAX_ENVELOPE_BYTES or body_len > MAX_BODY_BYTES:
        raise ProtocolError(ErrorCode.TOO_LARGE, "envelope or body JSON above its bound")
    start = _PREFIX.size + head_len + body_len
    if start > n:
        raise ProtocolError(ErrorCode.BAD_REQUEST, f"truncated message: header says {start} bytes, got {n}")
    envelope = _envelope(view[_PREFIX.size:_PREFIX.size + head_len])
    cls = KINDS.get(envelope.kind)
    if cls is None:
        raise ProtocolError(ErrorCode.BAD_REQUEST, f"unknown message kind {envelope.kind!r}",
                            {"kind": envelope.kind[:64]})
    if expect is not None and not issubclass(cls, expect):
        names = [c.__name__ for c in (expect if isinstance(expect, tuple) else (expect,))]
        raise ProtocolError(ErrorCode.BAD_REQUEST, f"expected {' or '.join(names)}, got {envelope.kind}")
    blobs = view[start + (-start) % ALIGN:]
    body = view[_PREFIX.size + head_len:start]
    try:
        message = cls.model_validate_json(bytes(body), context={"blobs": blobs})
    except ValidationError as e:
        raise error_from_validation(e, envelope.kind) from None
    return Decoded(envelope, message)


def _envelope(raw: memoryview) -> Envelope:
    try:
        obj: Any = json.loads(bytes(raw))
    except (ValueError, RecursionError) as e:  # not UTF-8, not JSON, or nested deeper than Python's stack
        raise ProtocolError(ErrorCode.BAD_REQUEST, f"envelope is not JSON: {e}") from None
    if not isinstance(obj, dict):
        raise ProtocolError(ErrorCode.BAD_REQUEST, "envelope must be a JSON object")
    if obj.get("protocol") != PROTOCOL:
        raise ProtocolError(ErrorCode.UNSUPPORTED_VERSION, f"protocol {obj.get('protocol')!r} is not {PROTOCOL!r}")
    version = obj.get("version")
    major = version.split(".", 1)[0] if isinstance(version, str) else None
    if major != str(MAJOR):
        raise ProtocolError(ErrorCode.UNSUPPORTED_VERSION,
                            f"protocol version {version!r} is not supported; this side speaks {VERSION}",
                            {"supported": VERSION})
    try:
        return Envelope.model_validate(obj)
    except ValidationError as e:
        raise error_from_validation(e, "Envelope") from None


def error_from_validation(e: ValidationError, kind: str) -> ProtocolError:
    errors = e.errors(include_url=False, include_input=False)
    code = ErrorCode.TOO_LARGE if any(err["type"] in ("too_large", "too_long") for err in errors) else ErrorCode.BAD_REQUEST
    first = errors[0]
    where = ".".join(str(p) for p in first["loc"]) or kind
    details: dict[str, str | int] = {"kind": kind, "errors": len(errors), "field": where[:120], "type": first["type"]}
    return ProtocolError(code, f"invalid {kind}: {where}: {first['msg']}", details)
