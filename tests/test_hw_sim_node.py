"""hw_sim node in-process (lockstep): joint_states contract, clock, ground truth, rejected commands and the hold
in diagnostics; parameter errors; the executable runs and exits by itself."""
import os
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def _nominal_payload(stamp):
    from crawler_description import default_model
    from crawler_hw_sim.emulator import make_command
    m = default_model()
    return make_command(m, m.nominal_joint_angles(), answers_stamp_s=stamp).to_array()


def test_node_lockstep_contract_reject_and_hold(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from crawler_hw_sim.node import HwSimNode
    from crawler_msgs_py.layout import JOINT_NAMES, Topics
    from crawler_msgs_py.ros import (QOS_COMMAND, QOS_DEFAULT, QOS_ESTIMATOR, decode_joint_state,
                                     diagnostics_to_dict, stamp_to_s)

    ctx = ros_context
    sim = HwSimNode(context=ctx, overrides={'mode': 'lockstep', 'lockstep_timeout_s': 0.01,
                                            'diagnostics_period_s': 0.05})
    helper = rclpy_node(ctx)
    got = {'js': [], 'clock': [], 'gt': [], 'diag': []}
    answer_until = 0.3
    pub = helper.create_publisher(Float64MultiArray, Topics.JOINT_COMMANDS, QOS_COMMAND)
    fault_pub = helper.create_publisher(String, Topics.FAULTS, QOS_DEFAULT)

    def on_js(msg):
        got['js'].append(msg)
        t = stamp_to_s(msg.header.stamp)
        if abs(t - 0.05) < 1e-6:
            fault_pub.publish(String(data='lift L3'))
            fault_pub.publish(String(data='fly L1'))      # malformed: rejected and counted
        if t < answer_until:
            if abs(t - 0.1) < 1e-6:     # one malformed command (NaN stiffness) in the middle of the stream
                bad = _nominal_payload(t)
                bad[2] = float('nan')
                pub.publish(Float64MultiArray(data=bad.tolist()))
            pub.publish(Float64MultiArray(data=_nominal_payload(t).tolist()))

    helper.create_subscription(JointState, Topics.JOINT_STATES, on_js, QOS_ESTIMATOR)
    helper.create_subscription(Clock, Topics.CLOCK, lambda m: got['clock'].append(stamp_to_s(m.clock)),
                               QOS_ESTIMATOR)
    helper.create_subscription(Odometry, Topics.GROUND_TRUTH, lambda m: got['gt'].append(m), QOS_ESTIMATOR)
    helper.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS,
                               lambda m: got['diag'].append((stamp_to_s(m.header.stamp), diagnostics_to_dict(m))),
                               QOS_DEFAULT)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(helper)
    try:
        sim.spin(executor=ex, until=lambda: sim.emu.time_s >= 0.42)
        for _ in range(50):        # drain what is still in flight
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown(timeout_sec=0)
        sim.close()
        sim.destroy_node()
        helper.destroy_node()

    assert len(got['js']) > 400, f'only {len(got["js"])} joint_states for 0.42 s sim'
    s = decode_joint_state(got['js'][-1])
    assert list(got['js'][-1].name) == list(JOINT_NAMES)
    for name in ('position', 'velocity', 'effort'):
        assert np.isfinite(getattr(s, name)).all(), f'joint_states.{name} not finite'
    stamps = [stamp_to_s(m.header.stamp) for m in got['js']]
    assert np.all(np.diff(stamps) > 0), 'joint_states stamps must increase'
    assert np.allclose(np.diff(stamps), 0.001, atol=1e-6), 'lockstep must deliver every 1 ms sample'
    assert got['clock'] and got['clock'][-1] >= 0.4 and got['clock'][-1] > got['clock'][0], \
        f'clock did not advance: {got["clock"][:1]}..{got["clock"][-1:]}'
    z = got['gt'][-1].pose.pose.position.z
    assert 0.06 < z < 0.11, f'ground-truth hip height {z * 1000:.1f} mm'
    assert got['gt'][-1].header.frame_id == 'world' and got['gt'][-1].child_frame_id == 'base_link'

    assert got['diag'], 'no diagnostics received'
    cmd_during = [d['hw_sim: commands'] for t, d in got['diag'] if 0.15 <= t <= 0.3]
    assert cmd_during and all(c['state'] == 'ok' for c in cmd_during), f'stream should be ok: {cmd_during}'
    assert int(cmd_during[-1]['rejected_commands']) >= 1, f'rejected command not counted: {cmd_during[-1]}'
    assert 'stiffness' in cmd_during[-1]['last_rejection'] or 'non-finite' in cmd_during[-1]['last_rejection']
    last = got['diag'][-1][1]
    assert int(cmd_during[-1]['late_commands']) <= 15, \
        f'lockstep waits for each answer: {cmd_during[-1]["late_commands"]} late of ~300 while answering'
    assert last['hw_sim: commands']['state'] == 'hold', f'stale stream not reported as hold: {last}'
    assert last['hw_sim: commands']['level'] == 1
    assert int(last['hw_sim: commands']['hold_events']) == 1
    assert int(last['hw_sim: loop']['late_commands']) > 0, 'missing answers in lockstep must count as late'
    assert 'lift L3_j1' in last['hw_sim: faults']['message'], f'fault topic not applied: {last["hw_sim: faults"]}'
    assert int(last['hw_sim: faults']['rejected_faults']) == 1
    for key in ('rate_hz', 'period_p50_ms', 'period_p99_ms', 'period_max_ms', 'overruns'):
        assert key in last['hw_sim: loop'], f'diagnostics lack {key}'


