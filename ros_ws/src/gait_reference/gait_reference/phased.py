"""The analytic reference of a step that starts in double support (``--phases double-support``).

The ballistic solution (``boundary_value.ballistic_step``) is the free motion of the linearised
single-support model; the closed chain of double support has no such solution in the seed's
normal coordinates. So a step with double support until ``t_ds`` (s from the step start) is
referenced in two pieces, from the plan's boundary values and its toe-off time only:

* ``0 <= t < t_ds``: the cubic Hermite from ``(z0, dz0)`` to ``(zT, dzT)`` over the whole step;
* ``t_ds <= t <= T``: the ballistic step from the Hermite's posture at ``t_ds`` to ``zT`` over
  the remaining ``T - t_ds`` (single support).

The posture is continuous at ``t_ds``; the rates jump there (the ballistic piece chooses its own
start rates, as every ballistic step does at its start).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gait_reference.boundary_value import BallisticStep, ballistic_step

__all__ = ['PhasedStep', 'hermite', 'phased_step']


def hermite(t: ArrayLike, duration_s: float, z0: ArrayLike, dz0: ArrayLike, zT: ArrayLike,
            dzT: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cubic Hermite posture (rad) and rates (rad/s) at ``t`` (s, clipped to ``[0, T]``).

    Shapes: (5,) each for a scalar ``t``, (k, 5) for k times.
    """
    T = float(duration_s)
    tt = np.clip(np.asarray(t, dtype=float), 0.0, T)
    s = (tt / T)[..., None]
    z0, dz0, zT, dzT = (np.asarray(v, dtype=float) for v in (z0, dz0, zT, dzT))
    h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
    h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
    z = h00 * z0 + h10 * T * dz0 + h01 * zT + h11 * T * dzT
    d00, d10 = 6 * s ** 2 - 6 * s, 3 * s ** 2 - 4 * s + 1
    d01, d11 = -6 * s ** 2 + 6 * s, 3 * s ** 2 - 2 * s
    dz = (d00 * z0 + d01 * zT) / T + d10 * dz0 + d11 * dzT
    return z, dz


@dataclass(frozen=True)
class PhasedStep:
    """The two-piece reference of one step (see the module docstring); times from its start."""

    duration_s: float
    t_ds: float
    """End of double support (s from the step start), ``0 < t_ds < duration_s``."""
    z0: NDArray[np.float64]
    dz0: NDArray[np.float64]
    zT: NDArray[np.float64]
    dzT: NDArray[np.float64]
    single: BallisticStep
    """The ballistic piece, its time measured from ``t_ds``."""

    def evaluate(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posture (rad) and rates (rad/s) at ``t`` (s from the step start).

        Shapes: (5,) each for a scalar ``t``, (k, 5) for k times.
        """
        tt = np.asarray(t, dtype=float)
        if tt.ndim == 0:
            if tt < self.t_ds:
                return hermite(tt, self.duration_s, self.z0, self.dz0, self.zT, self.dzT)
            return self.single.evaluate(min(float(tt), self.duration_s) - self.t_ds)
        tt = tt.reshape(-1)
        z = np.empty((tt.size, 5))
        dz = np.empty((tt.size, 5))
        first = tt < self.t_ds
        if first.any():
            z[first], dz[first] = hermite(tt[first], self.duration_s, self.z0, self.dz0,
                                          self.zT, self.dzT)
        if not first.all():
            rest = ~first
            z[rest], dz[rest] = self.single.evaluate(
                np.minimum(tt[rest], self.duration_s) - self.t_ds)
        return z, dz


def phased_step(B1: ArrayLike, A: ArrayLike, z0: ArrayLike, dz0: ArrayLike, zT: ArrayLike,
                dzT: ArrayLike, duration_s: float, t_ds: float,
                g: float = 9.81) -> PhasedStep | BallisticStep:
    """The reference of a step with double support until ``t_ds`` (s from its start).

    Without a double-support part (``t_ds <= 0``) or without a single-support one
    (``t_ds >= duration_s``, then the Hermite alone would apply) the plain ballistic step of
    the whole duration is returned.

    Raises:
        gait_contract.errors.GaitInputError: the ballistic piece is resonant
            (``ballistic_step``).
    """
    if not 0.0 < t_ds < duration_s:
        return ballistic_step(B1, A, z0, zT, duration_s, g)
    z_ds, _ = hermite(t_ds, duration_s, z0, dz0, zT, dzT)
    single = ballistic_step(B1, A, z_ds, zT, duration_s - t_ds, g)
    return PhasedStep(float(duration_s), float(t_ds), *(np.asarray(v, dtype=float).copy()
                                                        for v in (z0, dz0, zT, dzT)), single)
