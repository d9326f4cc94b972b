"""The walking_layer node in-process: wiring and contract (one command per joint state, gait_state, leg_loss,
envelope/detected topics, markers, diagnostics, bad input, parameter validation), driven by the emulator core."""
import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray, String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from crawler_msgs_py.layout import JOINT_NAMES, Topics  # noqa: E402
from crawler_msgs_py.node_utils import ParameterError  # noqa: E402
from crawler_msgs_py.ros import (QOS_COMMAND, QOS_CONTROLLER, QOS_DEFAULT, QOS_LATCHED,  # noqa: E402
                                 decode_gait_state, decode_joint_command, diagnostics_to_dict, make_joint_state,
                                 make_twist)
from crawler_walking.node import WalkingLayerNode  # noqa: E402


class Driver:
    def __init__(self, ctx):
        self.node = rclpy.create_node('test_driver', context=ctx)
        n = self.node
        self.pub_js = n.create_publisher(JointState, Topics.JOINT_STATES, QOS_CONTROLLER)
        self.pub_cmd_vel = n.create_publisher(Twist, Topics.CMD_VEL, QOS_DEFAULT)
        self.pub_loss = n.create_publisher(String, Topics.LEG_LOSS, QOS_LATCHED)
        self.pub_safety = n.create_publisher(Bool, Topics.SAFETY_VALUE, QOS_LATCHED)
        self.cmds, self.gait, self.diag, self.markers, self.detected = [], [], [], [], []
        n.create_subscription(Float64MultiArray, Topics.JOINT_COMMANDS, self.cmds.append, QOS_COMMAND)
        n.create_subscription(Float64MultiArray, Topics.GAIT_STATE, self.gait.append, QOS_DEFAULT)
        n.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, self.diag.append, QOS_DEFAULT)
        n.create_subscription(MarkerArray, Topics.MARKERS, self.markers.append, QOS_DEFAULT)
        n.create_subscription(String, Topics.LEG_LOSS_DETECTED, self.detected.append, QOS_LATCHED)
        from geometry_msgs.msg import PolygonStamped
        self.envelope = []
        n.create_subscription(PolygonStamped, Topics.envelope('vx_vy'), self.envelope.append, QOS_LATCHED)


def spin_until(ex, cond, max_spins=400):
    for _ in range(max_spins):
        if cond():
            return True
        ex.spin_once(timeout_sec=0.01)
    return cond()


