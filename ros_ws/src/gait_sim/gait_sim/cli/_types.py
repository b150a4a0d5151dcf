"""Parse-time argument types for the command line (argparse turns ValueError into exit 2)."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path


def positive_float(text: str) -> float:
    """A finite float > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'{text!r}: expected a finite number > 0')
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'{text!r}: expected an integer >= 1')
    return value


def existing_file(text: str) -> Path:
    """A path to an existing regular file."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f'{text}: is a directory, expected a file')
    if not path.is_file():
        raise argparse.ArgumentTypeError(f'{text}: no such file')
    return path


def _nearest_existing(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.exists():
            return parent
    return Path('.')


def output_dir(text: str) -> Path:
    """A directory to write into: existing, or creatable below a writable directory."""
    path = Path(text)
    base = _nearest_existing(path)
    if not base.is_dir():
        raise argparse.ArgumentTypeError(f'{text}: {base} exists and is not a directory')
    if not os.access(base, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f'{text}: {base} is not writable')
    return path

