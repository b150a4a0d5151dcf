"""The timing contract of the closed loop (DESIGN section 6a), written once for both runtimes.

The loop is a sampled system on control ticks ``k`` (run time ``t_k = k / rate``)::

    plant:  publishes /clock = t_k, then x_k on /plant/segment_angles (stamp t_k)
    MPC:    solves from x_k (lockstep) or from x_k predicted one period ahead (realtime)
            and publishes u on /mpc/torque_command, stamped t_k (lockstep) or t_k+1 (realtime)
    plant:  integrates [t_k, t_k+1] with the command stamped t_k held (zero-order hold)

Stamps say which tick a message belongs to; no node guesses it from arrival time. The torque
command is a ``Float64MultiArray`` of the six torques (forward-command style: ``data`` holds
exactly the six values); its stamp travels in the layout, as a second dimension of size 1
labelled ``stamp_ns=<integer ns>`` (``command_record``, ``command_stamp``).

Every node runs on the plant's ``/clock`` (``use_sim_time``): run time 0 is the first step's
heel strike, as in the local runtime. What differs is who waits:

* ``lockstep`` (default, a simulation): the plant advances to ``t_k+1`` only once the command
  stamped ``t_k`` has arrived, or once ``clock.deadline_s`` of wall time has passed (then it
  holds the last command and counts a missed deadline). The walk does not depend on how fast
  any process runs.
* ``realtime`` (a real-time-style deployment): the plant ticks on its wall-clock timer and
  applies the newest command stamped at or before the tick; nobody waits. The MPC compensates
  one period of its own computation delay. A command that is not there in time is a missed
  deadline, and the last one is held.

``CommandGate`` is the plant's half of this (which command applies to a tick), ``Readiness``
and the ``/gait/ready`` records the start protocol: the plant starts the clock only when every
node it awaits has said it is ready (subscriptions matched, solver compiled and presolved).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import ConfigError
from gait_contract.layouts import TORQUE_COMMAND
from gait_contract.records import DiagnosticRecord, MultiArrayRecord
from gait_contract.schedule import tick as _tick

__all__ = [
    'AWAIT_KEY',
    'DEADLINE_KEY',
    'DEFAULT_AWAIT',
    'LOCKSTEP',
    'REALTIME',
    'TIMINGS',
    'TIMING_KEY',
    'CommandGate',
    'announced_steps',
    'check_timing',
    'command_record',
    'command_stamp',
    'command_tick',
    'parse_node_list',
    'ready_record',
]

LOCKSTEP = 'lockstep'
"""Sim time; the plant waits for the command of its tick (deterministic, any load)."""
REALTIME = 'realtime'
"""Wall-clock ticks, nobody waits; the MPC compensates one period of computation delay."""
TIMINGS: tuple[str, ...] = (LOCKSTEP, REALTIME)
"""Values of the ``timing`` parameter; the first is the default."""

TIMING_KEY = 'timing'
"""Parameter of the plant and the MPC (they must agree; ``gait-sim run --timing``)."""
DEADLINE_KEY = 'clock.deadline_s'
"""The plant's lockstep deadline: wall seconds it waits for a tick's command before it holds
the last one and counts a miss (0 = wait for ever)."""
AWAIT_KEY = 'clock.await_nodes'
"""Comma-separated names of the nodes whose ``/gait/ready`` the plant waits for."""
DEFAULT_AWAIT = 'mocap_playback,reference,mpc,recorder'
"""Every other node of the graph (DESIGN section 1)."""

_STAMP_PREFIX = 'stamp_ns='


def check_timing(value: object, key: str = TIMING_KEY) -> str:
    """``value`` if it is one of ``TIMINGS``, else ``ConfigError`` naming ``key``."""
    if not isinstance(value, str) or value not in TIMINGS:
        raise ConfigError(key, value, 'one of ' + ', '.join(TIMINGS))
    return value


def parse_node_list(text: object, key: str = AWAIT_KEY) -> tuple[str, ...]:
    """Node names from a comma-separated string (blanks dropped)."""
    if not isinstance(text, str):
        raise ConfigError(key, text, 'comma-separated node names')
    return tuple(n.strip() for n in text.split(',') if n.strip())


def command_tick(state_tick: int, timing: str) -> int:
    """The tick the MPC stamps its answer to the state of ``state_tick`` with."""
    return state_tick + 1 if timing == REALTIME else state_tick


def command_record(tau: object, stamp_s: float) -> MultiArrayRecord:
    """``/mpc/torque_command``: the six torques (N·m, order ``TORQUES``) stamped ``stamp_s``."""
    data = np.asarray(tau, dtype=float).reshape(-1)
    if data.size != TORQUE_COMMAND.size:
        raise ValueError(f'{data.size} torques, expected {TORQUE_COMMAND.size}')
    if not math.isfinite(stamp_s):
        raise ValueError(f'command stamp {stamp_s!r} is not finite')
    return MultiArrayRecord(
        ((TORQUE_COMMAND.label, TORQUE_COMMAND.size, TORQUE_COMMAND.size),
         (f'{_STAMP_PREFIX}{round(stamp_s * 1e9)}', 1, 1)), data)


def command_stamp(record: MultiArrayRecord) -> float | None:
    """The stamp (s) of a torque command, ``None`` for an unstamped one (e.g. typed by hand)."""
    for label, _, _ in record.dims[1:]:
        if label.startswith(_STAMP_PREFIX):
            try:
                return int(label[len(_STAMP_PREFIX):]) / 1e9
            except ValueError:
                return None
    return None


def ready_record(node: str, stamp_s: float, **values: object) -> DiagnosticRecord:
    """The ``/gait/ready`` message of ``node`` (level OK, message ``ready``)."""
    return DiagnosticRecord(stamp_s=stamp_s, name=node, level=0, message='ready',
                            hardware_id='gait', values=tuple(
                                (str(k), str(v)) for k, v in sorted(values.items())))


def announced_steps(record: object) -> int | None:
    """The number of steps the playback announces in its ``/gait/ready``.

    ``None`` for another node's message or one without a valid count.
    """
    if getattr(record, 'name', '') != 'mocap_playback':
        return None
    try:
        steps = int(dict(getattr(record, 'values', ()))['steps'])
    except (KeyError, TypeError, ValueError):
        return None
    return steps if steps >= 0 else None


@dataclass
class CommandGate:
    """The plant's side of the contract: which torque command holds over tick ``k``.

    ``offer`` takes every command that arrives; ``take(k)`` returns the command to hold over
    ``[t_k, t_k+1]`` and whether it was the one for ``k``. Lockstep: the command stamped
    exactly ``k`` (an unstamped one counts for the tick being waited on); realtime: the
    newest one stamped at or before ``k``. Otherwise the last command is held and the tick
    counted in ``held``. A command stamped before the tick in progress is ``late`` (dropped);
    one stamped later waits for its tick (``early``).
    """

    timing: str
    rate_hz: float
    held: int = 0
    """Ticks integrated without their command (missed deadlines)."""
    late: int = 0
    """Commands that arrived after their tick had been integrated (dropped)."""
    early: int = 0
    """Commands that arrived before their tick (kept until it)."""
    _pending: dict[int, NDArray[np.float64]] = field(default_factory=dict)
    _last: NDArray[np.float64] = field(default_factory=lambda: np.zeros(TORQUE_COMMAND.size))
    _tick: int = 0

    def __post_init__(self) -> None:
        check_timing(self.timing)

    @property
    def last(self) -> NDArray[np.float64]:
        """The command held most recently (zeros before the first)."""
        return self._last

    def begin(self, k: int) -> None:
        """The plant is now at tick ``k`` (waiting for its command)."""
        self._tick = k
        for stale in [s for s in self._pending if s < k and self.timing == LOCKSTEP]:
            del self._pending[stale]

    def offer(self, tau: NDArray[np.float64], stamp_s: float | None) -> None:
        """A command arrived (``stamp_s`` ``None``: unstamped)."""
        k = self._tick if stamp_s is None else _tick(stamp_s, self.rate_hz)
        if k < self._tick and self.timing == LOCKSTEP:
            self.late += 1
            return
        if k > self._tick:
            self.early += 1
        self._pending[k] = np.asarray(tau, dtype=float)

    def ready(self, k: int) -> bool:
        """The command for tick ``k`` is here (lockstep: the plant may advance)."""
        return k in self._pending

    def take(self, k: int) -> tuple[NDArray[np.float64], bool]:
        """``(command held over [t_k, t_k+1], fresh)``; counts a held tick when not fresh."""
        if self.timing == LOCKSTEP:
            tau = self._pending.pop(k, None)
        else:
            due = [s for s in self._pending if s <= k]
            tau = self._pending[max(due)] if due else None
            for s in due:
                del self._pending[s]
            if tau is not None and max(due) < k:
                self._last = tau
                self.held += 1
                return tau, False
        if tau is None:
            self.held += 1
            return self._last, False
        self._last = tau
        return tau, True
