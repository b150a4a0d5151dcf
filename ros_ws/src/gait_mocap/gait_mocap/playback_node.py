"""The mocap playback node (ROS-free, ``gait_contract.node_api``): step plans and the capture.

At construction it loads the file (or the bundled default gait when ``mocap_file`` is empty),
plans the steps with the model's segment lengths (``gait_model.config.ModelConfig``) and
publishes every step plan once on ``/gait/step_plan`` (transient-local, so late subscribers
get them). A timer at the output rate then publishes, for every sample of the simulated window
whose run-clock stamp has been reached, ``/mocap/segment_angles`` (position rad, velocity
rad/s, names ``SEGMENTS``) and, if ``publish_markers``, a ``/mocap/markers`` stick figure.
It also publishes, latched, ``/gait/captured_boundaries``: per step the capture's own
heel-strike states with their finite-difference rates (``captured_boundary_plans``; boundary
values only), which the double-support MPC's reference needs, ``/mocap/capture_frames``
(every frame at once, for the MPC's tracking mode only), so that no other node opens the
capture file, and ``/gait/ready`` once all is sent, with the number of steps (``steps``) and
the run's description for the recorder's bag metadata (``mocap`` file name, ``mass_kg``,
``height_m``, ``parameter_set``).
The run clock is the runtime clock minus its value at construction; run time 0 is the first
step's heel strike (mocap time ``schedule.t0_s``). After the window it publishes nothing.

With ``phases='double-support'`` (default) the published plans are the schedule's plans
with boundary rates consistent with both contacts of double support
(``gait_model.double_support.landing_plans``, mode ``double_support.landing``, default
``'braced'``): the captured heel strikes mapped through a rigid landing impact, using only
boundary values (the capture's hip velocity and finite-difference rates at the heel
strikes). The trailing foot is the one the plant and the MPC use
(``gait_model.double_support.FOOT_PARAMETERS``). With ``'seed'`` they are the
schedule's pinned-foot plans.

A bad file or setting raises ``GaitInputError`` from the constructor (it is configuration,
not a message: ``gait-sim run`` turns it into one line and exit code 2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from gait_contract.errors import ConfigError, GaitInputError
from gait_contract.joints import SEGMENTS
from gait_contract.layouts import CAPTURE_COLUMNS
from gait_contract.node_api import NodeContext
from gait_contract.records import MultiArrayRecord, StepPlan
from gait_contract.schedule import DOUBLE_SUPPORT, PHASES, check_phases
from gait_contract.timing import ready_record
from gait_contract.topics import (
    CAPTURE_FRAMES,
    CAPTURED_BOUNDARIES,
    MOCAP_MARKERS,
    MOCAP_SEGMENT_ANGLES,
    READY,
    STEP_PLAN,
)
from gait_mocap.playback import (
    Playback,
    double_support_plans,
    load_schedule,
    walking_warnings,
)
from gait_mocap.steps import captured_boundary_plans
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

__all__ = ['LANDING_MODES', 'PlaybackNode']

LANDING_MODES: tuple[str, ...] = ('braced', 'impact', 'fd')
"""Values of ``double_support.landing`` (``gait_model.double_support.LANDINGS``)."""


class PlaybackNode:
    """Plays motion capture (or the default gait) into the graph.

    Parameters (``PARAMETERS``): ``mocap_file`` (``''`` = default gait), ``steps`` (number of
    steps, 0 = all), ``first_step``, ``rate_hz`` (0.0 = capture rate), ``unit`` (``''`` =
    detect), ``publish_markers``, ``phases`` (``'seed'`` or ``'double-support'``),
    ``double_support.landing`` (one of ``LANDING_MODES``), plus ``ModelConfig.PARAMETERS``
    (subject and model, for the segment lengths the boundary velocities are made consistent
    with) and the foot ``FOOT_PARAMETERS`` (double support only).

    Attributes:
        plans: the published step plans (run clock).
        kinematics, events, schedule: what ``load_schedule`` returned.
        playback: the sample stream.
    """

    NAME: ClassVar[str] = 'mocap_playback'
    PARAMETERS: ClassVar[dict[str, Any]] = {
        'mocap_file': '',
        'steps': 2,
        'first_step': 0,
        'rate_hz': 0.0,
        'unit': '',
        'publish_markers': True,
        'phases': PHASES[0],
        'double_support.landing': LANDING_MODES[0],
        **ModelConfig.PARAMETERS,
        **FOOT_PARAMETERS,
        TOE_OFF_LEAD_KEY: TOE_OFF_LEAD_S,
        TOE_OFF_LEAD_FRACTION_KEY: TOE_OFF_LEAD_FRACTION,
    }

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        self.phases = check_phases(ctx.parameter('phases'))
        landing = str(ctx.parameter('double_support.landing'))
        if landing not in LANDING_MODES:
            raise ConfigError('double_support.landing', landing, ' or '.join(LANDING_MODES))
        config = ModelConfig.from_parameters(ctx.parameter)
        params = config.parameters()
        self.kinematics, self.events, self.schedule = load_schedule(
            str(ctx.parameter('mocap_file')),
            steps=int(ctx.parameter('steps')),
            first_step=int(ctx.parameter('first_step')),
            thigh_length_m=float(params.La),
            shin_length_m=float(params.Lb),
            unit=str(ctx.parameter('unit')) or None,
        )
        for warning in walking_warnings(self.kinematics.angles, SEGMENTS):
            ctx.log('warn', f'{self.kinematics.source}: {warning}')
        self.playback = Playback(self.kinematics, self.schedule, float(ctx.parameter('rate_hz')))
        self.plans: tuple[StepPlan, ...] = self.schedule.plans
        if self.phases == DOUBLE_SUPPORT:
            foot = foot_geometry(ctx.parameter, params.height_m)
            # the heel rocker: with a roll that starts with a rate the captured heel strikes
            # land rolling (the landing ankle's b'), as the plant's heel strike does
            rocker = heel_rocker_from(ctx.parameter, params.height_m, foot)
            self.plans = double_support_plans(
                self.schedule, config.build(), foot, landing, rocker,
                check_toe_off_lead(ctx.parameter(TOE_OFF_LEAD_KEY)),
                check_toe_off_lead_fraction(ctx.parameter(TOE_OFF_LEAD_FRACTION_KEY)))
        if len(self.plans) > STEP_PLAN.qos.depth:
            raise GaitInputError(
                f'steps={len(self.plans)}: at most {STEP_PLAN.qos.depth} steps per run (the '
                'latched step-plan history); split the walk with first_step')
        self._markers = bool(ctx.parameter('publish_markers'))
        self.playback.prerender(markers=self._markers)   # (start-up: a tick only publishes)
        self._angles_pub = ctx.create_publisher(MOCAP_SEGMENT_ANGLES)
        self._markers_pub = ctx.create_publisher(MOCAP_MARKERS) if self._markers else None
        plan_pub = ctx.create_publisher(STEP_PLAN)
        for plan in self.plans:
            plan_pub.publish(plan.to_record())
        self.captured_boundaries = captured_boundary_plans(self.schedule.plans,
                                                           self.schedule.fd_stance_rates)
        boundary_pub = ctx.create_publisher(CAPTURED_BOUNDARIES)
        for plan in self.captured_boundaries:
            boundary_pub.publish(plan.to_record())
        frames = np.column_stack([np.asarray(self.kinematics.times_s) - self.schedule.t0_s,
                                  np.asarray(self.kinematics.angles)])
        ctx.create_publisher(CAPTURE_FRAMES).publish(
            MultiArrayRecord.table('frame', CAPTURE_COLUMNS, frames))
        self._next = 0
        self._closed = False
        ctx.log('info', f'mocap playback: {self.kinematics.source}, {len(self.plans)} steps, '
                        f'{self.playback.n_samples} samples at {1.0 / self.playback.period_s:g} Hz'
                        f', phases={self.phases}')
        ctx.create_timer(self.playback.period_s, self._tick)
        source = str(ctx.parameter('mocap_file'))
        ctx.create_publisher(READY).publish(ready_record(
            self.NAME, 0.0, steps=len(self.plans),
            mocap=Path(source).name if source else 'default gait',
            mass_kg=repr(config.mass_kg), height_m=repr(config.height_m),
            parameter_set=config.parameter_set))

    def _tick(self) -> None:
        if self._closed or self._next >= self.playback.n_samples:
            return
        # The run clock is shared by every node (0 = start of step 0), also under ROS.
        due = self.playback.due(self._next, float(self._ctx.now_s()))
        for k in due:
            self._angles_pub.publish(self.playback.segment_angles(k))
            if self._markers_pub is not None:
                self._markers_pub.publish(self.playback.markers(k))
        self._next = due.stop

    def close(self) -> None:
        """Stop publishing (idempotent)."""
        self._closed = True
