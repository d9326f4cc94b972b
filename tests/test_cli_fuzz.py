"""Every console script of pyproject.toml refuses bad arguments the way argparse does: exit 2, a message, and
never a traceback (nor a run that starts anyway)."""
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = tomllib.loads((ROOT / 'pyproject.toml').read_text())['project']['scripts']

# bad arguments every script must refuse
GENERIC = (['--no-such-option'], ['--ros-args', '--no-such-ros-flag'], ['--ros-args', '-p', 'nonsense'])
# bad values of the scripts' own options (the robustness probes of docs/robustness.md among them)
SPECIFIC = {
    'crawler-scenario': (['flat_forward', '--set', 'nonsense=1'], ['flat_forward', '--set', 'reflexes=maybe'],
                         ['flat_forward', '--set', 'safety_value=7'], ['flat_forward', '--set', 'duration_s=1e9'],
                         ['flat_forward', '--set', 'walking.contact.support_enter_n=-1'],
                         ['flat_forward', '--set', 'terrain.type=lava'], ['flat_forward', '--set', 'novalue'],
                         ['no_such_scenario']),
    'crawler-gait-sim': (['run', '--vx', '0.02', '--dt', '0', '--out', '{tmp}/g'],
                         ['run', '--vx', '0.02', '--out', '/proc/x'],
                         ['run', '--vx', '0.02', '--duration', '5', '--out', '{tmp}/g'],
                         ['run', '--vx', '0.02', '--lost', 'L1,L2,L3,R1', '--out', '{tmp}/g'],
                         ['run', '--vx', 'nan', '--out', '{tmp}/g'], ['run', '--vx', '0.02', '--lost', 'X9',
                                                                      '--out', '{tmp}/g'],
                         ['run', '--vx', '0.02', '--params', '{tmp}/missing.yaml', '--out', '{tmp}/g'],
                         ['sweep', '--processes', '0', '--out', '{tmp}/s']),
    'crawler-command-script': (['{tmp}/missing.yaml'],),
    'crawler-demo': (['--terrain', 'type=lava', '--out', '{tmp}/d'], ['--terrain', 'type=step,hieght_m=0.03',
                                                                     '--out', '{tmp}/d']),
    'crawler-bringup': (['--terrain', 'type=lava', '--dry-run'],),
    'crawler-odometry-eval': (['{tmp}/missing.npz', '--out', '{tmp}/e'],),
}


def _cases():
    for name in sorted(SCRIPTS):
        for args in GENERIC + SPECIFIC.get(name, ()):
            yield pytest.param(name, args, id=f'{name} {" ".join(args)}')


def run_script(name, args, tmp_path, timeout=90):
    module, func = SCRIPTS[name].split(':')
    code = f'import sys; sys.argv[0] = {name!r}; from {module} import {func}; sys.exit({func}())'
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    args = [a.replace('{tmp}', str(tmp_path)) for a in args]
    try:
        return subprocess.run([sys.executable, '-c', code, *args], capture_output=True, text=True, env=env,
                              cwd=tmp_path, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{name} {" ".join(args)}: accepted the bad arguments and kept running')


def test_every_console_script_is_probed():
    assert len(SCRIPTS) >= 12, f'pyproject.toml lists only {len(SCRIPTS)} console scripts'


@pytest.mark.parametrize('name, args', list(_cases()))
def test_bad_arguments_exit_2_without_a_traceback(name, args, tmp_path):
    r = run_script(name, args, tmp_path)
    out = r.stdout + r.stderr
    assert 'Traceback' not in out, f'{name} {" ".join(args)}: traceback\n{out[-3000:]}'
    assert r.returncode == 2, f'{name} {" ".join(args)}: exit {r.returncode}, expected 2\n{out[-2000:]}'
    assert r.stderr.strip(), f'{name} {" ".join(args)}: exit 2 without saying why'
