"""Everything a run recorded, as arrays: what metrics, figures and the report read.

``load_run(bag_dir)`` reads a rosbag2 bag (either runtime's) through ``gait_record.bag``;
``run_from_messages`` builds the same ``RunData`` from ``(topic, msg_type, log_time_ns,
record)`` tuples, so a run can be analysed in memory with exactly the same code.

Times are float seconds of the run clock: JointState and MarkerArray header stamps, the
``stamp`` column of ``/mpc/diagnostics``, and the bag log time for ``/mpc/torque_command``
(a ``Float64MultiArray`` has no header). Angles in rad, rates in rad/s, torques in N·m.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gait_contract import topics
from gait_contract.errors import BagReadError
from gait_contract.joints import SEGMENTS, TORQUES, Stance, coordinates_from_segments
from gait_contract.layouts import MPC_DIAGNOSTICS, TORQUE_COMMAND, SolveStatus
from gait_contract.records import (
    DiagnosticRecord,
    JointStateRecord,
    LineStrip,
    MarkerArrayRecord,
    MultiArrayRecord,
    StepPlan,
)
from gait_contract.timing import command_stamp

__all__ = [
    'DRAWING_FRACTIONS',
    'REQUIRED_TOPICS',
    'AngleSeries',
    'RunData',
    'load_run',
    'resolve_bag_dir',
    'run_from_messages',
    'stick_points',
    'synthetic_messages',
]

REQUIRED_TOPICS: tuple[topics.Topic, ...] = (
    topics.PLANT_SEGMENT_ANGLES, topics.MOCAP_SEGMENT_ANGLES, topics.STEP_PLAN,
)
"""Topics without which a bag cannot be compared with motion capture."""

Message = tuple[str, str, int, Any]
"""``(topic name, ROS type name, log time (ns), record)`` as ``gait_record.bag.read_bag``
yields them."""


def _frozen(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(arr, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class AngleSeries:
    """One ``JointState`` stream of the five segment angles, sorted by stamp.

    Attributes:
        times_s: stamps (n,), s, strictly increasing.
        angles: (n, 5) rad, order ``SEGMENTS`` (absolute, from the vertical, DESIGN section 2).
        rates: (n, 5) rad/s, ``SEGMENTS`` order; NaN where the message gave none.
        effort: (n, 5) N·m, ``SEGMENTS`` order; NaN where the message gave none.
    """

    times_s: NDArray[np.float64] = field(default_factory=lambda: _frozen(np.zeros(0)))
    angles: NDArray[np.float64] = field(default_factory=lambda: _frozen(np.zeros((0, 5))))
    rates: NDArray[np.float64] = field(default_factory=lambda: _frozen(np.zeros((0, 5))))
    effort: NDArray[np.float64] = field(default_factory=lambda: _frozen(np.zeros((0, 5))))

    def __post_init__(self) -> None:
        n = np.asarray(self.times_s).size
        object.__setattr__(self, 'times_s', _frozen(np.asarray(self.times_s).reshape(n)))
        for name in ('angles', 'rates', 'effort'):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.size == 0 and name != 'angles':
                arr = np.full((n, len(SEGMENTS)), np.nan)  # not given
            arr = arr.reshape(n, len(SEGMENTS))
            object.__setattr__(self, name, _frozen(arr))

    def __len__(self) -> int:
        return int(self.times_s.size)

    @property
    def span_s(self) -> tuple[float, float] | None:
        """``(first, last)`` stamp in s, or None when empty."""
        if not len(self):
            return None
        return float(self.times_s[0]), float(self.times_s[-1])

    def within(self, t0: float, t1: float) -> AngleSeries:
        """The samples with ``t0 <= t <= t1`` (s)."""
        keep = (self.times_s >= t0) & (self.times_s <= t1)
        return AngleSeries(self.times_s[keep], self.angles[keep], self.rates[keep],
                           self.effort[keep])

    def angles_at(self, t_s: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Angles linearly interpolated at ``t_s`` (shape (..., 5), rad); held at the ends."""
        t = np.asarray(t_s, dtype=float)
        out = np.stack([np.interp(t, self.times_s, self.angles[:, k])
                        for k in range(len(SEGMENTS))], axis=-1)
        return out

    @classmethod
    def from_records(cls, records: Iterable[JointStateRecord], topic: str) -> AngleSeries:
        """Sort by stamp, reorder each message by joint name into ``SEGMENTS``.

        A repeated stamp keeps the last message with it. Raises ``BagReadError`` if a message
        lacks one of the five segments.
        """
        rows: dict[float, tuple[NDArray[np.float64], ...]] = {}
        for rec in records:
            rows[float(rec.stamp_s)] = _segment_row(rec, topic)
        if not rows:
            return cls()
        stamps = sorted(rows)
        cols = list(zip(*(rows[t] for t in stamps), strict=True))
        return cls(np.array(stamps), np.array(cols[0]), np.array(cols[1]), np.array(cols[2]))


