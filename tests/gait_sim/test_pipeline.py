"""`gait-sim run` end to end: the node graph in the local runtime, its bag, its metrics."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from gait_contract.joints import SEGMENTS
from gait_contract.schedule import end_tick
from gait_contract.topics import ALL_TOPICS
from gait_record.metrics import compute_metrics
from gait_record.run_data import load_run
from gait_sim.cli.main import main as cli_main
from gait_sim.pipeline import RunRequest, run_pipeline

GAIT_SIM = Path(sys.executable).with_name('gait-sim')
# Wall-clock measurements: they differ in every execution, everything else must not.
TIMING = {'solve_ms_p50', 'solve_ms_p99', 'solve_ms_max', 'deadline_misses'}


def _without_timing(metrics: dict) -> dict:
    out = {k: v for k, v in metrics.items() if k not in ('realtime_factor', 'startup_wall_s')}
    out['mpc'] = {k: v for k, v in metrics['mpc'].items() if k not in TIMING}
    return out


@pytest.fixture(scope='module')
def default_run(tmp_path_factory):
    """One run of the bundled default gait (two steps), shared by the tests below."""
    out = tmp_path_factory.mktemp('run') / 'default'
    return run_pipeline(RunRequest(out_dir=out, steps=2), progress=False)


def test_run_writes_bag_metrics_figures_and_report(default_run) -> None:
    out = default_run.out_dir
    assert (out / 'bag' / 'metadata.yaml').is_file()
    metrics = json.loads((out / 'metrics.json').read_text())
    # the default: predictive, each step in double support until toe off (issue 15)
    assert metrics['mode'] == 'predictive, double-support'
    assert metrics['phases'] == 'double-support' and metrics['mocap'] == 'default gait'
    assert set(metrics['rms_deg']) == set(SEGMENTS)
    assert len(metrics['steps']) == 2
    assert metrics['mpc']['solves'] > 100 and metrics['mpc']['failures'] == 0
    # the MPC reaches each step's end posture (the end-point controller's job)
    for step in metrics['steps']:
        assert max(abs(v) for v in step['endpoint_error_deg'].values()) < 1.0
    assert all(p.stat().st_size > 10_000 for p in default_run.figures)
    assert default_run.report.is_file()


def test_bag_has_every_contract_topic_at_its_rate(default_run) -> None:
    bag = default_run.bag_dir
    run = load_run(bag)
    rate = run.rate_hz
    t_end = end_tick(run.plans, rate) / rate
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        stamps: dict[str, list[int]] = {}
        for conn, t_ns, _ in reader.messages():
            stamps.setdefault(conn.topic, []).append(t_ns)
    assert types == {t.name: t.msg_type for t in ALL_TOPICS}
    for topic, ts in stamps.items():
        assert np.all(np.diff(ts) >= 0), topic
    # control-rate topics: one message per tick of [0, t_end]; mocap: the capture rate
    n_control = round(t_end * rate) + 1
    assert abs(counts['/plant/segment_angles'] - n_control) <= 1
    assert abs(counts['/reference/segment_angles'] - n_control) <= 1
    assert abs(counts['/mpc/torque_command'] - (n_control - 1)) <= 1
    assert abs(counts['/mocap/segment_angles'] - (round(t_end * 120.0) + 1)) <= 1
    assert counts['/gait/step_plan'] == 2
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap'
    assert meta['custom_data']['mode'] == 'predictive, double-support'


def test_bag_decodes_with_mcap_ros2_and_has_the_rosbag2_record(default_run) -> None:
    mcap_file = next(default_run.bag_dir.glob('*.mcap'))
    with mcap_file.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
        names = {m.name for m in reader.iter_metadata()}
        assert 'rosbag2' in names
        n = 0
        for _, channel, _, msg in reader.iter_decoded_messages(topics=['/plant/segment_angles']):
            assert list(msg.name) == list(SEGMENTS)
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
            n += 1
    assert n > 100


def test_compare_recomputes_the_metrics_run_wrote(default_run, tmp_path, capsys) -> None:
    written = json.loads((default_run.out_dir / 'metrics.json').read_text())
    assert cli_main(['compare', str(default_run.bag_dir), '--out', str(tmp_path / 'c')]) == 0
    again = json.loads((tmp_path / 'c' / 'metrics.json').read_text())
    assert again == written  # from the same bag: identical floats, within 1e-9 a fortiori
    assert 'RMS' in capsys.readouterr().out


def test_same_inputs_give_identical_metrics(default_run, tmp_path) -> None:
    second = run_pipeline(RunRequest(out_dir=tmp_path / 'again', steps=2), progress=False)
    first = json.loads((default_run.out_dir / 'metrics.json').read_text())
    assert _without_timing(second.metrics) == _without_timing(first)
    assert _without_timing(compute_metrics(load_run(second.bag_dir))) == _without_timing(first)


@pytest.mark.parametrize('argv, needle', [
    (['--mocap', 'no/such/file.bvh'], 'no such file'),
    (['--mass', 'nan'], 'mass'),
    (['--mass', '500'], 'mass'),
    (['--height', '178'], 'height'),
    (['--steps', '0'], 'steps'),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, argv, needle) -> None:
    proc = subprocess.run([str(GAIT_SIM), 'run', '--out', str(tmp_path / 'o'), *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert needle in proc.stderr and 'Traceback' not in proc.stderr
    assert lines[-1].startswith('gait-sim: error:') or 'usage:' in proc.stderr


def test_existing_bag_dir_is_refused(default_run, capsys) -> None:
    assert cli_main(['run', '--out', str(default_run.out_dir), '--no-progress']) == 2
    assert 'exists' in capsys.readouterr().err


def test_cmu_trial_two_steps(cmu_dir, tmp_path) -> None:
    out = tmp_path / '07_03'
    assert cli_main(['run', '--mocap', str(cmu_dir / '07_03.bvh'), '--steps', '2',
                     '--out', str(out), '--no-progress']) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['mocap'] == '07_03.bvh' and len(metrics['steps']) == 2
    # a walk that follows the capture, not a fall (measured values: README, docs/tuning.md)
    assert all(v < 10.0 for v in metrics['rms_deg'].values())


def test_sigint_midway_leaves_a_complete_bag(tmp_path) -> None:
    out = tmp_path / 'interrupted'
    proc = subprocess.Popen([str(GAIT_SIM), 'run', '--out', str(out), '--no-progress',
                             '--steps', '6'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    mcap_dir = out / 'bag'
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(mcap_dir.glob('*.mcap')):
        time.sleep(0.05)
    time.sleep(0.3)  # let it record for a while
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip('the run finished before the signal arrived')
    assert proc.returncode == 130, err
    assert 'Traceback' not in err
    with AnyReader([mcap_dir]) as reader:
        n = sum(1 for _ in reader.messages())
    assert n > 0


def test_tracking_mode_follows_the_capture_and_says_so(default_run, tmp_path) -> None:
    out = run_pipeline(RunRequest(out_dir=tmp_path / 'tracking', steps=2, mode='tracking'),
                       progress=False)
    assert out.metrics['mode'] == 'tracking'    # (in the seed's phases, without --phases)
    assert out.metrics['phases'] == 'seed'
    seed = run_pipeline(RunRequest(out_dir=tmp_path / 'seed', steps=2, phases='seed'),
                        progress=False)
    predictive = seed.metrics['rms_deg']
    tracking = out.metrics['rms_deg']
    assert tracking != predictive
    # following the frames on every coordinate gets closer to them than boundary values alone
    assert np.mean(list(tracking.values())) < np.mean(list(predictive.values()))
    assert 'tracking' in out.report.read_text()


# -- phases=double-support ------------------------------------------------------------------
NO_JIT = {'mpc': {'mpc.jit': False}}   # a fresh double-support NLP, no 40 s C compilation


@pytest.fixture(scope='module')
def ds_run(tmp_path_factory):
    """Two steps of the default gait through the node graph with double support."""
    out = tmp_path_factory.mktemp('run') / 'double_support'
    return run_pipeline(RunRequest(out_dir=out, steps=2, phases='double-support',
                                   overrides=NO_JIT), progress=False)


def test_double_support_run_is_labelled_and_reaches_its_end_postures(ds_run) -> None:
    metrics = json.loads((ds_run.out_dir / 'metrics.json').read_text())
    assert metrics['mode'] == 'predictive, double-support'
    assert metrics['phases'] == 'double-support'
    assert 'predictive, double-support' in ds_run.report.read_text()
    meta = yaml.safe_load((ds_run.bag_dir / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information']['custom_data']
    assert custom['phases'] == 'double-support'
    config = json.loads(custom['config'])
    assert {config[n]['phases'] for n in ('mocap_playback', 'mpc', 'plant')} == {
        'double-support'}
    assert len(metrics['steps']) == 2 and metrics['mpc']['failures'] == 0
    for step in metrics['steps']:
        assert max(abs(v) for v in step['endpoint_error_deg'].values()) < 1.0
    # a walk, not a fall (the measured figures: docs/double_support.md)
    assert all(v < 15.0 for v in metrics['rms_deg'].values())


def test_double_support_bag_shows_compressive_ground_and_no_penetration(ds_run) -> None:
    from gait_contract.joints import coordinates_from_segments
    from gait_contract.records import DiagnosticRecord
    from gait_contract.schedule import active_plan
    from gait_model.config import ModelConfig
    from gait_plant.double_support import Phase
    from gait_record.bag import read_bag

    statuses = [m.record for m in read_bag(ds_run.bag_dir, topics=['/diagnostics'])
                if isinstance(m.record, DiagnosticRecord) and m.record.name == 'plant']
    run = load_run(ds_run.bag_dir)
    # (the default status period, 1 s, is longer than the walk: a status at each change of
    # phase and one at the end, each over every interval since the status before)
    values = [dict(s.values) for s in statuses]
    phases = [v['phase'] for v in values]
    assert phases[:4] == [Phase.DOUBLE, Phase.SINGLE] * 2 and len(phases) <= 5
    assert statuses[-1].stamp_s == pytest.approx(run.plant.times_s[-1])
    toe = np.array([float(v['toe_fy_min_n']) for v in values])
    stance = np.array([float(v['stance_ry_min_n']) for v in values])
    in_ds = np.isfinite(toe)
    assert in_ds.sum() >= 2                                     # the toe of both steps
    assert toe[in_ds].min() > 0.0 and stance[in_ds].min() > 0.0  # pushing, never pulling
    last = values[-1]
    assert (last['tension_samples'], last['heel_samples'], last['penetration_samples']) == (
        '0', '0', '0')
    assert all(s.level == 0 for s in statuses)
    # independently of the plant's counters, from the model's kinematics of the bag's angles:
    # in single support the swing ankle is above the ground; in double support the trailing
    # ankle is above its heel floor (the flat-foot height over the toe's ground line, or its
    # height at the heel strike if that is lower: the capture's posture in model lengths)
    from gait_model.double_support import build_double_support
    from gait_plant.plant_node import FOOT_PARAMETERS, foot_geometry

    config = ModelConfig()
    model = config.build()
    ds = build_double_support(model, foot_geometry(FOOT_PARAMETERS.__getitem__,
                                                   config.parameters().height_m))
    # the phase at each state: that of the last status sent at or before it (each change
    # of phase has its status), double support at t = 0
    stamps = np.array([st.stamp_s for st in statuses])
    last_status = np.searchsorted(stamps, np.asarray(run.plant.times_s) + 1e-9, 'right') - 1
    phase = [Phase.DOUBLE if i < 0 else values[i]['phase'] for i in last_status]
    floor = {}
    checked = {Phase.DOUBLE: 0, Phase.SINGLE: 0}
    for t, theta, ph in zip(run.plant.times_s, run.plant.angles, phase, strict=True):
        plan = active_plan(run.plans, t, run.rate_hz) or run.plans[-1]
        z = coordinates_from_segments(theta, plan.stance)
        height = float(np.asarray(model.f_swing_ankle(z))[1, 0])
        if plan.index not in floor:                              # the step's heel strike
            floor[plan.index] = ds.heel_floor(z, ds.toe_point(z))
        if ph == Phase.DOUBLE:
            assert height > floor[plan.index] - 0.005, t
        else:
            assert height > -0.005, t
        checked[ph] += 1
    assert min(checked.values()) > 10


def test_node_graph_agrees_with_simulate_phases(ds_run) -> None:
    """The same plans through the ROS-free loop give the same walk (RMS to 1e-2 degrees)."""
    from gait_mocap.playback import double_support_plans, load_schedule
    from gait_model.config import ModelConfig
    from gait_model.double_support import heel_rocker_from
    from gait_mpc.double_support import (
        DoubleSupportSettings,
        boundary_reference,
        captured_boundary_plans,
        simulate_phases,
    )
    from gait_mpc.settings import MpcSettings
    from gait_plant.plant_node import FOOT_PARAMETERS, foot_geometry

    config = ModelConfig()
    p = config.parameters()
    model = config.build()
    kin, _, sch = load_schedule(None, steps=2, thigh_length_m=p.La, shin_length_m=p.Lb)
    foot = foot_geometry(FOOT_PARAMETERS.__getitem__, p.height_m)
    rocker = heel_rocker_from(FOOT_PARAMETERS.__getitem__, p.height_m, foot)
    assert rocker.active                                      # (the default foot rolls)
    plans = double_support_plans(sch, model, foot, rocker=rocker)
    run = load_run(ds_run.bag_dir)
    for got, want in zip(run.plans, plans, strict=True):            # what the playback sent
        np.testing.assert_array_equal(got.to_array(), want.to_array())
    # the MPC node's default reference: the capture's boundary states (finite-difference rates)
    # (the swing thigh's compressed and the stance thigh's delayed as DoubleSupportSettings say)
    dss = DoubleSupportSettings()
    reference = boundary_reference(captured_boundary_plans(sch.plans, sch.fd_stance_rates),
                                   swing_fraction=dss.swing_fraction,
                                   stance_delay=dss.stance_delay)
    loop = simulate_phases(plans, model, MpcSettings(jit=False), reference=reference).loop
    np.testing.assert_allclose(run.plant.times_s, loop.times_s, atol=1e-9)
    # the two agree to 1e-8 rad for most of the walk; IPOPT may end one solve at a slightly
    # different point within its tolerance (measured: 1.3e-4 rad at most, 3e-7 at the end)
    np.testing.assert_allclose(run.plant.angles, loop.angles, atol=1e-3)
    assert loop.failures == 0
    t_file = np.asarray(kin.times_s) - sch.t0_s
    ref = np.stack([np.interp(loop.times_s, t_file, kin.angles[:, j]) for j in range(5)], axis=1)
    rms_loop = np.degrees(np.sqrt(np.mean((loop.angles - ref) ** 2, axis=0)))
    rms_graph = [ds_run.metrics['rms_deg'][s] for s in SEGMENTS]
    np.testing.assert_allclose(rms_graph, rms_loop, atol=1e-2)


def test_bad_phases_is_one_line_and_exit_2(tmp_path) -> None:
    proc = subprocess.run([str(GAIT_SIM), 'run', '--out', str(tmp_path / 'o'), '--phases',
                           'double'], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "gait-sim: error: --phases 'double': expected one of double-support, seed"]
    assert not (tmp_path / 'o').exists()


@pytest.mark.parametrize('req, needle', [
    ({'phases': 'double-support', 'mode': 'tracking'}, 'predictive mode only'),
    ({'overrides': {'plant': {'phases': 'seed'}}}, 'disagree'),
    ({'overrides': {n: {'phases': 'double'} for n in ('mocap_playback', 'mpc', 'plant')}},
     "phases='double'"),
    ({'phases': 'double-support',
      'overrides': {'plant': {'mpc.double_support.toe_off_lead_s': 0.0}}},
     'disagree on mpc.double_support.toe_off_lead_s'),
    ({'phases': 'double-support',
      'overrides': {'reference': {'mpc.double_support.toe_off_lead_fraction': 0.2}}},
     'disagree on mpc.double_support.toe_off_lead_fraction'),
    ({'phases': 'double-support',
      'overrides': {'mocap_playback': {'model.toe_reach_fraction': 0.5}}},
     'disagree on model.toe_reach_fraction'),
    ({'phases': 'double-support',
      'overrides': {'plant': {'model.heel_rocker_max_rate_deg_s': 300.0}}},
     'disagree on model.heel_rocker_max_rate_deg_s'),
])
def test_inconsistent_phase_settings_are_refused_before_running(tmp_path, req, needle) -> None:
    from gait_contract.errors import GaitInputError

    with pytest.raises(GaitInputError, match=needle):
        run_pipeline(RunRequest(out_dir=tmp_path / 'o', steps=1, **req), progress=False)
    assert not (tmp_path / 'o' / 'bag').exists()
