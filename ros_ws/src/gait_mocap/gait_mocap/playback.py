"""Mocap playback core (ROS-free): a file or the default gait -> step plans and a frame stream.

``load_schedule`` is the one entry point the playback node and ``gait-sim run`` share: it reads
the file (or builds the bundled default gait when the file name is empty), detects the gait
events and plans the steps with the model's segment lengths. ``Playback`` then turns the
selected window into records on the run clock: run time ``t = mocap time - schedule.t0_s``,
so step 0 starts at 0 s; the stream covers ``0 <= t <= end of the last step``.

Resampling: at the capture rate the stream is the captured frames themselves; at any other
rate, angles, rates and points are linearly interpolated at ``k / rate_hz``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError
from gait_contract.joints import SEGMENTS
from gait_contract.records import JointStateRecord, MarkerArrayRecord, MultiArrayRecord, StepPlan
from gait_mocap.events import GaitEvents, detect_gait_events
from gait_mocap.markers import stick_figure
from gait_mocap.segments import SagittalKinematics, sagittal_kinematics
from gait_mocap.steps import StepSchedule, plan_steps

__all__ = ['WALKING_RANGES_RAD', 'Playback', 'double_support_plans', 'load_kinematics',
           'load_schedule', 'subject_parameters', 'walking_warnings']

WALKING_RANGES_RAD: dict[str, tuple[float, float]] = {
    'trunk': (0.0, 0.5), 'thigh': (0.3, 1.6), 'shin': (0.3, 2.1)}
"""Peak-to-peak range (rad) of each segment angle that walking stays within: the ten shared
CMU walks (0.45-0.78 s steps) span trunk 3-8 deg, thighs 50-64 deg, shins 55-77 deg; these
bounds are several times wider. A capture outside them is probably not a walk."""


def walking_warnings(angles: Any, names: Sequence[str]) -> list[str]:
    """One line per segment whose peak-to-peak range (``angles`` (n, k) rad) is not walking's."""
    a = np.asarray(angles, dtype=float)
    out = []
    for j, name in enumerate(names):
        lo, hi = WALKING_RANGES_RAD[name.split('_')[-1]]
        col = a[:, j][np.isfinite(a[:, j])]
        p2p = float(np.ptp(col)) if col.size else 0.0
        if not lo <= p2p <= hi:
            out.append(f'{name} spans {np.degrees(p2p):.0f} deg, walking '
                       f'{np.degrees(lo):.0f}-{np.degrees(hi):.0f} deg: is this a walk?')
    return out

_TIME_EPS_S = 1e-9


def load_kinematics(
    mocap_file: str | Path | None, *, unit: str | None = None, strides: int = 3,
) -> tuple[SagittalKinematics, GaitEvents]:
    """Kinematics and gait events of a file, or of the default gait when the name is empty.

    Args:
        mocap_file: ``.bvh``/``.c3d`` path; ``''`` or None = the bundled default gait.
        unit: length-unit override for files (``''``/None = detect).
        strides: default-gait strides (ignored for files).

    Raises:
        GaitInputError: bad file (see ``read_mocap``).
    """
    if mocap_file is None or str(mocap_file) == '':
        from gait_mocap.default_gait import default_events, default_kinematics

        return default_kinematics(strides), default_events(strides)
    from gait_mocap.read import read_mocap

    kin = sagittal_kinematics(read_mocap(mocap_file, unit=unit or None))
    return kin, detect_gait_events(kin)


