"""rosbag2 + MCAP bags as Jazzy writes them (DESIGN section 9), and how to read them back.

A bag is a directory ``<name>/`` holding ``metadata.yaml`` and ``<name>.mcap``: rosbag2
version 9 with the MCAP storage plugin, built on rosbags' rosbag2 ``Writer``. What rosbags
writes: profile ``ros2``; schema encoding ``ros2msg`` with the full definition text; message
encoding ``cdr``; channel metadata ``offered_qos_profiles``; chunks, each followed by its
message indexes; a summary with schemas, channels, chunk indexes, a ``Statistics`` record and
the ``rosbag2`` Metadata record (key ``serialized_metadata``, the YAML of ``metadata.yaml``,
custom data included) with its index; ``metadata.yaml`` with per-topic counts, QoS and type
hashes. What this module adds: the ``topic_type_hash`` channel metadata Jazzy writes, a
configurable chunk size, a flush to the OS after every chunk, QoS profiles from the contract
topics in Jazzy's YAML form, ``finish()`` on every exit path including Ctrl-C and SIGTERM
(``durable_signals``), a sidecar of the custom metadata so that it survives a hard kill, and
``recover_bag`` for a bag whose writer was killed (every complete chunk is kept).

Times: ``log_time_ns`` is integer nanoseconds of the run clock (the receive time).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import struct
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from io import BytesIO
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

from gait_contract.conversions import SUPPORTED_TYPES, Record, from_message
from gait_contract.errors import BagReadError, BagWriteError, ConfigError, GaitInputError
from gait_contract.topics import QosProfile, Topic
from gait_record.schemas import encode_record, msgdef, type_hash, typestore

__all__ = [
    'DEFAULT_CHUNK_SIZE',
    'MAX_CHUNK_SIZE',
    'BagExistsError',
    'BagMessage',
    'BagWriter',
    'bag_metadata',
    'durable_signals',
    'qos_profile',
    'read_bag',
    'recover_bag',
]

ROSBAG2_VERSION = 9
"""rosbag2 metadata version of Jazzy."""
DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed chunk size (bytes) at which a chunk is closed and flushed."""
MAX_CHUNK_SIZE = 1024 * 1024
"""rosbags' MCAP writer closes a chunk at 1 MiB whatever the setting."""
PARTIAL_METADATA = '.custom_data.partial.json'
"""Sidecar of the custom metadata while a bag is open (removed by ``finish``)."""

_MESSAGE_RECORD = struct.Struct('<BQHIQQ')
"""MCAP Message record head: opcode, record length, channel id, sequence, log/publish time."""

_RMW_INFINITE = QosTime(9223372036, 854775807)
"""``RMW_DURATION_INFINITE`` as rosbag2 Jazzy writes it (sec, nsec)."""


class BagExistsError(BagWriteError, GaitInputError):
    """The output directory of a new bag exists already (the user picks another)."""


class BagMessage(NamedTuple):
    """One message of a bag."""

    topic: str
    msg_type: str
    log_time_ns: int
    """Receive (log) time, ns."""
    record: Record


def qos_profile(qos: QosProfile) -> Qos:
    """The rosbags ``Qos`` offered for a contract topic.

    KEEP_LAST(depth), reliability and durability from ``qos``; infinite deadline, lifespan
    and lease; AUTOMATIC liveliness (what a default rclpy publisher offers in Jazzy).
    """
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=int(qos.depth),
        reliability=QosReliability.RELIABLE if qos.reliable else QosReliability.BEST_EFFORT,
        durability=(
            QosDurability.TRANSIENT_LOCAL if qos.transient_local else QosDurability.VOLATILE
        ),
        deadline=_RMW_INFINITE,
        lifespan=_RMW_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_RMW_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


# --- signals ------------------------------------------------------------------------------

class _Deferral:
    """Signals that arrive while the main thread is inside a bag write are held back."""

    depth = 0
    pending: int | None = None


def _enter_critical() -> bool:
    if threading.current_thread() is not threading.main_thread():
        return False
    _Deferral.depth += 1
    return True


