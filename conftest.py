"""Shared test fixtures: the read-only motion capture under ../shared/data (skipped when absent).

It sits at the repository root, not in tests/, so that pytest puts the root (not tests/) on
sys.path: tests/gait_model/ and friends must never shadow the installed packages.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent
SHARED_DATA = (REPO.parent / 'shared' / 'data' / 'mocap').resolve()
CMU_DIR = SHARED_DATA / 'cmu'
C3D_DIR = SHARED_DATA / 'c3d'


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f'shared motion capture not found at {path}')
    return path


@pytest.fixture(scope='session')
def cmu_dir() -> Path:
    """``../shared/data/mocap/cmu`` (BVH trials), or skip."""
    return _need(CMU_DIR)


@pytest.fixture(scope='session')
def cmu_trials(cmu_dir: Path) -> list[Path]:
    """Every shared CMU BVH trial, sorted."""
    return sorted(cmu_dir.glob('*.bvh'))


@pytest.fixture(scope='session')
def c3d_dir() -> Path:
    """``../shared/data/mocap/c3d`` (Plug-in Gait trials), or skip."""
    return _need(C3D_DIR)
