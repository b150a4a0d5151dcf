"""Live view without ROS: the local runtime's topics (or a recorded bag) served to Foxglove.

``LiveServer`` runs the Foxglove SDK's WebSocket server (``foxglove-sdk``, its own threads) and
advertises one channel per topic: schema name = the ROS 2 type (``sensor_msgs/msg/JointState``),
schema encoding ``ros2msg``, schema text = ``gait_record.schemas.msgdef``, message encoding
``cdr``. ``attach(runtime)`` streams every message a ``gait_sim.runtime.LocalRuntime``
publishes, serialized with ``gait_record.schemas.serialize`` (the function the recorder's bytes
come from, so live and bag payloads are identical), with log time = publish time (ns of the run
clock). Nothing is serialized for a channel no client subscribes to.

``replay_bag`` streams a recorded rosbag2/MCAP bag with its raw CDR bytes and its own schemas,
paced to its log times (or ``rate`` times faster). ``foxglove_layout`` builds the shipped
Foxglove layout (``gait_bringup/config/foxglove_layout.json``) from the contract's names;
``python -m gait_sim.live layout FILE`` writes it.

Protocol note: foxglove-sdk 0.30 speaks the Foxglove WebSocket protocol under the subprotocol
name ``foxglove.sdk.v1`` (``SUBPROTOCOL``); it is the protocol of ``foxglove.websocket.v1``
renamed. Current Foxglove and Lichtblick releases offer both names; a client offering only
``foxglove.websocket.v1`` is refused at the handshake (HTTP 400).

Latched topics: the WebSocket protocol has no transient-local history, so a client that
subscribes after a ``/gait/step_plan`` message was sent does not get it (the bag has it).
"""

from __future__ import annotations

import heapq
import json
import math
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from gait_contract.errors import BagReadError, GaitInputError
from gait_contract.joints import SEGMENTS, TORQUES
from gait_contract.layouts import MPC_DIAGNOSTICS, TORQUE_COMMAND
from gait_contract.topics import (
    ALL_TOPICS,
    MOCAP_MARKERS,
    MOCAP_SEGMENT_ANGLES,
    MPC_TORQUE_COMMAND,
    PLANT_MARKERS,
    PLANT_SEGMENT_ANGLES,
    REFERENCE_SEGMENT_ANGLES,
    Topic,
)
from gait_contract.topics import MPC_DIAGNOSTICS as MPC_DIAGNOSTICS_TOPIC

__all__ = [
    'DEFAULT_HOST',
    'DEFAULT_PORT',
    'LAYOUT_RATE_HZ',
    'SUBPROTOCOL',
    'ChannelInfo',
    'LiveServer',
    'LiveServerError',
    'ReplayStats',
    'bag_channels',
    'contract_channel',
    'foxglove_layout',
    'layout_json',
    'layout_topics',
    'replay_bag',
    'write_foxglove_layout',
]

DEFAULT_HOST = '127.0.0.1'
"""Loopback: the live view is not exposed to the network unless asked for."""
DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port."""
SUBPROTOCOL = 'foxglove.sdk.v1'
"""WebSocket subprotocol foxglove-sdk 0.30 accepts (the ``foxglove.websocket.v1`` protocol)."""
LAYOUT_RATE_HZ = 100.0
"""Control rate (Hz) the shipped layout's deadline gauge assumes (DESIGN section 12)."""


class LiveServerError(GaitInputError):
    """The live server cannot start (port in use, invalid host or port)."""


class ChannelInfo(NamedTuple):
    """What a Foxglove channel advertises."""

    topic: str
    schema_name: str
    """The ROS 2 type, e.g. ``sensor_msgs/msg/JointState``."""
    schema_encoding: str
    """``ros2msg`` for ROS 2 message definitions."""
    schema_data: bytes
    """Full schema text (with every ``MSG: pkg/Type`` dependency)."""
    message_encoding: str
    """``cdr`` for serialized ROS 2 messages."""


