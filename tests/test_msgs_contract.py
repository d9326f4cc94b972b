"""crawler_msgs_py: round trips of every payload of the contract, and clear errors on malformed input."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crawler_msgs_py import layout as L


def _cmd(seed=0):
    rng = np.random.default_rng(seed)
    return L.JointCommand(position=rng.uniform(-1, 1, (6, 3)), velocity=rng.uniform(-1, 1, (6, 3)),
                          stiffness=rng.uniform(0, 16, (6, 3)), damping=rng.uniform(0, 0.5, (6, 3)),
                          torque_ff=rng.uniform(-0.5, 0.5, (6, 3)), answers_stamp_s=12.345)


def test_joint_names_and_legs():
    assert L.JOINT_NAMES[0] == 'L1_j1' and L.JOINT_NAMES[-1] == 'R3_j3' and len(L.JOINT_NAMES) == 18
    assert ('L1', 'L2') in L.NEIGHBOUR_PAIRS and ('L1', 'R1') in L.NEIGHBOUR_PAIRS and len(L.NEIGHBOUR_PAIRS) == 7


def test_joint_command_round_trip_and_layout():
    cmd = _cmd()
    a = cmd.to_array()
    assert a.shape == (L.COMMAND_LENGTH,)
    # documented layout: data[5*j + f], j in JOINT_NAMES order
    j = L.JOINT_NAMES.index('R2_j3')
    assert a[5 * j + L.COMMAND_FIELDS.index('stiffness')] == cmd.stiffness[4, 2]
    back = L.JointCommand.from_array(a)
    for f in L.COMMAND_FIELDS:
        assert np.array_equal(getattr(back, f), getattr(cmd, f)), f
    assert back.answers_stamp_s == 12.345


@pytest.mark.parametrize('mutate, match', [
    (lambda a: a[:-1], 'values, expected 91'),
    (lambda a: np.r_[a, 0.0], 'values, expected 91'),
    (lambda a: np.where(np.arange(a.size) == 3, np.nan, a), 'non-finite'),
    (lambda a: np.where(np.arange(a.size) == 2, -1.0, a), 'negative gain'),
    (lambda a: np.where(np.arange(a.size) == 2, 1e6, a), 'exceeds'),
])
def test_malformed_joint_commands_raise_clear_errors(mutate, match):
    with pytest.raises(L.MessageError, match=match):
        L.JointCommand.from_array(mutate(_cmd().to_array()))


def test_joint_state_reordering_and_errors():
    names = list(reversed(L.JOINT_NAMES))
    pos = np.arange(18.0)
    s = L.validate_joint_arrays(names, pos, pos, pos)
    assert s.position[0, 0] == 17.0, 'values must be reordered into contract order'
    with pytest.raises(L.MessageError, match='unknown joint name'):
        L.validate_joint_arrays(['X_j1'] + list(L.JOINT_NAMES[1:]), pos, pos, pos)
    with pytest.raises(L.MessageError, match='17 names'):
        L.validate_joint_arrays(L.JOINT_NAMES[:17], pos[:17], pos[:17], pos[:17])
    with pytest.raises(L.MessageError, match='effort has 0 values'):
        L.validate_joint_arrays(L.JOINT_NAMES, pos, pos, [])
    bad = pos.copy()
    bad[4] = math.inf
    with pytest.raises(L.MessageError, match='non-finite'):
        L.validate_joint_arrays(L.JOINT_NAMES, bad, pos, pos)
    dup = list(L.JOINT_NAMES)
    dup[1] = dup[0]
    with pytest.raises(L.MessageError, match='duplicate'):
        L.validate_joint_arrays(dup, pos, pos, pos)


def test_leg_loss_encoding():
    assert L.encode_leg_loss(['R2', 'L1']) == 'L1,R2'
    assert L.decode_leg_loss(' l1, R2 ') == ('L1', 'R2')
    assert L.decode_leg_loss('') == ()
    with pytest.raises(L.MessageError, match="unknown leg 'L4'"):
        L.decode_leg_loss('L1,L4')
    with pytest.raises(L.MessageError):
        L.encode_leg_loss(['foo'])


def test_gait_state_round_trip_and_errors():
    g = L.GaitState()
    g.legs['R3']['phase'] = 1.0
    g.legs['R3']['pep_radius_m'] = 0.045
    g.globals['central_stop'] = 1.0
    back = L.GaitState.from_array(g.to_array())
    assert back.phase('R3') == 'swing' and back.legs['R3']['pep_radius_m'] == 0.045
    assert back.globals['central_stop'] == 1.0
    with pytest.raises(L.MessageError, match='expected'):
        L.GaitState.from_array(np.zeros(3))
    a = g.to_array()
    a[0] = 7.0
    with pytest.raises(L.MessageError, match='phase code'):
        L.GaitState.from_array(a)


def test_polygon_helpers():
    sq = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    assert L.point_in_polygon(0, 0, sq) and not L.point_in_polygon(2, 0, sq)
    with pytest.raises(L.MessageError, match='>= 3'):
        L.validate_polygon([(0, 0), (1, 1)])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=120))
def test_fuzz_command_decoder_never_fails_unclearly(values):
    try:
        cmd = L.JointCommand.from_array(values)
    except L.MessageError:
        return
    assert np.all(np.isfinite(cmd.to_array()))


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_fuzz_leg_loss_decoder(text):
    try:
        legs = L.decode_leg_loss(text)
    except L.MessageError:
        return
    assert set(legs) <= set(L.LEGS)


def test_ros_round_trips():
    from crawler_msgs_py import ros as R
    cmd = _cmd(1)
    back = R.decode_joint_command(R.encode_joint_command(cmd))
    assert np.allclose(back.to_array(), cmd.to_array())
    js = R.make_joint_state(1.234, np.ones((6, 3)), np.zeros((6, 3)), np.full((6, 3), 0.3))
    s = R.decode_joint_state(js)
    assert s.stamp_s == pytest.approx(1.234) and s.effort[5, 2] == pytest.approx(0.3)
    poly = np.array([[0.09, 0.0], [0.0, 0.09], [-0.09, 0.0], [0.0, -0.09]])
    assert np.allclose(R.decode_envelope(R.encode_envelope(poly)), poly, atol=1e-7)
    assert R.decode_twist(R.make_twist(0.04, 0.01, 0.1)) == pytest.approx((0.04, 0.01, 0.1))
    t = R.make_twist(float('nan'))
    with pytest.raises(L.MessageError):
        R.decode_twist(t)
    assert R.stamp_to_s(R.s_to_stamp(12.000999)) == pytest.approx(12.000999, abs=1e-9)
    d = R.diagnostics_to_dict(R.make_diagnostics(1.0, [('hw_sim: loop', 1, 'late', {'overruns': 3})]))
    assert d['hw_sim: loop']['level'] == 1 and d['hw_sim: loop']['overruns'] == '3'


def test_fixed_wire_bytes_are_the_messages_rclpy_serialises():
    """The 1 kHz topics travel as bytes of a fixed layout (crawler_msgs_py.ros.wire): a subscriber that
    deserialises them gets exactly the message, and bytes of any other layout are recognised as such."""
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from crawler_msgs_py import ros as R
    rng = np.random.default_rng(3)
    js_wire, cmd_wire, clock_wire = R.wire('joint_states'), R.wire('joint_commands'), R.wire('clock')
    assert None not in (js_wire, cmd_wire, clock_wire), 'rclpy serialisation no longer matches a fixed layout'
    for t in (0.0, 0.001, 12.345, 3599.999):
        p, v, e = rng.standard_normal((3, 6, 3))
        msg = deserialize_message(js_wire.encode(stamp=t, position=p, velocity=v, effort=e), JointState)
        assert msg == R.make_joint_state(t, p, v, e), f'encoded joint_states at {t} s differ from the message'
        s = R.decode_joint_state(serialize_message(msg))
        assert s.stamp_s == pytest.approx(t, abs=1e-9) and np.array_equal(s.effort, e), 'decoded bytes differ'
        c = deserialize_message(clock_wire.encode(stamp=t), Clock)
        assert R.stamp_to_s(c.clock) == pytest.approx(t, abs=1e-9), 'encoded /clock differs'
        cmd = _cmd(int(t))
        raw = cmd_wire.encode(data=cmd.to_array())
        assert deserialize_message(raw, Float64MultiArray) == R.encode_joint_command(cmd), 'command bytes differ'
        assert np.array_equal(cmd_wire.decode(raw)['data'], cmd.to_array()), 'command bytes not read back'
    # CDR padding is not part of the message: bytes that differ from the template only there are still read in
    # place (another serialiser may leave it uninitialised), and any other byte is a different message
    raw = js_wire.encode(stamp=2.5, position=p, velocity=v, effort=e)
    reference = deserialize_message(raw, JointState)
    for i in range(len(raw)):
        flipped = bytearray(raw)
        flipped[i] ^= 0xFF
        try:
            same = deserialize_message(bytes(flipped), JointState) == reference
        except Exception:   # a length byte: no longer parses
            same = False
        if same:
            back = js_wire.decode(bytes(flipped))
            assert back is not None and np.array_equal(back['effort'], np.ravel(e)), f'padding byte {i} refused'
            break
    else:
        pytest.fail('no padding byte found in the JointState bytes')
    # another name order, frame id or length: not the fixed layout; decode_joint_state reorders it as a message
    msg = R.make_joint_state(1.5, np.arange(18.0), np.zeros(18), np.ones(18))
    msg.name = list(reversed(msg.name))
    assert js_wire.decode(serialize_message(msg)) is None, 'reversed names taken for the fixed layout'
    s = R.decode_joint_state(serialize_message(msg))
    assert s.position.reshape(18)[0] == 17.0, 'bytes of another name order were not reordered'
    msg = R.make_joint_state(1.5, np.zeros(18), np.zeros(18), np.ones(18))
    msg.header.frame_id = 'base_link'
    assert js_wire.decode(serialize_message(msg)) is None, 'another frame id taken for the fixed layout'
    msg.velocity = []
    assert R.decode_joint_state(serialize_message(msg)).velocity.shape == (6, 3), 'no velocity: zeros expected'
    short = Float64MultiArray(data=[0.0] * 90)
    assert cmd_wire.decode(serialize_message(short)) is None, 'a 90-value command taken for the fixed layout'
    with pytest.raises(L.MessageError):
        R.decode_joint_state(js_wire.encode(stamp=1.0, position=np.full(18, np.nan), velocity=np.zeros(18),
                                            effort=np.zeros(18)))


def test_fixed_wire_odometry_is_the_message():
    """odom travels as bytes of its fixed layout: a subscriber deserialises exactly the estimate's message."""
    from rclpy.serialization import deserialize_message
    from nav_msgs.msg import Odometry
    from crawler_msgs_py import ros as R
    w = R.wire('odom')
    assert w is not None, 'rclpy serialisation of Odometry no longer matches a fixed layout'
    rng = np.random.default_rng(5)
    pose, twist = rng.standard_normal(43), rng.standard_normal(42)
    m = deserialize_message(w.encode(stamp=7.25, pose=pose, twist=twist), Odometry)
    assert (m.header.frame_id, m.child_frame_id) == ('odom', 'base_link'), 'frames of odom changed'
    assert R.stamp_to_s(m.header.stamp) == pytest.approx(7.25, abs=1e-9)
    p, o = m.pose.pose.position, m.pose.pose.orientation
    assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == pose[:7].tolist(), 'pose values moved'
    assert np.array_equal(m.pose.covariance, pose[7:]) and np.array_equal(m.twist.covariance, twist[6:])
    t = m.twist.twist
    assert [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z] == twist[:6].tolist()
    g = deserialize_message(R.wire('ground_truth').encode(stamp=1.0, pose=pose, twist=twist), Odometry)
    assert (g.header.frame_id, g.child_frame_id) == ('world', 'base_link'), 'frames of ground_truth/odom changed'
