"""gait_record.schemas: CDR bytes, schema text and REP-2011 type hashes of the Jazzy types.

Oracles: CDR bytes packed by hand (XCDR1 little endian alignment rules), type hashes seen on
real ROS 2 systems, and an independent REP-2011 implementation that works from the schema
text this module produces (so it checks ``msgdef`` and ``type_hash`` against each other).
"""

from __future__ import annotations

import hashlib
import json
import re
import struct

import numpy as np
import pytest

from gait_contract.conversions import from_message, to_message
from gait_contract.records import JointStateRecord
from gait_contract.topics import ALL_TOPICS, JOINT_STATE
from gait_record.schemas import (
    ROSBAGS_TYPES,
    decode_record,
    deserialize,
    encode_record,
    msgdef,
    serialize,
    type_hash,
)

SEPARATOR = '=' * 80

# Hashes observed on real ROS 2 graphs (not computed by rosbags):
KNOWN_HASHES = {
    # rmw_zenoh docs/design.md, key expression of the demo_nodes_cpp chatter topic
    'std_msgs/msg/String':
        'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18',
    # `ros2 topic info /joint_states --verbose` output of a ros2_control system
    'sensor_msgs/msg/JointState':
        'RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e',
}

# FieldType ids of type_description_interfaces/msg/FieldType.msg (REP-2011).
_BASE_IDS = {
    'int8': 2, 'uint8': 3, 'int16': 4, 'uint16': 5, 'int32': 6, 'uint32': 7,
    'int64': 8, 'uint64': 9, 'float32': 10, 'float64': 11, 'char': 3, 'bool': 15,
    'byte': 16, 'string': 17, 'wstring': 18,
}
_NESTED, _BOUNDED_STRING, _ARRAY, _UNBOUNDED = 1, 21, 48, 144


def _sections(text: str, root: str) -> dict[str, list[str]]:
    """Schema text -> {type name: field lines}."""
    parts = text.split(SEPARATOR + '\n')
    sections = {root: parts[0].splitlines()}
    for part in parts[1:]:
        head, _, body = part.partition('\n')
        assert head.startswith('MSG: '), head
        pkg, name = head[5:].split('/')
        full = f'{pkg}/msg/{name}'
        assert full not in sections, f'{full} twice'
        sections[full] = body.splitlines()
    return sections


def _field_type(token: str, package: str) -> dict[str, object]:
    match = re.fullmatch(r'([\w/]+)(<=(\d+))?(\[(<=)?(\d*)\])?', token)
    assert match, token
    base, _, bound, brackets, bounded_seq, size = match.groups()
    assert not bounded_seq, 'bounded sequences are not needed by the contract types'
    nested = ''
    if base in _BASE_IDS and not bound:
        type_id = _BASE_IDS[base]
    elif base == 'string':
        type_id = _BOUNDED_STRING
    else:
        pkg, _, name = base.rpartition('/')
        nested = f'{pkg or package}/msg/{name}' if base != 'Header' else 'std_msgs/msg/Header'
        type_id = _NESTED
    capacity = 0
    if brackets:
        if size:
            type_id += _ARRAY
            capacity = int(size)
        else:
            type_id += _UNBOUNDED
    return {'type_id': type_id, 'capacity': capacity,
            'string_capacity': int(bound) if bound else 0, 'nested_type_name': nested}


def rihs01_from_schema(text: str, root: str) -> dict[str, str]:
    """REP-2011 hashes of ``root`` and every type its schema text defines."""
    described = {}
    for type_name, lines in _sections(text, root).items():
        fields = []
        for line in lines:
            line = line.split('#', 1)[0].strip()
            if not line:
                continue
            if '=' in line:
                continue  # a constant
            token, name, *_ = line.split()
            fields.append({'name': name, 'type': _field_type(token, type_name.split('/')[0])})
        described[type_name] = {'type_name': type_name, 'fields': fields}

    def closure(type_name: str) -> set[str]:
        seen: set[str] = set()
        todo = [type_name]
        while todo:
            for f in described[todo.pop()]['fields']:
                nested = f['type']['nested_type_name']
                if nested and nested not in seen:
                    seen.add(nested)
                    todo.append(nested)
        return seen

    hashes = {}
    for type_name in described:
        full = {'type_description': described[type_name],
                'referenced_type_descriptions': [described[n] for n in sorted(closure(type_name))]}
        text_repr = json.dumps(full, separators=(', ', ': '), sort_keys=False)
        hashes[type_name] = 'RIHS01_' + hashlib.sha256(text_repr.encode()).hexdigest()
    return hashes


