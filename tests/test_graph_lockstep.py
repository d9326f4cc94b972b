"""The three nodes in one executor, lockstep time (crawler_bringup.demo.InProcessGraph): the robot walks forward
and the odometry follows; the bag recorded on the way has the right types and counts; replaying it into a fresh
odometry reproduces the live estimate; the walking layer killed and restarted while the emulator runs."""

import numpy as np
import pytest

pytestmark = pytest.mark.ros

pytest.importorskip('crawler_walking.node', reason='walking layer node not built yet')



def _context():
    import rclpy
    from conftest import unique_domain_id
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    return ctx


WALK = {'end_s': 4.0, 'commands': [{'t': 0.0, 'safety_value': True, 'leg_loss': [], 'cmd_vel': [0, 0, 0]},
                                   {'t': 0.5, 'cmd_vel': [0.06, 0.0, 0.0]}]}


@pytest.fixture(scope='module')
def walk_run(tmp_path_factory):
    """One 4 s lockstep walk, recorded: shared by the tests below (the expensive part)."""
    import rclpy
    from crawler_bringup.command_script import CommandTimeline
    from crawler_bringup.demo import InProcessGraph
    bag = tmp_path_factory.mktemp('graph') / 'bag'
    ctx = _context()
    try:
        g = InProcessGraph(ctx, {'type': 'flat'}, CommandTimeline.from_dict(WALK, 'walk'), bag,
                           log=lambda *_: None)
        g.wait_ready()
        x0 = g.hw.emu.ground_truth()['position'].copy()
        g.run_until(WALK['end_s'])
        g.drain()
        info = {'steps': g.hw.emu.stats['steps'], 'x0': x0, 'x1': g.hw.emu.ground_truth()['position'].copy(),
                'late': g.hw.loop_stats['late_commands'], 'odom_updates': g.odom.n_updates}
        info['counts'] = g.close()
    finally:
        rclpy.shutdown(context=ctx)
    info['bag'] = bag
    return info


def _odom_poses(bag):
    from crawler_bringup.bag_common import read_messages
    return np.array([(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position.x,
                      m.pose.pose.position.y, m.pose.pose.orientation.z)
                     for _, _, m in read_messages(bag, ['/odom'])])


def test_walks_forward_and_odometry_follows(walk_run):
    dx = walk_run['x1'][0] - walk_run['x0'][0]
    assert dx > 0.08, f'the robot should walk ~0.2 m forward in 3.5 s at 60 mm/s, moved {dx:.3f} m'
    assert walk_run['late'] == 0, f'{walk_run["late"]} lockstep timeouts: the walking layer did not answer'
    od = _odom_poses(walk_run['bag'])
    assert len(od), 'no odometry recorded'
    est = od[-1, 1] - od[0, 1]
    assert abs(est - dx) < 0.3 * dx, f'odometry says {est:.3f} m, ground truth {dx:.3f} m'
    assert walk_run['odom_updates'] == walk_run['steps'] + 1, 'the odometry missed joint samples'


def test_bag_has_types_and_counts(walk_run):
    from crawler_bringup.bag_common import read_summary
    s = read_summary(walk_run['bag'])
    n = walk_run['steps'] + 1      # samples published: the reset sample plus one per step
    expected_types = {'/joint_states': 'sensor_msgs/msg/JointState', '/clock': 'rosgraph_msgs/msg/Clock',
                      '/joint_commands': 'std_msgs/msg/Float64MultiArray', '/odom': 'nav_msgs/msg/Odometry',
                      '/ground_truth/odom': 'nav_msgs/msg/Odometry', '/gait_state': 'std_msgs/msg/Float64MultiArray',
                      '/cmd_vel': 'geometry_msgs/msg/Twist', '/leg_loss': 'std_msgs/msg/String',
                      '/safety_value': 'std_msgs/msg/Bool'}
    for topic, typ in expected_types.items():
        assert s.types.get(topic) == typ, f'{topic}: type {s.types.get(topic)} in the bag, expected {typ}'
    assert s.counts['/joint_states'] == n, f'joint_states: {s.counts["/joint_states"]} in the bag, {n} published'
    assert s.counts['/clock'] == n and s.counts['/ground_truth/odom'] == n, s.counts
    assert s.counts['/odom'] == n, 'one odometry estimate per joint sample'
    assert s.counts == walk_run['counts'], 'bag counts differ from what the recorder says it wrote'


