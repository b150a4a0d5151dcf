"""Node parameters as ROS 2 types them, and the ROS parameter YAML that drives both runtimes.

A node declares its parameters in ``PARAMETERS`` (flat, dotted names); the declared type is
the type of the default, exactly as ``rclpy.node.Node.declare_parameter`` infers it. An
override must have that type: ROS 2 refuses an integer for a ``double`` parameter, so this
module does too (write ``70.0``, not ``70``); the one YAML file then works with ``ros2
launch`` and with ``gait-sim run --config``.

The YAML is the ROS 2 parameter file format::

    mpc:
      ros__parameters:
        horizon: 40
        weights:
          position: 1.0      # the parameter ``weights.position``

Nested maps flatten with dots, as ROS does; a ``/**`` section applies to every node that
declares the key; a leading ``/`` on a node name is accepted.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from gait_contract.errors import ConfigError, GaitInputError

__all__ = [
    'GRAPH',
    'check_parameter',
    'dump_parameters',
    'flatten',
    'graph_node_classes',
    'load_parameters',
    'parameter_type',
    'resolve_parameters',
]

GRAPH: tuple[tuple[str, str], ...] = (
    ('gait_mocap.playback_node', 'PlaybackNode'),
    ('gait_reference.reference_node', 'ReferenceNode'),
    ('gait_mpc.mpc_node', 'MpcNode'),
    ('gait_plant.plant_node', 'PlantNode'),
    ('gait_record.recorder_node', 'RecorderNode'),
)
"""The node graph of DESIGN section 1 as ``(module, class)``, in the order a runtime adds them."""

_SCALARS: tuple[tuple[type, str], ...] = (
    (bool, 'bool'), (int, 'integer'), (float, 'double'), (str, 'string'),
)


def _scalar_type(value: object) -> str | None:
    for cls, name in _SCALARS:  # bool before int: True is an int in Python, not in ROS
        if isinstance(value, cls):
            return name
    return None


def parameter_type(value: object) -> str:
    """The ROS 2 parameter type of ``value``.

    Returns one of ``bool, integer, double, string`` or ``<scalar>_array`` (for a non-empty
    list or tuple of one scalar type). ``TypeError`` for what ROS cannot declare with a
    static type: ``None``, an empty or mixed sequence, anything else.
    """
    scalar = _scalar_type(value)
    if scalar is not None:
        return scalar
    if isinstance(value, (list, tuple)) and value:
        kinds = {_scalar_type(v) for v in value}
        if len(kinds) == 1 and None not in kinds:
            return f'{kinds.pop()}_array'
    raise TypeError(f'{value!r} is not a ROS 2 parameter value (bool, int, float, str or a '
                    'non-empty list of one of them)')


def check_parameter(key: str, default: object, value: object) -> Any:
    """``value`` if it has the type ROS 2 infers from ``default``, else ``ConfigError``.

    ``key`` names the parameter in the error (e.g. ``mpc.horizon``). Lists come back as lists.
    """
    expected = parameter_type(default)
    try:
        got = parameter_type(value)
    except TypeError:
        got = type(value).__name__
    if got != expected:
        hint = ' (ROS 2 rejects an integer for a double: write e.g. 70.0)' if (
            expected.startswith('double') and got.startswith('integer')) else ''
        raise ConfigError(key, value, f'a {expected} like the default {default!r}{hint}')
    return list(value) if isinstance(value, (list, tuple)) else value


def resolve_parameters(
    node_name: str, declared: Mapping[str, Any], *overrides: Mapping[str, Any]
) -> dict[str, Any]:
    """The declared defaults with ``overrides`` applied in order (later wins), type-checked.

    ``ConfigError`` for an override of an undeclared parameter or of the wrong type.
    """
    for key, default in declared.items():
        try:
            parameter_type(default)
        except TypeError as err:
            raise TypeError(f'{node_name}.PARAMETERS[{key!r}]: {err}') from None
    values = dict(declared)
    for layer in overrides:
        for key, value in layer.items():
            if key not in declared:
                known = ', '.join(sorted(declared)) or 'none'
                raise ConfigError(f'{node_name}.{key}', value,
                                  f'a parameter of node {node_name} (declared: {known})')
            values[key] = check_parameter(f'{node_name}.{key}', declared[key], value)
    return values


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested maps joined with dots, as ROS 2 flattens a parameter file (``a: {b: 1}``: ``a.b``)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


def dump_parameters(node_classes: Iterable[type], header: str = '') -> str:
    """A ROS 2 parameter file with every class's ``PARAMETERS`` defaults (dotted names nested).

    The output reads back identically with PyYAML and with ROS 2's parser (floats keep a
    decimal point, strings that look like numbers or booleans are quoted). ``header`` lines
    become ``#`` comments on top.
    """
    tree: dict[str, Any] = {}
    for cls in node_classes:
        params: dict[str, Any] = {}
        for key, default in cls.PARAMETERS.items():
            parameter_type(default)
            if isinstance(default, float) and not math.isfinite(default):
                raise ValueError(f'{cls.NAME}.{key}: ROS 2 YAML cannot hold {default!r}')
            *path, leaf = key.split('.')
            level = params
            for part in path:
                level = level.setdefault(part, {})
                if not isinstance(level, dict):
                    raise ValueError(f'{cls.NAME}.{key}: {part!r} is both a value and a group')
            if isinstance(level.get(leaf), dict):
                raise ValueError(f'{cls.NAME}.{key}: {leaf!r} is both a value and a group')
            level[leaf] = list(default) if isinstance(default, (list, tuple)) else default
        tree[cls.NAME] = {'ros__parameters': params}
    text = yaml.safe_dump(tree, sort_keys=False, default_flow_style=False, width=100)
    comments = ''.join(f'# {line}'.rstrip() + '\n' for line in header.splitlines())
    return comments + text


CONFIG_HEADER = """\
Parameters of the five gait nodes, ROS 2 parameter-file format (one section per node name).
Used by `ros2 launch gait_bringup gait.launch.py` (params_file) and `gait-sim run --config`.
Values are the node classes' PARAMETERS defaults (tests/gait_bringup checks they stay equal);
regenerate with `python -m gait_sim.params > ros_ws/src/gait_bringup/config/gait.yaml`,
or copy the file to change values. Types are ROS 2's: doubles need a decimal point (70.0).
Units: SI (kg, m, s, rad, N·m, Hz); dotted names (subject.mass_kg) nest as YAML maps."""
"""Comment block on top of ``gait_bringup/config/gait.yaml``."""


def graph_node_classes() -> tuple[type, ...]:
    """The five node classes of ``GRAPH`` (imports them; the MPC imports CasADi)."""
    return tuple(getattr(importlib.import_module(m), c) for m, c in GRAPH)


def load_parameters(
    yaml_path: str | Path, node_classes: Iterable[type] | None = None
) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 parameter file: ``{node_name: {flat_param: value}}``.

    Args:
        yaml_path: the file (``<node>: ros__parameters: {...}`` sections).
        node_classes: the classes to check against (``NAME``, ``PARAMETERS``); default the
            five of ``GRAPH``.

    Returns:
        Only the values in the file (the defaults are the runtime's business), per node.

    Raises:
        GaitInputError: missing or unreadable file, not a parameter file, or a node name that
            is not one of ``node_classes``; ``ConfigError`` for an unknown parameter or a
            value of the wrong type.
    """
    path = Path(yaml_path)
    try:
        tree = yaml.safe_load(path.read_text(encoding='utf-8'))
    except OSError as err:
        raise GaitInputError(f'{path}: cannot read parameter file ({err.strerror})') from None
    except UnicodeDecodeError:
        raise GaitInputError(f'{path}: not a text file (expected a YAML parameter file)') from None
    except yaml.YAMLError as err:
        raise GaitInputError(f'{path}: not valid YAML ({err})'.replace('\n', ' ')) from None
    if tree is None:
        return {}
    if not isinstance(tree, Mapping):
        raise GaitInputError(f'{path}: expected "<node>: ros__parameters: ..." sections')
    declared = {cls.NAME: dict(cls.PARAMETERS) for cls in (
        graph_node_classes() if node_classes is None else node_classes)}
    sections: dict[str, dict[str, Any]] = {}
    wildcard: dict[str, Any] = {}
    for raw_name, section in tree.items():
        name = str(raw_name)
        if not isinstance(section, Mapping) or not isinstance(
                section.get('ros__parameters', {}), Mapping) or set(section) - {'ros__parameters'}:
            raise GaitInputError(f'{path}: section {name!r} must hold only "ros__parameters:"')
        values = flatten(section.get('ros__parameters') or {})
        if name == '/**':
            wildcard.update(values)
            continue
        node = name[1:] if name.startswith('/') else name
        if node not in declared:
            raise GaitInputError(
                f'{path}: unknown node {name!r} (nodes: {", ".join(sorted(declared))})')
        sections.setdefault(node, {}).update(values)
    for key in wildcard:
        if not any(key in params for params in declared.values()):
            raise ConfigError(f'/**.{key}', wildcard[key], 'a parameter declared by some node')
    result: dict[str, dict[str, Any]] = {}
    for node, params in declared.items():
        values = {k: v for k, v in wildcard.items() if k in params}
        values.update(sections.get(node, {}))
        if values:
            resolve_parameters(node, params, values)  # raises on unknown keys / wrong types
            result[node] = {k: check_parameter(f'{node}.{k}', params[k], v)
                            for k, v in values.items()}
    return result


if __name__ == '__main__':
    print(dump_parameters(graph_node_classes(), CONFIG_HEADER), end='')
