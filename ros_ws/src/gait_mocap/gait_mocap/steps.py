"""Step plans from mocap: boundary postures and velocities of every step (DESIGN sections 7-8).

A step runs from a heel strike to the next heel strike of the other foot. Its stance leg is
the leg that struck at the start; ``t_toe_off`` is the first toe off of the other (trailing)
foot after the start, the end of double support. Boundary postures ``z0``/``zT`` are the raw
mocap segment angles at the two heel-strike frames, in the model coordinates of *this* step's
stance leg (``gait_contract.joints.coordinates_from_segments``).

Boundary velocities, made consistent with the pinned stance foot. At a detected heel strike the
new stance ankle of these files still moves at about hip speed, so finite-difference rates of
the stance leg describe a foot that slides, not one that is pinned: fed to the model (whose
stance ankle is a fixed pivot) they would give a hip that almost stops. So, at each boundary:

* the swing-leg and trunk rates are the smoothed finite-difference rates
  (``SagittalKinematics.rates``: 6 Hz zero-lag Butterworth, then ``numpy.gradient``);
* the stance-leg rates ``(dalpha1, dbeta1)`` solve the 2x2 linear system
  ``v_hip = -La*dalpha1*(cos alpha1, sin alpha1) - Lb*dbeta1*(cos beta1, sin beta1)``: the
  model's hip velocity with the stance ankle pinned (hip above the ankle through the shin of
  length ``Lb`` and the thigh of length ``La``, the MODEL's lengths) equals the mocap hip
  velocity, the derivative of the smoothed sagittal midpoint of the two hip joint centres.

The determinant is ``La*Lb*sin(beta1 - alpha1)``: it vanishes with a straight stance knee.
Then the hip's velocity *along* the ankle-hip line, which at a heel strike comes from the foot
still rolling over the heel (and at the step end from the heel rising), can only be produced by
an absurd knee flexion rate (in the Plug-in Gait C3D trials, knees at 0-4 deg, the exact solve
asks for 1000-3700 deg/s). So the exact solve is kept only when its knee flexion rate
``dalpha1 - dbeta1`` stays within ``KNEE_RATE_MARGIN`` times the largest knee flexion rate of
that leg anywhere in the trial (smoothed), a rate the subject's knee does reach. Otherwise the
stance knee keeps its finite-difference flexion rate and the one remaining freedom, the
rotation of the whole stance leg about the ankle, is chosen by least squares to match the hip
velocity (which then matches across the leg, not along it). ``boundary_method`` and
``hip_velocity_error_m_s`` record, per boundary, which rule was used and the mismatch left. On
the CMU BVH trials (knees 11-32 deg at heel strike, the generic skeleton adds 7-13 deg) every
boundary is solved exactly.

``swing_ankle_height_m`` reports, for each boundary, the swing ankle's height above the pinned
stance ankle implied by the model's lengths: ``La (cos a1 - cos a2) + Lb (cos b1 - cos b2)``.
At a heel strike both feet are on the ground; values away from zero come from the feet (the
striking foot lands on its heel with the ankle higher than the trailing foot's) and from
model segment proportions that differ from the captured skeleton's. On the CMU trials with
the de Leva lengths for 1.78 m the trailing (swing) ankle sits 2.3-4.6 cm below the new stance
ankle at a step's start, and the landing ankle 2.2-4.6 cm above the stance ankle at its end
(1.1-3.1 cm either way with the skeleton's own lengths).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError, InfeasibleSettingsError
from gait_contract.joints import Stance, coordinates_from_segments
from gait_contract.records import StepPlan
from gait_mocap.events import GaitEvents
from gait_mocap.segments import SagittalKinematics, smoothed_derivative

__all__ = [
    'KNEE_RATE_MARGIN',
    'StepSchedule',
    'captured_boundary_plans',
    'double_support_travel',
    'find_steps',
    'model_hip_velocity',
    'pinned_stance_rates',
    'plan_steps',
    'swing_ankle_height',
]

KNEE_RATE_MARGIN = 1.5
"""The exact pinned-foot solve is used while its knee flexion rate is at most this multiple of
the trial's peak knee flexion rate of that leg."""