def _segment_row(rec: JointStateRecord, topic: str) -> tuple[NDArray[np.float64], ...]:
    names = list(rec.names)
    missing = [s for s in SEGMENTS if s not in names]
    if missing:
        raise BagReadError(
            f'{topic}: message at t={rec.stamp_s:.3f} s lacks segment(s) {", ".join(missing)}')
    idx = [names.index(s) for s in SEGMENTS]
    out = []
    for values in (rec.position, rec.velocity, rec.effort):
        vals = np.asarray(values, dtype=float)
        if vals.size == len(names):
            out.append(vals[idx])
        else:
            out.append(np.full(len(SEGMENTS), np.nan))
    return tuple(out)


def _columns(rec: MultiArrayRecord, fields: tuple[str, ...]) -> NDArray[np.float64]:
    """Rows (k, len(fields)) of a flat or 2-D labelled array, columns put in ``fields`` order.

    The column order is taken from the labelled dimension when its label names exactly the
    ``fields``; otherwise the contract order is assumed.
    """
    width = len(fields)
    data = np.asarray(rec.data, dtype=float)
    if data.size % width:
        raise ValueError(f'{data.size} values are not rows of {width}')
    rows = data.reshape(-1, width)
    for label, size, _stride in rec.dims:
        names = [s.strip() for s in label.split(',')]
        if size == width and len(names) == width and sorted(names) == sorted(fields):
            return rows[:, [names.index(f) for f in fields]]
    return rows


