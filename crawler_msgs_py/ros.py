"""ROS side of the contract: QoS profiles and conversions between ROS messages and the layouts of ``layout``."""

import numpy as np
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonStamped, Twist, TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .layout import (COMMAND_FIELDS, COMMAND_LENGTH, COMMAND_STAMP_INDEX, GAIT_LEG_FIELDS, JOINT_NAMES,
                     LEGS, N_JOINTS, GaitState, JointCommand, JointSample, MessageError, validate_joint_arrays,
                     validate_polygon, validate_twist)


# --------------------------------------------------------------------------- QoS (REP-2003 spirit)
def qos_stream(depth: int) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: sensor streams. Controllers take a small depth (newest
    sample), estimators and recorders a large one (every sample: 2000 at 1 kHz, see DESIGN.md)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def qos_latched() -> QoSProfile:
    """Reliable, transient-local, depth 1: state topics a late joiner must receive (safety_value, leg_loss,
    velocity_envelope/*)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


QOS_SENSOR_PUB = qos_stream(100)       # joint_states / ground_truth publisher (reliable matches every reader)
QOS_CONTROLLER = qos_stream(10)        # walking layer reading joint_states, emulator reading commands
QOS_ESTIMATOR = qos_stream(2000)       # odometry and bag recorder: every sample
QOS_COMMAND = qos_stream(100)        # 1 kHz command stream: a lagging recorder must not lose any
QOS_CLOCK_PUB = qos_stream(1000)       # 1 s of /clock: a recorder lagging under load must not lose samples
QOS_DEFAULT = qos_stream(10)
QOS_LATCHED = qos_latched()
# what `ros2 topic pub` and most nodes offer (reliable, volatile); a subscription asking for transient-local never
# matches such a publisher, so state topics are also read with this profile (see StateSubscription)
QOS_STATE_VOLATILE = qos_stream(1)


class StateSubscription:
    """A state topic (safety_value, leg_loss) read with both durabilities, each message handled once.

    The transient-local subscription gets the current latched state from transient-local publishers (also after
    the reader restarts); the volatile one matches every reliable publisher, e.g. ``ros2 topic pub --once`` with
    its default QoS. A transient-local publisher reaches both, so a message equal to one the other subscription
    delivered within ``window_s`` is that message's copy and dropped (DDS delivers each publisher's messages in
    order, so the copies are matched oldest first)."""

    def __init__(self, node, msg_type, topic: str, callback, window_s: float = 0.5):
        import collections
        self._callback = callback
        self._window_s = float(window_s)
        self._unmatched = (collections.deque(maxlen=32), collections.deque(maxlen=32))
        self.subscriptions = tuple(
            node.create_subscription(msg_type, topic, (lambda msg, lane=lane: self.receive(lane, msg)), qos)
            for lane, qos in enumerate((QOS_LATCHED, QOS_STATE_VOLATILE)))

    def receive(self, lane: int, msg):
        """Handle ``msg`` from subscription ``lane`` (0 transient-local, 1 volatile); returns whether it was
        passed on (False: the copy of a message already handled)."""
        import time
        now = time.monotonic()
        other = self._unmatched[1 - lane]
        while other and now - other[0][1] > self._window_s:
            other.popleft()
        for k, (m, _) in enumerate(other):
            if m == msg:
                for _ in range(k + 1):
                    other.popleft()
                return False
        self._unmatched[lane].append((msg, now))
        self._callback(msg)
        return True


# --------------------------------------------------------------------------- time
def stamp_to_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def set_stamp(stamp: Time, t: float) -> Time:
    """Write ``t`` seconds into an existing stamp (1 kHz paths reuse their messages); returns it."""
    ns = int(round(t * 1e9))
    stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    return stamp


def s_to_stamp(t: float) -> Time:
    return set_stamp(Time(), t)


# --------------------------------------------------------------------------- joint states
def make_joint_state(stamp_s: float, position, velocity, effort, msg: JointState = None) -> JointState:
    """(6, 3) arrays in contract order -> JointState (reuses ``msg`` when given: the name list is set once)."""
    if msg is None:
        msg = JointState()
        msg.name = list(JOINT_NAMES)
    msg.header.stamp = s_to_stamp(stamp_s)
    msg.position = np.asarray(position, float).reshape(N_JOINTS)
    msg.velocity = np.asarray(velocity, float).reshape(N_JOINTS)
    msg.effort = np.asarray(effort, float).reshape(N_JOINTS)
    return msg


def decode_joint_state(msg: JointState, require_effort: bool = True) -> JointSample:
    """JointState -> JointSample (reordered into contract order); MessageError on any violation."""
    return validate_joint_arrays(msg.name, msg.position, msg.velocity, msg.effort, require_effort,
                                 stamp_to_s(msg.header.stamp))


# --------------------------------------------------------------------------- joint commands
def _dims(*pairs):
    out, stride = [], 1
    sizes = [s for _, s in pairs]
    strides = []
    for s in reversed(sizes):
        stride *= s
        strides.insert(0, stride)
    for (label, size), st in zip(pairs, strides):
        out.append(MultiArrayDimension(label=label, size=size, stride=st))
    return out


_COMMAND_DIMS = _dims(('joints', N_JOINTS), ('fields', len(COMMAND_FIELDS)))
_GAIT_DIMS = _dims(('legs', len(LEGS)), ('leg_fields', len(GAIT_LEG_FIELDS)))


def encode_joint_command(cmd: JointCommand) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = _COMMAND_DIMS
    msg.data = cmd.to_array()
    return msg


def decode_joint_command(msg: Float64MultiArray) -> JointCommand:
    return JointCommand.from_array(msg.data)


# --------------------------------------------------------------------------- gait state
def encode_gait_state(state: GaitState) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = _GAIT_DIMS
    msg.data = state.to_array()
    return msg


def decode_gait_state(msg: Float64MultiArray) -> GaitState:
    return GaitState.from_array(msg.data)


# --------------------------------------------------------------------------- cmd_vel
def decode_twist(msg) -> tuple:
    """Twist or TwistStamped -> (vx, vy, wz); MessageError on NaN/inf."""
    t = msg.twist if isinstance(msg, TwistStamped) else msg
    if not isinstance(t, Twist):
        raise MessageError(f'cmd_vel: expected Twist or TwistStamped, got {type(msg).__name__}')
    return validate_twist(t.linear.x, t.linear.y, t.angular.z)


def make_twist(vx: float, vy: float = 0.0, wz: float = 0.0) -> Twist:
    t = Twist()
    t.linear.x, t.linear.y, t.angular.z = float(vx), float(vy), float(wz)
    return t


# --------------------------------------------------------------------------- envelope
def encode_envelope(points, frame_id='base_link', stamp_s=0.0) -> PolygonStamped:
    """(N, 2) feasible command polygon -> PolygonStamped (x, y = the plane's two command axes, z = 0)."""
    pts = validate_polygon(points)
    msg = PolygonStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = s_to_stamp(stamp_s)
    msg.polygon.points = [Point32(x=float(x), y=float(y), z=0.0) for x, y in pts]
    return msg


def decode_envelope(msg: PolygonStamped) -> np.ndarray:
    return validate_polygon([(p.x, p.y) for p in msg.polygon.points])


# --------------------------------------------------------------------------- diagnostics
def make_diagnostics(stamp_s: float, statuses):
    """statuses: iterable of (name, level, message, {key: value}) -> diagnostic_msgs/DiagnosticArray; level 0 OK,
    1 WARN, 2 ERROR, 3 STALE."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    arr = DiagnosticArray()
    arr.header.stamp = s_to_stamp(stamp_s)
    for name, level, message, values in statuses:
        st = DiagnosticStatus(level=bytes([int(level)]), name=str(name), message=str(message),
                              hardware_id='dlr_crawler')
        st.values = [KeyValue(key=str(k), value=(f'{v:.6g}' if isinstance(v, float) else str(v)))
                     for k, v in values.items()]
        arr.status.append(st)
    return arr


def diagnostics_to_dict(msg) -> dict:
    """DiagnosticArray -> {status name: {'level': int, 'message': str, key: value...}} (tests, tools)."""
    out = {}
    for st in msg.status:
        level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
        d = {'level': level, 'message': st.message}
        d.update({kv.key: kv.value for kv in st.values})
        out[st.name] = d
    return out


__all__ = [n for n in dir() if not n.startswith('_')] + ['COMMAND_LENGTH', 'COMMAND_STAMP_INDEX', 'MessageError']
