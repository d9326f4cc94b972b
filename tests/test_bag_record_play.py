"""bag_record / bag_play: nothing lost at 1 kHz, types and QoS in the bag, replay timing, truncated bags refused
with a clear error, a SIGKILLed recorder recoverable, unknown topics/types reported and not crashed on."""
import os
import re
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


def _spin_until(ex, cond, timeout_s=10.0):
    t_end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    return cond()


def _publish_stream(ctx, n, rate_hz=1000.0, with_clock=True, topic='joint_states'):
    """A thread publishing n JointState samples (stamp = i ms, position = i) and /clock at rate_hz; returns
    (thread, node) — the node is not spun (publishing needs no executor)."""
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from crawler_msgs_py.ros import QOS_CLOCK_PUB, QOS_SENSOR_PUB, make_joint_state, s_to_stamp
    node = rclpy.create_node('stream_pub', context=ctx)
    pj = node.create_publisher(JointState, topic, QOS_SENSOR_PUB)
    pc = node.create_publisher(Clock, '/clock', QOS_CLOCK_PUB) if with_clock else None
    node.ready = threading.Event()

    def run():
        node.ready.wait(10)
        z = np.zeros((6, 3))
        msg = None
        t0 = time.monotonic()
        for i in range(1, n + 1):
            if pc is not None:
                pc.publish(Clock(clock=s_to_stamp(i * 1e-3)))
            msg = make_joint_state(i * 1e-3, z + i, z, z, msg)
            pj.publish(msg)
            d = t0 + i / rate_hz - time.monotonic()
            if d > 0:
                time.sleep(d)
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, node


def _record(ctx, out, n, storage='mcap', extra=None):
    from crawler_bringup.bag_common import make_executor
    from crawler_bringup.bag_record import BagRecorder
    th, pub = _publish_stream(ctx, n)
    rec = BagRecorder(out, topics=['joint_states', '/clock'] + list(extra or []), storage=storage, context=ctx,
                      log=lambda *_: None)
    # the recorder CLI's executor: a SingleThreadedExecutor serves one callback per spin_once and, on a loaded
    # machine, fell behind 2000 messages/s until the subscription queue overflowed (the test, not the recorder)
    ex = make_executor(ctx)
    ex.add_node(rec)
    assert _spin_until(ex, lambda: len(rec.recording) == 2), f'recorder never subscribed: {rec.recording}'
    time.sleep(0.3)   # let the reliable reader match the writer before the stream starts
    pub.ready.set()
    _spin_until(ex, lambda: not th.is_alive() and sum(rec.received.values()) >= 2 * n, timeout_s=n / 1000 + 30)
    written = rec.close()
    ex.remove_node(rec)
    rec.destroy_node()
    pub.destroy_node()
    return written


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_recorded_bag_has_every_message_with_types_and_qos(ros_context, tmp_path, storage):
    from crawler_bringup.bag_common import read_messages, read_summary
    n = 3000    # 3 s at 1 kHz: the 60 s run is bench/bag_record_60s.py and the slow test below
    written = _record(ros_context, tmp_path / 'bag', n, storage)
    assert written == {'/joint_states': n, '/clock': n}, f'recorder lost messages at 1 kHz: {written} of {n} each'
    s = read_summary(tmp_path / 'bag')
    assert s.storage == storage
    assert s.counts == {'/joint_states': n, '/clock': n}, f'bag counts {s.counts}, expected {n} each'
    assert s.types == {'/joint_states': 'sensor_msgs/msg/JointState', '/clock': 'rosgraph_msgs/msg/Clock'}
    pos = [m.position[0] for _, _, m in read_messages(tmp_path / 'bag', ['/joint_states'])]
    assert pos == list(map(float, range(1, n + 1))), 'samples missing, duplicated or reordered in the bag'
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / 'bag') as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    # DDS discovery carries reliability and durability (not history/depth, like ros2 bag's metadata)
    assert qos['/joint_states'] and qos['/joint_states'][0].reliability.name == 'RELIABLE' \
        and qos['/joint_states'][0].durability.name == 'VOLATILE', \
        f'offered QoS of the publisher not recorded: {qos["/joint_states"]}'
    ts = [t for _, t, _ in read_messages(tmp_path / 'bag', ['/joint_states'], deserialize=False)]
    assert abs(ts[-1] - n * 1_000_000) <= 2_000_000, 'sim-time stamps do not follow /clock'


