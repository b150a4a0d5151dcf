"""Live view: a paced local runtime served to a plain Foxglove-protocol WebSocket client."""

from __future__ import annotations

import json
import math
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from gait_contract.joints import SEGMENTS
from gait_contract.records import LineStrip, MarkerArrayRecord
from gait_contract.topics import ALL_TOPICS, PLANT_MARKERS, PLANT_SEGMENT_ANGLES
from gait_record.recorder_node import RecorderNode
from gait_sim.cli.main import main
from gait_sim.live import LiveServer, LiveServerError, contract_channel
from gait_sim.runtime import LocalRuntime

JAZZY = get_typestore(Stores.ROS2_JAZZY)
OFFERED = ['foxglove.websocket.v1', 'foxglove.sdk.v1']
"""The protocol's historical name and the name foxglove-sdk 0.30 accepts (same protocol)."""
WINDOW_S = 1.5


class FoxgloveClient:
    """A minimal Foxglove WebSocket protocol client (JSON text ops, binary message frames)."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.channels: dict[str, dict[str, Any]] = {}
        self.server_info: dict[str, Any] | None = None

    def _handle_text(self, text: str) -> None:
        op = json.loads(text)
        if op['op'] == 'serverInfo':
            self.server_info = op
        elif op['op'] == 'advertise':
            for ch in op['channels']:
                self.channels[ch['topic']] = ch
        elif op['op'] == 'unadvertise':
            gone = set(op['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}

    def wait_for_channels(self, topics: set[str], timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not topics <= set(self.channels):
            frame = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            if isinstance(frame, str):
                self._handle_text(frame)

    def subscribe(self, topics: list[str]) -> dict[int, str]:
        subs = {i + 1: t for i, t in enumerate(topics)}
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': self.channels[t]['id']} for i, t in subs.items()]}))
        return subs

    def collect(self, subs: dict[int, str], *, window_s: float | None, timeout_s: float,
                ) -> list[tuple[str, int, bytes, float]]:
        """``(topic, log_time_ns, payload, wall_s)`` until ``window_s`` after the first
        message, the timeout, or the server closing the connection."""
        out: list[tuple[str, int, bytes, float]] = []
        deadline = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            if out and window_s is not None:
                deadline = min(deadline, out[0][3] + window_s)
            if now >= deadline:
                return out
            try:
                frame = self.ws.recv(timeout=deadline - now)
            except TimeoutError:
                return out
            except ConnectionClosed:
                return out
            if isinstance(frame, str):
                self._handle_text(frame)
                continue
            assert frame[0] == 0x01, f'unexpected binary opcode {frame[0]}'
            sub_id, log_ns = struct.unpack_from('<IQ', frame, 1)
            out.append((subs[sub_id], log_ns, bytes(frame[13:]), time.monotonic()))


def angles_at(t_s: float) -> np.ndarray:
    return 0.3 * np.sin(2 * math.pi * t_s + np.arange(5))


class SineNode:
    """Publishes the plant's JointState at 100 Hz and a stick figure at 25 Hz."""

    NAME = 'plant'
    PARAMETERS = {'rate_hz': 100.0}

    def __init__(self, ctx: Any) -> None:
        from gait_contract.records import JointStateRecord

        self._record = JointStateRecord
        self.ctx = ctx
        self.k = 0
        self.state = ctx.create_publisher(PLANT_SEGMENT_ANGLES)
        self.markers = ctx.create_publisher(PLANT_MARKERS)
        ctx.create_timer(1.0 / ctx.parameter('rate_hz'), self.tick)

    def tick(self) -> None:
        t = self.ctx.now_s()
        q = angles_at(t)
        self.state.publish(self._record(t, SEGMENTS, q, np.zeros(5), np.arange(5.0)))
        self.k += 1
        if self.k % 4 == 0:
            pts = np.array([[0.0, 0.0, 1.0], [math.sin(q[1]), 0.0, 1.0 - math.cos(q[1])]])
            self.markers.publish(MarkerArrayRecord(t, (LineStrip('plant', 0, pts),)))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def bag_payloads(bag_dir: Path, topic: str) -> dict[int, bytes]:
    (mcap_path,) = bag_dir.glob('*.mcap')
    with mcap_path.open('rb') as f:
        return {m.log_time: bytes(m.data)
                for _, _, m in make_reader(f).iter_messages(topics=[topic])}


def bag_schemas(bag_dir: Path) -> dict[str, tuple[str, str, bytes, str]]:
    (mcap_path,) = bag_dir.glob('*.mcap')
    with mcap_path.open('rb') as f:
        summary = make_reader(f).get_summary()
    return {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                      bytes(summary.schemas[c.schema_id].data), c.message_encoding)
            for c in summary.channels.values()}


