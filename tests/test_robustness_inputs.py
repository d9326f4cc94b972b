"""Bad input on every subscribed topic of the three nodes: wrong lengths, NaN/inf, absurd magnitudes,
unknown legs, wrong joint names, empty messages, a 10 kHz burst. Every node stays up, rejects, counts and reports
the rejection in its diagnostics, and the robot keeps a safe state (the last valid command stays in force, the
published commands stay valid, the odometry stays finite).

The callbacks are fed directly (deterministic, fast); the burst goes through DDS.
"""
import math
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros

from crawler_msgs_py.layout import COMMAND_LENGTH, JOINT_NAMES  # noqa: E402


class _Sink:
    """Stands in for a publisher: keeps what the node publishes."""

    def __init__(self):
        self.msgs = []

    def publish(self, msg):
        self.msgs.append(msg)


def _js(stamp_s, position, velocity, effort, names=JOINT_NAMES):
    from sensor_msgs.msg import JointState
    from crawler_msgs_py.ros import s_to_stamp
    m = JointState()
    m.header.stamp = s_to_stamp(stamp_s)
    m.name = list(names)
    m.position, m.velocity, m.effort = (list(map(float, np.ravel(a))) for a in (position, velocity, effort))
    return m


@pytest.fixture(scope='module')
def samples():
    """A few real emulator samples of the standing robot (stamps 0, 1, 2... ms)."""
    from crawler_hw_sim.emulator import Emulator, make_command
    with Emulator() as emu:
        s = emu.reset()
        out = [s]
        cmd = make_command(emu.model, emu.model.nominal_joint_angles())
        for _ in range(400):
            s = emu.step(cmd)
            out.append(s)
    return out


def _bad_joint_states(s):
    """(label, JointState) pairs every consumer of joint_states must reject (stamp = s.stamp_s)."""
    p, v, e = s.position, s.velocity, s.effort
    t = s.stamp_s
    nan = np.full((6, 3), np.nan)
    names_wrong = list(JOINT_NAMES)
    names_wrong[4] = 'L9_j2'
    dup = list(JOINT_NAMES)
    dup[1] = dup[0]
    return [
        ('empty message', _js(t, [], [], [], names=[])),
        ('names but no values', _js(t, [], [], [])),
        ('17 positions', _js(t, p.ravel()[:17], v, e)),
        ('19 efforts', _js(t, p, v, np.r_[e.ravel(), 0.0])),
        ('unknown joint name', _js(t, p, v, e, names=names_wrong)),
        ('duplicate joint name', _js(t, p, v, e, names=dup)),
        ('17 names', _js(t, p.ravel()[:17], v.ravel()[:17], e.ravel()[:17], names=JOINT_NAMES[:17])),
        ('all NaN', _js(t, nan, nan, nan)),
        ('all inf effort', _js(t, p, v, np.full((6, 3), np.inf))),
    ]


def _absurd_joint_states(s):
    """Finite but physically absurd samples: the consumer may take them but must stay finite and safe."""
    t = s.stamp_s
    return [('position 1e6 rad', _js(t, np.full((6, 3), 1e6), s.velocity, s.effort)),
            ('effort 1e9 Nm', _js(t, s.position, s.velocity, np.full((6, 3), 1e9))),
            ('velocity -1e12', _js(t, s.position, np.full((6, 3), -1e12), s.effort))]


# ----------------------------------------------------------------------------------------------- hw_sim
def _bad_commands(model):
    from crawler_hw_sim.emulator import make_command
    good = make_command(model, model.nominal_joint_angles()).to_array()

    def mut(i, v):
        a = good.copy()
        a[i] = v
        return a.tolist()
    # layout: joint j, field f at j * 5 + f (position, velocity, stiffness, damping, torque_ff), stamp last
    return [('empty', []), ('90 values', good[:90].tolist()), ('92 values', good.tolist() + [0.0]),
            ('NaN position', mut(0, math.nan)), ('inf stiffness', mut(2, math.inf)),
            ('NaN stamp', mut(COMMAND_LENGTH - 1, math.nan)), ('negative stiffness', mut(5 + 2, -5.0)),
            ('stiffness 1e9', mut(10 + 2, 1e9)), ('position 1e6 rad', mut(15, 1e6)),
            ('velocity 1e6 rad/s', mut(20 + 1, 1e6)), ('torque_ff 1e12 Nm', mut(25 + 4, 1e12)),
            ('damping -inf', mut(30 + 3, -math.inf)), ('negative damping', mut(35 + 3, -0.1)),
            ('1000 zeros', [0.0] * 1000)]


