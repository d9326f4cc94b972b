"""ROS side of the contract: QoS profiles and conversions between ROS messages and the layouts of ``layout``."""
import math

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


# joint_states / ground_truth publisher (reliable matches every reader); 1 s of samples, like /clock: a recorder that
# lags 0.1 s under load must not lose any (with 100 it lost single joint_states while /clock survived)
QOS_SENSOR_PUB = qos_stream(1000)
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


class SimClock:
    """A node's sim time without rclpy's Python /clock callback: from the stamps of the 1 kHz stream the node
    handles (``set``), or, with ``clock_topic``, from /clock taken as raw bytes.

    With ``use_sim_time`` rclpy's TimeSource subscribes ``/clock`` and runs a Python callback for every message
    (the message conversion, a Time object, a lock per clock): 1 kHz here, about 50 us of CPU per step in each
    node with the executor's dispatch (per-thread CPU from /proc, realtime graph). The emulator stamps each
    ``joint_states`` sample with the sim time of its step, which it published on ``/clock`` just before, so at
    every sample a node handles, a clock set from the stamps reads what /clock would; between two samples it
    stands still. A node that needs "now" while it may lag behind its input (the walking layer's late-sample
    check) takes ``clock_topic``: its own raw /clock subscription (the TimeSource's QoS: best effort, depth 1),
    one event per step still, but no message conversion; ``newest_s`` is the newest sim time received.
    ``use_sim_time`` keeps its meaning and stays settable at run time (``ros2 param set``): false -> the system
    clock (``active`` False), true -> sim time again.

    Only public rclpy API: the node's ``subscriptions`` (the TimeSource's is the other one of type
    rosgraph_msgs/Clock), ``destroy_subscription``, ``add_post_set_parameters_callback`` (the TimeSource
    subscribes again when use_sim_time becomes true) and ``ROSClock.set_ros_time_override``. The node tests check
    it against the installed rclpy (no /clock subscription left but this one, the clock reading the stamps)."""

    def __init__(self, node, clock_topic: bool = False):
        from rclpy.clock_type import ClockType
        from rclpy.time import Time as RclTime
        from rosgraph_msgs.msg import Clock
        self._node, self._clock, self._clock_type = node, node.get_clock(), Clock
        self._time, self._ros_time = RclTime, ClockType.ROS_TIME
        self._last_ns = -1
        self.newest_s = None
        self.active = bool(node.get_parameter('use_sim_time').value)
        self._sub = None
        if clock_topic:
            self._wire = wire('clock')
            self._sub = node.create_subscription(
                Clock, '/clock', self._on_clock,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=self._wire is not None)
        self._drop_time_source_subscription()
        node.add_post_set_parameters_callback(self._after_set_parameters)

    def _drop_time_source_subscription(self):
        for sub in list(self._node.subscriptions):
            if sub.msg_type is self._clock_type and sub is not self._sub:
                self._node.destroy_subscription(sub)

    def _after_set_parameters(self, params):
        for p in params:
            if p.name == 'use_sim_time':
                self.active = bool(p.value)
                self._drop_time_source_subscription()

    def _on_clock(self, msg):
        if isinstance(msg, bytes):
            values = self._wire.decode(msg)
            if values is None:
                msg = deserialize(msg, self._clock_type)
            else:
                self.set(values['stamp'])
                return
        self.set(stamp_to_s(msg.clock))

    def set(self, stamp_s: float):
        """Sim time is ``stamp_s`` from now on (a sample stamped so is handled, or /clock said so)."""
        self.newest_s = stamp_s
        ns = int(round(stamp_s * 1e9))
        if ns != self._last_ns and ns >= 0:
            self._last_ns = ns
            self._clock.set_ros_time_override(self._time(nanoseconds=ns, clock_type=self._ros_time))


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


def decode_joint_state(msg, require_effort: bool = True) -> JointSample:
    """JointState, or its serialised bytes (a raw subscription), -> JointSample (reordered into contract order);
    MessageError on any violation. Bytes of the emulator's fixed layout are read in place (``wire``)."""
    if isinstance(msg, bytes):
        codec = wire('joint_states')
        values = codec.decode(msg) if codec is not None else None
        if values is not None:
            p, v, e = values['position'], values['velocity'], values['effort']
            # fresh arrays in contract order; a NaN/inf makes the sum non-finite (and so may an overflow): then
            # the full check names what is wrong
            if math.isfinite(p.sum() + v.sum() + e.sum()):
                return JointSample(values['stamp'], p.reshape(6, 3), v.reshape(6, 3), e.reshape(6, 3))
            return validate_joint_arrays(JOINT_NAMES, p, v, e, require_effort, values['stamp'])
        msg = deserialize(msg, JointState)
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


