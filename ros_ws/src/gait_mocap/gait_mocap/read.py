"""``read_mocap``: a motion-capture file to a ``MocapTrial``, choosing the reader by suffix."""

from __future__ import annotations

from pathlib import Path

from gait_contract.errors import MocapFormatError
from gait_mocap.trial import MocapTrial

__all__ = ['SUFFIXES', 'read_mocap']

SUFFIXES = ('.bvh', '.c3d')


def read_mocap(path: str | Path, *, unit: str | None = None) -> MocapTrial:
    """Read a BVH (``.bvh``) or C3D (``.c3d``) file.

    Args:
        path: the file.
        unit: length unit override (``'mm'``, ``'cm'``, ``'m'``, ``'in'``, ``'cmu'``); None
            detects it (BVH: from the leg length; C3D: ``POINT:UNITS``).

    Raises:
        MocapFormatError: missing, empty, truncated, malformed or unsupported file.
        JointNameError: missing leg joints or markers.
        GaitInputError: other bad input (unit, gaps, ...).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.exists():
        raise MocapFormatError(path, 'file not found')
    if suffix == '.bvh':
        from gait_mocap.bvh import read_bvh

        return read_bvh(path, unit=unit)
    if suffix == '.c3d':
        from gait_mocap.c3d import read_c3d

        return read_c3d(path, unit=unit)
    raise MocapFormatError(path, f'unsupported file type {suffix or "(none)"!r}: expected '
                                 f'{" or ".join(SUFFIXES)}')
