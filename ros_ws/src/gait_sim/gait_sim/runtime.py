"""The local runtime: every node in one process on a simulated clock (the offline engine).

Semantics (the ROS graph behaves the same way up to scheduling jitter):

* **Clock.** Starts at 0. A timer created at time ``t_c`` with period ``T`` fires at
  ``t_c + k T`` for ``k = 1, 2, ...`` (like an rclpy timer, no call at creation), each tick
  computed as ``round(k T 1e9)`` ns, never by repeated addition. The clock jumps from tick to
  tick; ``now_s`` is that tick (ns / 1e9), so stamps are exact and monotonic.
* **Order.** Timers fire in time order; ties go to the node added first, then to the timer
  created first. After every callback the delivery queue is drained first-in first-out,
  breadth-first: a message goes to the subscriptions that exist when it is published, in
  their creation order, and what those callbacks publish is queued behind it. The whole run is
  deterministic: same nodes, parameters and inputs give the same messages.
* **Messages.** ``publish(record)`` checks the record as ``gait_contract.conversions.
  to_message`` does (errors raise in the publishing callback) and stands for the real ROS 2
  message ``to_message(record)`` (rosbags' Jazzy type store,
  ``gait_record.schemas.ROSBAGS_TYPES``), built when first needed: a subscriber gets
  ``from_message(msg)`` (one record per message, shared by all its subscribers: records are
  immutable), a raw subscriber gets the CDR bytes (``gait_record.schemas.encode_record``,
  identical to ``serialize(msg)``, encoded once per message for all raw subscribers) and the
  publish time in ns (delivery is instantaneous, so this is also the receive time).
* **QoS.** A transient-local publisher keeps its last ``depth`` messages and a subscription
  created later (a late joiner) gets them, oldest first, queued like any delivery. Volatile
  topics give late joiners nothing. Reliability and depth do not matter in one process
  (nothing is lost, nothing waits).
* **Deadlines.** Each callback's compute time is measured with ``time.perf_counter``. A timer
  callback longer than its period is a deadline miss. Every delivery inherits the period of
  the timer whose callback started its chain (directly or through other subscriptions); a
  subscription callback longer than that period is a miss too. Deliveries not started by a
  timer (publishing in a constructor, latched history for a node being added) have no deadline.
* **Sim time (``/clock``).** Once a node creates a publisher on ``/clock``
  (``gait_contract.topics.CLOCK``, the plant), the runtime runs as a ROS graph with
  ``use_sim_time``: time moves only when that node publishes a clock, and at each jump every
  timer due by then fires once, at the new time (as rcl fires a timer that missed periods:
  once, skipping the rest), before the next queued message is delivered. Without a clock
  publisher the runtime's own clock moves from timer to timer as above.
* **Wall time.** ``create_wall_timer`` timers run on a simulated wall clock. With a clock
  publisher, wall time passes only while the graph is idle (no message queued): then the
  earliest wall timer fires, as in a real process where nothing would happen until it. So a
  node that waits for a message that never comes sees its wall-clock deadline pass, in a
  deterministic way; ``idle_limit_s`` of wall time without any progress of the clock ends
  the run (a node that never became ready). Without a clock publisher wall timers are
  ordinary timers on the one clock. A node's ``request_shutdown`` stops the run, as the
  recorder's exit ends ``ros2 launch``.
* **Pacing.** ``paced=True`` sleeps before each tick so that simulated time follows wall time
  times ``rate`` (2.0 = twice real time); a late tick is not skipped, the clock never waits
  for a slow callback to be dropped.
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from gait_contract.topics import CLOCK, Topic
from gait_sim.params import resolve_parameters

__all__ = ['CallbackKey', 'CallbackStats', 'LocalRuntime', 'RuntimeStats']

CallbackKey = tuple[str, str, str | float]
"""``(node name, kind, topic name or timer period in s)``; kind is ``'timer'``,
``'wall_timer'``, ``'subscription'`` or ``'raw_subscription'``."""

LOG_LEVELS: dict[str, int] = {
    'debug': logging.DEBUG, 'info': logging.INFO, 'warn': logging.WARNING,
    'error': logging.ERROR,
}


@dataclass
class CallbackStats:
    """Compute time of one kind of callback: counts and wall seconds."""

    count: int = 0
    total_s: float = 0.0
    max_s: float = 0.0
    deadline_misses: int = 0

    @property
    def mean_s(self) -> float:
        """Mean wall time per call (s); 0 if never called."""
        return self.total_s / self.count if self.count else 0.0


@dataclass(frozen=True)
class RuntimeStats:
    """What a runtime did since it was created (all ``run`` calls together)."""

    sim_time_s: float
    """Simulated time reached (s)."""
    wall_time_s: float
    """Wall time spent inside ``run`` (s)."""
    realtime_factor: float
    """Simulated over wall time of the walk (s/s): above 1 is faster than real time (inf if
    no wall time). With a clock publisher the walk starts at its first ``/clock`` message
    (once every node is ready), so the start-up (``startup_wall_s``) is not in it."""
    startup_wall_s: float = 0.0
    """Wall time inside ``run`` before the first ``/clock`` message (s): the nodes getting
    ready (e.g. the MPC's presolves); 0 without a clock publisher."""
    callbacks: dict[CallbackKey, CallbackStats] = field(default_factory=dict)
    """Per ``(node, kind, topic or period)``."""
    log_counts: dict[tuple[str, str], int] = field(default_factory=dict)
    """Messages logged per ``(node, level)``."""

    def deadline_misses(self, node: str | None = None) -> int:
        """Deadline misses of ``node`` (all nodes if ``None``)."""
        return sum(s.deadline_misses for k, s in self.callbacks.items()
                   if node is None or k[0] == node)


class _Message:
    """One published record and its lazily built message, delivered record and CDR bytes."""

    __slots__ = ('_cdr', '_msg', '_record', 'published', 'stamp_ns', 'topic')

    def __init__(self, topic: Topic, record: Any, stamp_ns: int) -> None:
        self.topic = topic
        self.published = record
        self.stamp_ns = stamp_ns
        self._msg: Any = None
        self._record: Any = None
        self._cdr: bytes | None = None

    def msg(self, rt: LocalRuntime) -> Any:
        if self._msg is None:
            self._msg = rt._to_message(self.published, self.topic.msg_type, rt._types)
        return self._msg

    def record(self, rt: LocalRuntime) -> Any:
        if self._record is None:
            self._record = rt._from_message(self.msg(rt), self.topic.msg_type)
        return self._record

    def cdr(self, rt: LocalRuntime) -> bytes:
        if self._cdr is None:
            self._cdr = rt._encode(self.published, self.topic.msg_type)
        return self._cdr


class _Subscription:
    __slots__ = ('callback', 'key', 'node_index', 'raw', 'stats', 'topic')

    def __init__(self, node_index: int, key: CallbackKey, topic: Topic,
                 callback: Callable[..., None], raw: bool) -> None:
        self.node_index = node_index
        self.key = key
        self.topic = topic
        self.callback = callback
        self.raw = raw
        self.stats: CallbackStats | None = None


class _Timer:
    __slots__ = ('anchor_ns', 'callback', 'k', 'key', 'node_index', 'period_s', 'seq', 'stats',
                 'wall')

    def __init__(self, node_index: int, seq: int, key: CallbackKey, period_s: float,
                 anchor_ns: int, callback: Callable[[], None], wall: bool = False) -> None:
        self.wall = wall
        self.node_index = node_index
        self.seq = seq
        self.key = key
        self.period_s = period_s
        self.anchor_ns = anchor_ns
        self.callback = callback
        self.k = 1
        self.stats: CallbackStats | None = None

    def due_ns(self) -> int:
        return self.anchor_ns + round(self.k * self.period_s * 1e9)

    def skip_to(self, now_ns: int) -> None:
        """Advance ``k`` to the first call after ``now_ns`` (rcl skips missed periods)."""
        while self.due_ns() <= now_ns:
            self.k += 1


class _Publisher:
    """Implements ``gait_contract.node_api.Publisher``."""

    __slots__ = ('_rt', 'history', 'node_index', 'topic')

    def __init__(self, rt: LocalRuntime, node_index: int, topic: Topic) -> None:
        self._rt = rt
        self.node_index = node_index
        self.topic = topic
        self.history: deque[_Message] | None = (
            deque(maxlen=topic.qos.depth) if topic.qos.transient_local else None)

    def publish(self, record: Any) -> None:
        """Check ``record`` for this topic's message type and queue it for every subscriber."""
        rt = self._rt
        topic = self.topic
        if topic.name == CLOCK.name:
            rt._check(record, topic.msg_type)
            if rt._startup is None:
                rt._startup = (rt._wall_s + rt._clock() - rt._run_wall0, rt._now_ns)
            rt._clock_to(round(record.stamp_s * 1e9))
        message = _Message(topic, record, rt._now_ns)
        subs = rt._subs.get(topic.name)
        if subs and any(sub.raw for sub in subs):
            message._cdr = rt._encode(record, topic.msg_type)  # checks the record too
        else:
            rt._check(record, topic.msg_type)
        if self.history is not None:
            self.history.append(message)
        if subs:
            period = rt._chain_period_s
            rt._queue.extend([(sub, message, period) for sub in subs])
        if rt._observers:
            rt._observed.append(message)


class _Context:
    """Implements ``gait_contract.node_api.NodeContext`` for one node of a ``LocalRuntime``."""

    def __init__(self, rt: LocalRuntime, index: int, name: str,
                 parameters: dict[str, Any]) -> None:
        self._rt = rt
        self._index = index
        self._name = name
        self._parameters = parameters
        self._logger = logging.getLogger(f'gait_sim.{name}')

    @property
    def name(self) -> str:
        return self._name

    def create_publisher(self, topic: Topic) -> _Publisher:
        rt = self._rt
        rt._register_type(topic)
        pub = _Publisher(rt, self._index, topic)
        rt._pubs.setdefault(topic.name, []).append(pub)
        if topic.name == CLOCK.name and not rt._clocked:
            rt._use_sim_time()
        return pub

    def create_subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        self._rt._add_subscription(self._index, self._name, topic, callback, raw=False)

    def create_raw_subscription(
        self, topic: Topic, callback: Callable[[bytes, int], None]
    ) -> None:
        self._rt._add_subscription(self._index, self._name, topic, callback, raw=True)

    def create_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        self._timer(period_s, callback, wall=False)

    def create_wall_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        self._timer(period_s, callback, wall=True)

    def _timer(self, period_s: float, callback: Callable[[], None], *, wall: bool) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f'{self._name}: timer period must be > 0 s, got {period_s!r}')
        rt = self._rt
        rt._timer_seq += 1
        wall_heap = wall and rt._clocked
        timer = _Timer(self._index, rt._timer_seq,
                       (self._name, 'wall_timer' if wall else 'timer', float(period_s)),
                       float(period_s), rt._wall_ns if wall_heap else rt._now_ns, callback,
                       wall=wall)
        rt._push(timer)

    def now_s(self) -> float:
        return self._rt.now_s

    def wall_s(self) -> float:
        rt = self._rt
        return (rt._wall_ns if rt._clocked else rt._now_ns) / 1e9

    def subscription_count(self, topic: Topic) -> int:
        rt = self._rt
        if topic.name == CLOCK.name:   # every node of the runtime follows its clock
            return sum(1 for i, _ in enumerate(rt._nodes) if i != self._index)
        return len(rt._subs.get(topic.name, ()))

    def publisher_count(self, topic: Topic) -> int:
        return len(self._rt._pubs.get(topic.name, ()))

    def request_shutdown(self) -> None:
        self._rt._shutdown_requests.add(self._name)
        self._rt.request_stop()   # as the launch file: the recorder's exit ends the run

    def parameter(self, name: str) -> Any:
        try:
            return self._parameters[name]
        except KeyError:
            raise KeyError(f'node {self._name} declares no parameter {name!r} (declared: '
                           f'{", ".join(sorted(self._parameters)) or "none"})') from None

    def log(self, level: str, message: str) -> None:
        if level not in LOG_LEVELS:
            raise ValueError(f'log level {level!r} is not one of {", ".join(LOG_LEVELS)}')
        counts = self._rt._log_counts
        counts[(self._name, level)] = counts.get((self._name, level), 0) + 1
        self._logger.log(LOG_LEVELS[level], '[%s] %s', self._name, message)