def contract_channel(topic: Topic) -> ChannelInfo:
    """The channel of a contract topic: its ROS 2 type, ``ros2msg`` schema text, ``cdr``."""
    from gait_record.schemas import msgdef

    return ChannelInfo(topic.name, topic.msg_type, 'ros2msg',
                       msgdef(topic.msg_type).encode('utf-8'), 'cdr')


def _url(host: str, port: int) -> str:
    return f'ws://[{host}]:{port}' if ':' in host else f'ws://{host}:{port}'


def _check_address(host: str, port: object) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise LiveServerError(f'--port {port!r}: expected an integer 0-65535 (0 = any free)')
    if not isinstance(host, str) or not host.strip():
        raise LiveServerError(f'--host {host!r}: expected an IP address or host name')
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as err:
        raise LiveServerError(
            f'--host {host}: not a valid address for the live view ({err})') from None
    return port


def _bind_problem(message: str) -> str:
    """A readable reason from the SDK's ``FoxgloveError: Failed to bind port: ...`` text."""
    reason = message.split('Failed to bind port:', 1)[-1].strip() or message
    return reason[:1].lower() + reason[1:]


def _wait_until_free(host: str, port: int, timeout_s: float = 2.0) -> bool:
    """Wait until nothing listens on ``(host, port)``; True once free, False on timeout (s).

    The SDK closes its listening socket a moment after ``stop`` returns.
    """
    deadline = time.monotonic() + timeout_s
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError):
        return False
    while True:
        with socket.socket(family, kind, proto) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                probe.bind(address)
                return True
            except OSError:
                pass
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.005)


