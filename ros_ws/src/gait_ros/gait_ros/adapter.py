"""Run a ROS-free gait node as an rclpy node (ROS 2 Jazzy): the only code that uses rclpy.

``run_node(PlantNode)`` is the whole ``main`` of a ``ros2 run`` executable. It maps the
``gait_contract.node_api.NodeContext`` 1:1 onto one ``rclpy.node.Node``: contract QoS ->
``rclpy.qos.QoSProfile``, records <-> generated messages via ``gait_contract.conversions``,
``PARAMETERS`` -> ``declare_parameter`` (type from the default, as the local runtime checks),
a run clock on the node's ROS clock (``RosContext``: t = 0 is the launch's common run start),
the node's logger.

Executor: a ``SingleThreadedExecutor``. Every node runs in its own process, so nothing is
gained by threads, and one thread keeps the local runtime's guarantee that a node's callbacks
never overlap (the node classes need no locks). A long MPC solve delays only its own process.

Shutdown: rclpy's signal handlers (installed by ``rclpy.init``) shut the context down on
SIGINT and SIGTERM, which wakes the executor; spinning then ends (context not ok, or
``ExternalShutdownException``) after the callback in progress has finished. Python's own
SIGINT handler is set to ``SIG_IGN`` first, so rclpy, which chains to the previous handler,
raises no ``KeyboardInterrupt`` in the middle of a callback, and a second Ctrl-C (under
``ros2 launch`` in a terminal a node gets it twice: from the terminal's process group and
from launch) cannot interrupt ``close()``. In every case the gait node's ``close()`` runs (the
recorder finalises its bag), then the node is destroyed and the context shut down; the exit
code is 0.

Importing this module does not import rclpy.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gait_contract.errors import GaitInputError
from gait_contract.topics import Topic
from gait_ros.qos import to_rclpy_qos
from gait_ros.types import RCLPY_TYPES

__all__ = ['RosContext', 'run_node']

ROS_MISSING = 'ROS 2 (rclpy) not found; source /opt/ros/jazzy/setup.bash'
RUN_START = 'run_start_ns'
"""The adapter's own parameter: ROS time (ns) of run time 0, the same for every node."""


class _RosPublisher:
    """``Publisher`` over an rclpy publisher: record -> message -> ``publish``."""

    def __init__(self, pub: Any, topic: Topic, to_message: Callable[..., Any]) -> None:
        self._pub = pub
        self._topic = topic
        self._to_message = to_message

    def publish(self, record: Any) -> None:
        self._pub.publish(self._to_message(record, self._topic.msg_type, RCLPY_TYPES))


