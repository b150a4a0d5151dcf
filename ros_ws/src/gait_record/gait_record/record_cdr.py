"""CDR bytes of a contract record written directly, without building a message object.

``encode(record, type_name)`` returns exactly the bytes of
``serialize(to_message(record, type_name, ROSBAGS_TYPES), type_name)`` (little-endian CDR with
the 4-byte encapsulation header, every primitive aligned to its size from the end of that
header, zero padding, nothing after the last field) for the five message types of
``gait_contract.conversions`` and raises what ``to_message`` raises for a record that does not
fit (``TypeError``, ``ValueError``). It is several times faster: the constant parts of a
message (empty header frames, identity poses, the unused texture and mesh fields of a
``Marker``, ...) are precomputed bytes, and arrays are copied in one piece.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from gait_contract.conversions import Record, check_record, stamp_to_time
from gait_contract.records import (
    ClockRecord,
    DiagnosticRecord,
    JointStateRecord,
    MarkerArrayRecord,
    MultiArrayRecord,
)
from gait_contract.topics import (
    CLOCK_TYPE,
    DIAGNOSTIC_ARRAY,
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    MARKER_ARRAY,
)

__all__ = ['encode']

_HEADER = b'\x00\x01\x00\x00'
"""CDR encapsulation: little endian, no options."""
_ZEROS = bytes(8)
_U32 = struct.Struct('<I').pack
_I32 = struct.Struct('<i').pack
_TIME = struct.Struct('<iI').pack
_COLOR = struct.Struct('<4f').pack
_MARKER_IDS = struct.Struct('<3i').pack
_F64 = struct.Struct('<d').pack
_EMPTY_STRING = b'\x01\x00\x00\x00\x00'
_LINE_STRIP, _ADD = 4, 0
"""``visualization_msgs/Marker`` constants (checked against the type store in the tests)."""


def _align(buf: bytearray, n: int) -> None:
    """Pad with zeros so that the data offset (after the 4-byte header) is a multiple of n."""
    r = (len(buf) - 4) & (n - 1)
    if r:
        buf += _ZEROS[:n - r]


def _string(buf: bytearray, text: str) -> None:
    data = text.encode()
    r = (len(buf) - 4) & 3
    if r:
        buf += _ZEROS[:4 - r]
    buf += _U32(len(data) + 1)
    buf += data
    buf += b'\x00'


_KEYS: dict[str, bytes] = {}
"""Encoded ``DiagnosticStatus`` keys and names (length, bytes, terminator): the same few on
every message."""


def _key_string(buf: bytearray, text: str) -> None:
    """``_string`` for a string that recurs (a diagnostic key or name), cached."""
    data = _KEYS.get(text)
    if data is None:
        raw = text.encode()
        data = _U32(len(raw) + 1) + raw + b'\x00'
        if len(_KEYS) < 1024:
            _KEYS[text] = data
    r = (len(buf) - 4) & 3
    if r:
        buf += _ZEROS[:4 - r]
    buf += data


def _f64_sequence(buf: bytearray, values: Any) -> None:
    arr = np.asarray(values, dtype='<f8').reshape(-1)
    _align(buf, 4)
    buf += _U32(arr.size)
    if arr.size:
        _align(buf, 8)
        buf += arr.tobytes()


def _header(buf: bytearray, stamp_s: float, frame_id: str) -> None:
    _align(buf, 4)
    buf += _TIME(*stamp_to_time(stamp_s))
    if frame_id == '':
        buf += _EMPTY_STRING
    else:
        _string(buf, frame_id)


_NAMES: dict[tuple[str, ...], bytes] = {}
"""Encoded ``JointState.name`` sequences (they start at the same offset in every message)."""


def _joint_state(buf: bytearray, r: JointStateRecord) -> None:
    _header(buf, r.stamp_s, '')
    try:
        names = _NAMES.get(r.names)
    except TypeError:  # an unhashable name: encoded below (and refused there)
        names = None
    if names is None:
        start = len(buf)
        _align(buf, 4)
        buf += _U32(len(r.names))
        for name in r.names:
            _string(buf, name)
        if len(_NAMES) < 64 and all(type(n) is str for n in r.names):
            _NAMES[r.names] = bytes(buf[start:])
    else:
        buf += names
    _f64_sequence(buf, r.position)
    _f64_sequence(buf, r.velocity)
    _f64_sequence(buf, r.effort)


def _multi_array(buf: bytearray, r: MultiArrayRecord) -> None:
    buf += _U32(len(r.dims))
    for label, size, stride in r.dims:
        _string(buf, label)
        _align(buf, 4)
        buf += _U32(size)
        buf += _U32(stride)
    _align(buf, 4)
    buf += _U32(0)  # data_offset
    _f64_sequence(buf, r.data)


def _marker_tail() -> bytes:
    """Fields after ``points`` (all 4-byte aligned, starting 4-byte aligned), constant."""
    tail = bytearray(_HEADER)  # offsets relative to a 4-aligned start: any 4-aligned origin
    tail += _U32(0)  # colors: empty
    _string(tail, '')  # texture_resource
    _header(tail, 0.0, '')  # texture.header
    _string(tail, '')  # texture.format
    _align(tail, 4)
    tail += _U32(0)  # texture.data: empty
    tail += _U32(0)  # uv_coordinates: empty
    _string(tail, '')  # text
    _string(tail, '')  # mesh_resource
    _string(tail, '')  # mesh_file.filename
    _align(tail, 4)
    tail += _U32(0)  # mesh_file.data: empty
    tail += b'\x00'  # mesh_use_embedded_materials
    return bytes(tail[4:])


_MARKER_TAIL = _marker_tail()
_IDENTITY_POSE = struct.pack('<7d', 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
_LIFETIME_AND_LOCK = _TIME(0, 0) + b'\x00'  # lifetime 0 (forever), frame_locked false


_STRIP_PARTS: dict[tuple[Any, ...], tuple[bytes, bytes]] = {}
"""Per ``(ns, id, width, rgba, header length mod 4)``: the marker bytes after the header up to
the pose (``ns``, ``id``, ``type``, ``action``; relative to a 4-aligned marker start) and
from the pose to ``points`` (pose, scale, colour, lifetime, frame lock and the padding to the
points count; 8-aligned start)."""


def _strip_parts(strip: Any, header_len: int) -> tuple[bytes, bytes]:
    key = (strip.ns, strip.id, strip.width_m, strip.rgba, header_len & 3)
    try:
        parts = _STRIP_PARTS.get(key)
    except TypeError:  # unhashable fields: encode without the cache
        key, parts = None, None
    if parts is None:
        ids = bytearray(_HEADER) + bytes(header_len)  # offsets as in a 4-aligned marker
        _string(ids, strip.ns)
        _align(ids, 4)
        ids += _MARKER_IDS(int(strip.id), _LINE_STRIP, _ADD)
        r, g, b, a = (float(c) for c in strip.rgba)
        rest = (_IDENTITY_POSE + _F64(float(strip.width_m)) + _ZEROS + _ZEROS
                + _COLOR(r, g, b, a) + _LIFETIME_AND_LOCK + bytes(3))  # 105 bytes, pad to 4
        parts = (bytes(ids[4 + header_len:]), rest)
        if key is not None and len(_STRIP_PARTS) < 256:
            _STRIP_PARTS[key] = parts
    return parts


def _marker_array(buf: bytearray, r: MarkerArrayRecord) -> None:
    buf += _U32(len(r.strips))
    if not r.strips:
        return
    frame = bytearray(_HEADER)  # the header every marker shares, encoded 4-byte aligned
    _header(frame, r.stamp_s, r.frame_id)
    header = bytes(frame[4:])
    for strip in r.strips:
        ids, rest = _strip_parts(strip, len(header))
        _align(buf, 4)
        buf += header
        buf += ids
        _align(buf, 8)
        buf += rest
        points = np.asarray(strip.points, dtype='<f8').reshape(-1, 3)
        buf += _U32(len(points))  # at 8k + 108: the points start 8-aligned
        if len(points):
            buf += points.tobytes()
        buf += _MARKER_TAIL


def _diagnostic_array(buf: bytearray, r: DiagnosticRecord) -> None:
    _header(buf, r.stamp_s, '')
    _align(buf, 4)
    buf += _U32(1)
    buf.append(int(r.level))
    _key_string(buf, r.name)
    _string(buf, r.message)
    _key_string(buf, r.hardware_id)
    _align(buf, 4)
    buf += _U32(len(r.values))
    for key, value in r.values:
        _key_string(buf, str(key))
        _string(buf, str(value))


def _clock(buf: bytearray, record: ClockRecord) -> None:
    buf += _TIME(*stamp_to_time(record.stamp_s))


_ENCODERS: dict[str, Callable[[bytearray, Any], None]] = {
    JOINT_STATE: _joint_state,
    FLOAT64_MULTI_ARRAY: _multi_array,
    MARKER_ARRAY: _marker_array,
    DIAGNOSTIC_ARRAY: _diagnostic_array,
    CLOCK_TYPE: _clock,
}


def encode(record: Record, type_name: str) -> bytes:
    """CDR bytes of the ``type_name`` message carrying ``record`` (see the module docstring).

    Raises:
        TypeError: ``record`` does not match ``type_name``.
        ValueError: unsupported ``type_name``, or a value the message cannot carry.
    """
    check_record(record, type_name)
    buf = bytearray(_HEADER)
    _ENCODERS[type_name](buf, record)
    return bytes(buf)