@dataclass(frozen=True)
class RunData:
    """One recorded run.

    Attributes:
        plant: ``/plant/segment_angles`` (model state; effort = applied generalised torques).
        mocap: ``/mocap/segment_angles`` (capture rate).
        reference: ``/reference/segment_angles`` (analytic trajectory; may be empty).
        plans: one ``StepPlan`` per step index (the last one received), sorted by index.
        torque_times_s: (m,) bag log times of ``/mpc/torque_command``, s.
        torques: (m, 6) N·m, order ``TORQUES``.
        diagnostics: (k, 10) rows of ``layouts.MPC_DIAGNOSTICS``, sorted by their stamp.
        plant_markers: ``/plant/markers`` stick figures, sorted by stamp.
        mocap_markers: ``/mocap/markers`` stick figures, sorted by stamp.
        metadata: the bag's metadata strings (JSON where structured); see the properties.
        source: where the run came from (bag path), for messages.
    """

    plant: AngleSeries
    mocap: AngleSeries
    plans: tuple[StepPlan, ...]
    reference: AngleSeries = field(default_factory=AngleSeries)
    torque_times_s: NDArray[np.float64] = field(default_factory=lambda: _frozen(np.zeros(0)))
    torques: NDArray[np.float64] = field(default_factory=lambda: _frozen(np.zeros((0, 6))))
    diagnostics: NDArray[np.float64] = field(
        default_factory=lambda: _frozen(np.zeros((0, MPC_DIAGNOSTICS.size))))
    plant_markers: tuple[MarkerArrayRecord, ...] = ()
    mocap_markers: tuple[MarkerArrayRecord, ...] = ()
    metadata: Mapping[str, str] = field(default_factory=dict)
    source: str = ''
    run_status: Mapping[str, str] = field(default_factory=dict)
    """The plant's last ``/gait/run_status`` (``state``, ``timing``, ``held_commands``,
    ...); empty for a bag without one."""

    def __post_init__(self) -> None:
        object.__setattr__(self, 'plans', tuple(self.plans))
        n = np.asarray(self.torque_times_s).size
        object.__setattr__(self, 'torque_times_s', _frozen(np.asarray(self.torque_times_s)
                                                           .reshape(n)))
        object.__setattr__(self, 'torques', _frozen(np.asarray(self.torques).reshape(
            n, len(TORQUES))))
        object.__setattr__(self, 'diagnostics', _frozen(np.asarray(self.diagnostics).reshape(
            -1, MPC_DIAGNOSTICS.size)))
        object.__setattr__(self, 'metadata', {str(k): str(v) for k, v in self.metadata.items()})

    # -- metadata, tolerant of missing optional keys ------------------------------------
    @property
    def mode(self) -> str | None:
        """``'predictive'`` or ``'tracking'``, or None if the bag does not say."""
        return self.metadata.get('mode')

    @property
    def phases(self) -> str | None:
        """``'seed'`` or ``'double-support'`` (``--phases``), or None if the bag does not say."""
        return self.metadata.get('phases')

    @property
    def mocap_name(self) -> str | None:
        """The motion-capture file name (or ``'default gait'``), or None."""
        return self.metadata.get('mocap')

    @property
    def subject(self) -> dict[str, float] | None:
        """``{'mass_kg': .., 'height_m': ..}`` or None when absent or unreadable."""
        value = _json(self.metadata.get('subject'))
        if not isinstance(value, dict):
            return None
        return {str(k): float(v) for k, v in value.items() if _is_number(v)}

    @property
    def config(self) -> dict[str, Any]:
        """All node parameters as the run recorded them (empty if absent)."""
        value = _json(self.metadata.get('config'))
        return value if isinstance(value, dict) else {}

    @property
    def rate_hz(self) -> float | None:
        """Control rate (Hz) from the metadata, else the median rate of the MPC solves."""
        value = _float(self.metadata.get('rate_hz'))
        if value is not None and value > 0:
            return value
        stamps = self.diagnostics[:, MPC_DIAGNOSTICS.index('stamp')]
        steps = np.diff(np.unique(stamps))
        if steps.size:
            return float(1.0 / np.median(steps))
        return None

    @property
    def realtime_factor(self) -> float | None:
        """Simulated over wall time of the walk (first clock tick to end), or None."""
        return _float(self.metadata.get('realtime_factor'))

    @property
    def startup_wall_s(self) -> float | None:
        """Wall time until every node was ready and the clock started (s), or None."""
        return _float(self.metadata.get('startup_wall_s'))

    # -- time ------------------------------------------------------------------------------
    def window(self) -> tuple[float, float]:
        """The compared window ``(t0, t1)`` in s.

        The intersection of the plant's stamps, the mocap's stamps and the planned steps
        (first start to last end). Raises ``BagReadError`` when it holds fewer than two
        plant samples.
        """
        plant, mocap = self.plant.span_s, self.mocap.span_s
        if plant is None or mocap is None or not self.plans:
            raise BagReadError(f'{self.source or "run"}: needs plant, mocap and step plans')
        steps = (self.plans[0].t_start_s, max(p.t_end_s for p in self.plans))
        t0 = max(plant[0], mocap[0], steps[0])
        t1 = min(plant[1], mocap[1], steps[1])
        inside = np.count_nonzero((self.plant.times_s >= t0) & (self.plant.times_s <= t1))
        if t1 <= t0 or inside < 2:
            raise BagReadError(
                f'{self.source or "run"}: no time overlap: plant {plant[0]:.3f}-{plant[1]:.3f} s,'
                f' mocap {mocap[0]:.3f}-{mocap[1]:.3f} s, steps {steps[0]:.3f}-{steps[1]:.3f} s')
        return float(t0), float(t1)