# --------------------------------------------------------------------------- 1 kHz wire codecs
class WireError(RuntimeError):
    """rclpy's serialisation does not match the fixed layout a FixedWire found (the caller uses messages)."""


def _stamp_parts(t: float):
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


class _quiet_stderr:
    """File descriptor 2 to /dev/null for a moment (C code printing to stderr)."""

    def __enter__(self):
        import os
        import sys
        sys.stderr.flush()
        self._saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)

    def __exit__(self, *exc):
        import os
        os.dup2(self._saved, 2)
        os.close(self._saved)


class FixedWire:
    """One message type as serialised CDR bytes with a layout that never changes between messages (the same
    names, frame ids and array lengths): the 1 kHz topics of the contract. Only the stamps and float64 arrays
    (``slots``) change; they are written into / read from a template at offsets found once by probing rclpy's own
    serialisation (``rclpy.serialization``), and checked against it at construction (``WireError`` if they do not
    match, e.g. another rmw's encoding). Publishing the bytes (``Publisher.publish`` takes bytes) and taking raw
    messages skip rclpy's per-message conversion between Python and C: measured 33 -> 10 us per JointState
    publish with one subscriber, and no Python message object per received sample.

    ``make_msg(values)`` builds the message from ``{slot: value}`` (a stamp slot: seconds; an array slot: float64
    values); ``slots``: ``{name: n}`` with n the number of float64 values, 0 for a builtin_interfaces/Time stamp.
    ``decode`` returns None for bytes of another layout (another name order, frame id or array length; CDR padding
    is not compared): the caller deserialises those into a message and takes its ordinary path.
    """

    def __init__(self, msg_type, make_msg, slots: dict):
        import struct
        from rclpy.serialization import deserialize_message, serialize_message
        self.msg_type, self._make, self._serialize = msg_type, make_msg, serialize_message
        self._pack, self._unpack = struct.Struct('<iI').pack_into, struct.Struct('<iI').unpack_from
        probe = {}
        for k, (name, n) in enumerate(slots.items()):
            probe[name] = (4096.0 + 17 * k + 0.123456789 if n == 0
                           else 1.0e5 + 1.0e3 * k + np.arange(n) + 0.0625)
        raw = serialize_message(make_msg(probe))
        self._template = bytearray(raw)
        self._slots = []        # (name, n, offset, length in bytes)
        for name, n in slots.items():
            pattern = (struct.pack('<iI', *_stamp_parts(probe[name])) if n == 0
                       else np.asarray(probe[name], '<f8').tobytes())
            off = raw.find(pattern)
            if off < 0 or raw.find(pattern, off + 1) >= 0:
                raise WireError(f'{msg_type.__name__}: slot {name!r} not found once in the serialised probe')
            self._slots.append((name, n, off, len(pattern)))
        self._slots.sort(key=lambda s: s[2])
        self._views = {name: np.frombuffer(self._template, '<f8', n, off) for name, n, off, _ in self._slots if n}
        # The bytes outside the slots that a reader looks at: CDR padding is left uninitialised by the serialiser,
        # so a byte counts only if changing it changes the deserialised message (probed once per process:
        # 0.1 s for JointState).
        in_slot = np.zeros(len(raw), bool)
        for _, _, off, length in self._slots:
            in_slot[off:off + length] = True
        reference = deserialize_message(raw, msg_type)
        with _quiet_stderr():     # the deserialiser prints every malformed probe (a flipped length) to stderr
            significant = [int(i) for i in np.flatnonzero(~in_slot) if self._matters(raw, int(i), reference)]
        self._sig_index = np.array(significant, np.intp)
        self._sig_bytes = np.frombuffer(raw, np.uint8)[self._sig_index].copy()
        # The padding of the template zeroed: every process encodes the same bytes, so a reader of this wire
        # compares the bytes between the slots as a few slices (about 1 us) before the byte-wise check
        padding = np.ones(len(raw), bool)
        padding[self._sig_index] = False
        padding[in_slot] = False
        self._template[:] = np.where(padding, 0, np.frombuffer(raw, np.uint8)).astype(np.uint8).tobytes()
        edges = [0] + [e for _, _, off, length in self._slots for e in (off, off + length)] + [len(raw)]
        self._gaps = [(a, b, bytes(self._template[a:b])) for a, b in zip(edges[::2], edges[1::2]) if b > a]
        self._check(slots)

    def _matters(self, raw: bytes, i: int, reference) -> bool:
        from rclpy.serialization import deserialize_message
        flipped = bytearray(raw)
        flipped[i] ^= 0xFF
        try:
            return deserialize_message(bytes(flipped), self.msg_type) != reference
        except Exception:     # a length or string byte: the message no longer parses
            return True

    def _check(self, slots):
        from rclpy.serialization import deserialize_message
        rng = np.random.default_rng(7)
        values = {name: (float(rng.uniform(0, 1e4)) if n == 0 else rng.standard_normal(n)) for name, n in
                  slots.items()}
        expected = self._make(values)
        if deserialize_message(self.encode(**values), self.msg_type) != expected:
            raise WireError(f'{self.msg_type.__name__}: the template encoding differs from rclpy serialisation')
        back = self.decode(self._serialize(expected))
        if back is None or self._make(back) != expected:
            raise WireError(f'{self.msg_type.__name__}: decoding rclpy serialisation failed')

    def encode(self, **values) -> bytes:
        """Serialised message with the given slot values (stamps in seconds, arrays flattened)."""
        buf = self._template
        for name, n, off, _ in self._slots:
            if n:
                self._views[name][:] = np.ravel(values[name])
            else:
                self._pack(buf, off, *_stamp_parts(values[name]))
        return bytes(buf)

    def decode(self, raw: bytes):
        """{slot: value} (stamps in seconds, arrays as fresh float64 arrays), or None for another layout."""
        if len(raw) != len(self._template):
            return None
        if not all(raw[a:b] == expected for a, b, expected in self._gaps) and not (
                np.frombuffer(raw, np.uint8)[self._sig_index] == self._sig_bytes).all():
            return None
        out = {}
        for name, n, off, _ in self._slots:
            if n:
                out[name] = np.frombuffer(raw, '<f8', n, off).copy()
            else:
                sec, nsec = self._unpack(raw, off)
                out[name] = sec + nsec * 1e-9
        return out


