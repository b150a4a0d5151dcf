"""Error hierarchy shared by every gait package.

Only the command line catches these: a ``GaitInputError`` becomes one line on stderr
(``gait-sim: error: <message>``) and exit code 2. Anything else is a bug and keeps its
traceback. Nodes never exit on bad input; they log once, count it and hold the last plan.
"""

from __future__ import annotations

__all__ = [
    'BagReadError',
    'BagWriteError',
    'ConfigError',
    'GaitInputError',
    'GaitSimError',
    'InfeasibleSettingsError',
    'JointNameError',
    'MocapFormatError',
    'ResonanceError',
]


class GaitSimError(Exception):
    """Base of every error raised on purpose by the gait packages."""


class GaitInputError(GaitSimError, ValueError):
    """Something the user can fix: a file, a setting, a value. Exit code 2."""


class MocapFormatError(GaitInputError):
    """A motion-capture file is missing, empty, truncated or malformed."""

    def __init__(self, path: object, problem: str) -> None:
        super().__init__(f'{path}: {problem}')
        self.path = path
        self.problem = problem


class JointNameError(GaitInputError):
    """A required joint or marker is missing or unknown."""


class ConfigError(GaitInputError):
    """A configuration key has an invalid value."""

    def __init__(self, key: str, value: object, expected: str) -> None:
        super().__init__(f'config {key}={value!r}: expected {expected}')
        self.key = key
        self.value = value
        self.expected = expected


class InfeasibleSettingsError(GaitInputError):
    """Settings that cannot give a solution (e.g. bounds that exclude the start state)."""


class ResonanceError(GaitInputError):
    """Step duration hits a resonance ``sin(w T) ~ 0`` of the linearised model."""


class BagReadError(GaitInputError):
    """A bag is missing, unreadable, lacks a topic, or its topics do not overlap in time."""


class BagWriteError(GaitSimError):
    """A bag could not be written."""
