"""Labelled ``Float64MultiArray`` layouts (DESIGN section 8).

A layout's ``MultiArrayDimension.label`` holds the comma-separated names of the elements
along that dimension, so any subscriber can decode the array without this package.
"""

from __future__ import annotations

from typing import NamedTuple

from gait_contract.joints import COORDINATES, SEGMENTS, TORQUES

__all__ = [
    'CAPTURE_COLUMNS',
    'ArrayLayout',
    'MPC_DIAGNOSTICS',
    'PREDICTION_COLUMNS',
    'STEP_PLAN',
    'TORQUE_COMMAND',
    'SolveStatus',
]


class ArrayLayout(NamedTuple):
    """A flat labelled array: element names in order."""

    fields: tuple[str, ...]

    @property
    def size(self) -> int:
        """Number of elements."""
        return len(self.fields)

    @property
    def label(self) -> str:
        """The ``layout.dim[0].label`` text."""
        return ','.join(self.fields)

    def index(self, field: str) -> int:
        """Position of ``field``."""
        return self.fields.index(field)


STEP_PLAN = ArrayLayout(
    ('index', 'stance', 't_start', 'duration', 't_toe_off')
    + tuple(f'{group}.{c}' for group in ('z0', 'zT', 'dz0', 'dzT') for c in COORDINATES)
)
"""``[index, stance (0 right, 1 left), t_start (s), duration (s), t_toe_off (s, absolute),
z0 x5 (rad), zT x5 (rad), dz0 x5 (rad/s), dzT x5 (rad/s)]``; the boundary values are in model
coordinate order ``COORDINATES`` of the step's own stance leg."""

TORQUE_COMMAND = ArrayLayout(TORQUES)
"""Six joint torques, N·m, order ``TORQUES``."""

MPC_DIAGNOSTICS = ArrayLayout((
    'stamp', 'solve_ms', 'iterations', 'status', 'cost', 'horizon', 'step_index',
    'solves', 'failures', 'deadline_misses',
))
"""One row per MPC solve: stamp (s), wall time (ms), solver iterations, ``SolveStatus``
code, cost, knots left in the shrinking horizon, step index, then running counts."""

PREDICTION_COLUMNS: tuple[str, ...] = ('t',) + SEGMENTS
"""Columns of ``/mpc/prediction`` (2-D: rows = horizon knots): time (s), then the predicted
segment angles (rad) in anatomical order."""


CAPTURE_COLUMNS: tuple[str, ...] = ('t',) + SEGMENTS
"""Columns of ``/mocap/capture_frames`` (2-D: rows = frames): run time (s), then the captured
segment angles (rad) in anatomical order."""


class SolveStatus:
    """Codes in the ``status`` field of ``MPC_DIAGNOSTICS``."""

    SUCCESS = 0
    """Converged."""
    ACCEPTABLE = 1
    """Stopped early at an acceptable point or the iteration limit; plan used."""
    FAILED = 2
    """Failed (infeasible, error); the last plan is held/shifted."""
    LATE = 3
    """Converged but slower than the control period; counted as a deadline miss."""
