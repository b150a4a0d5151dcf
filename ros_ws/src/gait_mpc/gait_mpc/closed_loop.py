"""The closed loop without ROS for a whole walk (OCS2's ROS-free MPC/MRT loop).

For every control tick of every step: the plant's state goes to ``EndpointMpc.solve``, the
returned torques are held by the plant for one control period, and so on to the end of the
step; then the plant swaps the stance leg and the next step starts *from where the plant is*
(only the first step starts at the plan's posture, as in the seed). Step boundaries are
quantised to the control grid with ``gait_contract.schedule`` exactly as the nodes do, and
the nodes (``gait_mpc.mpc_node``, ``gait_plant.plant_node``) use these same cores.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gait_contract.joints import (
    N_COORDINATES,
    STATE_DIM,
    Stance,
    segments_from_coordinates,
    torques_from_inputs,
)
from gait_contract.records import StepPlan
from gait_contract.schedule import quantise_plans, step_ticks
from gait_mpc.endpoint_mpc import EndpointMpc, ReferenceFn, SolveResult
from gait_mpc.settings import MpcSettings
from gait_mpc.targets import nominal_start_state, terminal_target
from gait_plant.plant import PenetrationReport, Plant, PlantSettings

__all__ = ['ClosedLoopResult', 'StepEnd', 'simulate']


@dataclass(frozen=True)
class StepEnd:
    """The plant at the end of one step, before the stance change."""

    index: int
    stance: Stance
    t_s: float
    x: NDArray[np.float64]
    """State ``[z, dz]`` in this step's model coordinates (rad, rad/s)."""
    zT: NDArray[np.float64]
    """The plan's target posture (model coordinates, rad)."""

    @property
    def angle_error(self) -> NDArray[np.float64]:
        """``z(T) - zT`` in anatomical order ``SEGMENTS`` (rad)."""
        return segments_from_coordinates(self.x[:N_COORDINATES] - self.zT, self.stance)


@dataclass(frozen=True)
class ClosedLoopResult:
    """A simulated walk.

    Row ``i`` of the state arrays is the plant at ``times_s[i]`` (the control ticks from the
    first step's start to the last step's end); row ``i`` of the torque arrays is what was
    applied from ``times_s[i]`` to ``times_s[i + 1]``.
    """

    plans: tuple[StepPlan, ...]
    """The quantised plans that were run."""
    times_s: NDArray[np.float64]
    """(n,) run-clock times (s)."""
    stance: NDArray[np.int64]
    """(n,) stance leg (``Stance`` value) of the state at each time (the end state of a step
    belongs to that step)."""
    states: NDArray[np.float64]
    """(n, 10) ``[z, dz]`` in the model coordinates of ``stance`` (rad, rad/s)."""
    angles: NDArray[np.float64]
    """(n, 5) segment angles, anatomical order ``SEGMENTS`` (rad)."""
    rates: NDArray[np.float64]
    """(n, 5) segment rates, anatomical order (rad/s)."""
    torques: NDArray[np.float64]
    """(n-1, 6) applied joint torques, anatomical order ``TORQUES`` (N·m)."""
    efforts: NDArray[np.float64]
    """(n-1, 5) applied generalised torques ``Q``, anatomical order ``SEGMENTS`` (N·m)."""
    results: tuple[SolveResult, ...]
    """One per control tick."""
    step_ends: tuple[StepEnd, ...]
    penetration: PenetrationReport = field(default_factory=PenetrationReport)
    landing_heights_m: tuple[float, ...] = ()
    """Swing-ankle height (m) at each stance change."""
    diverged: bool = False
    """The plant state became non-finite; the walk was cut there (the last row)."""

    @property
    def solve_times_s(self) -> NDArray[np.float64]:
        """Wall time of every solve (s)."""
        return np.array([r.solve_time_s for r in self.results if r.horizon > 0])

    @property
    def failures(self) -> int:
        """Solves that failed (the last plan was held)."""
        return sum(1 for r in self.results if r.held)

    @property
    def deadline_misses(self) -> int:
        """Solves slower than the deadline."""
        return sum(1 for r in self.results if r.late)

    def endpoint_errors(self) -> NDArray[np.float64]:
        """(steps, 5) ``z(T) - zT`` per step, anatomical order (rad)."""
        return np.array([e.angle_error for e in self.step_ends])