def _leave_critical(entered: bool) -> None:
    if not entered:
        return
    _Deferral.depth -= 1
    if _Deferral.depth == 0 and _Deferral.pending is not None:
        signum, _Deferral.pending = _Deferral.pending, None
        raise KeyboardInterrupt(signal.Signals(signum).name)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    if _Deferral.depth > 0:
        _Deferral.pending = signum
        return
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextmanager
def durable_signals() -> Iterator[None]:
    """Turn SIGINT, SIGTERM (and SIGHUP) into ``KeyboardInterrupt`` for the block.

    A signal that arrives while a ``BagWriter`` writes or finishes is raised right after
    that call, so a record is never half written. Wrap the run in it and let the writer's
    context manager (or a ``finally``) call ``finish()``: the bag is then complete after
    Ctrl-C or ``kill``. Outside the main thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    names = ('SIGINT', 'SIGTERM', 'SIGHUP')
    wanted = [getattr(signal, n) for n in names if hasattr(signal, n)]
    previous = {signum: signal.signal(signum, _interrupt) for signum in wanted}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


# --- writing ------------------------------------------------------------------------------

ROS_DISTRO = 'jazzy'
"""The distro whose message definitions the bags carry (rosbags' Jazzy type store)."""
_ROSBAGS_DISTRO_LINE = 'ros_distro: rosbags'


class _McapStorage(McapWriter):
    """rosbags' MCAP storage plus ``topic_type_hash``, chunk size and flush per chunk."""

    chunk_size = DEFAULT_CHUNK_SIZE
    ros_distro = ROS_DISTRO

    def close(self, version: int, metadata: str) -> None:
        """Close with the ``rosbag2`` metadata naming the real distro (not ``rosbags``)."""
        super().close(version, metadata.replace(_ROSBAGS_DISTRO_LINE,
                                                f'ros_distro: {self.ros_distro}'))

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.flushed_messages = 0
        self.chunk_count = 0

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        """Add a channel with ``offered_qos_profiles`` and ``topic_type_hash`` metadata."""
        metadata = BytesIO()
        for key, value in (
            ('offered_qos_profiles', offered_qos_profiles),
            ('topic_type_hash', connection.digest),
        ):
            write_string(metadata, key)
            write_string(metadata, value)
        ext = connection.ext
        channel = Channel(
            connection.id, connection.msgtype, connection.topic,
            getattr(ext, 'serialization_format', 'cdr'), metadata.getvalue(),
        )
        self.channels.append(channel)
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, channel, self.schemas)

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Append a message; close the chunk once it reaches ``chunk_size`` bytes.

        The bytes and bookkeeping of rosbags' ``McapWriter.write`` (a Message record: opcode,
        length, channel id, sequence 0, log and publish time, data), in one pack.
        """
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        cid = connection.id
        self.channel_stats[cid] += 1
        chunk = self.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(_MESSAGE_RECORD.pack(0x05, 22 + len(data), cid, 0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() >= self.chunk_size:  # <= MAX_CHUNK_SIZE, rosbags' own limit
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the pending chunk and its message indexes, then flush them to the OS."""
        count = sum(len(v) for v in self.chunk.msgs.values())
        super().close_chunk()
        self.bio.flush()
        self.flushed_messages += count
        self.chunk_count += 1


class _Rosbag2Writer(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: _McapStorage}


def _check_chunk_size(chunk_size: object) -> int:
    if (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, int)
        or not 1 <= chunk_size <= MAX_CHUNK_SIZE
    ):
        raise ConfigError('chunk_size', chunk_size, f'an integer in [1, {MAX_CHUNK_SIZE}] bytes')
    return chunk_size


def _check_metadata(path: Path, key: object, value: object) -> None:
    if not isinstance(key, str) or not key or not isinstance(value, str):
        raise BagWriteError(
            f'{path}: metadata needs a string key and value, got {key!r}: {value!r}')


