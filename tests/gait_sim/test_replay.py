"""Replay: a recorded bag streamed to Foxglove with its raw bytes, paced, stoppable."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from test_live import OFFERED, FoxgloveClient
from test_runtime import FakeClock
from websockets.sync.client import connect

from gait_contract.errors import BagReadError
from gait_contract.topics import ALL_TOPICS, topic_by_name
from gait_record.bag import BagWriter
from gait_record.run_data import synthetic_messages
from gait_sim.cli import main as cli_main
from gait_sim.live import LiveServer, bag_channels, contract_channel, replay_bag


@pytest.fixture(autouse=True)
def replay_verb(monkeypatch) -> None:
    """The ``replay`` verb, as the lead registers it in ``gait_sim.cli.main.VERBS``."""
    monkeypatch.setitem(cli_main.VERBS, 'replay', (
        'gait_sim.cli.replay', 'stream a recorded bag to Foxglove, like ros2 bag play'))


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    """A short complete bag of every contract topic (synthetic known-answer run, 0.4 s)."""
    bag_dir = tmp_path_factory.mktemp('replay') / 'bag'
    messages, metadata = synthetic_messages(n_steps=1, step_ns=300_000_000)
    with BagWriter(bag_dir, metadata=metadata) as writer:
        for topic in ALL_TOPICS:
            writer.add_topic(topic)
        for name, _, log_ns, record in sorted(messages, key=lambda m: m[2]):
            writer.write_record(topic_by_name(name), record, log_ns)
    return bag_dir


def raw_messages(bag_dir: Path) -> list[tuple[str, int, bytes]]:
    (path,) = bag_dir.glob('*.mcap')
    with path.open('rb') as f:
        return [(c.topic, m.log_time, bytes(m.data))
                for _, c, m in make_reader(f).iter_messages(log_time_order=True)]


def test_bag_channels_are_the_live_channels(bag) -> None:
    channels = bag_channels(bag)
    assert list(channels) == [t.name for t in ALL_TOPICS]
    for topic in ALL_TOPICS:
        assert channels[topic.name] == contract_channel(topic)
    assert bag_channels(bag.parent) == channels  # a run directory holding bag/
    assert bag_channels(next(bag.glob('*.mcap'))) == channels  # the .mcap file itself


def test_replay_streams_every_message_with_the_bag_bytes(bag) -> None:
    expected = raw_messages(bag)
    recorded = {t for t, _, _ in expected}
    result: dict[str, Any] = {}
    with LiveServer('127.0.0.1', 0, topics=()) as live:
        for info in bag_channels(bag).values():
            live.add_channel(info)

        def client() -> None:
            try:
                with connect(live.url, subprotocols=OFFERED, open_timeout=5) as ws:
                    c = FoxgloveClient(ws)
                    c.wait_for_channels({t.name for t in ALL_TOPICS})
                    subs = c.subscribe(sorted(recorded))
                    result['messages'] = c.collect(subs, window_s=None, timeout_s=10.0)
            except BaseException as err:
                result['error'] = err

        thread = threading.Thread(target=client, daemon=True)
        thread.start()
        deadline = time.monotonic() + 10
        while live.subscriptions < len(recorded) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert live.subscriptions == len(recorded), result.get('error')
        stats = replay_bag(bag, live, rate=2.0)
        time.sleep(0.3)  # let the last frames leave before the server stops
    thread.join(15)
    assert 'error' not in result, result.get('error')
    assert stats.messages == len(expected) == live.sent
    assert stats.bag_span_s == pytest.approx((expected[-1][1] - expected[0][1]) / 1e9)
    got = [(t, ns, data) for t, ns, data, _ in result['messages']]
    for topic in recorded:  # per topic, in order, byte for byte
        assert [m for m in got if m[0] == topic] == [m for m in expected if m[0] == topic]


def test_replay_paces_log_time_to_wall_time_times_rate(bag) -> None:
    clock = FakeClock()   # (at 100.0 s)
    expected = raw_messages(bag)
    first = expected[0][1]
    sent_at: list[tuple[float, int]] = []
    with LiveServer('127.0.0.1', 0, topics=()) as live:
        original = live.log

        def log(topic: str, data: bytes, log_ns: int) -> bool:
            sent_at.append((clock(), log_ns))
            return original(topic, data, log_ns)

        live.log = log  # type: ignore[method-assign]
        stats = replay_bag(bag, live, rate=4.0, clock=clock, sleep=clock.sleep)
    assert len(sent_at) == len(expected) == stats.messages
    for at, log_ns in sent_at:  # every message leaves exactly when it is due
        assert at == pytest.approx(100.0 + (log_ns - first) / 1e9 / 4.0, abs=1e-9)
    assert sum(clock.slept) == pytest.approx(stats.bag_span_s / 4.0)
    assert stats.wall_s == pytest.approx(stats.bag_span_s / 4.0)


def test_a_slow_replay_sleeps_in_slices_so_ctrl_c_takes_effect(bag) -> None:
    # (a SIGINT that a server thread receives interrupts no sleep of the main thread: the
    # KeyboardInterrupt is raised when the sleep returns, so no sleep may be long)
    from gait_sim.live import SLEEP_SLICE_S

    clock = FakeClock()
    with LiveServer('127.0.0.1', 0, topics=()) as live:
        stats = replay_bag(bag, live, rate=0.01, clock=clock, sleep=clock.sleep)
    assert stats.wall_s == pytest.approx(stats.bag_span_s / 0.01)   # still paced exactly
    assert stats.wall_s > 10 * SLEEP_SLICE_S and max(clock.slept) <= SLEEP_SLICE_S


def test_replay_rejects_a_bad_rate(bag) -> None:
    with LiveServer('127.0.0.1', 0, topics=()) as live:
        for rate in (0.0, -1.0, float('nan'), float('inf')):
            with pytest.raises(ValueError, match='rate'):
                replay_bag(bag, live, rate=rate)


def test_cli_replay_streams_the_whole_bag(bag, capsys) -> None:
    code = cli_main.main(['replay', str(bag), '--live', '--port', '0', '--rate', '50'])
    out = capsys.readouterr().out
    assert code == 0
    assert 'ws://127.0.0.1:' in out
    assert f'replayed {len(raw_messages(bag))} messages' in out


def test_cli_replay_without_live_is_a_one_line_error(bag, capsys) -> None:
    assert cli_main.main(['replay', str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('gait-sim: error: ') and '--live' in err


def _corrupt_bag(tmp_path: Path, bag: Path) -> Path:
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text((bag / 'metadata.yaml').read_text())
    (broken / 'broken.mcap').write_bytes(next(bag.glob('*.mcap')).read_bytes()[:300])
    return broken


@pytest.mark.parametrize('kind', ['missing', 'no_metadata', 'no_mcap', 'corrupt', 'text'])
def test_cli_replay_bad_bag_is_a_one_line_error(tmp_path, bag, capsys, kind) -> None:
    if kind == 'missing':
        target = tmp_path / 'nope'
    elif kind == 'no_metadata':
        target = tmp_path / 'empty'
        target.mkdir()
    elif kind == 'no_mcap':
        target = tmp_path / 'meta_only'
        target.mkdir()
        (target / 'metadata.yaml').write_text((bag / 'metadata.yaml').read_text())
    elif kind == 'corrupt':
        target = _corrupt_bag(tmp_path, bag)
    else:
        target = tmp_path / 'fake.mcap'
        target.write_text('not an mcap file')
    port = _free_port()
    code = cli_main.main(['replay', str(target), '--live', '--port', str(port)])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err.count('\n') == 1 and captured.err.startswith('gait-sim: error: ')
    assert 'serving' not in captured.out  # refused before anything was served
    with pytest.raises(BagReadError):
        bag_channels(target)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_cli_replay_ctrl_c_stops_cleanly_and_frees_the_port(bag, capsys, monkeypatch) -> None:
    port = _free_port()
    calls = [0]
    real_sleep = time.sleep

    def interrupting_sleep(s: float) -> None:
        calls[0] += 1
        if calls[0] == 5:
            raise KeyboardInterrupt
        real_sleep(min(s, 0.001))

    monkeypatch.setattr(time, 'sleep', interrupting_sleep)
    code = cli_main.main(['replay', str(bag), '--live', '--port', str(port)])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert code == 130
    assert err.count('\n') == 1 and 'interrupted' in err
    with LiveServer('127.0.0.1', port, topics=()) as again:  # the server was stopped
        assert again.port == port


def test_cli_replay_port_in_use_is_a_one_line_error(bag, capsys) -> None:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        code = cli_main.main(['replay', str(bag), '--live', '--port', str(port)])
    err = capsys.readouterr().err
    assert code == 2 and err.count('\n') == 1 and 'in use' in err



def test_replay_process_stops_on_sigint(bag) -> None:
    import signal
    import subprocess
    import sys

    # Ctrl-C in a terminal: SIGINT with Python's handler. A process started from a shell's
    # background job inherits SIGINT ignored and Python then installs no handler (POSIX);
    # the test must not depend on how pytest itself was started.
    code = ('import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); '
            'from gait_sim.cli import main as m; '
            "m.VERBS.setdefault('replay', ('gait_sim.cli.replay', 'replay')); "
            'sys.exit(m.main(sys.argv[1:]))')
    proc = subprocess.Popen(
        [sys.executable, '-X', 'faulthandler', '-c', code, 'replay', str(bag), '--live',
         '--port', '0', '--rate', '0.01'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert 'serving' in proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:   # (seen rarely in full runs: keep the evidence)
            proc.send_signal(signal.SIGABRT)   # faulthandler: every thread's stack on stderr
            _, err = proc.communicate(timeout=10)
            pytest.fail(f'replay still running 20 s after SIGINT; its stacks:\n{err}')
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert err.count('\n') == 1 and 'interrupted' in err and 'Traceback' not in err
