"""ROS 2 Jazzy message types without ROS: rosbags' Jazzy type store.

``ROSBAGS_TYPES`` is the rosbags flavour of ``gait_contract.conversions.MessageTypes``;
``serialize``/``deserialize`` are CDR, little endian with the 4-byte encapsulation header,
byte-identical to what a ROS 2 publisher sends; ``encode_record`` writes the same bytes
straight from a record (``gait_record.record_cdr``, no message object); ``msgdef`` and
``type_hash`` are the schema text and the REP-2011 type hash (``RIHS01_...``) that rosbag2
stores for a topic.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from gait_contract.conversions import Record, from_message
from gait_record.record_cdr import encode

__all__ = [
    'ROSBAGS_TYPES',
    'RosbagsTypes',
    'decode_record',
    'deserialize',
    'encode_record',
    'msgdef',
    'serialize',
    'type_hash',
    'typestore',
]

typestore: Typestore = get_typestore(Stores.ROS2_JAZZY)
"""rosbags' type store with every message type of ROS 2 Jazzy."""


def _known(type_name: str) -> None:
    if type_name not in typestore.types:
        raise KeyError(f'message type {type_name!r} is not in the Jazzy type store')


class RosbagsTypes:
    """rosbags message classes (dataclasses without defaults) and their array types."""

    def msg_class(self, type_name: str) -> type:
        """The rosbags class of ``type_name`` (``KeyError`` if unknown)."""
        _known(type_name)
        return typestore.types[type_name]

    def float_array(self, values: Any) -> NDArray[np.float64]:
        """A 1-D float64 array (rosbags' form of ``float64[]``)."""
        return np.array(values, dtype=np.float64).reshape(-1)

    def uint8_array(self, values: Any) -> NDArray[np.uint8]:
        """A 1-D uint8 array (rosbags' form of ``uint8[]``)."""
        return np.array(values, dtype=np.uint8).reshape(-1)

    def byte(self, value: int) -> int:
        """A ``byte`` field value for rosbags: a plain int in [0, 255]."""
        return int(value)


ROSBAGS_TYPES = RosbagsTypes()
"""The rosbags flavour for ``gait_contract.conversions.to_message``."""


def serialize(msg: object, type_name: str) -> bytes:
    """CDR bytes (little endian, with encapsulation header) of a rosbags message."""
    return bytes(typestore.serialize_cdr(msg, type_name, little_endian=True))


def deserialize(data: bytes | memoryview, type_name: str) -> Any:
    """The rosbags message of ``type_name`` decoded from CDR bytes."""
    return typestore.deserialize_cdr(data, type_name)


def encode_record(record: Record, type_name: str) -> bytes:
    """CDR bytes of the message carrying ``record``.

    The bytes of ``serialize(to_message(record, type_name, ROSBAGS_TYPES), type_name)``,
    written directly (``gait_record.record_cdr.encode``); raises what ``to_message`` raises.
    """
    return encode(record, type_name)


def decode_record(data: bytes | memoryview, type_name: str) -> Record:
    """The record carried by CDR bytes of ``type_name``."""
    return from_message(deserialize(data, type_name), type_name)


@cache
def msgdef(type_name: str) -> str:
    """Full ``ros2msg`` schema text of ``type_name`` with every dependency.

    The type's own fields come first, then one section per nested type, each introduced by
    a line of 80 ``=`` and ``MSG: pkg/Type`` (the layout rosbag2 and MCAP's ``ros2msg``
    schema encoding use).
    """
    _known(type_name)
    text, _ = typestore.generate_msgdef(type_name, ros_version=2)
    return text


@cache
def type_hash(type_name: str) -> str:
    """REP-2011 type description hash, ``'RIHS01_<64 hex>'``, as Jazzy computes it."""
    _known(type_name)
    return typestore.hash_rihs01(type_name)