class _Listener:
    """Counts subscriptions per channel id (called from the SDK's server thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: dict[tuple[int, int], int] = {}
        self.subscribed = threading.Condition(self._lock)

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            key = (int(client.id), int(channel.id))
            self._subs[key] = self._subs.get(key, 0) + 1
            self.subscribed.notify_all()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            key = (int(client.id), int(channel.id))
            if self._subs.get(key, 0) > 1:
                self._subs[key] -= 1
            else:
                self._subs.pop(key, None)

    def count(self) -> int:
        with self._lock:
            return len(self._subs)


def _listener_class() -> type:
    from foxglove.websocket import ServerListener

    return type('_GaitServerListener', (_Listener, ServerListener), {})


class LiveServer:
    """A Foxglove WebSocket server for the gait topics; a context manager that closes it.

    Args:
        host: address to serve on (default loopback).
        port: TCP port; 0 picks a free one (see ``port``).
        topics: contract topics advertised from the start (default all of DESIGN section 8);
            ``add_channel`` adds others (e.g. a bag's).
        name: server name shown by Foxglove.

    Raises:
        LiveServerError: the port is in use, or host or port is invalid (checked here, before
            any run starts; one line, exit code 2 on the command line).

    The server runs in the SDK's own threads, so it stays responsive while the runtime paces
    itself (sleeps) or computes. ``log`` may be called from any thread.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        topics: Iterable[Topic] = ALL_TOPICS,
        name: str = 'gait-sim',
    ) -> None:
        import foxglove

        port = _check_address(host, port)
        self._host = host
        self._context = foxglove.Context()
        self._listener = _listener_class()()
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=self._listener)
        except RuntimeError as err:
            problem = _bind_problem(str(err))
            hint = '; choose another --port' if 'in use' in problem.lower() else ''
            raise LiveServerError(
                f'cannot serve the Foxglove WebSocket on {_url(host, port)}: {problem}{hint}'
            ) from None
        self._port = int(self._server.port)
        self._lock = threading.Lock()
        self._channels: dict[str, tuple[ChannelInfo, Any]] = {}
        self._closed = False
        self.sent = 0
        """Messages handed to the server while at least one client subscribed to them."""
        for topic in topics:
            self.add_channel(contract_channel(topic))

    # -- properties ---------------------------------------------------------------------------

    @property
    def host(self) -> str:
        """The address served on."""
        return self._host

    @property
    def port(self) -> int:
        """The TCP port actually served on (the free one picked when 0 was asked for)."""
        return self._port

    @property
    def url(self) -> str:
        """``ws://host:port``: what to give Foxglove's "Foxglove WebSocket" connection."""
        return _url(self._host, self._port)

    @property
    def closed(self) -> bool:
        """True once ``close`` was called."""
        return self._closed

    @property
    def channels(self) -> dict[str, ChannelInfo]:
        """The advertised channels by topic name, in the order they were added."""
        with self._lock:
            return {name: info for name, (info, _) in self._channels.items()}

    @property
    def subscriptions(self) -> int:
        """Current (client, channel) subscriptions."""
        return self._listener.count()

    # -- channels and messages ------------------------------------------------------------------

    def add_channel(self, info: ChannelInfo) -> None:
        """Advertise a channel; a topic already advertised with the same info is a no-op.

        Raises:
            ValueError: the topic is advertised with another schema or encoding, or the server
                is closed.
        """
        from foxglove import Channel, Schema

        with self._lock:
            if self._closed:
                raise ValueError('live server is closed')
            known = self._channels.get(info.topic)
            if known is not None:
                if known[0] != info:
                    raise ValueError(f'{info.topic}: advertised already as {known[0].schema_name}'
                                     f' ({known[0].schema_encoding}), not {info.schema_name}')
                return
            schema = Schema(name=info.schema_name, encoding=info.schema_encoding,
                            data=bytes(info.schema_data))
            channel = Channel(info.topic, schema=schema, message_encoding=info.message_encoding,
                              context=self._context)
            self._channels[info.topic] = (info, channel)

    def wants(self, topic_name: str) -> bool:
        """True if a client subscribes to ``topic_name`` now (else ``log`` would drop it)."""
        entry = self._channels.get(topic_name)
        return entry is not None and not self._closed and entry[1].has_sinks()

    def log(self, topic_name: str, data: bytes, log_time_ns: int) -> bool:
        """Send one serialized message; False if nobody subscribes (or closed, or no channel).

        Args:
            topic_name: an advertised topic.
            data: the payload in the channel's message encoding (CDR bytes).
            log_time_ns: log time (ns); Foxglove orders and plots by it (its "receive time").
        """
        entry = self._channels.get(topic_name)
        if entry is None or self._closed:
            return False
        channel = entry[1]
        if not channel.has_sinks():
            return False
        channel.log(bytes(data), log_time=int(log_time_ns))
        self.sent += 1
        return True

    def attach(self, runtime: Any) -> None:
        """Stream every message ``runtime`` publishes (a ``LocalRuntime``; uses ``observe``).

        Each message on an advertised topic is serialized with ``gait_record.schemas.serialize``
        (only if a client subscribes to it) and logged with its publish time (ns) as log time.
        """
        from gait_record.schemas import serialize

        def observe(topic: Topic, msg: Any, publish_ns: int) -> None:
            if self.wants(topic.name):
                self.log(topic.name, serialize(msg, topic.msg_type), publish_ns)

        runtime.observe(observe)

    def wait_for_subscriber(self, timeout_s: float | None = None) -> bool:
        """Block until a client subscribes to any channel; False on timeout (s) or close."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        cond = self._listener.subscribed
        with cond:
            while not self._listener._subs and not self._closed:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return False
                cond.wait(0.1 if remaining is None else min(remaining, 0.1))
            return bool(self._listener._subs) and not self._closed

    # -- lifetime -------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the server and unadvertise every channel; idempotent.

        Returns once the port is free again (at most 2 s), so it can be served again at once.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            channels = [c for _, c in self._channels.values()]
        for channel in channels:
            channel.close()
        self._server.stop()
        _wait_until_free(self._host, self._port)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = 'closed' if self._closed else 'serving'
        return f'LiveServer({self.url}, {len(self._channels)} channels, {state})'


# --- replaying a recorded bag ----------------------------------------------------------------

class ReplayStats(NamedTuple):
    """What ``replay_bag`` sent."""

    messages: int
    """Messages read from the bag and offered to the server."""
    bag_span_s: float
    """Log time from the first to the last message (s)."""
    wall_s: float
    """Wall time spent streaming (s)."""


def _mcap_files(bag: Path | str) -> list[Path]:
    from gait_record.run_data import resolve_bag_dir

    if Path(bag).is_file():
        return [Path(bag)]  # an .mcap file itself (its summary is checked when it is opened)
    path = resolve_bag_dir(bag)
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagReadError(f'{path}: no .mcap file in the bag directory')
    return files


def _summary(path: Path) -> Any:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with path.open('rb') as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, EOFError) as err:
        raise BagReadError(f'{path}: not a readable MCAP file ({err})') from None
    if summary is None:
        raise BagReadError(f'{path}: MCAP file has no summary (an interrupted recording? '
                           'gait_record.bag.recover_bag repairs it)')
    return summary


def bag_channels(bag: Path | str) -> dict[str, ChannelInfo]:
    """The channels of a recorded bag (from its own MCAP schemas), by topic, in channel order.

    Args:
        bag: a rosbag2 bag directory, a run directory holding ``bag/``, or an ``.mcap`` file.

    Raises:
        BagReadError: missing or unreadable bag, a channel without schema, or one topic with two
            different schemas.
    """
    out: dict[str, ChannelInfo] = {}
    for path in _mcap_files(bag):
        summary = _summary(path)
        for channel_id in sorted(summary.channels):
            channel = summary.channels[channel_id]
            schema = summary.schemas.get(channel.schema_id)
            if schema is None:
                raise BagReadError(f'{path}: channel {channel.topic} has no schema')
            info = ChannelInfo(channel.topic, schema.name, schema.encoding, bytes(schema.data),
                               channel.message_encoding)
            if out.setdefault(info.topic, info) != info:
                raise BagReadError(f'{path}: topic {info.topic} has two different schemas')
    if not out:
        raise BagReadError(f'{bag}: the bag has no channels')
    return out


def _bag_messages(files: Sequence[Path]) -> Iterator[tuple[int, str, bytes]]:
    """``(log_time_ns, topic, data)`` of every message, in log-time order over all files."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    def one(path: Path) -> Iterator[tuple[int, str, bytes]]:
        try:
            with path.open('rb') as f:
                for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
                    yield message.log_time, channel.topic, bytes(message.data)
        except (McapError, OSError, ValueError, EOFError) as err:
            raise BagReadError(f'{path}: unreadable MCAP data ({err})') from None

    if len(files) == 1:
        yield from one(files[0])
    else:
        yield from heapq.merge(*(one(p) for p in files), key=lambda m: m[0])


