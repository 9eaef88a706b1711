"""Protocol v1: round trips of every message, and every class of bad input gets its error code."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stairgrasp import protocol as p
from stairgrasp.protocol.codec import MAGIC

from messages_examples import all_examples, same


def test_examples_cover_every_kind():
    assert set(all_examples(0, 3)) == set(p.KINDS) - {"Envelope"}


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300))
def test_every_message_round_trips(seed, n):
    for kind, message in all_examples(seed, n).items():
        data = p.encode(message, request_id="req-1", deadline=123.5)
        decoded = p.decode(data)
        assert decoded.envelope.kind == kind
        assert decoded.envelope.request_id == "req-1" and decoded.envelope.deadline == 123.5
        assert same(decoded.message, message), kind


@settings(max_examples=50, deadline=None)
@given(points=st.lists(st.tuples(*[st.floats(-1e6, 1e6, width=32)] * 3), min_size=0, max_size=200))
def test_cloud_values_survive_bit_exactly(points):
    arr = np.array(points, dtype=np.float32).reshape(-1, 3)
    out = p.decode(p.encode(p.PointCloud(points=arr))).message.points
    assert out.dtype == np.float32 and out.shape == arr.shape and np.array_equal(out, arr)


def test_decoded_arrays_are_read_only_views():
    cloud = p.PointCloud(points=np.ones((10, 3), np.float32))
    out = p.decode(p.encode(cloud)).message.points
    assert not out.flags.writeable


def _frame(envelope: dict, body: bytes, blobs: bytes = b"") -> bytes:
    head = json.dumps(envelope).encode()
    start = 12 + len(head) + len(body)
    return struct.pack("<4sII", MAGIC, len(head), len(body)) + head + body + bytes((-start) % 8) + blobs


ENV = {"protocol": "stairgrasp", "version": "1.0", "kind": "PointCloud", "request_id": "r"}


def _code(data: bytes) -> p.ErrorCode:
    with pytest.raises(p.ProtocolError) as info:
        p.decode(data)
    return info.value.code


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=512))
def test_garbage_bytes_are_bad_requests(data):
    assert _code(data) in (p.ErrorCode.BAD_REQUEST, p.ErrorCode.UNSUPPORTED_VERSION, p.ErrorCode.TOO_LARGE)


def test_truncated_messages():
    data = p.encode(p.PointCloud(points=np.ones((100, 3), np.float32)))
    for cut in (0, 5, 11, 30, len(data) // 2, len(data) - 1):
        assert _code(data[:cut]) == p.ErrorCode.BAD_REQUEST, cut


def test_other_major_version_is_refused_before_the_body_is_read():
    body = b"this is not even json"
    assert _code(_frame({**ENV, "version": "2.0"}, body)) == p.ErrorCode.UNSUPPORTED_VERSION
    assert _code(_frame({**ENV, "version": "0.9"}, body)) == p.ErrorCode.UNSUPPORTED_VERSION
    assert _code(_frame({**ENV, "protocol": "other"}, body)) == p.ErrorCode.UNSUPPORTED_VERSION


def test_newer_minor_version_is_read():
    data = p.encode(p.Ack(ok=True))
    head_len, body_len = struct.unpack_from("<II", data, 4)
    head = json.loads(data[12:12 + head_len])
    patched = _frame({**head, "version": "1.7"}, data[12 + head_len:12 + head_len + body_len])
    assert p.decode(patched).message == p.Ack(ok=True)


def test_unknown_kind_and_unknown_fields():
    assert _code(_frame({**ENV, "kind": "Teleport"}, b"{}")) == p.ErrorCode.BAD_REQUEST
    assert _code(_frame({**ENV, "kind": "Ack"}, b'{"ok": true, "extra": 1}')) == p.ErrorCode.BAD_REQUEST
    assert _code(_frame({**ENV, "kind": "Ack", "surprise": 1}, b'{"ok": true}')) == p.ErrorCode.BAD_REQUEST


def test_nan_and_inf_are_refused_in_fields_and_arrays():
    body = b'{"request_id": "r", "stage": "x", "fraction": NaN, "elapsed_s": 1.0}'
    assert _code(_frame({**ENV, "kind": "Progress"}, body)) == p.ErrorCode.BAD_REQUEST
    blob = np.array([[0.0, np.nan, 1.0]], np.float32).tobytes()
    body = json.dumps({"points": {"dtype": "float32", "shape": [1, 3], "offset": 0, "nbytes": 12}}).encode()
    assert _code(_frame(ENV, body, blob)) == p.ErrorCode.BAD_REQUEST
    with pytest.raises(ValueError):
        p.PointCloud(points=np.array([[np.inf, 0, 0]], np.float32))


def test_oversized_arrays_are_too_large():
    n = p.MAX_POINTS + 1
    body = json.dumps({"points": {"dtype": "float32", "shape": [n, 3], "offset": 0, "nbytes": n * 12}}).encode()
    assert _code(_frame(ENV, body)) == p.ErrorCode.TOO_LARGE
    body = json.dumps({"points": {"dtype": "float32", "shape": [10_000_000, 3], "offset": 0,
                                  "nbytes": 120_000_000}}).encode()
    assert _code(_frame(ENV, body)) == p.ErrorCode.TOO_LARGE


@pytest.mark.parametrize("ref, why", [
    ({"dtype": "float32", "shape": [2, 4], "offset": 0, "nbytes": 32}, "wrong shape"),
    ({"dtype": "float64", "shape": [2, 3], "offset": 0, "nbytes": 48}, "wrong dtype"),
    ({"dtype": "float32", "shape": [2, 3], "offset": 0, "nbytes": 20}, "nbytes mismatch"),
    ({"dtype": "float32", "shape": [2, 3], "offset": 4, "nbytes": 24}, "misaligned"),
    ({"dtype": "float32", "shape": [2, 3], "offset": 8, "nbytes": 24}, "beyond the message"),
    ({"dtype": "float32", "shape": [2, -3], "offset": 0, "nbytes": 24}, "negative dim"),
    ({"dtype": "object", "shape": [2, 3], "offset": 0, "nbytes": 24}, "unknown dtype"),
    ({"dtype": "float32", "shape": [2, 3], "offset": 0}, "missing key"),
    ([1.0, 2.0, 3.0], "a JSON list"),
])
def test_bad_array_refs(ref, why):
    body = json.dumps({"points": ref}).encode()
    assert _code(_frame(ENV, body, bytes(24))) == p.ErrorCode.BAD_REQUEST, why


def test_wrong_shapes_across_fields():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        p.SensorFrame(depth=np.ones((3, 4), np.float32),
                      intrinsics=p.Intrinsics(width=5, height=3, fx=1, fy=1, cx=1, cy=1),
                      T_world_camera=p.Pose(position=(0, 0, 0), quat_xyzw=(0, 0, 0, 1)), stamp=0.0)
    with pytest.raises(ValueError):
        p.Trajectory(joint_names=["a"], positions=rng.normal(size=(3, 1)), times=np.array([0.0, 2.0, 1.0]))
    with pytest.raises(ValueError):
        p.Intrinsics(width=10, height=10, fx=-1.0, fy=1.0, cx=5, cy=5)
    with pytest.raises(ValueError):
        p.Pose(position=(0, 0, 0), quat_xyzw=(0, 0, 0, 2.0))


def test_expect_rejects_another_kind():
    with pytest.raises(p.ProtocolError) as info:
        p.decode(p.encode(p.Ack()), expect=p.Echo)
    assert info.value.code == p.ErrorCode.BAD_REQUEST


def test_whole_message_bound():
    with pytest.raises(p.ProtocolError) as info:
        p.decode(bytes(p.MAX_MESSAGE_BYTES + 1))
    assert info.value.code == p.ErrorCode.TOO_LARGE


def _scores(n: int, order) -> p.Scores:
    return p.Scores(feature_names=["a"], features=np.zeros((n, 1), np.float32), p_good=np.full(n, 0.5, np.float32),
                    order=np.asarray(order, np.int32))


def test_scores_order_is_a_permutation_of_the_candidates():
    assert _scores(3, [2, 0, 1]).order.tolist() == [2, 0, 1]
    assert len(_scores(0, []).order) == 0
    for bad, why in (([0, 1], "one entry per score"), ([0, 0, 1], "permutation"), ([0, 1, 3], "permutation"),
                     ([-1, 0, 1], "permutation")):
        with pytest.raises(ValueError, match=why):
            _scores(3, bad)
    with pytest.raises(ValueError):  # indices, not numbers of another kind
        p.Scores(feature_names=[], features=np.zeros((2, 0), np.float32), p_good=np.full(2, 0.5, np.float32),
                 order=np.array([1.0, 0.0]))


def test_score_request_names_its_ranker():
    from messages_examples import all_examples

    request = all_examples(0, 3)["ScoreRequest"]
    fields = {k: getattr(request, k) for k in type(request).model_fields}
    assert p.ScoreRequest(**{**fields, "ranker": "model", "seed": 0}).ranker == "model"
    defaults = {k: v for k, v in fields.items() if k not in ("ranker", "seed")}
    assert (p.ScoreRequest(**defaults).ranker, p.ScoreRequest(**defaults).seed) == ("model", 0)
    for bad in ({"ranker": "oracle"}, {"ranker": 1}, {"seed": -1}, {"seed": 2**31}):
        with pytest.raises(ValueError):
            p.ScoreRequest(**{**fields, **bad})
