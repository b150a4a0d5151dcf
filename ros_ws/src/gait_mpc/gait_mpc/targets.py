"""End-of-step targets of the MPC from the step plans (predictive: boundary values only).

The plan of step ``i`` ends at the heel strike of the swing foot. Its ``dzT`` holds, for the
swing leg, the finite-difference rates of the capture, which at a detected heel strike still
describe a foot moving at about hip speed. After the stance change that leg is the new pinned
stance leg, so those rates would be carried into a model whose hip then almost stops. The
plan of step ``i + 1`` describes the same instant with that leg's rates made consistent with
a pinned foot (its ``dz0``). With ``landing='next_step'`` the MPC aims the swing leg at those
rates: the foot lands at rest, as the pinned model of the next step needs. Only boundary
values of the plans are used.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gait_contract.records import StepPlan

__all__ = ['LANDING_MODES', 'nominal_start_state', 'terminal_target']

LANDING_MODES: tuple[str, ...] = ('next_step', 'horizontal', 'plan')
"""``next_step``: swing-leg end rates from the next plan's pinned stance rates (default when a
next plan exists); ``horizontal``: the plan's swing rates changed least (2-norm) so that, once
that foot is pinned, the hip keeps the forward velocity the stance leg gives it at the end of
the step (vertical velocity free; needs the model); ``plan``: the plan's own ``dzT``."""

_SWING_FROM_NEXT_STANCE = ((2, 1), (4, 3))
"""(index in this step's coordinates, index in the next step's): swing thigh <- next stance
thigh, swing shin <- next stance shin."""


def terminal_target(plan: StepPlan, next_plan: StepPlan | None,
                    landing: str = 'next_step', model: Any = None) -> StepPlan:
    """``plan`` with the end rates the MPC aims at (``zT`` unchanged).

    Args:
        plan: the active step.
        next_plan: the following step (``None`` for the last one: the plan is returned).
        landing: one of ``LANDING_MODES``.
        model: a ``gait_model.BipedModel`` (``f_hip_velocity``), for ``'horizontal'``.
    """
    if landing == 'plan' or next_plan is None:
        return plan
    if landing == 'horizontal':
        if model is None:
            raise ValueError("landing='horizontal' needs the model")
        return dataclasses.replace(plan, dzT=_horizontal_landing(plan, model))
    if landing != 'next_step':
        raise ValueError(f'unknown landing mode {landing!r}')
    dzT = np.array(plan.dzT, dtype=float)
    for here, there in _SWING_FROM_NEXT_STANCE:
        dzT[here] = next_plan.dz0[there]
    return dataclasses.replace(plan, dzT=dzT)


def nominal_start_state(plan: StepPlan, previous_target: StepPlan | None) -> NDArray[np.float64]:
    """The state ``[z, dz]`` a step is expected to start from (for ``EndpointMpc.prepare``).

    The first step starts at its plan's ``z0, dz0``; a later one where the previous step's
    target leaves the plant after the stance change: posture ``plan.z0`` and the previous
    target's end rates relabelled (stance <-> swing).
    """
    if previous_target is None:
        return np.concatenate([plan.z0, plan.dz0])
    dz = np.asarray(previous_target.dzT, dtype=float)[[0, 2, 1, 4, 3]]
    return np.concatenate([plan.z0, dz])


def _horizontal_landing(plan: StepPlan, model: Any) -> NDArray[np.float64]:
    """End rates for ``landing='horizontal'``.

    The swing leg's ``(dalpha2, dbeta2)`` move least from the plan's so that the hip velocity
    over the swing foot (pinned after the change) has the forward component of the hip
    velocity over the stance foot at the end of the step.
    """
    z, dz = np.asarray(plan.zT, dtype=float), np.asarray(plan.dzT, dtype=float)
    v_x = float(np.asarray(model.f_hip_velocity(z, dz)).ravel()[0])
    swap = np.array([0, 2, 1, 4, 3])

    def vx_over_swing(rates: NDArray[np.float64]) -> float:
        d = dz.copy()
        d[[2, 4]] = rates
        return float(np.asarray(model.f_hip_velocity(z[swap], d[swap])).ravel()[0])

    base = vx_over_swing(np.zeros(2))
    grad = np.array([vx_over_swing(np.array([1.0, 0.0])),
                     vx_over_swing(np.array([0.0, 1.0]))]) - base  # linear in the rates
    fd = dz[[2, 4]]
    rates = fd + grad * (v_x - (base + grad @ fd)) / (grad @ grad)
    out = dz.copy()
    out[[2, 4]] = rates
    return out