SLEEP_SLICE_S = 0.1
"""Longest single sleep of ``replay_bag`` (s): how late a Ctrl-C can take effect."""


def replay_bag(
    bag: Path | str,
    live: LiveServer,
    *,
    rate: float = 1.0,
    clock: Callable[[], float] | None = None,
    sleep: Callable[[float], None] | None = None,
) -> ReplayStats:
    """Stream a recorded bag to ``live``: raw CDR bytes, the bag's own schemas and log times.

    Every channel of the bag is advertised first (``bag_channels``; a bag of this project has
    exactly the channels of a live run). Messages go out in log-time order, paced so that log
    time follows wall time times ``rate`` (2.0 = twice real time); a late message is sent at
    once, never skipped. Ctrl-C (``KeyboardInterrupt``) propagates within ``SLEEP_SLICE_S``
    however long the gap to the next message; ``live`` stays usable.
    ``clock`` (s) and ``sleep`` default to ``time.perf_counter`` and ``time.sleep``.

    Raises:
        BagReadError: missing, unreadable or incomplete bag (before anything is sent, except
            for corrupt data found while streaming).
        ValueError: ``rate`` not finite and > 0, or a bag topic advertised with another schema.
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f'replay rate must be a finite number > 0, got {rate!r}')
    clock = clock or time.perf_counter
    sleep = sleep or time.sleep
    files = _mcap_files(bag)
    for info in bag_channels(bag).values():
        live.add_channel(info)
    wall0 = clock()
    first_ns = last_ns = None
    count = 0
    for log_ns, topic, data in _bag_messages(files):
        if first_ns is None:
            first_ns = log_ns
        due = wall0 + (log_ns - first_ns) / 1e9 / rate
        delay = due - clock()
        while delay > 0:
            # in slices: a SIGINT that one of the server's native threads receives does not
            # interrupt this thread's sleep; Python raises it when the sleep returns
            sleep(min(delay, SLEEP_SLICE_S))
            delay = due - clock()
        live.log(topic, data, log_ns)
        last_ns = log_ns
        count += 1
    span = 0.0 if first_ns is None or last_ns is None else (last_ns - first_ns) / 1e9
    return ReplayStats(count, span, clock() - wall0)


# --- the shipped Foxglove layout -------------------------------------------------------------

_SERIES = (  # (topic, label, colour): model vs mocap vs reference
    (PLANT_SEGMENT_ANGLES, 'model', '#1f77b4'),
    (MOCAP_SEGMENT_ANGLES, 'mocap', '#222222'),
    (REFERENCE_SEGMENT_ANGLES, 'reference', '#ff7f0e'),
)
_TORQUE_COLOURS = ('#1f77b4', '#aec7e8', '#d62728', '#ff9896', '#2ca02c', '#98df8a')


def _config(model: Any) -> dict[str, Any]:
    """A panel config of the SDK's typed layout classes as a plain dict (no ``None``)."""
    return json.loads(model.to_json())


