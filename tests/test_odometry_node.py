"""The leg_odometry node in-process: synthetic joint_states in, odom with covariance and diagnostics out."""
import math

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def _spin_until(ex, cond, max_iter=4000):
    for _ in range(max_iter):
        if cond():
            return True
        ex.spin_once(timeout_sec=0.01)
    return cond()


def _node_with_peer(ctx, peer_name, *overrides):
    """leg_odometry (point feet of the synthetic walk: no rolling-foot pairing) and a peer node publishing
    joint_states and collecting odom / odom/stage1; discovery done. -> (node, peer, pub, odom, stage1, ex)."""
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from crawler_msgs_py.ros import QOS_ESTIMATOR
    from crawler_odometry.node import LegOdometryNode
    node = LegOdometryNode(context=ctx, parameter_overrides=[
        Parameter('odometry.stage1.foot_contact_point', value=False), *overrides])
    peer = Node(peer_name, context=ctx)
    pub = peer.create_publisher(JointState, 'joint_states', QOS_ESTIMATOR)
    odom, stage1 = [], []
    peer.create_subscription(Odometry, 'odom', odom.append, 2000)
    peer.create_subscription(Odometry, 'odom/stage1', stage1.append, 2000)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    assert _spin_until(ex, lambda: pub.get_subscription_count() > 0 and peer.count_publishers('odom') > 0, 500), \
        'no discovery between test peer and node'
    return node, peer, pub, odom, stage1, ex