def run_client(url: str, topics: list[str], result: dict[str, Any], ready: threading.Event,
               *, window_s: float | None = WINDOW_S, timeout_s: float = 15.0) -> None:
    try:
        with connect(url, subprotocols=OFFERED, open_timeout=5, max_size=None) as ws:
            client = FoxgloveClient(ws)
            result['subprotocol'] = ws.subprotocol
            client.wait_for_channels({t.name for t in ALL_TOPICS})
            result['channels'] = dict(client.channels)
            subs = client.subscribe(topics)
            ready.set()
            result['messages'] = client.collect(subs, window_s=window_s, timeout_s=timeout_s)
    except BaseException as err:  # surfaced by the test
        result['error'] = err
        ready.set()


def check_joint_states(messages: list[tuple[str, int, bytes, float]],
                       bag: dict[int, bytes]) -> None:
    """Decoded with rosbags: contract names, header stamp = log time, and the bag's bytes."""
    for _, log_ns, payload, _ in messages:
        msg = JAZZY.deserialize_cdr(payload, 'sensor_msgs/msg/JointState')
        assert tuple(msg.name) == SEGMENTS
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert stamp_ns == log_ns
        np.testing.assert_allclose(msg.position, angles_at(log_ns / 1e9), atol=1e-12)
        assert bag[log_ns] == payload  # the very bytes the recorder wrote


def test_paced_runtime_streams_to_a_foxglove_client_and_the_bag_matches(tmp_path) -> None:
    bag_dir = tmp_path / 'bag'
    rt = LocalRuntime(parameters={'recorder': {'output_dir': str(bag_dir)}}, paced=True)
    rt.add_node(RecorderNode)
    rt.add_node(SineNode)
    result: dict[str, Any] = {}
    ready = threading.Event()
    with LiveServer('127.0.0.1', 0) as live:
        live.attach(rt)
        thread = threading.Thread(target=run_client, daemon=True, args=(
            live.url, [PLANT_SEGMENT_ANGLES.name], result, ready))
        thread.start()
        assert live.wait_for_subscriber(10.0), result.get('error')
        try:
            rt.run(2.0)
        finally:
            rt.close()
        thread.join(20)
    assert 'error' not in result, result.get('error')
    assert result['subprotocol'] in OFFERED
    messages = result['messages']
    first_wall, first_ns = messages[0][3], messages[0][1]
    window = [m for m in messages
              if m[3] - first_wall <= WINDOW_S and m[1] - first_ns <= WINDOW_S * 1e9]
    assert len(window) >= 50, f'{len(window)} messages within {WINDOW_S} s'
    print(f'live: {len(window)} of {len(messages)} messages within {WINDOW_S} s; '
          f'sent {live.sent}; subprotocol {result["subprotocol"]}')
    assert {m[0] for m in messages} == {PLANT_SEGMENT_ANGLES.name}
    log_times = [m[1] for m in messages]
    assert log_times == sorted(log_times) and len(set(log_times)) == len(log_times)
    bag = bag_payloads(bag_dir, PLANT_SEGMENT_ANGLES.name)
    check_joint_states(messages, bag)
    # Only the subscribed topic was serialized and sent; the markers were not.
    assert len(messages) <= live.sent <= len(bag)
    # Same channels as the bag: ROS type, ros2msg schema text, cdr.
    schemas = bag_schemas(bag_dir)
    for topic in ALL_TOPICS:
        ch = result['channels'][topic.name]
        assert ch['schemaName'] == topic.msg_type
        assert ch['schemaEncoding'] == 'ros2msg' and ch['encoding'] == 'cdr'
        assert (ch['schemaName'], ch['schemaEncoding'], ch['schema'].encode(),
                ch['encoding']) == schemas[topic.name]
    # The bag is complete and readable by an independent reader.
    with AnyReader([bag_dir], default_typestore=JAZZY) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts[PLANT_SEGMENT_ANGLES.name] == len(bag) == 200
        assert counts[PLANT_MARKERS.name] == 50


