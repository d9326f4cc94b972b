"""Strict parameters at start: every node started as a process with a bad parameter file or ``-p`` exits 2 with one
line naming the key and the file (no traceback), and the package's own files pass the same check."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from crawler_msgs_py.params import ParameterError, Schema, Param, check_ros_arguments

ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'params'
NODES = {'hw_sim': 'crawler_hw_sim.node', 'walking_layer': 'crawler_walking.node',
         'leg_odometry': 'crawler_odometry.node'}
# one key of each node's own section, and a value of the wrong type for it
OWN_KEY = {'hw_sim': ('command_timeout_s', "'fast'"), 'walking_layer': ('contact.support_enter_n', "'high'"),
           'leg_odometry': ('diagnostics_period_s', 'true')}


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def _bad_files(tmp_path, node):
    key, wrong = OWN_KEY[node]
    nested = key.split('.')
    body = ''.join(f'{"  " * (2 + i)}{k}:\n' for i, k in enumerate(nested[:-1]))
    body += f'{"  " * (2 + len(nested) - 1)}{nested[-1]}: {wrong}\n'
    return {
        'unknown key': (_write(tmp_path / 'unknown.yaml', f'{node}:\n  ros__parameters:\n    no_such_key_xyz: 1\n'),
                        'no_such_key_xyz'),
        'wrong type in a later file': (_write(tmp_path / 'later.yaml', f'{node}:\n  ros__parameters:\n{body}'),
                                       key),
        'negative stiffness in robot.yaml': (_write(tmp_path / 'robot.yaml', (
            '/**:\n  ros__parameters:\n    robot:\n      stiffness_low_nm_per_rad: [-8.0, 6.0, 6.0]\n')),
            'robot.stiffness_low_nm_per_rad'),
        'YAML syntax error': (_write(tmp_path / 'syntax.yaml', '/**:\n  ros__parameters:\n    a: [1\n'), 'YAML'),
        'missing file': (str(tmp_path / 'does_not_exist.yaml'), 'does_not_exist.yaml'),
    }


def _run_node(node, ros_args, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.run([sys.executable, '-m', NODES[node], '--ros-args', *ros_args], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=120)


def _assert_one_line(r, *must_contain):
    # pybullet's C extension prints its build time when it is imported: not a line of ours
    err_lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith('pybullet build time')]
    assert r.returncode == 2, f'exit {r.returncode}, expected 2; stderr:\n{r.stderr}'
    assert 'Traceback' not in r.stderr + r.stdout, f'a traceback instead of one line:\n{r.stderr}'
    assert len(err_lines) == 1, f'expected one error line, got {len(err_lines)}:\n{r.stderr}'
    for text in must_contain:
        assert text in err_lines[0], f'the error line does not name {text!r}: {err_lines[0]}'


@pytest.mark.ros
@pytest.mark.parametrize('node', sorted(NODES))
def test_every_node_refuses_bad_parameter_files_with_one_line(node, tmp_path):
    good = str(PARAMS / 'robot.yaml')
    for case, (path, named) in _bad_files(tmp_path, node).items():
        # the bad file comes after a good one: a later file is checked like the first
        r = _run_node(node, ['--params-file', good, '--params-file', path], tmp_path)
        _assert_one_line(r, named, Path(path).name)


@pytest.mark.ros
@pytest.mark.parametrize('node', sorted(NODES))
def test_every_node_refuses_bad_dash_p_with_one_line(node, tmp_path):
    for arg, named in (('nonsense', 'nonsense'), ('no_such_key_xyz:=1', 'no_such_key_xyz'),
                       ('robot.friction:=-1.0', 'robot.friction')):
        r = _run_node(node, ['-p', arg], tmp_path)
        _assert_one_line(r, named, '-p')


@pytest.mark.parametrize('node', sorted(NODES))
def test_the_package_files_pass_the_check_bringup_gives_them(node):
    """What bringup passes (robot.yaml + the node's file) is accepted by the node's schema."""
    import importlib
    from crawler_bringup.bringup import PARAM_FILES
    schema = importlib.import_module(NODES[node]).parameter_schema()
    argv = ['--ros-args']
    for name in PARAM_FILES[node]:
        if (PARAMS / name).is_file():
            argv += ['--params-file', str(PARAMS / name)]
    layers = check_ros_arguments(argv, schema, node)
    assert layers, f'{node}: no parameter file was checked'


def test_error_names_key_value_and_file_on_one_line(tmp_path):
    schema = Schema([Param('a.speed_mps', 0.1, 'speed', 0.0, 1.0), Param('mode', 'x', 'mode', choices=('x', 'y'))])
    f = _write(tmp_path / 'p.yaml', 'n:\n  ros__parameters:\n    a:\n      speed_mps: 5.0\n')
    with pytest.raises(ParameterError) as e:
        check_ros_arguments(['--ros-args', '--params-file', f], schema, 'n')
    assert str(e.value) == f"{f}: parameter 'a.speed_mps' = 5.0: above the maximum 1.0"
    assert (e.value.key, e.value.source) == ('a.speed_mps', f)
    # ints are refused for float parameters in ROS files (rclpy would refuse them too), with the fix in the text
    f2 = _write(tmp_path / 'q.yaml', 'n:\n  ros__parameters:\n    a:\n      speed_mps: 1\n')
    with pytest.raises(ParameterError, match=r'write 1\.0'):
        check_ros_arguments(['--ros-args', '--params-file', f2], schema, 'n')
    # a -p for another node is not this node's business
    assert check_ros_arguments(['--ros-args', '-p', 'other:mode:=z'], schema, 'n') == []
    with pytest.raises(ParameterError, match="parameter 'mode' = 'z': expected one of"):
        check_ros_arguments(['--ros-args', '-p', 'n:mode:=z'], schema, 'n')


@pytest.mark.ros
def test_a_bad_package_parameter_file_ends_the_node_in_one_line(tmp_path):
    """The files of CRAWLER_PARAMS_DIR (robot.yaml, walking.yaml, ...) are checked like --params-file ones."""
    import shutil
    params = tmp_path / 'params'
    shutil.copytree(PARAMS, params)
    (params / 'walking.yaml').write_text('walking_layer:\n  ros__parameters:\n    contact: {support_enter_n: -1.0}\n')
    (params / 'robot.yaml').write_text('/**:\n  ros__parameters:\n    robot: {l1_m: 0.0}\n')
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               CRAWLER_PARAMS_DIR=str(params))
    for node, named in (('walking_layer', 'contact.support_enter_n'), ('hw_sim', 'robot.l1_m')):
        r = subprocess.run([sys.executable, '-m', NODES[node]], capture_output=True, text=True, env=env,
                           cwd=tmp_path, timeout=120)
        _assert_one_line(r, named)
