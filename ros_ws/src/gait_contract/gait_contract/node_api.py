"""The small runtime interface every ROS-free gait node is written against.

A node class takes a ``NodeContext`` in its constructor and creates its publishers,
subscriptions and timers there. Two runtimes implement the context: ``gait_sim.runtime``
(one process, simulated clock, deterministic) and ``gait_ros.adapter`` (rclpy). Nodes publish
and receive records of ``gait_contract.records``; the runtime converts them to real ROS 2
messages. Nodes never exit on bad input: they log, count it and keep going.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping
from typing import Any, ClassVar, Protocol

from gait_contract.errors import ConfigError
from gait_contract.topics import Topic

__all__ = ['DEFAULT_STATUS_PERIOD_S', 'STATUS_PERIOD_KEY', 'GaitNode', 'NodeContext', 'Publisher',
           'StatusThrottle', 'WarnOnce', 'status_throttle']

STATUS_PERIOD_KEY = 'diagnostics.period_s'
"""Parameter: the longest time (s, node clock) between two ``/diagnostics`` statuses of a node
whose status did not change; 0 = one per control step."""
DEFAULT_STATUS_PERIOD_S = 1.0
"""As ``diagnostic_updater``'s default period (its parameter ``diagnostic_updater.period``)."""


class Publisher(Protocol):
    """Publishes records on one topic."""

    def publish(self, record: Any) -> None:
        """Send one record (its type must match the topic's message type)."""


class NodeContext(Protocol):
    """What a node may use of its runtime."""

    @property
    def name(self) -> str:
        """The node's name."""

    def create_publisher(self, topic: Topic) -> Publisher:
        """A publisher on ``topic`` with the topic's QoS."""

    def create_subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        """Call ``callback(record)`` for every message on ``topic`` (topic's QoS)."""

    def create_raw_subscription(
        self, topic: Topic, callback: Callable[[bytes, int], None]
    ) -> None:
        """Call ``callback(cdr_bytes, receive_time_ns)`` with the serialized message."""

    def create_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` every ``period_s`` seconds of the runtime clock."""

    def create_wall_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` every ``period_s`` seconds of wall (steady) time.

        For deadlines and readiness polls, which must not wait for sim time. In the local
        runtime wall time is simulated too: it passes only while the graph is idle.
        """

    def wall_s(self) -> float:
        """Steady wall-clock time (s, arbitrary origin), the clock of ``create_wall_timer``."""

    def subscription_count(self, topic: Topic) -> int:
        """Subscriptions matched with this node's publisher on ``topic``."""

    def publisher_count(self, topic: Topic) -> int:
        """Publishers of ``topic`` in the graph."""

    def request_shutdown(self) -> None:
        """This node has finished its work: its process may exit (``close()`` still runs)."""

    def now_s(self) -> float:
        """Current time of the runtime clock (s): the run time of the plant's ``/clock``."""

    def parameter(self, name: str) -> Any:
        """Value of a declared parameter (declared from the node's ``PARAMETERS``)."""

    def log(self, level: str, message: str) -> None:
        """Log ``message`` at ``level`` (``'debug'``, ``'info'``, ``'warn'``, ``'error'``)."""


class GaitNode(Protocol):
    """A ROS-free node class."""

    NAME: ClassVar[str]
    """Default node name (also the YAML section and the ``ros2 run`` executable's node)."""
    PARAMETERS: ClassVar[Mapping[str, Any]]
    """Declared parameters with their defaults (flat, dotted names as ROS flattens YAML)."""

    def __init__(self, ctx: NodeContext) -> None:
        """Create publishers, subscriptions and timers on ``ctx``."""

    def close(self) -> None:
        """Release resources (flush files); idempotent."""


class WarnOnce:
    """A node's ignored inputs: each one counted, each kind logged once as a warning.

    ``warn = WarnOnce(ctx)``; ``warn(key, message)`` counts one ignored input and logs
    ``message`` the first time ``key`` is seen; ``count=False`` logs without counting (an
    input that was not malformed, only not used). ``count``: the inputs ignored so far.
    """

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        self._seen: set[Hashable] = set()
        self.count = 0

    def __call__(self, key: Hashable, message: str, *, count: bool = True) -> None:
        """Count one ignored input (unless ``count`` is false); warn once per ``key``."""
        if count:
            self.count += 1
        if key not in self._seen:
            self._seen.add(key)
            self._ctx.log('warn', message)


class StatusThrottle:
    """When a node sends its ``/diagnostics`` status: at once when it changes, else once a period.

    A status changes with its level or its message; one that does not is sent again after
    ``period_s`` (s of the node's clock; 0: every time), as ``diagnostic_updater`` does for a
    ROS 2 node (default period 1 s, a ``force_update`` on a change). The per-solve figures
    have their own topics at the control rate (e.g. ``/mpc/diagnostics``).
    """

    def __init__(self, period_s: float) -> None:
        period_s = float(period_s)
        if not (period_s >= 0.0 and period_s < float('inf')):
            raise ValueError(f'diagnostics period {period_s}: expected a finite number >= 0 (s)')
        self.period_s = period_s
        self._last: tuple[float, int, str] | None = None

    def due(self, stamp_s: float, level: int, message: str) -> bool:
        """Whether to send the status ``(level, message)`` of ``stamp_s`` (s); if so, noted."""
        last = self._last
        if (last is not None and last[1] == level and last[2] == message
                and last[0] <= stamp_s < last[0] + self.period_s - 1e-9):
            return False
        self._last = (stamp_s, level, message)
        return True


def status_throttle(period_s: Any) -> StatusThrottle:
    """A ``StatusThrottle`` from the ``STATUS_PERIOD_KEY`` parameter's value.

    Raises:
        ConfigError: not a finite number >= 0.
    """
    try:
        return StatusThrottle(float(period_s))
    except (TypeError, ValueError):
        raise ConfigError(STATUS_PERIOD_KEY, period_s, 'a finite number >= 0 (s)') from None