class BagWriter:
    """Writes one rosbag2 + MCAP bag; a context manager that always finishes the bag.

    Args:
        out_dir: the bag directory to create (must not exist; parents are created).
        metadata: initial custom metadata (rosbag2 ``custom_data``), strings only.
        chunk_size: uncompressed chunk size in bytes, 1 .. ``MAX_CHUNK_SIZE``. A hard kill
            loses at most the messages of the chunk being filled.
        ros_distro: the ``ros_distro`` of the metadata (the running ROS 2's ``ROS_DISTRO``);
            default ``ROS_DISTRO`` (the message definitions are Jazzy's).

    Raises:
        BagExistsError: ``out_dir`` exists.
        ConfigError: bad ``chunk_size``.
        BagWriteError: the directory or file cannot be created.

    Thread-safe: a multi-threaded executor may call ``write`` from several threads.
    """

    def __init__(
        self,
        out_dir: Path | str,
        *,
        metadata: Mapping[str, str] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        ros_distro: str | None = None,
    ) -> None:
        self.path = Path(out_dir)
        self.ros_distro = str(ros_distro or ROS_DISTRO)
        chunk_size = _check_chunk_size(chunk_size)
        initial = dict(metadata or {})
        for key, value in initial.items():
            _check_metadata(self.path, key, value)
        if self.path.exists():
            raise BagExistsError(f'{self.path}: exists already; choose a new bag directory')
        self._writer = _Rosbag2Writer(
            self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagWriteError(f'{self.path}: cannot create bag: {err}') from err
        storage = self._storage
        storage.chunk_size = chunk_size
        storage.ros_distro = self.ros_distro
        self.mcap_path: Path = storage.path
        self._connections: dict[str, Connection] = {}
        self._lock = threading.RLock()
        self._finished = False
        self._flushed_at_finish = 0
        for key, value in initial.items():
            self.set_metadata(key, value)

    @property
    def _storage(self) -> _McapStorage:
        storage = self._writer.storage
        if not isinstance(storage, _McapStorage):
            raise BagWriteError(f'{self.path}: bag is finished')
        return storage

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()

    @property
    def metadata(self) -> dict[str, str]:
        """The custom metadata set so far."""
        return dict(self._writer.custom_data)

    @property
    def topics(self) -> tuple[str, ...]:
        """Names of the topics added so far, in order."""
        return tuple(self._connections)

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(self._writer.counts.values())

    @property
    def flushed_message_count(self) -> int:
        """Messages in chunks already handed to the OS (all of them once finished)."""
        return self._flushed_at_finish if self._finished else self._storage.flushed_messages

    @property
    def finished(self) -> bool:
        """True once ``finish`` ran."""
        return self._finished

    def _check_open(self) -> None:
        if self._finished:
            raise BagWriteError(f'{self.path}: bag is finished')

    def add_topic(self, topic: Topic) -> None:
        """Add a contract topic with its type, schema, type hash and offered QoS.

        Raises:
            BagWriteError: the topic was added before, or the bag is finished.
        """
        self._add_connection(
            topic.name, topic.msg_type, msgdef(topic.msg_type), type_hash(topic.msg_type),
            [qos_profile(topic.qos)])

    def _add_connection(
        self, name: str, msg_type: str, definition: str, digest: str, qos: Sequence[Qos],
    ) -> None:
        with self._lock:
            self._check_open()
            if name in self._connections:
                raise BagWriteError(f'{self.path}: topic {name} added twice')
            entered = _enter_critical()
            try:
                self._connections[name] = self._writer.add_connection(
                    name, msg_type, msgdef=definition, rihs01=digest,
                    offered_qos_profiles=list(qos))
            finally:
                _leave_critical(entered)

    def write(self, topic_name: str, data: bytes | memoryview, log_time_ns: int) -> None:
        """Append one serialized message (CDR bytes) received at ``log_time_ns`` (ns >= 0).

        Raises:
            BagWriteError: unknown topic, bad time, or the bag is finished.
        """
        with self._lock:
            self._check_open()
            connection = self._connections.get(topic_name)
            if connection is None:
                raise BagWriteError(f'{self.path}: topic {topic_name} was not added')
            t_ns = int(log_time_ns)
            if not 0 <= t_ns < 2**63:
                raise BagWriteError(f'{self.path}: log time {log_time_ns} ns out of range')
            entered = _enter_critical()
            try:
                # rosbags' Writer.write without its linear search of the connection list
                # (uncompressed bags only): storage write, then the counts and time range
                self._storage.write(connection, t_ns, data)
                writer = self._writer
                writer.counts[connection.id] += 1
                if t_ns < writer.min_timestamp:
                    writer.min_timestamp = t_ns
                if t_ns > writer.max_timestamp:
                    writer.max_timestamp = t_ns
            except OSError as err:
                raise BagWriteError(f'{self.path}: write failed: {err}') from err
            finally:
                _leave_critical(entered)

    def write_record(self, topic: Topic, record: Record, log_time_ns: int) -> None:
        """Serialize ``record`` as ``topic``'s message and write it (adds the topic if new)."""
        if topic.name not in self._connections:
            self.add_topic(topic)
        self.write(topic.name, encode_record(record, topic.msg_type), log_time_ns)

    def set_metadata(self, key: str, value: str) -> None:
        """Set one custom metadata entry (run parameters, subject, software version).

        Stored as rosbag2 ``custom_data`` in ``metadata.yaml`` and in the MCAP ``rosbag2``
        Metadata record at ``finish``; kept in a sidecar meanwhile for ``recover_bag``.

        Raises:
            BagWriteError: key or value not a string, empty key, or the bag is finished.
        """
        _check_metadata(self.path, key, value)
        with self._lock:
            self._check_open()
            self._writer.set_custom_data(key, value)
            self._save_partial_metadata()

    def _save_partial_metadata(self) -> None:
        target = self.path / PARTIAL_METADATA
        tmp = target.with_suffix('.tmp')
        try:
            tmp.write_text(json.dumps(self._writer.custom_data, sort_keys=True), 'utf8')
            tmp.replace(target)
        except OSError as err:
            raise BagWriteError(f'{self.path}: cannot save metadata: {err}') from err

    def finish(self) -> None:
        """Write the last chunk, the MCAP summary and ``metadata.yaml``. Idempotent."""
        with self._lock:
            if self._finished:
                return
            entered = _enter_critical()
            try:
                self._flushed_at_finish = self.message_count
                if self._flushed_at_finish == 0:  # an empty bag starts and ends at 0 ns
                    storage = self._storage
                    self._writer.min_timestamp = storage.message_start_time = 0
                    storage.chunk.message_start_time = 0
                self._writer.close()
                meta = self.path / 'metadata.yaml'
                meta.write_text(meta.read_text('utf8').replace(
                    _ROSBAGS_DISTRO_LINE, f'ros_distro: {self.ros_distro}'), 'utf8')
                (self.path / PARTIAL_METADATA).unlink(missing_ok=True)
            except OSError as err:
                raise BagWriteError(f'{self.path}: cannot finish bag: {err}') from err
            finally:
                self._finished = True
                _leave_critical(entered)


# --- reading ------------------------------------------------------------------------------

def _bag_dir(bag_dir: Path | str) -> Path:
    path = Path(bag_dir)
    if not path.is_dir():
        raise BagReadError(f'{path}: no such bag directory')
    if not (path / 'metadata.yaml').is_file():
        raise BagReadError(
            f'{path}: no metadata.yaml (an interrupted recording? recover_bag repairs it)')
    return path


def read_bag(bag_dir: Path | str, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Every message of a bag as a record, in log-time order (rosbags ``AnyReader``).

    Args:
        bag_dir: the rosbag2 directory.
        topics: only these topics (default: all).

    Topics whose type ``gait_contract.conversions`` does not handle are skipped.

    Raises:
        BagReadError: missing or unreadable bag, or a message the records cannot carry.
    """
    path = _bag_dir(bag_dir)
    return _messages(path, None if topics is None else set(topics))


def _messages(path: Path, wanted: set[str] | None) -> Iterator[BagMessage]:
    try:
        with AnyReader([path], default_typestore=typestore) as reader:
            connections = [
                c for c in reader.connections
                if c.msgtype in SUPPORTED_TYPES and (wanted is None or c.topic in wanted)
            ]
            if not connections:
                return
            for connection, t_ns, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, connection.msgtype)
                yield BagMessage(
                    connection.topic, connection.msgtype, t_ns,
                    from_message(msg, connection.msgtype))
    except (AnyReaderError, ReaderError, TypesysError, ValueError, OSError) as err:
        raise BagReadError(f'{path}: {err}') from err


def bag_metadata(bag_dir: Path | str) -> dict[str, str]:
    """The custom metadata (rosbag2 ``custom_data``) of a finished bag.

    Raises:
        BagReadError: missing bag or unreadable ``metadata.yaml``.
    """
    path = _bag_dir(bag_dir)
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text('utf8'))
        custom = info['rosbag2_bagfile_information'].get('custom_data') or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError) as err:
        raise BagReadError(f'{path}/metadata.yaml: unreadable: {err}') from err
    return {str(k): str(v) for k, v in custom.items()}


# --- recovery -----------------------------------------------------------------------------

class _Salvage(NamedTuple):
    schemas: dict[int, Schema]
    channels: dict[int, McapChannel]
    messages: list[Message]
    chunks: int


def _salvage(mcap_path: Path) -> _Salvage:
    """Schemas, channels and messages of every complete chunk, read front to back."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, McapChannel] = {}
    messages: list[Message] = []
    chunks = 0

    def take(records: Iterable[object]) -> None:
        for rec in records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, McapChannel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                messages.append(rec)

    with mcap_path.open('rb') as stream:
        reader = StreamReader(
            stream, emit_chunks=True, record_size_limit=max(1, mcap_path.stat().st_size))
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    if not record.compression and len(record.data) != record.uncompressed_size:
                        break
                    take(breakup_chunk(record, validate_crc=True))
                    chunks += 1
                else:
                    take([record])
        except (McapError, EOFError, struct.error, ValueError):
            pass  # the torn tail: everything before it is kept
    return _Salvage(schemas, channels, messages, chunks)


def _complete_message_count(mcap_path: Path) -> int | None:
    """Message count from the summary of a finished MCAP, or None when it has none."""
    try:
        with mcap_path.open('rb') as stream:
            summary = SeekingReader(stream).get_summary()
    except (McapError, EOFError, struct.error, ValueError, OSError):
        return None
    if summary is None or summary.statistics is None:
        return None
    return int(summary.statistics.message_count)


def _digest(channel: McapChannel, schema: Schema) -> str:
    if digest := channel.metadata.get('topic_type_hash'):
        return digest
    if schema.name in typestore.types:
        return type_hash(schema.name)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema.data.decode(), schema.name))
    return store.hash_rihs01(schema.name)


