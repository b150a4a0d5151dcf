"""The local runtime: clock, ordering, delivery, QoS, deadlines, stop, parameters, messages."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from gait_contract.conversions import to_message
from gait_contract.errors import ConfigError
from gait_contract.layouts import ArrayLayout
from gait_contract.records import JointStateRecord, MultiArrayRecord
from gait_contract.topics import (
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    RELIABLE,
    QosProfile,
    Topic,
)
from gait_record.schemas import ROSBAGS_TYPES, deserialize, serialize, typestore
from gait_sim.runtime import LocalRuntime

PING = Topic('/test/ping', FLOAT64_MULTI_ARRAY, RELIABLE, 'ping', 'test')
PONG = Topic('/test/pong', FLOAT64_MULTI_ARRAY, RELIABLE, 'pong', 'test')
PLAN = Topic('/test/plan', FLOAT64_MULTI_ARRAY, QosProfile(depth=3, transient_local=True),
             'latcher', 'test')
STATE = Topic('/test/state', JOINT_STATE, RELIABLE, 'ping', 'test')
ONE = ArrayLayout(('k', 't'))


def rec(*values: float) -> MultiArrayRecord:
    return MultiArrayRecord.flat(ArrayLayout(tuple(f'v{i}' for i in range(len(values)))),
                                 values)


class Ping:
    NAME = 'ping'
    PARAMETERS = {'period': 0.1, 'label': 'p', 'count': 3, 'enabled': True}

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self.k = 0
        self.pongs: list[tuple[float, float, float]] = []
        self.pub = ctx.create_publisher(PING)
        self.state = ctx.create_publisher(STATE)
        ctx.create_subscription(PONG, self.on_pong)
        ctx.create_timer(ctx.parameter('period'), self.tick)
        self.closed = 0

    def tick(self) -> None:
        self.k += 1
        self.pub.publish(MultiArrayRecord.flat(ONE, [self.k, self.ctx.now_s()]))
        self.state.publish(JointStateRecord(self.ctx.now_s(), ('a',), [float(self.k)]))

    def on_pong(self, record: MultiArrayRecord) -> None:
        self.pongs.append((self.ctx.now_s(), *record.data))

    def close(self) -> None:
        self.closed += 1


class Pong:
    NAME = 'pong'
    PARAMETERS = {'gain': 1.0}

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self.pub = ctx.create_publisher(PONG)
        ctx.create_subscription(PING, self.on_ping)

    def on_ping(self, record: MultiArrayRecord) -> None:
        k, t = record.data
        self.pub.publish(MultiArrayRecord.flat(ONE, [k * self.ctx.parameter('gain'), t]))

    def close(self) -> None:
        pass


class Listener:
    """Subscribes to ``TOPICS`` in its constructor and keeps what it gets."""

    NAME = 'listener'
    PARAMETERS: dict[str, Any] = {}
    TOPICS: tuple[Topic, ...] = (PING, PLAN)

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self.got: list[tuple[str, float, tuple[float, ...]]] = []
        for topic in self.TOPICS:
            ctx.create_subscription(topic, lambda r, n=topic.name: self.got.append(
                (n, ctx.now_s(), tuple(r.data))))

    def close(self) -> None:
        pass


class Latcher:
    """Publishes plan 0 in its constructor, then one more plan per 0.1 s tick."""

    NAME = 'latcher'
    PARAMETERS: dict[str, Any] = {}

    def __init__(self, ctx: Any) -> None:
        self.pub = ctx.create_publisher(PLAN)
        self.pub.publish(rec(0.0))
        self.n = 0
        ctx.create_timer(0.1, self.tick)

    def tick(self) -> None:
        self.n += 1
        self.pub.publish(rec(float(self.n)))

    def close(self) -> None:
        pass


def test_ping_pong_round_trip_in_the_same_tick() -> None:
    rt = LocalRuntime()
    ping = rt.add_node(Ping)
    rt.add_node(Pong, parameters={'gain': 2.0})
    stats = rt.run(1.0)
    # 10 ticks at 0.1 s; every pong arrives within the tick that sent the ping (same stamp).
    assert ping.k == 10
    assert [p[1] for p in ping.pongs] == [2.0 * k for k in range(1, 11)]
    assert [p[0] for p in ping.pongs] == [p[2] for p in ping.pongs]
    assert [p[0] for p in ping.pongs] == [k / 10 for k in range(1, 11)]  # exact: ns / 1e9
    assert stats.sim_time_s == 1.0
    assert stats.callbacks[('ping', 'timer', 0.1)].count == 10
    assert stats.callbacks[('pong', 'subscription', PING.name)].count == 10
    assert stats.callbacks[('ping', 'subscription', PONG.name)].count == 10
    assert stats.deadline_misses() == 0


def test_ticks_are_exact_multiples_without_drift() -> None:
    rt = LocalRuntime()
    seen: list[int] = []

    class Capture:
        NAME = 'capture'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_timer(1 / 120, lambda: seen.append(rt.now_ns))

        def close(self) -> None:
            pass

    rt.add_node(Capture)
    rt.run(10.0)
    # 1200 ticks in 10 s, tick k at round(k/120 s) in ns (repeated addition drifts off this).
    assert len(seen) == 1200
    assert seen == [round(k * (1 / 120) * 1e9) for k in range(1, 1201)]
    assert seen[-1] == 10_000_000_000


def test_timer_ties_go_to_node_order_then_creation_order() -> None:
    order: list[tuple[int, str]] = []
    rt = LocalRuntime()

    def node(name: str, periods: tuple[float, ...]) -> type:
        class N:
            NAME = name
            PARAMETERS: dict[str, Any] = {}

            def __init__(self, ctx: Any) -> None:
                for i, p in enumerate(periods):
                    ctx.create_timer(p, lambda i=i: order.append((rt.now_ns, f'{name}{i}')))

            def close(self) -> None:
                pass
        return N

    rt.add_node(node('a', (0.02, 0.01)))
    rt.add_node(node('b', (0.01,)))
    rt.run(0.04)
    ms = 1_000_000
    assert order == [
        (10 * ms, 'a1'), (10 * ms, 'b0'),
        (20 * ms, 'a0'), (20 * ms, 'a1'), (20 * ms, 'b0'),
        (30 * ms, 'a1'), (30 * ms, 'b0'),
        (40 * ms, 'a0'), (40 * ms, 'a1'), (40 * ms, 'b0'),
    ]


def test_chained_deliveries_are_fifo_breadth_first() -> None:
    log: list[str] = []
    a_topic = Topic('/test/a', FLOAT64_MULTI_ARRAY, RELIABLE, 'src', 'test')
    b_topic = Topic('/test/b', FLOAT64_MULTI_ARRAY, RELIABLE, 'relay', 'test')

    class Src:
        NAME = 'src'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            pub = ctx.create_publisher(a_topic)
            ctx.create_timer(1.0, lambda: (pub.publish(rec(1.0)), pub.publish(rec(2.0))))

        def close(self) -> None:
            pass

    class Relay:
        NAME = 'relay'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            pub = ctx.create_publisher(b_topic)

            def on_a(r: MultiArrayRecord) -> None:
                log.append(f'relay a{r.data[0]:.0f}')
                pub.publish(rec(10 * r.data[0]))
            ctx.create_subscription(a_topic, on_a)

        def close(self) -> None:
            pass

    class Sink:
        NAME = 'sink'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_subscription(a_topic, lambda r: log.append(f'sink a{r.data[0]:.0f}'))
            ctx.create_subscription(b_topic, lambda r: log.append(f'sink b{r.data[0]:.0f}'))

        def close(self) -> None:
            pass

    rt = LocalRuntime()
    for cls in (Src, Relay, Sink):
        rt.add_node(cls)
    rt.run(1.0)
    assert log == ['relay a1', 'sink a1', 'relay a2', 'sink a2', 'sink b10', 'sink b20']


def test_late_joiner_gets_the_latched_history_and_volatile_nothing() -> None:
    rt = LocalRuntime()
    rt.add_node(Latcher)
    rt.add_node(Ping)                      # publishes PING (volatile) at every 0.1 s tick
    rt.run(0.5)                            # plans 1..5 published after plan 0
    late = rt.add_node(Listener)           # late: joins at t = 0.5 s
    # depth 3: the last three plans, oldest first, delivered while the node is added; no PING.
    assert late.got == [(PLAN.name, 0.5, (3.0,)), (PLAN.name, 0.5, (4.0,)),
                        (PLAN.name, 0.5, (5.0,))]
    rt.run(0.6)
    assert late.got[3:] == [(PLAN.name, 0.6, (6.0,)), (PING.name, 0.6, (6.0, 0.6))]


def test_subscriber_present_from_the_start_gets_each_latched_message_once() -> None:
    rt = LocalRuntime()
    early = rt.add_node(Listener)
    rt.add_node(Latcher)       # plan 0 is published in the constructor, after Listener exists
    rt.run(0.2)
    assert [g[2] for g in early.got] == [(0.0,), (1.0,), (2.0,)]


def test_constructor_publication_is_lost_on_a_volatile_topic() -> None:
    class EarlyPing:
        NAME = 'early'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_publisher(PING).publish(rec(1.0, 2.0))

        def close(self) -> None:
            pass

    rt = LocalRuntime()
    rt.add_node(EarlyPing)
    listener = rt.add_node(Listener)
    assert listener.got == []


class FakeClock:
    """A wall clock that only advances when told to (no real timing in tests)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.t += dt


