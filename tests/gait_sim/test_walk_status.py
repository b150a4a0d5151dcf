"""A walk that fails says so: ``metrics.json`` status, one warning line, the exit code."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gait_plant.fall import FallLimits, fall_reason
from gait_record.metrics import status_warning, walk_status
from gait_record.run_data import RunData
from gait_sim.cli.run import EXIT_FELL

WEAK = """mpc:
  ros__parameters:
    mpc:
      jit: false
      bounds:
        hip_flexion_nm: 5.0
        hip_extension_nm: 5.0
        knee_extension_nm: 5.0
        knee_flexion_nm: 5.0
        ankle_plantarflexion_nm: 5.0
        ankle_dorsiflexion_nm: 5.0
"""


def test_fall_reasons_and_limits() -> None:
    limits = FallLimits()
    walk = np.array([0.05, 0.3, -0.2, 0.1, -0.6])
    assert fall_reason(np.zeros(10), walk, 0.85, 0.9, limits) is None
    assert fall_reason(np.full(10, np.nan), walk, 0.85, 0.9, limits) == 'non-finite state'
    assert 'from the vertical' in fall_reason(np.zeros(10), walk + [0, 0, 0, 0, -1.5], 0.85,
                                              0.9, limits)
    assert 'hip' in fall_reason(np.zeros(10), walk, 0.4, 0.9, limits)
    from gait_contract.errors import ConfigError

    with pytest.raises(ConfigError, match='max_segment_angle_rad'):
        FallLimits(max_segment_angle_rad=0.0)


def _run(status: dict[str, str], failures: int, solves: int = 100) -> RunData:
    diag = np.zeros((1, 10))
    diag[0, [7, 8]] = solves, failures   # running counts: solves, failures
    from gait_record.run_data import AngleSeries

    empty = AngleSeries(np.zeros(0), np.zeros((0, 5)))
    return RunData(plant=empty, mocap=empty, reference=empty, plans=(), diagnostics=diag,
                   run_status=status)


@pytest.mark.parametrize('status, failures, verdict', [
    ({'state': 'finished', 'held_commands': '0'}, 0, 'ok'),
    ({'state': 'finished', 'held_commands': '2'}, 0, 'degraded'),
    ({'state': 'finished', 'held_commands': '0'}, 3, 'degraded'),
    ({'state': 'finished', 'held_commands': '0'}, 60, 'failed'),
    ({'state': 'running', 'held_commands': '0'}, 0, 'failed'),     # stopped before its end
    ({'state': 'fell', 'held_commands': '0', 'fell': 'hip low'}, 60, 'fell'),
    ({}, 0, 'ok'),                                                   # a bag without status
])
def test_walk_status(status: dict[str, str], failures: int, verdict: str) -> None:
    got = walk_status(_run(status, failures))
    assert got['status'] == verdict and got['failure_share'] == failures / 100
    warning = status_warning({**got, 'mpc': {'solves': 100, 'failures': failures}})
    assert (warning is None) == (verdict == 'ok')


def test_tiny_torque_bounds_end_the_walk_as_fallen_with_its_exit_code(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gait_sim.cli.main import main

    config = tmp_path / 'weak.yaml'
    config.write_text(WEAK)
    code = main(['run', '--steps', '1', '--config', str(config), '--out', str(tmp_path / 'run'),
                 '--no-progress'])
    assert code == EXIT_FELL == 4
    err = [line for line in capsys.readouterr().err.splitlines() if 'warning:' in line]
    assert len(err) == 1 and 'FELL' in err[0]
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    assert metrics['status'] == 'fell' and metrics['failure_share'] > 0.5
    assert metrics['timing']['state'] == 'fell' and metrics['fell'].startswith('hip')