@dataclass(frozen=True)
class StepSchedule:
    """The selected steps of a trial, on the run clock.

    Attributes:
        plans: one ``StepPlan`` per step, times on the run clock (step 0 starts at 0 s).
        t0_s: mocap (trial clock) time of run time 0 (s).
        frames: per step, (start, end) sample indices into the kinematics.
        swing_ankle_height_m: shape (k, 2): swing ankle above the pinned stance ankle at
            (start, end) of each step with the model lengths (m).
        hip_velocity: shape (k, 2, 2): mocap hip velocity (m/s, sagittal x, y) at
            (start, end).
        fd_stance_rates: shape (k, 2, 2): finite-difference (dalpha1, dbeta1) at (start,
            end) that the pinned-foot rates replaced (rad/s).
        thigh_length_m: model thigh length used (m).
        shin_length_m: model shin length used (m).
        n_available: steps found in the trial before selection.
        boundary_method: per step, ('exact' | 'fd_knee') at (start, end).
        hip_velocity_error_m_s: shape (k, 2): |model - mocap| hip velocity left at (start,
            end) (m/s); 0 for exact boundaries.
        notes: remarks (skipped events, ill-conditioned boundaries).
    """

    plans: tuple[StepPlan, ...]
    t0_s: float
    frames: tuple[tuple[int, int], ...]
    swing_ankle_height_m: NDArray[np.float64]
    hip_velocity: NDArray[np.float64]
    fd_stance_rates: NDArray[np.float64]
    thigh_length_m: float
    shin_length_m: float
    n_available: int
    boundary_method: tuple[tuple[str, str], ...] = ()
    hip_velocity_error_m_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    notes: tuple[str, ...] = ()

    @property
    def t_end_s(self) -> float:
        """End of the last step on the run clock (s)."""
        return self.plans[-1].t_end_s if self.plans else 0.0


@dataclass(frozen=True)
class _Step:
    stance: Stance
    start: int
    end: int
    t_toe_off: float


def model_hip_velocity(z: NDArray[np.float64], dz: NDArray[np.float64],
                       thigh_length_m: float, shin_length_m: float) -> NDArray[np.float64]:
    """Hip velocity (m/s, sagittal x, y) of the model with the stance ankle pinned.

    Args:
        z: model coordinates (..., 5), rad, order ``COORDINATES``.
        dz: their rates (..., 5), rad/s.
        thigh_length_m: model thigh length ``La`` (m).
        shin_length_m: model shin length ``Lb`` (m).
    """
    a1, b1 = z[..., 1], z[..., 3]
    da1, db1 = dz[..., 1], dz[..., 3]
    return np.stack([
        -thigh_length_m * da1 * np.cos(a1) - shin_length_m * db1 * np.cos(b1),
        -thigh_length_m * da1 * np.sin(a1) - shin_length_m * db1 * np.sin(b1),
    ], axis=-1)


def pinned_stance_rates(
    alpha1: float, beta1: float, v_hip: NDArray[np.float64], thigh_length_m: float,
    shin_length_m: float, fd_rates: NDArray[np.float64], max_knee_rate: float = np.inf,
) -> tuple[NDArray[np.float64], str]:
    """Stance-leg rates (dalpha1, dbeta1) for hip velocity ``v_hip`` with the ankle pinned.

    Args:
        alpha1: stance thigh angle (rad).
        beta1: stance shin angle (rad).
        v_hip: hip velocity (m/s), shape (2,).
        thigh_length_m: model thigh length ``La`` (m).
        shin_length_m: model shin length ``Lb`` (m).
        fd_rates: finite-difference (dalpha1, dbeta1) (rad/s), shape (2,).
        max_knee_rate: largest acceptable knee flexion rate ``|dalpha1 - dbeta1|`` (rad/s).

    Returns:
        (rates shape (2,), ``'exact'`` or ``'fd_knee'``): exact 2x2 solve, or (knee too
        straight) the finite-difference knee rate with the leg rotation fitted by least squares.
    """
    m = np.array([
        [-thigh_length_m * np.cos(alpha1), -shin_length_m * np.cos(beta1)],
        [-thigh_length_m * np.sin(alpha1), -shin_length_m * np.sin(beta1)],
    ])
    v_hip = np.asarray(v_hip, dtype=float)
    if abs(np.linalg.det(m)) > 1e-12 * thigh_length_m * shin_length_m:
        exact = np.linalg.solve(m, v_hip)
        if abs(exact[0] - exact[1]) <= max_knee_rate:
            return exact, 'exact'
    knee_rate = float(fd_rates[0] - fd_rates[1])
    base = m @ np.array([knee_rate, 0.0])
    turn = m @ np.ones(2)
    s = float(turn @ (v_hip - base) / (turn @ turn))
    return np.array([s + knee_rate, s]), 'fd_knee'


