"""Held-out validation: a setting chosen without the trials it is scored on (issue 16).

``gait-sim batch ... --loso`` runs every trial x setting once (the batch), then for each
subject picks the setting with the lowest mean ``metric`` over the *other* subjects' trials
and scores the held-out subject's trials with it. ``--lopo`` does the same by walking pace
(fast, normal, slow; from the trial's step time): whether a setting chosen at the other paces
carries over to this one. The held-out scores are what a setting chosen this way is worth on
trials nobody tuned for; the in-sample best setting's scores stand beside them. Only
successful runs count; a setting with a failed run in the other groups is not chosen while one
without failures exists (as the batch's ``best``). With a knee band (``--knee-band DEG``) the
choice is, among those, the setting with the fewest of the other groups' trials whose swing
knee peaks more than ``DEG`` off the capture's (``swing_knee_err_deg``), then the lowest
metric: a gait-lab check of the swing next to the RMS, applied to the trials chosen on only.

Subjects come from the trial names: CMU's ``SS_TT`` is subject ``SS``; any other name is a
subject of its own. A trial's pace comes from ``step_s``, the mean duration of its steps
(s; a property of the capture, equal in every setting's run): ``fast`` below
``PACE_BOUNDS_S[0]``, ``slow`` from ``PACE_BOUNDS_S[1]`` on, ``normal`` between.
"""

from __future__ import annotations

import json
import re
import statistics
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ['KNEE_COLUMN', 'PACES', 'PACE_BOUNDS_S', 'HeldOut', 'leave_one_group_out',
           'leave_one_pace_out', 'leave_one_subject_out', 'loso_markdown', 'out_of_band',
           'pace_of', 'subject_of']

_CMU = re.compile(r'^(\d+)_\d+')


PACES: tuple[str, ...] = ('fast', 'normal', 'slow')
PACE_BOUNDS_S: tuple[float, float] = (0.50, 0.65)
"""Step-time bounds (s) between the paces. The shared walks: fast 0.45-0.49 s (08_06, 08_09,
02_02), normal 0.52-0.62 s (the other ``cmu/`` walks and the bundled gait), slow 0.66-0.75 s
(08_04, 07_04)."""


KNEE_COLUMN = 'swing_knee_err_deg'
"""The result column a knee band checks: a run's largest swing-knee peak error (deg, >= 0)."""


def out_of_band(rows: Sequence[Mapping[str, Any]], knee_band_deg: float | None) -> int:
    """How many successful ``rows`` have their swing knee peak out of the band.

    Out of the band: more than ``knee_band_deg`` (deg) off the capture's peak. 0 without a
    band; a row without the column counts as in the band.
    """
    if knee_band_deg is None:
        return 0
    return sum(1 for r in rows if r.get('status') == 'ok' and r.get(KNEE_COLUMN) is not None
               and abs(float(r[KNEE_COLUMN])) > knee_band_deg)


def subject_of(trial: str) -> str:
    """The subject of a trial name (``'07_04'`` -> ``'07'``; otherwise the name itself)."""
    m = _CMU.match(trial)
    return m.group(1) if m else trial


def pace_of(step_s: float | None) -> str | None:
    """The pace of a mean step time (s): one of ``PACES``; ``None`` without a step time."""
    if step_s is None or not step_s > 0:
        return None
    fast, slow = PACE_BOUNDS_S
    return PACES[0] if step_s < fast else PACES[2] if step_s >= slow else PACES[1]


@dataclass(frozen=True)
class HeldOut:
    """One held-out group: the setting chosen on the others and its scores on this one."""

    group: str
    """The held-out subject (``leave_one_subject_out``) or pace (``leave_one_pace_out``)."""
    setting: dict[str, Any]
    """Grid values of the chosen setting."""
    chosen_on: float
    """Mean ``metric`` of the chosen setting over the other groups' trials."""
    rows: tuple[Mapping[str, Any], ...]
    """The held-out group's result rows under that setting."""


def _key(row: Mapping[str, Any], keys: Sequence[str]) -> str:
    return json.dumps([row.get(k) for k in keys])


def _mean(rows: Sequence[Mapping[str, Any]], column: str) -> float | None:
    vals = [r[column] for r in rows if r.get('status') == 'ok' and r.get(column) is not None]
    return statistics.fmean(vals) if vals else None


