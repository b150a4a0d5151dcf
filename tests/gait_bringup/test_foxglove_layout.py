"""The shipped Foxglove layout: valid JSON, generated from the contract, names only its topics."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from rosbags.typesys import Stores, get_typestore

from gait_contract.joints import SEGMENTS, TORQUES
from gait_contract.layouts import MPC_DIAGNOSTICS
from gait_contract.topics import (
    ALL_TOPICS,
    MOCAP_MARKERS,
    MOCAP_SEGMENT_ANGLES,
    MPC_TORQUE_COMMAND,
    PLANT_MARKERS,
    PLANT_SEGMENT_ANGLES,
    REFERENCE_SEGMENT_ANGLES,
    topic_by_name,
)
from gait_contract.topics import MPC_DIAGNOSTICS as MPC_DIAGNOSTICS_TOPIC
from gait_sim.live import LAYOUT_RATE_HZ, foxglove_layout, layout_json, layout_topics, main

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / 'ros_ws' / 'src' / 'gait_bringup' / 'config' / 'foxglove_layout.json'
JAZZY = get_typestore(Stores.ROS2_JAZZY)
PATH_RE = re.compile(r'^(/[A-Za-z0-9_/]+)\.([A-Za-z_]+)\[(\d+)\]$')


@pytest.fixture(scope='module')
def layout() -> dict[str, Any]:
    return json.loads(SHIPPED.read_text(encoding='utf-8'))


def strings(node: Any) -> list[str]:
    """Every string anywhere in a JSON tree (keys and values)."""
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return [s for k, v in node.items() for s in [k, *strings(v)]]
    if isinstance(node, list):
        return [s for v in node for s in strings(v)]
    return []


def leaves(tree: Any) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert set(tree) == {'first', 'second', 'direction', 'splitPercentage'}
    assert tree['direction'] in ('row', 'column') and 0 < tree['splitPercentage'] < 100
    return leaves(tree['first']) + leaves(tree['second'])


def series(layout: dict[str, Any], panel_id: str) -> list[str]:
    return [p['value'] for p in layout['configById'][panel_id]['paths']]


def test_shipped_file_is_the_generated_layout(layout) -> None:
    assert SHIPPED.read_text(encoding='utf-8') == layout_json()
    assert layout == foxglove_layout()


def test_every_topic_named_is_a_contract_topic(layout) -> None:
    contract = {t.name for t in ALL_TOPICS}
    # Independent of layout_topics: anything in the file that looks like a ROS topic name.
    named = {s.split('.', 1)[0] for s in strings(layout) if s.startswith('/')}
    assert named and named <= contract, named - contract
    assert layout_topics(layout) == named
    assert named >= {PLANT_SEGMENT_ANGLES.name, MOCAP_SEGMENT_ANGLES.name,
                     REFERENCE_SEGMENT_ANGLES.name, MPC_TORQUE_COMMAND.name,
                     MPC_DIAGNOSTICS_TOPIC.name, PLANT_MARKERS.name, MOCAP_MARKERS.name}


def test_message_paths_name_real_fields_of_the_topic_types(layout) -> None:
    paths = [s for s in strings(layout) if s.startswith('/') and '.' in s]
    assert paths
    for path in paths:
        match = PATH_RE.match(path)
        assert match, path
        topic, field, _ = match.groups()
        fields = [name for name, _ in JAZZY.fielddefs[topic_by_name(topic).msg_type][1]]
        assert field in fields, (path, fields)


def test_panel_tree_and_configs_agree(layout) -> None:
    assert set(layout) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig',
                           'layout'}
    ids = leaves(layout['layout'])
    assert sorted(ids) == sorted(layout['configById']) and len(set(ids)) == len(ids)
    assert all(re.fullmatch(r'(Plot|3D|Gauge|Indicator)![a-z_]+', i) for i in ids)


def test_segment_plots_compare_model_mocap_reference_at_the_contract_index(layout) -> None:
    for k, segment in enumerate(SEGMENTS):
        panel = f'Plot!angle_{segment}'
        assert segment in layout['configById'][panel]['foxglovePanelTitle']
        assert series(layout, panel) == [f'{t.name}.position[{k}]' for t in (
            PLANT_SEGMENT_ANGLES, MOCAP_SEGMENT_ANGLES, REFERENCE_SEGMENT_ANGLES)]


def test_torques_and_mpc_panels(layout) -> None:
    assert series(layout, 'Plot!torques') == [
        f'{MPC_TORQUE_COMMAND.name}.data[{i}]' for i in range(len(TORQUES))]
    labels = [p['label'] for p in layout['configById']['Plot!torques']['paths']]
    assert labels == list(TORQUES)
    solve = f'{MPC_DIAGNOSTICS_TOPIC.name}.data[{MPC_DIAGNOSTICS.fields.index("solve_ms")}]'
    assert solve == '/mpc/diagnostics.data[1]'
    assert series(layout, 'Plot!mpc_solve') == [solve]
    period_ms = 1000.0 / LAYOUT_RATE_HZ
    gauge = layout['configById']['Gauge!mpc_solve']
    assert gauge['path'] == solve and gauge['minValue'] == 0 and gauge['maxValue'] == period_ms
    rule, = layout['configById']['Indicator!mpc_deadline']['rules']
    assert (rule['operator'], float(rule['rawValue'])) == ('>', period_ms)


def test_3d_panel_shows_both_stick_figures(layout) -> None:
    three_d = layout['configById']['3D!stick_figures']
    assert set(three_d['topics']) == {PLANT_MARKERS.name, MOCAP_MARKERS.name}
    assert all(v['visible'] for v in three_d['topics'].values())


def test_other_control_rate_moves_the_deadline(tmp_path) -> None:
    out = tmp_path / 'layout.json'
    assert main(['layout', str(out), '50']) == 0
    gauge = json.loads(out.read_text())['configById']['Gauge!mpc_solve']
    assert gauge['maxValue'] == 20.0
    with pytest.raises(ValueError):
        foxglove_layout(0.0)
    assert main(['nonsense']) == 2
