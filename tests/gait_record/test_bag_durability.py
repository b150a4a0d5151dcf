"""Durability of gait_record.bag: Ctrl-C / SIGTERM give a complete bag, SIGKILL a recoverable one.

A child process records one topic (message ``i`` carries position ``[i, 0, 0, 0, 0]`` and
log time ``i * 10 ms``) and prints the flushed message count after every chunk.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

import numpy as np
import pytest
from mcap.reader import make_reader

from gait_contract.errors import BagReadError
from gait_contract.joints import SEGMENTS
from gait_contract.records import JointStateRecord
from gait_contract.topics import PLANT_SEGMENT_ANGLES as TOPIC
from gait_contract.topics import STEP_PLAN
from gait_record.bag import (
    PARTIAL_METADATA,
    BagWriter,
    bag_metadata,
    durable_signals,
    read_bag,
    recover_bag,
)
from gait_record.schemas import encode_record, type_hash

CHUNK = 1024

CHILD = r'''
import sys, time
from gait_contract.joints import SEGMENTS
from gait_contract.records import JointStateRecord
from gait_contract.topics import PLANT_SEGMENT_ANGLES as TOPIC, STEP_PLAN
from gait_record.bag import BagWriter, durable_signals
from gait_record.schemas import encode_record

out, mode, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3])


def run(writer):
    writer.add_topic(TOPIC)
    writer.add_topic(STEP_PLAN)
    writer.set_metadata('subject.mass_kg', '72.5')
    reported = 0
    for i in range(200_000):
        rec = JointStateRecord(i * 0.01, SEGMENTS, [i, 0, 0, 0, 0])
        writer.write(TOPIC.name, encode_record(rec, TOPIC.msg_type), i * 10_000_000)
        if writer.flushed_message_count != reported:
            reported = writer.flushed_message_count
            print(f'flushed {reported}', flush=True)
        time.sleep(0.001)


if mode == 'kill':
    run(BagWriter(out, metadata={'run': 'kill'}, chunk_size=chunk))
else:
    try:
        with durable_signals(), BagWriter(out, metadata={'run': mode}, chunk_size=chunk) as w:
            run(w)
    except KeyboardInterrupt:
        print(f'total {w.message_count}', flush=True)
'''


def _start(out: Path, mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, '-c', CHILD, str(out), mode, str(CHUNK)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_flushes(stdout: IO[str], n: int) -> list[int]:
    flushed: list[int] = []
    while len(flushed) < n:
        line = stdout.readline()
        assert line, 'child ended early'
        flushed.append(int(line.split()[1]))
    return flushed


def _positions(bag: Path) -> list[int]:
    msgs = list(read_bag(bag))
    assert all(m.topic == TOPIC.name for m in msgs)
    assert [m.log_time_ns for m in msgs] == [i * 10_000_000 for i in range(len(msgs))]
    return [int(m.record.position[0]) for m in msgs]


def _summary_count(bag: Path) -> int:
    (mcap,) = bag.glob('*.mcap')
    with mcap.open('rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert [m.name for m in summary.metadata_indexes] == ['rosbag2']
    return summary.statistics.message_count


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_signal_midway_gives_a_complete_bag(tmp_path: Path, signum: int) -> None:
    out = tmp_path / 'bag'
    child = _start(out, 'signal')
    assert child.stdout is not None
    flushed = _wait_for_flushes(child.stdout, 3)
    time.sleep(0.05)  # let it write on: the pending chunk usually holds messages
    child.send_signal(signum)
    rest, err = child.communicate(timeout=60)
    assert child.returncode == 0, err
    total = int(rest.split('total ')[1])
    assert total >= flushed[-1] > 0
    assert sorted(p.name for p in out.iterdir()) == ['bag.mcap', 'metadata.yaml']
    assert _positions(out) == list(range(total))
    assert _summary_count(out) == total
    assert bag_metadata(out) == {'run': 'signal', 'subject.mass_kg': '72.5'}


def test_sigkill_then_recover_keeps_all_but_the_last_chunk(tmp_path: Path) -> None:
    out = tmp_path / 'bag'
    child = _start(out, 'kill')
    assert child.stdout is not None
    _wait_for_flushes(child.stdout, 4)
    child.kill()
    rest, _ = child.communicate(timeout=60)
    assert child.returncode == -signal.SIGKILL
    reported = max(int(line.split()[1]) for line in rest.split('\n') if line) if rest else 0
    reported = max(reported, 1)
    assert not (out / 'metadata.yaml').exists()
    with pytest.raises(BagReadError, match='recover_bag'):
        read_bag(out)

    recovered = recover_bag(out)
    # every chunk reported flushed is back; at most one more (flushed, not yet reported)
    assert recovered >= reported
    positions = _positions(out)
    assert positions == list(range(recovered))
    assert _summary_count(out) == recovered
    assert bag_metadata(out) == {'run': 'kill', 'subject.mass_kg': '72.5'}
    assert sorted(p.name for p in out.iterdir()) == ['bag.mcap', 'metadata.yaml']
    with (out / 'bag.mcap').open('rb') as stream:
        summary = make_reader(stream).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {TOPIC.name, STEP_PLAN.name}
    assert channels[STEP_PLAN.name].metadata['topic_type_hash'] == type_hash(STEP_PLAN.msg_type)
    assert 'transient_local' in channels[STEP_PLAN.name].metadata['offered_qos_profiles']
    assert recover_bag(out) == recovered  # a complete bag is left as it is


def _write_bag(out: Path, n: int) -> None:
    with BagWriter(out, chunk_size=CHUNK) as writer:
        writer.add_topic(TOPIC)
        for i in range(n):
            rec = JointStateRecord(i * 0.01, SEGMENTS, [i, 0, 0, 0, 0])
            writer.write(TOPIC.name, encode_record(rec, TOPIC.msg_type), i * 10_000_000)


@pytest.fixture(scope='module')
def finished_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('full') / 'bag'
    _write_bag(out, 120)
    return out


def _cut_points(bag: Path) -> list[tuple[str, int, int]]:
    """(label, file size after the cut, messages in the complete chunks before it)."""
    with (bag / 'bag.mcap').open('rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes

    def before(k: int) -> int:  # messages in chunks 0..k-1 (log time i * 10 ms)
        return 0 if k == 0 else chunks[k - 1].message_end_time // 10_000_000 + 1

    k = len(chunks) // 2
    end_k = chunks[k].chunk_start_offset + chunks[k].chunk_length
    return [
        ('inside the header', 20, 0),
        ('inside the first chunk', chunks[0].chunk_start_offset + 100, 0),
        ('inside a middle chunk', chunks[k].chunk_start_offset + chunks[k].chunk_length // 2,
         before(k)),
        ('inside its message index', end_k + 5, before(k + 1)),
        ('after its message index', chunks[k + 1].chunk_start_offset, before(k + 1)),
        ('inside the last chunk', chunks[-1].chunk_start_offset + 30, before(len(chunks) - 1)),
    ]


def test_recover_truncated_files(finished_bag: Path, tmp_path: Path) -> None:
    cuts = _cut_points(finished_bag)
    assert cuts[2][2] > 0
    for label, size, expected in cuts:
        bag = tmp_path / label.replace(' ', '_') / 'bag'
        shutil.copytree(finished_bag, bag)
        (bag / 'metadata.yaml').unlink()
        with (bag / 'bag.mcap').open('r+b') as f:
            f.truncate(size)
        assert recover_bag(bag) == expected, label
        assert _positions(bag) == list(range(expected)), label
        assert _summary_count(bag) == expected


def test_recover_complete_bag_is_untouched(finished_bag: Path) -> None:
    before = (finished_bag / 'bag.mcap').read_bytes()
    assert recover_bag(finished_bag) == 120
    assert (finished_bag / 'bag.mcap').read_bytes() == before


def test_recover_errors(tmp_path: Path) -> None:
    with pytest.raises(BagReadError, match='no such bag'):
        recover_bag(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagReadError, match=r'one \.mcap'):
        recover_bag(tmp_path / 'empty')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagReadError, match='not an MCAP'):
        recover_bag(tmp_path / 'junk')


def test_partial_metadata_sidecar_lives_until_finish(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'b', metadata={'a': '1'})
    writer.set_metadata('b', '2')
    assert (tmp_path / 'b' / PARTIAL_METADATA).read_text() == '{"a": "1", "b": "2"}'
    writer.finish()
    assert not (tmp_path / 'b' / PARTIAL_METADATA).exists()


def test_durable_signals_turns_sigterm_into_keyboard_interrupt() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match='SIGTERM'), durable_signals():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)  # the handler runs before this returns
    assert signal.getsignal(signal.SIGTERM) is before


def test_signal_during_a_write_is_held_until_the_write_is_done(tmp_path: Path) -> None:
    data = encode_record(JointStateRecord(0.0, SEGMENTS, np.zeros(5)), TOPIC.msg_type)
    with durable_signals(), BagWriter(tmp_path / 'b') as writer:
        writer.add_topic(TOPIC)
        storage = writer._writer.storage
        inner = storage.write

        def write_then_signal(*args: object) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, inside the write
            inner(*args)

        storage.write = write_then_signal  # type: ignore[method-assign]
        with pytest.raises(KeyboardInterrupt):
            writer.write(TOPIC.name, data, 7)
        assert writer.message_count == 1
    assert [m.log_time_ns for m in read_bag(tmp_path / 'b')] == [7]
