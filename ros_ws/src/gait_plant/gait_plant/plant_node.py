"""The plant node: integrates the model under the MPC's torques and drives the run's clock.

The plant owns the timing contract's clock (``gait_contract.timing``, DESIGN 6a).

Subscribes ``/gait/step_plan`` (latched; every plan kept), ``/gait/ready`` and
``/mpc/torque_command`` (six anatomical torques, order ``TORQUES``, stamped with their tick,
mapped to model inputs with the active step's stance). Once every node of
``clock.await_nodes`` is ready and the playback's plans are all here, it starts at the first
step's start posture: ``/gait/run_status`` says ``running``, ``/clock`` and the state are
published at the step's start. Then, tick by tick, it integrates one control interval with the
command of that tick held (zero-order hold), publishes ``/clock`` = the new tick's time and
``/plant/segment_angles`` (JointState:
names ``SEGMENTS``, position rad, velocity rad/s, effort = applied generalised torques ``Q`` in
N·m, anatomical order) and ``/plant/markers`` (stick figure, world REP-103: model x -> world
x, model y -> world z, right leg at y = -0.1 m, left at +0.1 m). At a step boundary (ticks
from ``gait_contract.schedule``, the rule the MPC uses too) the stance leg swaps. After the
last step's end state ``/gait/run_status`` says ``finished`` (with the ticks, held and late
commands) and the node publishes nothing more; a state outside the region of walking
(``gait_plant.fall``: non-finite, a segment past ``plant.fall.max_segment_angle_rad``, the hip
below ``plant.fall.min_hip_height_fraction`` leg lengths) ends the walk there as ``fell``
(with the reason). ``timing='lockstep'`` (default): the next tick
is integrated as soon as the command stamped with the current tick arrives, or after
``clock.deadline_s`` of wall time without it (the last command held, a missed deadline
counted); ``'realtime'``: a wall-clock timer at ``plant.rate_hz`` ends each tick: it
integrates the tick with the command fixed when the tick began (the newest one stamped at or
before it then), publishes the new state and fixes the next tick's command in the same way.
A malformed message is logged once and counted; the node never raises on bad input.

``phases`` (``gait_contract.schedule.PHASES``): ``'seed'`` integrates ``Plant`` (single
support, the swing-ankle torque zeroed); ``'double-support'`` (default) integrates
``gait_plant.double_support.DoubleSupportPlant``: every step is double support (trailing foot
on its toe, both legs loaded) until the plan's ``t_toe_off_s``, then single support, and the
stance change is its heel strike into the next double support, exactly as
``gait_mpc.double_support.simulate_phases`` runs it. In that mode the node also publishes, with
every state after an integrated interval, a ``/diagnostics`` status named ``plant`` (additive:
the contract's topics keep their layouts) whose values are ``DS_DIAGNOSTICS``: the phase, the
smallest vertical ground reactions at the trailing toe and the stance ankle over the interval
(N, positive = compressive; ``nan`` outside double support), and the running counts of toe
tension, heel and swing-ankle penetration samples. Level 1 (WARN) once any count is non-zero.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from gait_contract.errors import ConfigError
from gait_contract.joints import SEGMENTS, inputs_from_torques
from gait_contract.layouts import TORQUE_COMMAND
from gait_contract.node_api import (
    DEFAULT_STATUS_PERIOD_S,
    STATUS_PERIOD_KEY,
    NodeContext,
    WarnOnce,
    status_throttle,
)
from gait_contract.records import (
    ClockRecord,
    DiagnosticRecord,
    JointStateRecord,
    LineStrip,
    MarkerArrayRecord,
    StepPlan,
)
from gait_contract.schedule import (
    DOUBLE_SUPPORT,
    PHASES,
    active_plan,
    check_phases,
    decode_plan,
    quantise_plans,
    tick,
)
from gait_contract.threads import limit_blas_threads
from gait_contract.timing import (
    AWAIT_KEY,
    DEADLINE_KEY,
    DEFAULT_AWAIT,
    LOCKSTEP,
    TIMING_KEY,
    TIMINGS,
    CommandGate,
    announced_steps,
    check_timing,
    command_stamp,
    parse_node_list,
)
from gait_contract.topics import (
    CLOCK,
    DIAGNOSTICS,
    MPC_TORQUE_COMMAND,
    PLANT_MARKERS,
    PLANT_SEGMENT_ANGLES,
    READY,
    RUN_STATUS,
    STEP_PLAN,
)
from gait_model.config import ModelConfig
from gait_model.double_support import (
    FOOT_PARAMETERS,
    TOE_OFF_LEAD_FRACTION,
    TOE_OFF_LEAD_FRACTION_KEY,
    TOE_OFF_LEAD_KEY,
    TOE_OFF_LEAD_S,
    check_toe_off_lead,
    check_toe_off_lead_fraction,
    foot_geometry,
    heel_rocker_from,
)
from gait_plant.double_support import DoubleSupportPlant
from gait_plant.fall import FallLimits, fall_reason
from gait_plant.plant import Plant, PlantSettings

__all__ = ['DEFAULT_DEADLINE_S', 'DS_DIAGNOSTICS', 'FOOT_PARAMETERS', 'LEG_OFFSET_M',
           'TOE_OFF_LEAD_KEY', 'PlantNode', 'foot_geometry', 'stick_figure']

DS_DIAGNOSTICS: tuple[str, ...] = (
    'phase', 'toe_fy_min_n', 'stance_ry_min_n', 'tension_samples', 'heel_samples',
    'penetration_samples', 'max_constraint_m')
"""Value names of the plant's ``/diagnostics`` status in double-support mode: ``phase``
(``double_support`` / ``single_support`` at the published state), the smallest toe and
stance-ankle vertical ground reaction over the last interval (N; ``nan`` without a
double-support sample), the running counts of internal steps with the toe pulling, the heel
or the swing ankle below the ground, and the largest closed-chain residual (m)."""

DEFAULT_DEADLINE_S = 5.0
"""Lockstep deadline (wall s): far above any solve, so only a lost or dead MPC trips it."""


LEG_OFFSET_M = 0.1
"""Lateral offset of each leg's drawing from the midline (m)."""