def recover_bag(bag_dir: Path | str) -> int:
    """Repair a bag whose writer was killed (no summary, no ``metadata.yaml``), in place.

    Keeps every complete chunk (read with a non-seeking MCAP reader, stopping at the torn
    tail) and the custom metadata saved beside the bag, and rewrites a complete bag with the
    same topics, QoS and type hashes. A bag that is already complete is left untouched.

    Returns:
        The number of messages in the repaired bag.

    Raises:
        BagReadError: no bag directory, not exactly one ``.mcap`` file, or not MCAP.
    """
    path = Path(bag_dir)
    if not path.is_dir():
        raise BagReadError(f'{path}: no such bag directory')
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagReadError(f'{path}: expected one .mcap file, found {len(files)}')
    mcap_path = files[0]
    count = _complete_message_count(mcap_path)
    if count is not None and (path / 'metadata.yaml').is_file():
        return count
    with mcap_path.open('rb') as stream:
        if stream.read(8) != b'\x89MCAP0\r\n':
            raise BagReadError(f'{mcap_path}: not an MCAP file')
    found = _salvage(mcap_path)
    partial = path / PARTIAL_METADATA
    try:
        custom = json.loads(partial.read_text('utf8')) if partial.is_file() else {}
    except (OSError, ValueError):
        custom = {}
    work = path / '.recovering'
    shutil.rmtree(work, ignore_errors=True)
    fixed = work / path.name
    with BagWriter(fixed, metadata={str(k): str(v) for k, v in custom.items()}) as writer:
        topic_of: dict[int, str] = {}
        for cid, channel in sorted(found.channels.items()):
            schema = found.schemas.get(channel.schema_id)
            if schema is None or channel.topic in writer.topics:
                continue
            try:
                qos = parse_qos(channel.metadata.get('offered_qos_profiles', ''))
            except (ReaderError, KeyError, TypeError):
                qos = []
            writer._add_connection(
                channel.topic, schema.name, schema.data.decode(), _digest(channel, schema), qos)
            topic_of[cid] = channel.topic
        kept = 0
        for message in found.messages:
            if (topic := topic_of.get(message.channel_id)) is not None:
                writer.write(topic, message.data, message.log_time)
                kept += 1
    os.replace(writer.mcap_path, path / writer.mcap_path.name)
    if mcap_path.name != writer.mcap_path.name:
        mcap_path.unlink()
    os.replace(fixed / 'metadata.yaml', path / 'metadata.yaml')
    shutil.rmtree(work)
    partial.unlink(missing_ok=True)
    return kept
