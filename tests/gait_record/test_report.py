import dataclasses
import re

import numpy as np
import pytest

from gait_record.metrics import SEED_PUBLISHED_RMS_DEG, compute_metrics, metrics_json
from gait_record.report import render_report, write_analysis, write_report
from gait_record.run_data import run_from_messages, synthetic_messages


@pytest.fixture(scope='module')
def run():
    msgs, md = synthetic_messages(np.radians([1, 2, 3, 4, 5]), np.radians([0, 3, 2, 3, 4]))
    return run_from_messages(msgs, md, source='runs/demo/bag')


@pytest.fixture(scope='module')
def analysis(run, tmp_path_factory):
    return write_analysis(run, tmp_path_factory.mktemp('analysis') / 'out')


def test_analysis_writes_metrics_figures_and_report(run, analysis):
    out = analysis.report_path.parent
    assert analysis.metrics_path == out / 'metrics.json'
    assert analysis.metrics_path.read_text() == metrics_json(compute_metrics(run))
    assert analysis.metrics == compute_metrics(run)
    assert all(p.parent == out / 'figures' and p.stat().st_size > 0 for p in analysis.figures)


def test_report_embeds_every_figure_by_a_relative_link(analysis):
    text = analysis.report_path.read_text()
    links = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert len(links) == len(analysis.figures)
    for link in links:
        assert not link.startswith('/')
        assert (analysis.report_path.parent / link).is_file()


def test_report_sets_the_run_beside_the_seed(run, analysis):
    text = analysis.report_path.read_text()
    for model in SEED_PUBLISHED_RMS_DEG.values():
        for value in model.values():
            assert f'{value:g}' in text
    m = analysis.metrics
    row = next(line for line in text.splitlines() if line.startswith('| left shin |'))
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert cells[1] == f'{m["rms_deg"]["left_shin"]:.2f}'
    assert cells[2] == f'{m["rms_deg_seed_style"]["left_shin"]:.2f}'
    assert cells[4:] == ['7.9761', '10.145']
    for expected in ('70.0 kg, 1.750 m', 'predictive', '`synthetic`', '`runs/demo/bag`',
                     '128 Hz', '1 failures', 'within the control period', 'right thigh'):
        assert expected in text, expected
    assert text.count('\n| 0 | right |') == 1 and text.count('\n| 1 | left |') == 1


def test_report_is_deterministic_and_tolerates_missing_metadata(run, tmp_path):
    bare = dataclasses.replace(run, metadata={}, source='', diagnostics=np.zeros((0, 10)))
    metrics = compute_metrics(bare)
    text = render_report(bare, metrics, [], tmp_path)
    assert text == render_report(bare, metrics, [], tmp_path)
    assert '(in memory)' in text and '## Figures' not in text and '<details>' not in text
    assert '0 solves' in text
    path = write_report(bare, metrics, [], tmp_path / 'r')
    assert path.read_text() == text
