"""Which step plan is active at a stamp: step boundaries quantised to the control grid.

The plant and the MPC run on one control clock of ``rate_hz`` (ticks ``k``, stamps
``k / rate_hz`` s). Step boundaries from motion capture fall between ticks, so both nodes
snap them to the nearest tick with the same rule and therefore agree on the active step:
step ``i`` owns the ticks ``round(t_start * rate) <= k < round(t_end * rate)``. At the last
step's end tick no step is active (the walk is over). A step always keeps at least one tick.

``PHASES`` names the phase modes of a run (the ``phases`` parameter of the playback, MPC and
plant nodes, ``gait-sim run --phases``, the launch argument ``phases:=``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

from gait_contract.errors import ConfigError
from gait_contract.records import StepPlan

__all__ = [
    'DOUBLE_SUPPORT',
    'PHASES',
    'SEED_PHASES',
    'active_plan',
    'check_phases',
    'decode_plan',
    'phases_for_mode',
    'run_mode_label',
    'end_tick',
    'quantise_plan',
    'quantise_plans',
    'step_ticks',
    'tick',
]

SEED_PHASES = 'seed'
"""The seed's phases: two single-support phases per stride, the stance ankle pinned."""
DOUBLE_SUPPORT = 'double-support'
"""Each step is double support (both feet loaded) from its heel strike to ``t_toe_off``,
then single support (issue 7; ``docs/double_support.md``)."""
PHASES: tuple[str, ...] = (DOUBLE_SUPPORT, SEED_PHASES)
"""Values of the ``phases`` parameter; the first is the default (double support: the
accurate walk, real time with its real-time iteration, issue 15)."""


def decode_plan(record: Any) -> StepPlan:
    """A ``/gait/step_plan`` (or captured-boundary) record as a ``StepPlan``.

    Raises:
        ValueError: a malformed record (wrong size, non-finite values, no ``data``).
    """
    try:
        return StepPlan.from_array(record.data)
    except (ValueError, AttributeError, TypeError) as err:
        raise ValueError(str(err)) from err


def phases_for_mode(mode: str, phases: str | None) -> str | None:
    """The phase mode a run of ``mode`` uses when ``phases`` is not given.

    Tracking runs in the seed's phases (the double-support MPC has no tracking mode); a
    predictive run keeps ``None`` (the configuration's, ``PHASES[0]`` by default).
    """
    if phases is None and mode == 'tracking':
        return SEED_PHASES
    return phases


def check_phases(value: object, key: str = 'phases') -> str:
    """``value`` if it is one of ``PHASES``, else ``ConfigError`` naming ``key``."""
    if not isinstance(value, str) or value not in PHASES:
        raise ConfigError(key, value, 'one of ' + ', '.join(PHASES))
    return value


def run_mode_label(mode: str, phases: str) -> str:
    """The run's ``mode`` label in a bag's metadata (so in ``metrics.json`` and the report).

    The seed phases keep the plain mode (``predictive``/``tracking``, DESIGN section 11);
    another phase mode is appended: ``predictive, double-support``.
    """
    return mode if phases == SEED_PHASES else f'{mode}, {phases}'


def tick(t_s: float, rate_hz: float) -> int:
    """The control tick nearest to ``t_s`` (s) on a grid of ``rate_hz`` (Hz).

    Rounds half away from zero after removing float noise, so ``tick(k / r, r) == k``.
    """
    x = t_s * rate_hz
    return math.floor(x + 0.5 + 1e-9) if x >= 0 else -math.floor(-x + 0.5 + 1e-9)


def step_ticks(plan: StepPlan, rate_hz: float) -> tuple[int, int]:
    """``(first tick, end tick)`` of ``plan``: the step owns ``first <= k < end``."""
    k0 = tick(plan.t_start_s, rate_hz)
    k1 = max(tick(plan.t_end_s, rate_hz), k0 + 1)
    return k0, k1


_CACHE_SIZE = 64
_quantised: dict[int, tuple[StepPlan, float, int, int, StepPlan]] = {}
"""``id(plan) -> (plan, rate, first tick, end tick, quantised plan)``. The entry holds
``plan`` itself, so its id cannot be reused while cached (plans are immutable)."""


def _quantise(plan: StepPlan, rate_hz: float) -> tuple[int, int, StepPlan]:
    """``(*step_ticks(plan, rate_hz), quantise_plan(plan, rate_hz))``, memoised per plan."""
    entry = _quantised.get(id(plan))
    if entry is not None and entry[0] is plan and entry[1] == rate_hz:
        return entry[2], entry[3], entry[4]
    k0, k1 = step_ticks(plan, rate_hz)
    t0, t1 = k0 / rate_hz, k1 / rate_hz
    toe = min(max(tick(plan.t_toe_off_s, rate_hz) / rate_hz, t0), t1)
    q = dataclasses.replace(plan, t_start_s=t0, duration_s=t1 - t0, t_toe_off_s=toe)
    if len(_quantised) >= _CACHE_SIZE:
        _quantised.clear()
    _quantised[id(plan)] = (plan, rate_hz, k0, k1, q)
    return k0, k1, q


def quantise_plan(plan: StepPlan, rate_hz: float) -> StepPlan:
    """``plan`` with start and duration snapped to the control grid (boundary values kept).

    ``t_toe_off_s`` is snapped too and clipped into the quantised step. The result is
    memoised per plan object and rate (a plan is immutable), so asking again per control
    tick returns the same object without rebuilding or re-validating it.
    """
    return _quantise(plan, rate_hz)[2]


def quantise_plans(plans: Iterable[StepPlan], rate_hz: float) -> tuple[StepPlan, ...]:
    """All plans quantised and sorted by start time (one per index; the last one received wins)."""
    by_index: dict[int, StepPlan] = {}
    for plan in plans:
        by_index[plan.index] = plan
    out = [quantise_plan(p, rate_hz) for p in by_index.values()]
    return tuple(sorted(out, key=lambda p: (p.t_start_s, p.index)))


def active_plan(plans: Sequence[StepPlan], t_s: float, rate_hz: float) -> StepPlan | None:
    """The quantised plan owning the tick of ``t_s``, or ``None`` before the first / after the last.

    Args:
        plans: step plans (raw or already quantised; any order).
        t_s: stamp on the run clock (s).
        rate_hz: control rate (Hz).

    Returns:
        The quantised ``StepPlan`` (times on the control grid), or ``None``. Where
        quantised steps overlap, the one with the later start wins (a new step has begun).
    """
    k = tick(t_s, rate_hz)
    found: StepPlan | None = None
    quantised: StepPlan | None = None
    for plan in plans:
        k0, k1, q = _quantise(plan, rate_hz)
        if k0 <= k < k1 and (found is None or plan.t_start_s > found.t_start_s):
            found, quantised = plan, q
    return quantised


def end_tick(plans: Sequence[StepPlan], rate_hz: float) -> int | None:
    """The end tick of the last step (the walk's final stamp is ``end_tick / rate_hz``)."""
    if not plans:
        return None
    return max(step_ticks(p, rate_hz)[1] for p in plans)