CONTRACT_TYPES = sorted({t.msg_type for t in ALL_TOPICS})


@pytest.mark.parametrize('type_name', sorted(KNOWN_HASHES))
def test_type_hash_known_values(type_name: str) -> None:
    assert type_hash(type_name) == KNOWN_HASHES[type_name]


def test_independent_hash_agrees_with_known_values() -> None:
    for type_name, expected in KNOWN_HASHES.items():
        assert rihs01_from_schema(msgdef(type_name), type_name)[type_name] == expected


@pytest.mark.parametrize('type_name', CONTRACT_TYPES)
def test_type_hash_matches_independent_rep2011(type_name: str) -> None:
    hashes = rihs01_from_schema(msgdef(type_name), type_name)
    assert len(hashes) > 2  # the type and its dependencies
    for name, value in hashes.items():
        assert type_hash(name) == value, name
    assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', type_hash(type_name))


@pytest.mark.parametrize('type_name', CONTRACT_TYPES)
def test_msgdef_has_every_dependency_once(type_name: str) -> None:
    sections = _sections(msgdef(type_name), type_name)
    for owner, lines in sections.items():
        for line in lines:
            token = line.split()[0]
            base = re.sub(r'(<=\d+)?(\[.*\])?$', '', token)
            if base not in _BASE_IDS and base != 'string':
                pkg, name = base.split('/')
                assert f'{pkg}/msg/{name}' in sections, f'{owner}: {base} has no section'
    if type_name == 'visualization_msgs/msg/MarkerArray':
        assert {'visualization_msgs/msg/Marker', 'geometry_msgs/msg/Point',
                'sensor_msgs/msg/CompressedImage', 'builtin_interfaces/msg/Time'} <= set(sections)


def test_diagnostic_level_is_byte_in_jazzy() -> None:
    lines = _sections(msgdef('diagnostic_msgs/msg/DiagnosticArray'),
                      'diagnostic_msgs/msg/DiagnosticArray')['diagnostic_msgs/msg/DiagnosticStatus']
    assert 'byte level' in lines


def _cdr_string(s: str, offset: int) -> tuple[bytes, int]:
    data = s.encode() + b'\0'
    pad = (-offset) % 4
    out = b'\0' * pad + struct.pack('<I', len(data)) + data
    return out, offset + len(out)


def test_serialize_matches_hand_packed_cdr() -> None:
    rec = JointStateRecord(1.000000002, ('a',), [0.5])
    body = struct.pack('<iI', 1, 2)
    chunk, off = _cdr_string('', len(body))
    body += chunk
    body += b'\0' * ((-off) % 4) + struct.pack('<I', 1)
    off = len(body)
    chunk, off = _cdr_string('a', off)
    body += chunk
    body += b'\0' * ((-off) % 4) + struct.pack('<I', 1)
    body += b'\0' * ((-len(body)) % 8) + struct.pack('<d', 0.5)
    body += struct.pack('<II', 0, 0)
    expected = b'\x00\x01\x00\x00' + body
    assert encode_record(rec, JOINT_STATE) == expected
    assert serialize(to_message(rec, JOINT_STATE, ROSBAGS_TYPES), JOINT_STATE) == expected


def test_deserialize_round_trip() -> None:
    rec = JointStateRecord(3.25, ('trunk', 'left_shin'), [0.1, -0.2], [1.0, 2.0], [])
    data = encode_record(rec, JOINT_STATE)
    msg = deserialize(data, JOINT_STATE)
    assert list(msg.name) == ['trunk', 'left_shin']
    back = decode_record(data, JOINT_STATE)
    assert back.stamp_s == 3.25 and back.names == rec.names
    assert np.array_equal(back.position, rec.position)
    assert np.array_equal(back.velocity, rec.velocity) and back.effort.size == 0
    assert from_message(msg, JOINT_STATE).names == rec.names


def test_rosbags_types() -> None:
    assert ROSBAGS_TYPES.float_array([1, 2]).dtype == np.float64
    assert ROSBAGS_TYPES.uint8_array(()).dtype == np.uint8
    assert ROSBAGS_TYPES.byte(3) == 3
    with pytest.raises(KeyError):
        ROSBAGS_TYPES.msg_class('no_pkg/msg/Nothing')
    with pytest.raises(KeyError):
        type_hash('no_pkg/msg/Nothing')
