"""Draw ``docs/timing.png``: the two timings of DESIGN 6a on three control ticks.

Run: ``.venv/bin/python docs/timing_figure.py``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt

OUT = Path(__file__).with_name('timing.png')
PERIOD = 10.0   # ms


def _lane(ax, y, label):
    ax.text(-1.5, y, label, ha='right', va='center', fontsize=9)
    ax.axhline(y, color='0.85', lw=0.8, zorder=0)


def _arrow(ax, x0, y0, x1, y1, text, color):
    ax.annotate('', (x1, y1), (x0, y0),
                arrowprops={'arrowstyle': '->', 'color': color, 'lw': 1.2})
    ax.text((x0 + x1) / 2 + 0.3, (y0 + y1) / 2, text, fontsize=7, color=color,
            va='center')


def _panel(ax, realtime: bool) -> None:
    plant, mpc = 1.0, 0.0
    _lane(ax, plant, 'plant')
    _lane(ax, mpc, 'MPC')
    solve = (4.0, 7.5, 3.0)   # wall ms of the three solves
    t = 0.0
    for k in range(3):
        if realtime:
            t = k * PERIOD
        ax.axvline(t, color='0.6', ls=':', lw=0.8)
        ax.text(t, 1.45, f'/clock = t{k}', ha='center', fontsize=8)
        start = t        # the plant publishes /clock = t_k, then x_k (stamped t_k)
        _arrow(ax, start, plant, start + 0.6, mpc, f'x{k}', 'tab:blue')
        ax.add_patch(plt.Rectangle((start + 0.6, mpc - 0.12), solve[k], 0.24,
                                   color='tab:orange', alpha=0.6))
        done = start + 0.6 + solve[k]
        if realtime:
            label = f'u{k + 1}'
            _arrow(ax, done, mpc, done + 0.6, plant, label, 'tab:red')
            ax.add_patch(plt.Rectangle((t, plant - 0.08), PERIOD, 0.16, color='tab:green',
                                       alpha=0.25))
            ax.text(t + PERIOD / 2, plant + 0.2, f'integrate with u{k}', ha='center',
                    fontsize=7)
        else:
            _arrow(ax, done, mpc, done + 0.6, plant, f'u{k}', 'tab:red')
            ax.add_patch(plt.Rectangle((done + 0.6, plant - 0.08), 2.0, 0.16,
                                       color='tab:green', alpha=0.5))
            ax.text(done + 1.6, plant + 0.2, f'[t{k}, t{k + 1}] with u{k}',
                    ha='center', fontsize=7)
            t = done + 2.6   # the next tick starts when this one is integrated
    ax.set_xlim(-1, 3 * PERIOD)
    ax.set_ylim(-0.5, 1.7)
    ax.set_yticks([])
    ax.set_xlabel('wall time (ms): ticks every 10 ms' if realtime else
                  'wall time (ms): each tick as fast as the solve allows (sim time: 10 ms a tick)')
    ax.set_title('realtime: wall-clock ticks, nobody waits; from x_k predicted to t_k+1 the MPC '
                 'sends u_k+1, for the next tick'
                 if realtime else
                 'lockstep: the plant advances once the command of its tick has arrived',
                 fontsize=9, loc='left')
    for side in ('top', 'right', 'left'):
        ax.spines[side].set_visible(False)


def main() -> None:
    """Write the figure."""
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 4.6), constrained_layout=True)
    _panel(axes[0], realtime=False)
    _panel(axes[1], realtime=True)
    fig.savefig(OUT, dpi=130)
    print(OUT)


if __name__ == '__main__':
    main()
