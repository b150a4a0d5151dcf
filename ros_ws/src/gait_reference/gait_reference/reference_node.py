"""The reference node: publishes the analytic ballistic trajectory of the active step.

Subscribes ``/gait/step_plan`` (every plan kept, sorted by start time) and, on a timer at
``rate_hz``, publishes ``/reference/segment_angles`` (JointState: names ``SEGMENTS``, position in
rad, velocity in rad/s) for the step active at the current time: the ballistic step from the
plan's ``z0`` to its ``zT`` in its duration (DESIGN section 5), evaluated at ``t - t_start`` and
reordered into anatomical order for the plan's stance leg. With ``phases: double-support``
each step is referenced in two pieces (``gait_reference.phased``): the cubic Hermite between
the plan's boundary states during double support (until the plan's toe off, brought forward by
``mpc.double_support.toe_off_lead_s`` and ``toe_off_lead_fraction`` as in the plant and the
MPC: ``gait_model.double_support.toe_contact_end_s``), then the ballistic step
from there to ``zT``. Nothing is published before the first plan starts or after the last step
ends. Once it holds every plan the playback announced on ``/gait/ready``, it says it is ready
there too, having evaluated each step at all of its control ticks at once (a timer that fires
between ticks, e.g. from jitter, is evaluated directly). A resonant or malformed plan is
logged once (``warn``) and skipped; the node never raises on bad input.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS, segments_from_coordinates
from gait_contract.node_api import NodeContext, WarnOnce
from gait_contract.records import JointStateRecord, StepPlan
from gait_contract.schedule import DOUBLE_SUPPORT, PHASES, check_phases, decode_plan
from gait_contract.timing import announced_steps, ready_record
from gait_contract.topics import READY, REFERENCE_SEGMENT_ANGLES, STEP_PLAN
from gait_model.config import ModelConfig
from gait_model.double_support import (
    TOE_OFF_LEAD_FRACTION,
    TOE_OFF_LEAD_FRACTION_KEY,
    TOE_OFF_LEAD_KEY,
    TOE_OFF_LEAD_S,
    check_toe_off_lead,
    check_toe_off_lead_fraction,
    toe_contact_end_s,
)
from gait_model.dynamics import linearisation
from gait_reference.boundary_value import BallisticStep
from gait_reference.phased import PhasedStep, phased_step

__all__ = ['ReferenceNode']


class ReferenceNode:
    """ROS-free node (gait_contract.node_api) producing the analytic step reference."""

    NAME: ClassVar[str] = 'reference'
    PARAMETERS: ClassVar[Mapping[str, Any]] = {**ModelConfig.PARAMETERS, 'rate_hz': 100.0,
                                               'phases': PHASES[0],
                                               TOE_OFF_LEAD_KEY: TOE_OFF_LEAD_S,
                                               TOE_OFF_LEAD_FRACTION_KEY: TOE_OFF_LEAD_FRACTION}

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        self._config = ModelConfig.from_parameters(ctx.parameter)
        params = self._config.parameters()
        self._B1, self._A = linearisation(params)
        self._g = params.g
        rate = float(ctx.parameter('rate_hz'))
        if not np.isfinite(rate) or rate <= 0.0:
            raise GaitInputError(f'reference rate_hz={rate!r}: expected a positive rate (Hz)')
        self.phases = check_phases(ctx.parameter('phases'))
        self._lead = check_toe_off_lead(ctx.parameter(TOE_OFF_LEAD_KEY))
        self._lead_fraction = check_toe_off_lead_fraction(
            ctx.parameter(TOE_OFF_LEAD_FRACTION_KEY))
        self._plans: list[StepPlan] = []
        self._starts: list[float] = []
        self._steps: dict[int, BallisticStep | PhasedStep | None] = {}   # by plan index
        self._rate = rate
        self._samples: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        """Per plan index: the first tick ``k0`` (at ``k / rate_hz`` s) and the reference
        (coordinates, rad and rad/s) at every tick of the step, evaluated at once."""
        self._warn_once = WarnOnce(ctx)
        self.published = 0
        self.skipped_plans = 0
        self._steps_expected: int | None = None
        self.ready = False
        self._pub = ctx.create_publisher(REFERENCE_SEGMENT_ANGLES)
        self._pub_ready = ctx.create_publisher(READY)
        ctx.create_subscription(STEP_PLAN, self._on_plan)
        ctx.create_subscription(READY, self._on_ready)
        ctx.create_timer(1.0 / rate, self._on_timer)

    def _on_ready(self, record: Any) -> None:
        steps = announced_steps(record)
        if steps is not None:
            self._steps_expected = steps
            self._check_ready()

    def _check_ready(self) -> None:
        """Ready (``/gait/ready``) once it holds every plan the playback announced."""
        if (not self.ready and self._steps_expected is not None
                and len(self._plans) >= self._steps_expected):
            for plan in self._plans:   # (start-up: a tick of the walk only publishes)
                self._sampled(plan)
            self.ready = True
            self._pub_ready.publish(ready_record(self._ctx.name, float(self._ctx.now_s())))

    # ------------------------------------------------------------------ callbacks
    def _on_plan(self, record: Any) -> None:
        try:
            plan = decode_plan(record)
        except ValueError as err:
            self._warn_once('decode', f'ignoring malformed step plans: {err}')
            self.skipped_plans += 1
            return
        # A re-sent plan (latched topic) replaces the earlier one with the same index.
        for i, old in enumerate(self._plans):
            if old.index == plan.index:
                del self._plans[i]
                del self._starts[i]
                self._steps.pop(plan.index, None)
                self._samples.pop(plan.index, None)
                break
        pos = bisect.bisect_right(self._starts, plan.t_start_s)
        self._plans.insert(pos, plan)
        self._starts.insert(pos, plan.t_start_s)
        self._check_ready()

    def _step_for(self, plan: StepPlan) -> BallisticStep | PhasedStep | None:
        if plan.index not in self._steps:
            # single support only: the whole step is ballistic (t_ds = 0)
            t_ds = (toe_contact_end_s(plan.t_start_s, plan.t_toe_off_s, self._lead,
                                      self._lead_fraction) - plan.t_start_s
                    if self.phases == DOUBLE_SUPPORT else 0.0)
            try:
                step: BallisticStep | PhasedStep | None = phased_step(
                    self._B1, self._A, plan.z0, plan.dz0, plan.zT, plan.dzT, plan.duration_s,
                    t_ds, self._g)
            except GaitInputError as err:
                self._warn_once((plan.index, 'plan'), f'step {plan.index} skipped: {err}')
                self.skipped_plans += 1
                step = None
            self._steps[plan.index] = step
        return self._steps[plan.index]

    def _sampled(self, plan: StepPlan) -> tuple[int, np.ndarray, np.ndarray] | None:
        """The reference of ``plan`` at every control tick of the step (``_samples``)."""
        entry = self._samples.get(plan.index)
        if entry is None:
            step = self._step_for(plan)
            if step is None:
                return None
            k0 = int(np.ceil(plan.t_start_s * self._rate - 1e-6))
            k1 = int(np.floor(plan.t_end_s * self._rate + 1e-6))
            tau = np.clip(np.arange(k0, k1 + 1) / self._rate - plan.t_start_s, 0.0,
                          plan.duration_s)
            z, dz = step.evaluate(tau)
            entry = self._samples[plan.index] = (k0, np.atleast_2d(z), np.atleast_2d(dz))
        return entry

    def _active(self, t: float) -> StepPlan | None:
        pos = bisect.bisect_right(self._starts, t) - 1
        if pos < 0:
            return None
        plan = self._plans[pos]
        if t > plan.t_end_s + 1e-9:
            return None
        return plan

    def _on_timer(self) -> None:
        t = float(self._ctx.now_s())
        plan = self._active(t)
        if plan is None:
            return
        step = self._step_for(plan)
        if step is None:
            return
        entry = self._sampled(plan)
        k = round(t * self._rate)
        if entry is not None and abs(t * self._rate - k) <= 1e-6 and \
                0 <= k - entry[0] < len(entry[1]):
            z, dz = entry[1][k - entry[0]], entry[2][k - entry[0]]   # (a tick of the step)
        else:
            tau = min(max(t - plan.t_start_s, 0.0), plan.duration_s)
            z, dz = step.evaluate(tau)
        self._pub.publish(JointStateRecord(
            stamp_s=t,
            names=SEGMENTS,
            position=segments_from_coordinates(z, plan.stance),
            velocity=segments_from_coordinates(dz, plan.stance),
        ))
        self.published += 1

    def close(self) -> None:
        """Nothing to release (idempotent)."""
