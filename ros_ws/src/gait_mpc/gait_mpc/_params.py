"""Flat dotted parameter names for settings dataclasses (ROS flattens YAML the same way).

A settings dataclass declares each field's parameter name in ``field(metadata={'key': ...})``;
``parameters_of`` lists the defaults, ``values_from`` reads them through a ``get(name)``
callable (a node context's ``parameter`` or ``dict.get``) and converts them to the field type.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from gait_contract.errors import ConfigError

__all__ = ['flatten', 'parameters_of', 'values_from']

_MISSING = object()


def parameters_of(cls: type) -> dict[str, Any]:
    """``{dotted name: default}`` of every field of the dataclass ``cls`` that has a key."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        key = f.metadata.get('key')
        if key is not None:
            out[key] = f.default
    return out


def _convert(key: str, value: Any, default: Any) -> Any:
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ('true', 'false'):
            return value.lower() == 'true'
        if isinstance(value, int | float) and value in (0, 1):
            return bool(value)
        raise ConfigError(key, value, 'true or false')
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise ConfigError(key, value, 'an integer')
        try:
            number = float(value)
        except ValueError:
            raise ConfigError(key, value, 'an integer') from None
        if not number.is_integer():
            raise ConfigError(key, value, 'an integer')
        return int(number)
    if isinstance(default, float):
        if isinstance(value, bool):
            raise ConfigError(key, value, 'a number')
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ConfigError(key, value, 'a number') from None
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(key, value, 'a string')
        return value
    return value


def values_from(cls: type, get: Callable[[str], Any]) -> dict[str, Any]:
    """Field values of ``cls`` read with ``get(dotted name)``; ``None`` keeps the default.

    Raises:
        ConfigError: a value of the wrong type.
    """
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        key = f.metadata.get('key')
        if key is None:
            continue
        value = get(key)
        if value is None:
            continue
        kwargs[f.name] = _convert(key, value, f.default)
    return kwargs


def flatten(mapping: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested YAML-like mapping to flat dotted names (flat keys pass through)."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out