def subject_parameters(
    mocap_file: str | Path | None, *, unit: str | None = None
) -> dict[str, float]:
    """The subject's height and segment lengths as a capture gives them (node parameters).

    ``{'subject.height_m', 'model.thigh_length_m', 'model.shin_length_m'}`` in m, from the
    file's skeleton (hip-knee and knee-ankle joint centres) or, for the default gait, its
    documented subject (1.78 m, lengths 0 = the parameter set's regression). A predictive run
    may use these: they are anthropometrics, not trajectory.
    """
    kin = load_kinematics(mocap_file, unit=unit, strides=1)[0]
    if not mocap_file:
        return {'subject.height_m': float(kin.height_m), 'model.thigh_length_m': 0.0,
                'model.shin_length_m': 0.0}
    return {'subject.height_m': float(kin.height_m),
            'model.thigh_length_m': float(kin.thigh_length_m),
            'model.shin_length_m': float(kin.shin_length_m)}


def load_schedule(
    mocap_file: str | Path | None,
    *,
    steps: int | None,
    first_step: int = 0,
    thigh_length_m: float,
    shin_length_m: float,
    unit: str | None = None,
) -> tuple[SagittalKinematics, GaitEvents, StepSchedule]:
    """Kinematics, events and the step schedule of a file or of the default gait.

    Args:
        mocap_file: ``.bvh``/``.c3d`` path; ``''`` or None = the bundled default gait (as
            many strides as the steps need).
        steps: number of steps; None or 0 = all available.
        first_step: index of the first step used.
        thigh_length_m: the model's thigh length ``La`` (m).
        shin_length_m: the model's shin length ``Lb`` (m).
        unit: length-unit override for files.

    Raises:
        GaitInputError: bad file, no detectable steps, fewer steps than asked.
    """
    n_steps = None if not steps else int(steps)
    strides = max(1, math.ceil((first_step + (n_steps or 6)) / 2))
    kin, events = load_kinematics(mocap_file, unit=unit, strides=strides)
    schedule = plan_steps(kin, events, thigh_length_m=thigh_length_m,
                          shin_length_m=shin_length_m, n_steps=n_steps, first_step=first_step)
    return kin, events, schedule


def double_support_plans(schedule: StepSchedule, model: Any, foot: Any,
                         landing: str = 'braced', rocker: Any = None,
                         toe_off_lead_s: float | None = None,
                         toe_off_lead_fraction: float | None = None) -> tuple[StepPlan, ...]:
    """The schedule's plans with boundary rates consistent with double support.

    ``gait_model.double_support.landing_plans`` of ``schedule.plans`` with the capture's hip
    velocity and finite-difference stance rates at the heel strikes (boundary values only),
    for the closed-chain model of ``model`` (a ``gait_model.BipedModel``) with ``foot`` (a
    ``gait_model.double_support.FootGeometry``). ``landing``: ``'braced'`` (default),
    ``'impact'`` or ``'fd'``. ``rocker``, ``toe_off_lead_s``, ``toe_off_lead_fraction``: the
    stance foot's heel rocker and the toe-off lead (``landing_plans``; default none,
    ``TOE_OFF_LEAD_S`` and ``TOE_OFF_LEAD_FRACTION``).
    """
    from gait_model.double_support import (
        TOE_OFF_LEAD_FRACTION,
        TOE_OFF_LEAD_S,
        build_double_support,
        landing_plans,
    )

    lead = TOE_OFF_LEAD_S if toe_off_lead_s is None else float(toe_off_lead_s)
    fraction = (TOE_OFF_LEAD_FRACTION if toe_off_lead_fraction is None
                else float(toe_off_lead_fraction))
    return landing_plans(schedule.plans, schedule.hip_velocity, schedule.fd_stance_rates,
                         build_double_support(model, foot), landing, rocker, lead, fraction)


@dataclass(frozen=True)
class _Window:
    stamps: NDArray[np.float64]
    angles: NDArray[np.float64]
    rates: NDArray[np.float64]
    points: dict[str, NDArray[np.float64]]