def _plot(title: str, series: list[Any], y_label: str) -> dict[str, Any]:
    import foxglove.layouts as fl

    config = _config(fl.PlotConfig(
        paths=series, show_legend=True, legend_display='floating', show_x_axis_labels=True,
        show_y_axis_labels=True, is_synced=True, x_axis_val='timestamp', y_axis_label=y_label))
    return {**config, 'foxglovePanelTitle': title}


def _split(items: Sequence[tuple[Any, float]], direction: str) -> Any:
    """A binary mosaic tree (Foxglove's layout tree) of ``(node, weight)`` along ``direction``."""
    if len(items) == 1:
        return items[0][0]
    total = sum(w for _, w in items)
    return {'first': items[0][0], 'second': _split(items[1:], direction),
            'direction': direction, 'splitPercentage': round(100.0 * items[0][1] / total, 3)}


def foxglove_layout(rate_hz: float = LAYOUT_RATE_HZ) -> dict[str, Any]:
    """The Foxglove layout (the JSON Foxglove's "Import from file..." reads) for a gait run.

    Left: one plot per segment (``SEGMENTS`` order), model vs mocap vs reference (rad).
    Right: the stick figures of ``/plant/markers`` and ``/mocap/markers`` in a 3D panel; the
    six torque commands (N·m, ``TORQUES`` order); the MPC solve time (ms) with a gauge and an
    indicator against the control period ``1000 / rate_hz`` ms. Every topic and array index
    comes from ``gait_contract``; series use the log ("receive") time, the same in a live
    view and in a bag.
    """
    import foxglove.layouts as fl

    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f'rate_hz must be > 0, got {rate_hz!r}')
    period_ms = 1000.0 / rate_hz
    configs: dict[str, dict[str, Any]] = {}
    angle_ids = []
    for k, segment in enumerate(SEGMENTS):
        series = [fl.PlotSeries(value=f'{topic.name}.position[{k}]', label=label, color=colour,
                                enabled=True, timestamp_method='receiveTime')
                  for topic, label, colour in _SERIES]
        panel_id = f'Plot!angle_{segment}'
        configs[panel_id] = _plot(f'{segment} angle (rad)', series, 'rad')
        angle_ids.append(panel_id)
    torque_series = [
        fl.PlotSeries(value=f'{MPC_TORQUE_COMMAND.name}.data[{TORQUE_COMMAND.index(name)}]',
                      label=name, color=colour, enabled=True, timestamp_method='receiveTime')
        for name, colour in zip(TORQUES, _TORQUE_COLOURS, strict=True)]
    configs['Plot!torques'] = _plot('torque command (N·m)', torque_series, 'N·m')
    solve_path = f'{MPC_DIAGNOSTICS_TOPIC.name}.data[{MPC_DIAGNOSTICS.index("solve_ms")}]'
    configs['Plot!mpc_solve'] = _plot(
        f'MPC solve time (ms); control period {period_ms:g} ms at {rate_hz:g} Hz',
        [fl.PlotSeries(value=solve_path, label='solve_ms', color='#9467bd', enabled=True,
                       timestamp_method='receiveTime')], 'ms')
    configs['Gauge!mpc_solve'] = {**_config(fl.GaugeConfig(
        path=solve_path, min_value=0.0, max_value=period_ms, color_mode='colormap',
        color_map='red-yellow-green', reverse=True)),
        'foxglovePanelTitle': f'solve time vs {period_ms:g} ms period'}
    configs['Indicator!mpc_deadline'] = {**_config(fl.IndicatorConfig(
        path=solve_path, style='background', rules=[
            fl.IndicatorRule(operator='>', raw_value=f'{period_ms:g}', color='#d62728',
                             label='deadline miss')],
        fallback_color='#2ca02c', fallback_label='within the control period')),
        'foxglovePanelTitle': 'MPC deadline'}
    configs['3D!stick_figures'] = {**_config(fl.ThreeDeeConfig(
        follow_tf='world', follow_mode='follow-none',
        camera_state=fl.ThreeDeeCameraState(
            distance=4.0, perspective=True, phi=80.0, theta_offset=0.0,
            target_offset=(0.8, 0.0, 0.9), fovy=45.0, near=0.01, far=500.0),
        topics={t.name: fl.BaseRendererRosMarkerTopicSettings(visible=True)
                for t in (PLANT_MARKERS, MOCAP_MARKERS)},
        layers={'grid': fl.BaseRendererGridLayerSettings(
            visible=True, frame_id='world', size=10.0, divisions=20.0, line_width=1.0,
            color='#248eff40', position=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0))})),
        'foxglovePanelTitle': 'stick figures: model and mocap (world, REP-103)'}
    left = _split([(pid, 1.0) for pid in angle_ids], 'column')
    mpc = _split([('Plot!mpc_solve', 3.0),
                  (_split([('Gauge!mpc_solve', 1.0), ('Indicator!mpc_deadline', 1.0)], 'row'),
                   1.5)], 'column')
    right = _split([('3D!stick_figures', 2.0), ('Plot!torques', 1.5), (mpc, 1.5)], 'column')
    return {
        'configById': configs,
        'globalVariables': {},
        'userNodes': {},
        'playbackConfig': {'speed': 1.0},
        'layout': _split([(left, 1.0), (right, 1.0)], 'row'),
    }