def test_deadline_misses_for_slow_timer_and_for_slow_subscriber_in_its_chain() -> None:
    clock = FakeClock()
    durations = itertools.cycle([0.005, 0.015])   # every second tick overruns 10 ms

    class Slow:
        NAME = 'slow'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            pub = ctx.create_publisher(PING)

            def tick() -> None:
                clock.t += next(durations)
                pub.publish(rec(1.0, 2.0))
            ctx.create_timer(0.01, tick)

        def close(self) -> None:
            pass

    class SlowSub:
        NAME = 'slowsub'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            def on_ping(_: MultiArrayRecord) -> None:
                clock.t += 0.02                      # longer than the 10 ms chain period
            ctx.create_subscription(PING, on_ping)
            ctx.create_timer(0.05, lambda: None)    # instant timer, never late

        def close(self) -> None:
            pass

    rt = LocalRuntime(clock=clock)
    rt.add_node(Slow)
    rt.add_node(SlowSub)
    stats = rt.run(0.1)
    timer = stats.callbacks[('slow', 'timer', 0.01)]
    sub = stats.callbacks[('slowsub', 'subscription', PING.name)]
    assert (timer.count, timer.deadline_misses) == (10, 5)
    assert timer.max_s == pytest.approx(0.015)
    assert timer.total_s == pytest.approx(0.1)
    assert (sub.count, sub.deadline_misses) == (10, 10)
    assert stats.callbacks[('slowsub', 'timer', 0.05)].deadline_misses == 0
    assert stats.deadline_misses('slow') == 5
    assert stats.deadline_misses() == 15
    assert stats.wall_time_s == pytest.approx(0.3)
    assert stats.realtime_factor == pytest.approx(0.1 / 0.3)