def _message_backend() -> tuple[Any, Any, Any, Any, Any]:
    """``check_record, to_message, from_message, ROSBAGS_TYPES, encode_record`` (lazy import)."""
    from gait_contract.conversions import check_record, from_message, to_message
    from gait_record.schemas import ROSBAGS_TYPES, encode_record
    return check_record, to_message, from_message, ROSBAGS_TYPES, encode_record


class LocalRuntime:
    """All nodes in one process on a simulated clock (see the module docstring for semantics).

    Args:
        parameters: per node name, ``{flat_param: value}`` overrides (e.g. from
            ``gait_sim.params.load_parameters``); checked against each node's ``PARAMETERS``
            when the node is added.
        paced: sleep so that simulated time follows wall time.
        rate: pacing speed-up (simulated s per wall s), > 0; only with ``paced``.
        clock: wall clock in s (default ``time.perf_counter``); replaceable for tests.
        sleep: sleep function in s (default ``time.sleep``); replaceable for tests.
        idle_limit_s: with a clock publisher, wall time (simulated, idle) without any clock
            progress after which ``run`` gives up (a node that never became ready).

    Example::

        rt = LocalRuntime(parameters=load_parameters('gait.yaml'))
        for cls in graph_node_classes():
            rt.add_node(cls)
        try:
            stats = rt.run(5.0)
        finally:
            rt.close()
    """

    def __init__(
        self,
        *,
        parameters: Mapping[str, Mapping[str, Any]] | None = None,
        paced: bool = False,
        rate: float = 1.0,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        idle_limit_s: float = 60.0,
    ) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f'pacing rate must be > 0, got {rate!r}')
        self._overrides = {k: dict(v) for k, v in (parameters or {}).items()}
        self._paced = paced
        self._rate = float(rate)
        self._clock = clock
        self._sleep = sleep
        (self._check, self._to_message, self._from_message, self._types,
         self._encode) = _message_backend()
        self._now_ns = 0
        self._nodes: list[tuple[str, Any]] = []
        self._pubs: dict[str, list[_Publisher]] = {}
        self._subs: dict[str, list[_Subscription]] = {}
        self._types_by_topic: dict[str, str] = {}
        self._heap: list[tuple[int, int, int, _Timer]] = []
        self._timer_seq = 0
        self._queue: deque[tuple[_Subscription, _Message, float | None]] = deque()
        self._chain_period_s: float | None = None
        self._stats: dict[CallbackKey, CallbackStats] = {}
        self._log_counts: dict[tuple[str, str], int] = {}
        self._observers: list[tuple[Callable[[Topic, Any, int], None],
                                    frozenset[str] | None]] = []
        self._observed: list[_Message] = []
        self._wall_s = 0.0
        self._run_wall0 = 0.0
        self._startup: tuple[float, int] | None = None
        """(wall time inside ``run`` before the first ``/clock`` message (s), sim time then
        (ns))."""
        self._stop = False
        self._closed = False
        self._clocked = False
        self._pending_clock_ns: int | None = None
        self._timers_due = False
        self._wall_ns = 0
        self._wall_heap: list[tuple[int, int, int, _Timer]] = []
        self._until_ns = 0
        self._idle_limit_ns = round(idle_limit_s * 1e9)
        self._shutdown_requests: set[str] = set()
        self._pace: tuple[float, int] = (0.0, 0)
        self._progress: Callable[[float], None] | None = None
        self._last_progress = 0.0

    # -- public API -------------------------------------------------------------------------

    @property
    def now_s(self) -> float:
        """Simulated time (s)."""
        return self._now_ns / 1e9

    @property
    def now_ns(self) -> int:
        """Simulated time (ns)."""
        return self._now_ns

    @property
    def nodes(self) -> dict[str, Any]:
        """The nodes added so far, by name, in add order."""
        return dict(self._nodes)

    @property
    def sim_time(self) -> bool:
        """True once a node publishes ``/clock`` (time then follows it)."""
        return self._clocked

    @property
    def shutdown_requests(self) -> frozenset[str]:
        """Names of the nodes that called ``request_shutdown`` (their work is done)."""
        return frozenset(self._shutdown_requests)

    @property
    def stop_requested(self) -> bool:
        """True once ``request_stop`` was called (it stays set)."""
        return self._stop

    def add_node(
        self,
        node_cls: type,
        name: str | None = None,
        parameters: Mapping[str, Any] | None = None,
    ) -> Any:
        """Construct ``node_cls(ctx)`` and return the node.

        Parameters are ``node_cls.PARAMETERS`` defaults, then the runtime's ``parameters``
        for this node name, then ``parameters`` given here. Messages the constructor publishes
        and latched history it subscribes to are delivered before this returns.

        Raises:
            ValueError: a node of that name exists, or the runtime is closed.
            ConfigError: an override names an undeclared parameter or has the wrong type.
        """
        if self._closed:
            raise ValueError('runtime is closed')
        node_name = str(name or node_cls.NAME)
        if any(n == node_name for n, _ in self._nodes):
            raise ValueError(f'a node named {node_name!r} was already added')
        values = resolve_parameters(node_name, dict(node_cls.PARAMETERS),
                                    self._overrides.get(node_name, {}), parameters or {})
        index = len(self._nodes)
        ctx = _Context(self, index, node_name, values)
        try:
            node = node_cls(ctx)
        except BaseException:
            self._forget(index)
            raise
        self._nodes.append((node_name, node))
        self._notify()
        self._chain_period_s = None
        self._drain()
        return node

    def observe(self, callback: Callable[[Topic, Any, int], None],
                topics: Collection[str] | None = None) -> None:
        """Call ``callback(topic, ros_message, publish_ns)`` for every message published.

        For tools and tests: sees the real message objects, in publish order, right after the
        publishing callback returns and before any subscriber gets them; its time is not
        counted in any callback's statistics. ``topics`` (names) limits it to those topics,
        and only their messages are built for it (building every message for an observer of
        one topic took 7 % of a double-support walk's wall time).
        """
        self._observers.append((callback, None if topics is None else frozenset(topics)))

    def run(
        self, until_s: float, *, progress: Callable[[float], None] | None = None
    ) -> RuntimeStats:
        """Advance the clock to ``until_s`` (inclusive), firing timers; returns the stats.

        Returns early, after the current callback, once ``request_stop`` was called; messages
        still queued then stay queued (a later ``run`` would deliver them first, but
        ``request_stop`` is sticky). ``progress(now_s)`` is called at most every 50 ms of wall
        time and once at the end. May be called again to continue.
        """
        if self._closed:
            raise ValueError('runtime is closed')
        if not math.isfinite(until_s):
            raise ValueError(f'until_s must be finite, got {until_s!r}')
        until_ns = round(until_s * 1e9)
        clock = self._clock
        wall0 = clock()
        self._run_wall0 = wall0
        sim0 = self._now_ns
        self._until_ns = until_ns
        self._pace = (wall0, sim0)
        self._progress = progress
        self._last_progress = wall0
        if self._clocked:
            self._run_clocked()
        else:
            self._run_timers(until_ns)
        self._chain_period_s = None
        if not self._stop and not self._clocked:
            self._now_ns = max(self._now_ns, until_ns)
        self._wall_s += clock() - wall0
        if progress is not None:
            progress(self.now_s)
        return self.stats()

    def _report_progress(self) -> None:
        if self._progress is not None:
            now = self._clock()
            if now - self._last_progress >= 0.05:
                self._last_progress = now
                self._progress(self.now_s)

    def _run_timers(self, until_ns: int) -> None:
        """Without a clock publisher: the clock moves from timer to timer."""
        self._drain()
        heap = self._heap
        while heap and not self._stop:
            due_ns, _, _, timer = heap[0]
            if due_ns > until_ns:
                break
            heapq.heappop(heap)
            self._pace_to(due_ns)
            self._now_ns = due_ns
            timer.k += 1
            self._push(timer)
            self._fire(timer)
            self._drain()
            self._report_progress()

    def _run_clocked(self) -> None:
        """With a clock publisher: messages, clock jumps, and wall timers when idle."""
        progress_wall = self._wall_ns
        progress_sim = self._now_ns
        while not self._stop:
            self._drain()
            if self._stop or self._pending_clock_ns is not None:
                break   # stopped, or the clock would pass until_ns
            if self._now_ns >= self._until_ns and not self._queue:
                break
            if not self._wall_heap:
                break
            if self._now_ns != progress_sim:
                progress_sim, progress_wall = self._now_ns, self._wall_ns
            elif self._wall_ns - progress_wall >= self._idle_limit_ns:
                logging.getLogger('gait_sim.runtime').warning(
                    'no progress of the clock for %.0f s of wall time at t = %.3f s '
                    '(a node not ready?); stopping', self._idle_limit_ns / 1e9, self.now_s)
                break
            due_ns, _, _, timer = heapq.heappop(self._wall_heap)
            self._wall_ns = due_ns
            timer.k += 1
            self._push(timer)
            self._fire(timer)

    def _pace_to(self, sim_ns: int) -> None:
        if self._paced:
            wall0, sim0 = self._pace
            delay = wall0 + (sim_ns - sim0) / 1e9 / self._rate - self._clock()
            if delay > 0:
                self._sleep(delay)

    def _fire(self, timer: _Timer) -> None:
        self._chain_period_s = timer.period_s
        self._call(timer, timer.period_s, timer.callback)
        self._chain_period_s = None

    def _clock_to(self, target_ns: int) -> None:
        """A ``/clock`` message: time jumps now, the timers it makes due fire later.

        What the publisher sends next is stamped with the new time; the due timers fire
        after the publishing callback (``_apply_clock``).
        """
        if target_ns <= self._now_ns:
            return
        if target_ns > self._until_ns:
            self._pending_clock_ns = target_ns   # past this run: applied by the next one
            return
        self._now_ns = target_ns
        self._timers_due = True

    def _apply_clock(self) -> bool:
        """Fire the timers a clock jump made due (once each, at the new time).

        Returns False while a jump past ``until`` is pending (the run stops there).
        """
        pending = self._pending_clock_ns
        if pending is not None:
            if pending > self._until_ns:
                return False
            self._pending_clock_ns = None
            self._clock_to(pending)
        if not self._timers_due:
            return True
        self._timers_due = False
        now = self._now_ns
        self._pace_to(now)
        heap = self._heap
        fired = []
        while heap and heap[0][0] <= now:
            fired.append(heapq.heappop(heap)[3])
        for timer in fired:
            timer.skip_to(now)
            self._push(timer)
        for timer in fired:
            self._fire(timer)
        self._report_progress()
        return True

    def stats(self) -> RuntimeStats:
        """A snapshot of the statistics so far."""
        sim = self.now_s
        wall = self._wall_s
        startup, sim0 = self._startup if self._startup is not None else (0.0, 0)
        walk_wall = wall - startup
        return RuntimeStats(
            sim_time_s=sim, wall_time_s=wall, startup_wall_s=startup,
            realtime_factor=(sim - sim0 / 1e9) / walk_wall if walk_wall > 0 else math.inf,
            callbacks={k: CallbackStats(s.count, s.total_s, s.max_s, s.deadline_misses)
                       for k, s in self._stats.items()},
            log_counts=dict(self._log_counts))

    def end_run(self) -> None:
        """End the current ``run`` now, once the messages in flight are delivered.

        For a walk that ended before ``until_s`` (it fell); safe from a callback.
        """
        self._until_ns = min(self._until_ns, self._now_ns)

    def request_stop(self) -> None:
        """Make ``run`` return after the current callback; safe from a signal handler."""
        self._stop = True

    def close(self) -> None:
        """``close()`` every node, last added first; idempotent. The runtime cannot run again."""
        if self._closed:
            return
        self._closed = True
        errors: list[BaseException] = []
        for _, node in reversed(self._nodes):
            close = getattr(node, 'close', None)
            if close is not None:
                try:
                    close()
                except Exception as err:  # close the others, then raise the first
                    errors.append(err)
        self._heap.clear()
        self._wall_heap.clear()
        self._queue.clear()
        if errors:
            raise errors[0]

    def __enter__(self) -> LocalRuntime:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals --------------------------------------------------------------------------

    def _push(self, timer: _Timer) -> None:
        heap = self._wall_heap if timer.wall and self._clocked else self._heap
        heapq.heappush(heap, (timer.due_ns(), timer.node_index, timer.seq, timer))

    def _use_sim_time(self) -> None:
        """A clock publisher exists: wall timers move to their own (idle) clock."""
        self._clocked = True
        walls = [e[3] for e in self._heap if e[3].wall]
        self._heap = [e for e in self._heap if not e[3].wall]
        heapq.heapify(self._heap)
        for timer in walls:   # re-anchored on the wall clock, from now
            timer.anchor_ns, timer.k = self._wall_ns, 1
            self._push(timer)

    def _register_type(self, topic: Topic) -> None:
        known = self._types_by_topic.setdefault(topic.name, topic.msg_type)
        if known != topic.msg_type:
            raise ValueError(f'topic {topic.name} carries {known}, not {topic.msg_type}')

    def _add_subscription(self, index: int, name: str, topic: Topic,
                          callback: Callable[..., None], *, raw: bool) -> None:
        self._register_type(topic)
        kind = 'raw_subscription' if raw else 'subscription'
        sub = _Subscription(index, (name, kind, topic.name), topic, callback, raw)
        self._subs.setdefault(topic.name, []).append(sub)
        if topic.qos.transient_local:  # late joiner: the publishers' kept history
            for pub in self._pubs.get(topic.name, ()):
                for message in pub.history or ():
                    self._queue.append((sub, message, self._chain_period_s))

    def _forget(self, index: int) -> None:
        """Drop what a node whose constructor failed had registered."""
        for table in (self._pubs, self._subs):
            for key, items in table.items():
                table[key] = [i for i in items if i.node_index != index]
        self._heap = [e for e in self._heap if e[3].node_index != index]
        heapq.heapify(self._heap)
        self._wall_heap = [e for e in self._wall_heap if e[3].node_index != index]
        heapq.heapify(self._wall_heap)
        self._queue = deque(e for e in self._queue if e[0].node_index != index)

    def _call(self, owner: _Timer | _Subscription, period_s: float | None,
              fn: Callable[..., None], *args: Any) -> None:
        clock = self._clock
        t0 = clock()
        fn(*args)
        dt = clock() - t0
        stats = owner.stats
        if stats is None:  # first call: the statistics of its key (timers may share one)
            stats = owner.stats = self._stats.setdefault(owner.key, CallbackStats())
        stats.count += 1
        stats.total_s += dt
        if dt > stats.max_s:
            stats.max_s = dt
        if period_s is not None and dt > period_s:
            stats.deadline_misses += 1
        if self._observed:
            self._notify()

    def _notify(self) -> None:
        observed, self._observed = self._observed, []
        for message in observed:
            name = message.topic.name
            for observer, topics in self._observers:
                if topics is None or name in topics:
                    observer(message.topic, message.msg(self), message.stamp_ns)

    def _drain(self) -> None:
        queue = self._queue
        call = self._call
        while not self._stop:
            if (self._timers_due or self._pending_clock_ns is not None) and (
                    not self._apply_clock()):
                return
            if not queue:
                return
            sub, message, period_s = queue.popleft()
            previous = self._chain_period_s
            self._chain_period_s = period_s
            if sub.raw:
                call(sub, period_s, sub.callback, message.cdr(self), message.stamp_ns)
            else:
                call(sub, period_s, sub.callback, message.record(self))
            self._chain_period_s = previous
