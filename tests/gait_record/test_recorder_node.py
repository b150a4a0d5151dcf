"""gait_record.recorder_node.RecorderNode driven by a minimal fake NodeContext."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from gait_contract.errors import ConfigError, GaitInputError
from gait_contract.joints import SEGMENTS
from gait_contract.layouts import TORQUE_COMMAND
from gait_contract.records import DiagnosticRecord, JointStateRecord, MultiArrayRecord
from gait_contract.topics import (
    ALL_TOPICS,
    DIAGNOSTIC_ARRAY,
    DIAGNOSTICS,
    JOINT_STATE,
    MPC_TORQUE_COMMAND,
    PLANT_SEGMENT_ANGLES,
    READY,
    RUN_STATUS,
    Topic,
)
from gait_record.bag import BagExistsError, bag_metadata, read_bag
from gait_record.recorder_node import RECORDER_DEPTH, RecorderNode, parse_metadata_json
from gait_record.schemas import encode_record


class FakeContext:
    """Only what a node may use: parameters, raw subscriptions, logging."""

    def __init__(self, **overrides: Any) -> None:
        self.name = RecorderNode.NAME
        self.params = {**RecorderNode.PARAMETERS, **overrides}
        self.raw: dict[str, Callable[[bytes, int], None]] = {}
        self.raw_topics: dict[str, Topic] = {}
        self.decoded: dict[str, Callable[[Any], None]] = {}
        self.published: list[tuple[str, Any]] = []
        self.wall_timers: list[Callable[[], None]] = []
        self.logs: list[tuple[str, str]] = []
        self.wall = 0.0
        self.publishers = 0
        self.shutdown = False

    def create_publisher(self, topic: Topic) -> Any:
        assert topic == READY, 'the recorder publishes only its readiness'
        ctx = self

        class _Pub:
            def publish(self, record: Any) -> None:
                ctx.published.append((topic.name, record))

        return _Pub()

    def create_subscription(self, topic: Topic, callback: Any) -> None:
        assert topic in (RUN_STATUS, READY), 'the recorder decodes only the run protocol'
        self.decoded[topic.name] = callback

    def create_raw_subscription(self, topic: Topic, callback: Callable[[bytes, int], None]) -> None:
        assert topic.name not in self.raw
        self.raw[topic.name] = callback
        self.raw_topics[topic.name] = topic

    def create_timer(self, period_s: float, callback: Any) -> None:
        raise AssertionError('the recorder needs no sim-time timer')

    def create_wall_timer(self, period_s: float, callback: Any) -> None:
        self.wall_timers.append(callback)

    def wall_s(self) -> float:
        return self.wall

    def publisher_count(self, topic: Topic) -> int:
        return self.publishers

    def subscription_count(self, topic: Topic) -> int:
        return 0

    def request_shutdown(self) -> None:
        self.shutdown = True

    def now_s(self) -> float:
        return 0.0

    def parameter(self, name: str) -> Any:
        return self.params[name]

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))


def test_declares_its_name_and_parameters() -> None:
    assert RecorderNode.NAME == 'recorder'
    assert set(RecorderNode.PARAMETERS) == {'output_dir', 'chunk_size', 'metadata_json',
                                            'end_grace_s'}
    assert RecorderNode.PARAMETERS['output_dir'] == 'bag'


def test_records_every_topic_with_receive_times(tmp_path: Path) -> None:
    ctx = FakeContext(output_dir=str(tmp_path / 'bag'), chunk_size=2048,
                      metadata_json=json.dumps({'software_version': '0.1.0', 'steps': 2}))
    node = RecorderNode(ctx)
    assert set(ctx.raw) == {t.name for t in ALL_TOPICS}
    sent = []
    for i in range(30):
        rec = JointStateRecord(i * 0.01, SEGMENTS, [float(i)] * 5)
        ctx.raw[PLANT_SEGMENT_ANGLES.name](encode_record(rec, JOINT_STATE), 1_000 + i * 10_000_000)
        sent.append((PLANT_SEGMENT_ANGLES.name, 1_000 + i * 10_000_000))
        if i % 3 == 0:
            cmd = MultiArrayRecord.flat(TORQUE_COMMAND, [float(i)] * 6)
            ctx.raw[MPC_TORQUE_COMMAND.name](
                encode_record(cmd, MPC_TORQUE_COMMAND.msg_type), 2_000 + i * 10_000_000)
            sent.append((MPC_TORQUE_COMMAND.name, 2_000 + i * 10_000_000))
    diag = DiagnosticRecord(0.3, 'mpc', 1, 'late')
    ctx.raw[DIAGNOSTICS.name](encode_record(diag, DIAGNOSTIC_ARRAY), 300_000_000)
    sent.append((DIAGNOSTICS.name, 300_000_000))
    node.set_metadata('realtime_factor', '41.0')
    node.close()
    node.close()  # idempotent

    got = list(read_bag(node.bag_dir))
    assert sorted((m.topic, m.log_time_ns) for m in got) == sorted(sent)
    plant = [m.record for m in got if m.topic == PLANT_SEGMENT_ANGLES.name]
    assert [r.position[0] for r in plant] == list(range(30))
    assert next(m.record for m in got if m.topic == DIAGNOSTICS.name) == diag
    assert bag_metadata(node.bag_dir) == {
        'software_version': '0.1.0', 'steps': '2', 'realtime_factor': '41.0'}
    assert node.writer.message_count == len(sent)
    assert any(level == 'info' and 'messages' in msg for level, msg in ctx.logs)


def test_messages_after_close_are_counted_not_raised(tmp_path: Path) -> None:
    ctx = FakeContext(output_dir=str(tmp_path / 'bag'))
    node = RecorderNode(ctx)
    node.close()
    ctx.raw[PLANT_SEGMENT_ANGLES.name](b'\x00\x01\x00\x00', 5)
    assert node.dropped == 1
    assert list(read_bag(tmp_path / 'bag')) == []


def test_bad_receive_time_is_logged_once(tmp_path: Path) -> None:
    ctx = FakeContext(output_dir=str(tmp_path / 'bag'))
    node = RecorderNode(ctx)
    for _ in range(3):
        ctx.raw[PLANT_SEGMENT_ANGLES.name](b'\x00\x01\x00\x00', -1)
    assert node.dropped == 3
    assert [level for level, _ in ctx.logs].count('error') == 1
    node.close()


def test_bad_parameters(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='metadata_json'):
        RecorderNode(FakeContext(output_dir=str(tmp_path / 'a'), metadata_json='[1, 2]'))
    with pytest.raises(ConfigError, match='metadata_json'):
        RecorderNode(FakeContext(output_dir=str(tmp_path / 'a'), metadata_json='{bad'))
    with pytest.raises(ConfigError, match='chunk_size'):
        RecorderNode(FakeContext(output_dir=str(tmp_path / 'a'), chunk_size='big'))
    with pytest.raises(ConfigError, match='chunk_size'):
        RecorderNode(FakeContext(output_dir=str(tmp_path / 'a'), chunk_size=0))
    assert not (tmp_path / 'a').exists()
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagExistsError) as err:
        RecorderNode(FakeContext(output_dir=str(tmp_path / 'exists')))
    assert isinstance(err.value, GaitInputError)


def test_parse_metadata_json() -> None:
    assert parse_metadata_json('') == {}
    assert parse_metadata_json('{"a": "x", "b": 1.5, "c": {"d": [1]}}') == {
        'a': 'x', 'b': '1.5', 'c': '{"d": [1]}'}


def test_subscribes_every_topic_with_a_deep_history(tmp_path: Path) -> None:
    """A recorder the scheduler starves must not lose messages: its readers keep 10 s."""
    ctx = FakeContext(output_dir=str(tmp_path / 'bag'))
    RecorderNode(ctx)
    assert set(ctx.raw_topics) == {t.name for t in ALL_TOPICS}
    for topic in ALL_TOPICS:
        mine = ctx.raw_topics[topic.name]
        assert mine.msg_type == topic.msg_type
        assert mine.qos.depth >= max(topic.qos.depth, RECORDER_DEPTH)
        assert (mine.qos.reliable, mine.qos.transient_local) == (
            topic.qos.reliable, topic.qos.transient_local)   # compatible with the publisher