class RosContext:
    """``NodeContext`` of one gait node on an rclpy ``Node`` (``node``).

    The run clock: ``now_s()`` is ROS time minus the run start, so that all processes of a
    launch agree on t = 0 as the local runtime's nodes do. The start is the adapter's own
    parameter ``run_start_ns`` (ROS time, ns; the launch file gives every node the same
    value); 0 means "when this node was created" (``ros2 run`` of one node). Timer callbacks
    are skipped while the run clock is negative (the local runtime has no time before 0), and
    a raw subscription's receive time is the run clock in ns, 0 for messages that arrive
    before the start (e.g. latched step plans).
    """

    def __init__(self, node: Any, parameters: dict[str, Any]) -> None:
        from gait_contract.conversions import from_message, to_message

        self._node = node
        self._clock = node.get_clock()
        self._to_message = to_message
        self._from_message = from_message
        self._logger = node.get_logger()
        if RUN_START in parameters:
            raise ValueError(f'{RUN_START} is the adapter\'s parameter; rename the node\'s')
        for key, default in parameters.items():   # type from the default, dotted names ok
            node.declare_parameter(key, default)
        start = int(node.declare_parameter(RUN_START, 0).value)
        self._start_ns = start if start > 0 else self._clock.now().nanoseconds

    def _run_ns(self) -> int:
        return self._clock.now().nanoseconds - self._start_ns

    @property
    def name(self) -> str:
        """``Node.get_name()`` (the launch file's ``name`` if remapped)."""
        return self._node.get_name()

    def create_publisher(self, topic: Topic) -> _RosPublisher:
        """``Node.create_publisher(msg class, topic, QoSProfile of the topic)``."""
        pub = self._node.create_publisher(
            RCLPY_TYPES.msg_class(topic.msg_type), topic.name, to_rclpy_qos(topic.qos))
        return _RosPublisher(pub, topic, self._to_message)

    def create_subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        """``Node.create_subscription``; ``callback`` gets ``from_message(msg)``."""
        convert, msg_type = self._from_message, topic.msg_type
        logger = self._logger

        def on_message(msg: Any) -> None:
            try:
                record = convert(msg, msg_type)
            except (ValueError, TypeError) as err:  # a malformed message from outside
                logger.warning(f'{topic.name}: message dropped ({err})',
                               throttle_duration_sec=5.0)
                return
            callback(record)

        self._node.create_subscription(
            RCLPY_TYPES.msg_class(msg_type), topic.name, on_message, to_rclpy_qos(topic.qos))

    def create_raw_subscription(
        self, topic: Topic, callback: Callable[[bytes, int], None]
    ) -> None:
        """``create_subscription(..., raw=True)``; ``callback(cdr, run-clock ns >= 0)``."""
        self._node.create_subscription(
            RCLPY_TYPES.msg_class(topic.msg_type), topic.name,
            lambda data: callback(bytes(data), max(self._run_ns(), 0)),
            to_rclpy_qos(topic.qos), raw=True)

    def create_timer(self, period_s: float, callback: Callable[[], None]) -> None:
        """``Node.create_timer(period_s, callback)``; ticks before the run start are skipped."""
        def tick() -> None:
            if self._run_ns() >= 0:
                callback()
        self._node.create_timer(period_s, tick)

    def now_s(self) -> float:
        """Run clock (s): ``Node.get_clock().now()`` minus the run start."""
        return self._run_ns() / 1e9

    def parameter(self, name: str) -> Any:
        """``Node.get_parameter(name).value`` (arrays as lists)."""
        value = self._node.get_parameter(name).value
        return list(value) if not isinstance(value, (bool, int, float, str)) else value

    def log(self, level: str, message: str) -> None:
        """The node's rcutils logger (``'warn'`` -> ``warning``)."""
        method = {'debug': 'debug', 'info': 'info', 'warn': 'warning', 'error': 'error'}[level]
        getattr(self._logger, method)(message)


def run_node(node_cls: Any, argv: Sequence[str] | None = None) -> int:
    """Run ``node_cls`` (a ``GaitNode`` class) as a ROS 2 node until shutdown.

    Args:
        node_cls: the class; the node is named ``node_cls.NAME`` (a launch file's ``name``
            remaps it) and declares ``node_cls.PARAMETERS``.
        argv: the full command line as ``sys.argv`` (program name first, then e.g.
            ``--ros-args -p rate_hz:=100.0``); default ``sys.argv``.

    Returns:
        0 after a clean shutdown (Ctrl-C, SIGTERM, context shut down); 2 if rclpy is missing,
        a parameter has the wrong type, or the node rejects its input (one line on stderr).
    """
    args = list(sys.argv if argv is None else argv)
    exe = Path(args[0]).name if args and args[0] else node_cls.NAME
    try:
        import rclpy
        from rclpy.exceptions import InvalidParameterTypeException
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    except ImportError:
        print(f'{exe}: {ROS_MISSING}', file=sys.stderr)
        return 2
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # rclpy's handler then only shuts down
    rclpy.init(args=args)
    ros_node = gait_node = None
    try:
        ros_node = rclpy.create_node(node_cls.NAME)
        gait_node = node_cls(RosContext(ros_node, dict(node_cls.PARAMETERS)))
        executor = SingleThreadedExecutor()
        executor.add_node(ros_node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (GaitInputError, InvalidParameterTypeException) as err:
        print(f'{exe}: error: {err}', file=sys.stderr)
        return 2
    finally:
        if gait_node is not None:
            gait_node.close()
        if ros_node is not None:
            ros_node.destroy_node()
        rclpy.try_shutdown()
    return 0