def test_replay_into_odometry_reproduces_the_live_estimate(walk_run, ros_context):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    import rclpy
    from nav_msgs.msg import Odometry
    from crawler_bringup.bag_play import BagPlayer
    from crawler_msgs_py.ros import QOS_ESTIMATOR
    from crawler_odometry.node import LegOdometryNode
    live = _odom_poses(walk_run['bag'])
    odo = LegOdometryNode(context=ros_context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    # the estimator also reads the walking layer's gait_state (swing and lost legs, reflexes): replay it too
    player = BagPlayer(walk_run['bag'], topics=['joint_states', 'gait_state'], clock=True, context=ros_context,
                       log=lambda *_: None)
    sink = rclpy.create_node('odom_sink', context=ros_context)
    got = []
    sink.create_subscription(Odometry, 'odom', lambda m: got.append(
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position.x, m.pose.pose.position.y,
         m.pose.pose.orientation.z)), QOS_ESTIMATOR)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (odo, sink):
        ex.add_node(n)
    import time
    t_end = time.monotonic() + 10
    while player.publisher('joint_states').get_subscription_count() < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    sent = 0
    while (published := player.step()) is not None:      # as fast as the odometry takes them, every sample
        if not published[0].endswith('joint_states'):
            ex.spin_once(timeout_sec=0.0)
            continue
        sent += 1
        for _ in range(50):
            if odo.n_updates >= sent:
                break
            ex.spin_once(timeout_sec=0.0)
    t_end = time.monotonic() + 10
    while len(got) < len(live) and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    got = np.array(got)
    assert len(got) == len(live), f'replay gave {len(got)} estimates, the live run {len(live)}'
    err = np.abs(got - live).max(axis=0)
    assert err[0] < 1e-9, 'stamps differ'
    assert err[1:].max() < 1e-6, f'replayed odometry differs from the live estimate by {err[1:].max():.2e}'
    for n in (odo, sink, player):
        n.destroy_node()


def test_walking_layer_killed_and_restarted(ros_context, tmp_path):
    from crawler_bringup.command_script import CommandTimeline
    from crawler_bringup.demo import InProcessGraph
    tl = CommandTimeline.from_dict({'end_s': 10.0, 'commands': [
        {'t': 0.0, 'safety_value': True, 'cmd_vel': [0.06, 0.0, 0.0]}]}, 'walk')
    # a short lockstep timeout: without a walking layer the emulator must not wait long for answers
    g = InProcessGraph(ros_context, {'type': 'flat'}, tl, None, odometry=False,
                       hw_overrides={'lockstep_timeout_s': 0.005}, log=lambda *_: None)
    try:
        g.wait_ready()
        g.run_until(1.5)
        x_kill = g.hw.emu.ground_truth()['position'].copy()
        g.stop_walking()
        g.run_until(2.5)
        held = g.hw.emu.ground_truth()['position'].copy()
        assert g.hw.emu.command_state() == 'hold', \
            f'emulator must hold the robot when the commands stop, state {g.hw.emu.command_state()}'
        assert held[2] > 0.5 * x_kill[2], f'robot sagged from {x_kill[2]:.3f} to {held[2]:.3f} m while held'
        assert np.linalg.norm(held[:2] - x_kill[:2]) < 0.03, 'robot moved while held'
        g.start_walking()
        g.spin_for(0.5)   # discovery of the new node
        g.run_until(5.0)
        x_end = g.hw.emu.ground_truth()['position']
        assert g.hw.emu.command_state() != 'hold' and g.hw.emu.stats['resumes'] >= 1, \
            'emulator did not resume on the new command stream'
        assert x_end[0] - held[0] > 0.04, f'walking did not resume: moved {x_end[0] - held[0]:.3f} m'
    finally:
        g.close()
