"""ROS-free records that nodes publish and receive; the runtimes map them to ROS 2 messages.

``JointStateRecord`` <-> ``sensor_msgs/JointState``, ``MultiArrayRecord`` <->
``std_msgs/Float64MultiArray``, ``MarkerArrayRecord`` <-> ``visualization_msgs/MarkerArray``,
``DiagnosticRecord`` <-> ``diagnostic_msgs/DiagnosticArray`` (one status), ``ClockRecord`` <->
``rosgraph_msgs/Clock``. ``StepPlan`` is the
typed view of a ``/gait/step_plan`` array. Times are float seconds of the run clock; integer
nanoseconds appear only at the ROS and bag edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gait_contract.joints import N_COORDINATES, Stance
from gait_contract.layouts import STEP_PLAN, ArrayLayout

__all__ = [
    'ClockRecord',
    'DiagnosticRecord',
    'JointStateRecord',
    'LineStrip',
    'MarkerArrayRecord',
    'MultiArrayRecord',
    'StepPlan',
]


def _vec(values: object) -> NDArray[np.float64]:
    arr = np.array(values, dtype=float).reshape(-1)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class JointStateRecord:
    """A stamped set of named joint values (``sensor_msgs/JointState``).

    ``position`` in rad, ``velocity`` in rad/s, ``effort`` in N·m; empty arrays mean "not
    given", as in ROS.
    """

    stamp_s: float
    names: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64] = field(default_factory=lambda: _vec([]))
    effort: NDArray[np.float64] = field(default_factory=lambda: _vec([]))

    def __post_init__(self) -> None:
        object.__setattr__(self, 'names', tuple(self.names))
        for name in ('position', 'velocity', 'effort'):
            object.__setattr__(self, name, _vec(getattr(self, name)))


@dataclass(frozen=True)
class MultiArrayRecord:
    """A ``Float64MultiArray``: ``dims`` are ``(label, size, stride)`` as in ROS."""

    dims: tuple[tuple[str, int, int], ...]
    data: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'dims', tuple((str(a), int(b), int(c)) for a, b, c in self.dims))
        object.__setattr__(self, 'data', _vec(self.data))

    @classmethod
    def flat(cls, layout: ArrayLayout, data: object) -> MultiArrayRecord:
        """A 1-D array labelled with ``layout`` (checks the length)."""
        arr = _vec(data)
        if arr.size != layout.size:
            raise ValueError(f'array of {arr.size} values for a layout of {layout.size}')
        return cls(((layout.label, layout.size, layout.size),), arr)

    @classmethod
    def table(cls, row_label: str, columns: tuple[str, ...], data: object) -> MultiArrayRecord:
        """A 2-D row-major array: dim 0 = rows (``row_label``), dim 1 = labelled columns."""
        arr = np.array(data, dtype=float).reshape(-1, len(columns))
        rows, cols = arr.shape
        return cls(((row_label, rows, rows * cols), (','.join(columns), cols, cols)), arr)

    def as_table(self) -> NDArray[np.float64]:
        """The data reshaped by ``dims`` (rows x columns for a 2-D layout)."""
        if len(self.dims) <= 1:
            return np.asarray(self.data)
        return np.asarray(self.data).reshape([d[1] for d in self.dims])


@dataclass(frozen=True)
class LineStrip:
    """One polyline of a stick figure: points (k, 3) in m, world frame REP-103."""

    ns: str
    id: int
    points: NDArray[np.float64]
    rgba: tuple[float, float, float, float] = (0.2, 0.4, 0.9, 1.0)
    width_m: float = 0.03

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=float).reshape(-1, 3)
        pts.setflags(write=False)
        object.__setattr__(self, 'points', pts)


@dataclass(frozen=True)
class MarkerArrayRecord:
    """Stick-figure line strips, all stamped ``stamp_s`` in ``frame_id``."""

    stamp_s: float
    strips: tuple[LineStrip, ...]
    frame_id: str = 'world'


@dataclass(frozen=True)
class ClockRecord:
    """``rosgraph_msgs/Clock``: the run time of the simulation (s)."""

    stamp_s: float


@dataclass(frozen=True)
class DiagnosticRecord:
    """One ``diagnostic_msgs/DiagnosticStatus`` inside a ``DiagnosticArray``.

    ``level`` is 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    """

    stamp_s: float
    name: str
    level: int
    message: str
    hardware_id: str = ''
    values: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class StepPlan:
    """One step from heel strike to the next heel strike (other foot), DESIGN section 7.

    Boundary values are in model coordinates (order ``COORDINATES``) of *this* step's stance
    leg: ``z0``/``zT`` in rad, ``dz0``/``dzT`` in rad/s. Times in s on the run clock;
    ``t_toe_off_s`` is absolute (the trailing foot leaves the ground; end of double support).
    """

    index: int
    stance: Stance
    t_start_s: float
    duration_s: float
    t_toe_off_s: float
    z0: NDArray[np.float64]
    zT: NDArray[np.float64]
    dz0: NDArray[np.float64]
    dzT: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'stance', Stance(int(self.stance)))
        for name in ('z0', 'zT', 'dz0', 'dzT'):
            arr = _vec(getattr(self, name))
            if arr.size != N_COORDINATES:
                raise ValueError(f'step plan {name} has {arr.size} values, expected 5')
            object.__setattr__(self, name, arr)

    @property
    def t_end_s(self) -> float:
        """End of the step (s)."""
        return self.t_start_s + self.duration_s

    def to_array(self) -> NDArray[np.float64]:
        """The ``/gait/step_plan`` data, layout ``STEP_PLAN``."""
        head = [self.index, int(self.stance), self.t_start_s, self.duration_s, self.t_toe_off_s]
        return np.concatenate([head, self.z0, self.zT, self.dz0, self.dzT])

    def to_record(self) -> MultiArrayRecord:
        """The message record for ``/gait/step_plan``."""
        return MultiArrayRecord.flat(STEP_PLAN, self.to_array())

    @classmethod
    def from_array(cls, data: object) -> StepPlan:
        """Inverse of ``to_array``, validating what arrives from outside.

        Raises:
            ValueError: wrong length, a non-finite value, or a duration <= 0.
        """
        arr = np.asarray(data, dtype=float).reshape(-1)
        if arr.size != STEP_PLAN.size:
            raise ValueError(f'step plan has {arr.size} values, expected {STEP_PLAN.size}')
        if not np.all(np.isfinite(arr)):
            raise ValueError(f'step plan {arr[0]:g} has non-finite values')
        if arr[3] <= 0:
            raise ValueError(f'step plan {arr[0]:g} has duration {arr[3]:g} s (expected > 0)')
        n = N_COORDINATES
        return cls(
            index=int(arr[0]), stance=Stance(int(arr[1])), t_start_s=float(arr[2]),
            duration_s=float(arr[3]), t_toe_off_s=float(arr[4]),
            z0=arr[5:5 + n], zT=arr[5 + n:5 + 2 * n],
            dz0=arr[5 + 2 * n:5 + 3 * n], dzT=arr[5 + 3 * n:5 + 4 * n],
        )
