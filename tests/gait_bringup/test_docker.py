"""docker/: cannot be built here, so check what can drift: base image, pins, commands, paths."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / 'docker'


def _requirements() -> tuple[dict[str, str], set[str]]:
    """Pins by name, and the names under the ``# test and lint`` heading (not for the image)."""
    pins: dict[str, str] = {}
    tooling: set[str] = set()
    in_tooling = False
    for raw in (REPO / 'requirements.txt').read_text(encoding='utf-8').splitlines():
        if raw.strip().lower().startswith('# test'):
            in_tooling = True
        line = raw.split('#')[0].strip()
        if line:
            name = re.split(r'[<>=!~]', line, maxsplit=1)[0].lower()
            pins[name] = line
            if in_tooling:
                tooling.add(name)
    return pins, tooling


def test_dockerfile_is_the_conventional_jazzy_build() -> None:
    text = (DOCKER / 'Dockerfile').read_text(encoding='utf-8')
    assert re.search(r'^FROM ros:jazzy\s*$', text, re.M)
    assert 'rosdep install --from-paths src --ignore-src -y' in text
    assert 'colcon build --symlink-install' in text
    assert 'COPY ros_ws/src src' in text
    assert 'ros-jazzy-foxglove-bridge' in text
    assert (DOCKER / 'entrypoint.sh').read_text(encoding='utf-8').count('source ') == 2


def test_pip_installs_use_the_requirement_ranges() -> None:
    text = (DOCKER / 'Dockerfile').read_text(encoding='utf-8')
    pinned, tooling = _requirements()
    installed = re.findall(r"'([A-Za-z0-9_.\[\]-]+[<>=][^']*)'", text)
    assert installed, 'no pip requirements found'
    for spec in installed:
        name = re.split(r'[<>=!~]', spec, maxsplit=1)[0].lower()
        assert pinned.get(name) == spec, spec
    # everything in requirements.txt that is neither from rosdep nor test tooling is installed
    from_rosdep = {'numpy', 'scipy', 'matplotlib', 'pyyaml'}
    names = {re.split(r'[<>=!~]', s, maxsplit=1)[0].lower() for s in installed}
    assert names == set(pinned) - from_rosdep - tooling


def test_compose_starts_the_launch_file_and_the_bridge() -> None:
    compose = yaml.safe_load((DOCKER / 'compose.yaml').read_text(encoding='utf-8'))
    services = compose['services']
    graph = services['graph']['command']
    assert graph[:4] == ['ros2', 'launch', 'gait_bringup', 'gait.launch.py']
    assert any(a.startswith('mocap_file:=') for a in graph)
    assert services['graph']['build'] == {'context': '..', 'dockerfile': 'docker/Dockerfile'}
    bridge = services['foxglove']
    assert bridge['command'][:4] == ['ros2', 'launch', 'foxglove_bridge',
                                     'foxglove_bridge_launch.xml']
    assert '8765:8765' in bridge['ports']
    launch_args = {a.split(':=')[0] for a in graph[4:]}
    launch_text = (REPO / 'ros_ws/src/gait_bringup/launch/gait.launch.py').read_text(
        encoding='utf-8')
    for arg in launch_args:
        assert f"'{arg}'" in launch_text, arg