def test_hw_sim_rejects_bad_commands_and_faults_and_keeps_the_robot_standing(ros_context):
    from std_msgs.msg import Float64MultiArray, String
    from crawler_hw_sim.emulator import make_command
    from crawler_hw_sim.node import HwSimNode
    from crawler_msgs_py.ros import diagnostics_to_dict
    hw = HwSimNode(context=ros_context, overrides={'mode': 'fast'})
    try:
        emu = hw.emu
        z0 = emu.ground_truth()['position'][2]
        good = make_command(emu.model, emu.model.nominal_joint_angles())
        good_arr = good.to_array()
        good_arr[-1] = emu.time_s
        hw._on_command(Float64MultiArray(data=good_arr.tolist()))
        assert emu.stats['accepted_commands'] == 1
        cases = _bad_commands(emu.model)
        for label, data in cases:
            before = emu.stats['rejected_commands']
            hw._on_command(Float64MultiArray(data=data))
            assert emu.stats['rejected_commands'] == before + 1, f'hw_sim accepted a bad command: {label}'
        assert emu.stats['accepted_commands'] == 1, 'a bad command replaced the last valid one'
        bad_faults = ['', 'limp', 'limp X9', 'limp L1_j7', 'explode L1', 'bias R1_j2 nan', 'bias R1_j2 inf',
                      'bias R1_j2 1e9', 'dropout L2 sideways', 'lift', 'clear X4', '\x00\xff' * 20, 'lock ' * 500]
        for text in bad_faults:
            before = hw.loop_stats['rejected_faults']
            hw._on_fault(String(data=text))
            assert hw.loop_stats['rejected_faults'] == before + 1, f'hw_sim accepted the fault request {text!r}'
        assert not emu.faults.active(), f'a rejected fault request became active: {emu.faults.active()}'
        # the robot keeps standing on the last valid command
        for _ in range(300):
            hw.step()
        z1 = emu.ground_truth()['position'][2]
        assert abs(z1 - z0) < 0.01, f'body height went from {z0:.3f} to {z1:.3f} m after rejected input'
        sink = _Sink()
        hw._diag_pub = sink
        hw._publish_diagnostics(emu.time_s)
        d = diagnostics_to_dict(sink.msgs[-1])
        assert int(d['hw_sim: commands']['rejected_commands']) == len(cases), d['hw_sim: commands']
        assert d['hw_sim: commands']['last_rejection'], 'diagnostics must say why the last command was rejected'
        assert int(d['hw_sim: faults']['rejected_faults']) == len(bad_faults), d['hw_sim: faults']
    finally:
        hw.close()
        hw.destroy_node()


def test_hw_sim_survives_a_10khz_command_burst_and_keeps_the_newest(ros_context):
    """10 000 commands at 10 kHz through DDS while the loop runs (fast mode): no crash, the loop keeps stepping,
    every command is accounted for (accepted + rejected = taken, none beyond what was sent)."""
    import rclpy
    from std_msgs.msg import Float64MultiArray
    from crawler_hw_sim.emulator import make_command
    from crawler_hw_sim.node import HwSimNode
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_COMMAND
    from rclpy.executors import SingleThreadedExecutor
    hw = HwSimNode(context=ros_context, overrides={'mode': 'fast'})
    src = rclpy.create_node('burst', context=ros_context)
    pub = src.create_publisher(Float64MultiArray, Topics.JOINT_COMMANDS, QOS_COMMAND)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(hw)
    try:
        t_end = time.monotonic() + 10
        while hw._cmd_sub.get_publisher_count() < 1 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
        base = make_command(hw.emu.model, hw.emu.model.nominal_joint_angles()).to_array()
        msg = Float64MultiArray()
        sent = 0
        t0 = time.perf_counter()
        steps0 = hw.emu.stats['steps']
        for k in range(10000):
            a = base.copy()
            a[-1] = hw.emu.time_s
            if k % 10 == 9:
                a[0] = math.nan           # every tenth one is bad
            msg.data = a.tolist()
            pub.publish(msg)
            sent += 1
            # 10 kHz: one loop step (poll + physics) per ten commands
            if k % 10 == 9:
                hw.poll_commands()
                hw.step()
            while time.perf_counter() < t0 + (k + 1) * 1e-4:
                pass
        for _ in range(200):
            hw.poll_commands()
            hw.step()
        st = hw.emu.stats
        taken = st['accepted_commands'] + st['rejected_commands']
        assert hw.emu.stats['steps'] - steps0 == 1200, 'the loop did not keep stepping'
        assert 0 < taken <= sent, f'{taken} commands taken of {sent} sent'
        assert st['rejected_commands'] <= sent // 10, 'good commands were rejected in the burst'
        assert st['accepted_commands'] > 0, 'no command of the burst was accepted'
        assert hw.emu.command_state() in ('ok', 'hold'), hw.emu.command_state()
        z = hw.emu.ground_truth()['position'][2]
        assert z > 0.08, f'robot sagged to {z:.3f} m during the burst'
    finally:
        ex.remove_node(hw)
        hw.close()
        hw.destroy_node()
        src.destroy_node()