def rclpy_node(ctx):
    from rclpy.node import Node
    return Node('hw_sim_test_helper', context=ctx)


def test_node_rejects_bad_parameter(ros_context):
    from crawler_hw_sim.node import HwSimNode
    from crawler_msgs_py.node_utils import ParameterError
    with pytest.raises(ParameterError, match='mode'):
        HwSimNode(context=ros_context, overrides={'mode': 'warp'})
    with pytest.raises(ParameterError, match='command_timeout_s'):
        HwSimNode(context=ros_context, overrides={'command_timeout_s': 100.0})


def test_node_runtime_parameter_changes(ros_context):
    from rclpy.parameter import Parameter
    from crawler_hw_sim.node import HwSimNode
    node = HwSimNode(context=ros_context, overrides={'mode': 'fast'})
    try:
        r = node.set_parameters([Parameter('torque_noise_std_nm', value=5.0)])[0]
        assert not r.successful and 'torque_noise_std_nm' in r.reason, 'out-of-range value must be refused'
        r = node.set_parameters([Parameter('torque_noise_std_nm', value=0.02)])[0]
        assert r.successful and node.emu.params['torque_noise_std_nm'] == 0.02, 'change must reach the core'
        r = node.set_parameters([Parameter('mode', value='lockstep')])[0]
        assert not r.successful, 'mode is read-only'
    finally:
        node.close()
        node.destroy_node()