class Playback:
    """The playback window of a schedule as records on the run clock.

    Args:
        kin: kinematics of the whole trial.
        schedule: the selected steps (``plan_steps``).
        rate_hz: output rate (Hz); 0 = the capture rate (the frames themselves).

    Attributes:
        stamps_s: run-clock stamps of the samples, shape (n,), s.
        period_s: nominal sample period (s).
        x_offset_m: sagittal ``x`` of the first step's stance ankle, subtracted in markers so
            that the stance ankle of step 0 is at the world origin.
    """

    def __init__(self, kin: SagittalKinematics, schedule: StepSchedule,
                 rate_hz: float = 0.0) -> None:
        if not schedule.plans:
            raise GaitInputError(f'{kin.source}: no steps to play')
        if not (math.isfinite(rate_hz) and rate_hz >= 0.0):
            raise GaitInputError(f'playback rate {rate_hz} Hz: expected >= 0 (0 = capture rate)')
        self.kin = kin
        self.schedule = schedule
        first, last = schedule.frames[0][0], schedule.frames[-1][1]
        if rate_hz == 0.0:
            sel = slice(first, last + 1)
            self._w = _Window(kin.times_s[sel] - schedule.t0_s, kin.angles[sel], kin.rates[sel],
                              {k: v[sel] for k, v in kin.points.items()})
            self.period_s = 1.0 / kin.rate_hz
        else:
            t_end = float(kin.times_s[last] - schedule.t0_s)
            stamps = np.arange(math.floor(t_end * rate_hz + 1e-9) + 1) / rate_hz
            t_mocap = stamps + schedule.t0_s

            def interp(values: NDArray[np.float64]) -> NDArray[np.float64]:
                return np.stack([np.interp(t_mocap, kin.times_s, values[:, j])
                                 for j in range(values.shape[1])], axis=1)

            self._w = _Window(stamps, interp(kin.angles), interp(kin.rates),
                              {k: interp(v) for k, v in kin.points.items()})
            self.period_s = 1.0 / rate_hz
        stance = schedule.plans[0].stance.label
        self.x_offset_m = float(kin.points[f'{stance}_ankle'][first, 0])
        self._angles: list[JointStateRecord | None] = [None] * self.n_samples
        self._markers: list[MarkerArrayRecord | None] = [None] * self.n_samples

    @property
    def stamps_s(self) -> NDArray[np.float64]:
        """Run-clock stamps of the samples (s)."""
        return self._w.stamps

    @property
    def n_samples(self) -> int:
        """Number of samples in the window."""
        return int(self._w.stamps.size)

    def step_plan_records(self) -> list[MultiArrayRecord]:
        """One ``/gait/step_plan`` record per step, in step order."""
        return [plan.to_record() for plan in self.schedule.plans]

    def segment_angles(self, k: int) -> JointStateRecord:
        """Sample ``k`` as a ``/mocap/segment_angles`` record (rad, rad/s, order SEGMENTS)."""
        record = self._angles[k]
        if record is None:
            record = self._angles[k] = JointStateRecord(
                stamp_s=float(self._w.stamps[k]), names=SEGMENTS,
                position=self._w.angles[k], velocity=self._w.rates[k])
        return record

    def markers(self, k: int) -> MarkerArrayRecord:
        """Sample ``k`` as a ``/mocap/markers`` stick figure (world frame REP-103)."""
        record = self._markers[k]
        if record is None:
            record = self._markers[k] = stick_figure(
                {name: p[k] for name, p in self._w.points.items()},
                float(self._w.stamps[k]), x_offset_m=self.x_offset_m)
        return record

    def prerender(self, *, markers: bool = True) -> None:
        """Build every sample's records now; they are kept for ``segment_angles``/``markers``.

        A playback node does this at start-up, so that a tick of the walk only publishes.
        """
        for k in range(self.n_samples):
            self.segment_angles(k)
            if markers:
                self.markers(k)

    def due(self, start: int, now_s: float) -> range:
        """Indices ``start <= k`` of samples stamped at or before ``now_s`` (run clock)."""
        stop = int(np.searchsorted(self._w.stamps, now_s + _TIME_EPS_S, side='right'))
        return range(start, max(start, stop))