def test_full_pipeline_live_run_streams_plant_state_and_writes_the_bag(tmp_path) -> None:
    from gait_sim.params import GRAPH, graph_node_classes

    try:
        graph_node_classes()
    except ModuleNotFoundError as err:
        if err.name not in {module for module, _ in GRAPH}:
            raise
        pytest.skip(f'the node graph is not complete yet: {err}')
    from gait_sim.pipeline import RunRequest, run_pipeline

    result: dict[str, Any] = {}
    ready = threading.Event()
    with LiveServer('127.0.0.1', 0) as live:
        thread = threading.Thread(target=run_client, daemon=True, args=(
            live.url, [PLANT_SEGMENT_ANGLES.name], result, ready),
            kwargs={'window_s': None, 'timeout_s': 60.0})

        def on_runtime(runtime: Any) -> None:
            # (the client starts once the nodes are built: a first run may compile the
            # MPC's functions for minutes first)
            live.attach(runtime)
            thread.start()
            assert live.wait_for_subscriber(10.0), result.get('error')

        outcome = run_pipeline(RunRequest(out_dir=tmp_path / 'run', steps=2, paced=True),
                               progress=False, on_runtime=on_runtime)
    thread.join(20)
    assert 'error' not in result, result.get('error')
    assert not outcome.interrupted
    messages = result['messages']
    assert messages
    bag = bag_payloads(outcome.bag_dir, PLANT_SEGMENT_ANGLES.name)
    for _, log_ns, payload, _ in messages:
        msg = JAZZY.deserialize_cdr(payload, 'sensor_msgs/msg/JointState')
        assert tuple(msg.name) == SEGMENTS
        assert bag[log_ns] == payload  # the very bytes the recorder wrote
    with AnyReader([outcome.bag_dir], default_typestore=JAZZY) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts[PLANT_SEGMENT_ANGLES.name] == len(bag) >= len(messages)
    assert {t.name for t in ALL_TOPICS} <= set(counts)
    first_wall, first_ns = messages[0][3], messages[0][1]
    window = [m for m in messages
              if m[3] - first_wall <= WINDOW_S and m[1] - first_ns <= WINDOW_S * 1e9]
    mpc = outcome.metrics.get('mpc', {})
    assert len(window) >= 50, (
        f'{len(window)} messages within {WINDOW_S} s: the graph ran at '
        f'{outcome.metrics.get("realtime_factor", float("nan")):.2f}x real time (MPC solve '
        f'p50 {mpc.get("solve_ms_p50", float("nan")):.1f} ms for a '
        f'{1000 / mpc.get("rate_hz", float("nan")):.0f} ms period), so a paced run lags')


def test_every_contract_topic_is_advertised_with_its_ros2_schema() -> None:
    with LiveServer('127.0.0.1', 0) as live:
        assert list(live.channels) == [t.name for t in ALL_TOPICS]
        for topic in ALL_TOPICS:
            info = live.channels[topic.name]
            assert info == contract_channel(topic)
            text = info.schema_data.decode()
            own, *deps = text.split('=' * 80 + '\n')
            assert own.strip(), topic.name
            assert all(d.startswith('MSG: ') for d in deps)
        assert live.url == f'ws://127.0.0.1:{live.port}'


def test_close_is_idempotent_and_frees_the_port() -> None:
    live = LiveServer('127.0.0.1', 0)
    port = live.port
    assert not live.wait_for_subscriber(0.05)  # nobody connected
    assert not live.log(PLANT_SEGMENT_ANGLES.name, b'\x00\x01\x00\x00', 0)  # no subscriber
    live.close()
    live.close()
    assert live.closed
    assert not live.log(PLANT_SEGMENT_ANGLES.name, b'\x00\x01\x00\x00', 0)
    with pytest.raises(ValueError, match='closed'):
        live.add_channel(contract_channel(PLANT_MARKERS))
    with LiveServer('127.0.0.1', port) as again:  # the port is free again
        assert again.port == port


def test_a_topic_cannot_change_its_schema() -> None:
    with LiveServer('127.0.0.1', 0) as live:
        live.add_channel(contract_channel(PLANT_MARKERS))  # same: no-op
        other = contract_channel(PLANT_SEGMENT_ANGLES)._replace(topic=PLANT_MARKERS.name)
        with pytest.raises(ValueError, match='advertised already'):
            live.add_channel(other)


def test_port_in_use_is_a_one_line_error() -> None:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(LiveServerError, match='in use'):
            LiveServer('127.0.0.1', port)


@pytest.mark.parametrize(('argv', 'expected'), [
    (['--host', 'not a host!'], '--host not a host!'),
    (['--host', '256.1.1.1'], '--host 256.1.1.1'),
    (['--port', '70000'], '--port 70000'),
])
def test_cli_run_live_bad_address_exits_2(tmp_path, capsys, argv, expected) -> None:
    out = tmp_path / 'out'
    code = main(['run', '--live', *argv, '--out', str(out), '--no-progress'])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and err.startswith('gait-sim: error: ') and expected in err
    assert not out.exists()  # checked before the run starts


def test_cli_run_live_port_in_use_exits_2(tmp_path, capsys) -> None:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        out = tmp_path / 'out'
        code = main(['run', '--live', '--port', str(port), '--out', str(out), '--no-progress'])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and err.startswith('gait-sim: error: ')
    assert 'in use' in err and str(port) in err
    assert not out.exists()
