"""Record <-> ROS 2 message conversion, written once for both runtimes.

``to_message`` builds a real ROS 2 message from a record of ``gait_contract.records`` with
the message classes of one *flavour*, given as a ``MessageTypes``: rosbags' Jazzy type store
(local runtime, recorder, bag tools; ``gait_record.schemas.ROSBAGS_TYPES``) or rclpy's
generated classes (``gait_ros``). Every field is passed by keyword, so the same code builds
rosbags dataclasses (no defaults) and rclpy messages alike. ``from_message`` only reads
fields and works on messages of either flavour.

Pure Python plus numpy: imports neither rclpy nor rosbags.

Mapping (type names are ROS 2 names, e.g. ``sensor_msgs/msg/JointState``):

* ``JointStateRecord`` <-> ``sensor_msgs/msg/JointState``; ``header.stamp`` from ``stamp_s``,
  ``frame_id`` empty.
* ``MultiArrayRecord`` <-> ``std_msgs/msg/Float64MultiArray``; ``layout.dim[i]`` =
  ``MultiArrayDimension(label, size, stride)``, ``data_offset`` 0 (a non-zero offset read
  from a foreign message drops the leading values).
* ``MarkerArrayRecord`` <-> ``visualization_msgs/msg/MarkerArray``; one ``LINE_STRIP``
  marker per ``LineStrip`` (action ``ADD``, identity pose, ``scale.x`` = line width in m,
  one colour, points as ``geometry_msgs/Point``, lifetime 0 = forever, not frame-locked).
  Reading takes stamp and frame from the first marker (0 s and ``'world'`` when empty) and
  turns every marker into a strip of its points.
* ``DiagnosticRecord`` <-> ``diagnostic_msgs/msg/DiagnosticArray`` with one
  ``DiagnosticStatus`` (``level`` is a ``byte``; ``values`` are ``KeyValue`` pairs).
  Reading takes the first status; an array without status is a ``ValueError``.
* ``ClockRecord`` <-> ``rosgraph_msgs/msg/Clock`` (``clock`` from ``stamp_s``).

Messages are built to be read, not modified: the message classes of a flavour are looked up
once, and the constant sub-messages of a ``Marker`` (identity pose, zero lifetime, the empty
texture and mesh) and the header of a ``MarkerArray`` are shared between its markers and
between the messages built with one flavour. ``check_record`` performs the checks of
``to_message`` without building anything (for encoders that write bytes directly).
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from gait_contract.records import (
    ClockRecord,
    DiagnosticRecord,
    JointStateRecord,
    LineStrip,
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

__all__ = [
    'SUPPORTED_TYPES',
    'MessageTypes',
    'Record',
    'check_record',
    'from_message',
    'stamp_to_time',
    'time_to_stamp',
    'to_message',
]

Record = (JointStateRecord | MultiArrayRecord | MarkerArrayRecord | DiagnosticRecord
          | ClockRecord)
"""Any record a contract topic carries."""

TIME = 'builtin_interfaces/msg/Time'
DURATION = 'builtin_interfaces/msg/Duration'
HEADER = 'std_msgs/msg/Header'
MULTI_ARRAY_LAYOUT = 'std_msgs/msg/MultiArrayLayout'
MULTI_ARRAY_DIMENSION = 'std_msgs/msg/MultiArrayDimension'
COLOR_RGBA = 'std_msgs/msg/ColorRGBA'
POINT = 'geometry_msgs/msg/Point'
QUATERNION = 'geometry_msgs/msg/Quaternion'
POSE = 'geometry_msgs/msg/Pose'
VECTOR3 = 'geometry_msgs/msg/Vector3'
MARKER = 'visualization_msgs/msg/Marker'
MESH_FILE = 'visualization_msgs/msg/MeshFile'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
DIAGNOSTIC_STATUS = 'diagnostic_msgs/msg/DiagnosticStatus'
KEY_VALUE = 'diagnostic_msgs/msg/KeyValue'

_NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


class MessageTypes(Protocol):
    """The message classes and array conventions of one flavour (rosbags or rclpy).

    Two optional methods cover the field kinds whose Python form differs between flavours;
    when a flavour lacks them the rclpy convention is used: ``uint8_array(values)`` (default
    ``array.array('B', values)``) for ``uint8[]`` fields, and ``byte(value)`` (default
    ``bytes([value])``) for ``byte`` fields such as ``DiagnosticStatus.level``. rosbags
    wants a numpy ``uint8`` array and an ``int`` there.
    """

    def msg_class(self, type_name: str) -> type:
        """The class of ``type_name``, e.g. ``'std_msgs/msg/Header'``."""

    def float_array(self, values: Any) -> Any:
        """A ``float64[]`` field value (numpy array for rosbags, ``array('d')`` for rclpy)."""


def stamp_to_time(stamp_s: float) -> tuple[int, int]:
    """Seconds to ``builtin_interfaces/Time`` fields ``(sec, nanosec)``.

    Rounds to the nearest nanosecond; ``nanosec`` is in ``[0, 1e9)`` also for negative
    stamps (``-0.25 s`` is ``(-1, 750000000)``).

    Raises:
        ValueError: ``stamp_s`` is not finite or ``sec`` does not fit ``int32``.
    """
    if not math.isfinite(stamp_s):
        raise ValueError(f'stamp {stamp_s!r} s is not finite')
    sec, nanosec = divmod(round(stamp_s * _NS_PER_S), _NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f'stamp {stamp_s!r} s does not fit builtin_interfaces/Time')
    return int(sec), int(nanosec)


def time_to_stamp(sec: int, nanosec: int) -> float:
    """``builtin_interfaces/Time`` fields to seconds.

    One rounding: exact at nanosecond resolution up to about 104 days.
    """
    return (int(sec) * _NS_PER_S + int(nanosec)) / _NS_PER_S


def _uint8_array(types: MessageTypes, values: Sequence[int]) -> Any:
    make: Callable[[Sequence[int]], Any] | None = getattr(types, 'uint8_array', None)
    return make(values) if make is not None else array.array('B', values)


def _byte(types: MessageTypes, value: int) -> Any:
    make: Callable[[int], Any] | None = getattr(types, 'byte', None)
    return make(value) if make is not None else bytes([value])


class _Flavour:
    """Per ``MessageTypes``: its classes, looked up once, and shared constant sub-messages."""

    def __init__(self, types: MessageTypes) -> None:
        self.types = types
        self._classes: dict[str, type] = {}
        self._marker_constants: dict[str, Any] | None = None

    def cls(self, type_name: str) -> type:
        found = self._classes.get(type_name)
        if found is None:
            found = self._classes[type_name] = self.types.msg_class(type_name)
        return found

    def header(self, stamp_s: float, frame_id: str) -> Any:
        sec, nanosec = stamp_to_time(stamp_s)
        return self.cls(HEADER)(stamp=self.cls(TIME)(sec=sec, nanosec=nanosec),
                                frame_id=frame_id)

    def marker_constants(self) -> dict[str, Any]:
        """The keyword arguments every ``LINE_STRIP`` marker shares (built once)."""
        if self._marker_constants is None:
            types, cls = self.types, self.cls
            marker = cls(MARKER)
            point = cls(POINT)
            self._marker_constants = {
                'type': int(marker.LINE_STRIP),
                'action': int(marker.ADD),
                'pose': cls(POSE)(
                    position=point(x=0.0, y=0.0, z=0.0),
                    orientation=cls(QUATERNION)(x=0.0, y=0.0, z=0.0, w=1.0)),
                'lifetime': cls(DURATION)(sec=0, nanosec=0),
                'frame_locked': False,
                'texture_resource': '',
                'texture': cls(COMPRESSED_IMAGE)(
                    header=self.header(0.0, ''), format='', data=_uint8_array(types, ())),
                'text': '',
                'mesh_resource': '',
                'mesh_file': cls(MESH_FILE)(filename='', data=_uint8_array(types, ())),
                'mesh_use_embedded_materials': False,
            }
        return self._marker_constants


_FLAVOURS: dict[int, _Flavour] = {}


def _flavour(types: MessageTypes) -> _Flavour:
    found = _FLAVOURS.get(id(types))
    if found is None or found.types is not types:
        found = _FLAVOURS[id(types)] = _Flavour(types)
    return found


def _joint_state(record: JointStateRecord, fl: _Flavour) -> Any:
    types = fl.types
    return fl.cls(JOINT_STATE)(
        header=fl.header(record.stamp_s, ''),
        name=list(record.names),
        position=types.float_array(record.position),
        velocity=types.float_array(record.velocity),
        effort=types.float_array(record.effort),
    )


def _multi_array(record: MultiArrayRecord, fl: _Flavour) -> Any:
    dim_cls = fl.cls(MULTI_ARRAY_DIMENSION)
    layout = fl.cls(MULTI_ARRAY_LAYOUT)(
        dim=[dim_cls(label=label, size=size, stride=stride) for label, size, stride in record.dims],
        data_offset=0,
    )
    return fl.cls(FLOAT64_MULTI_ARRAY)(layout=layout, data=fl.types.float_array(record.data))


def _marker(strip: LineStrip, header: Any, fl: _Flavour) -> Any:
    point_cls = fl.cls(POINT)
    r, g, b, a = (float(c) for c in strip.rgba)
    return fl.cls(MARKER)(
        header=header,
        ns=strip.ns,
        id=int(strip.id),
        scale=fl.cls(VECTOR3)(x=float(strip.width_m), y=0.0, z=0.0),
        color=fl.cls(COLOR_RGBA)(r=r, g=g, b=b, a=a),
        points=[point_cls(x=x, y=y, z=z) for x, y, z in np.asarray(strip.points).tolist()],
        colors=[],
        uv_coordinates=[],
        **fl.marker_constants(),
    )


def _marker_array(record: MarkerArrayRecord, fl: _Flavour) -> Any:
    if not record.strips:
        return fl.cls(MARKER_ARRAY)(markers=[])
    header = fl.header(record.stamp_s, record.frame_id)
    return fl.cls(MARKER_ARRAY)(markers=[_marker(strip, header, fl) for strip in record.strips])


def _check_level(level: int) -> None:
    if not 0 <= int(level) <= 255:
        raise ValueError(f'diagnostic level {level} is not a byte')


def _diagnostic_array(record: DiagnosticRecord, fl: _Flavour) -> Any:
    _check_level(record.level)
    key_value = fl.cls(KEY_VALUE)
    status = fl.cls(DIAGNOSTIC_STATUS)(
        level=_byte(fl.types, int(record.level)),
        name=record.name,
        message=record.message,
        hardware_id=record.hardware_id,
        values=[key_value(key=str(k), value=str(v)) for k, v in record.values],
    )
    return fl.cls(DIAGNOSTIC_ARRAY)(header=fl.header(record.stamp_s, ''), status=[status])


def _clock(record: ClockRecord, fl: _Flavour) -> Any:
    sec, nanosec = stamp_to_time(record.stamp_s)
    return fl.cls(CLOCK_TYPE)(clock=fl.cls(TIME)(sec=sec, nanosec=nanosec))


_TO_MESSAGE: dict[str, tuple[type, Callable[[Any, _Flavour], Any]]] = {
    JOINT_STATE: (JointStateRecord, _joint_state),
    FLOAT64_MULTI_ARRAY: (MultiArrayRecord, _multi_array),
    MARKER_ARRAY: (MarkerArrayRecord, _marker_array),
    DIAGNOSTIC_ARRAY: (DiagnosticRecord, _diagnostic_array),
    CLOCK_TYPE: (ClockRecord, _clock),
}

SUPPORTED_TYPES: frozenset[str] = frozenset(_TO_MESSAGE)
"""Message types ``to_message`` and ``from_message`` handle."""


def _record_class(msg_type: str) -> type:
    try:
        return _TO_MESSAGE[msg_type][0]
    except KeyError:
        raise ValueError(f'no conversion for message type {msg_type!r}') from None


def check_record(record: Record, msg_type: str) -> None:
    """Raise what ``to_message(record, msg_type, ...)`` would raise, building nothing.

    Raises:
        TypeError: ``record`` does not match ``msg_type``.
        ValueError: unsupported ``msg_type``, or a value the message cannot carry (a stamp
            that is not finite or does not fit ``builtin_interfaces/Time``, a diagnostic
            level that is not a byte).
    """
    record_cls = _record_class(msg_type)
    if not isinstance(record, record_cls):
        raise TypeError(f'{msg_type} needs a {record_cls.__name__}, got {type(record).__name__}')
    if isinstance(record, DiagnosticRecord):
        _check_level(record.level)
    if isinstance(record, JointStateRecord | DiagnosticRecord | ClockRecord) or (
            isinstance(record, MarkerArrayRecord) and record.strips):
        stamp_to_time(record.stamp_s)


def to_message(record: Record, msg_type: str, types: MessageTypes) -> Any:
    """Build the ROS 2 message of type ``msg_type`` for ``record``.

    Args:
        record: a record of ``gait_contract.records`` matching ``msg_type``.
        msg_type: ROS 2 type name, one of ``SUPPORTED_TYPES``.
        types: the message flavour to build.

    Raises:
        TypeError: ``record`` does not match ``msg_type``.
        ValueError: unsupported ``msg_type``, or a value the message cannot carry.
    """
    record_cls = _record_class(msg_type)
    if not isinstance(record, record_cls):
        raise TypeError(f'{msg_type} needs a {record_cls.__name__}, got {type(record).__name__}')
    return _TO_MESSAGE[msg_type][1](record, _flavour(types))


def _stamp(header: Any) -> float:
    return time_to_stamp(header.stamp.sec, header.stamp.nanosec)


def _floats(values: Any) -> np.ndarray:
    return np.array(values, dtype=float).reshape(-1)


def _level(value: Any) -> int:
    if isinstance(value, (bytes, bytearray, memoryview)):
        return int(bytes(value)[0])
    return int(value)


def _joint_state_record(msg: Any) -> JointStateRecord:
    return JointStateRecord(
        stamp_s=_stamp(msg.header),
        names=tuple(str(n) for n in msg.name),
        position=_floats(msg.position),
        velocity=_floats(msg.velocity),
        effort=_floats(msg.effort),
    )


def _multi_array_record(msg: Any) -> MultiArrayRecord:
    dims = tuple((str(d.label), int(d.size), int(d.stride)) for d in msg.layout.dim)
    return MultiArrayRecord(dims, _floats(msg.data)[int(msg.layout.data_offset):])


def _marker_array_record(msg: Any) -> MarkerArrayRecord:
    markers = list(msg.markers)
    strips = tuple(
        LineStrip(
            ns=str(m.ns),
            id=int(m.id),
            points=np.array([(p.x, p.y, p.z) for p in m.points], dtype=float).reshape(-1, 3),
            rgba=(float(m.color.r), float(m.color.g), float(m.color.b), float(m.color.a)),
            width_m=float(m.scale.x),
        )
        for m in markers
    )
    if not markers:
        return MarkerArrayRecord(stamp_s=0.0, strips=())
    first = markers[0].header
    return MarkerArrayRecord(stamp_s=_stamp(first), strips=strips, frame_id=str(first.frame_id))


def _diagnostic_record(msg: Any) -> DiagnosticRecord:
    statuses = list(msg.status)
    if not statuses:
        raise ValueError('DiagnosticArray without status')
    status = statuses[0]
    return DiagnosticRecord(
        stamp_s=_stamp(msg.header),
        name=str(status.name),
        level=_level(status.level),
        message=str(status.message),
        hardware_id=str(status.hardware_id),
        values=tuple((str(kv.key), str(kv.value)) for kv in status.values),
    )


def _clock_record(msg: Any) -> ClockRecord:
    return ClockRecord(stamp_s=time_to_stamp(msg.clock.sec, msg.clock.nanosec))


_FROM_MESSAGE: dict[str, Callable[[Any], Record]] = {
    JOINT_STATE: _joint_state_record,
    FLOAT64_MULTI_ARRAY: _multi_array_record,
    MARKER_ARRAY: _marker_array_record,
    DIAGNOSTIC_ARRAY: _diagnostic_record,
    CLOCK_TYPE: _clock_record,
}


def from_message(msg: Any, msg_type: str) -> Record:
    """The record carried by ``msg`` (a rosbags or rclpy message of type ``msg_type``).

    Raises:
        ValueError: unsupported ``msg_type`` or a message the record cannot represent.
    """
    try:
        convert = _FROM_MESSAGE[msg_type]
    except KeyError:
        raise ValueError(f'no conversion for message type {msg_type!r}') from None
    return convert(msg)