_RGBA = {'right': (0.85, 0.25, 0.2, 1.0), 'left': (0.2, 0.4, 0.9, 1.0),
         'trunk': (0.5, 0.5, 0.5, 1.0)}


def stick_figure(points: Mapping[str, np.ndarray], stance_is_right: bool,
                 stamp_s: float, namespace: str = 'plant') -> MarkerArrayRecord:
    """Trunk and both legs as line strips in the world frame (REP-103, m).

    Args:
        points: ``gait_model.JOINT_POINTS`` -> model-plane point (2,) (x forward, y up).
        stance_is_right: the stance leg is the right one.
        stamp_s: stamp (s).
        namespace: marker namespace.
    """
    def world(p: np.ndarray, lateral: float) -> list[float]:
        return [float(p[0]), lateral, float(p[1])]

    stance = ['hip', 'stance_knee', 'stance_ankle']
    swing = ['hip', 'swing_knee', 'swing_ankle']
    right, left = (stance, swing) if stance_is_right else (swing, stance)
    strips = (
        LineStrip(namespace, 0, [world(points['hip'], 0.0), world(points['trunk_top'], 0.0)],
                  _RGBA['trunk']),
        LineStrip(namespace, 1, [world(points['hip'], -LEG_OFFSET_M),
                                 world(points['hip'], LEG_OFFSET_M)], _RGBA['trunk']),
        LineStrip(namespace, 2, [world(points[n], -LEG_OFFSET_M) for n in right],
                  _RGBA['right']),
        LineStrip(namespace, 3, [world(points[n], LEG_OFFSET_M) for n in left], _RGBA['left']),
    )
    return MarkerArrayRecord(stamp_s=float(stamp_s), strips=strips)


