"""gait_record.record_cdr: records written straight to CDR, byte for byte rosbags' serializer.

Oracle: ``serialize(to_message(record, ROSBAGS_TYPES))`` (rosbags' generated CDR code) over
many random records chosen to walk every alignment case: strings of 0-9 bytes (ASCII and
multi-byte UTF-8) before 4- and 8-byte fields, empty and non-empty arrays, 0-3 markers of
0-4 points, negative stamps. The bytes decode back to the record a subscriber gets.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from gait_contract.conversions import from_message, to_message
from gait_contract.records import (
    DiagnosticRecord,
    JointStateRecord,
    LineStrip,
    MarkerArrayRecord,
    MultiArrayRecord,
)
from gait_contract.topics import DIAGNOSTIC_ARRAY, FLOAT64_MULTI_ARRAY, JOINT_STATE, MARKER_ARRAY
from gait_record import record_cdr
from gait_record.record_cdr import encode
from gait_record.schemas import ROSBAGS_TYPES, decode_record, serialize, typestore

_ALPHABET = ['a', 'B', '_', '7', 'é', 'ß', '→']


def _text(rng: np.random.Generator) -> str:
    return ''.join(rng.choice(_ALPHABET, size=int(rng.integers(0, 10))))


def _stamp(rng: np.random.Generator) -> float:
    return float(rng.choice([0.0, 0.01, 1.23, -0.25, 1e6 + 0.123456789, rng.uniform(-5, 50)]))


def _floats(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.normal(size=n) * 10.0 ** rng.integers(-3, 4)


def _joint_state(rng: np.random.Generator) -> JointStateRecord:
    n = int(rng.integers(0, 6))
    names = tuple(_text(rng) for _ in range(n))
    sizes = [int(rng.choice([0, n])) for _ in range(3)]
    return JointStateRecord(_stamp(rng), names, *(_floats(rng, k) for k in sizes))


def _multi_array(rng: np.random.Generator) -> MultiArrayRecord:
    dims = tuple((_text(rng), int(rng.integers(0, 99)), int(rng.integers(0, 999)))
                 for _ in range(int(rng.integers(0, 4))))
    return MultiArrayRecord(dims, _floats(rng, int(rng.integers(0, 12))))


def _markers(rng: np.random.Generator) -> MarkerArrayRecord:
    strips = tuple(
        LineStrip(_text(rng), int(rng.integers(-3, 99)),
                  _floats(rng, 3 * int(rng.integers(0, 5))).reshape(-1, 3),
                  tuple(float(c) for c in rng.uniform(0, 1, 4)), float(rng.uniform(0, 0.1)))
        for _ in range(int(rng.integers(0, 4))))
    return MarkerArrayRecord(_stamp(rng), strips, frame_id=_text(rng))


def _diagnostic(rng: np.random.Generator) -> DiagnosticRecord:
    values = tuple((_text(rng), _text(rng)) for _ in range(int(rng.integers(0, 5))))
    return DiagnosticRecord(_stamp(rng), _text(rng), int(rng.integers(0, 4)), _text(rng),
                            _text(rng), values)


CASES = [(JOINT_STATE, _joint_state), (FLOAT64_MULTI_ARRAY, _multi_array),
         (MARKER_ARRAY, _markers), (DIAGNOSTIC_ARRAY, _diagnostic)]


@pytest.mark.parametrize('msg_type, make', CASES, ids=[c[0] for c in CASES])
def test_bytes_equal_rosbags_serializer(msg_type, make) -> None:
    rng = np.random.default_rng(zlib.crc32(msg_type.encode()))
    for _ in range(300):
        record = make(rng)
        expected = serialize(to_message(record, msg_type, ROSBAGS_TYPES), msg_type)
        assert encode(record, msg_type) == expected, record


@pytest.mark.parametrize('msg_type, make', CASES, ids=[c[0] for c in CASES])
def test_bytes_decode_to_what_a_subscriber_gets(msg_type, make) -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        record = make(rng)
        direct = from_message(to_message(record, msg_type, ROSBAGS_TYPES), msg_type)
        back = decode_record(encode(record, msg_type), msg_type)
        if msg_type == MARKER_ARRAY:  # colours travel as float32
            assert [s.rgba for s in back.strips] == [
                tuple(float(np.float32(c)) for c in s.rgba) for s in direct.strips]
            back = MarkerArrayRecord(back.stamp_s, tuple(
                LineStrip(s.ns, s.id, s.points, d.rgba, s.width_m)
                for s, d in zip(back.strips, direct.strips, strict=True)), back.frame_id)
        assert _same(back, direct)


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if hasattr(a, '__dataclass_fields__'):
        return type(a) is type(b) and all(
            _same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return a == b


def test_repeated_parts_come_from_the_caches_unchanged() -> None:
    # the same names / strips again (cached bytes) must give the same bytes as the first time
    rng = np.random.default_rng(3)
    names = ('trunk', 'right_thigh', 'é→')
    for _ in range(20):
        js = JointStateRecord(_stamp(rng), names, _floats(rng, 3), _floats(rng, 3))
        assert encode(js, JOINT_STATE) == serialize(
            to_message(js, JOINT_STATE, ROSBAGS_TYPES), JOINT_STATE)
        strips = tuple(LineStrip('plant', i, _floats(rng, 9).reshape(3, 3)) for i in range(4))
        ma = MarkerArrayRecord(_stamp(rng), strips, frame_id=rng.choice(['world', 'w', '']))
        assert encode(ma, MARKER_ARRAY) == serialize(
            to_message(ma, MARKER_ARRAY, ROSBAGS_TYPES), MARKER_ARRAY)


def test_marker_constants_are_the_type_store_ones() -> None:
    marker = typestore.types['visualization_msgs/msg/Marker']
    assert (record_cdr._LINE_STRIP, record_cdr._ADD) == (marker.LINE_STRIP, marker.ADD)


def test_refuses_what_to_message_refuses() -> None:
    js = JointStateRecord(0.0, ('a',), [1.0])
    with pytest.raises(TypeError, match='needs a MultiArrayRecord'):
        encode(js, FLOAT64_MULTI_ARRAY)
    with pytest.raises(ValueError, match='no conversion'):
        encode(js, 'std_msgs/msg/String')
    with pytest.raises(ValueError, match='not finite'):
        encode(JointStateRecord(math.nan, ('a',), [1.0]), JOINT_STATE)
    with pytest.raises(ValueError, match='does not fit'):
        encode(DiagnosticRecord(3e9, 'x', 0, ''), DIAGNOSTIC_ARRAY)
    with pytest.raises(ValueError, match='not a byte'):
        encode(DiagnosticRecord(0.0, 'x', 256, ''), DIAGNOSTIC_ARRAY)
    # an empty marker array has no header: any stamp goes, as in to_message
    empty = MarkerArrayRecord(math.inf, ())
    assert encode(empty, MARKER_ARRAY) == serialize(
        to_message(empty, MARKER_ARRAY, ROSBAGS_TYPES), MARKER_ARRAY)