def test_paced_mode_sleeps_so_sim_time_follows_wall_time() -> None:
    clock = FakeClock()
    rt = LocalRuntime(paced=True, rate=2.0, clock=clock, sleep=clock.sleep)
    rt.add_node(Ping)
    stats = rt.run(1.0)
    # 10 ticks of 0.1 s at twice real time: sleeps of 0.05 s, 0.5 s of wall time in total.
    assert clock.slept == pytest.approx([0.05] * 10)
    assert stats.wall_time_s == pytest.approx(0.5)
    assert stats.realtime_factor == pytest.approx(2.0)
    with pytest.raises(ValueError, match='rate'):
        LocalRuntime(paced=True, rate=0.0)


def test_request_stop_returns_after_the_current_callback() -> None:
    rt = LocalRuntime()
    ping = rt.add_node(Ping)
    calls: list[float] = []

    class Stopper:
        NAME = 'stopper'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            def on_ping(r: MultiArrayRecord) -> None:
                calls.append(r.data[0])
                if r.data[0] == 3:
                    rt.request_stop()          # what a SIGINT handler does
            ctx.create_subscription(PING, on_ping)

        def close(self) -> None:
            pass

    rt.add_node(Stopper)
    stats = rt.run(10.0)
    assert calls == [1.0, 2.0, 3.0]
    assert ping.k == 3
    assert stats.sim_time_s == pytest.approx(0.3)
    assert rt.stop_requested
    assert rt.run(20.0).sim_time_s == pytest.approx(0.3)   # sticky