# ----------------------------------------------------------------------------------------------- walking layer
@pytest.fixture
def walking(ros_context):
    from rclpy.parameter import Parameter
    from crawler_walking.node import WalkingLayerNode
    node = WalkingLayerNode(context=ros_context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    node.pub_cmd = _Sink()
    node.pub_diag = _Sink()
    yield node
    node.destroy_node()


def _valid_command(msg):
    from crawler_msgs_py.layout import JointCommand
    cmd = JointCommand.from_array(np.asarray(msg.data, float))   # raises on a malformed command
    assert np.all(np.isfinite(cmd.to_array())), 'command with NaN/inf'
    return cmd


def test_walking_layer_rejects_bad_joint_states_counts_and_reports(walking, samples):
    from crawler_msgs_py.ros import diagnostics_to_dict
    for s in samples[:50]:
        walking._on_joint_states(_js(s.stamp_s, s.position, s.velocity, s.effort))
    n_ok = len(walking.pub_cmd.msgs)
    assert n_ok == 50, 'the walking layer must answer every valid sample'
    cases = _bad_joint_states(samples[50])
    for label, msg in cases:
        before = walking.counters['rejected_joint_states']
        walking._on_joint_states(msg)
        assert walking.counters['rejected_joint_states'] == before + 1, f'walking layer accepted: {label}'
    assert len(walking.pub_cmd.msgs) == n_ok, 'a rejected sample was answered (the emulator keeps the last command)'
    # absurd but finite samples: taken or rejected, but whatever goes out is a valid command
    for label, msg in _absurd_joint_states(samples[51]):
        walking._on_joint_states(msg)
    for m in walking.pub_cmd.msgs[n_ok:]:
        _valid_command(m)
    # and it walks on with valid samples
    for s in samples[52:120]:
        walking._on_joint_states(_js(s.stamp_s, s.position, s.velocity, s.effort))
    for m in walking.pub_cmd.msgs[-60:]:
        _valid_command(m)
    assert len(walking.pub_cmd.msgs) >= n_ok + 68, 'the walking layer stopped answering after bad input'
    walking._next_diag = -1.0
    walking._on_joint_states(_js(samples[121].stamp_s, samples[121].position, samples[121].velocity,
                                 samples[121].effort))
    d = diagnostics_to_dict(walking.pub_diag.msgs[-1])
    inp = d['walking_layer/input']
    assert int(inp['rejected_joint_states']) >= len(cases) and inp['level'] >= 1, \
        f'diagnostics must count and flag the rejected samples: {inp}'


def test_walking_layer_rejects_bad_cmd_vel_and_bursts(walking, samples):
    from geometry_msgs.msg import Twist
    for s in samples[:20]:
        walking._on_joint_states(_js(s.stamp_s, s.position, s.velocity, s.effort))
    ok = Twist()
    ok.linear.x = 0.03
    walking._on_cmd_vel(ok)
    applied = walking.wc.applied
    for label, (vx, vy, wz) in [('NaN', (math.nan, 0, 0)), ('inf', (0, math.inf, 0)), ('-inf wz', (0, 0, -math.inf))]:
        t = Twist()
        t.linear.x, t.linear.y, t.angular.z = float(vx), float(vy), float(wz)
        before = walking.counters['rejected_cmd_vel']
        walking._on_cmd_vel(t)
        assert walking.counters['rejected_cmd_vel'] == before + 1, f'cmd_vel {label} accepted'
        assert walking.wc.applied == applied, f'cmd_vel {label} changed the applied command'
    huge = Twist()
    huge.linear.x, huge.linear.y, huge.angular.z = 1e9, -1e9, 1e9
    walking._on_cmd_vel(huge)
    a = walking.wc.applied
    assert all(math.isfinite(v) for v in a) and abs(a[0]) < 0.5 and abs(a[1]) < 0.5 and abs(a[2]) < 5, \
        f'an absurd cmd_vel must be limited to the feasible envelope, applied {a}'
    # a 10 kHz burst of changing commands between samples: the node keeps up and answers every sample
    t0 = time.perf_counter()
    tw = Twist()
    for i, s in enumerate(samples[20:120]):
        for k in range(10):
            tw.linear.x = 0.01 * ((i + k) % 5)
            walking._on_cmd_vel(tw)
        walking._on_joint_states(_js(s.stamp_s, s.position, s.velocity, s.effort))
    assert time.perf_counter() - t0 < 60
    assert walking.counters['commands'] == 120, 'samples went unanswered during the cmd_vel burst'
    for m in walking.pub_cmd.msgs[-100:]:
        _valid_command(m)


def test_walking_layer_rejects_bad_leg_loss_and_refuses_losing_all_legs(walking, samples):
    from std_msgs.msg import String
    for s in samples[:20]:
        walking._on_joint_states(_js(s.stamp_s, s.position, s.velocity, s.effort))
    for text in ('X9', 'L1,Q2', 'left front', '\x00', 'L1;R1', 'L' * 10000):
        before = walking.counters['rejected_leg_loss']
        walking._on_leg_loss(String(data=text))
        assert walking.counters['rejected_leg_loss'] == before + 1, f'leg_loss {text[:20]!r} accepted'
        assert walking.wc.lost == (), f'a rejected leg_loss changed the lost legs to {walking.wc.lost}'
    walking._on_leg_loss(String(data='L2'))
    assert walking.wc.lost == ('L2',)
    for text in ('L1,L2,L3,R1,R2,R3', 'L1,L3,R1,R3'):
        before = walking.counters['rejected_leg_loss']
        walking._on_leg_loss(String(data=text))
        assert walking.counters['rejected_leg_loss'] == before + 1, \
            f'leg_loss {text!r} leaves too few legs to stand and must be refused'
        assert walking.wc.lost == ('L2',), f'refused leg_loss {text!r} changed the state to {walking.wc.lost}'
    for s in samples[20:80]:
        walking._on_joint_states(_js(s.stamp_s, s.position, s.velocity, s.effort))
    for m in walking.pub_cmd.msgs[-60:]:
        _valid_command(m)


def test_walking_core_refuses_all_legs_lost_with_a_clear_message():
    """The ROS-free core (batch runner, scenarios) refuses too, and names unknown legs."""
    from crawler_walking.controller import WalkingController, load_walking_params
    wc = WalkingController(params=load_walking_params())
    with pytest.raises(ValueError, match='functional'):
        wc.set_leg_loss(('L1', 'L2', 'L3', 'R1', 'R2', 'R3'))
    assert wc.lost == ()
    with pytest.raises(ValueError, match='X9'):
        wc.set_leg_loss(('L1', 'X9'))
    assert wc.lost == ()


# ----------------------------------------------------------------------------------------------- odometry
def test_odometry_rejects_bad_joint_states_counts_and_stays_finite(ros_context, samples):
    from rclpy.parameter import Parameter
    from crawler_odometry.node import DIAG_NAME, LegOdometryNode
    from crawler_msgs_py.ros import diagnostics_to_dict
    odo = LegOdometryNode(context=ros_context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    sink, diag = _Sink(), _Sink()
    odo.pub_odom, odo.pub_stage1, odo.pub_diag, odo.pub_tf = sink, _Sink(), diag, None
    try:
        for s in samples[:100]:
            odo._on_joint_state(_js(s.stamp_s, s.position, s.velocity, s.effort))
        assert odo.n_updates == 100
        cases = _bad_joint_states(samples[100])
        for label, msg in cases:
            before = odo.rejected
            odo._on_joint_state(msg)
            assert odo.rejected == before + 1, f'odometry accepted: {label}'
        for label, msg in _absurd_joint_states(samples[101]):
            odo._on_joint_state(msg)
        for s in samples[102:300]:
            if s is samples[299]:
                odo._last_diag = -math.inf      # diagnostics with the last sample
            odo._on_joint_state(_js(s.stamp_s, s.position, s.velocity, s.effort))
        assert odo.n_updates >= 100 + 198, 'odometry stopped updating after bad input'
        for m in sink.msgs:
            p = m.pose.pose.position
            q = m.pose.pose.orientation
            vals = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, *m.pose.covariance]
            assert all(math.isfinite(v) for v in vals), 'odom with NaN/inf after bad input'
        last = sink.msgs[-1].pose.pose.position
        assert math.hypot(last.x, last.y) < 0.05, \
            f'the standing robot must not drift by bad input: odom at ({last.x:.3f}, {last.y:.3f}) m'
        d = diagnostics_to_dict(diag.msgs[-1])[DIAG_NAME]
        assert int(d['rejected_samples']) >= len(cases), f'diagnostics must count the rejected samples: {d}'
    finally:
        odo.destroy_node()
