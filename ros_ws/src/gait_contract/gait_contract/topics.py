"""Topic names, message types and QoS of the node graph (DESIGN section 8): the one place.

Every node, the recorder, the launch file, the Foxglove layout and the tests take names from
here. ``Topic.record`` names the ROS-free record class (``gait_contract.records``) a node
publishes on that topic; the runtimes convert records to real ROS 2 messages at the edge.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    'ALL_TOPICS',
    'CAPTURED_BOUNDARIES',
    'CAPTURE_FRAMES',
    'CLOCK',
    'CLOCK_TYPE',
    'CONTROL_TOPICS',
    'DIAGNOSTICS',
    'DIAGNOSTIC_ARRAY',
    'FLOAT64_MULTI_ARRAY',
    'JOINT_STATE',
    'LATCHED',
    'MARKER_ARRAY',
    'MOCAP_MARKERS',
    'MOCAP_SEGMENT_ANGLES',
    'MPC_DIAGNOSTICS',
    'MPC_PREDICTION',
    'MPC_TORQUE_COMMAND',
    'PLANT_MARKERS',
    'PLANT_SEGMENT_ANGLES',
    'QosProfile',
    'READY',
    'REFERENCE_SEGMENT_ANGLES',
    'RELIABLE',
    'RUN_STATUS',
    'STEP_PLAN',
    'Topic',
    'topic_by_name',
]

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'


class QosProfile(NamedTuple):
    """The QoS a topic is offered with (mapped 1:1 onto rclpy's ``QoSProfile``)."""

    depth: int = 10
    """History depth (KEEP_LAST)."""
    reliable: bool = True
    """RELIABLE if true, else BEST_EFFORT."""
    transient_local: bool = False
    """TRANSIENT_LOCAL durability (latched: late joiners get the history), else VOLATILE."""


RELIABLE = QosProfile()
LATCHED = QosProfile(depth=100, transient_local=True)
"""The step plan: every step's plan stays available to late-joining subscribers."""
LATCHED_LAST = QosProfile(depth=1, transient_local=True)
"""A state: late joiners get the newest message (one history for all publishers: a reader of
several publishers keeps only the newest message of any of them)."""


class Topic(NamedTuple):
    """One topic of the contract."""

    name: str
    msg_type: str
    """ROS 2 type name, e.g. ``sensor_msgs/msg/JointState``."""
    qos: QosProfile
    publisher: str
    """Name of the node that publishes it."""
    description: str


MOCAP_SEGMENT_ANGLES = Topic(
    '/mocap/segment_angles', JOINT_STATE, RELIABLE, 'mocap_playback',
    'Five segment angles (rad) and rates (rad/s) from motion capture, capture rate.')
STEP_PLAN = Topic(
    '/gait/step_plan', FLOAT64_MULTI_ARRAY, LATCHED, 'mocap_playback',
    'One message per step, layout gait_contract.layouts.STEP_PLAN, transient-local.')
REFERENCE_SEGMENT_ANGLES = Topic(
    '/reference/segment_angles', JOINT_STATE, RELIABLE, 'reference',
    'Analytic ballistic trajectory, position (rad) and velocity (rad/s), control rate.')
MPC_TORQUE_COMMAND = Topic(
    '/mpc/torque_command', FLOAT64_MULTI_ARRAY, RELIABLE, 'mpc',
    'Six joint torques (N·m), order gait_contract.joints.TORQUES, forward-command style.')
MPC_PREDICTION = Topic(
    '/mpc/prediction', FLOAT64_MULTI_ARRAY, RELIABLE, 'mpc',
    'Predicted segment angles over the horizon, 2-D layout gait_contract.layouts.PREDICTION.')
MPC_DIAGNOSTICS = Topic(
    '/mpc/diagnostics', FLOAT64_MULTI_ARRAY, RELIABLE, 'mpc',
    'One row per solve, layout gait_contract.layouts.MPC_DIAGNOSTICS.')
DIAGNOSTICS = Topic(
    '/diagnostics', DIAGNOSTIC_ARRAY, RELIABLE, 'mpc',
    'Standard ROS diagnostics (the MPC; the plant in double support): a status on every '
    'change, else once per diagnostics.period_s (gait_contract.node_api.StatusThrottle).')
PLANT_SEGMENT_ANGLES = Topic(
    '/plant/segment_angles', JOINT_STATE, RELIABLE, 'plant',
    'Plant state: angles (rad), rates (rad/s), effort = applied generalised torques (N·m).')
PLANT_MARKERS = Topic(
    '/plant/markers', MARKER_ARRAY, RELIABLE, 'plant',
    'Stick figure of the model, world frame REP-103 (x forward, y left, z up), m.')
MOCAP_MARKERS = Topic(
    '/mocap/markers', MARKER_ARRAY, RELIABLE, 'mocap_playback',
    'Stick figure of the capture, world frame REP-103, m.')
CAPTURED_BOUNDARIES = Topic(
    '/gait/captured_boundaries', FLOAT64_MULTI_ARRAY, LATCHED, 'mocap_playback',
    'Per step, the capture\'s own heel-strike states with finite-difference rates (layout '
    'STEP_PLAN, boundary values only), transient-local.')
CAPTURE_FRAMES = Topic(
    '/mocap/capture_frames', FLOAT64_MULTI_ARRAY, LATCHED_LAST, 'mocap_playback',
    'TRACKING MODE ONLY: every captured frame of the run at once, 2-D (rows = frames, columns '
    'gait_contract.layouts.CAPTURE_COLUMNS), transient-local; a predictive MPC never reads it.')
RUN_STATUS = Topic(
    '/gait/run_status', DIAGNOSTIC_ARRAY, LATCHED_LAST, 'plant',
    'The run: waiting, running or finished, timing mode, ticks, held and late commands.')
CLOCK = Topic(
    '/clock', CLOCK_TYPE, RELIABLE, 'plant',
    'Run time (s) of the plant\'s current tick; every node runs with use_sim_time.')
READY = Topic(
    '/gait/ready', DIAGNOSTIC_ARRAY, QosProfile(depth=16, transient_local=True), '',
    'One status per node once it is ready (subscriptions matched, solver presolved); '
    'each node publishes once, and the depth keeps every node\'s for a late joiner.')

ALL_TOPICS: tuple[Topic, ...] = (
    MOCAP_SEGMENT_ANGLES,
    STEP_PLAN,
    REFERENCE_SEGMENT_ANGLES,
    MPC_TORQUE_COMMAND,
    MPC_PREDICTION,
    MPC_DIAGNOSTICS,
    DIAGNOSTICS,
    PLANT_SEGMENT_ANGLES,
    PLANT_MARKERS,
    MOCAP_MARKERS,
    CAPTURED_BOUNDARIES,
    RUN_STATUS,
)
"""The topics of the run, recorded in every bag (``/clock`` and ``/gait/ready`` are not)."""

CONTROL_TOPICS: tuple[Topic, ...] = (CLOCK, READY)
"""The start and clock protocol of ``gait_contract.timing`` (not recorded); so is
``CAPTURE_FRAMES``, a copy of what ``/mocap/segment_angles`` records frame by frame."""

_BY_NAME = {t.name: t for t in ALL_TOPICS + CONTROL_TOPICS + (CAPTURE_FRAMES,)}


def topic_by_name(name: str) -> Topic:
    """The contract topic called ``name``; ``KeyError`` if it is not one."""
    return _BY_NAME[name]
