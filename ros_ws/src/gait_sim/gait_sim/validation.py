"""Leave-one-subject-out: a setting chosen without the subject it is scored on (issue 16).

``gait-sim batch ... --loso`` runs every trial x setting once (the batch), then for each
subject picks the setting with the lowest mean ``metric`` over the *other* subjects' trials
and scores the held-out subject's trials with it. The held-out scores are what a setting
chosen this way is worth on a subject nobody tuned for; the in-sample best setting's scores
stand beside them. Only successful runs count; a setting with a failed run of the other
subjects is not chosen while one without failures exists (as the batch's ``best``).

Subjects come from the trial names: CMU's ``SS_TT`` is subject ``SS``; any other name is a
subject of its own.
"""

from __future__ import annotations

import json
import re
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ['HeldOut', 'leave_one_subject_out', 'loso_markdown', 'subject_of']

_CMU = re.compile(r'^(\d+)_\d+')


def subject_of(trial: str) -> str:
    """The subject of a trial name (``'07_04'`` -> ``'07'``; otherwise the name itself)."""
    m = _CMU.match(trial)
    return m.group(1) if m else trial


@dataclass(frozen=True)
class HeldOut:
    """One held-out subject: the setting chosen on the others and its scores on this one."""

    subject: str
    setting: dict[str, Any]
    """Grid values of the chosen setting."""
    chosen_on: float
    """Mean ``metric`` of the chosen setting over the other subjects' trials."""
    rows: tuple[Mapping[str, Any], ...]
    """The held-out subject's result rows under that setting."""


def _key(row: Mapping[str, Any], keys: Sequence[str]) -> str:
    return json.dumps([row.get(k) for k in keys])


def _mean(rows: Sequence[Mapping[str, Any]], column: str) -> float | None:
    vals = [r[column] for r in rows if r.get('status') == 'ok' and r.get(column) is not None]
    return statistics.fmean(vals) if vals else None


def leave_one_subject_out(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str],
                          metric: str = 'rms_mean') -> list[HeldOut]:
    """Held-out results per subject from a batch's result rows (``BatchResult.rows``).

    Args:
        rows: one per run with ``trial``, the grid keys, ``status`` and the metric columns.
        grid_keys: the grid's keys (they identify a setting).
        metric: the column to choose by (lowest mean).

    Returns:
        One ``HeldOut`` per subject with at least one other subject to choose on, in order of
        first appearance.
    """
    settings: dict[str, dict[str, Any]] = {}
    for r in rows:
        settings.setdefault(_key(r, grid_keys), {k: r.get(k) for k in grid_keys})
    subjects = list(dict.fromkeys(subject_of(str(r['trial'])) for r in rows))
    out = []
    for subject in subjects:
        others = [r for r in rows if subject_of(str(r['trial'])) != subject]
        if not others:
            continue
        scored = []
        for key in settings:
            mine = [r for r in others if _key(r, grid_keys) == key]
            failed = any(r.get('status') != 'ok' for r in mine)
            mean = _mean(mine, metric)
            if mean is not None:
                scored.append((failed, mean, key))
        if not scored:
            continue
        pool = [s for s in scored if not s[0]] or scored
        _, chosen_on, key = min(pool, key=lambda s: s[1])   # first in order on ties
        held = tuple(r for r in rows if subject_of(str(r['trial'])) == subject
                     and _key(r, grid_keys) == key)
        out.append(HeldOut(subject, settings[key], chosen_on, held))
    return out


def loso_markdown(held: Sequence[HeldOut], columns: Sequence[str], metric: str,
                  in_sample: Mapping[str, float | None] | None = None) -> str:
    """The held-out table (one row per held-out trial) and the means, as Markdown."""
    head = ['subject', 'trial', 'setting chosen on the others', f'its {metric} there',
            *columns]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for h in held:
        setting = ', '.join(f'{k}={v}' for k, v in h.setting.items()) or '(base)'
        for r in h.rows:
            cells = [h.subject, str(r['trial']), setting, f'{h.chosen_on:.3f}']
            cells += ['-' if r.get(c) is None else f'{r[c]:.2f}' for c in columns]
            lines.append('| ' + ' | '.join(cells) + ' |')
    all_rows = [r for h in held for r in h.rows]
    means = ['-' if _mean(all_rows, c) is None else f'{_mean(all_rows, c):.2f}' for c in columns]
    lines.append('| **held-out mean** | | | | ' + ' | '.join(means) + ' |')
    if in_sample is not None:
        lines.append('| in-sample best setting, mean | | | | ' + ' | '.join(
            '-' if in_sample.get(c) is None else f'{in_sample[c]:.2f}' for c in columns) + ' |')
    return '\n'.join(lines) + '\n'