def test_node_answers_every_sample_and_follows_leg_loss_and_bad_input(ros_context):
    from crawler_hw_sim.emulator import Emulator
    ctx = ros_context
    wl = WalkingLayerNode(context=ctx, parameter_overrides=[
        Parameter('diagnostics_period_s', value=0.1), Parameter('markers_period_s', value=0.05),
        Parameter('commands.timeout_s', value=0.0)])
    drv = Driver(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(wl)
    ex.add_node(drv.node)
    emu = Emulator(terrain={'type': 'flat'})
    try:
        assert spin_until(ex, lambda: wl.count_subscribers(Topics.JOINT_COMMANDS) >= 1
                          and drv.pub_js.get_subscription_count() >= 1 and drv.pub_cmd_vel.get_subscription_count() >= 1)
        spin_until(ex, lambda: len(drv.detected) >= 1)
        assert drv.detected and drv.detected[-1].data == '', 'leg_loss/detected is latched, "" at start'
        drv.pub_cmd_vel.publish(make_twist(0.04))
        spin_until(ex, lambda: wl.wc.applied[0] > 0.0)
        s = emu.reset()
        msg = None
        answered = 0
        n_steps = 400
        for k in range(n_steps):
            msg = make_joint_state(s.stamp_s, s.position, s.velocity, s.effort, msg)
            drv.pub_js.publish(msg)
            if k == 200:
                drv.pub_loss.publish(String(data='l1'))
                drv.pub_cmd_vel.publish(make_twist(float('nan')))
                bad = JointState()
                bad.name = list(JOINT_NAMES[:5])
                bad.position = [0.0] * 5
                drv.pub_js.publish(bad)
            ok = spin_until(ex, lambda: len(drv.cmds) > answered, 300)
            assert ok, f'no joint_commands answer for sample {k} (t = {s.stamp_s:.3f} s)'
            answered = len(drv.cmds)
            cmd = decode_joint_command(drv.cmds[-1])
            assert cmd.answers_stamp_s == pytest.approx(s.stamp_s), 'the command must answer the sample it got'
            s = emu.step(cmd)
        spin_until(ex, lambda: False, 30)
        assert len(drv.cmds) == n_steps, f'{len(drv.cmds)} commands for {n_steps} samples (one per sample)'
        assert wl.wc.applied == pytest.approx((0.04, 0.0, 0.0)), 'the NaN cmd_vel must be rejected'
        assert wl.wc.lost == ('L1',)
        gs = decode_gait_state(drv.gait[-1])
        assert gs.phase('L1') == 'lost' and gs.globals['safety_value'] == 1.0
        assert np.allclose(decode_joint_command(drv.cmds[-1]).stiffness[1],
                           2.0 * np.array(wl.wc.model.stiffness_low)), 'stiffness x2 after the leg loss'
        d = diagnostics_to_dict(drv.diag[-1])
        assert int(d['walking_layer/input']['rejected_cmd_vel']) >= 1
        assert int(d['walking_layer/input']['rejected_joint_states']) >= 1
        assert d['walking_layer/leg_loss']['message'] == 'L1'
        assert drv.markers and {m.ns for m in drv.markers[-1].markers} >= {'aep', 'pep', 'support_polygon', 'com'}
        if wl.wc.envelope is not None:   # envelope files present: latched, republished on the leg-loss change
            assert len(drv.envelope) >= 2, 'velocity_envelope/vx_vy must be (re)published for each leg set'
    finally:
        emu.close()
        ex.shutdown()
        wl.destroy_node()
        drv.node.destroy_node()


def test_invalid_parameter_is_reported_by_name(ros_context):
    with pytest.raises(ParameterError, match='stretch_max_m'):
        WalkingLayerNode(context=ros_context, parameter_overrides=[Parameter('reflexes.stretch_max_m', value=-1.0)])
    with pytest.raises(ParameterError, match='envelope_mode'):
        WalkingLayerNode(context=ros_context, parameter_overrides=[Parameter('commands.envelope_mode',
                                                                             value='bounce')])


def test_sim_time_from_clock_without_rclpys_python_clock_callback(ros_context):
    """use_sim_time (default true): the node's clock follows /clock (the emulator's and a default-QoS one alike)
    through one raw /clock subscription of its own, not rclpy's TimeSource (a Python message and callback per
    step); `ros2 param set use_sim_time false` gives the system clock, true again sim time, still one reader."""
    import time
    from rosgraph_msgs.msg import Clock
    from crawler_msgs_py.ros import QOS_CLOCK_PUB, s_to_stamp, wire
    ctx = ros_context
    wl = WalkingLayerNode(context=ctx)
    peer = rclpy.create_node('clock_peer', context=ctx)
    pub_raw = peer.create_publisher(Clock, '/clock', QOS_CLOCK_PUB)       # as hw_sim publishes it
    pub_msg = peer.create_publisher(Clock, '/clock', 10)                  # as `ros2 topic pub` would
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(wl)
    ex.add_node(peer)

    def readers():
        return [s for s in wl.subscriptions if s.msg_type is Clock]

    def now_s():
        return wl.get_clock().now().nanoseconds * 1e-9
    try:
        assert wl.get_parameter('use_sim_time').value is True
        assert len(readers()) == 1 and readers()[0].raw == (wire('clock') is not None), \
            f'one raw /clock reader expected, got {[(s.topic_name, s.raw) for s in readers()]}'
        assert spin_until(ex, lambda: pub_raw.get_subscription_count() >= 1 and pub_msg.get_subscription_count() >= 1)
        codec = wire('clock')
        pub_raw.publish(codec.encode(stamp=12.345) if codec is not None else Clock(clock=s_to_stamp(12.345)))
        assert spin_until(ex, lambda: abs(now_s() - 12.345) < 1e-9), f'clock reads {now_s()}, expected 12.345'
        pub_msg.publish(Clock(clock=s_to_stamp(13.5)))
        assert spin_until(ex, lambda: abs(now_s() - 13.5) < 1e-9), f'clock reads {now_s()}, expected 13.5'
        assert wl.set_parameters([Parameter('use_sim_time', value=False)])[0].successful
        assert abs(now_s() - time.time()) < 5.0, 'use_sim_time false: the system clock'
        assert wl.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
        assert len(readers()) == 1, 'use_sim_time true again: still one /clock reader'
        pub_msg.publish(Clock(clock=s_to_stamp(14.0)))
        assert spin_until(ex, lambda: abs(now_s() - 14.0) < 1e-9), f'clock reads {now_s()}, expected 14.0'
    finally:
        ex.shutdown()
        wl.destroy_node()
        peer.destroy_node()