def leave_one_group_out(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str],
                        metric: str, group_of: Callable[[str], str | None],
                        knee_band_deg: float | None = None) -> list[HeldOut]:
    """Held-out results per group of trials from a batch's result rows (``BatchResult.rows``).

    Args:
        rows: one per run with ``trial``, the grid keys, ``status`` and the metric columns.
        grid_keys: the grid's keys (they identify a setting).
        metric: the column to choose by (lowest mean).
        group_of: trial name -> its group (``None``: the trial is in no group and left out).
        knee_band_deg: if given (deg), fewest trials out of this knee band first
            (``out_of_band``), then the metric.

    Returns:
        One ``HeldOut`` per group with at least one other group to choose on, in order of
        first appearance.
    """
    settings: dict[str, dict[str, Any]] = {}
    for r in rows:
        settings.setdefault(_key(r, grid_keys), {k: r.get(k) for k in grid_keys})
    group = {t: group_of(t) for t in dict.fromkeys(str(r['trial']) for r in rows)}
    rows = [r for r in rows if group[str(r['trial'])] is not None]
    groups = list(dict.fromkeys(group[str(r['trial'])] for r in rows))
    out = []
    for g in groups:
        others = [r for r in rows if group[str(r['trial'])] != g]
        if not others:
            continue
        scored = []
        for key in settings:
            mine = [r for r in others if _key(r, grid_keys) == key]
            failed = any(r.get('status') != 'ok' for r in mine)
            mean = _mean(mine, metric)
            if mean is not None:
                scored.append((failed, out_of_band(mine, knee_band_deg), mean, key))
        if not scored:
            continue
        pool = [s for s in scored if not s[0]] or scored
        _, _, chosen_on, key = min(pool, key=lambda s: s[1:3])   # first in order on ties
        held = tuple(r for r in rows if group[str(r['trial'])] == g
                     and _key(r, grid_keys) == key)
        out.append(HeldOut(str(g), settings[key], chosen_on, held))
    return out


def leave_one_subject_out(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str],
                          metric: str = 'rms_mean', knee_band_deg: float | None = None
                          ) -> list[HeldOut]:
    """``leave_one_group_out`` by subject (``subject_of`` the trial name)."""
    return leave_one_group_out(rows, grid_keys, metric, subject_of, knee_band_deg)


def leave_one_pace_out(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str],
                       metric: str = 'rms_mean', knee_band_deg: float | None = None
                       ) -> list[HeldOut]:
    """``leave_one_group_out`` by pace (``pace_of`` the trial's ``step_s``).

    A trial's step time is taken from its first row that has one (every setting walks the
    same captured steps); a trial without any is left out.
    """
    step: dict[str, float] = {}
    for r in rows:
        if r.get('step_s') is not None:
            step.setdefault(str(r['trial']), float(r['step_s']))
    return leave_one_group_out(rows, grid_keys, metric, lambda t: pace_of(step.get(t)),
                               knee_band_deg)


def loso_markdown(held: Sequence[HeldOut], columns: Sequence[str], metric: str,
                  in_sample: Mapping[str, float | None] | None = None, *,
                  group: str = 'subject', knee_band_deg: float | None = None) -> str:
    """The held-out table (one row per held-out trial) and the means, as Markdown.

    ``group`` heads the first column (``'subject'`` or ``'pace'``); with ``knee_band_deg`` a
    line below states the choice's rule and how many held-out trials are out of the band.
    """
    head = [group, 'trial', 'setting chosen on the others', f'its {metric} there',
            *columns]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for h in held:
        setting = ', '.join(f'{k}={v}' for k, v in h.setting.items()) or '(base)'
        for r in h.rows:
            cells = [h.group, str(r['trial']), setting, f'{h.chosen_on:.3f}']
            cells += ['-' if r.get(c) is None else f'{r[c]:.2f}' for c in columns]
            lines.append('| ' + ' | '.join(cells) + ' |')
    all_rows = [r for h in held for r in h.rows]
    means = ['-' if _mean(all_rows, c) is None else f'{_mean(all_rows, c):.2f}' for c in columns]
    lines.append('| **held-out mean** | | | | ' + ' | '.join(means) + ' |')
    if in_sample is not None:
        lines.append('| in-sample best setting, mean | | | | ' + ' | '.join(
            '-' if in_sample.get(c) is None else f'{in_sample[c]:.2f}' for c in columns) + ' |')
    if knee_band_deg is not None:
        n_ok = sum(r.get('status') == 'ok' for r in all_rows)
        lines += ['', f'Chosen by the fewest trials whose swing knee peaks more than '
                      f'{knee_band_deg:g}° off the capture\'s, then the lowest {metric}. '
                      f'Held out: {out_of_band(all_rows, knee_band_deg)} of {n_ok} trials out '
                      f'of that band.']
    return '\n'.join(lines) + '\n'