def test_run_continues_where_it_stopped_and_progress_is_reported() -> None:
    rt = LocalRuntime()
    ping = rt.add_node(Ping)
    rt.run(0.25)
    assert (ping.k, rt.now_s) == (2, 0.25)
    seen: list[float] = []
    rt.run(0.5, progress=seen.append)
    assert ping.k == 5
    assert seen[-1] == 0.5


def test_close_runs_in_reverse_order_once() -> None:
    closed: list[str] = []

    def node(name: str) -> type:
        class N:
            NAME = name
            PARAMETERS: dict[str, Any] = {}

            def __init__(self, ctx: Any) -> None:
                pass

            def close(self) -> None:
                closed.append(name)
        return N

    with LocalRuntime() as rt:
        for name in 'abc':
            rt.add_node(node(name))
    rt.close()
    assert closed == ['c', 'b', 'a']
    with pytest.raises(ValueError, match='closed'):
        rt.run(1.0)


def test_parameters_defaults_runtime_overrides_and_add_node_overrides() -> None:
    rt = LocalRuntime(parameters={'ping': {'period': 0.25, 'label': 'x'}})
    ping = rt.add_node(Ping, parameters={'label': 'y'})
    ctx = ping.ctx
    assert (ctx.parameter('period'), ctx.parameter('label')) == (0.25, 'y')
    assert (ctx.parameter('count'), ctx.parameter('enabled')) == (3, True)
    rt.run(1.0)
    assert ping.k == 4
    with pytest.raises(KeyError, match='no parameter'):
        ctx.parameter('nope')


def test_parameter_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r'ping\.nope'):
        LocalRuntime(parameters={'ping': {'nope': 1}}).add_node(Ping)
    with pytest.raises(ConfigError, match=r'ping\.period=1.*integer for a double'):
        LocalRuntime().add_node(Ping, parameters={'period': 1})
    with pytest.raises(ConfigError, match=r'ping\.count'):
        LocalRuntime().add_node(Ping, parameters={'count': True})   # bool is not an int in ROS


def test_a_failed_constructor_leaves_nothing_behind_and_names_are_unique() -> None:
    class Broken:
        NAME = 'broken'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_subscription(PING, lambda r: None)
            ctx.create_timer(0.1, lambda: None)
            raise RuntimeError('boom')

    rt = LocalRuntime()
    with pytest.raises(RuntimeError, match='boom'):
        rt.add_node(Broken)
    rt.add_node(Ping)
    stats = rt.run(0.3)
    assert [k[0] for k in stats.callbacks] == ['ping']
    with pytest.raises(ValueError, match='already'):
        rt.add_node(Ping)
    assert list(rt.nodes) == ['ping']


