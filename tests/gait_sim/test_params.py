"""Parameter typing (as rclpy infers it) and the ROS 2 parameter YAML loader."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from gait_contract.errors import ConfigError, GaitInputError
from gait_sim.params import (
    check_parameter,
    dump_parameters,
    flatten,
    load_parameters,
    parameter_type,
    resolve_parameters,
)


class A:
    NAME = 'a'
    PARAMETERS: dict[str, Any] = {'rate_hz': 100.0, 'steps': 2, 'mode': 'seed',
                                  'weights.position': 1.0, 'weights.list': [1.0, 2.0],
                                  'flag': False}


class B:
    NAME = 'b'
    PARAMETERS: dict[str, Any] = {'rate_hz': 50.0, 'file': ''}


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'p.yaml'
    path.write_text(text, encoding='utf-8')
    return path


@pytest.mark.parametrize(('value', 'kind'), [
    (True, 'bool'), (3, 'integer'), (3.0, 'double'), ('x', 'string'), ('', 'string'),
    ([1.0, 2.0], 'double_array'), ((1, 2), 'integer_array'), ([True], 'bool_array'),
    (['a'], 'string_array'),
])
def test_parameter_type_follows_rclpy(value: object, kind: str) -> None:
    assert parameter_type(value) == kind


@pytest.mark.parametrize('value', [None, [], [1, 2.0], {'a': 1}, [None]])
def test_values_ros_cannot_declare_statically(value: object) -> None:
    with pytest.raises(TypeError):
        parameter_type(value)


def test_check_parameter_is_strict_like_ros() -> None:
    assert check_parameter('a.x', 1.0, 2.5) == 2.5
    assert check_parameter('a.x', [1.0], (2.0, 3.0)) == [2.0, 3.0]
    with pytest.raises(ConfigError, match='integer for a double'):
        check_parameter('a.x', 1.0, 2)
    with pytest.raises(ConfigError):
        check_parameter('a.n', 1, True)
    with pytest.raises(ConfigError):
        check_parameter('a.s', 'x', 1)


def test_resolve_applies_layers_in_order_and_rejects_bad_defaults() -> None:
    out = resolve_parameters('a', A.PARAMETERS, {'steps': 3, 'mode': 'x'}, {'steps': 4})
    assert (out['steps'], out['mode'], out['rate_hz']) == (4, 'x', 100.0)
    with pytest.raises(ConfigError, match=r'a\.nope'):
        resolve_parameters('a', A.PARAMETERS, {'nope': 1})
    with pytest.raises(TypeError, match=r"PARAMETERS\['bad'\]"):
        resolve_parameters('x', {'bad': None})


def test_flatten_joins_nested_maps_with_dots() -> None:
    assert flatten({'a': {'b': 1, 'c': {'d': 'x'}}, 'e': [1, 2]}) == {
        'a.b': 1, 'a.c.d': 'x', 'e': [1, 2]}


def test_load_parameters_reads_ros_param_files(tmp_path: Path) -> None:
    path = write(tmp_path, """
/**:
  ros__parameters:
    rate_hz: 200.0
a:
  ros__parameters:
    steps: 5
    weights:
      position: 2.0
      list: [3.0, 4.0]
/b:
  ros__parameters:
    file: walk.bvh
""")
    assert load_parameters(path, (A, B)) == {
        'a': {'rate_hz': 200.0, 'steps': 5, 'weights.position': 2.0,
              'weights.list': [3.0, 4.0]},
        'b': {'rate_hz': 200.0, 'file': 'walk.bvh'},
    }


@pytest.mark.parametrize(('text', 'match'), [
    ('c:\n  ros__parameters: {x: 1}\n', "unknown node 'c'"),
    ('a:\n  steps: 1\n', 'ros__parameters'),
    ('a:\n  ros__parameters: {nope: 1}\n', 'a.nope'),
    ('a:\n  ros__parameters: {rate_hz: 100}\n', 'integer for a double'),
    ('/**:\n  ros__parameters: {zzz: 1}\n', 'zzz'),
    ('- 1\n- 2\n', 'sections'),
    ('a: [unclosed\n', 'not valid YAML'),
])
def test_load_parameters_rejects_bad_files(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(GaitInputError, match=match):
        load_parameters(write(tmp_path, text), (A, B))


def test_load_parameters_missing_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(GaitInputError, match='cannot read'):
        load_parameters(tmp_path / 'absent.yaml', (A, B))
    assert load_parameters(write(tmp_path, ''), (A, B)) == {}


def test_dump_parameters_reads_back_as_the_defaults(tmp_path: Path) -> None:
    class C:
        NAME = 'c'
        PARAMETERS: dict[str, Any] = {'tol': 1e-6, 'big': 1e20, 'year': '2019', 'yes': 'on',
                                      'empty': '', 'a.b.c': 3, 'a.d': [0.5, 1.0]}

    text = dump_parameters((A, C), header='generated\nby a test')
    assert text.startswith('# generated\n# by a test\n')
    # PyYAML reads '1e-06' as a string; the dump must keep a decimal point in every float.
    assert '1.0e-06' in text and "'2019'" in text and "'on'" in text and "''" in text
    path = write(tmp_path, text)
    loaded = load_parameters(path, (A, C))
    assert loaded == {'a': {k: (list(v) if isinstance(v, (list, tuple)) else v)
                            for k, v in A.PARAMETERS.items()},
                      'c': {k: (list(v) if isinstance(v, (list, tuple)) else v)
                            for k, v in C.PARAMETERS.items()}}

    class Clash:
        NAME = 'x'
        PARAMETERS: dict[str, Any] = {'a': 1, 'a.b': 2}

    with pytest.raises(ValueError, match='both a value and a group'):
        dump_parameters((Clash,))