class PlantNode:
    """ROS-free plant node (``gait_contract.node_api``); the run's clock.

    Attributes:
        rate_hz: control rate (Hz).
        timing: ``'lockstep'`` or ``'realtime'`` (``gait_contract.timing``).
        plant: the integrating core.
        gate: which command holds over each tick (its ``held``, ``late`` counts).
        published: state messages sent.
        bad_messages: malformed inputs ignored.
        started: the clock runs.
        finished: the last step's end state has been published.
    """

    NAME: ClassVar[str] = 'plant'
    PARAMETERS: ClassVar[Mapping[str, Any]] = {**ModelConfig.PARAMETERS,
                                               **PlantSettings.PARAMETERS,
                                               'phases': PHASES[0], **FOOT_PARAMETERS,
                                               TOE_OFF_LEAD_KEY: TOE_OFF_LEAD_S,
                                               TOE_OFF_LEAD_FRACTION_KEY: TOE_OFF_LEAD_FRACTION,
                                               **FallLimits.PARAMETERS,
                                               TIMING_KEY: TIMINGS[0],
                                               DEADLINE_KEY: DEFAULT_DEADLINE_S,
                                               AWAIT_KEY: DEFAULT_AWAIT,
                                               STATUS_PERIOD_KEY: DEFAULT_STATUS_PERIOD_S}

    def __init__(self, ctx: NodeContext) -> None:
        limit_blas_threads()   # the loop's small linear algebra: one thread (gait_contract.threads)
        self._ctx = ctx
        self.phases = check_phases(ctx.parameter('phases'))
        self.timing = check_timing(ctx.parameter(TIMING_KEY))
        self.deadline_s = float(ctx.parameter(DEADLINE_KEY))
        if not (math.isfinite(self.deadline_s) and self.deadline_s >= 0.0):
            raise ConfigError(DEADLINE_KEY, self.deadline_s, 'a finite number >= 0 (s)')
        self.await_nodes = parse_node_list(ctx.parameter(AWAIT_KEY))
        self.settings = PlantSettings.from_parameters(ctx.parameter)
        self.rate_hz = self.settings.rate_hz
        model = ModelConfig.from_parameters(ctx.parameter).build()
        self.fall_limits = FallLimits.from_parameters(ctx.parameter)
        self._leg_m = float(model.params.La + model.params.Lb)
        self.fell: str | None = None
        """Why the walk left the region of walking (``gait_plant.fall``), or ``None``."""
        self.plant: Plant | DoubleSupportPlant
        self._pub_diag = None
        if self.phases == DOUBLE_SUPPORT:
            foot = foot_geometry(ctx.parameter, model.params.height_m)
            lead = check_toe_off_lead(ctx.parameter(TOE_OFF_LEAD_KEY))
            fraction = check_toe_off_lead_fraction(ctx.parameter(TOE_OFF_LEAD_FRACTION_KEY))
            rocker = heel_rocker_from(ctx.parameter, model.params.height_m, foot)
            self.plant = DoubleSupportPlant(model, self.settings, foot=foot,
                                            toe_off_lead_s=lead,
                                            toe_off_lead_fraction=fraction, rocker=rocker)
            self._pub_diag = ctx.create_publisher(DIAGNOSTICS)
        else:
            self.plant = Plant(model, self.settings)
        self.gate = CommandGate(self.timing, self.rate_hz)
        self._chosen: np.ndarray | None = None   # realtime: the command of the current tick
        self._plans: dict[int, StepPlan] = {}
        self._qplans: tuple[StepPlan, ...] = ()
        self._current: StepPlan | None = None
        self._ready: dict[str, dict[str, str]] = {}
        self._steps_expected: int | None = None   # as the playback announces
        self._waiting_since = 0.0
        self._warn_once = WarnOnce(ctx)
        self._status = status_throttle(ctx.parameter(STATUS_PERIOD_KEY))
        self._status_log: object = None   # the log and its length at the last status sent
        self._status_from = 0
        self.started = False
        self.finished = False
        self.published = 0
        self._pub_clock = ctx.create_publisher(CLOCK)
        self._pub_status = ctx.create_publisher(RUN_STATUS)
        self._pub_state = ctx.create_publisher(PLANT_SEGMENT_ANGLES)
        self._pub_markers = ctx.create_publisher(PLANT_MARKERS)
        self._publish_status('waiting')
        ctx.create_subscription(STEP_PLAN, self._on_plan)
        ctx.create_subscription(READY, self._on_ready)
        ctx.create_subscription(MPC_TORQUE_COMMAND, self._on_command)
        ctx.create_wall_timer(self.settings.period_s, self._on_wall)

    @property
    def missed_commands(self) -> int:
        """Control intervals integrated without their own command (the last one held)."""
        return self.gate.held

    @property
    def bad_messages(self) -> int:
        """Malformed inputs ignored."""
        return self._warn_once.count

    # -- callbacks ---------------------------------------------------------------------
    def _on_plan(self, record: Any) -> None:
        try:
            plan = decode_plan(record)
        except ValueError as err:
            self._warn_once('plan', f'ignoring a malformed step plan: {err}')
            return
        self._plans[plan.index] = plan
        self._qplans = quantise_plans(self._plans.values(), self.rate_hz)

    def _on_ready(self, record: Any) -> None:
        if getattr(record, 'message', '') == 'ready':
            self._ready[str(record.name)] = dict(record.values)
            steps = announced_steps(record)
            if steps is not None:
                self._steps_expected = steps

    def _on_command(self, record: Any) -> None:
        try:
            tau = np.asarray(record.data, dtype=float).reshape(-1)
        except (AttributeError, TypeError, ValueError) as err:
            self._warn_once('command', f'ignoring a malformed torque command: {err}')
            return
        if tau.size != TORQUE_COMMAND.size or not np.all(np.isfinite(tau)):
            self._warn_once('command', f'ignoring a torque command of {tau.size} values '
                            f'(expected {TORQUE_COMMAND.size} finite N·m)')
            return
        self.gate.offer(tau, command_stamp(record))
        while (self.timing == LOCKSTEP and self.started and not self.finished
               and self.gate.ready(self._tick())):
            self._advance()   # (again if the next tick's command came early)

    def _on_wall(self) -> None:
        if self.finished:
            return
        if not self.started:
            if self._can_start():
                self._start()
            return
        if self.timing != LOCKSTEP:
            self._advance()   # realtime: every period, whatever has arrived
        elif (self.deadline_s > 0
              and self._ctx.wall_s() - self._waiting_since >= self.deadline_s):
            self._ctx.log('warn', f'no torque command for t = {self.plant.t_s:.3f} s within '
                                  f'{self.deadline_s:g} s; holding the last one')
            self._advance()

    # -- the clock ---------------------------------------------------------------------
    def _tick(self) -> int:
        return tick(self.plant.t_s, self.rate_hz)

    def _can_start(self) -> bool:
        """Every awaited node is ready, the plans are all here, the graph is matched."""
        if not self._qplans or any(n not in self._ready for n in self.await_nodes):
            return False
        if self._steps_expected is not None and len(self._qplans) < self._steps_expected:
            return False
        ctx = self._ctx
        if 'mpc' in self.await_nodes and (ctx.subscription_count(PLANT_SEGMENT_ANGLES) < 1
                                          or ctx.publisher_count(MPC_TORQUE_COMMAND) < 1):
            return False
        return ctx.subscription_count(CLOCK) >= len(self.await_nodes)

    def _start(self) -> None:
        plan = self._qplans[0]
        self.plant.reset(plan)
        self.plant.t_s = tick(plan.t_start_s, self.rate_hz) / self.rate_hz
        self._current = plan
        self.started = True
        self._publish_status('running')
        self._pub_clock.publish(ClockRecord(self.plant.t_s))
        self._begin_tick()
        self._publish()
        self._choose()

    def _choose(self) -> None:
        """Realtime: fix the command of the tick that starts now (the newest one here)."""
        if self.timing != LOCKSTEP:
            self._chosen = self.gate.take(self._tick())[0]

    def _begin_tick(self) -> None:
        self.gate.begin(self._tick())
        self._waiting_since = self._ctx.wall_s()

    def _advance(self) -> None:
        """Integrate the current tick with its command, then publish the next tick."""
        current = self._current
        if current is None:
            return
        k = self._tick()
        if self.timing == LOCKSTEP or self._chosen is None:
            tau, _ = self.gate.take(k)
        else:
            tau = self._chosen   # fixed when the tick began (realtime)
        double = isinstance(self.plant, DoubleSupportPlant)
        w = inputs_from_torques(tau, current.stance)
        if not double:  # (the double-support plant zeroes P2 itself after toe off)
            w[5] = 0.0  # no swing-ankle torque in single support
        self.plant.advance(w, 1.0 / self.rate_hz)
        self.plant.t_s = (k + 1) / self.rate_hz
        nxt = active_plan(self._qplans, self.plant.t_s, self.rate_hz)
        if nxt is None:
            self.finished = True
        elif nxt.index != current.index:
            if isinstance(self.plant, DoubleSupportPlant):
                self.plant.change_stance(nxt.stance, nxt)
            else:
                self.plant.change_stance(nxt.stance)
            self._current = nxt
        state, points = self.plant.segment_state(), self.plant.joint_points()  # once a tick
        if not self.finished:
            self._check_fall(state[0], points)
        self._pub_clock.publish(ClockRecord(self.plant.t_s))
        if not self.finished:
            self._begin_tick()
        self._publish(state, points)
        if isinstance(self.plant, DoubleSupportPlant):
            self._publish_diagnostics(self.plant)
        if self.fell is not None:
            self._publish_status('fell')
        elif self.finished:
            self._publish_status('finished')
        else:
            self._choose()

    def _check_fall(self, angles: np.ndarray, points: Mapping[str, np.ndarray]) -> None:
        """End the walk as fallen once the state leaves the region of walking."""
        hip = float(points['hip'][1] - self.plant.stance_ankle[1])
        reason = fall_reason(self.plant.x, angles, hip, self._leg_m, self.fall_limits)
        if reason is not None:
            self.fell = reason
            self.finished = True
            self._ctx.log('warn', f'the walk fell at t = {self.plant.t_s:.3f} s: {reason}; '
                                  'ending it')

    def _publish_status(self, state: str) -> None:
        gate = self.gate
        self._pub_status.publish(DiagnosticRecord(
            stamp_s=self.plant.t_s, name='run', level=1 if gate.held else 0, message=state,
            hardware_id='gait_plant', values=(
                ('timing', self.timing), ('phases', self.phases),
                ('rate_hz', repr(float(self.rate_hz))),
                ('ticks', str(self.published - 1 if self.started else 0)),
                ('held_commands', str(gate.held)), ('late_commands', str(gate.late)),
                ('deadline_s', repr(self.deadline_s)),
                *((('fell', self.fell),) if self.fell is not None else ()))))

    def _publish(self, state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                 points: Mapping[str, np.ndarray] | None = None) -> None:
        angles, rates, efforts = self.plant.segment_state() if state is None else state
        stamp = self.plant.t_s
        self._pub_state.publish(JointStateRecord(
            stamp_s=stamp, names=SEGMENTS, position=angles, velocity=rates, effort=efforts))
        self._pub_markers.publish(stick_figure(
            self.plant.joint_points() if points is None else points,
            self.plant.stance.label == 'right', stamp))
        self.published += 1

    def _publish_diagnostics(self, plant: DoubleSupportPlant) -> None:
        """The double-support status: on a change, at the end, else once a status period.

        The contact-force minima are those of every internal step since the last status
        sent (nothing between two statuses is lost); the counts are the run's.
        """
        if self._pub_diag is None:
            return
        log = plant.log
        counts = (log.tension_samples, log.heel_samples, plant.penetration.samples)
        bad = any(counts)
        level = 1 if bad else 0
        message = (f'{plant.phase.replace("_", " ")}'
                   + (' (toe tension or ground penetration)' if bad else ''))
        final = self.finished or self.fell is not None
        if not (self._status.due(plant.t_s, level, message) or final):
            return
        since = self._status_from if self._status_log is log else 0
        self._status_log, self._status_from = log, len(log.times_s)
        toe = np.array(log.toe_force[since:]).reshape(-1, 2)
        stance = np.array(log.stance_force[since:]).reshape(-1, 2)
        values = (plant.phase,
                  repr(float(toe[:, 1].min())) if toe.size else repr(math.nan),
                  repr(float(stance[:, 1].min())) if stance.size else repr(math.nan),
                  *(str(int(c)) for c in counts), repr(float(log.max_constraint_m)))
        self._pub_diag.publish(DiagnosticRecord(
            stamp_s=plant.t_s, name='plant', level=level, message=message,
            hardware_id='gait_plant', values=tuple(zip(DS_DIAGNOSTICS, values, strict=True))))

    def close(self) -> None:
        """Nothing to release (idempotent)."""
