"""What a SIGKILL of the recorder can lose: at most the messages of the last flush period (FLUSH_PERIOD_S =
0.1 s), for MCAP as for sqlite3, also on a loaded machine; ``--recover`` reads every complete chunk with rosbags'
own MCAP scanner and is idempotent."""
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _joint_state_cdr(ts, i):
    from crawler_msgs_py.layout import JOINT_NAMES
    S = ts.types
    t = i * 1_000_000
    hdr = S['std_msgs/msg/Header'](stamp=S['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9),
                                   frame_id='')
    m = S['sensor_msgs/msg/JointState'](header=hdr, name=list(JOINT_NAMES), position=np.full(18, float(i)),
                                        velocity=np.zeros(18), effort=np.zeros(18))
    return ts.serialize_cdr(m, 'sensor_msgs/msg/JointState')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_make_durable_puts_every_written_message_on_disk(tmp_path, storage):
    """ROS-free: what the writer holds after make_durable is readable from a copy of the unclosed file, at every
    cut inside the next (unfinished) chunk. Fails loudly if rosbags changes the storage internals used."""
    import shutil
    from rosbags.rosbag2 import StoragePlugin, Writer
    from crawler_bringup.bag_common import make_durable, read_messages, recover_bag, typestore
    ts = typestore()
    w = Writer(tmp_path / 'bag', version=8,
               storage_plugin=StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3)
    w.open()
    c = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=ts)
    for i in range(1, 301):
        w.write(c, i * 1_000_000, _joint_state_cdr(ts, i))
    make_durable(w)          # 300 messages, far below the 1 MiB at which rosbags would write a chunk itself
    snap = tmp_path / 'killed'
    shutil.copytree(tmp_path / 'bag', snap)     # the file as a SIGKILL at this instant leaves it
    for i in range(301, 351):
        w.write(c, i * 1_000_000, _joint_state_cdr(ts, i))
    w.close()
    res = recover_bag(snap)
    assert res.counts == {'/joint_states': 300}, f'durable messages lost by the recovery: {res.counts} of 300'
    pos = [m.position[0] for _, _, m in read_messages(res.output)]
    assert pos == [float(i) for i in range(1, 301)], 'recovered messages are not the written prefix'
    if storage == 'mcap':
        # a cut anywhere after the durable part (the next chunk half written) keeps the durable part
        f = next(snap.glob('*.mcap'))
        full = next((tmp_path / 'bag').glob('*.mcap')).read_bytes()
        durable = f.stat().st_size
        for cut in (durable + 1, durable + 9, durable + (len(full) - durable) // 2):
            f.write_bytes(full[:cut])
            res = recover_bag(snap)
            assert res.counts == {'/joint_states': 300} and res.replaced, \
                f'cut at byte {cut}: recovered {res.counts}, expected the 300 durable messages'


def test_recover_is_idempotent_and_leaves_complete_bags_alone(tmp_path):
    """--recover twice: the second run replaces the first recovery (exit 0, no traceback); a closed bag is
    complete and left alone; an unrelated output directory is never overwritten."""
    import os
    import shutil
    from rosbags.rosbag2 import StoragePlugin, Writer
    from crawler_bringup.bag_common import make_durable, read_summary, typestore
    ts = typestore()
    w = Writer(tmp_path / 'bag', version=8, storage_plugin=StoragePlugin.MCAP)
    w.open()
    c = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=ts)
    for i in range(1, 101):
        w.write(c, i * 1_000_000, _joint_state_cdr(ts, i))
    make_durable(w)
    shutil.copytree(tmp_path / 'bag', tmp_path / 'killed')
    w.close()
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def recover(*args):
        return subprocess.run([sys.executable, '-m', 'crawler_bringup.bag_record', '--recover', *args],
                              capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    runs = [recover(str(tmp_path / 'killed')) for _ in range(2)]
    for k, r in enumerate(runs):
        assert r.returncode == 0 and 'Traceback' not in r.stderr, f'--recover run {k + 1}: {r.stderr}'
    assert 'replacing an earlier recovery' in runs[1].stdout, runs[1].stdout
    assert read_summary(tmp_path / 'killed_recovered').counts == {'/joint_states': 100}
    assert not list(tmp_path.glob('.*partial')), 'staging directory left behind'
    r = recover(str(tmp_path / 'bag'))
    assert r.returncode == 0 and 'nothing to recover' in r.stdout, r.stdout + r.stderr
    assert not (tmp_path / 'bag_recovered').exists(), 'a complete bag must not be rewritten'
    (tmp_path / 'other').mkdir()
    r = recover(str(tmp_path / 'killed'), '-o', str(tmp_path / 'other'))
    assert r.returncode == 1 and 'not a recovery' in r.stderr and 'Traceback' not in r.stderr, r.stderr


@contextmanager
def _cpu_hogs(n=2):
    """n busy-looping processes (one per core of the 2-core machine): the recorder competes for the CPU."""
    procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


@pytest.mark.ros
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_under_load_loses_nothing_the_recorder_made_durable(ros_context, tmp_path, storage):
    """A 1 kHz JointState + /clock stream recorded by the CLI with two CPU hogs running, SIGKILLed mid-stream:
    the recovered bag is a gap-free prefix holding at least every message the recorder reported durable (it
    reports after each flush, every FLUSH_PERIOD_S = 0.1 s), and that is most of the stream. Before, MCAP
    chunks were written at 1 MiB only: 1368 of 2500 samples kept after the recorder had been idle for 0.3 s,
    none when a slowed graph was killed within the first chunk."""
    import threading
    from rclpy.executors import SingleThreadedExecutor
    from crawler_bringup.bag_common import read_messages, read_summary, recover_bag
    from crawler_bringup.bag_record import STATUS_TEXT
    from test_bag_record_play import _env, _publish_stream, _spin_until
    n = 6000
    bag = tmp_path / 'bag'
    durable, lines = [], []
    with _cpu_hogs():
        proc = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bag_record', '-o', str(bag), '-s', storage,
                                 '--status-period', '0.1', 'joint_states', '/clock'], cwd=ROOT,
                                env=_env(ros_context), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def read_status():
            for line in proc.stdout:
                lines.append(line)
                if line.startswith(STATUS_TEXT):
                    durable.append(int(line.split(',')[1].split()[0]))
        reader = threading.Thread(target=read_status, daemon=True)
        reader.start()
        try:
            th, pub = _publish_stream(ros_context, n)
            ex = SingleThreadedExecutor(context=ros_context)
            ex.add_node(pub)
            streams = [q for q in pub.publishers if q.topic_name in ('/joint_states', '/clock')]
            # matched, not only seen in the graph: under load matching can take seconds
            assert _spin_until(ex, lambda: all(q.get_subscription_count() > 0 for q in streams),
                               timeout_s=60), 'recorder process never subscribed'
            pub.ready.set()
            # under load the recorder's side of DDS discovery may take seconds more: kill 0.5 s after the
            # recorder reported its first durable messages, mid-stream
            while th.is_alive() and not (durable and durable[-1] > 0):
                th.join(timeout=0.05)
            th.join(timeout=0.5)
            assert th.is_alive(), f'{storage}: the stream ended before the kill; durable reports {durable[-5:]}'
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
        reader.join(timeout=10)
        th.join()
    ex.remove_node(pub)
    pub.destroy_node()
    res = recover_bag(bag)
    counts = read_summary(res.output).counts
    pos = [m.position[0] for _, _, m in read_messages(res.output, ['/joint_states'])]
    assert durable and durable[-1] > 0, f"{storage}: the recorder never reported a durable message: {lines[-8:]}"
    assert sum(counts.values()) >= durable[-1], \
        f'{storage}: recovered {counts}, the recorder had reported {durable[-1]} messages durable'
    # gap-free from the first sample the recorder got (the first ones can be lost to DDS matching under load)
    assert pos and pos == [pos[0] + i for i in range(len(pos))], \
        f'{storage}: recovered samples have gaps: {len(pos)} from {pos[:1]} to {pos[-1:]}'