def _json(text: str | None) -> Any:
    if text is None:
        return None
    try:
        return json.loads(text)
    except ValueError:
        return None


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _float(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if np.isfinite(value) else None


def run_from_messages(
    messages: Iterable[Message], metadata: Mapping[str, str] | None = None, source: str = '',
) -> RunData:
    """Build a ``RunData`` from decoded messages.

    Args:
        messages: ``(topic, msg_type, log_time_ns, record)`` tuples in any order; records as
            in ``gait_contract.records``. Topics outside the contract are ignored.
        metadata: the bag's metadata strings.
        source: a label for error messages (the bag path).

    Raises:
        BagReadError: a required topic has no messages, a message is malformed, or the
            plant, mocap and step plans do not overlap in time.
    """
    label = source or 'run'
    joint: dict[str, list[JointStateRecord]] = {
        t.name: [] for t in (topics.PLANT_SEGMENT_ANGLES, topics.MOCAP_SEGMENT_ANGLES,
                             topics.REFERENCE_SEGMENT_ANGLES)}
    markers: dict[str, list[MarkerArrayRecord]] = {
        topics.PLANT_MARKERS.name: [], topics.MOCAP_MARKERS.name: []}
    plans: dict[int, StepPlan] = {}
    torque_rows: list[tuple[float, NDArray[np.float64]]] = []
    diag_rows: list[NDArray[np.float64]] = []
    status: tuple[float, dict[str, str]] | None = None
    for topic, _msg_type, log_time_ns, record in messages:
        try:
            if topic == topics.RUN_STATUS.name and isinstance(record, DiagnosticRecord):
                if status is None or record.stamp_s >= status[0]:
                    status = (record.stamp_s, {'state': record.message, **dict(record.values)})
            elif topic in joint and isinstance(record, JointStateRecord):
                joint[topic].append(record)
            elif topic in markers and isinstance(record, MarkerArrayRecord):
                markers[topic].append(record)
            elif not isinstance(record, MultiArrayRecord):
                continue
            elif topic == topics.STEP_PLAN.name:
                plan = StepPlan.from_array(record.data)
                plans[plan.index] = plan
            elif topic == topics.MPC_TORQUE_COMMAND.name:
                stamp = command_stamp(record)   # the tick it is for (else when it came)
                for row in _columns(record, TORQUES):
                    torque_rows.append((int(log_time_ns) * 1e-9 if stamp is None else stamp,
                                        row))
            elif topic == topics.MPC_DIAGNOSTICS.name:
                diag_rows.extend(_columns(record, MPC_DIAGNOSTICS.fields))
        except ValueError as err:
            raise BagReadError(f'{label}: malformed message on {topic}: {err}') from err
    present = {
        topics.PLANT_SEGMENT_ANGLES.name: bool(joint[topics.PLANT_SEGMENT_ANGLES.name]),
        topics.MOCAP_SEGMENT_ANGLES.name: bool(joint[topics.MOCAP_SEGMENT_ANGLES.name]),
        topics.STEP_PLAN.name: bool(plans),
    }
    missing = [name for name, ok in present.items() if not ok]
    if missing:
        raise BagReadError(f'{label}: no messages on {", ".join(missing)}')
    torque_rows.sort(key=lambda r: r[0])
    diag = np.array(diag_rows, dtype=float).reshape(-1, MPC_DIAGNOSTICS.size)
    diag = diag[np.argsort(diag[:, MPC_DIAGNOSTICS.index('stamp')], kind='stable')]
    run = RunData(
        plant=AngleSeries.from_records(joint[topics.PLANT_SEGMENT_ANGLES.name],
                                       topics.PLANT_SEGMENT_ANGLES.name),
        mocap=AngleSeries.from_records(joint[topics.MOCAP_SEGMENT_ANGLES.name],
                                       topics.MOCAP_SEGMENT_ANGLES.name),
        reference=AngleSeries.from_records(joint[topics.REFERENCE_SEGMENT_ANGLES.name],
                                           topics.REFERENCE_SEGMENT_ANGLES.name),
        plans=tuple(plans[i] for i in sorted(plans)),
        torque_times_s=np.array([t for t, _ in torque_rows]),
        torques=np.array([r for _, r in torque_rows]).reshape(-1, len(TORQUES)),
        diagnostics=diag,
        plant_markers=tuple(sorted(markers[topics.PLANT_MARKERS.name], key=lambda m: m.stamp_s)),
        mocap_markers=tuple(sorted(markers[topics.MOCAP_MARKERS.name], key=lambda m: m.stamp_s)),
        metadata=dict(metadata or {}),
        source=source,
        run_status=status[1] if status is not None else {},
    )
    run.window()  # fail now, with one line, when nothing overlaps
    return run


def resolve_bag_dir(path: str | Path) -> Path:
    """The bag directory for ``path``: a bag directory, or a run directory holding ``bag/``.

    Raises ``BagReadError`` when neither exists.
    """
    p = Path(path)
    if (p / 'metadata.yaml').is_file():
        return p
    if (p / 'bag' / 'metadata.yaml').is_file():
        return p / 'bag'
    if not p.exists():
        raise BagReadError(f'{p}: no such bag')
    raise BagReadError(f'{p}: not a rosbag2 bag (no metadata.yaml)')


def load_run(bag_dir: str | Path) -> RunData:
    """Read a recorded run from a rosbag2 bag (MCAP), via ``gait_record.bag``.

    Args:
        bag_dir: the bag directory (``metadata.yaml`` + ``.mcap``), or a run directory that
            holds ``bag/``.

    Raises:
        BagReadError: unreadable bag, a required topic missing (``REQUIRED_TOPICS``), or no
            time overlap between plant, mocap and the step plans.
    """
    from gait_record import bag  # imported here: in-memory analysis needs no bag reader

    path = resolve_bag_dir(bag_dir)
    metadata = bag.bag_metadata(path)
    messages = bag.read_bag(path)  # raises BagReadError for an unreadable bag
    return run_from_messages(messages, metadata, source=str(path))


# -- drawing geometry and a known-answer run ------------------------------------------------
DRAWING_FRACTIONS = {'trunk': 0.30, 'thigh': 0.5208 - 0.2844, 'shin': 0.2844 - 0.0385}
"""Segment lengths as fractions of body height, for drawing only: thigh and shin from the
seed's joint heights (hip 0.5208 H, knee 0.2844 H, ankle 0.0385 H), trunk to C7 ~0.30 H."""


def stick_points(angles: NDArray[np.float64], height_m: float = 1.75,
                 hip_xz: tuple[float, float] = (0.0, 0.0)) -> dict[str, NDArray[np.float64]]:
    """Sagittal stick figure of one posture (x forward, z up), m.

    Args:
        angles: (5,) segment angles, order ``SEGMENTS`` (rad, DESIGN section 2 convention).
        height_m: body height setting the drawing lengths (``DRAWING_FRACTIONS``).
        hip_xz: where the hip joint is drawn.

    Returns:
        ``{'trunk': (2, 2), 'right_leg': (3, 2), 'left_leg': (3, 2)}`` polylines of
        ``(x, z)`` points: hip to C7; hip, knee, ankle.
    """
    a = dict(zip(SEGMENTS, np.asarray(angles, dtype=float), strict=True))
    hip = np.asarray(hip_xz, dtype=float)
    lt, la, lb = (DRAWING_FRACTIONS[k] * height_m for k in ('trunk', 'thigh', 'shin'))
    out = {'trunk': np.array([hip, hip + lt * np.array([-np.sin(a['trunk']),
                                                        np.cos(a['trunk'])])])}
    for side in ('right', 'left'):
        th, sh = a[f'{side}_thigh'], a[f'{side}_shin']
        knee = hip + la * np.array([np.sin(th), -np.cos(th)])
        ankle = knee + lb * np.array([np.sin(sh), -np.cos(sh)])
        out[f'{side}_leg'] = np.array([hip, knee, ankle])
    return out


def _markers(stamp_s: float, angles: NDArray[np.float64], hip_x: float, ns: str,
             rgba: tuple[float, float, float, float]) -> MarkerArrayRecord:
    strips = []
    for i, (_name, pts) in enumerate(sorted(stick_points(angles, 1.75, (hip_x, 0.92)).items())):
        xyz = np.column_stack([pts[:, 0], np.zeros(len(pts)), pts[:, 1]])
        strips.append(LineStrip(ns, i, xyz, rgba))
    return MarkerArrayRecord(stamp_s, tuple(strips))


def synthetic_messages(
    offset_rad: object = 0.0, amplitude_rad: object = 0.0, periods: int = 3,
    n_steps: int = 2, step_ns: int = 500_000_000, plant_dt_ns: int = 7_812_500,
    mocap_dt_ns: int = 8_333_333,
) -> tuple[list[Message], dict[str, str]]:
    """A known-answer run: ``(messages, metadata)`` as ``run_from_messages`` takes them.

    The mocap is a smooth walking-like pattern sampled every ``mocap_dt_ns``, from the first
    step (t = 0) to 0.1 s after the last. The plant is sampled every
    ``plant_dt_ns`` from 0 to the last step's end (excluded) and equals the mocap, linearly
    interpolated at its stamps, plus ``offset + amplitude * sin(2 pi periods t / T)`` per
    segment (T = ``n_steps * step_ns``). With whole periods and uniform plant samples the
    raw RMS of segment k is exactly ``sqrt(offset_k^2 + amplitude_k^2 / 2)``. Stamps are
    whole nanoseconds, so they survive a bag unchanged. Also: step plans (targets = mocap at
    each step end), reference, torques, MPC diagnostics (one failed solve) and markers.

    Args:
        offset_rad: scalar or (5,) offsets (rad), ``SEGMENTS`` order.
        amplitude_rad: scalar or (5,) sinusoid amplitudes (rad).
        periods: whole sinusoid periods over the simulated window.
        n_steps: steps of ``step_ns`` each, alternating right and left stance.
        step_ns: step duration (ns).
        plant_dt_ns: plant and control period (ns).
        mocap_dt_ns: capture period (ns).
    """
    offset = np.broadcast_to(np.asarray(offset_rad, dtype=float), (5,))
    amplitude = np.broadcast_to(np.asarray(amplitude_rad, dtype=float), (5,))
    total_ns = n_steps * step_ns
    gait_hz = 1e9 / (2 * step_ns)
    phase = np.array([0.0, 0.5, -0.5, 0.2, -0.8]) * np.pi
    base = np.radians([5.0, 5.0, 5.0, -10.0, -10.0])
    swing = np.radians([2.0, 25.0, 25.0, 30.0, 30.0])

    def pattern(t: NDArray[np.float64]) -> NDArray[np.float64]:
        return base + swing * np.sin(2 * np.pi * gait_hz * t[:, None] + phase)

    mocap_ns = np.arange(0, total_ns + 100_000_001, mocap_dt_ns)
    plant_ns = np.arange(0, total_ns, plant_dt_ns)
    tm, tp = mocap_ns / 1e9, plant_ns / 1e9
    mocap = pattern(tm)
    mocap_rates = np.gradient(mocap, tm, axis=0)
    series = AngleSeries(tm, mocap)
    at_plant = series.angles_at(tp)
    omega = 2 * np.pi * periods / (total_ns / 1e9)
    plant = at_plant + offset + amplitude * np.sin(omega * tp)[:, None]
    effort = np.cos(omega * tp)[:, None] * np.arange(1.0, 6.0)
    msgs: list[Message] = []
    js, fa, ma = topics.JOINT_STATE, topics.FLOAT64_MULTI_ARRAY, topics.MARKER_ARRAY
    for ns, ang, rate in zip(mocap_ns, mocap, mocap_rates, strict=True):
        msgs.append((topics.MOCAP_SEGMENT_ANGLES.name, js, int(ns),
                     JointStateRecord(ns / 1e9, SEGMENTS, ang, rate)))
    for k in range(n_steps):
        stance = Stance.RIGHT if k % 2 == 0 else Stance.LEFT
        t0_ns, t1_ns = k * step_ns, (k + 1) * step_ns
        z = series.angles_at(np.array([t0_ns, t1_ns]) / 1e9)
        plan = StepPlan(k, stance, t0_ns / 1e9, step_ns / 1e9, (t0_ns + step_ns // 8) / 1e9,
                        coordinates_from_segments(z[0], stance),
                        coordinates_from_segments(z[1], stance), np.zeros(5), np.zeros(5))
        msgs.append((topics.STEP_PLAN.name, fa, int(t0_ns), plan.to_record()))
    rng = np.random.default_rng(0)
    solves = failures = 0
    for i, (ns, ang, eff) in enumerate(zip(plant_ns, plant, effort, strict=True)):
        t = ns / 1e9
        msgs.append((topics.PLANT_SEGMENT_ANGLES.name, js, int(ns),
                     JointStateRecord(t, SEGMENTS, ang, np.zeros(5), eff)))
        msgs.append((topics.REFERENCE_SEGMENT_ANGLES.name, js, int(ns),
                     JointStateRecord(t, SEGMENTS, at_plant[i] * 1.1, np.zeros(5))))
        tau = 40.0 * np.sin(2 * np.pi * gait_hz * t + np.arange(6.0))
        msgs.append((topics.MPC_TORQUE_COMMAND.name, fa, int(ns),
                     MultiArrayRecord.flat(TORQUE_COMMAND, tau)))
        solves += 1
        status = SolveStatus.FAILED if i == len(plant_ns) // 3 else SolveStatus.SUCCESS
        failures += status == SolveStatus.FAILED
        step = int(ns // step_ns)
        horizon = int(((step + 1) * step_ns - ns) // plant_dt_ns)
        row = [t, 1.5 + rng.gamma(2.0, 0.4), 6 + i % 4, status, 1.0 / (1 + i), horizon, step,
               solves, failures, 0]
        msgs.append((topics.MPC_DIAGNOSTICS.name, fa, int(ns),
                     MultiArrayRecord.flat(MPC_DIAGNOSTICS, row)))
        if i % 4 == 0:
            hip_x = 1.2 * t
            msgs.append((topics.PLANT_MARKERS.name, ma, int(ns),
                         _markers(t, ang, hip_x, 'plant', (0.2, 0.4, 0.9, 1.0))))
            msgs.append((topics.MOCAP_MARKERS.name, ma, int(ns),
                         _markers(t, at_plant[i], hip_x, 'mocap', (0.1, 0.1, 0.1, 1.0))))
    metadata = {
        'mode': 'predictive', 'mocap': 'synthetic', 'parameter_set': 'default',
        'subject': json.dumps({'mass_kg': 70.0, 'height_m': 1.75}),
        'rate_hz': repr(1e9 / plant_dt_ns), 'software_version': 'synthetic',
        'config': json.dumps({'mpc': {'rate_hz': 1e9 / plant_dt_ns}}), 'realtime_factor': '2.5',
    }
    return msgs, metadata