def swing_ankle_height(z: NDArray[np.float64], thigh_length_m: float,
                       shin_length_m: float) -> NDArray[np.float64]:
    """Swing-ankle height above the pinned stance ankle (m) for model coordinates (..., 5)."""
    return (thigh_length_m * (np.cos(z[..., 1]) - np.cos(z[..., 2]))
            + shin_length_m * (np.cos(z[..., 3]) - np.cos(z[..., 4])))


def double_support_travel(kin: SagittalKinematics, plan: StepPlan,
                          t0_s: float) -> tuple[float, float]:
    """How far the captured feet move along the progression in a step's double support (m).

    Returns ``(stance ankle, trailing toe)``: each point's forward travel from the step's
    start (heel strike) to its toe off, on the trial clock ``plan.t_* + t0_s``. The
    double-support model holds both still (the stance ankle pinned, the trailing toe on its
    contact point), so this is what a capture asks of it that it cannot do: the heel rocker
    of a real stance foot, and a retargeted skeleton's foot skating (``docs/speeds.md``:
    3.8-6.7 cm stance-ankle travel on the C3D gait-lab walks, 8-10 cm on the CMU ones).
    """
    stance = plan.stance.label
    trailing = 'left' if stance == 'right' else 'right'
    times = np.array([plan.t_start_s, plan.t_toe_off_s]) + t0_s

    def travel(point: str) -> float:
        x = np.interp(times, kin.times_s, kin.points[point][:, 0])
        return float(x[1] - x[0])

    return travel(f'{stance}_ankle'), travel(f'{trailing}_toe')


def find_steps(kin: SagittalKinematics, events: GaitEvents) -> tuple[list[_Step], list[str]]:
    """All consecutive steps of the trial: the longest run of alternating heel strikes.

    Returns:
        (steps in time order, notes about events that broke the sequence).
    """
    strikes = sorted((float(t), side) for side in ('right', 'left')
                     for t in events.heel_strikes[side])
    notes: list[str] = []
    runs: list[list[_Step]] = [[]]
    for (t_a, side_a), (t_b, side_b) in itertools.pairwise(strikes):
        other = 'left' if side_a == 'right' else 'right'
        offs = events.toe_offs[other]
        offs = offs[(offs >= t_a) & (offs < t_b)]
        if side_a == side_b or offs.size == 0:
            why = ('two heel strikes of the same foot' if side_a == side_b
                   else f'no {other} toe off between them')
            notes.append(f'heel strikes at {t_a:.3f} s ({side_a}) and {t_b:.3f} s ({side_b}) '
                         f'give no step: {why}')
            runs.append([])
            continue
        start = int(np.argmin(np.abs(kin.times_s - t_a)))
        end = int(np.argmin(np.abs(kin.times_s - t_b)))
        stance = Stance.RIGHT if side_a == 'right' else Stance.LEFT
        runs[-1].append(_Step(stance, start, end, float(offs[0])))
    best = max(runs, key=len)
    return best, notes


