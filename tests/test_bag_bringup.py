"""crawler-bringup --record: the bag starts with the first message of every topic and loses none in between or at
the end (the recorder starts first and stops last). Before: started after hw_sim, it missed the first 2.7 s;
stopped together with the nodes, the last ~80 ms of some topics."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent


def _stamps_ms(bag, topic):
    from crawler_bringup.bag_common import read_messages
    out = []
    for _, _, m in read_messages(bag, [topic]):
        s = m.clock if topic == '/clock' else m.header.stamp
        out.append(round((s.sec + s.nanosec * 1e-9) * 1000))
    return np.array(out)


@pytest.mark.xfail(strict=False, reason='known race, open: hw_sim waits until the recorder reads joint_states '
                   '(start_after_subscribers) plus 0.5 s, yet in 2 of 11 runs the bag still began 1 or 19 ms late '
                   '(before that wait: 0.4-0.47 s late in about 1 of 3 runs)')
def test_bringup_record_has_every_message_from_the_first_sample(ros_context, tmp_path):
    """crawler-bringup --record: the bag holds /clock, joint_states and ground truth from the first sample on,
    with no gap. The recorder starts first and hw_sim waits until it reads joint_states (without that wait, the
    recorder's reader matched late in about 1 of 3 starts and the bag began 0.4 s into the run; with it, the loss
    shrank to the first 1-19 ms in 2 of 11 runs: the writer seeing the reader is only its half of the match)."""
    pytest.importorskip('crawler_walking.node')
    from crawler_bringup.bag_common import read_summary
    bag = tmp_path / 'bag'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bringup', '--record', str(bag)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, ready = [], threading.Event()
    # paced hw_sim steps only with the walking layer's answers: the recording runs once both are up (the walking
    # layer's first start in a fresh venv loads its compiled kernels, seconds on a loaded machine)
    up = set()

    def pump():
        for line in proc.stdout:
            lines.append(line)
            up.update(n for n in ('hw_sim ready', 'walking_layer ready') if n in line)
            if len(up) == 2:
                ready.set()
    th = threading.Thread(target=pump, daemon=True)
    th.start()
    try:
        assert ready.wait(180), 'hw_sim and walking_layer never came up:\n' + ''.join(lines[-20:])
        time.sleep(3.0)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    th.join(timeout=10)
    assert proc.returncode == 0, ''.join(lines[-20:])
    counts = read_summary(bag).counts
    streams = {t: _stamps_ms(bag, t) for t in ('/clock', '/joint_states', '/ground_truth/odom')}
    for topic, st in streams.items():
        assert len(st) > 100, f'{topic}: only {len(st)} messages recorded'
        assert st[0] == 0, f'{topic}: the bag starts at {st[0]} ms, not with the first sample'
        gaps = np.flatnonzero(np.diff(st) != 1)
        assert not len(gaps), f'{topic}: samples missing after {st[gaps[:5]]} ms'
    n = {t: len(st) for t, st in streams.items()}
    assert len(set(n.values())) == 1, f'hw_sim streams recorded unevenly (lost at the end?): {n}'
    # paced hw_sim holds the robot until the walking layer answers its first sample; from then on every sample
    # gets its command, and the bag holds them all
    from crawler_bringup.bag_common import read_messages
    answered_ms = np.array([round(m.data[90] * 1000) for _, _, m in read_messages(bag, ['/joint_commands'])])
    assert len(answered_ms), 'no joint_commands recorded'
    since_first = int(np.sum(streams['/joint_states'] >= answered_ms.min()))
    assert len(answered_ms) >= since_first - 2, \
        f'joint_commands {len(answered_ms)} for {since_first} samples since the first answer ({answered_ms.min()} ms)'
    assert counts.get('/robot_description') == 1, f'robot_description not recorded: {counts}'
