"""Hypothesis fuzzing of the crawler_msgs_py decoders and of the nodes' input paths: whatever arrives,
a decoder either returns a valid value or raises MessageError (a ValueError with a message), never anything else,
and the nodes' callbacks never raise. Extends tests/test_msgs_contract.py (the command and leg-loss decoders)."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from crawler_msgs_py.layout import JOINT_NAMES, LEGS, MessageError

FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                   st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf]))
NAMES = st.one_of(st.just(list(JOINT_NAMES)),
                  st.permutations(list(JOINT_NAMES)).map(list),
                  st.lists(st.one_of(st.sampled_from(JOINT_NAMES), st.text(max_size=8)), max_size=22))
ARRAYS = st.one_of(st.lists(FLOATS, min_size=18, max_size=18), st.lists(FLOATS, max_size=25))
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _js(names, pos, vel, eff, sec=0, nanosec=0):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.name = names
    m.position, m.velocity, m.effort = pos, vel, eff
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    return m


@FUZZ
@given(NAMES, ARRAYS, ARRAYS, ARRAYS, st.integers(-2 ** 31, 2 ** 31 - 1), st.integers(0, 999_999_999))
def test_fuzz_joint_state_decoder(names, pos, vel, eff, sec, nanosec):
    from crawler_msgs_py.ros import decode_joint_state
    msg = _js(names, pos, vel, eff, sec, nanosec)
    try:
        s = decode_joint_state(msg)
    except MessageError as e:
        assert str(e), 'MessageError without a message'
        return
    for a in (s.position, s.velocity, s.effort):
        assert a.shape == (6, 3) and np.all(np.isfinite(a)), 'decoded sample with a bad array'


@FUZZ
@given(st.lists(FLOATS, max_size=120))
def test_fuzz_gait_state_decoder(values):
    from std_msgs.msg import Float64MultiArray
    from crawler_msgs_py.layout import GAIT_LEG_FIELDS, GAIT_STATE_LENGTH, LEGS
    from crawler_msgs_py.ros import decode_gait_state
    n = len(GAIT_LEG_FIELDS)
    valid = (len(values) == GAIT_STATE_LENGTH
             and all(values[i * n + GAIT_LEG_FIELDS.index('phase')] in (0.0, 1.0, 2.0) for i in range(6)))
    try:
        state = decode_gait_state(Float64MultiArray(data=values))
    except MessageError as e:
        assert not valid, f'a valid gait_state was rejected: {e}'
        assert 'gait_state' in str(e), f'the error does not name the message: {e}'
        return
    assert valid, f'an invalid gait_state ({len(values)} values) was accepted'
    assert np.array_equal(state.to_array(), np.asarray(values, float), equal_nan=True), \
        'decoding changed the values (encode(decode(x)) != x)'
    assert {state.phase(leg) for leg in LEGS} <= {'stance', 'swing', 'lost'}, 'unknown phase name'


@FUZZ
@given(FLOATS, FLOATS, FLOATS, FLOATS, FLOATS, FLOATS, st.booleans())
def test_fuzz_twist_decoder(vx, vy, vz, wx, wy, wz, stamped):
    from geometry_msgs.msg import Twist, TwistStamped
    from crawler_msgs_py.ros import decode_twist
    t = Twist()
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = vx, vy, vz, wx, wy, wz
    msg = TwistStamped(twist=t) if stamped else t
    try:
        out = decode_twist(msg)
    except MessageError as e:
        assert str(e)
        return
    assert all(math.isfinite(v) for v in out), f'decode_twist let a non-finite value through: {out}'


@FUZZ
@given(st.lists(st.tuples(FLOATS, FLOATS, FLOATS), max_size=12))
def test_fuzz_envelope_decoder(points):
    from geometry_msgs.msg import Point32, PolygonStamped
    from crawler_msgs_py.ros import decode_envelope
    msg = PolygonStamped()
    # Point32 holds float32: out-of-range doubles are an error of the sender's side, not ours
    pts = []
    for x, y, z in points:
        p = Point32()
        try:
            p.x, p.y, p.z = x, y, z
        except (ValueError, AssertionError, TypeError):
            continue
        pts.append(p)
    msg.polygon.points = pts
    try:
        a = decode_envelope(msg)
    except MessageError as e:
        assert str(e)
        return
    assert np.all(np.isfinite(np.asarray(a, float))), 'decoded envelope with NaN/inf'


@FUZZ
@given(st.lists(st.one_of(st.sampled_from(LEGS + tuple(l.lower() for l in LEGS)), st.text(max_size=5)),
                max_size=8), st.sampled_from([',', ', ', ';', ' ']))
def test_fuzz_leg_loss_decoder_lists(items, sep):
    from crawler_msgs_py.layout import decode_leg_loss
    try:
        legs = decode_leg_loss(sep.join(items))
    except MessageError as e:
        assert str(e)
        return
    assert set(legs) <= set(LEGS) and len(set(legs)) == len(legs), f'bad decode {legs}'


@pytest.fixture(scope='module')
def nodes():
    """walking_layer and leg_odometry with sinks instead of publishers (callbacks fed directly)."""
    import rclpy
    from rclpy.parameter import Parameter
    from conftest import unique_domain_id
    from crawler_odometry.node import LegOdometryNode
    from crawler_walking.node import WalkingLayerNode

    class Sink:
        def publish(self, m):
            pass
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    sim = [Parameter('use_sim_time', value=True)]
    wl = WalkingLayerNode(context=ctx, parameter_overrides=sim)
    od = LegOdometryNode(context=ctx, parameter_overrides=sim)
    for n, attrs in ((wl, ('pub_cmd', 'pub_gait', 'pub_diag', 'pub_markers', 'pub_detected')),
                     (od, ('pub_odom', 'pub_stage1', 'pub_diag'))):
        for a in attrs:
            setattr(n, a, Sink())
    od.pub_tf = None
    yield wl, od
    wl.destroy_node()
    od.destroy_node()
    rclpy.shutdown(context=ctx)


@pytest.mark.ros
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(NAMES, ARRAYS, ARRAYS, ARRAYS, st.integers(0, 100), st.integers(0, 999_999_999))
def test_fuzz_node_joint_state_callbacks_never_raise(nodes, names, pos, vel, eff, sec, nanosec):
    wl, od = nodes
    msg = _js(names, pos, vel, eff, sec, nanosec)
    wl._on_joint_states(msg)        # must not raise, whatever the content
    od._on_joint_state(msg)
