"""Output and input paths the file system refuses: one line on stderr and exit code 2."""

import os

import numpy as np
import pytest

from gait_contract import topics
from gait_record.bag import BagWriter
from gait_record.run_data import synthetic_messages
from gait_sim.cli.main import main


def _bag(path):
    msgs, md = synthetic_messages(np.zeros(5), np.radians([0.0, 2.0, 1.0, 2.0, 3.0]))
    with BagWriter(path, metadata=md) as writer:
        for name, _type, t_ns, record in msgs:
            writer.write_record(topics.topic_by_name(name), record, t_ns)
    return path


def _run(argv):
    """Exit code of ``gait-sim argv``, whether argparse or the verb rejected it."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


def _one_line_error(capsys, code):
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) >= 1 and 'error:' in err[-1] and 'Traceback' not in '\n'.join(err)
    return err[-1]


@pytest.mark.parametrize('argv, needle', [
    (['compare', 'BAG', '--out', 'FILE'], 'not a directory'),
    (['compare', 'BAG', '--out', 'FILE/sub'], 'not a directory'),
    (['batch', 'default', '--out', 'FILE'], 'not a directory'),
    (['batch', '--list', 'DIR', '--out', 'DIR/b'], 'is a directory'),
    (['batch', '--list', 'BINARY', '--out', 'DIR/b'], 'not a UTF-8 text file'),
    (['batch', 'default', '--grid', 'BINARY', '--out', 'DIR/b'], 'not a UTF-8 text file'),
])
def test_bad_paths_are_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    (tmp_path / 'file').write_text('x')
    (tmp_path / 'binary').write_bytes(b'\xff\xfe\x00\x81 not text\n')
    (tmp_path / 'dir').mkdir()
    subst = {'FILE': str(tmp_path / 'file'), 'DIR': str(tmp_path / 'dir'),
             'BINARY': str(tmp_path / 'binary'), 'BAG': str(tmp_path / 'bag')}
    args = [a.replace(a.split('/')[0], subst[a.split('/')[0]], 1)
            if a.split('/')[0] in subst else a for a in argv]
    assert needle in _one_line_error(capsys, _run(args))


@pytest.mark.skipif(not os.path.isdir('/proc'), reason='needs /proc')
def test_an_output_folder_the_os_refuses_is_one_line(tmp_path, capsys):
    bag = _bag(tmp_path / 'run' / 'bag')
    code = _run(['compare', str(bag), '--out', '/proc/gait_sim_cannot_be_here'])
    line = _one_line_error(capsys, code)
    assert '/proc/gait_sim_cannot_be_here' in line
