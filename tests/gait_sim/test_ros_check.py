"""``make ros-check`` without ROS: a clear one-line error, and the table it prints."""

from __future__ import annotations

import shutil

import pytest

from gait_sim import ros_check


def test_without_ros_it_says_so_in_one_line(capsys: pytest.CaptureFixture[str],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, 'which', lambda name: None)
    assert ros_check.main([]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'source /opt/ros/jazzy/setup.bash' in err[0]


def test_the_table_has_one_row_per_launch() -> None:
    ok = {'trial': '02_01', 'timing': 'lockstep', 'run': 0, 'exit': 0, 'wall_s': 7.0,
          'load': 2, 'samples_local': 112, 'samples_ros': 112, 'common': 112,
          'max_diff_deg': 0.0, 'rms_local': [1.0] * 5, 'rms_ros': [1.0] * 5, 'held_ros': 0}
    failed = {'trial': '07_01', 'timing': 'realtime', 'run': 1, 'exit': -1, 'wall_s': 600.0,
              'load': 0, 'error': 'no messages on /plant/segment_angles'}
    lines = ros_check._table([ok, failed]).splitlines()
    assert len(lines) == 4 and lines[2].startswith('| 02_01 | lockstep | 0 | 2 | 0 | 112/112')
    assert 'no messages' in lines[3]
    assert ros_check._row_text(failed).startswith('07_01 realtime #1: exit -1')
