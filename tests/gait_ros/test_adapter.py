"""The rclpy adapter without ROS: import safety, the no-ROS message, QoS and type mapping.

ROS 2 cannot be installed here, so what runs is what does not need rclpy; a test that needs
rclpy to be absent blocks the import with ``sys.modules['rclpy'] = None`` (Python's own way
to make an import fail), never with a stand-in module.
"""

from __future__ import annotations

import array
import ast
import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gait_contract.topics import (
    ALL_TOPICS,
    CAPTURED_BOUNDARIES,
    LATCHED,
    READY,
    RELIABLE,
    RUN_STATUS,
    STEP_PLAN,
    QosProfile,
)
from gait_ros.qos import qos_settings
from gait_ros.types import RclpyTypes

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / 'ros_ws' / 'src'
BIN = Path(sys.executable).parent
MISSING = 'ROS 2 (rclpy) not found; source /opt/ros/jazzy/setup.bash'
ENTRY_POINTS = {  # console script -> (package, node module, node class)
    'playback': ('gait_mocap', 'playback_node', 'PlaybackNode'),
    'reference': ('gait_reference', 'reference_node', 'ReferenceNode'),
    'mpc': ('gait_mpc', 'mpc_node', 'MpcNode'),
    'plant': ('gait_plant', 'plant_node', 'PlantNode'),
    'recorder': ('gait_record', 'recorder_node', 'RecorderNode'),
}
HAVE_RCLPY = importlib.util.find_spec('rclpy') is not None


def _need_node_module(package: str, module: str) -> None:
    if importlib.util.find_spec(f'{package}.{module}') is None:
        pytest.skip(f'{package}.{module} is not written yet')


def test_gait_ros_imports_without_rclpy() -> None:
    code = (
        "import sys\n"
        "sys.modules['rclpy'] = None\n"
        "sys.modules['rosidl_runtime_py'] = None\n"
        "import gait_ros, gait_ros.adapter, gait_ros.qos, gait_ros.types\n"
        "loaded = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')"
        " and sys.modules[m] is not None]\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, '-c', code], check=True, timeout=60)


def test_only_gait_ros_imports_rclpy_and_never_at_module_level() -> None:
    offenders: list[str] = []
    for path in sorted(SRC.glob('*/*/**/*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'))
        in_gait_ros = path.relative_to(SRC).parts[0] == 'gait_ros'
        top_level = set(map(id, tree.body))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            ros = [n for n in names if n.split('.')[0] in ('rclpy', 'rosidl_runtime_py')]
            if ros and (not in_gait_ros or id(node) in top_level):
                offenders.append(f'{path.relative_to(SRC)}:{node.lineno}')
    assert offenders == []


def test_run_node_without_rclpy_prints_one_line_and_returns_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from gait_ros.adapter import run_node

    class Dummy:
        NAME = 'dummy'
        PARAMETERS: dict[str, Any] = {}

        def __init__(self, ctx: Any) -> None:
            raise AssertionError('must not be constructed without ROS')

    monkeypatch.setitem(sys.modules, 'rclpy', None)
    assert run_node(Dummy, ['/opt/x/lib/pkg/dummy_exe', '--ros-args']) == 2
    out = capsys.readouterr()
    assert out.out == ''
    assert out.err == f'dummy_exe: {MISSING}\n'


@pytest.mark.parametrize('exe', sorted(ENTRY_POINTS))
def test_each_ros_main_returns_2_without_rclpy(
    exe: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    package, module, _ = ENTRY_POINTS[exe]
    _need_node_module(package, module)
    ros_main = importlib.import_module(f'{package}.ros_main')
    monkeypatch.setitem(sys.modules, 'rclpy', None)
    monkeypatch.setattr(sys, 'argv', [exe])
    assert ros_main.main() == 2
    assert capsys.readouterr().err == f'{exe}: {MISSING}\n'


@pytest.mark.skipif(HAVE_RCLPY, reason='rclpy is installed: the console scripts would start ROS')
@pytest.mark.parametrize('exe', sorted(ENTRY_POINTS))
def test_console_scripts_without_ros_exit_2(exe: str) -> None:
    package, module, _ = ENTRY_POINTS[exe]
    _need_node_module(package, module)
    script = BIN / exe
    if not script.exists():
        pytest.skip(f'{script} not installed')
    done = subprocess.run([str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stdout == ''
    assert done.stderr == f'{exe}: {MISSING}\n'


def test_entry_points_match_the_setup_files() -> None:
    declared: dict[str, str] = {}
    for setup in SRC.glob('*/setup.py'):
        for node in ast.walk(ast.parse(setup.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                    '.ros_main:main' in node.value):
                exe, target = (s.strip() for s in node.value.split('='))
                declared[exe] = target
    assert declared == {exe: f'{pkg}.ros_main:main' for exe, (pkg, _, _) in ENTRY_POINTS.items()}
    for exe, (pkg, module, cls) in ENTRY_POINTS.items():
        text = (SRC / pkg / pkg / 'ros_main.py').read_text(encoding='utf-8')
        assert f'from {pkg}.{module} import {cls}' in text, exe
        assert f'run_node({cls}, argv)' in text, exe


def test_qos_mapping_of_the_contract_profiles() -> None:
    assert qos_settings(RELIABLE) == {
        'history': 'KEEP_LAST', 'depth': 10, 'reliability': 'RELIABLE',
        'durability': 'VOLATILE'}
    assert qos_settings(LATCHED) == {
        'history': 'KEEP_LAST', 'depth': 100, 'reliability': 'RELIABLE',
        'durability': 'TRANSIENT_LOCAL'}
    assert qos_settings(QosProfile(depth=1, reliable=False)) == {
        'history': 'KEEP_LAST', 'depth': 1, 'reliability': 'BEST_EFFORT',
        'durability': 'VOLATILE'}
    with pytest.raises(ValueError, match='depth'):
        qos_settings(QosProfile(depth=0))
    latched = [t.name for t in ALL_TOPICS if qos_settings(t.qos)['durability'] ==
               'TRANSIENT_LOCAL']
    assert latched == [STEP_PLAN.name, CAPTURED_BOUNDARIES.name, RUN_STATUS.name]
    assert qos_settings(READY.qos)['durability'] == 'TRANSIENT_LOCAL'   # the start protocol


def test_rclpy_flavour_array_conventions() -> None:
    types = RclpyTypes()
    values = np.array([1.5, -2.0, 3.25])
    out = types.float_array(values)
    assert isinstance(out, array.array) and out.typecode == 'd'
    assert list(out) == [1.5, -2.0, 3.25]
    assert list(types.float_array(np.zeros((2, 2)))) == [0.0] * 4
    assert types.uint8_array([1, 255]) == array.array('B', [1, 255])
    assert types.byte(2) == b'\x02'
