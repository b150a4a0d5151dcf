"""``gait-sim model``: table, JSON (Appendix A reproduction), bad input -> exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gait_sim.cli.main import main

REPO = Path(__file__).resolve().parents[2]


def _appendix_a(M: float, height_cm: float) -> tuple[np.ndarray, np.ndarray]:
    """The seed's MATLAB formulas for B and A (written out independently of gait_model)."""
    H = height_cm
    ms = -0.8290 + 0.0077 * M + 0.0073 * H
    mb = -1.5920 + 0.0362 * M + 0.0121 * H
    ma = -2.6490 + 0.1463 * M + 0.0137 * H
    mk = M - 2 * (mb + ma + ms)
    ls = 0.0385 * H / 100
    Lb = 0.2844 * H / 100 - ls
    La = 0.5208 * H / 100 - Lb - ls
    b = Lb - (-6.05 - 0.0390 * M + 0.142 * H) / 100
    a = La - (-2.420 + 0.0380 * M + 0.1350 * H) / 100
    r = 0.7415 * H / 100 - 0.5208 * H / 100
    Kb, Kr, Ka = mb * b, mk * r, ma * a + mb * La
    Jab = Kb * La
    Ja = (-1152 + 4.594 * M + 6.815 * H) / 10000 + ma * a**2 + mb * La**2
    Jb = (-3690 + 32.020 * M + 19.240 * H) / 10000 + mb * b**2
    J = mk * r**2
    E = Jab - La * Kb - Lb * Ka + La * Lb * M
    B = np.array([
        [J, La * Kr, 0, Lb * Kr, 0],
        [La * Kr, Ja - 2 * La * Ka + M * La**2, -La * Ka, E, -La * Kb],
        [0, -La * Ka, Ja, -Lb * Ka, Jab],
        [Lb * Kr, E, -Lb * Ka, Jb - 2 * Lb * Kb + Lb**2 * M, -Lb * Kb],
        [0, -La * Kb, Jab, -Lb * Kb, Jb],
    ])
    return B, np.diag([-Kr, Ka - La * M, Ka, Kb - Lb * M, Kb])


def test_json_reproduces_appendix_a(capsys) -> None:
    assert main(['model', '--params', 'seed', '--mass', '70', '--height', '1.78', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    B_ref, A_ref = _appendix_a(70.0, 178.0)
    B1, A = np.array(out['B1']), np.array(out['A'])
    assert B1.shape == (5, 5) and A.shape == (5, 5)
    assert np.abs(B1 - B_ref).max() / np.abs(B_ref).max() < 1e-9
    assert np.abs(A - A_ref).max() / np.abs(A_ref).max() < 1e-9
    lam = np.array(out['eigenvalues'])
    assert np.all(np.diff(lam) > 0)
    assert (lam < 0).sum() == 3 and (lam > 0).sum() == 2
    ref = np.sort(np.linalg.eigvals(np.linalg.solve(B_ref, 9.81 * A_ref)).real)
    assert np.allclose(lam, ref, rtol=1e-9)
    assert np.allclose(out['omega'], np.sqrt(np.abs(lam)))
    assert out['parameter_set'] == 'seed' and out['mass_kg'] == 70.0 and out['height_m'] == 1.78
    seg = out['segments']
    assert set(seg) == {'trunk', 'thigh', 'shin'}
    for s in seg.values():
        assert {'mass_kg', 'length_m', 'com_m', 'inertia_kgm2'} <= set(s)
    assert seg['thigh']['mass_kg'] == pytest.approx(-2.649 + 0.1463 * 70 + 0.0137 * 178)


def test_default_is_de_leva_and_table_is_readable(capsys) -> None:
    assert main(['model']) == 0
    text = capsys.readouterr().out
    assert "parameter set 'de_leva'" in text
    for word in ('B1', 'A (without g)', 'omega', 'trunk', 'thigh', 'shin', 'unstable', 'stable'):
        assert word in text
    assert main(['model', '--json', '--params', 'default']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['parameter_set'] == 'de_leva'


def test_length_overrides(capsys) -> None:
    assert main(['model', '--json', '--thigh-length', '0.41', '--shin-length', '0.44']) == 0
    seg = json.loads(capsys.readouterr().out)['segments']
    assert seg['thigh']['length_m'] == 0.41 and seg['shin']['length_m'] == 0.44


@pytest.mark.parametrize('argv', [
    ['--mass', '-70'], ['--mass', '0'], ['--mass', 'nan'], ['--mass', '700'],
    ['--height', '178'], ['--height', 'inf'], ['--height', '-1.7'],
    ['--thigh-length', '-0.4'],
])
def test_bad_input_one_line_exit_2(capsys, argv) -> None:
    assert main(['model', *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    err = captured.err.strip()
    assert err.startswith('gait-sim: error: ') and '\n' not in err


def test_console_script_exit_code() -> None:
    exe = Path(sys.executable).with_name('gait-sim')
    if not exe.exists():
        exe = REPO / '.venv' / 'bin' / 'gait-sim'
    bad = subprocess.run([str(exe), 'model', '--mass', 'nan', '--height', '1.78'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip().count('\n') == 0 and 'Traceback' not in bad.stderr
    assert 'body mass' in bad.stderr and 'kg' in bad.stderr
    good = subprocess.run([str(exe), 'model', '--params', 'seed', '--json'],
                          capture_output=True, text=True, timeout=60)
    assert good.returncode == 0
    assert json.loads(good.stdout)['parameter_set'] == 'seed'