def test_executable_runs_fast_and_exits(tmp_path):
    from conftest import unique_domain_id
    env = dict(os.environ, ROS_DOMAIN_ID=str(unique_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    r = subprocess.run([sys.executable, '-m', 'crawler_hw_sim.node', '--ros-args', '-p', 'mode:=fast',
                        '-p', 'duration_s:=0.3'], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f'hw_sim exited {r.returncode}: {r.stderr[-2000:]}'
    assert 'hw_sim ready' in r.stderr + r.stdout
    r = subprocess.run([sys.executable, '-m', 'crawler_hw_sim.node', '--ros-args', '-p', 'mode:=warp'],
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "'mode'" in r.stderr, f'bad parameter must exit 2 naming it: {r.stderr}'


def test_robot_description_use_sim_time_and_second_emulator(ros_context):
    """hw_sim latches robot_description (the URDF) for late joiners; refuses use_sim_time at run time (it is the
    clock); and a second publisher of /clock on the domain stops it with exit code 2 and an error."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from crawler_hw_sim.node import EXIT_SECOND_EMULATOR, HwSimNode
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_CLOCK_PUB, QOS_LATCHED
    sim = HwSimNode(context=ros_context, overrides={'mode': 'fast'})
    helper = rclpy_node(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(helper)
    try:
        got = []
        helper.create_subscription(String, Topics.ROBOT_DESCRIPTION, lambda m: got.append(m.data), QOS_LATCHED)
        t_end = time.monotonic() + 20
        while not got and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        assert got and got[0].lstrip().startswith('<') and '<robot' in got[0], 'no latched URDF on robot_description'
        res = sim.set_parameters([Parameter('use_sim_time', value=True)])[0]
        assert not res.successful and 'clock' in res.reason, 'use_sim_time=true must be refused on hw_sim'
        assert sim.get_parameter('use_sim_time').value is False
        other = helper.create_publisher(Clock, Topics.CLOCK, QOS_CLOCK_PUB)   # a second emulator's clock
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end and not sim.other_emulators():
            ex.spin_once(timeout_sec=0.05)
        assert sim.other_emulators(), 'the second /clock publisher was not seen'
        code = sim.spin(until=lambda: sim.emu.time_s > 5.0)
        assert code == EXIT_SECOND_EMULATOR, f'hw_sim ran on beside another emulator (exit code {code})'
        assert sim.emu.time_s < 1.5, f'hw_sim kept stepping for {sim.emu.time_s:.2f} s sim beside another clock'
        helper.destroy_publisher(other)
    finally:
        ex.shutdown(timeout_sec=0)
        sim.close()
        sim.destroy_node()
        helper.destroy_node()


def test_default_mode_is_paced_everywhere():
    """paced is the default of the node, params/hw_sim.yaml, crawler-bringup and the composition."""
    import inspect

    from crawler_bringup import bringup, composition
    from crawler_description.paths import load_ros_params, param_file
    from crawler_hw_sim import config
    assert config.DEFAULTS['mode'] == 'paced'
    assert load_ros_params(param_file('hw_sim.yaml'), 'hw_sim')['mode'] == 'paced'
    assert bringup.effective_mode(None) == 'paced'
    assert inspect.signature(composition.ComposedGraph).parameters['mode'].default == 'paced'


def test_start_after_subscribers_holds_the_first_sample_for_a_late_reader(ros_context):
    """A recorder that subscribes late (start_after_subscribers names it) still gets the run from its first
    sample: hw_sim publishes nothing until that node reads joint_states."""
    import threading
    import time

    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from crawler_hw_sim.node import HwSimNode
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_ESTIMATOR, stamp_to_s

    sim = HwSimNode(context=ros_context, overrides={'mode': 'fast', 'duration_s': 0.05,
                                                    'start_after_subscribers': 'late_reader'})
    assert sim.start_subscribers_missing() == ['late_reader'], 'nobody reads joint_states yet'
    runner = threading.Thread(target=sim.spin, daemon=True)
    runner.start()
    time.sleep(1.0)
    assert sim.emu.stats['steps'] == 0, 'hw_sim stepped before the named reader subscribed'
    from rclpy.node import Node
    reader = Node('late_reader', context=ros_context)
    stamps = []
    reader.create_subscription(JointState, Topics.JOINT_STATES, lambda m: stamps.append(stamp_to_s(m.header.stamp)),
                               QOS_ESTIMATOR)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(reader)
    try:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and (runner.is_alive() or len(stamps) < 50):
            ex.spin_once(timeout_sec=0.05)
            if not runner.is_alive() and len(stamps) >= 50:
                break
        assert stamps, 'the late reader got no joint_states'
        assert stamps[0] == 0.0, f'the late reader missed the first samples: it starts at {stamps[0]:.3f} s'
    finally:
        sim.request_stop()
        runner.join(10)
        ex.shutdown(timeout_sec=0)
        reader.destroy_node()
        sim.close()
        sim.destroy_node()