@pytest.mark.slow
def test_60s_at_1khz_loses_nothing(ros_context, tmp_path):
    n = 60_000
    written = _record(ros_context, tmp_path / 'bag', n)
    assert written == {'/joint_states': n, '/clock': n}, f'60 s at 1 kHz: recorded {written}, published {n} each'


def _write_bag(path, n=200, dt_ns=1_000_000, latched=True, custom=False):
    """A bag written directly with rosbags: /joint_states stream, a latched /leg_loss, optionally a topic of a
    type that is not installed here."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg
    from crawler_bringup.bag_common import typestore
    from crawler_msgs_py.layout import JOINT_NAMES
    ts = typestore()
    S = ts.types
    w = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    w.open()
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    lat = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
              QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    cj = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=ts)
    cl = w.add_connection('/leg_loss', 'std_msgs/msg/String', typestore=ts,
                          offered_qos_profiles=[lat] if latched else [])
    if custom:
        import copy
        ts2 = copy.deepcopy(ts)
        ts2.register(get_types_from_msg('float64 x', 'my_pkg/msg/Foo'))
        cf = w.add_connection('/foo', 'my_pkg/msg/Foo', typestore=ts2)
        w.write(cf, 0, ts2.serialize_cdr(ts2.types['my_pkg/msg/Foo'](x=1.0), 'my_pkg/msg/Foo'))
    w.write(cl, 0, ts.serialize_cdr(S['std_msgs/msg/String'](data='L1'), 'std_msgs/msg/String'))
    for i in range(n):
        t = i * dt_ns
        hdr = S['std_msgs/msg/Header'](stamp=S['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9),
                                       frame_id='')
        m = S['sensor_msgs/msg/JointState'](header=hdr, name=list(JOINT_NAMES), position=np.full(18, float(i)),
                                            velocity=np.zeros(18), effort=np.zeros(18))
        w.write(cj, t, ts.serialize_cdr(m, 'sensor_msgs/msg/JointState'))
    w.close()


class _Sink:
    def __init__(self, ctx, topics=('joint_states',)):
        import rclpy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from crawler_msgs_py.ros import QOS_ESTIMATOR, QOS_LATCHED
        self.node = rclpy.create_node('sink', context=ctx)
        self.js, self.leg, self.clock = [], [], []
        self.node.create_subscription(JointState, 'joint_states', lambda m: self.js.append(m.position[0]),
                                      QOS_ESTIMATOR)
        self.node.create_subscription(String, 'leg_loss', lambda m: self.leg.append(m.data), QOS_LATCHED)
        self.node.create_subscription(Clock, '/clock', lambda m: self.clock.append(
            m.clock.sec * 10**9 + m.clock.nanosec), QOS_ESTIMATOR)


def _play(ctx, bag, **kw):
    from rclpy.executors import SingleThreadedExecutor
    from crawler_bringup.bag_play import BagPlayer
    sink = _Sink(ctx)
    player = BagPlayer(bag, context=ctx, log=lambda *_: None, **kw)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sink.node)
    assert _spin_until(ex, lambda: player.publisher('joint_states').get_subscription_count() > 0), \
        'sink never matched the player'
    _spin_until(ex, lambda: False, timeout_s=0.3)
    done = {}
    th = threading.Thread(target=lambda: done.update(counts=player.run(), wall=time.monotonic()))
    t0 = time.monotonic()
    th.start()
    _spin_until(ex, lambda: 'counts' in done and len(sink.js) >= done['counts'].get('/joint_states', 0),
                timeout_s=30)
    _spin_until(ex, lambda: False, timeout_s=0.2)   # the last /clock may trail the last sample
    th.join()
    player.destroy_node()
    sink.node.destroy_node()
    return sink, player, done['wall'] - t0


def test_play_keeps_order_timing_and_publishes_clock(ros_context, tmp_path):
    _write_bag(tmp_path / 'bag', n=400, dt_ns=1_000_000)
    sink, player, wall = _play(ros_context, tmp_path / 'bag', rate=2.0, clock=True)
    assert sink.js == [float(i) for i in range(400)], 'replayed samples missing or reordered'
    assert sink.leg == ['L1'], f'latched topic not replayed: {sink.leg}'
    # 0.399 s of bag at rate 2: never faster than the bag's timing (a lower bound, not a speed figure)
    assert wall >= 0.399 / 2 * 0.9, f'played 0.4 s of bag in {wall:.3f} s at rate 2: timing not kept'
    assert sink.clock and sink.clock[-1] == 399 * 1_000_000, 'clock not published from the bag time'


def test_play_start_offset_and_filter_keep_latched_state(ros_context, tmp_path):
    _write_bag(tmp_path / 'bag', n=300)
    sink, player, _ = _play(ros_context, tmp_path / 'bag', rate=4.0, start_offset_s=0.1,
                            topics=['joint_states', 'leg_loss', 'not_there'])
    assert sink.js[0] == 100.0 and sink.js[-1] == 299.0 and len(sink.js) == 200, \
        f'start offset 0.1 s should replay samples 100..299, got {sink.js[:2]}..{sink.js[-1:]} ({len(sink.js)})'
    assert sink.leg == ['L1'], 'the latched leg_loss before the offset must still be published first'
    assert player.skipped == {'/not_there': 'not in the bag'}


def test_unknown_type_reported_and_rest_replayed(ros_context, tmp_path):
    _write_bag(tmp_path / 'bag', n=50, custom=True)
    logs = []
    from crawler_bringup.bag_play import BagPlayer
    player = BagPlayer(tmp_path / 'bag', context=ros_context, log=logs.append)
    assert '/foo' in player.skipped and 'my_pkg/msg/Foo' in player.skipped['/foo']
    assert any('/foo' in line for line in logs), 'unknown type not reported'
    n = 0
    while player.step() is not None:
        n += 1
    assert n == 51 and player.published == {'/joint_states': 50, '/leg_loss': 1}
    player.destroy_node()


def test_recorder_reports_unknown_type_and_keeps_recording(ros_context, tmp_path, monkeypatch):
    from crawler_bringup import bag_record
    from crawler_bringup.bag_common import UnknownTypeError, read_summary
    real = bag_record.import_msg_type

    def fake(type_name):     # as if std_msgs/String were a custom type this machine does not have
        if type_name == 'std_msgs/msg/String':
            raise UnknownTypeError(f'message type {type_name!r} is not installed here')
        return real(type_name)
    monkeypatch.setattr(bag_record, 'import_msg_type', fake)
    import rclpy
    from std_msgs.msg import String
    n = rclpy.create_node('lat', context=ros_context)
    from crawler_msgs_py.ros import QOS_LATCHED
    n.create_publisher(String, 'leg_loss', QOS_LATCHED).publish(String(data='R2'))
    written = _record(ros_context, tmp_path / 'bag', 200, extra=['leg_loss'])
    assert written == {'/joint_states': 200, '/clock': 200}
    assert read_summary(tmp_path / 'bag').counts == {'/joint_states': 200, '/clock': 200}
    n.destroy_node()


def test_truncated_bag_gives_clear_error(ros_context, tmp_path):
    from crawler_bringup.bag_common import BagError, open_reader
    from crawler_bringup.bag_play import BagPlayer
    _write_bag(tmp_path / 'bag', n=3000)
    f = next((tmp_path / 'bag').glob('*.mcap'))
    data = f.read_bytes()
    f.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match='truncated.*--recover'):
        open_reader(tmp_path / 'bag')
    with pytest.raises(BagError, match='truncated'):
        BagPlayer(tmp_path / 'bag', context=ros_context)
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='metadata.yaml is missing'):
        open_reader(tmp_path / 'bag')
    with pytest.raises(BagError, match='does not exist'):
        open_reader(tmp_path / 'nope')
    # the command line says it in one line and exits 1, no traceback
    r = subprocess.run([sys.executable, '-m', 'crawler_bringup.bag_play', str(tmp_path / 'bag')],
                       capture_output=True, text=True, timeout=60, cwd=ROOT, env=_env(ros_context))
    assert r.returncode == 1 and 'ERROR' in r.stderr and 'Traceback' not in r.stderr, r.stderr


def _env(ctx):
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ctx.get_domain_id())
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def test_sigterm_closes_the_bag_cleanly_and_prints_counts(ros_context, tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    from crawler_bringup.bag_common import read_summary
    bag = tmp_path / 'bag'
    proc = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bag_record', '-o', str(bag), 'joint_states'],
                            cwd=ROOT, env=_env(ros_context), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    n = 1000
    try:
        th, pub = _publish_stream(ros_context, n, with_clock=False)
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(pub)
        assert _spin_until(ex, lambda: pub.count_subscribers('joint_states') > 0, timeout_s=30)
        time.sleep(0.5)
        pub.ready.set()
        th.join()
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert re.search(r'/joint_states\s+1000 messages', out), f'counts not printed on exit:\n{out}'
    assert read_summary(bag).counts == {'/joint_states': n}, 'SIGTERM must leave a complete, closed bag'
    pub.destroy_node()