def _joint_state_from(values):
    msg = JointState()
    msg.name = list(JOINT_NAMES)
    set_stamp(msg.header.stamp, values['stamp'])
    msg.position, msg.velocity, msg.effort = (np.asarray(values[k], float) for k in ('position', 'velocity',
                                                                                       'effort'))
    return msg


def _command_from(values):
    msg = Float64MultiArray()
    msg.layout.dim = _COMMAND_DIMS
    msg.data = np.asarray(values['data'], float)
    return msg


def _clock_from(values):
    from rosgraph_msgs.msg import Clock
    msg = Clock()
    set_stamp(msg.clock, values['stamp'])
    return msg


def _odometry_from(values, frame_id='odom'):
    from nav_msgs.msg import Odometry
    msg = Odometry()
    set_stamp(msg.header.stamp, values['stamp'])
    msg.header.frame_id, msg.child_frame_id = frame_id, 'base_link'
    pose, twist = np.asarray(values['pose'], float), np.asarray(values['twist'], float)
    pp, o = msg.pose.pose.position, msg.pose.pose.orientation
    pp.x, pp.y, pp.z, o.x, o.y, o.z, o.w = pose[:7].tolist()
    msg.pose.covariance = pose[7:]
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = twist[:6].tolist()
    msg.twist.covariance = twist[6:]
    return msg


_WIRES = {}


def wire(kind: str):
    """The FixedWire of a 1 kHz topic, built once per process, or None where rclpy's serialisation does not
    match the template (then every node uses messages, as before):
      - 'joint_states': JointState with the names JOINT_NAMES, empty frame id; slots stamp, position, velocity,
        effort (18 each);
      - 'joint_commands': Float64MultiArray with the contract's layout.dim; slot data (COMMAND_LENGTH values);
      - 'clock': rosgraph_msgs/Clock; slot stamp;
      - 'odom': nav_msgs/Odometry odom -> base_link; slots stamp, pose (position, orientation xyzw, 36 covariance
        values) and twist (linear, angular, 36 covariance values);
      - 'ground_truth': the same with world -> base_link."""
    if kind not in _WIRES:
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        make = {'joint_states': (JointState, _joint_state_from,
                                 {'stamp': 0, 'position': N_JOINTS, 'velocity': N_JOINTS, 'effort': N_JOINTS}),
                'joint_commands': (Float64MultiArray, _command_from, {'data': COMMAND_LENGTH}),
                'clock': (Clock, _clock_from, {'stamp': 0}),
                'odom': (Odometry, _odometry_from, {'stamp': 0, 'pose': 43, 'twist': 42}),
                'ground_truth': (Odometry, lambda values: _odometry_from(values, 'world'),
                                 {'stamp': 0, 'pose': 43, 'twist': 42})}[kind]
        try:
            _WIRES[kind] = FixedWire(*make)
        except WireError:
            _WIRES[kind] = None
    return _WIRES[kind]


def deserialize(raw: bytes, msg_type):
    """A raw message (bytes) as a message object (the path for bytes a FixedWire does not recognise)."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(raw, msg_type)


__all__ = [n for n in dir() if not n.startswith('_')] + ['COMMAND_LENGTH', 'COMMAND_STAMP_INDEX', 'MessageError']
