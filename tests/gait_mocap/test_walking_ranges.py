"""A capture that is not a walk is flagged: segment ranges outside walking's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gait_contract.joints import SEGMENTS
from gait_mocap.playback import load_kinematics, walking_warnings

SHARED = Path(__file__).resolve().parents[2].parent / 'shared' / 'data' / 'mocap'


def _angles(p2p_deg: list[float]) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 200)
    return np.column_stack([np.radians(a / 2) * np.sin(t) for a in p2p_deg])


def test_walking_ranges_pass_and_a_wild_thigh_is_flagged() -> None:
    assert walking_warnings(_angles([6, 55, 55, 65, 65]), SEGMENTS) == []
    (warning,) = walking_warnings(_angles([6, 160, 55, 65, 65]), SEGMENTS)
    assert warning.startswith('right_thigh spans 160 deg') and 'walk' in warning
    frozen = walking_warnings(_angles([0, 1, 1, 1, 1]), SEGMENTS)   # a standing capture
    assert len(frozen) == 4


@pytest.mark.skipif(not SHARED.is_dir(), reason='../shared/data/mocap is not there')
@pytest.mark.parametrize('trial', sorted(str(p.relative_to(SHARED)) for p in
                                         SHARED.glob('cmu*/*.bvh')) or ['none'])
def test_every_shared_walk_is_a_walk(trial: str) -> None:
    kin, _ = load_kinematics(SHARED / trial)
    assert walking_warnings(kin.angles, SEGMENTS) == []