def test_messages_are_real_rosbags_messages_and_raw_subscribers_get_their_cdr() -> None:
    rt = LocalRuntime()
    seen: list[tuple[str, Any, int]] = []
    raw: list[tuple[bytes, int]] = []
    rt.observe(lambda topic, msg, ns: seen.append((topic.name, msg, ns)))

    class Raw:
        NAME = 'raw'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_raw_subscription(STATE, lambda data, ns: raw.append((data, ns)))

        def close(self) -> None:
            pass

    rt.add_node(Raw)
    rt.add_node(Ping)
    rt.run(0.2)
    states = [(m, ns) for name, m, ns in seen if name == STATE.name]
    assert len(states) == len(raw) == 2
    js_cls = typestore.types[JOINT_STATE]
    for (msg, ns), (data, raw_ns) in zip(states, raw, strict=True):
        assert type(msg) is js_cls
        assert isinstance(data, bytes)
        assert data == serialize(msg, JOINT_STATE)
        back = deserialize(data, JOINT_STATE)
        assert np.array_equal(back.position, msg.position)
        assert raw_ns == ns == back.header.stamp.sec * 10**9 + back.header.stamp.nanosec
    assert [ns for _, ns in raw] == [100_000_000, 200_000_000]
    assert all(type(m) is typestore.types[FLOAT64_MULTI_ARRAY]
               for name, m, _ in seen if name == PING.name)


def test_an_observer_of_some_topics_sees_those_only_and_builds_no_other_message() -> None:
    rt = LocalRuntime()
    every: list[str] = []
    states: list[str] = []
    built: list[str] = []
    rt.add_node(Ping)
    real = rt._to_message

    def counting(record: Any, msg_type: str, types: Any) -> Any:
        built.append(msg_type)
        return real(record, msg_type, types)

    rt._to_message = counting
    rt.observe(lambda topic, msg, ns: states.append(topic.name), topics=(STATE.name,))
    rt.run(0.2)
    assert states == [STATE.name, STATE.name]
    assert set(built) == {JOINT_STATE}       # the pings (no subscriber) were never built
    rt.observe(lambda topic, msg, ns: every.append(topic.name))
    rt.run(0.4)
    assert {PING.name, STATE.name} <= set(every) and states.count(STATE.name) == 4


def test_one_encoding_per_message_for_all_raw_subscribers_and_bad_records_raise() -> None:
    got: list[tuple[str, bytes]] = []

    class TwoRaw:
        NAME = 'tworaw'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            for tag in ('a', 'b'):
                ctx.create_raw_subscription(
                    STATE, lambda data, ns, tag=tag: got.append((tag, data)))

    rt = LocalRuntime()
    rt.add_node(TwoRaw)
    ping = rt.add_node(Ping)
    rt.run(0.1)
    (ta, a), (tb, b) = got
    assert (ta, tb) == ('a', 'b') and a is b  # encoded once, shared
    record = JointStateRecord(0.1, ('a',), [1.0])
    assert a == serialize(to_message(record, JOINT_STATE, ROSBAGS_TYPES), JOINT_STATE)
    with pytest.raises(TypeError, match='JointStateRecord'):
        ping.state.publish(rec(1.0))  # raises in the publishing callback, queues nothing
    with pytest.raises(ValueError, match='not finite'):
        ping.state.publish(JointStateRecord(float('nan'), ('a',), [1.0]))
    rt.run(0.1)
    assert len(got) == 2


def test_same_inputs_give_byte_identical_messages() -> None:
    def run_once() -> list[tuple[str, int, bytes]]:
        rt = LocalRuntime()
        out: list[tuple[str, int, bytes]] = []
        rt.observe(lambda t, m, ns: out.append((t.name, ns, serialize(m, t.msg_type))))
        rt.add_node(Latcher)
        rt.add_node(Ping)
        rt.add_node(Pong)
        rt.run(2.0)
        rt.close()
        return out

    first, second = run_once(), run_once()
    assert len(first) == 1 + 20 * 4
    assert first == second


