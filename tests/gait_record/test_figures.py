import dataclasses

import numpy as np
import pytest
from matplotlib import colors
from matplotlib.image import imread

from gait_contract.joints import SEGMENTS
from gait_record.figures import FIGURE_NAMES, write_figures
from gait_record.metrics import compute_metrics
from gait_record.run_data import run_from_messages, synthetic_messages

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _pixels_near(img, colour, tol=0.08):
    rgb = np.asarray(colors.to_rgb(colour))
    return int(np.count_nonzero(np.all(np.abs(img[..., :3] - rgb) < tol, axis=-1)))


@pytest.fixture(scope='module')
def run():
    msgs, md = synthetic_messages(np.radians([1, 2, 3, 4, 5]), np.radians([0, 3, 2, 3, 4]))
    return run_from_messages(msgs, md)


@pytest.fixture(scope='module')
def figures(run, tmp_path_factory):
    out = tmp_path_factory.mktemp('figs') / 'figures'
    return write_figures(run, compute_metrics(run), out)


def test_every_figure_is_written_as_a_non_empty_png(figures):
    assert [p.stem for p in figures] == list(FIGURE_NAMES)
    for path in figures:
        data = path.read_bytes()
        assert data[:8] == PNG_MAGIC, path
        assert len(data) > 20_000, path
        img = imread(path)
        assert img.shape[0] > 300 and img.shape[1] > 500, path
        assert np.std(img[..., :3]) > 0.05, path  # not a blank canvas


def test_angle_figures_show_model_mocap_and_reference(figures):
    for path in figures[:len(SEGMENTS)]:
        img = imread(path)
        assert _pixels_near(img, 'tab:blue') > 500, path  # model line
        assert _pixels_near(img, 'black', tol=0.05) > 500, path  # mocap dashes, text
        assert _pixels_near(img, 'tab:green') > 200, path  # analytic reference
        assert _pixels_near(img, '0.85', tol=0.02) > 1000, path  # double support shading


def test_solve_time_figure_draws_the_control_period(figures):
    img = imread(figures[FIGURE_NAMES.index('mpc_solve_time')])
    assert _pixels_near(img, 'tab:red') > 300  # the period line and the failed solve


def test_figures_without_optional_topics(run, tmp_path):
    bare = dataclasses.replace(run, diagnostics=np.zeros((0, 10)), torques=np.zeros((0, 6)),
                               torque_times_s=np.zeros(0), plant_markers=(), mocap_markers=(),
                               reference=type(run.reference)())
    paths = write_figures(bare, compute_metrics(bare), tmp_path)
    assert [p.stem for p in paths] == [n for n in FIGURE_NAMES
                                       if n not in ('mpc_solve_time', 'torques')]
    stick = imread(tmp_path / 'stick_figures.png')  # drawn from the angles instead
    assert _pixels_near(stick, 'tab:blue') > 200
    for seg in SEGMENTS:
        assert _pixels_near(imread(tmp_path / f'angle_{seg}.png'), 'tab:green') < 50
