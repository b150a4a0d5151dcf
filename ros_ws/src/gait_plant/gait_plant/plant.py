"""The plant: the nonlinear 5-link model integrated under zero-order-hold torques (DESIGN 6-7).

``Plant`` carries the state ``x = [z, dz]`` in the model coordinates of the current stance leg
(``gait_contract.joints``), the stance leg, the run-clock time and the world position of the
stance ankle. ``advance(w, duration_s)`` integrates with the torques ``w`` held (RK4 at the
internal rate by default) with the stance ankle pinned, and counts swing-ankle ground
penetration at every internal step (the heights come out of the same compiled call as the
states, ``gait_plant.integrator``). ``change_stance(new)`` swaps the legs at a step change:

* ``'relabel'`` (seed mode): ``z, dz -> relabel(z), relabel(dz)``, velocities kept;
* ``'impact'``: a rigid, perfectly plastic impact of the swing ankle with the ground, the old
  stance foot leaving without impulse. With the free-hip coordinates ``q`` of the model
  (``f_free_mass_matrix`` ``M``, ankle Jacobian ``J2`` of the landing ankle) the post-impact
  rates solve ``M dq+ - J2^T L = M dq-``, ``J2 dq+ = 0`` (momentum balance with the ground
  impulse ``L`` (N·s) at the landing ankle, which is at rest afterwards); then relabel.

World frame of the model plane: x forward, y up, the ground at ``y = 0``. The new stance
ankle is the old swing ankle; its x is carried over exactly and its y is set on the ground
(the landing height is reported).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import ConfigError
from gait_contract.joints import (
    N_COORDINATES,
    N_INPUTS,
    STATE_DIM,
    Stance,
    segments_from_coordinates,
)
from gait_contract.records import StepPlan
from gait_model.dynamics import JOINT_POINTS, relabel_state
from gait_plant.integrator import FastFunction, make_integrator

__all__ = ['IMPACT_MODES', 'INTEGRATORS', 'PenetrationReport', 'Plant', 'PlantSettings']

IMPACT_MODES: tuple[str, ...] = ('relabel', 'impact')
INTEGRATORS: tuple[str, ...] = ('rk4', 'adaptive')


@dataclass(frozen=True)
class PlantSettings:
    """Rates, integrator and stance-change mode of the plant."""

    rate_hz: float = field(default=100.0, metadata={'key': 'plant.rate_hz'})
    """Control rate (Hz), default 100: the plant publishes its state at this rate and holds
    each torque command for one period."""
    internal_rate_hz: float = field(default=1000.0, metadata={'key': 'plant.internal_rate_hz'})
    """Internal integration rate (Hz), default 1000 (>= ``rate_hz``)."""
    impact: str = field(default='relabel', metadata={'key': 'plant.impact'})
    """Stance change: ``'relabel'`` (seed mode, default) or ``'impact'`` (rigid impact map)."""
    integrator: str = field(default='rk4', metadata={'key': 'plant.integrator'})
    """``'rk4'`` (fixed step, default) or ``'adaptive'`` (DOP853, slow, for checks)."""
    ground_tolerance_m: float = field(default=0.005,
                                      metadata={'key': 'plant.ground_tolerance_m'})
    """Swing ankle below ``-value`` (m) counts as ground penetration, default 0.005."""

    PARAMETERS: ClassVar[dict[str, Any]]

    def __post_init__(self) -> None:
        for name, key in (('rate_hz', 'plant.rate_hz'),
                          ('internal_rate_hz', 'plant.internal_rate_hz')):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(key, v, 'a finite rate > 0 (Hz)')
        if self.internal_rate_hz < self.rate_hz:
            raise ConfigError('plant.internal_rate_hz', self.internal_rate_hz,
                              f'a rate >= plant.rate_hz ({self.rate_hz} Hz)')
        if self.impact not in IMPACT_MODES:
            raise ConfigError('plant.impact', self.impact, ' or '.join(IMPACT_MODES))
        if self.integrator not in INTEGRATORS:
            raise ConfigError('plant.integrator', self.integrator, ' or '.join(INTEGRATORS))
        g = self.ground_tolerance_m
        if not (isinstance(g, int | float) and math.isfinite(g) and g >= 0):
            raise ConfigError('plant.ground_tolerance_m', g, 'a length >= 0 (m)')

    @property
    def period_s(self) -> float:
        """Control period (s)."""
        return 1.0 / self.rate_hz

    @classmethod
    def from_parameters(cls, get: Callable[[str], Any]) -> PlantSettings:
        """Read ``PARAMETERS`` through ``get(name)`` (``None`` keeps the default)."""
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            value = get(f.metadata['key'])
            if value is None:
                continue
            if isinstance(f.default, float):
                if isinstance(value, bool) or not isinstance(value, int | float | str):
                    raise ConfigError(f.metadata['key'], value, 'a number')
                try:
                    value = float(value)
                except ValueError:
                    raise ConfigError(f.metadata['key'], value, 'a number') from None
            elif not isinstance(value, str):
                raise ConfigError(f.metadata['key'], value, 'a string')
            kwargs[f.name] = value
        return cls(**kwargs)


PlantSettings.PARAMETERS = {f.metadata['key']: f.default
                            for f in dataclasses.fields(PlantSettings)}


@dataclass
class PenetrationReport:
    """Swing-ankle ground penetration seen by the plant (counts over internal steps)."""

    samples: int = 0
    """Internal steps with the swing ankle below ``-ground_tolerance_m``."""
    events: int = 0
    """Times the ankle went below (entries into penetration)."""
    max_depth_m: float = 0.0
    """Deepest point below the ground (m, positive)."""


class Plant:
    """The integrated model with a pinned stance ankle (see the module docstring).

    Args:
        model: a ``gait_model.BipedModel``.
        settings: rates, integrator, impact mode.
    """

    def __init__(self, model: Any, settings: PlantSettings | None = None) -> None:
        self.model = model
        self.settings = settings or PlantSettings()
        x = ca.SX.sym('x', STATE_DIM)
        swing_y = ca.Function('swing_y', [x], [model.f_swing_ankle(x[:N_COORDINATES])[1]])
        self.integrator = make_integrator(model, self.settings.integrator,
                                          self.settings.internal_rate_hz, output=swing_y)
        self._f_swing = FastFunction(model.f_swing_ankle)
        self._f_input = FastFunction(model.f_input_matrix)
        # (a model without stick-figure points, e.g. a linearised test model, can still be
        # integrated; only ``joint_points`` needs them)
        f_points = getattr(model, 'f_points', None)
        self._f_points = None if f_points is None else FastFunction(f_points)
        self.x = np.zeros(STATE_DIM)
        self.stance = Stance.RIGHT
        self.t_s = 0.0
        self.stance_ankle = np.zeros(2)
        self.w = np.zeros(N_INPUTS)
        self.penetration = PenetrationReport()
        self.landing_heights_m: list[float] = []
        self.impulses: list[NDArray[np.float64]] = []
        self._below = False

    # -- state ----------------------------------------------------------------------------
    def reset(self, plan: StepPlan, stance_ankle_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """Start at ``plan``'s start posture and velocity, time ``plan.t_start_s``."""
        self.x = np.concatenate([plan.z0, plan.dz0]).astype(float)
        self.stance = Stance(plan.stance)
        self.t_s = float(plan.t_start_s)
        self.stance_ankle = np.asarray(stance_ankle_xy, dtype=float).copy()
        self.w = np.zeros(N_INPUTS)
        self.penetration = PenetrationReport()
        self.landing_heights_m = []
        self.impulses = []
        self._below = self.swing_height(self.x[:N_COORDINATES]) < -self.settings.ground_tolerance_m

    def set_state(self, x: NDArray[np.float64], stance: Stance, t_s: float) -> None:
        """Overwrite the state (model coordinates of ``stance``) and time."""
        self.x = np.asarray(x, dtype=float).reshape(STATE_DIM).copy()
        self.stance = Stance(stance)
        self.t_s = float(t_s)

    def swing_height(self, z: NDArray[np.float64]) -> float:
        """Swing-ankle height above the ground (m) for posture ``z`` of the current stance."""
        return float(self.stance_ankle[1] + self._f_swing.call(z)[0][0, 1])

    # -- integration ----------------------------------------------------------------------
    @staticmethod
    def _checked_inputs(w: NDArray[np.float64], duration_s: float) -> NDArray[np.float64]:
        """``w`` as a (6,) float array; ``ValueError`` on non-finite torques or ``T < 0``."""
        w = np.asarray(w, dtype=float).reshape(N_INPUTS)
        if not np.all(np.isfinite(w)):
            raise ValueError('torques must be finite')
        if duration_s < 0:
            raise ValueError('duration must be >= 0')
        return w

    def advance(self, w: NDArray[np.float64], duration_s: float) -> NDArray[np.float64]:
        """Integrate ``duration_s`` (s) with the model inputs ``w`` (6, N·m) held.

        Returns:
            The states at every internal step, shape (k, 10); the plant's state and time
            are advanced to the last one.

        Raises:
            ValueError: non-finite torques or a negative duration.
        """
        w = self._checked_inputs(w, duration_s)
        if duration_s == 0:
            return self.x[None, :].copy()
        self.w = w.copy()
        states, swing_y = self.integrator.advance_outputs(self.x, w, duration_s)
        heights = self.stance_ankle[1] + swing_y[:, 0]
        below = heights < -self.settings.ground_tolerance_m
        if below.any():
            pen = self.penetration
            pen.samples += int(np.count_nonzero(below))
            pen.max_depth_m = max(pen.max_depth_m, float(-heights[below].min()))
            pen.events += int(below[0] and not self._below)
            pen.events += int(np.count_nonzero(below[1:] & ~below[:-1]))
        self._below = bool(below[-1])
        self.x = states[-1].copy()
        self.t_s += duration_s
        return states

    def change_stance(self, new_stance: Stance) -> None:
        """Swap stance and swing leg (``settings.impact`` decides the velocities)."""
        new_stance = Stance(new_stance)
        if new_stance == self.stance:
            return
        z, dz = self.x[:N_COORDINATES], self.x[N_COORDINATES:]
        swing = self.stance_ankle + np.asarray(self.model.f_swing_ankle(z)).reshape(2)
        self.landing_heights_m.append(float(swing[1]))
        if self.settings.impact == 'impact':
            dz = self._impact_rates(z, dz)
        self.x = relabel_state(np.concatenate([z, dz]))
        self.w = self.w[[1, 0, 3, 2, 5, 4]]  # held inputs in the new labels
        self.stance = new_stance
        self.stance_ankle = np.array([swing[0], 0.0])
        self._below = False

    def _impact_rates(self, z: NDArray[np.float64], dz: NDArray[np.float64]) -> NDArray:
        """Post-impact rates (old labels) of a plastic impact at the swing ankle."""
        m = self.model
        q = m.free_coordinates(z, self.stance_ankle)
        dq = m.free_velocities(z, dz)
        M = m.free_mass_matrix(q)
        J2 = m.ankle_jacobians(q)[2:4]
        n = M.shape[0]
        kkt = np.block([[M, -J2.T], [J2, np.zeros((2, 2))]])
        rhs = np.concatenate([M @ dq, np.zeros(2)])
        sol = np.linalg.solve(kkt, rhs)
        self.impulses.append(sol[n:].copy())
        return sol[2:n]

    # -- outputs --------------------------------------------------------------------------
    def generalised_torques(self, w: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``Q = C(z) [w; 0; 0]`` (5, N·m), model coordinate order, for the held ``w``."""
        w = self.w if w is None else np.asarray(w, dtype=float)
        C = self._f_input.call(self.x[:N_COORDINATES])[0].T.copy()  # (5, 8)
        return C[:, :N_INPUTS] @ w

    def segment_state(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(angles, rates, efforts)`` in anatomical order ``SEGMENTS`` (rad, rad/s, N·m)."""
        s = self.stance
        return (segments_from_coordinates(self.x[:N_COORDINATES], s),
                segments_from_coordinates(self.x[N_COORDINATES:], s),
                segments_from_coordinates(self.generalised_torques(), s))

    def joint_points(self) -> dict[str, NDArray[np.float64]]:
        """Stick-figure points in the world model plane (m): ``gait_model.JOINT_POINTS``."""
        if self._f_points is None:
            raise AttributeError('the plant model has no f_points (stick-figure points)')
        pts = self._f_points.call(self.x[:N_COORDINATES])[0] + self.stance_ankle
        return {name: pts[i].copy() for i, name in enumerate(JOINT_POINTS)}

    def energy(self) -> float:
        """Total mechanical energy ``T + V`` (J), ``V`` from the stance ankle height."""
        t, v = self.model.energy(self.x[:N_COORDINATES], self.x[N_COORDINATES:])
        return float(t + v)
