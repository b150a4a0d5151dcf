"""The recorder node: every contract topic, as received, into one rosbag2 + MCAP bag.

ROS-free (``gait_contract.node_api``): the same class runs in the local runtime and under
rclpy. It subscribes to the serialized messages (CDR bytes, no decoding) of every topic in
``gait_contract.topics.ALL_TOPICS`` and writes each with its receive time (the ROS time of the
run: sim time) as log time. It says it is ready on ``/gait/ready`` once the plant and the MPC
publish (its subscriptions matched). The bag's metadata describes the run from what the nodes
announce (``run_metadata``: the playback's and the MPC's ready messages, the plant's run
status), so a bag recorded under ``ros2 launch`` carries what ``gait-sim run`` writes
(``mode``, ``phases``, ``timing``, ``mocap``, ``subject``, ``steps``, ``parameter_set``,
``rate_hz``), plus ``wall_clock_start_utc``; a key already set is kept. When
``/gait/run_status`` says ``finished`` (or ``fell``) it waits ``end_grace_s`` of wall time for
the last messages, finishes the bag and asks its runtime to shut down (under ``ros2 launch``
its exit ends the launch).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, ClassVar

from gait_contract.errors import BagWriteError, ConfigError
from gait_contract.node_api import NodeContext
from gait_contract.schedule import run_mode_label
from gait_contract.timing import ready_record
from gait_contract.topics import (
    ALL_TOPICS,
    MPC_TORQUE_COMMAND,
    PLANT_SEGMENT_ANGLES,
    READY,
    RUN_STATUS,
    Topic,
)
from gait_record.bag import DEFAULT_CHUNK_SIZE, BagWriter

__all__ = ['RECORDER_DEPTH', 'RecorderNode', 'parse_metadata_json', 'recording_topic',
           'run_metadata']


def run_metadata(node: str, values: Mapping[str, str]) -> dict[str, str]:
    """Bag metadata from one node's announcement (``/gait/ready`` or ``/gait/run_status``).

    The keys and value formats of ``gait_sim.pipeline`` (``gait-sim run``): ``mocap``,
    ``steps``, ``parameter_set``, ``subject`` (JSON of ``mass_kg``, ``height_m``) from the
    playback; ``mode`` (``gait_contract.schedule.run_mode_label``), ``phases``, ``timing``
    from the MPC; ``rate_hz`` from the plant's run status.
    """
    out: dict[str, str] = {}
    try:
        if node == 'mocap_playback':
            out.update({k: values[k] for k in ('mocap', 'steps', 'parameter_set')})
            out['subject'] = json.dumps({'mass_kg': float(values['mass_kg']),
                                         'height_m': float(values['height_m'])}, sort_keys=True)
        elif node == 'mpc':
            out['mode'] = run_mode_label(values['mode'], values['phases'])
            out.update({k: values[k] for k in ('phases', 'timing')})
        elif node == 'run':
            out['rate_hz'] = values['rate_hz']
    except (KeyError, ValueError):
        return {}
    return out


def parse_metadata_json(text: str) -> dict[str, str]:
    """Custom bag metadata from the ``metadata_json`` parameter.

    ``''`` is no metadata; otherwise a JSON object whose string values are kept as they are
    and other values are stored as their JSON text.

    Raises:
        ConfigError: not a JSON object.
    """
    if not text:
        return {}
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if not isinstance(data, dict):
        raise ConfigError('recorder.metadata_json', text, 'a JSON object')
    return {
        str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True)
        for k, v in data.items()
    }


RECORDER_DEPTH = 1000
"""History depth of the recorder's subscriptions: 10 s of a 100 Hz topic. The subscriber
chooses its own depth (KEEP_LAST is local to it), and with the publishers' 10 a recorder
that the scheduler starves (it runs at nice 19 in realtime timing) lost messages: 16 of 112
plant states and 116 of 222 diagnostics on one launch of CMU 02_01."""


def recording_topic(topic: Topic) -> Topic:
    """``topic`` as the recorder subscribes to it: its QoS with ``RECORDER_DEPTH``."""
    return topic._replace(qos=topic.qos._replace(depth=max(topic.qos.depth, RECORDER_DEPTH)))


class RecorderNode:
    """Records every contract topic into ``output_dir`` (a new rosbag2 directory).

    Parameters: ``output_dir`` (the bag directory, must not exist), ``chunk_size`` (bytes
    per MCAP chunk; a hard kill loses at most one chunk), ``metadata_json`` (custom bag
    metadata, a JSON object), ``end_grace_s`` (wall s to wait after the run finished, for
    messages still in flight; < 0 = never end by itself).
    """

    NAME: ClassVar[str] = 'recorder'
    PARAMETERS: ClassVar[dict[str, Any]] = {
        'output_dir': 'bag',
        'chunk_size': DEFAULT_CHUNK_SIZE,
        'metadata_json': '',
        'end_grace_s': 0.5,
    }

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        metadata = parse_metadata_json(str(ctx.parameter('metadata_json')))
        chunk_size = ctx.parameter('chunk_size')
        try:
            chunk_size = int(chunk_size)
        except (TypeError, ValueError):
            raise ConfigError('recorder.chunk_size', chunk_size, 'an integer') from None
        self.end_grace_s = float(ctx.parameter('end_grace_s'))
        if not math.isfinite(self.end_grace_s):
            raise ConfigError('recorder.end_grace_s', self.end_grace_s, 'a finite number (s)')
        self._writer = BagWriter(
            Path(str(ctx.parameter('output_dir'))), metadata=metadata, chunk_size=chunk_size,
            ros_distro=os.environ.get('ROS_DISTRO') or None)
        self.ready = False
        self.run_finished = False
        self._end_at: float | None = None
        self.dropped = 0
        """Messages that could not be written (after ``close``, or a write error)."""
        self._warned = False
        for topic in ALL_TOPICS:
            self._writer.add_topic(topic)
            ctx.create_raw_subscription(recording_topic(topic), self._callback(topic))
        ctx.create_subscription(RUN_STATUS, self._on_status)
        ctx.create_subscription(READY, self._on_ready)
        self._pub_ready = ctx.create_publisher(READY)
        ctx.create_wall_timer(0.05, self._on_wall)
        ctx.log('info', f'recording {len(ALL_TOPICS)} topics to {self._writer.path}')

    def _describe(self, items: Mapping[str, str]) -> None:
        known = self._writer.metadata
        for key, value in items.items():
            if key not in known and not self._writer.finished:
                self._writer.set_metadata(key, value)

    def _on_ready(self, record: Any) -> None:
        self._describe(run_metadata(str(record.name), dict(record.values)))

    def _on_status(self, record: Any) -> None:
        self._describe(run_metadata('run', dict(record.values)))
        if getattr(record, 'message', '') == 'running':
            self._describe({'wall_clock_start_utc': datetime.now(UTC).isoformat()})
        if getattr(record, 'message', '') in ('finished', 'fell') and not self.run_finished:
            self.run_finished = True
            if self.end_grace_s >= 0:
                self._end_at = self._ctx.wall_s() + self.end_grace_s

    def _on_wall(self) -> None:
        ctx = self._ctx
        if not self.ready and (ctx.publisher_count(PLANT_SEGMENT_ANGLES) > 0
                               and ctx.publisher_count(MPC_TORQUE_COMMAND) > 0):
            self.ready = True
            self._pub_ready.publish(ready_record(ctx.name, float(ctx.now_s())))
        if self._end_at is not None and ctx.wall_s() >= self._end_at:
            self._end_at = None
            self.close()
            ctx.request_shutdown()

    def _callback(self, topic: Topic) -> Any:
        name = topic.name

        def record(data: bytes, receive_time_ns: int) -> None:
            self._record(name, data, receive_time_ns)

        return record

    def _record(self, name: str, data: bytes, receive_time_ns: int) -> None:
        if self._writer.finished:
            self.dropped += 1
            return
        try:
            self._writer.write(name, data, receive_time_ns)
        except BagWriteError as err:
            self.dropped += 1
            if not self._warned:
                self._warned = True
                self._ctx.log('error', f'recorder: {err} (further errors counted only)')

    @property
    def bag_dir(self) -> Path:
        """The bag directory."""
        return self._writer.path

    @property
    def writer(self) -> BagWriter:
        """The underlying writer (counts, flushed counts)."""
        return self._writer

    def set_metadata(self, key: str, value: str) -> None:
        """Add custom bag metadata (e.g. ``realtime_factor`` at the end of a run)."""
        self._writer.set_metadata(key, value)

    def close(self) -> None:
        """Finish the bag (summary, ``metadata.yaml``); idempotent."""
        if not self._writer.finished:
            self._writer.finish()
            self._ctx.log(
                'info', f'bag {self._writer.path}: {self._writer.message_count} messages')