def test_mismatched_type_on_a_topic_and_bad_timer_are_errors() -> None:
    wrong = Topic(PING.name, JOINT_STATE, RELIABLE, 'x', 'test')

    class Bad:
        NAME = 'bad'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_subscription(wrong, lambda r: None)

    rt = LocalRuntime()
    rt.add_node(Ping)
    with pytest.raises(ValueError, match='carries'):
        rt.add_node(Bad)

    class BadTimer:
        NAME = 'badtimer'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.create_timer(0.0, lambda: None)

    with pytest.raises(ValueError, match='period'):
        LocalRuntime().add_node(BadTimer)


def test_log_counts_and_unknown_level() -> None:
    class Logger:
        NAME = 'logger'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            ctx.log('warn', 'bad input, holding the last plan')
            ctx.log('warn', 'again')
            self.ctx = ctx

        def close(self) -> None:
            pass

    rt = LocalRuntime()
    node = rt.add_node(Logger)
    assert rt.stats().log_counts == {('logger', 'warn'): 2}
    with pytest.raises(ValueError, match='level'):
        node.ctx.log('fatal', 'x')



def test_observers_see_messages_in_publish_order_untimed() -> None:
    clock = FakeClock()
    rt = LocalRuntime(clock=clock)
    events: list[str] = []

    def observer(topic: Topic, msg: Any, ns: int) -> None:
        clock.t += 1.0                              # a slow tool must not make a deadline miss
        events.append(f'observe {topic.name} {ns}')

    rt.observe(observer)
    rt.add_node(Ping)
    listener = rt.add_node(Listener)
    listener.ctx.create_subscription(STATE, lambda r: events.append('deliver state'))
    rt.run(0.1)
    assert events == [f'observe {PING.name} 100000000', f'observe {STATE.name} 100000000',
                      'deliver state']
    assert len(listener.got) == 1
    stats = rt.stats()
    assert stats.callbacks[('ping', 'timer', 0.1)].total_s == 0.0
    assert stats.deadline_misses() == 0


def test_real_playback_step_plans_reach_a_late_joiner() -> None:
    playback_node = pytest.importorskip('gait_mocap.playback_node')
    from gait_contract.records import StepPlan
    from gait_contract.topics import STEP_PLAN

    rt = LocalRuntime()
    playback = rt.add_node(playback_node.PlaybackNode)     # publishes its plans at t = 0
    rt.run(0.3)

    class LatePlans(Listener):
        NAME = 'late'
        TOPICS = (STEP_PLAN,)

    late = rt.add_node(LatePlans)
    plans = [StepPlan.from_array(data) for _, _, data in late.got]
    assert len(plans) == len(playback.plans) >= 1
    for got, sent in zip(plans, playback.plans, strict=True):
        assert np.array_equal(got.to_array(), sent.to_array())
    rt.close()


def test_the_real_time_factor_counts_from_the_first_clock_tick() -> None:
    """Getting ready (e.g. the MPC's presolves) is start-up, not walk: reported apart."""
    from gait_contract.records import ClockRecord
    from gait_contract.topics import CLOCK

    clock = FakeClock()

    class Driver:
        NAME = 'driver'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            self.pub = ctx.create_publisher(CLOCK)
            self.t: float | None = None
            ctx.create_wall_timer(0.01, self.tick)

        def tick(self) -> None:
            if self.t is None:
                clock.t += 0.5                  # half a second of wall time to get ready
                self.t = 0.0
            else:
                clock.t += 0.002                # then 2 ms of wall time per 10 ms tick
                self.t += 0.01
            self.pub.publish(ClockRecord(round(self.t, 9)))

        def close(self) -> None:
            pass

    rt = LocalRuntime(clock=clock)
    rt.add_node(Driver)
    stats = rt.run(0.1)
    assert stats.startup_wall_s == pytest.approx(0.5)
    assert stats.wall_time_s == pytest.approx(0.5 + 10 * 0.002)
    assert stats.realtime_factor == pytest.approx(0.1 / 0.02)     # 5, not 0.1 / 0.52
