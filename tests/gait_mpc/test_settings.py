"""MpcSettings: documented defaults, flat parameter names, one-line ConfigErrors."""

from __future__ import annotations

import dataclasses

import pytest

from gait_contract.errors import ConfigError, GaitInputError
from gait_mpc.settings import SOLVERS, MpcSettings


def test_defaults_are_valid_and_every_field_has_a_dotted_parameter():
    s = MpcSettings()
    assert s.period_s == pytest.approx(0.01)
    keys = [f.metadata['key'] for f in dataclasses.fields(MpcSettings)]
    assert len(keys) == len(set(keys)) == len(MpcSettings.PARAMETERS)
    for f in dataclasses.fields(MpcSettings):
        assert MpcSettings.PARAMETERS[f.metadata['key']] == f.default
    assert 'mpc.rate_hz' in keys and 'mpc.knots' in keys and 'mpc.weights.effort' in keys
    assert s.solver in SOLVERS


def test_from_parameters_reads_every_value():
    values = dict(MpcSettings.PARAMETERS)
    values.update({'mpc.knots': 7, 'mpc.weights.effort': 2.5, 'mpc.solver': 'ipopt',
                   'mpc.clearance.height_m': 0.08})
    s = MpcSettings.from_parameters(values.get)
    assert (s.knots, s.w_effort, s.solver, s.clearance_m) == (7, 2.5, 'ipopt', 0.08)
    values.update({'mpc.solver': 'rti', 'mpc.rti.max_steps': 3})
    s = MpcSettings.from_parameters(values.get)
    assert (s.solver, s.rti_max_steps) == ('rti', 3)


def test_from_mapping_accepts_nested_yaml_and_rejects_unknown_keys():
    s = MpcSettings.from_mapping({'mpc': {'weights': {'torque_rate': 0.5}, 'knots': 9}})
    assert s.w_torque_rate == 0.5 and s.knots == 9
    with pytest.raises(ConfigError, match=r'mpc\.weights\.efort'):
        MpcSettings.from_mapping({'mpc.weights.efort': 1.0})


@pytest.mark.parametrize('key, value', [
    ('mpc.weights.effort', -1.0),
    ('mpc.weights.terminal_angle', float('nan')),
    ('mpc.knots', 0),
    ('mpc.rate_hz', 0.0),
    ('mpc.rate_hz', -100.0),
    ('mpc.solver', 'cplex'),
    ('mode', 'dreaming'),
    ('mpc.tracking.coordinates', 'knee'),
    ('mpc.knots', 'many'),
    ('mpc.knots', 2.5),
    ('mpc.bounds.hip_flexion_nm', 0.0),
    ('mpc.range.knee_flexion_max_rad', -1.0),
    ('mpc.clearance.end_fraction', 0.1),
    ('mpc.tracking.reference', 'mocap'),   # mocap frames only in tracking mode
    ('mpc.warm_start', 'lukewarm'),
    ('mpc.rti.max_steps', 0),
])
def test_bad_settings_raise_one_line_config_errors(key, value):
    values = dict(MpcSettings.PARAMETERS)
    values[key] = value
    with pytest.raises(ConfigError) as info:
        MpcSettings.from_parameters(values.get)
    message = str(info.value)
    assert '\n' not in message and key in message
    assert isinstance(info.value, GaitInputError)


def test_solve_budget_defaults_to_twenty_periods() -> None:
    assert MpcSettings().solve_budget == pytest.approx(0.2)
    assert MpcSettings(rate_hz=50.0).solve_budget == pytest.approx(0.4)
    assert MpcSettings(solve_budget_s=0.05).solve_budget == 0.05
    with pytest.raises(ConfigError, match='solve_budget_s'):
        MpcSettings(solve_budget_s=-1.0)
