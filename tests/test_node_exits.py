"""Clean exits as a user stops the graph: every node (hw_sim in every mode, walking_layer, leg_odometry) and
crawler-bringup get SIGINT or SIGTERM while running and exit 0 with no traceback, no FATAL line, no RCLError, and
hw_sim leaves no temporary directory behind. ``--dry-run`` leaves nothing either."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BAD = re.compile(r'Traceback|FATAL|RCLError|context is invalid|Exception in')


def _env(ros_context, tmp_path):
    return dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()), TMPDIR=str(tmp_path),
                PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''), PYTHONUNBUFFERED='1')


def _start(spec, env, log):
    return subprocess.Popen(spec.argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)


def _wait_for(paths, text, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if all(text in p.read_text(errors='replace') for p in paths):
            return True
        time.sleep(0.2)
    return False


def _leftovers(tmp_path):
    return sorted(p.name for p in tmp_path.glob('crawler_*'))


@pytest.mark.ros
@pytest.mark.parametrize('mode,sig', [('paced', signal.SIGINT), ('realtime', signal.SIGTERM),
                                      pytest.param('lockstep', signal.SIGTERM, marks=pytest.mark.slow),
                                      pytest.param('fast', signal.SIGINT, marks=pytest.mark.slow)])
def test_every_node_exits_0_without_traceback(ros_context, tmp_path, mode, sig):
    from crawler_bringup.bringup import build_specs
    odir = tmp_path / 'overrides'
    tmp = tmp_path / 'tmp'
    tmp.mkdir()
    env = _env(ros_context, tmp)
    specs = build_specs(mode, overrides_dir=odir)
    procs, logs = {}, {}
    try:
        for s in specs:
            logs[s.name] = tmp_path / f'{s.name}.log'
            procs[s.name] = _start(s, env, open(logs[s.name], 'w'))
        assert _wait_for(list(logs.values()), 'ready', 120), 'not every node came up:\n' + '\n'.join(
            f'--- {n}\n{p.read_text()[-1500:]}' for n, p in logs.items())
        time.sleep(2.0)         # running: samples and commands flowing
        for p in procs.values():
            p.send_signal(sig)
        codes = {n: p.wait(timeout=30) for n, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    text = {n: p.read_text(errors='replace') for n, p in logs.items()}
    for n, code in codes.items():
        assert code == 0, f'{n} ({mode}) exited {code} on {signal.Signals(sig).name}:\n{text[n][-2500:]}'
        bad = BAD.search(text[n])
        assert bad is None, f'{n} ({mode}) printed {bad.group(0)!r} on {signal.Signals(sig).name}:\n{text[n][-2500:]}'
    assert _leftovers(tmp) == [], f'temporary files left behind: {_leftovers(tmp)}'


@pytest.mark.ros
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_bringup_exits_0_and_leaves_no_temp_files(ros_context, tmp_path, sig):
    env = _env(ros_context, tmp_path)
    log = tmp_path / 'bringup.log'
    p = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bringup', '--mode', 'lockstep'], cwd=ROOT, env=env,
                         stdout=open(log, 'w'), stderr=subprocess.STDOUT)
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and log.read_text().count(' ready') < 3 and p.poll() is None:
            time.sleep(0.2)
        time.sleep(1.0)
        p.send_signal(sig)
        code = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    text = log.read_text(errors='replace')
    assert code == 0, f'bringup exited {code} on {signal.Signals(sig).name}:\n{text[-3000:]}'
    assert 'hw_sim (0), walking_layer (0), leg_odometry (0)' in text, f'a node did not exit 0:\n{text[-3000:]}'
    bad = BAD.search(text)
    assert bad is None, f'bringup output has {bad.group(0)!r}:\n{text[-3000:]}'
    assert [f for f in _leftovers(tmp_path)] == [], f'temporary files left: {_leftovers(tmp_path)}'


def test_dry_run_leaves_no_temp_files(tmp_path):
    env = dict(os.environ, TMPDIR=str(tmp_path), PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    out = subprocess.run([sys.executable, '-m', 'crawler_bringup.bringup', '--dry-run', '--mode', 'realtime',
                          '--terrain', 'step', '--record', str(tmp_path / 'bag')], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith('bag_record') and "after bag_record: '[bag_record] ready'" in out.stdout, \
        f'the recorder must start first and the nodes once it is ready:\n{out.stdout}'
    assert _leftovers(tmp_path) == [], f'--dry-run left {_leftovers(tmp_path)}'
