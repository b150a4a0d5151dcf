"""Joint, segment and coordinate names, and the sign convention (DESIGN section 2).

This module is the one place that defines the order of every angle and torque vector.

Sign convention
---------------
The model lives in the sagittal plane seen from the subject's right side, walking to the
right: progression is +x, vertical is +y. Every angle is an *absolute* segment angle measured
from the vertical, counter-clockwise positive:

* a positive thigh or shin angle swings the distal end (knee, ankle) forward (+x);
* a positive trunk angle ``psi`` leans the trunk back (its upper end moves to -x).

Model coordinates ``z = [psi, alpha1, alpha2, beta1, beta2]`` (order ``COORDINATES``) are
trunk, stance thigh, swing thigh, stance shin, swing shin; index 1 is the stance leg of the
pinned single-support model. On topics legs are named anatomically (order ``SEGMENTS``), and
the stance/swing to right/left mapping changes with every step.

Model inputs ``w = [u1, u2, q1, q2, P1, P2]`` (order ``INPUTS``) are the knee torques ``u``,
the hip torques ``q`` and the ankle torques ``P`` of stance (1) and swing (2) leg, in N·m.
``q_i`` acts on thigh ``i`` (counter-clockwise positive) and its reaction on the trunk;
``u_i`` acts on shin ``i`` and its reaction on thigh ``i``; ``P_i`` is the torque the shin
exerts on the foot/ground, so the ground acts with ``-P_i`` on shin ``i``. The generalised
forces are ``Q = C w`` with the seed's ``C`` (DESIGN section 4). On topics torques are named
anatomically (order ``TORQUES``).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

__all__ = [
    'COORDINATES',
    'INPUTS',
    'N_COORDINATES',
    'N_INPUTS',
    'SEGMENTS',
    'STATE_DIM',
    'Stance',
    'TORQUES',
    'coordinates_from_segments',
    'inputs_from_torques',
    'segments_from_coordinates',
    'torques_from_inputs',
]

COORDINATES: tuple[str, ...] = ('psi', 'alpha1', 'alpha2', 'beta1', 'beta2')
"""Model coordinates: trunk, stance thigh, swing thigh, stance shin, swing shin (rad)."""

SEGMENTS: tuple[str, ...] = ('trunk', 'right_thigh', 'left_thigh', 'right_shin', 'left_shin')
"""Anatomical segment names on topics, JointState ``name`` order."""

TORQUES: tuple[str, ...] = (
    'right_hip', 'left_hip', 'right_knee', 'left_knee', 'right_ankle', 'left_ankle',
)
"""Anatomical torque names on ``/mpc/torque_command`` (N·m)."""

INPUTS: tuple[str, ...] = ('u1', 'u2', 'q1', 'q2', 'P1', 'P2')
"""Model inputs: knee, hip and ankle torques of stance (1) and swing (2) leg (N·m)."""

N_COORDINATES = len(COORDINATES)
N_INPUTS = len(INPUTS)
STATE_DIM = 2 * N_COORDINATES
"""State ``x = [z, dz]``: angles (rad) then rates (rad/s)."""


class Stance(IntEnum):
    """Which leg carries the body; the value is the one on ``/gait/step_plan``."""

    RIGHT = 0
    LEFT = 1

    @property
    def other(self) -> Stance:
        """The opposite leg."""
        return Stance.LEFT if self is Stance.RIGHT else Stance.RIGHT

    @property
    def label(self) -> str:
        """``'right'`` or ``'left'``."""
        return self.name.lower()


# For each stance: position in SEGMENTS of [psi, alpha1, alpha2, beta1, beta2].
_SEG_INDEX = {
    Stance.RIGHT: np.array([0, 1, 2, 3, 4]),
    Stance.LEFT: np.array([0, 2, 1, 4, 3]),
}
# For each stance: position in TORQUES of [u1, u2, q1, q2, P1, P2].
_TORQUE_INDEX = {
    Stance.RIGHT: np.array([2, 3, 0, 1, 4, 5]),
    Stance.LEFT: np.array([3, 2, 1, 0, 5, 4]),
}


def segments_from_coordinates(z: NDArray[np.float64], stance: Stance) -> NDArray[np.float64]:
    """Reorder model coordinates into anatomical segment order.

    Args:
        z: model values, shape (..., 5), order ``COORDINATES`` (angles, rates or torques).
        stance: the stance leg of the current step.

    Returns:
        The same values, shape (..., 5), order ``SEGMENTS``.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    out[..., _SEG_INDEX[Stance(stance)]] = z
    return out


def coordinates_from_segments(theta: NDArray[np.float64], stance: Stance) -> NDArray[np.float64]:
    """Reorder anatomical segment values into model coordinates (inverse of the above)."""
    theta = np.asarray(theta, dtype=float)
    return theta[..., _SEG_INDEX[Stance(stance)]]


def torques_from_inputs(w: NDArray[np.float64], stance: Stance) -> NDArray[np.float64]:
    """Model inputs (order ``INPUTS``) to anatomical torques (order ``TORQUES``), N·m."""
    w = np.asarray(w, dtype=float)
    out = np.empty_like(w)
    out[..., _TORQUE_INDEX[Stance(stance)]] = w
    return out


def inputs_from_torques(tau: NDArray[np.float64], stance: Stance) -> NDArray[np.float64]:
    """Anatomical torques (order ``TORQUES``) to model inputs (order ``INPUTS``), N·m."""
    tau = np.asarray(tau, dtype=float)
    return tau[..., _TORQUE_INDEX[Stance(stance)]]
