"""A tiny in-test NodeContext (and a bus connecting several) for the node tests."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from gait_contract.topics import Topic


class Bus:
    """Delivers published records synchronously to every subscription of the topic."""

    def __init__(self) -> None:
        self.t = 0.0
        self.wall = 0.0
        self.publishers: dict[str, int] = {}
        self.subs: dict[str, list[Callable[[Any], None]]] = {}
        self.log: list[tuple[float, str, Any]] = []

    def deliver(self, topic: Topic, record: Any) -> None:
        self.log.append((self.t, topic.name, record))
        for cb in list(self.subs.get(topic.name, [])):
            cb(record)

    def on(self, name: str) -> list[Any]:
        return [r for _, n, r in self.log if n == name]


class _Pub:
    def __init__(self, ctx: FakeContext, topic: Topic) -> None:
        self.ctx, self.topic = ctx, topic

    def publish(self, record: Any) -> None:
        self.ctx.bus.deliver(self.topic, record)


class FakeContext:
    """Parameters from ``PARAMETERS`` plus overrides; timers collected, fired by the test."""

    def __init__(self, node_cls: type, bus: Bus | None = None,
                 overrides: Mapping[str, Any] | None = None) -> None:
        self.name = node_cls.NAME
        self.bus = bus or Bus()
        self.params = {**node_cls.PARAMETERS, **(overrides or {})}
        unknown = set(overrides or {}) - set(node_cls.PARAMETERS)
        assert not unknown, f'undeclared parameters {unknown}'
        self.timers: list[tuple[float, Callable[[], None]]] = []
        self.wall_timers: list[tuple[float, Callable[[], None]]] = []
        self.shutdown_requested = False
        self.logs: list[tuple[str, str]] = []
        self.publishers: list[Topic] = []

    def create_publisher(self, topic: Topic) -> _Pub:
        self.publishers.append(topic)
        self.bus.publishers[topic.name] = self.bus.publishers.get(topic.name, 0) + 1
        return _Pub(self, topic)

    def create_subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        self.bus.subs.setdefault(topic.name, []).append(callback)

    def create_raw_subscription(self, topic: Topic, callback: Any) -> None:
        raise AssertionError('no raw subscriptions expected')

    def create_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        self.timers.append((period_s, callback))

    def create_wall_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        self.wall_timers.append((period_s, callback))

    def wall_s(self) -> float:
        return self.bus.wall

    def subscription_count(self, topic: Topic) -> int:
        return len(self.bus.subs.get(topic.name, [])) + (99 if topic.name == '/clock' else 0)

    def publisher_count(self, topic: Topic) -> int:
        return self.bus.publishers.get(topic.name, 0)

    def request_shutdown(self) -> None:
        self.shutdown_requested = True

    def now_s(self) -> float:
        return self.bus.t

    def parameter(self, name: str) -> Any:
        return self.params[name]

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))