def simulate(
    plans: Sequence[StepPlan], model: Any, mpc_settings: MpcSettings,
    plant_settings: PlantSettings | None = None, *, rate_hz: float | None = None,
    progress: Callable[[float], None] | None = None, mpc: EndpointMpc | None = None,
    reference: ReferenceFn | None = None,
) -> ClosedLoopResult:
    """Run the MPC and the plant in closed loop over all ``plans``.

    Args:
        plans: step plans (any order; contiguous steps).
        model: a ``gait_model.BipedModel`` (MPC internal model and plant).
        mpc_settings: MPC settings.
        plant_settings: plant settings (default ``PlantSettings()``).
        rate_hz: control rate (Hz); default ``mpc_settings.rate_hz``.
        progress: called with the run-clock time after every control tick.
        mpc: an already built controller to reuse (its settings are used; it is reset).
        reference: tracking trajectory for a new controller (``mode='tracking'``).

    Returns:
        The walk (states, torques, solve results, end-of-step states).

    Raises:
        ValueError: no plans, or plans with gaps between steps.
    """
    if not plans:
        raise ValueError('no step plans')
    rate = float(rate_hz or mpc_settings.rate_hz)
    dt = 1.0 / rate
    qplans = quantise_plans(plans, rate)
    if mpc is None:
        mpc = EndpointMpc(model, mpc_settings, reference=reference)
    mpc.reset()
    plant = Plant(model, plant_settings or PlantSettings())
    plant.reset(qplans[0])
    targets = [terminal_target(p, qplans[i + 1] if i + 1 < len(qplans) else None,
                               mpc.settings.landing, model) for i, p in enumerate(qplans)]
    if mpc.settings.presolve:
        for i, target in enumerate(targets):
            mpc.prepare(target, nominal_start_state(target, targets[i - 1] if i else None))
    times, stances, states, torques, efforts = [], [], [], [], []
    results: list[SolveResult] = []
    ends: list[StepEnd] = []
    previous_end: int | None = None
    diverged = False
    for i, plan in enumerate(qplans):
        k0, k1 = step_ticks(plan, rate)
        if previous_end is not None and k0 != previous_end:
            raise ValueError(f'step {plan.index} starts at tick {k0}, the previous ended at '
                             f'{previous_end}: steps must be contiguous')
        if i > 0:
            plant.change_stance(plan.stance)
        target = targets[i]
        for k in range(k0, k1):
            t = k * dt
            times.append(t)
            stances.append(int(plan.stance))
            states.append(plant.x.copy())
            result = mpc.solve(t, plant.x, target)
            results.append(result)
            plant.advance(result.w, dt)
            if not np.all(np.isfinite(plant.x)):
                diverged = True
            torques.append(torques_from_inputs(result.w, plan.stance))
            efforts.append(segments_from_coordinates(plant.generalised_torques(), plan.stance))
            if progress is not None:
                progress((k + 1) * dt)
            if diverged:
                break
        if diverged:
            previous_end = k + 1
            break
        ends.append(StepEnd(plan.index, Stance(plan.stance), k1 * dt, plant.x.copy(), plan.zT))
        previous_end = k1
    last = qplans[-1]
    times.append(previous_end * dt)
    stances.append(int(last.stance))
    states.append(plant.x.copy())
    st = np.array(states).reshape(-1, STATE_DIM)
    stance_arr = np.array(stances, dtype=np.int64)
    angles = np.array([segments_from_coordinates(x[:N_COORDINATES], s)
                       for x, s in zip(st, stance_arr, strict=True)])
    rates = np.array([segments_from_coordinates(x[N_COORDINATES:], s)
                      for x, s in zip(st, stance_arr, strict=True)])
    return ClosedLoopResult(
        plans=qplans, times_s=np.array(times), stance=stance_arr, states=st, angles=angles,
        rates=rates, torques=np.array(torques), efforts=np.array(efforts),
        results=tuple(results), step_ends=tuple(ends), penetration=plant.penetration,
        landing_heights_m=tuple(plant.landing_heights_m), diverged=diverged)
