"""gait_record.bag: the rosbag2 + MCAP bag of DESIGN section 9, read back by independent readers.

One bag with every contract topic is written once per module (small chunks, so there are
many); the tests read it with rosbags' AnyReader, with mcap + mcap_ros2, with a raw MCAP
record walk (chunk and message indexes) and as YAML.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Footer, Header, MessageIndex, Metadata, Statistics, SummaryOffset
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from gait_contract.conversions import from_message
from gait_contract.errors import BagReadError, BagWriteError, ConfigError, GaitInputError
from gait_contract.joints import SEGMENTS, Stance
from gait_contract.layouts import MPC_DIAGNOSTICS, PREDICTION_COLUMNS, TORQUE_COMMAND
from gait_contract.records import (
    DiagnosticRecord,
    JointStateRecord,
    LineStrip,
    MarkerArrayRecord,
    MultiArrayRecord,
    StepPlan,
)
from gait_contract.topics import (
    ALL_TOPICS,
    CAPTURED_BOUNDARIES,
    DIAGNOSTIC_ARRAY,
    DIAGNOSTICS,
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    MARKER_ARRAY,
    MPC_PREDICTION,
    MPC_TORQUE_COMMAND,
    RUN_STATUS,
    STEP_PLAN,
    Topic,
)
from gait_contract.topics import MPC_DIAGNOSTICS as MPC_DIAGNOSTICS_TOPIC
from gait_record.bag import (
    BagExistsError,
    BagWriter,
    bag_metadata,
    read_bag,
)
from gait_record.schemas import encode_record, msgdef, type_hash

CHUNK = 4096
N_PER_TOPIC = 40
METADATA = {'software_version': 'gait-sim 0.1.0', 'subject.mass_kg': '72.5',
            'run.parameters': '{"steps": 2, "mode": "predictive"}'}


def sample_record(topic: Topic, i: int) -> Any:
    """A deterministic record for message ``i`` of ``topic`` (stamp = i * 10 ms)."""
    t = 0.01 * i
    rng = np.random.default_rng([i, ALL_TOPICS.index(topic)])
    if topic.msg_type == JOINT_STATE:
        return JointStateRecord(t, SEGMENTS, rng.normal(size=5), rng.normal(size=5),
                                rng.normal(size=5) if i % 2 else [])
    if topic == STEP_PLAN:
        return StepPlan(i, Stance(i % 2), t, 0.55, t + 0.1, *rng.normal(size=(4, 5))).to_record()
    if topic == MPC_TORQUE_COMMAND:
        return MultiArrayRecord.flat(TORQUE_COMMAND, rng.normal(size=6) * 50)
    if topic == MPC_PREDICTION:
        return MultiArrayRecord.table('knot', PREDICTION_COLUMNS, rng.normal(size=(1 + i % 7, 6)))
    if topic == MPC_DIAGNOSTICS_TOPIC:
        return MultiArrayRecord.flat(MPC_DIAGNOSTICS, rng.normal(size=10))
    if topic.msg_type == MARKER_ARRAY:
        strips = tuple(LineStrip(topic.publisher, k, rng.normal(size=(3, 3)),
                                 rgba=(0.25, 0.5, 0.75, 1.0), width_m=0.02 + k * 0.01)
                       for k in range(3))
        return MarkerArrayRecord(t, strips)
    if topic == DIAGNOSTICS:
        return DiagnosticRecord(t, 'mpc', i % 4, f'solve {i}', 'gait_mpc',
                                (('solve_ms', f'{i * 0.5:.1f}'), ('iterations', str(i))))
    if topic == CAPTURED_BOUNDARIES:
        return StepPlan(i, Stance(i % 2), t, 0.5, t + 0.1, *rng.normal(size=(4, 5))).to_record()
    if topic == RUN_STATUS:
        return DiagnosticRecord(t, 'run', 0, 'running', 'gait_plant',
                                (('timing', 'lockstep'), ('held_commands', str(i))))
    raise AssertionError(topic)


def log_time_ns(i: int, k: int) -> int:
    return i * 10_000_000 + k * 1000


def assert_same_record(a: Any, b: Any) -> None:
    """Equal records; float32 colour channels compared at float32 precision."""
    assert type(a) is type(b), (a, b)
    for name, va in vars(a).items():
        vb = getattr(b, name)
        if isinstance(va, np.ndarray):
            assert np.array_equal(va, vb), name
        elif name == 'strips':
            assert len(va) == len(vb)
            for sa, sb in zip(va, vb, strict=True):
                assert_same_record(sa, sb)
        elif name == 'rgba':
            assert np.array_equal(np.float32(va), np.float32(vb))
        elif isinstance(va, float):
            assert math.isclose(va, vb, abs_tol=1e-9), name
        else:
            assert va == vb, name


@pytest.fixture(scope='module')
def bag(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp('bags') / 'run_bag'
    written: list[tuple[str, int, Any]] = []
    with BagWriter(out, metadata=METADATA, chunk_size=CHUNK) as writer:
        for topic in ALL_TOPICS:
            writer.add_topic(topic)
        for i in range(N_PER_TOPIC):
            for k, topic in enumerate(ALL_TOPICS):
                if topic == STEP_PLAN and i % 10:
                    continue  # one plan per step
                rec = sample_record(topic, i)
                writer.write(topic.name, encode_record(rec, topic.msg_type), log_time_ns(i, k))
                written.append((topic.name, log_time_ns(i, k), rec))
        flushed_before_finish = writer.flushed_message_count
        writer.set_metadata('realtime_factor', '12.5')
    return {'dir': out, 'mcap': out / 'run_bag.mcap', 'written': written,
            'flushed_before_finish': flushed_before_finish}


def counts(written: list[tuple[str, int, Any]]) -> dict[str, int]:
    out = dict.fromkeys((t.name for t in ALL_TOPICS), 0)
    for name, _, _ in written:
        out[name] += 1
    return out


def test_layout_of_the_bag_directory(bag: dict[str, Any]) -> None:
    assert sorted(p.name for p in bag['dir'].iterdir()) == ['metadata.yaml', 'run_bag.mcap']


def test_round_trip_with_rosbags_anyreader(bag: dict[str, Any]) -> None:
    got = list(read_bag(bag['dir']))
    want = sorted(bag['written'], key=lambda w: w[1])
    assert len(got) == len(want)
    for msg, (name, t_ns, rec) in zip(got, want, strict=True):
        assert (msg.topic, msg.log_time_ns) == (name, t_ns)
        assert msg.msg_type == next(t.msg_type for t in ALL_TOPICS if t.name == name)
        assert_same_record(msg.record, rec)
    assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)


def test_read_bag_topic_filter(bag: dict[str, Any]) -> None:
    got = list(read_bag(bag['dir'], topics=[STEP_PLAN.name]))
    assert len(got) == N_PER_TOPIC // 10
    assert all(m.topic == STEP_PLAN.name for m in got)
    assert StepPlan.from_array(got[1].record.data).index == 10
    assert list(read_bag(bag['dir'], topics=['/not/a/topic'])) == []


def test_round_trip_with_mcap_ros2_decoder(bag: dict[str, Any]) -> None:
    expected = {(name, t_ns): rec for name, t_ns, rec in bag['written']}
    seen = 0
    with bag['mcap'].open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            rec = expected[(channel.topic, message.log_time)]
            assert message.publish_time == message.log_time
            assert_same_record(from_message(decoded, schema.name), rec)
            seen += 1
    assert seen == len(bag['written'])


def _info(bag: dict[str, Any]) -> dict[str, Any]:
    return yaml.safe_load((bag['dir'] / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _expected_qos(topic: Topic) -> dict[str, Any]:
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    return {'history': 'keep_last', 'depth': topic.qos.depth,
            'reliability': 'reliable' if topic.qos.reliable else 'best_effort',
            'durability': 'transient_local' if topic.qos.transient_local else 'volatile',
            'deadline': infinite, 'lifespan': infinite, 'liveliness': 'automatic',
            'liveliness_lease_duration': infinite, 'avoid_ros_namespace_conventions': False}


def test_metadata_yaml(bag: dict[str, Any]) -> None:
    info = _info(bag)
    times = [t for _, t, _ in bag['written']]
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run_bag.mcap']
    assert info['message_count'] == len(bag['written'])
    assert info['starting_time']['nanoseconds_since_epoch'] == min(times)
    assert info['duration']['nanoseconds'] == max(times) - min(times)
    assert info['files'][0]['path'] == 'run_bag.mcap'
    assert info['files'][0]['message_count'] == len(bag['written'])
    assert info['custom_data'] == {**METADATA, 'realtime_factor': '12.5'}
    assert info['ros_distro'] == 'jazzy'   # the message definitions' distro, not 'rosbags'
    want = counts(bag['written'])
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert list(topics) == [t.name for t in ALL_TOPICS]
    for topic in ALL_TOPICS:
        entry = topics[topic.name]
        meta = entry['topic_metadata']
        assert entry['message_count'] == want[topic.name]
        assert meta['type'] == topic.msg_type
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == type_hash(topic.msg_type)
        assert meta['offered_qos_profiles'] == [_expected_qos(topic)]
    assert topics[STEP_PLAN.name]['topic_metadata']['offered_qos_profiles'][0][
        'durability'] == 'transient_local'


def test_bag_metadata_reads_custom_data(bag: dict[str, Any]) -> None:
    assert bag_metadata(bag['dir']) == {**METADATA, 'realtime_factor': '12.5'}


def test_mcap_schemas_channels_statistics_and_rosbag2_record(bag: dict[str, Any]) -> None:
    with bag['mcap'].open('rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = list(reader.iter_metadata())
    assert header.profile == 'ros2'
    assert summary is not None
    types = {t.msg_type for t in ALL_TOPICS}
    assert {s.name for s in summary.schemas.values()} == types
    assert len(summary.schemas) == len(types)
    for schema in summary.schemas.values():
        assert schema.encoding == 'ros2msg'
        assert schema.data.decode() == msgdef(schema.name)
    by_topic = {c.topic: c for c in summary.channels.values()}
    assert list(by_topic) == [t.name for t in ALL_TOPICS]
    for topic in ALL_TOPICS:
        channel = by_topic[topic.name]
        assert channel.message_encoding == 'cdr'
        assert summary.schemas[channel.schema_id].name == topic.msg_type
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'] == type_hash(topic.msg_type)
        assert yaml.safe_load(channel.metadata['offered_qos_profiles']) == [_expected_qos(topic)]

    stats = summary.statistics
    assert isinstance(stats, Statistics)
    want = counts(bag['written'])
    assert stats.message_count == len(bag['written'])
    assert stats.channel_count == len(ALL_TOPICS) and stats.schema_count == len(types)
    assert stats.metadata_count == 1 and stats.attachment_count == 0
    assert stats.chunk_count == len(summary.chunk_indexes) > 10
    assert {by_id: stats.channel_message_counts[c.id] for by_id, c in by_topic.items()} == want
    times = [t for _, t, _ in bag['written']]
    assert (stats.message_start_time, stats.message_end_time) == (min(times), max(times))

    assert [m.name for m in summary.metadata_indexes] == ['rosbag2']
    assert [m.name for m in metadata] == ['rosbag2']
    assert set(metadata[0].metadata) == {'serialized_metadata'}
    serialized = yaml.safe_load(metadata[0].metadata['serialized_metadata'])
    assert serialized == _info(bag) and serialized['ros_distro'] == 'jazzy'


def test_the_running_distro_is_written(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'bag', ros_distro='rolling') as writer:
        writer.add_topic(STEP_PLAN)
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text('utf8'))
    assert info['rosbag2_bagfile_information']['ros_distro'] == 'rolling'
    (mcap_path,) = (tmp_path / 'bag').glob('*.mcap')
    with mcap_path.open('rb') as stream:
        (meta,) = make_reader(stream).iter_metadata()
    assert yaml.safe_load(meta.metadata['serialized_metadata'])['ros_distro'] == 'rolling'


def _records(path: Path) -> list[tuple[int, Any]]:
    """(file offset, record) of every top-level record, chunks not broken up."""
    out = []
    with path.open('rb') as stream:
        reader = StreamReader(stream, emit_chunks=True)
        records = reader.records
        offset = 8  # magic
        for record in records:
            out.append((offset, record))
            offset = stream.tell() if not isinstance(record, Footer) else offset
    return out


def test_chunk_and_message_indexes(bag: dict[str, Any]) -> None:
    data = bag['mcap'].read_bytes()
    with bag['mcap'].open('rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    indexed = 0
    last_end = 0
    for ci in summary.chunk_indexes:
        assert ci.compression == '' and ci.compressed_size == ci.uncompressed_size
        assert ci.chunk_start_offset >= last_end
        last_end = ci.chunk_start_offset + ci.chunk_length
        assert data[ci.chunk_start_offset] == 0x06  # a Chunk record starts there
        # chunk body: start, end, uncompressed size, crc, compression string, records
        body = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4
        (comp_len,) = struct.unpack_from('<I', data, body)
        (rec_len,) = struct.unpack_from('<Q', data, body + 4 + comp_len)
        records = data[body + 4 + comp_len + 8: body + 4 + comp_len + 8 + rec_len]
        assert len(records) == ci.uncompressed_size
        assert ci.message_index_offsets, 'every chunk holds messages'
        for channel_id, offset in ci.message_index_offsets.items():
            assert data[offset] == 0x07  # a MessageIndex record
            (length,) = struct.unpack_from('<Q', data, offset + 1)
            (cid, array_len) = struct.unpack_from('<HI', data, offset + 9)
            assert cid == channel_id and array_len % 16 == 0
            assert offset + 9 + 6 + array_len == offset + 9 + length
            for k in range(array_len // 16):
                t_ns, at = struct.unpack_from('<QQ', data, offset + 15 + 16 * k)
                assert ci.message_start_time <= t_ns <= ci.message_end_time
                assert records[at] == 0x05  # a Message record inside the chunk
                msg_cid, _seq, log_time = struct.unpack_from('<HIQ', records, at + 9)
                assert (msg_cid, log_time) == (channel_id, t_ns)
                indexed += 1
        assert ci.chunk_start_offset + ci.chunk_length + ci.message_index_length <= len(data)
        # small chunks: closed once they reach the configured size (the first one also
        # holds the schema and channel records)
        if ci is not summary.chunk_indexes[0]:
            assert ci.uncompressed_size < CHUNK + 2048
    assert indexed == len(bag['written'])


def test_record_sequence_and_summary_offsets(bag: dict[str, Any]) -> None:
    records = [r for _, r in _records(bag['mcap'])]
    assert isinstance(records[0], Header)
    kinds = [type(r).__name__ for r in records]
    assert kinds.count('Chunk') == kinds.count('ChunkIndex') > 10
    assert kinds.count('MessageIndex') >= kinds.count('Chunk')
    assert 'DataEnd' in kinds and isinstance(records[-1], Footer)
    groups = {r.group_opcode for r in records if isinstance(r, SummaryOffset)}
    assert {0x03, 0x04, 0x08, 0x0B, 0x0D} <= groups  # schema, channel, chunk idx, stats, meta idx
    assert records[-1].summary_start > 0 and records[-1].summary_offset_start > 0
    assert sum(isinstance(r, Metadata) for r in records) == 1
    assert all(r.records for r in records if isinstance(r, MessageIndex))


def test_flushed_before_finish(bag: dict[str, Any]) -> None:
    # all but the last (pending) chunk were on disk before finish()
    assert 0 < bag['flushed_before_finish'] < len(bag['written'])
    assert len(bag['written']) - bag['flushed_before_finish'] < 30


def test_chunks_reach_the_os_as_they_close(tmp_path: Path) -> None:
    topic = ALL_TOPICS[0]
    with BagWriter(tmp_path / 'b', chunk_size=1024) as writer:
        writer.add_topic(topic)
        sizes = []
        for i in range(50):
            writer.write_record(topic, sample_record(topic, i), i)
            sizes.append((writer.flushed_message_count, writer.mcap_path.stat().st_size))
        assert sizes[-1][0] > 0
        grown = [size for flushed, size in sizes if flushed]
        assert grown[-1] > grown[0] > 8  # the file grows chunk by chunk before finish
    assert writer.flushed_message_count == 50


def test_refuses_an_existing_directory(tmp_path: Path) -> None:
    out = tmp_path / 'bag'
    out.mkdir()
    (out / 'keep.txt').write_text('x')
    with pytest.raises(BagExistsError) as err:
        BagWriter(out)
    assert isinstance(err.value, GaitInputError) and isinstance(err.value, BagWriteError)
    assert str(out) in str(err.value) and '\n' not in str(err.value)
    assert [p.name for p in out.iterdir()] == ['keep.txt']


def test_writer_misuse(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        BagWriter(tmp_path / 'a', chunk_size=0)
    with pytest.raises(ConfigError):
        BagWriter(tmp_path / 'a', chunk_size=2**21)
    with pytest.raises(BagWriteError, match='string'):
        BagWriter(tmp_path / 'a', metadata={'k': 1})  # type: ignore[dict-item]
    assert not (tmp_path / 'a').exists()
    writer = BagWriter(tmp_path / 'b')
    writer.add_topic(ALL_TOPICS[0])
    with pytest.raises(BagWriteError, match='added twice'):
        writer.add_topic(ALL_TOPICS[0])
    with pytest.raises(BagWriteError, match='not added'):
        writer.write('/nowhere', b'', 0)
    with pytest.raises(BagWriteError, match='out of range'):
        writer.write(ALL_TOPICS[0].name, b'', -1)
    with pytest.raises(BagWriteError, match='string'):
        writer.set_metadata('k', 3)  # type: ignore[arg-type]
    writer.finish()
    before = writer.mcap_path.read_bytes()
    writer.finish()  # idempotent
    assert writer.mcap_path.read_bytes() == before
    with pytest.raises(BagWriteError, match='finished'):
        writer.write(ALL_TOPICS[0].name, b'', 0)
    with pytest.raises(BagWriteError, match='finished'):
        writer.set_metadata('k', 'v')


def test_context_manager_finishes_on_error(tmp_path: Path) -> None:
    topic = MPC_TORQUE_COMMAND
    with pytest.raises(RuntimeError, match='boom'), BagWriter(tmp_path / 'b') as writer:
        writer.write_record(topic, sample_record(topic, 0), 5)
        raise RuntimeError('boom')
    assert [m.log_time_ns for m in read_bag(tmp_path / 'b')] == [5]


def test_empty_bag(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'b') as writer:
        for topic in ALL_TOPICS:
            writer.add_topic(topic)
    info = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['message_count'] == 0
    assert info['starting_time']['nanoseconds_since_epoch'] == 0
    assert list(read_bag(tmp_path / 'b')) == []
    with writer.mcap_path.open('rb') as stream:
        stats = make_reader(stream).get_summary().statistics
    assert (stats.message_count, stats.message_start_time) == (0, 0)


def test_read_errors(tmp_path: Path) -> None:
    with pytest.raises(BagReadError, match='no such bag'):
        read_bag(tmp_path / 'missing')
    (tmp_path / 'x').mkdir()
    with pytest.raises(BagReadError, match=r'metadata\.yaml'):
        read_bag(tmp_path / 'x')
    with pytest.raises(BagReadError, match=r'metadata\.yaml'):
        bag_metadata(tmp_path / 'x')
    (tmp_path / 'x' / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9')
    with pytest.raises(BagReadError):
        list(read_bag(tmp_path / 'x'))


def test_topic_types_cover_the_contract() -> None:
    assert {t.msg_type for t in ALL_TOPICS} == {
        JOINT_STATE, FLOAT64_MULTI_ARRAY, MARKER_ARRAY, DIAGNOSTIC_ARRAY}


def test_direct_write_path_gives_the_bytes_of_rosbags_writer(
    tmp_path: Path, bag: dict[str, Any]
) -> None:
    """``BagWriter.write`` packs Message records itself; rosbags' Writer.write and
    McapWriter.write (with the chunk closed at ``chunk_size``) are the oracle."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.storage_mcap import McapWriter

    from gait_record.bag import _McapStorage

    class Reference(_McapStorage):
        def write(self, connection: Any, timestamp: int, data: Any) -> None:
            McapWriter.write(self, connection, timestamp, data)
            if self.chunk.bio.tell() >= self.chunk_size:
                self.close_chunk()

    out = tmp_path / 'run_bag'  # the same name: the file name is inside metadata.yaml
    with BagWriter(out, metadata=METADATA, chunk_size=CHUNK) as writer:
        writer._writer.storage.__class__ = Reference
        for topic in ALL_TOPICS:
            writer.add_topic(topic)
        for name, t_ns, rec in bag['written']:
            topic = next(t for t in ALL_TOPICS if t.name == name)
            Writer.write(writer._writer, writer._connections[name], t_ns,
                         encode_record(rec, topic.msg_type))
        writer.set_metadata('realtime_factor', '12.5')
    assert (out / 'run_bag.mcap').read_bytes() == bag['mcap'].read_bytes()
    assert (out / 'metadata.yaml').read_text() == (bag['dir'] / 'metadata.yaml').read_text()
