"""The 1 kHz path of the graph: executor choice and its fallback, the spin loop that works with rclpy's
EventsExecutor, the node processes answering every sample under both executors, scheduling priorities (what
bringup sets per mode, never raising), and the emulator's round-trip bookkeeping for answers that arrive after
the next step."""
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from crawler_msgs_py import node_utils

pytestmark = pytest.mark.ros

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_make_executor_kinds_fallback_and_bad_kind(ros_context, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor
    ex = node_utils.make_executor(ros_context, 'single')
    assert isinstance(ex, SingleThreadedExecutor), f'executor=single gave {type(ex).__name__}'
    if node_utils.events_executor_available():
        ev = node_utils.make_executor(ros_context, 'events')
        assert type(ev).__name__ == 'EventsExecutor', f'executor=events gave {type(ev).__name__}'
        ev.shutdown()
    monkeypatch.setattr(node_utils, 'events_executor_available', lambda: False)
    fb = node_utils.make_executor(ros_context, 'events')
    assert isinstance(fb, SingleThreadedExecutor), 'no fallback to the SingleThreadedExecutor without EventsExecutor'
    with pytest.raises(node_utils.ParameterError, match='executor'):
        node_utils.make_executor(ros_context, 'multi')
    for e in (ex, fb):
        e.shutdown()


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_spin_executor_delivers_and_stops_on_shutdown(kind):
    """spin_executor (run_node's loop) runs callbacks with both executors and returns when the context shuts
    down (EventsExecutor.spin() of rclpy 7.1.6 runs none: the reason for the loop)."""
    import rclpy
    from std_msgs.msg import String
    from conftest import unique_domain_id
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    a = rclpy.create_node('perf_pub', context=ctx)
    b = rclpy.create_node('perf_sub', context=ctx)
    got = []
    b.create_subscription(String, 'perf_t', lambda m: got.append(m.data), 50)
    pub = a.create_publisher(String, 'perf_t', 50)
    ex = node_utils.make_executor(ctx, kind)
    ex.add_node(b)
    th = threading.Thread(target=node_utils.spin_executor, args=(ex, ctx), daemon=True)
    th.start()
    try:
        t_end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
            time.sleep(0.02)
        for i in range(20):
            pub.publish(String(data=str(i)))
            time.sleep(0.005)
        while len(got) < 20 and time.monotonic() < t_end:
            time.sleep(0.02)
        assert len(got) == 20, f'{kind}: {len(got)} of 20 messages delivered by spin_executor'
    finally:
        rclpy.shutdown(context=ctx)
        th.join(timeout=3.0)
    assert not th.is_alive(), f'{kind}: spin_executor did not return after the context shut down'
    a.destroy_node()
    b.destroy_node()


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_walking_process_answers_every_sample(ros_context, kind):
    """The walking layer as its own process (run_node, as crawler-bringup starts it) answers each joint_states
    sample with the matching stamp, under either executor."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from crawler_description import default_model
    from crawler_msgs_py.layout import JOINT_NAMES, Topics
    from crawler_msgs_py.ros import QOS_CLOCK_PUB, QOS_COMMAND, QOS_SENSOR_PUB, make_joint_state, s_to_stamp
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()), PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, '-c', 'import sys; from crawler_walking.node import main; '
                             'sys.exit(main() or 0)', '--ros-args', '-p', 'use_sim_time:=true',
                             '-p', f'executor:={kind}'], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    node = rclpy.create_node('perf_driver', context=ros_context)
    answers = []
    node.create_subscription(Float64MultiArray, Topics.JOINT_COMMANDS,
                             lambda m: answers.append(float(m.data[-1])), QOS_COMMAND)
    pub_js = node.create_publisher(JointState, Topics.JOINT_STATES, QOS_SENSOR_PUB)
    pub_clock = node.create_publisher(Clock, Topics.CLOCK, QOS_CLOCK_PUB)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    m = default_model()
    q = m.nominal_joint_angles()
    tau = np.zeros((6, 3))
    tau[:, 1] = -0.15
    try:
        t_end = time.monotonic() + 40.0
        while (pub_js.get_subscription_count() < 1 or node.count_publishers(Topics.JOINT_COMMANDS) < 1) \
                and time.monotonic() < t_end and proc.poll() is None:
            ex.spin_once(timeout_sec=0.05)
        assert proc.poll() is None, f'walking process exited:\n{proc.stdout.read()[-2000:]}'
        sent = []
        for k in range(1, 61):
            t = k * 1e-3
            pub_clock.publish(Clock(clock=s_to_stamp(t)))
            pub_js.publish(make_joint_state(t, q, np.zeros((6, 3)), tau))
            sent.append(t)
            t_wait = time.monotonic() + 10.0    # lockstep: wait for the answer before the next sample (load)
            while len(answers) < k and time.monotonic() < t_wait:
                ex.spin_once(timeout_sec=0.01)
        assert len(answers) == len(sent), (f'executor={kind}: {len(answers)} answers to {len(sent)} samples '
                                           f'(JOINT_NAMES {len(JOINT_NAMES)})')
        assert np.allclose(answers, sent, atol=1e-7), f'executor={kind}: answers_stamp_s do not match the samples'
    finally:
        proc.terminate()
        try:
            out = proc.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
        node.destroy_node()
    assert proc.returncode == 0, f'walking process did not stop cleanly on SIGTERM ({proc.returncode}):\n{out[-2000:]}'
    name = 'EventsExecutor' if kind == 'events' and node_utils.events_executor_available() else \
        'SingleThreadedExecutor'
    assert f'executor {name}' in out, f'the node did not log its executor {name}:\n{out[-2000:]}'


def test_bringup_sets_consumer_priorities_in_realtime_and_paced_only(tmp_path):
    import yaml
    from crawler_bringup import bringup
    for mode, want in (('realtime', {'walking_layer': 'fifo', 'leg_odometry': 'nice'}),
                       ('paced', {'walking_layer': 'nice', 'leg_odometry': 'nice'}),
                       ('lockstep', {}), ('fast', {})):
        specs = {s.name: s for s in bringup.build_specs(mode=mode, overrides_dir=tmp_path / mode)}
        for name in ('walking_layer', 'leg_odometry'):
            argv = specs[name].argv
            got = None
            for i, a in enumerate(argv):          # rcl: the last file setting it wins
                if a == '--params-file':
                    with open(argv[i + 1]) as f:
                        doc = yaml.safe_load(f) or {}
                    for sec in (name, f'/**/{name}'):
                        got = (doc.get(sec) or {}).get('ros__parameters', {}).get('realtime_priority', got)
            assert got == want.get(name), f'{mode}: {name} realtime_priority {got!r}, expected {want.get(name)!r}'


def test_raise_priority_reports_and_never_raises():
    assert node_utils.raise_priority('none') == ('normal priority', None)
    with pytest.raises(node_utils.ParameterError, match='realtime_priority'):
        node_utils.raise_priority('max')
    # in a child process: FIFO on every thread where permitted, else an error returned (not raised)
    code = ('import os; from crawler_msgs_py.node_utils import raise_priority; t, e = raise_priority("fifo", 3); '
            'print(os.sched_getscheduler(0) == os.SCHED_FIFO, e is None, t)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, PYTHONPATH=ROOT))
    assert out.returncode == 0, f'raise_priority raised: {out.stderr[-1500:]}'
    fifo, ok, text = out.stdout.split(' ', 2)
    assert fifo == ok, f'SCHED_FIFO set ({fifo}) must match "no error" ({ok}): {text}'


def test_hw_sim_measures_round_trips_of_answers_after_the_next_step():
    """An answer arriving after the emulator's next step still counts as answered (with its round trip); a
    sample never answered within 16 steps counts as unanswered."""
    from crawler_hw_sim.loop import AnswerTracker, LoopStats
    dt = 1e-3
    stats = LoopStats(dt)
    tr = AnswerTracker(dt, stats)
    pub0 = 10_000_000
    tr.published(0.0, pub0, commander_present=True)
    tr.published(dt, pub0 + 1_000_000, commander_present=True)   # the next step before the answer to the first
    assert tr.newest_answered is False
    tr.answer(0.0, received_ns=pub0 + 1_500_000)
    st = stats.counters
    assert st['answered_samples'] == 1, f'late answer not counted as answered: {st}'
    assert not tr.newest_answered, 'a late answer must not count as the answer to the current sample'
    w = stats.window(2)
    assert w['roundtrip_n'] == 1 and abs(w['roundtrip_ms_max'] - 1.5) < 1e-6, f'round trip != 1.5 ms: {w}'
    assert st['roundtrips_over_1ms'] == 1 and st['roundtrips_over_2ms'] == 0
    tr.answer(0.0, received_ns=pub0 + 1_600_000)    # a duplicate answer: not counted twice
    assert st['answered_samples'] == 1 and stats.window(2)['roundtrip_n'] == 0, f'duplicate answer counted: {st}'
    for k in range(2, 19):                   # the second sample and the next ones never answered
        tr.published(k * dt, pub0 + k * 1_000_000, commander_present=True)
    assert st['unanswered_samples'] >= 1, f'unanswered samples not counted: {st}'
    tr.answer(18 * dt)
    assert tr.newest_answered, 'the answer to the newest sample must count as its answer'


def test_hw_sim_own_loop_serves_fault_topic_and_parameter_services(ros_context):
    """hw_sim's own loop (as in its own process) serves hw_sim/fault and the parameter services by direct takes,
    without an executor spin, and answers them."""
    import rclpy
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from crawler_hw_sim.node import HwSimNode
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_DEFAULT
    hw = HwSimNode(context=ros_context, overrides={'mode': 'fast'})
    hw._own_ex = SingleThreadedExecutor(context=ros_context)   # what spin() sets up when it owns the loop
    hw._own_ex.add_node(hw)
    hw._direct_service = True
    spins = []
    hw._own_ex.spin_once = lambda timeout_sec=None: spins.append(1)   # must not be needed
    helper = rclpy.create_node('perf_helper', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(helper)
    try:
        fault = helper.create_publisher(String, Topics.FAULTS, QOS_DEFAULT)
        cli = helper.create_client(SetParameters, '/hw_sim/set_parameters')
        t_end = time.monotonic() + 20.0
        while (fault.get_subscription_count() < 1 or not cli.service_is_ready()) and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        fault.publish(String(data='lift L3'))
        while not hw.emu.faults.active() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
            hw._service_own_executor()
        assert hw.emu.faults.active(), 'hw_sim/fault not served by the emulator loop'
        req = SetParameters.Request(parameters=[ParameterMsg(
            name='ground_truth_every_n', value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=7))])
        fut = cli.call_async(req)
        while not fut.done() and time.monotonic() < t_end:
            hw._service_own_executor()
            ex.spin_once(timeout_sec=0.01)
        assert fut.done(), 'set_parameters not answered by the emulator loop'
        assert fut.result().results[0].successful, fut.result().results[0].reason
        assert hw.p['ground_truth_every_n'] == 7, f'parameter not applied: {hw.p["ground_truth_every_n"]}'
        assert hw._direct_service and not spins, 'the emulator fell back to the executor spin'
    finally:
        helper.destroy_node()
        hw.close()
        hw.destroy_node()
