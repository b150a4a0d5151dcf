"""The MPC node: one end-point NMPC solve per plant state (the plant's timer is the clock).

Subscribes ``/gait/step_plan`` (latched; every plan kept) and ``/plant/segment_angles``. For
each plant state it finds the active step (``gait_contract.schedule``, the same rule as the
plant), maps the anatomical angles and rates to that step's model coordinates, solves
(``EndpointMpc``) and publishes:

* ``/mpc/torque_command``: six torques (N·m), layout ``TORQUE_COMMAND`` (anatomical order);
* ``/mpc/prediction``: rows = horizon knots, columns ``PREDICTION_COLUMNS`` (t in s, then the
  predicted segment angles in rad, anatomical order);
* ``/mpc/diagnostics``: one ``MPC_DIAGNOSTICS`` row (stamp, solve ms, iterations, status,
  cost, horizon, step index, solves, failures, deadline misses);
* ``/diagnostics``: the same as a ``DiagnosticRecord`` (level 0 OK, 1 WARN for acceptable or
  late solves, 2 ERROR for a failed solve whose last plan was held).

The command is stamped with its tick (``gait_contract.timing``): ``timing='lockstep'``
(default) solves from the received state and stamps the command with the state's tick;
``'realtime'`` compensates one period of computation delay: it predicts the state one period
ahead (``DelayCompensation``: the plant model integrated over the period with the command the
plant holds over the current tick, as far as the MPC can tell from when it sent its commands,
through the heel strike if the step changes there),
solves from that and stamps the command with the next tick (a state whose tick the plant's
clock has already passed is skipped: its answer would be late; counted in
``stale_states``; and a real-time iteration that fails its check is used as it is, or the last
plan held, never followed by a full solve: ``EndpointMpc.rti_fallback`` off); its first
command (the first step's start tick, from the step's planned start state) is sent before it
reports ready. A
second state with the same stamp gets the last command again without a new solve. After the
last step's end nothing is published. It reports ``/gait/ready`` once it holds every plan
the playback announced (and the captured boundaries its reference needs), has presolved them
and its command is matched with a subscriber. ``mode='tracking'`` additionally tracks the capture
frames (clearly not predictive), received from the playback on ``/mocap/capture_frames``, to
which only a tracking MPC subscribes; ``mode='predictive'`` (default) uses only
the plans' boundary values, durations and the subject's anthropometrics.

``phases`` (``gait_contract.schedule.PHASES``): ``'double-support'`` (default) solves with
``gait_mpc.double_support.DoubleSupportMpc`` (double support until the plan's
``t_toe_off_s``, then single support; a real-time iteration with IPOPT presolves; its
``mpc.double_support.*`` and foot parameters), aiming at ``phase_target`` end rates, exactly
as ``simulate_phases`` does; the torque command then carries the trailing ankle torque in
double support. ``'seed'`` solves with ``EndpointMpc`` (single support, stance ankle pinned,
the thesis' model). Double support has no tracking mode (``ConfigError``). Its optional
reference (tracked with ``mpc.double_support.tracking_weight`` on ``tracking_coordinates``) is
``gait_mpc.double_support.boundary_reference`` of ``double_support.reference``: ``'fd'``
(default) the capture's boundary states with its finite-difference rates at the heel strikes
(received on ``/gait/captured_boundaries`` from the playback: boundary values only,
predictive; the MPC never opens the capture file in predictive mode), ``'landing'`` the
received plans, ``'none'`` no reference.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from gait_contract.errors import ConfigError
from gait_contract.joints import (
    SEGMENTS,
    coordinates_from_segments,
    inputs_from_torques,
    segments_from_coordinates,
    torques_from_inputs,
)
from gait_contract.layouts import (
    CAPTURE_COLUMNS,
    MPC_DIAGNOSTICS,
    PREDICTION_COLUMNS,
    TORQUE_COMMAND,
    SolveStatus,
)
from gait_contract.node_api import (
    DEFAULT_STATUS_PERIOD_S,
    STATUS_PERIOD_KEY,
    NodeContext,
    WarnOnce,
    status_throttle,
)
from gait_contract.records import DiagnosticRecord, MultiArrayRecord, StepPlan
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
    REALTIME,
    TIMING_KEY,
    TIMINGS,
    announced_steps,
    check_timing,
    command_record,
    command_tick,
    ready_record,
)
from gait_contract.topics import (
    CAPTURE_FRAMES,
    CAPTURED_BOUNDARIES,
    DIAGNOSTICS,
    MPC_PREDICTION,
    MPC_TORQUE_COMMAND,
    PLANT_SEGMENT_ANGLES,
    READY,
    STEP_PLAN,
)
from gait_contract.topics import MPC_DIAGNOSTICS as MPC_DIAGNOSTICS_TOPIC
from gait_model.config import ModelConfig
from gait_mpc.double_support import (
    DoubleSupportMpc,
    DoubleSupportSettings,
    boundary_reference,
    phase_target,
)
from gait_mpc.endpoint_mpc import EndpointMpc, SolveResult
from gait_mpc.settings import MpcSettings
from gait_mpc.targets import nominal_start_state, terminal_target

__all__ = ['DS_REFERENCES', 'DelayCompensation', 'MpcNode']

DS_REFERENCES: tuple[str, ...] = ('fd', 'landing', 'none')
"""Values of ``double_support.reference`` (the double-support MPC's boundary reference)."""

_LEVEL = {SolveStatus.SUCCESS: 0, SolveStatus.ACCEPTABLE: 1, SolveStatus.LATE: 1,
          SolveStatus.FAILED: 2}
_STATUS_TEXT = {SolveStatus.SUCCESS: 'solved', SolveStatus.ACCEPTABLE: 'acceptable',
                SolveStatus.LATE: 'solved late', SolveStatus.FAILED: 'failed, plan held'}


class DelayCompensation:
    """The state one control period ahead, for ``timing='realtime'`` (DESIGN 6a).

    The nominal model (the plant's, default ``PlantSettings`` at the MPC's rate; the
    double-support plant in that mode) integrated over one period from the received state
    with the command already sent for that tick, through the heel strike when the next tick
    belongs to the next step. Returns the state in the next tick's step coordinates.
    """

    def __init__(self, model: Any, rate_hz: float, mpc: EndpointMpc | DoubleSupportMpc
                 ) -> None:
        from gait_plant.double_support import DoubleSupportPlant
        from gait_plant.plant import Plant, PlantSettings

        settings = PlantSettings(rate_hz=rate_hz)
        self.rate_hz = rate_hz
        self.plant: Plant | DoubleSupportPlant
        if isinstance(mpc, DoubleSupportMpc):
            self.plant = DoubleSupportPlant(model, settings, foot=mpc.ds.foot,
                                            toe_off_lead_s=mpc.ds_settings.toe_off_lead_s,
                                            toe_off_lead_fraction=(
                                                mpc.ds_settings.toe_off_lead_fraction),
                                            rocker=mpc.rocker)
        else:
            self.plant = Plant(model, settings)

    def predict(self, x: np.ndarray, plan: StepPlan, t_s: float, tau: np.ndarray,
                nxt: StepPlan) -> np.ndarray:
        """``x`` (coordinates of ``plan``) at ``t_s`` -> the state at ``t_s + 1/rate``."""
        from gait_plant.double_support import DoubleSupportPlant

        plant = self.plant
        w = inputs_from_torques(tau, plan.stance)
        if isinstance(plant, DoubleSupportPlant):
            plant.resume(x, plan, t_s)
        else:
            plant.set_state(x, plan.stance, t_s)
            w[5] = 0.0
        plant.advance(w, 1.0 / self.rate_hz)
        if nxt.index != plan.index:
            if isinstance(plant, DoubleSupportPlant):
                plant.change_stance(nxt.stance, nxt)
            else:
                plant.change_stance(nxt.stance)
        return plant.x.copy()


class MpcNode:
    """ROS-free MPC node (``gait_contract.node_api``).

    Attributes:
        phases: the phase mode (``'seed'`` or ``'double-support'``).
        mpc: the controller core, ``EndpointMpc`` or ``DoubleSupportMpc`` (its ``solves``,
            ``failures``, ``deadline_misses`` count).
        results: the last solve result.
        bad_messages: malformed inputs ignored.
    """

    NAME: ClassVar[str] = 'mpc'
    PARAMETERS: ClassVar[Mapping[str, Any]] = {
        **ModelConfig.PARAMETERS, **MpcSettings.PARAMETERS,
        'phases': PHASES[0],
        'double_support.reference': DS_REFERENCES[0], **DoubleSupportSettings.PARAMETERS,
        TIMING_KEY: TIMINGS[0], STATUS_PERIOD_KEY: DEFAULT_STATUS_PERIOD_S,
    }

    def __init__(self, ctx: NodeContext) -> None:
        limit_blas_threads()   # the loop's small linear algebra: one thread (gait_contract.threads)
        self._ctx = ctx
        self.phases = check_phases(ctx.parameter('phases'))
        self.timing = check_timing(ctx.parameter(TIMING_KEY))
        self.settings = MpcSettings.from_parameters(ctx.parameter)
        config = ModelConfig.from_parameters(ctx.parameter)
        model = config.build()
        self.mpc: EndpointMpc | DoubleSupportMpc
        self.ds_settings: DoubleSupportSettings | None = None
        self.ds_reference = 'none'
        if self.phases == DOUBLE_SUPPORT:
            if self.settings.mode == 'tracking':
                raise ConfigError('mode', 'tracking', 'predictive with phases=double-support '
                                  '(the double-support MPC has no tracking mode)')
            self.ds_settings = DoubleSupportSettings.from_parameters(ctx.parameter)
            self.ds_reference = str(ctx.parameter('double_support.reference'))
            if self.ds_reference not in DS_REFERENCES:
                raise ConfigError('double_support.reference', self.ds_reference,
                                  ' or '.join(DS_REFERENCES))
            self.mpc = DoubleSupportMpc(model, self.settings, self.ds_settings)
            self.settings = self.mpc.settings   # the solver it really uses (ipopt for fatrop)
            ctx.log('info', f'phases={DOUBLE_SUPPORT}: double support until toe off, then '
                            f'single support ({self.settings.solver})')
        else:
            reference = None
            if self.settings.mode == 'tracking':
                reference = self._capture_reference
                ctx.log('info', 'mode=tracking: the MPC tracks the captured frames on every '
                                'coordinate (not predictive)')
            self.mpc = EndpointMpc(model, self.settings, reference=reference)
        self.rate_hz = self.settings.rate_hz
        self._status = status_throttle(ctx.parameter(STATUS_PERIOD_KEY))
        self.delay = (DelayCompensation(model, self.rate_hz, self.mpc)
                      if self.timing == REALTIME else None)
        if self.delay is not None:
            self.mpc.rti_fallback = False   # realtime: no control step waits for a full solve
        self._captured: dict[int, StepPlan] = {}
        self._capture: tuple[np.ndarray, np.ndarray] | None = None   # tracking: (t, angles)
        self._steps_expected: int | None = None
        self._sent: tuple[int, np.ndarray] | None = None   # (tick, torques) last sent
        self._history: deque[tuple[int, int, np.ndarray]] = deque(maxlen=8)
        """Realtime: ``(tick it is for, clock tick when sent, torques)`` of the last commands."""
        self.ready = False
        self.stale_states = 0
        """Realtime: states skipped because the plant's clock had passed them."""
        self._plans: dict[int, StepPlan] = {}
        self._qplans: tuple[StepPlan, ...] = ()
        self._targets: dict[int, tuple[StepPlan, StepPlan]] = {}   # index -> (plan, target)
        self._last: tuple[int, np.ndarray] | None = None
        self._prepared: set[int] = set()
        self._warn_once = WarnOnce(ctx)
        self.result: SolveResult | None = None
        self._pub_torque = ctx.create_publisher(MPC_TORQUE_COMMAND)
        self._pub_prediction = ctx.create_publisher(MPC_PREDICTION)
        self._pub_diag = ctx.create_publisher(MPC_DIAGNOSTICS_TOPIC)
        self._pub_ros_diag = ctx.create_publisher(DIAGNOSTICS)
        self._pub_ready = ctx.create_publisher(READY)
        ctx.create_subscription(STEP_PLAN, self._on_plan)
        ctx.create_subscription(CAPTURED_BOUNDARIES, self._on_captured)
        if self.settings.mode == 'tracking':   # (a predictive MPC never sees the frames)
            ctx.create_subscription(CAPTURE_FRAMES, self._on_capture_frames)
        ctx.create_subscription(READY, self._on_ready)
        ctx.create_subscription(PLANT_SEGMENT_ANGLES, self._on_state)
        ctx.create_wall_timer(0.05, self._check_ready)

    @property
    def _needs_captured(self) -> bool:
        return (self.ds_settings is not None and self.ds_reference == 'fd'
                and self.ds_settings.tracking_weight > 0)

    def _on_ready(self, record: Any) -> None:
        if getattr(record, 'name', '') != 'mocap_playback':
            return
        steps = announced_steps(record)
        if steps is None:
            self._warn_once('ready', 'ignoring a playback ready message without steps')
            return
        self._steps_expected = steps
        self._check_ready()

    def _on_captured(self, record: Any) -> None:
        try:
            plan = decode_plan(record)
        except ValueError as err:
            self._warn_once('captured', f'ignoring a malformed captured boundary: {err}')
            return
        self._captured[plan.index] = plan
        if self._needs_captured and isinstance(self.mpc, DoubleSupportMpc):
            ds = self.mpc.ds_settings
            self.mpc.reference = boundary_reference(
                tuple(self._captured.values()), swing_fraction=ds.swing_fraction,
                stance_delay=ds.stance_delay)
        self._check_ready()

    def _on_capture_frames(self, record: Any) -> None:
        try:
            table = np.asarray(record.as_table(), dtype=float).reshape(-1, len(CAPTURE_COLUMNS))
        except (AttributeError, TypeError, ValueError) as err:
            self._warn_once('frames', f'ignoring malformed capture frames: {err}')
            return
        if table.shape[0] < 2 or not np.all(np.isfinite(table)):
            self._warn_once('frames', 'ignoring capture frames that are too few or not finite')
            return
        self._capture = (table[:, 0], table[:, 1:])
        self._check_ready()

    def _capture_reference(self, times_s: np.ndarray, plan: StepPlan) -> np.ndarray:
        """TRACKING MODE ONLY: the captured segment angles at ``times_s`` (run clock).

        Linearly interpolated, in the model coordinates of ``plan``'s stance leg.
        """
        if self._capture is None:
            raise RuntimeError('tracking mode: no capture frames received yet')
        t_file, angles = self._capture
        t = np.asarray(times_s, dtype=float)
        theta = np.stack([np.interp(t, t_file, angles[:, j]) for j in range(len(SEGMENTS))],
                         axis=-1)
        return coordinates_from_segments(theta, plan.stance)

    def _check_ready(self) -> None:
        """Publish ``/gait/ready`` once every plan is here, presolved and matched."""
        n = self._steps_expected
        if self.ready or n is None or len(self._plans) < n:
            return
        if self._needs_captured and len(self._captured) < n:
            return
        if self.settings.mode == 'tracking' and self._capture is None:
            return
        ctx = self._ctx
        if (ctx.subscription_count(MPC_TORQUE_COMMAND) < 1
                or ctx.publisher_count(PLANT_SEGMENT_ANGLES) < 1):
            return
        if self.settings.presolve:
            self._prepare_all()
        if self.timing == REALTIME and self._qplans:
            self._first_command(self._qplans[0])
        self.ready = True
        self._pub_ready.publish(ready_record(ctx.name, float(ctx.now_s()),
                                             solver=self.settings.solver,
                                             mode=self.settings.mode, phases=self.phases,
                                             timing=self.timing))

    def _first_command(self, plan: StepPlan) -> None:
        """Realtime: the command of the first tick, from the step's planned start state."""
        k = tick(plan.t_start_s, self.rate_hz)
        x = np.concatenate([plan.z0, plan.dz0])
        if isinstance(self.mpc, DoubleSupportMpc):   # (a rolling foot: as the plant starts)
            x = self.mpc.start_state(plan, x)
        self._solve_and_publish(k, x, plan, before_start=True)

    @property
    def bad_messages(self) -> int:
        """Malformed inputs ignored."""
        return self._warn_once.count

    def _on_plan(self, record: Any) -> None:
        try:
            plan = decode_plan(record)
        except ValueError as err:
            self._warn_once('plan', f'ignoring a malformed step plan: {err}')
            return
        self._plans[plan.index] = plan
        self._qplans = quantise_plans(self._plans.values(), self.rate_hz)
        self._targets.clear()   # a new plan can change the next step of any step
        if isinstance(self.mpc, DoubleSupportMpc) and self.ds_reference == 'landing':
            ds = self.mpc.ds_settings
            self.mpc.reference = boundary_reference(
                tuple(self._plans.values()), swing_fraction=ds.swing_fraction,
                stance_delay=ds.stance_delay)
        self._check_ready()

    def _target(self, plan: StepPlan) -> StepPlan:
        """The end state the MPC aims at for ``plan`` (built once per plan and plan set)."""
        cached = self._targets.get(plan.index)
        if cached is not None and cached[0] is plan:
            return cached[1]
        target = self._build_target(plan)
        self._targets[plan.index] = (plan, target)
        return target

    def _build_target(self, plan: StepPlan) -> StepPlan:
        later = [p for p in self._qplans if p.t_start_s > plan.t_start_s]
        nxt = min(later, key=lambda p: p.t_start_s) if later else None
        if self.ds_settings is not None:
            return phase_target(plan, nxt, self.ds_settings.target)
        return terminal_target(plan, nxt, self.settings.landing, self.mpc.model)

    def _prepare_all(self) -> None:
        """Warm starts of every known step (``EndpointMpc.prepare``), once, off the clock."""
        previous = None
        for plan in self._qplans:
            target = self._target(plan)
            if plan.index not in self._prepared:
                self.mpc.prepare(target, nominal_start_state(target, previous))
                self._prepared.add(plan.index)
            previous = target

    def _state_vector(self, record: Any) -> tuple[np.ndarray, np.ndarray] | None:
        try:
            names = tuple(record.names)
            pos = np.asarray(record.position, dtype=float)
            vel = np.asarray(record.velocity, dtype=float)
            order = [names.index(n) for n in SEGMENTS]
        except (AttributeError, TypeError, ValueError) as err:
            self._warn_once('state', f'ignoring a plant state without the segments: {err}')
            return None
        if pos.size != len(names) or vel.size != len(names):
            self._warn_once('state', 'ignoring a plant state without positions and velocities')
            return None
        theta, omega = pos[order], vel[order]
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(omega))):
            self._warn_once('state', 'ignoring a non-finite plant state')
            return None
        return theta, omega

    def _on_state(self, record: Any) -> None:
        t = float(record.stamp_s)
        plan = active_plan(self._qplans, t, self.rate_hz)
        if plan is None:
            return
        k = tick(t, self.rate_hz)
        if self._last is not None and self._last[0] == k:
            kc, tau = self._sent if self._sent is not None else (k, self._last[1])
            self._pub_torque.publish(command_record(tau, kc / self.rate_hz))
            return
        state = self._state_vector(record)
        if state is None:
            return
        theta, omega = state
        x = np.concatenate([coordinates_from_segments(theta, plan.stance),
                            coordinates_from_segments(omega, plan.stance)])
        if (self.settings.presolve and len(self._prepared) < len(self._qplans)
                and any(p.index not in self._prepared for p in self._qplans)):
            self._prepare_all()
        kc = command_tick(k, self.timing)
        if self.delay is not None and tick(float(self._ctx.now_s()), self.rate_hz) > k:
            # realtime, and the plant has moved on: an answer would come after its tick
            self.stale_states += 1
            self._warn_once('stale', f'skipping the state of t = {t:.3f} s: the plant is at '
                                     f't = {self._ctx.now_s():.3f} s (the MPC is behind)',
                            count=False)   # (not malformed)
            return
        if self.delay is not None:   # realtime: solve for the next tick from its prediction
            nxt = active_plan(self._qplans, kc / self.rate_hz, self.rate_hz)
            if nxt is None:
                self._last = (k, np.zeros(0))
                return   # the walk ends at the next tick: no command is needed
            x = self.delay.predict(x, plan, t, self._applied_at(k), nxt)
            plan = nxt
        self._last = (k, self._solve_and_publish(kc, x, plan))

    def _applied_at(self, k: int) -> np.ndarray:
        """Realtime: the command the plant holds over tick ``k``, as far as the MPC can tell.

        The plant fixes it when its clock reaches ``t_k``: the newest command stamped at or
        before ``k`` that it had by then, i.e. one sent while the clock was still before
        ``t_k`` (a late one was held back; zeros before the first).
        """
        known = [(kc, tau) for kc, sent, tau in self._history if kc <= k and sent < k]
        if not known:
            return np.zeros(len(TORQUE_COMMAND.fields))
        return max(known, key=lambda item: item[0])[1]

    def _solve_and_publish(self, kc: int, x: np.ndarray, plan: StepPlan, *,
                           before_start: bool = False) -> np.ndarray:
        """Solve at tick ``kc`` from ``x`` (coordinates of ``plan``); publish, stamped ``kc``.

        Returns the six torques sent (N·m, order ``TORQUES``).
        """
        t = kc / self.rate_hz
        target = self._target(plan)
        result = self.mpc.solve(t, x, target)
        self.result = result
        tau = torques_from_inputs(result.w, plan.stance)
        self._sent = (kc, tau)
        sent = kc - 1 if before_start else tick(float(self._ctx.now_s()), self.rate_hz)
        self._history.append((kc, sent, tau))
        self._pub_torque.publish(command_record(tau, t))
        rows = np.column_stack([result.prediction_times_s,
                                segments_from_coordinates(result.prediction, plan.stance)])
        self._pub_prediction.publish(MultiArrayRecord.table('knot', PREDICTION_COLUMNS, rows))
        m = self.mpc
        diag = [t, 1e3 * result.solve_time_s, result.iterations, result.status, result.cost,
                result.horizon, plan.index, m.solves, m.failures, m.deadline_misses]
        self._pub_diag.publish(MultiArrayRecord.flat(MPC_DIAGNOSTICS, diag))
        level = _LEVEL.get(result.status, 2)
        message = (f'{_STATUS_TEXT.get(result.status, "unknown")} '
                   f'({result.solver_status or "no solve"})')
        if self._status.due(t, level, message):
            values = tuple((name, repr(float(v))) for name, v in
                           zip(MPC_DIAGNOSTICS.fields, diag, strict=True))
            self._pub_ros_diag.publish(DiagnosticRecord(
                stamp_s=t, name='mpc', level=level, message=message, hardware_id='gait_mpc',
                values=values + (('solver', self.settings.solver), ('phases', self.phases),
                                 ('timing', self.timing))))
        return tau

    def close(self) -> None:
        """Nothing to release (idempotent)."""
