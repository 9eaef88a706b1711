"""Fuzzing (issue #16): every decoder and file reader returns a valid object or raises its module's typed error.

For any input: the wire codec returns a message that encodes and decodes back to itself or raises
``ProtocolError`` with a wire code; the CAN puck decoders return in-range values that encode back to the frame
or raise ``can_protocol.ProtocolError``; the scene, mesh, node-config, component-config and model readers
return a valid object or raise ``SceneError``, ``ConfigError``, ``SelectionError`` or perception's
``ModelError``. Never another exception (KeyError, TypeError, RecursionError, OverflowError, ...), a hang or a
huge allocation from a small input.

These are short deterministic runs (``derandomize=True``). ``scripts/fuzz.py`` drives the same ``TARGETS`` for
minutes, with hypothesis or coverage-guided with atheris (docs/fuzzing.md). Inputs are arbitrary bytes and
structured mutations of valid documents (every message kind, the shipped scenes, models and configs).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
import struct
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from stairgrasp import protocol as p
from stairgrasp.adapters.stair2 import objects
from stairgrasp.adapters.stair2.scene import (
    MAX_FRICTION,
    SCENES_DIR,
    ObjectSpec,
    Scene,
    SceneError,
    load_scene,
    object_parts,
    scene_from_dict,
)
from stairgrasp.adapters.wam import can_protocol as cp
from stairgrasp.clients.wiring import SERVICES, load_service_configs, service_configs_from_json
from stairgrasp.protocol.arrays import ALLOWED_DTYPES
from stairgrasp.protocol.codec import MAGIC
from stairgrasp.services.perception import classifier
from stairgrasp.services.perception.errors import ModelError
from stairgrasp.services.runtime.config import ConfigError, NodeConfig, load_node_config
from stairgrasp.services.runtime.dataclass_io import dataclass_to_json
from stairgrasp.services.selection import model as selection
from stairgrasp.services.selection.errors import SelectionError

from messages_examples import all_examples, same

REPO = Path(__file__).resolve().parent.parent
FUZZ = settings(max_examples=200, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])

# --- JSON values and their mutations -----------------------------------------------------------------------------

EDGE_NUMBERS = (0, -1, 1, 2, 3, 4, 7, 8, 64, 255, 2**31 - 1, 2**31, 2**32, 2**53 + 1, 2**63, 2**64, -2**63,
                10**400, -10**400, 0.5, -0.0, 1e-300, 5e-324, 1e308, -1e308, 1e300, math.nan, math.inf, -math.inf)
EDGE_STRINGS = ("", "a", "random", "box", "mesh", "hulls", "float32", "1.0", "2.0", "\x00", "\ud800", "é",
                "a" * 300, "../x", "tcp/127.0.0.1:7447", "x.obj", "x.stl")
_leaves = (st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12)
           | st.sampled_from(EDGE_NUMBERS) | st.sampled_from(EDGE_STRINGS))
json_values = st.recursive(_leaves, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=8) | st.sampled_from(EDGE_STRINGS), inner, max_size=4),
                           max_leaves=12)


def _paths(doc: Any, at: tuple = ()) -> Iterator[tuple]:
    """Every node of a JSON document, as the key path to it (() is the root)."""
    yield at
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        yield from _paths(v, (*at, k))


def _get(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _near(value: Any) -> st.SearchStrategy:
    """Values close to ``value``: the edits most likely to pass some checks and trip a later one."""
    if isinstance(value, bool):
        return st.sampled_from((not value, int(value), None, str(value).lower()))
    if isinstance(value, (int, float)):
        near = [value + 1, value - 1, -value, 2 * value, 0]
        if abs(value) <= sys.float_info.max:  # (an integer beyond it has no float neighbours)
            f = float(value)
            near += [f, f * 1e6, f / 1e6, f + 1e-9, f - 1e-9, int(f)]
        return st.sampled_from(near) | st.sampled_from(EDGE_NUMBERS)
    if isinstance(value, str):
        return st.sampled_from((value + "x", value[:-1], value * 40, value.upper(), "", " " + value)) | st.text(
            max_size=6)
    if isinstance(value, list):
        drops = [value[:i] + value[i + 1:] for i in range(len(value))]
        return st.sampled_from([*drops, value + value[-1:], value[::-1], [], [value]]) if value else st.just([0])
    if isinstance(value, dict):
        return st.sampled_from([{k: v for k, v in value.items() if k != drop} for drop in value] + [{}, [value]])
    return json_values


@st.composite
def mutated_json(draw: st.DrawFn, docs: st.SearchStrategy, max_edits: int = 3) -> Any:
    """A document of ``docs`` with 1..max_edits edits at random places: a near value, any value, a deletion,
    or a new member."""
    doc = copy.deepcopy(draw(docs))
    for _ in range(draw(st.integers(1, max_edits))):
        path = draw(st.sampled_from(list(_paths(doc))))
        old = _get(doc, path)
        op = draw(st.sampled_from(("near", "near", "any", "delete", "add")))
        if op == "delete" and path:
            del _get(doc, path[:-1])[path[-1]]
        elif op == "add" and isinstance(old, dict):
            old[draw(st.text(max_size=8) | st.sampled_from(sorted(old) or ["x"]))] = draw(json_values)
        elif op == "add" and isinstance(old, list):
            old.insert(draw(st.integers(0, len(old))), draw(json_values))
        else:
            new = draw(_near(old) if op == "near" else json_values)
            if path:
                _get(doc, path[:-1])[path[-1]] = new
            else:
                doc = new
    return doc


@st.composite
def edited_bytes(draw: st.DrawFn, data: bytes, max_edits: int = 4) -> bytes:
    """``data`` with bit flips, overwritten, inserted and deleted bytes, or cut short."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, max_edits))):
        op = draw(st.sampled_from(("flip", "set", "insert", "delete", "truncate")))
        i = draw(st.integers(0, len(b)))
        if op == "flip" and i < len(b):
            b[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and i < len(b):
            b[i] = draw(st.integers(0, 255))
        elif op == "insert":
            b[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del b[i:i + draw(st.integers(1, 16))]
        elif op == "truncate":
            del b[i:]
    return bytes(b)


def _dumps(value: Any) -> bytes:
    return json.dumps(value).encode()


def file_bytes(docs: st.SearchStrategy, rehash: Callable[[Any], Any] = lambda d: d) -> st.SearchStrategy:
    """The content of a JSON file: mutated documents (``rehash`` makes a checksum match again), any JSON, any
    bytes, deep nesting, cut-short and byte-edited documents."""
    mutated = mutated_json(docs).map(rehash).map(_dumps)
    return st.one_of(
        mutated, mutated,
        json_values.map(_dumps),
        st.binary(max_size=256),
        st.integers(1, 4000).map(lambda d: b"[" * d + b"]" * d),
        st.integers(1, 4000).map(lambda d: b'{"a":' * d + b"0" + b"}" * d),
        st.tuples(docs.map(_dumps), st.integers(0, 10**6)).map(lambda t: t[0][:t[1] % (len(t[0]) + 1)]),
        mutated.flatmap(edited_bytes),
    )


@functools.cache
def _json_file(path: Path) -> Any:
    return json.loads(path.read_text())


def _scratch_file(name: str, data: bytes, then: Callable[[Path], Any]) -> Any:
    with tempfile.TemporaryDirectory(prefix="stairgrasp-fuzz-") as d:
        path = Path(d) / name
        path.write_bytes(data)
        return then(path)


# --- the wire codec --------------------------------------------------------------------------------------------

WIRE_CODES = {p.ErrorCode.BAD_REQUEST, p.ErrorCode.UNSUPPORTED_VERSION, p.ErrorCode.TOO_LARGE}
ARRAY_KEYS = {"dtype", "shape", "offset", "nbytes"}


def check_frame(case: bytes | tuple[bytes, p.ErrorCode | None]) -> str:
    """``decode`` gives a message that round-trips, or a ``ProtocolError`` with a wire code (``want``, if
    given: an oversize array must be ``too_large``). Returns the outcome: the kind decoded or the code."""
    data, want = case if isinstance(case, tuple) else (case, None)
    try:
        decoded = p.decode(data)
    except p.ProtocolError as e:
        assert e.code in WIRE_CODES, e
        assert want is None or e.code == want, f"{e} where {want} was due"
        return e.code.value
    assert want is None, f"decoded a frame that is {want}"
    assert type(decoded.message) is p.KINDS[decoded.envelope.kind]
    env = decoded.envelope  # encoded again with the same envelope fields, in this side's version
    again = p.decode(p.encode(decoded.message, **env.model_dump(exclude={"protocol", "version", "kind"})))
    assert again.envelope == env.model_copy(update={"version": p.VERSION}) and same(again.message, decoded.message)
    return "decoded"


@functools.cache
def _frames() -> tuple[bytes, ...]:
    """A valid frame of every message kind, at three sizes."""
    return tuple(p.encode(message, request_id=f"req-{seed}", deadline=1.5 if seed else None)
                 for seed, n in ((0, 1), (1, 3), (2, 17)) for _, message in sorted(all_examples(seed, n).items()))


def _split(frame: bytes) -> tuple[Any, Any, bytes]:
    _, head_len, body_len = struct.unpack_from("<4sII", frame)
    start = 12 + head_len + body_len
    return (json.loads(frame[12:12 + head_len]), json.loads(frame[12 + head_len:start]),
            frame[start + (-start) % 8:])


def _assemble(head: Any, body: Any, blobs: bytes, lengths: tuple[int, int] | None = None) -> bytes:
    h, b = json.dumps(head).encode(), json.dumps(body).encode()
    start = 12 + len(h) + len(b)
    head_len, body_len = lengths or (len(h), len(b))
    return struct.pack("<4sII", MAGIC, head_len, body_len) + h + b + bytes((-start) % 8) + blobs


_u32 = st.integers(0, 2**32 - 1)
_dims = st.integers(0, 6) | st.sampled_from((-1, 2**31, 2**32 + 3, 2**63, 2**64, 10**30, True))


@st.composite
def mutated_frames(draw: st.DrawFn) -> tuple[bytes, p.ErrorCode | None]:
    """A valid frame with its bytes, its prefix lengths, its envelope, its body or one of its array references
    changed; an oversize array (a small frame that declares more elements than the field allows) must be
    refused ``too_large`` before its bytes are looked for."""
    frame = draw(st.sampled_from(_frames()))
    head, body, blobs = _split(frame)
    refs = [q for q in _paths(body) if isinstance(_get(body, q), dict) and set(_get(body, q)) == ARRAY_KEYS]
    how = draw(st.sampled_from(("bytes", "lengths", "envelope", "body", "array", "array", "oversize", "blobs")))
    if how == "bytes":
        return draw(edited_bytes(frame)), None
    if how == "lengths":
        h, b = len(json.dumps(head)), len(json.dumps(body))
        lengths = draw(st.tuples(st.integers(max(0, h - 9), h + 9) | _u32, st.integers(max(0, b - 9), b + 9) | _u32))
        return _assemble(head, body, blobs, lengths), None
    if how == "envelope":
        return _assemble(draw(mutated_json(st.just(head))), body, blobs), None
    if how == "blobs":
        return _assemble(head, body, draw(edited_bytes(blobs)) if len(blobs) > 64 else draw(
            st.binary(min_size=len(blobs), max_size=len(blobs)))), None
    if how == "body" or not refs:
        return _assemble(head, draw(mutated_json(st.just(body))), blobs), None
    ref = _get(body, draw(st.sampled_from(refs)))
    if how == "oversize":
        count = draw(st.integers(7_000_000, 2**40))
        ref["shape"] = draw(st.sampled_from(([count], [count, 3], [count, 4, 4], [count, 1, 1, 1])))
        ref["nbytes"] = math.prod(ref["shape"]) * ALLOWED_DTYPES.get(ref["dtype"], np.dtype("u1")).itemsize
        return _assemble(head, body, blobs), p.ErrorCode.TOO_LARGE
    field = draw(st.sampled_from(("dtype", "shape", "offset", "nbytes", "consistent", "consistent", "keys")))
    if field == "dtype":
        ref["dtype"] = draw(st.sampled_from([*ALLOWED_DTYPES, "float16", "complex64", "<f4", ">f4", "O"]) | _leaves)
    elif field == "shape":
        ref["shape"] = draw(st.lists(_dims, max_size=6) | _leaves)
    elif field == "offset":
        ref["offset"] = draw(st.sampled_from((0, 1, 7, 8, -8, len(blobs), len(blobs) + 8, 2**63, 2**64)) | _leaves
                             | st.integers(0, len(blobs) + 64).map(lambda x: x - x % 8))
    elif field == "nbytes":
        ref["nbytes"] = draw(st.integers(-8, 2 * len(blobs) + 8) | _leaves)
    elif field == "keys":
        del ref[draw(st.sampled_from(sorted(ARRAY_KEYS)))]
        ref.update(draw(st.dictionaries(st.sampled_from(("dtype", "shape", "offset", "nbytes", "x")), _leaves)))
    else:  # another dtype and shape with matching nbytes, in bounds: reaches the messages' own checks
        ref["dtype"] = draw(st.sampled_from(sorted(ALLOWED_DTYPES)))
        ref["shape"] = draw(st.lists(st.integers(0, 6), max_size=5))
        ref["nbytes"] = math.prod(ref["shape"]) * ALLOWED_DTYPES[ref["dtype"]].itemsize
        ref["offset"] = draw(st.integers(0, len(blobs) // 8)) * 8
        blobs += draw(st.binary(min_size=ref["nbytes"], max_size=ref["nbytes"]))
    return _assemble(head, body, blobs), None


@st.composite
def frame_like_bytes(draw: st.DrawFn) -> bytes:
    """Bytes behind a right or near-right prefix: any envelope and body bytes, any blob section."""
    head = draw(st.binary(max_size=64) | json_values.map(_dumps)
                | st.sampled_from([f'{{"protocol":"stairgrasp","version":"1.0","kind":"{k}","request_id":"r"}}'
                                   .encode() for k in sorted(p.KINDS)]))
    body = draw(st.binary(max_size=64) | json_values.map(_dumps))
    magic = draw(st.sampled_from((MAGIC, b"SGW2", b"sgw1")))
    lengths = draw(st.just((len(head), len(body))) | st.tuples(_u32, _u32))
    return struct.pack("<4sII", magic, *lengths) + head + body + draw(st.binary(max_size=64))


frames_any = st.binary(max_size=2048) | frame_like_bytes()


@FUZZ
@given(frames_any)
@example(struct.pack("<4sII", MAGIC, 3000, 2) + b"[" * 3000 + b"{}")  # RecursionError in the envelope's json.loads
@example(_assemble({"protocol": "stairgrasp", "version": "1.1", "kind": "Ack", "request_id": "r"}, {}, b""))
def test_codec_decodes_any_bytes_or_raises_a_wire_error(data: bytes) -> None:
    check_frame(data)


@settings(FUZZ, max_examples=600)
@given(mutated_frames())
def test_codec_refuses_mutated_frames_with_a_wire_error(case: tuple[bytes, p.ErrorCode | None]) -> None:
    check_frame(case)


def test_a_decoded_plane_normal_is_a_unit_vector() -> None:
    """Found by fuzzing: the squares of 1e300 overflowed to inf and the normal was divided down to (0, 0, 0)."""
    head, body, blobs = _split(next(f for f in _frames() if p.decode(f).envelope.kind == "RehearseRequest"))
    body["plane"]["normal"] = [1e300, 1e300, 1e300]
    normal = p.decode(_assemble(head, body, blobs)).message.plane.normal
    assert math.isclose(math.hypot(*normal), 1.0)


def test_codec_mutations_start_from_every_message_kind() -> None:
    kinds = {p.decode(f).envelope.kind for f in _frames()}
    assert kinds == set(p.KINDS)


# --- the CAN puck protocol ---------------------------------------------------------------------------------------

def check_can_id(value: Any) -> str:
    """``decode_id`` splits an 11-bit ID into parts that ``can_id`` joins back, or raises its ProtocolError."""
    try:
        cid = cp.decode_id(value)
    except cp.ProtocolError:
        assert not (isinstance(value, int) and 0 <= value < 0x800)
        return "ProtocolError"
    assert 0 <= cid.src <= 31 and 0 <= cid.dst <= 31
    assert cp.can_id(cid.src, cid.dst, cid.group) == value
    return "decoded"


def check_can_payload(data: bytes | bytearray) -> str:
    """Each payload decoder returns in-range values that encode back to the frame, or raises ProtocolError.
    Returns the decoders that accepted it."""
    accepted = []
    for decode in (cp.decode_get, cp.decode_set, cp.decode_position, cp.unpack_torques):
        try:
            out = decode(data)
        except cp.ProtocolError:
            continue
        accepted.append(decode.__name__)
        if decode is cp.decode_get:
            assert 0 <= out <= 127 and cp.encode_get(out) == data
        elif decode is cp.decode_set:
            prop, value = out
            bits = 8 * (len(data) - 2)
            assert 0 <= prop <= 127 and -(2 ** (bits - 1)) <= value < 2 ** (bits - 1)
            if len(data) == 6:
                assert cp.encode_set(prop, value) == bytes([data[0], 0]) + bytes(data[2:])
        elif decode is cp.decode_position:
            assert -(2**21) <= out < 2**21 and cp.encode_position(out) == bytes([data[0] & 0x3F, data[1], data[2]])
        else:
            prop, torques = out
            assert 0 <= prop <= 127 and len(torques) == 4 and all(-8192 <= t <= 8191 for t in torques)
            if -8192 not in torques:
                assert cp.pack_torques(prop, torques) == data
    return "+".join(accepted) or "ProtocolError"


can_ids = st.integers(-(2**12), 2**12) | st.integers() | st.sampled_from((None, 1.5, "1", True, b"\x01"))
can_payloads = st.binary(max_size=10) | st.binary(max_size=10).map(bytearray)


@FUZZ
@given(can_ids)
def test_can_ids_decode_or_raise_the_protocol_error(value: Any) -> None:
    check_can_id(value)


@settings(FUZZ, max_examples=500)
@given(can_payloads)
def test_can_payloads_decode_or_raise_the_protocol_error(data: bytes) -> None:
    check_can_payload(data)


# --- mesh files --------------------------------------------------------------------------------------------------

def _stub_decompose(path: Path, scale: float = 1.0, threshold: float = 0.0) -> tuple[np.ndarray, ...]:
    """Stands in for CoACD (seconds a mesh, and a cache under the home directory): the readers' part of
    ``decompose_mesh`` (the vertices and faces MuJoCo reads), the whole mesh as one hull."""
    objects._mesh_faces(path, scale)
    return (objects.mesh_vertices(path, scale),)


def check_mesh(case: tuple[str, bytes, float]) -> str:
    """A mesh file (``.obj`` or ``.stl``) becomes convex parts within 2 m, or a ``SceneError`` (``obj_blocks``
    alone: blocks or an ``ObjectError``)."""
    suffix, data, scale = case

    def read(path: Path) -> str:
        if suffix == ".obj":
            try:
                blocks = objects.obj_blocks(path)
            except objects.ObjectError:
                pass
            else:
                assert all(b.ndim == 2 and b.shape[1] == 3 and len(b) >= 4 for b in blocks)
        shape = objects.ShapeSpec("mesh", (("path", str(path)), ("scale", scale)))
        with mock.patch.object(objects, "decompose_mesh", _stub_decompose):
            try:
                parts = object_parts(ObjectSpec("m", shape, 1000.0, 0.8))
            except SceneError:
                return "SceneError"
        v = np.concatenate([q.vertex_array() + q.pos for q in parts])
        assert np.isfinite(v).all() and (np.ptp(v, axis=0) <= 2.0 + 1e-6).all(), np.ptp(v, axis=0)
        return f"{len(parts)} parts"

    return _scratch_file(f"mesh{suffix}", data, read)


_CUBE_V = [(x, y, z) for x in (0.0, 0.05) for y in (0.0, 0.05) for z in (0.0, 0.05)]
_CUBE_F = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]


def _cube_obj(blocks: int = 2) -> bytes:
    v = [f"v {x} {y} {z + 0.06 * k}" for k in range(blocks) for x, y, z in _CUBE_V]
    f = [f"o part{k}\n" + "\n".join(f"f {a + 8 * k} {b + 8 * k} {c + 8 * k}\nf {a + 8 * k} {c + 8 * k} {d + 8 * k}"
                                    for a, b, c, d in _CUBE_F) for k in range(blocks)]
    return ("\n".join(v + f) + "\n").encode()


def _stl(triangles: np.ndarray, count: int | None = None) -> bytes:
    rec = np.zeros(len(triangles), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = triangles
    return b"\0" * 80 + struct.pack("<I", len(triangles) if count is None else count) + rec.tobytes()


def _cube_stl() -> bytes:
    v = np.array(_CUBE_V)
    return _stl(np.array([v[[a - 1, b - 1, c - 1]] for a, b, c, d in _CUBE_F] +
                         [v[[a - 1, c - 1, d - 1]] for a, b, c, d in _CUBE_F]))


_coord = st.floats(-0.1, 0.1) | st.sampled_from(("nan", "inf", "1e30", "-0", "x", "1e-30", "3.0"))
_index = st.integers(-12, 20).map(str) | st.sampled_from(("1/1", "2//3", "3/4/5", "0", "x", "-0", "99999999999"))
_obj_line = st.one_of(
    st.tuples(_coord, _coord, _coord).map(lambda c: "v " + " ".join(map(str, c))),
    st.lists(_index, min_size=1, max_size=5).map(lambda ix: "f " + " ".join(ix)),
    st.sampled_from(("o a", "o", "g g", "vt 0 0", "vn 0 0 1", "# c", "", "v 1 2", "s off", "mtllib x.mtl")),
    st.text(max_size=12),
)
_facets = st.lists(st.tuples(*[st.floats(-0.125, 0.125, width=32) | st.sampled_from((math.nan, math.inf, 1e30))] * 9)
                   .map(lambda t: np.array(t).reshape(3, 3)), min_size=0, max_size=12)


@st.composite
def obj_meshes(draw: st.DrawFn) -> bytes:
    """A well-formed OBJ of random geometry: 4..16 vertices, 1..3 ``o`` blocks of faces over them."""
    n = draw(st.integers(4, 16))
    lines = [f"v {x} {y} {z}" for x, y, z in draw(st.lists(st.tuples(*[st.floats(-0.2, 0.2)] * 3), min_size=n,
                                                             max_size=n))]
    for k in range(draw(st.integers(1, 3))):
        lines.append(f"o part{k}")
        lines += [f"f {a} {b} {c}" for a, b, c in draw(st.lists(st.tuples(*[st.integers(1, n)] * 3), min_size=1,
                                                                 max_size=12))]
    return ("\n".join(lines) + "\n").encode()


_obj_files = st.one_of(
    obj_meshes(), obj_meshes(),
    st.lists(_obj_line, max_size=30).map(lambda ls: "\n".join(ls).encode()),
    st.tuples(st.lists(_obj_line, max_size=6), st.integers(1, 3)).map(lambda t: _cube_obj(t[1]) + "\n".join(t[0])
                                                                      .encode()),
    st.integers(1, 3).map(_cube_obj).flatmap(edited_bytes),
)
_stl_files = st.one_of(
    st.just(_cube_stl()).flatmap(edited_bytes),
    st.tuples(_facets, st.none() | _u32).map(lambda t: _stl(np.array(t[0]).reshape(-1, 3, 3), t[1])),
)
_scales = st.sampled_from((1.0, 1.0, 1e-4, 0.01, 20.0, 1e4))
mesh_files = (st.tuples(st.just(".obj"), _obj_files, _scales) | st.tuples(st.just(".stl"), _stl_files, _scales)
              | st.tuples(st.sampled_from((".obj", ".stl")), st.binary(max_size=300), _scales))


@settings(FUZZ, max_examples=200)
@given(mesh_files)
@example((".obj", _cube_obj(2) + b"o c\nf 1 2 3 99\n", 1.0))  # a face past the last vertex: an IndexError
@example((".obj", _cube_obj(2) + b"o c\nf 1 x 2\n", 1.0))  # a face index that is no number: a ValueError
def test_mesh_files_become_parts_or_raise_the_scene_error(case: tuple[str, bytes, float]) -> None:
    check_mesh(case)


# --- scenes ------------------------------------------------------------------------------------------------------

_TETRA = [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]]
SHAPES = (
    {"type": "box", "size": [0.05, 0.09, 0.12]}, {"type": "cylinder", "radius": 0.03, "height": 0.1},
    {"type": "sphere", "radius": 0.04}, {"type": "capsule", "radius": 0.02, "length": 0.08},
    {"type": "ellipsoid", "radii": [0.04, 0.03, 0.02]}, {"type": "plate", "radius": 0.1, "thickness": 0.012},
    {"type": "bowl", "radius": 0.08, "height": 0.06, "base_radius": 0.045, "segments": 8},
    {"type": "cup", "radius": 0.04, "height": 0.1, "wall": 0.005}, {"type": "L", "length": 0.2, "width": 0.04},
    {"type": "U", "length": 0.2}, {"type": "C", "length": 0.2}, {"type": "tri_corner", "length": 0.15},
    {"type": "shell", "radii": [0.08, 0.06, 0.04], "opening": "up", "segments": 8},
    {"type": "ring", "radius": 0.06, "tube_radius": 0.01, "segments": 8},
    {"type": "hulls", "parts": [_TETRA, [[x + 0.06, y, z] for x, y, z in _TETRA]]},
    {"type": "mesh", "path": "cube.obj", "scale": 1.0}, {"type": "mesh", "path": "cube.stl"},
)


def _scene_doc(shape: dict) -> dict:
    return {"name": "fuzz", "table": {"center": [0.75, 0.0], "size": [0.8, 1.2], "height": 0.75},
            "placement": {"region": {"x": [0.45, 0.85], "y": [-0.3, 0.3]}, "mode": "clutter", "gap": 0.02},
            "objects": [{"name": "a", "shape": shape, "density": 600, "friction": 0.8, "rgba": [1, 0, 0, 1],
                         "pose": {"x": 0.6, "y": 0.1, "yaw": 0.3, "roll": 1.5},
                         "contact": {"solref": [0.02, 1.0], "solimp": [0.9, 0.95, 0.001, 0.5, 2]}},
                        {"name": "b", "shape": {"type": "box", "size": [0.05, 0.05, 0.05]}, "density": 600}],
            "pad_friction": 0.9}


@functools.cache
def _scene_docs() -> tuple[Any, ...]:
    return (*(_json_file(f) for f in sorted(SCENES_DIR.glob("*.json"))), *map(_scene_doc, SHAPES))


scene_docs = st.deferred(lambda: st.sampled_from(_scene_docs()))


def _valid_scene(scene: Any) -> str:
    """A scene that loaded is valid: its bounds hold and every object is realisable or a SceneError."""
    assert isinstance(scene, Scene) and scene.objects and scene.name
    assert all(0.0 <= o.friction <= MAX_FRICTION and o.density > 0 for o in scene.objects)
    with mock.patch.object(objects, "decompose_mesh", _stub_decompose):
        for obj in scene.objects:
            try:
                parts = object_parts(obj)
            except SceneError:
                continue
            assert parts and all(isinstance(q, objects.Part) for q in parts)
    return "Scene"


def _with_meshes(then: Callable[[Path], Any]) -> Any:
    with tempfile.TemporaryDirectory(prefix="stairgrasp-fuzz-") as d:
        (Path(d) / "cube.obj").write_bytes(_cube_obj(2))
        (Path(d) / "cube.stl").write_bytes(_cube_stl())
        return then(Path(d))


def check_scene_doc(doc: Any) -> str:
    """``scene_from_dict`` of any JSON value: a valid ``Scene`` or a ``SceneError``."""
    def run(base: Path) -> str:
        try:
            scene = scene_from_dict(doc, base_dir=base)
        except SceneError:
            return "SceneError"
        return _valid_scene(scene)

    return _with_meshes(run)


def check_scene_file(data: bytes) -> str:
    """``load_scene`` of a file with any content: a valid ``Scene`` or a ``SceneError``."""
    def run(base: Path) -> str:
        path = base / "scene.json"
        path.write_bytes(data)
        try:
            scene = load_scene(path)
        except SceneError:
            return "SceneError"
        return _valid_scene(scene)

    return _with_meshes(run)


def check_scene_name(name: str) -> str:
    """``load_scene`` of any name or path string: a valid ``Scene`` or a ``SceneError``."""
    try:
        scene = load_scene(name)
    except SceneError:
        return "SceneError"
    return _valid_scene(scene)


scene_values = mutated_json(scene_docs) | json_values
scene_files = file_bytes(scene_docs)
scene_names = st.text(max_size=20) | st.sampled_from(("table_box", "a" * 5000, "../scenes/table_box", "\x00",
                                                        "x.json", "/", "table_box.json", "a" * 5000 + ".json"))


@FUZZ
@given(scene_values)
@example({"name": "s", "objects": [{"shape": {"type": []}, "density": 600}]})  # TypeError: unhashable type
@example({"name": "s", "objects": [{"shape": {"type": "box", "size": [0.1, 0.1, 0.1]}, "density": 10**400}]})
@example({"name": "s", "objects": [{"shape": {"type": "mesh", "path": "a" * 5000 + ".obj"}, "density": 600}]})
def test_scene_documents_validate_or_raise_the_scene_error(doc: Any) -> None:
    check_scene_doc(doc)


@settings(FUZZ, max_examples=200)
@given(scene_files)
@example(b"[" * 3000 + b"]" * 3000)  # RecursionError in json.loads
@example(b"\xff{}")  # UnicodeDecodeError
def test_scene_files_load_or_raise_the_scene_error(data: bytes) -> None:
    check_scene_file(data)


@settings(FUZZ, max_examples=200)
@given(scene_names)
@example("a" * 5000)  # OSError: file name too long
def test_scene_names_load_or_raise_the_scene_error(name: str) -> None:
    check_scene_name(name)


# --- node and component configs ----------------------------------------------------------------------------------

@functools.cache
def _service_sections() -> dict[str, Any]:
    return {name: dataclass_to_json(entry.config_type()) for name, entry in sorted(SERVICES.items())}


@functools.cache
def _node_docs() -> tuple[Any, ...]:
    full = {"mode": "peer", "listen": ["tcp/127.0.0.1:0"], "instance": "a", "workers": 2, "max_queue": 8,
            "record": "r", "viewer": None, "execute_allowed": False, "zenoh": {"transport/unicast/max_links": 2},
            "services": {"search": {}}}
    return (*(_json_file(f) for f in sorted((REPO / "deploy").glob("*.json"))), full)


@functools.cache
def _service_docs() -> tuple[Any, ...]:
    sections = _service_sections()
    return ({"mode": "client", "connect": ["tcp/127.0.0.1:7447"], "services": sections},
            *({"services": {name: section}} for name, section in sections.items()))


def _valid_configs(configs: Any) -> str:
    assert isinstance(configs, dict)
    for name, config in configs.items():
        assert isinstance(config, SERVICES[name].config_type), (name, config)
    return f"{len(configs)} configs"


def check_node_file(data: bytes) -> str:
    """``load_node_config`` of a file with any content: a ``NodeConfig`` (one Zenoh takes) or a ``ConfigError``."""
    def run(path: Path) -> str:
        try:
            node = load_node_config(path)
        except ConfigError:
            return "ConfigError"
        assert isinstance(node, NodeConfig) and 1 <= node.workers <= 64 and node.zenoh_config() is not None
        return "NodeConfig"

    return _scratch_file("node.json", data, run)


def check_service_file(data: bytes) -> str:
    """``load_service_configs`` of a file with any content: component configs or a ``ConfigError``."""
    def run(path: Path) -> str:
        try:
            configs = load_service_configs(path)
        except ConfigError:
            return "ConfigError"
        return _valid_configs(configs)

    return _scratch_file("node.json", data, run)


def check_service_sections(sections: Any) -> str:
    """``service_configs_from_json`` of any JSON value: component configs or a ``ConfigError``."""
    try:
        configs = service_configs_from_json(sections)
    except ConfigError:
        return "ConfigError"
    return _valid_configs(configs)


node_docs = st.deferred(lambda: st.sampled_from(_node_docs()))
service_docs = st.deferred(lambda: st.sampled_from(_service_docs()))
node_files = file_bytes(node_docs)
service_files = file_bytes(service_docs)
service_sections = mutated_json(service_docs.map(lambda d: d["services"]), max_edits=4) | json_values


@FUZZ
@given(node_files)
@example(b"[" * 3000 + b"]" * 3000)  # RecursionError in json.loads
@example(b'{"mode": "peer", "zenoh": {"transport/shared_memory": {"a": 1}}}')  # zenoh.ZError, at session open only
@example(b'{"connect": ["tcp/"]}')  # zenoh.ZError: an endpoint Zenoh cannot parse
def test_node_config_files_load_or_raise_the_config_error(data: bytes) -> None:
    check_node_file(data)


@settings(FUZZ, max_examples=200)
@given(service_files)
@example(b"[" * 3000 + b"]" * 3000)  # RecursionError in json.loads
def test_service_config_files_load_or_raise_the_config_error(data: bytes) -> None:
    check_service_file(data)


@settings(FUZZ, max_examples=300)
@given(service_sections)
@example({"coordinator": {"min_stage_s": 10**400}})  # OverflowError: float() of a float field's integer
@example({"adapter": {"trial": {"hand": {"stall_steps": -10**400}}}})  # OverflowError in a __post_init__ check
def test_service_config_sections_load_or_raise_the_config_error(sections: Any) -> None:
    check_service_sections(sections)


# --- model files -------------------------------------------------------------------------------------------------

def _rehash_selection(doc: Any) -> Any:
    """``doc`` with the sha256 ``load_model`` expects (so that a mutation gets past the checksum)."""
    if isinstance(doc, dict):
        content = {k: v for k, v in doc.items() if k != "sha256"}
        try:
            doc = {**content, "sha256": hashlib.sha256(selection._canonical(content)).hexdigest()}
        except ValueError:  # NaN or Infinity: no checksum to give
            pass
    return doc


def _rehash_perception(doc: Any) -> Any:
    if isinstance(doc, dict) and "model" in doc:
        try:
            doc = {**doc, "sha256": hashlib.sha256(classifier._canonical(doc["model"])).hexdigest()}
        except (TypeError, ValueError):
            pass
    return doc


def check_selection_model(data: bytes) -> str:
    """Selection's ``load_model`` of a file with any content: a ``SelectionModel`` or a ``SelectionError``."""
    def run(path: Path) -> str:
        try:
            model = selection.load_model(path)
        except SelectionError:
            return "SelectionError"
        if isinstance(model, selection.TreeModel):  # the ranking model's format: its trees score finite P(good)
            p_good = selection.score(model, np.zeros((3, len(model.feature_names))))
            assert np.all((p_good >= 0) & (p_good <= 1))
            return "TreeModel"
        assert isinstance(model, selection.SelectionModel) and model.coef.shape == (len(model.feature_names),)
        return "SelectionModel"

    return _scratch_file("selection.json", data, run)


def check_perception_model(data: bytes) -> str:
    """Perception's ``load_model`` of a file with any content: a ``GraspPointModel`` or a ``ModelError``."""
    def run(path: Path) -> str:
        try:
            model = classifier.load_model(path)
        except ModelError:
            return "ModelError"
        assert isinstance(model, classifier.GraspPointModel) and model.coef.shape == (len(model.feature_names),)
        assert np.isfinite(model.predict_proba(np.zeros((1, len(model.feature_names))))).all()
        return "GraspPointModel"

    return _scratch_file("grasp_points.json", data, run)


selection_docs = st.deferred(lambda: st.sampled_from(
    [_json_file(f) for f in sorted((REPO / "services/selection/model").rglob("*.json"))]))
perception_docs = st.deferred(lambda: st.just(_json_file(classifier.SHIPPED_MODEL_PATH)))
selection_files = file_bytes(selection_docs, _rehash_selection)
perception_files = file_bytes(perception_docs, _rehash_perception)


@settings(FUZZ, max_examples=100)
@given(selection_files)
@example(b'{"format": "stairgrasp.selection.logistic", "version": 2, "x": NaN}')  # ValueError from the checksum
@example(b"\xff{}")  # UnicodeDecodeError
@example(b"[" * 3000 + b"]" * 3000)  # RecursionError in json.loads
def test_selection_model_files_load_or_raise_the_selection_error(data: bytes) -> None:
    check_selection_model(data)


@settings(FUZZ, max_examples=150)
@given(perception_files)
@example(b'{"model": [], "sha256": ""}')  # AttributeError: 'list' object has no attribute 'get'
@example(b"[" * 3000 + b"]" * 3000)  # RecursionError in json.loads
def test_perception_model_files_load_or_raise_the_model_error(data: bytes) -> None:
    check_perception_model(data)


def test_rehashed_mutations_get_past_the_checksums(tmp_path: Path) -> None:
    """The model strategies are worth their time only if their edits reach the parsing behind the sha256."""
    doc = _json_file(REPO / "services/selection/model/selection.json")
    path = tmp_path / "selection.json"
    path.write_bytes(_dumps(_rehash_selection({**doc, "metadata": {"edited": True}})))
    assert selection.load_model(path).metadata == {"edited": True}
    doc = _json_file(classifier.SHIPPED_MODEL_PATH)
    path = tmp_path / "grasp_points.json"
    path.write_bytes(_dumps(_rehash_perception({**doc, "model": {**doc["model"], "version": "edited"}})))
    assert classifier.load_model(path).version == "edited"


# --- what scripts/fuzz.py runs -----------------------------------------------------------------------------------

TARGETS: dict[str, tuple[tuple[str, st.SearchStrategy, Callable[[Any], str]], ...]] = {
    "codec": (("bytes", frames_any, check_frame), ("mutations", mutated_frames(), check_frame)),
    "can": (("ids", can_ids, check_can_id), ("payloads", can_payloads, check_can_payload)),
    "scene": (("documents", scene_values, check_scene_doc), ("files", scene_files, check_scene_file),
              ("names", scene_names, check_scene_name)),
    "mesh": (("files", mesh_files, check_mesh),),
    "config": (("node", node_files, check_node_file), ("services", service_files, check_service_file),
               ("sections", service_sections, check_service_sections)),
    "models": (("selection", selection_files, check_selection_model),
               ("perception", perception_files, check_perception_model)),
}
"""Target name -> its (name, strategy, check) parts: the long run's unit (``scripts/fuzz.py --target NAME``).
A check asserts the property for one input and returns its outcome (what was decoded or which typed error)."""
