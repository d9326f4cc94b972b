"""State and command topics as a ROS user types them: `ros2 topic pub --once` (a default-QoS, volatile publisher
that publishes once and goes away) reaches the walking layer on every input topic, and a restarted walking layer
still gets the current latched leg-loss and safety state from transient-local publishers, each handled once."""
import pytest

rclpy = pytest.importorskip('rclpy')
from geometry_msgs.msg import Twist  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Bool, String  # noqa: E402

from crawler_msgs_py.layout import Topics  # noqa: E402
from crawler_msgs_py.ros import QOS_LATCHED, StateSubscription, make_twist  # noqa: E402
from crawler_walking.node import WalkingLayerNode  # noqa: E402


def spin_until(ex, cond, max_spins=500):
    for _ in range(max_spins):
        if cond():
            return True
        ex.spin_once(timeout_sec=0.01)
    return cond()


def pub_once(ctx, ex, msg_type, topic, msg):
    """What `ros2 topic pub --once TOPIC TYPE DATA` does: a node with a publisher of the default QoS (depth 10:
    reliable, volatile), wait for a matching subscription, publish once, destroy."""
    node = rclpy.create_node('ros2cli_pub_once', context=ctx)
    try:
        pub = node.create_publisher(msg_type, topic, 10)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1), \
            f'no subscription on {topic} matches a default-QoS publisher'
        pub.publish(msg)
    finally:
        node.destroy_node()


def counting(wl, name):
    """Wrap the controller method ``name`` of the node's walking controller; returns the list of calls."""
    calls, orig = [], getattr(wl.wc, name)

    def wrapped(*a):
        calls.append(a)
        return orig(*a)
    setattr(wl.wc, name, wrapped)
    return calls


def test_ros2_topic_pub_once_reaches_every_input_topic(ros_context):
    """Before: leg_loss and safety_value were transient-local only; a volatile publisher never matched them."""
    wl = WalkingLayerNode(context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(wl)
    try:
        pub_once(ros_context, ex, String, Topics.LEG_LOSS, String(data='L1'))
        assert spin_until(ex, lambda: wl.wc.operator_lost == ('L1',)), \
            f'ros2 topic pub --once /leg_loss "{{data: L1}}" did not arrive: lost {wl.wc.operator_lost}'
        pub_once(ros_context, ex, Bool, Topics.SAFETY_VALUE, Bool(data=False))
        assert spin_until(ex, lambda: wl.wc.safety_value is False), \
            'ros2 topic pub --once /safety_value "{data: false}" did not arrive'
        pub_once(ros_context, ex, String, Topics.LEG_LOSS, String(data=''))
        assert spin_until(ex, lambda: wl.wc.operator_lost == ()), '"" (all functional) did not arrive'
        pub_once(ros_context, ex, Twist, Topics.CMD_VEL, make_twist(0.02))
        assert spin_until(ex, lambda: wl.wc.applied[0] > 0.0), 'ros2 topic pub --once /cmd_vel did not arrive'
    finally:
        ex.shutdown()
        wl.destroy_node()


def test_restarted_walking_layer_gets_the_latched_state_once(ros_context):
    ctx = ros_context
    op = rclpy.create_node('operator', context=ctx)
    pub_loss = op.create_publisher(String, Topics.LEG_LOSS, QOS_LATCHED)
    pub_safety = op.create_publisher(Bool, Topics.SAFETY_VALUE, QOS_LATCHED)
    pub_loss.publish(String(data='L2'))
    pub_safety.publish(Bool(data=False))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(op)
    try:
        for run in range(2):            # the first start and a restart: both find the current state
            wl = WalkingLayerNode(context=ctx)
            wc = wl.wc
            ex.add_node(wl)
            assert spin_until(ex, lambda wc=wc: wc.operator_lost == ('L2',) and wc.safety_value is False), \
                f'start {run}: latched state not received (lost {wc.operator_lost}, safety {wc.safety_value})'
            calls = counting(wl, 'set_leg_loss')
            # a new message from the transient-local publisher reaches both subscriptions: handled once
            pub_loss.publish(String(data='R3'))
            assert spin_until(ex, lambda wc=wc: wc.operator_lost == ('R3',))
            for _ in range(30):
                ex.spin_once(timeout_sec=0.01)
            assert calls == [(('R3',),)], f'start {run}: a latched-publisher message was handled {len(calls)} times'
            pub_loss.publish(String(data='L2'))
            assert spin_until(ex, lambda wc=wc: wc.operator_lost == ('L2',))
            ex.remove_node(wl)
            wl.destroy_node()
    finally:
        ex.shutdown()
        op.destroy_node()


class _FakeNode:
    def __init__(self):
        self.created = []

    def create_subscription(self, msg_type, topic, callback, qos):
        self.created.append((topic, qos))
        return callback


def test_state_subscription_drops_only_the_copies():
    """DDS order per publisher: A, B on the transient-local lane, then their copies on the volatile lane: each is
    handled once and the last state wins; a message only a volatile publisher sent is handled."""
    got = []
    sub = StateSubscription(_FakeNode(), String, '/leg_loss', got.append)
    a, b, c = String(data='L1'), String(data='L2'), String(data='R1')
    assert [sub.receive(0, a), sub.receive(0, b), sub.receive(1, a), sub.receive(1, b)] == [True, True, False, False]
    assert sub.receive(1, c) and got == [a, b, c], f'expected L1, L2, R1 once each, got {[m.data for m in got]}'
    assert sub.receive(1, a) and got[-1] == a, 'the same value again from a volatile publisher is a new message'


def test_samples_handled_late_are_marked_for_the_failure_detector(ros_context):
    """A joint_states sample the node handles when /clock is already far past its stamp (a backlog) is no
    evidence for the failure detector; timely ones are."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from crawler_hw_sim.emulator import Emulator
    from crawler_msgs_py.ros import (
        QOS_CLOCK_PUB,
        QOS_CONTROLLER,
        make_joint_state,
        s_to_stamp,
    )
    wl = WalkingLayerNode(context=ros_context)
    drv = rclpy.create_node('driver', context=ros_context)
    pub_js = drv.create_publisher(JointState, Topics.JOINT_STATES, QOS_CONTROLLER)
    pub_clock = drv.create_publisher(Clock, Topics.CLOCK, QOS_CLOCK_PUB)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(wl)
    ex.add_node(drv)
    emu = Emulator(terrain={'type': 'flat'})
    try:
        assert spin_until(ex, lambda: pub_js.get_subscription_count() >= 1 and pub_clock.get_subscription_count() >= 1)
        s, msg, seen = emu.reset(), None, {}
        for k in range(300):
            late = k >= 150
            pub_clock.publish(Clock(clock=s_to_stamp(s.stamp_s + (0.05 if late else 0.0))))
            ex.spin_once(timeout_sec=0.05)
            msg = make_joint_state(s.stamp_s, s.position, s.velocity, s.effort, msg)
            n0 = wl.counters['joint_states']
            pub_js.publish(msg)
            spin_until(ex, lambda n0=n0: wl.counters['joint_states'] > n0, max_spins=50)
            seen[late] = wl.wc.detector.discontinuities
            s = emu.step()
        assert seen[False] <= 2, f'timely samples counted as discontinuities: {seen[False]}'
        assert seen[True] - seen[False] >= 140, f'late samples not marked: {seen[True] - seen[False]} of 150'
        assert wl.wc.detected_lost == (), f'false detection: {wl.wc.detected_lost}'
    finally:
        emu.close()
        ex.shutdown()
        wl.destroy_node()
        drv.destroy_node()