def test_node_publishes_odom_with_covariance_and_diagnostics(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from crawler_msgs_py.ros import QOS_ESTIMATOR, diagnostics_to_dict, make_joint_state
    from crawler_odometry.node import DIAG_NAME, LegOdometryNode
    from crawler_odometry.synthetic import synth_walk

    ctx = ros_context
    log = synth_walk(duration_s=0.6, vx=0.03, stand_s=0.1)
    # the synthetic walk has point feet: no rolling-foot pairing
    node = LegOdometryNode(context=ctx, parameter_overrides=[
        Parameter('odometry.stage1.foot_contact_point', value=False)])
    peer = Node('odometry_test_peer', context=ctx)
    pub = peer.create_publisher(JointState, 'joint_states', QOS_ESTIMATOR)
    odom, stage1, diags = [], [], []
    peer.create_subscription(Odometry, 'odom', odom.append, 2000)
    peer.create_subscription(Odometry, 'odom/stage1', stage1.append, 2000)
    peer.create_subscription(DiagnosticArray, 'diagnostics', diags.append, 100)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    try:
        assert _spin_until(ex, lambda: pub.get_subscription_count() > 0 and
                           peer.count_publishers('odom') > 0, 500), 'no discovery between test peer and node'
        assert node.get_parameter('use_sim_time').value is True, 'the node must run on sim time by default'
        n = len(log['t'])
        for k in range(n):
            pub.publish(make_joint_state(log['t'][k], log['position'][k], log['velocity'][k], log['effort'][k]))
            if k % 20 == 0:
                ex.spin_once(timeout_sec=0.0)
        # A malformed message: rejected with a diagnostics entry, the node keeps running.
        bad = JointState()
        bad.name = ['L1_j1']
        bad.position = [0.0]
        pub.publish(bad)
        assert _spin_until(ex, lambda: len(odom) >= n and len(stage1) >= n and node.rejected >= 1), \
            f'received {len(odom)} of {n} odom messages, rejected {node.rejected}'
        last = odom[-1]
        assert last.header.frame_id == 'odom' and last.child_frame_id == 'base_link'
        cov = np.array(last.pose.covariance).reshape(6, 6)
        assert np.all(np.diag(cov) > 0), f'pose covariance must be filled: {np.diag(cov)}'
        x_gt = log['gt_position'][-1, 0] - log['gt_position'][0, 0]
        assert last.pose.pose.position.x == pytest.approx(x_gt, abs=1e-4), 'odom does not follow the motion'
        assert len(stage1) >= n and stage1[-1].header.frame_id == 'odom'
        # Run-time parameter change; invalid values are rejected naming the key.
        res = node.set_parameters([Parameter('odometry.adaptation.rough.contact.stay_force_n', value=2.0)])[0]
        assert res.successful and node.odo.cfg['adaptation']['rough']['contact']['stay_force_n'] == 2.0
        res = node.set_parameters([Parameter('odometry.contact.stay_force_n', value=100.0)])[0]
        assert not res.successful and 'stay_force_n' in res.reason, 'an invalid value must be rejected'
        res = node.set_parameters([Parameter('odometry.stage3.qm_rad2', value=[-1.0, 0.05])])[0]
        assert not res.successful and 'qm_rad2' in res.reason, 'a negative covariance must be rejected'
        pub.publish(make_joint_state(log['t'][-1] + 1.0, log['position'][-1], log['velocity'][-1],
                                     log['effort'][-1]))
        assert _spin_until(ex, lambda: any(DIAG_NAME in diagnostics_to_dict(d) and
                                           'rejected' in diagnostics_to_dict(d)[DIAG_NAME]['message']
                                           for d in diags)), 'diagnostics must report the rejected input'
        d = [diagnostics_to_dict(m)[DIAG_NAME] for m in diags if DIAG_NAME in diagnostics_to_dict(m)][-1]
        assert d['legs_in_contact'] not in ('', '-') and int(d['discarded_increments']) >= 0
        assert d['valid'] == 'True' and d['parameter_set'] in ('level', 'rough')
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_node_reinitialises_on_a_clock_jump_back(ros_context):
    from crawler_msgs_py.ros import make_joint_state
    from crawler_odometry.synthetic import synth_walk

    log = synth_walk(duration_s=0.5, vx=0.03, stand_s=0.05)
    node, peer, pub, odom, _, ex = _node_with_peer(ros_context, 'odometry_test_peer2')
    try:
        n = len(log['t'])
        for k in range(n):
            pub.publish(make_joint_state(log['t'][k], log['position'][k], log['velocity'][k], log['effort'][k]))
        assert _spin_until(ex, lambda: len(odom) >= n)
        x_before = odom[-1].pose.pose.position.x
        for k in range(50):   # the emulator restarted: time from 0 again
            pub.publish(make_joint_state(log['t'][k], log['position'][k], log['velocity'][k], log['effort'][k]))
        assert _spin_until(ex, lambda: len(odom) >= n + 50)
        assert node.odo.reinit_count == 1, 'the clock jump back was not detected'
        assert math.isclose(odom[-1].pose.pose.position.x, x_before, abs_tol=1e-3), 'odom jumped'
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_sim_time_comes_from_the_sample_stamps_without_a_clock_subscription(ros_context):
    """use_sim_time (default true): the node's clock reads the stamp of the newest joint_states sample it handled,
    and it has no /clock subscription (rclpy's TimeSource would run a Python callback at 1 kHz). `ros2 param set
    use_sim_time false` gives the system clock, true again sim time from the next sample, still without /clock."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from crawler_msgs_py.ros import QOS_ESTIMATOR, make_joint_state
    from crawler_odometry.node import LegOdometryNode
    from crawler_odometry.synthetic import synth_walk

    ctx = ros_context
    log = synth_walk(duration_s=0.1, vx=0.03, stand_s=0.05)
    node = LegOdometryNode(context=ctx, parameter_overrides=[
        Parameter('odometry.stage1.foot_contact_point', value=False)])
    peer = Node('odometry_test_peer3', context=ctx)
    pub = peer.create_publisher(JointState, 'joint_states', QOS_ESTIMATOR)
    clock_pub = peer.create_publisher(Clock, '/clock', 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)

    def clock_subscriptions():
        return [s.topic_name for s in node.subscriptions if s.msg_type is Clock]

    def send(k, t):
        pub.publish(make_joint_state(t, log['position'][k], log['velocity'][k], log['effort'][k]))
        n0 = node.n_updates
        assert _spin_until(ex, lambda: node.n_updates > n0, 500), 'the sample was not handled'

    try:
        assert _spin_until(ex, lambda: pub.get_subscription_count() > 0, 500), 'no discovery'
        assert node.get_parameter('use_sim_time').value is True
        assert clock_subscriptions() == [], f'a /clock subscription remains: {clock_subscriptions()}'
        assert clock_pub.get_subscription_count() == 0, 'the node must not read /clock'
        for k in range(20):
            send(k, 7.0 + 0.001 * k)
        assert node.get_clock().now().nanoseconds == pytest.approx(7.019e9, abs=1e3), \
            'the clock must read the newest sample stamp'
        assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful
        assert abs(node.get_clock().now().nanoseconds * 1e-9 - __import__('time').time()) < 5.0, \
            'use_sim_time false: the system clock'
        assert node.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
        assert clock_subscriptions() == [], 'use_sim_time true again: no /clock subscription either'
        send(20, 9.5)
        assert node.get_clock().now().nanoseconds == pytest.approx(9.5e9, abs=1e3)
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_odom_period_publishes_every_10th_sample_while_the_estimator_takes_all(ros_context):
    """odom_period_s 0.01 at 1 kHz: odom and odom/stage1 every 10 ms of sim time, each stamped with its sample;
    the estimator still updates on every sample; a negative period is refused."""
    from rclpy.parameter import Parameter

    from crawler_msgs_py.ros import make_joint_state
    from crawler_odometry.synthetic import synth_walk

    log = synth_walk(duration_s=0.3, vx=0.03, stand_s=0.05)
    node, peer, pub, odom, stage1, ex = _node_with_peer(ros_context, 'odometry_test_peer_period',
                                                        Parameter('odom_period_s', value=0.01))
    try:
        n = len(log['t'])
        for k in range(n):
            pub.publish(make_joint_state(log['t'][k], log['position'][k], log['velocity'][k], log['effort'][k]))
            if k % 20 == 0:
                ex.spin_once(timeout_sec=0.0)
        expected = len(range(0, n, 10))
        assert _spin_until(ex, lambda: node.n_updates >= n and len(odom) >= expected and len(stage1) >= expected)
        for _ in range(50):
            ex.spin_once(timeout_sec=0.001)
        assert node.n_updates == n, f'the estimator must take every sample: {node.n_updates} of {n}'
        assert len(odom) == expected and len(stage1) == expected, \
            f'odom_period_s 0.01: expected {expected} odom messages of {n} samples, got {len(odom)} / {len(stage1)}'
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in odom])
        assert np.allclose(np.diff(stamps), 0.01, atol=1e-6), f'odom not on a 10 ms grid: {np.diff(stamps)[:5]}'
        res = node.set_parameters([Parameter('odom_period_s', value=-1.0)])[0]
        assert not res.successful, 'a negative odom_period_s must be rejected'
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
