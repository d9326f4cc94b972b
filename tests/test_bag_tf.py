"""The robot visible in a bag: /tf and /tf_static computed from the URDF reproduce the kinematics, and the demo's
bag carries robot_description, /tf_static (latched) and /tf, so Foxglove shows the robot walking."""
import argparse

import numpy as np
import pytest


def _chain(transforms, child):
    """4x4 pose of ``child`` in the root of (parent, child, xyz, quat) transforms."""
    from scipy.spatial.transform import Rotation
    by_child = {c: (p, xyz, q) for p, c, xyz, q in transforms}
    T = np.eye(4)
    while child in by_child:
        parent, xyz, q = by_child[child]
        A = np.eye(4)
        A[:3, :3] = Rotation.from_quat(q).as_matrix()
        A[:3, 3] = xyz
        T = A @ T
        child = parent
    return child, T


def test_tf_tree_from_the_urdf_reproduces_the_forward_kinematics():
    from crawler_bringup.bag_tf import UrdfTree
    from crawler_description.model import LEGS, default_model
    from crawler_description.urdf import urdf_string
    model = default_model()
    tree = UrdfTree(urdf_string(model))
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(model.q_min, model.q_max, size=(6, 3))
        angles = {f'{leg}_j{j + 1}': q[i, j] for i, leg in enumerate(LEGS) for j in range(3)}
        transforms = tree.static() + tree.moving(angles)     # j4 not given: it follows j3 (coupled 1:1)
        feet = model.fk(q)
        for i, leg in enumerate(LEGS):
            root, T = _chain(transforms, f'{leg}_foot')
            assert root == 'base_link', f'{leg}_foot does not hang from base_link but from {root}'
            assert np.allclose(T[:3, 3], feet[i], atol=1e-6), \
                f'{leg}: /tf puts the foot at {T[:3, 3]}, the kinematics at {feet[i]} (q = {q[i]})'


@pytest.mark.ros
def test_demo_bag_starts_with_the_first_message_and_carries_the_robot(tmp_path, monkeypatch):
    """The recorder is subscribed before the emulator steps: the bag starts at the first /clock and joint_states
    sample, and joint_commands answer every sample from the first one on (lockstep)."""
    pytest.importorskip('crawler_walking.node')
    from rosbags.rosbag2 import Reader
    from conftest import unique_domain_id
    from crawler_bringup.bag_common import read_messages
    from crawler_bringup.demo import DEFAULT_TERRAIN, run_course
    monkeypatch.setenv('ROS_DOMAIN_ID', str(unique_domain_id()))
    out = tmp_path / 'demo_output'
    run_course(argparse.Namespace(course='demo_course', duration=0.5, out=str(out), terrain=DEFAULT_TERRAIN),
               log=lambda *_: None)
    bag = out / 'bag'
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for _, _, m in read_messages(bag, ['/clock'])]
    js = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in read_messages(bag, ['/joint_states'])]
    cmd_t = [t for _, t, _ in read_messages(bag, ['/joint_commands'], deserialize=False)]
    assert clock[0] == 0 and js[0] == 0, f'recording misses the start: first /clock {clock[0]} ns, ' \
        f'first joint_states stamp {js[0]} ns'
    assert len(clock) == len(js) == 501, f'0.5 s at 1 kHz: {len(clock)} /clock, {len(js)} joint_states'
    assert cmd_t and cmd_t[0] <= 1_000_000 and len(cmd_t) >= len(js) - 2, \
        f'joint_commands start at {cmd_t[:1]} ns with {len(cmd_t)} messages for {len(js)} samples'
    for topic, msgtype in (('/robot_description', 'std_msgs/msg/String'), ('/tf', 'tf2_msgs/msg/TFMessage'),
                           ('/tf_static', 'tf2_msgs/msg/TFMessage')):
        assert topic in conns and conns[topic].msgtype == msgtype, \
            f'demo bag lacks {topic} ({msgtype}): has {sorted(conns)}'
    for topic in ('/robot_description', '/tf_static'):
        qos = conns[topic].ext.offered_qos_profiles
        assert qos and qos[0].durability.name == 'TRANSIENT_LOCAL', f'{topic} not latched in the bag: {qos}'
    urdf = [m.data for _, _, m in read_messages(bag, ['/robot_description'])]
    assert urdf and '<robot name="dlr_crawler">' in urdf[0], 'robot_description is not the Crawler URDF'
    static = [m for _, _, m in read_messages(bag, ['/tf_static'])]
    tfs = list(read_messages(bag, ['/tf']))
    odom = {t: m for _, t, m in read_messages(bag, ['/odom'])}
    assert len(tfs) >= 15, f'/tf at 50 Hz over 0.5 s expected, got {len(tfs)} messages'
    links = {c for c in urdf[0].split('"') if c.endswith(('_foot', '_link4'))}
    for _, t, m in tfs[-3:]:
        transforms = [(x.header.frame_id, x.child_frame_id,
                       np.array([x.transform.translation.x, x.transform.translation.y, x.transform.translation.z]),
                       np.array([x.transform.rotation.x, x.transform.rotation.y, x.transform.rotation.z,
                                 x.transform.rotation.w]))
                      for msg in (*static, m) for x in msg.transforms]
        for link in links:
            root, _ = _chain(transforms, link)
            assert root == 'odom', f'{link} not connected to odom in /tf + /tf_static (root {root})'
        body = next(x for x in m.transforms if x.child_frame_id == 'base_link')
        o = max((tt for tt in odom if tt <= t), default=None)
        assert o is not None and abs(body.transform.translation.x - odom[o].pose.pose.position.x) < 1e-9, \
            'odom -> base_link on /tf is not the recorded odometry'