def plan_steps(
    kin: SagittalKinematics,
    events: GaitEvents,
    *,
    thigh_length_m: float,
    shin_length_m: float,
    n_steps: int | None = None,
    first_step: int = 0,
) -> StepSchedule:
    """Step plans of consecutive steps of a trial (see the module docstring).

    Args:
        kin: the trial's sagittal kinematics.
        events: its gait events.
        thigh_length_m: the model's thigh length ``La`` (m).
        shin_length_m: the model's shin length ``Lb`` (m).
        n_steps: how many steps; None = all from ``first_step``.
        first_step: index of the first step among the trial's steps.

    Returns:
        The schedule; step 0 starts at run time 0.

    Raises:
        GaitInputError: the trial has no detectable steps.
        InfeasibleSettingsError: fewer steps than asked, or bad lengths.
    """
    if not (thigh_length_m > 0 and shin_length_m > 0):
        raise InfeasibleSettingsError(
            f'segment lengths must be positive (thigh {thigh_length_m} m, shin {shin_length_m} m)')
    steps, notes = find_steps(kin, events)
    if not steps:
        counts = events.count()
        raise GaitInputError(
            f'{kin.source}: no detectable steps (heel strikes right '
            f'{counts["right"]["heel_strikes"]}, left {counts["left"]["heel_strikes"]}); '
            'is this a walking trial?')
    if first_step < 0 or (n_steps is not None and n_steps < 1):
        raise InfeasibleSettingsError(
            f'steps={n_steps}, first_step={first_step}: need steps >= 1 and first_step >= 0')
    stop = len(steps) if n_steps is None else first_step + n_steps
    if first_step >= len(steps) or stop > len(steps):
        raise InfeasibleSettingsError(
            f'{kin.source} has {len(steps)} consecutive steps; asked for steps '
            f'{first_step}..{stop - 1}')
    chosen = steps[first_step:stop]
    hip_velocity = smoothed_derivative(kin.hip_centre(), kin.times_s, kin.rate_hz)
    knee_rates = smoothed_derivative(kin.knee_flexion, kin.times_s, kin.rate_hz)
    max_knee = {Stance.RIGHT: KNEE_RATE_MARGIN * float(np.abs(knee_rates[:, 0]).max()),
                Stance.LEFT: KNEE_RATE_MARGIN * float(np.abs(knee_rates[:, 1]).max())}
    t0 = float(kin.times_s[chosen[0].start])
    plans, heights, hip_v, fd_rates, methods, errors = [], [], [], [], [], []
    for k, step in enumerate(chosen):
        boundary, step_methods, step_errors = [], [], []
        for frame in (step.start, step.end):
            z = coordinates_from_segments(kin.angles[frame], step.stance)
            dz = coordinates_from_segments(kin.rates[frame], step.stance).copy()
            fd = dz[[1, 3]].copy()
            rates, method = pinned_stance_rates(
                z[1], z[3], hip_velocity[frame], thigh_length_m, shin_length_m, fd,
                max_knee[step.stance])
            dz[[1, 3]] = rates
            error = float(np.linalg.norm(
                model_hip_velocity(z, dz, thigh_length_m, shin_length_m) - hip_velocity[frame]))
            if method != 'exact':
                notes.append(
                    f'step {first_step + k} at {kin.times_s[frame]:.3f} s: stance knee '
                    f'{np.degrees(z[1] - z[3]):.1f} deg, nearly straight; knee keeps its measured '
                    f'rate, leg rotation fitted (hip velocity off by {error:.2f} m/s)')
            boundary.append((z, dz))
            fd_rates.append(fd)
            hip_v.append(hip_velocity[frame])
            step_methods.append(method)
            step_errors.append(error)
        methods.append(tuple(step_methods))
        errors.append(step_errors)
        (z0, dz0), (zT, dzT) = boundary
        heights.append([swing_ankle_height(z0, thigh_length_m, shin_length_m),
                        swing_ankle_height(zT, thigh_length_m, shin_length_m)])
        t_start = float(kin.times_s[step.start]) - t0
        plans.append(StepPlan(
            index=k,
            stance=step.stance,
            t_start_s=t_start,
            duration_s=float(kin.times_s[step.end] - kin.times_s[step.start]),
            t_toe_off_s=step.t_toe_off - t0,
            z0=z0, zT=zT, dz0=dz0, dzT=dzT,
        ))
    return StepSchedule(
        plans=tuple(plans),
        t0_s=t0,
        frames=tuple((s.start, s.end) for s in chosen),
        swing_ankle_height_m=np.array(heights),
        hip_velocity=np.array(hip_v).reshape(-1, 2, 2),
        fd_stance_rates=np.array(fd_rates).reshape(-1, 2, 2),
        boundary_method=tuple(methods),
        hip_velocity_error_m_s=np.array(errors).reshape(-1, 2),
        thigh_length_m=float(thigh_length_m),
        shin_length_m=float(shin_length_m),
        n_available=len(steps),
        notes=tuple(notes),
    )


def captured_boundary_plans(plans: Sequence[StepPlan],
                            fd_stance_rates: NDArray[np.float64]) -> tuple[StepPlan, ...]:
    """``plans`` with the captured finite-difference stance rates at both ends.

    H2's plans carry pinned-foot stance rates (``dalpha1, dbeta1``); this puts back the
    capture's own rates there (``fd_stance_rates`` (k, 2, 2): (start, end) x
    ``(dalpha1, dbeta1)``, rad/s), e.g. for ``boundary_reference``.
    """
    out = []
    for k, plan in enumerate(plans):
        dz0 = np.array(plan.dz0, dtype=float)
        dzT = np.array(plan.dzT, dtype=float)
        dz0[[1, 3]] = fd_stance_rates[k, 0]
        dzT[[1, 3]] = fd_stance_rates[k, 1]
        out.append(dataclasses.replace(plan, dz0=dz0, dzT=dzT))
    return tuple(out)