def layout_json(rate_hz: float = LAYOUT_RATE_HZ) -> str:
    """The layout's file text: sorted keys, two-space indent, final newline (stable diffs)."""
    return json.dumps(foxglove_layout(rate_hz), indent=2, sort_keys=True,
                      ensure_ascii=False) + '\n'


def write_foxglove_layout(path: Path | str, rate_hz: float = LAYOUT_RATE_HZ) -> Path:
    """Write ``layout_json(rate_hz)`` to ``path`` (UTF-8); returns the path."""
    out = Path(path)
    out.write_text(layout_json(rate_hz), encoding='utf-8')
    return out


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic a layout reads.

    That is: the message-path prefixes of plots, gauges and indicators, and the topics of the
    3D panels' topic settings.
    """
    found: set[str] = set()

    def topic_of(path: str) -> str:
        return path.split('.', 1)[0]

    for config in layout.get('configById', {}).values():
        for series in config.get('paths', []) or []:
            if series.get('value'):
                found.add(topic_of(series['value']))
        if isinstance(config.get('path'), str):
            found.add(topic_of(config['path']))
        found.update((config.get('topics') or {}).keys())
    return found


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gait_sim.live layout FILE [RATE_HZ]``: (re)write the shipped layout."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) not in (2, 3) or args[0] != 'layout':
        print('usage: python -m gait_sim.live layout FILE [RATE_HZ]', file=sys.stderr)
        return 2
    rate = float(args[2]) if len(args) == 3 else LAYOUT_RATE_HZ
    print(write_foxglove_layout(args[1], rate))
    return 0


if __name__ == '__main__':
    sys.exit(main())
