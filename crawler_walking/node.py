"""ROS 2 node ``walking_layer``: the WalkingController behind the topics of the contract (DESIGN.md).

Event-driven: every ``joint_states`` sample is answered by one ``joint_commands`` message (impedance set-points,
``answers_stamp_s`` = the sample's stamp). In: ``cmd_vel`` (Twist, or TwistStamped with ``twist_stamped``),
``safety_value`` (Bool, latched), ``leg_loss`` (String, latched). Out: ``gait_state``, ``velocity_envelope/*``
(latched, republished on every leg-loss change), ``leg_loss/detected`` (latched: what the failure detector
decided), ``diagnostics`` and ``walking/markers`` (AEP/PEP circles, support polygon, projected COM).

Parameters: every key of params/walking.yaml (sections coordination, weights, leg_loss, trajectory, body,
contact, reflexes, commands, failure_detection, safety) as ``section.key``, plus the node's own; validated at
start (one clear error naming the parameter). use_sim_time defaults to true.
"""
import array
import math
import time

import numpy as np
from rclpy.node import Node
from rclpy.publisher import Publisher

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PolygonStamped, Twist, TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, String
from visualization_msgs.msg import Marker, MarkerArray

from crawler_description.robot_params import ROBOT_SCHEMA, declare_robot_model
from crawler_msgs_py.layout import (LEGS, N_JOINTS, JointCommand, JointSample, MessageError, Topics, decode_leg_loss,
                                    encode_leg_loss, joint_permutation)
from crawler_msgs_py.node_utils import (Param, ParameterError, checked_arguments, declare_and_validate, process_specs,
                                        run_node, use_sim_time_by_default)
from crawler_msgs_py.params import Schema, unflatten
from crawler_msgs_py.ros import (QOS_COMMAND, QOS_CONTROLLER, QOS_DEFAULT, QOS_LATCHED, SimClock,
                                 StateSubscription, decode_twist, deserialize, encode_envelope, encode_gait_state, encode_joint_command,
                                 make_diagnostics, s_to_stamp, stamp_to_s, wire)

from .controller import WalkingController, compile_kernels, load_walking_params
from .params_section import walking_specs

_LOG_PERIOD_S = 2.0
_LOGGED_EVENTS = frozenset(('leg_loss_detected', 'leg_lost', 'leg_recovered', 'clock_jump', 'command_timeout',
                            'search_failed', 'body_raise'))


def node_specs():
    return [
        Param('twist_stamped', False, 'cmd_vel is geometry_msgs/TwistStamped instead of Twist', read_only=True),
        Param('gait_state_period_s', 0.02, 'publish gait_state every this much sim time', 0.001, 10.0),
        Param('markers_period_s', 0.25, 'publish walking/markers every this much sim time (0 = off)', 0.0, 60.0),
        Param('diagnostics_period_s', 1.0, 'publish diagnostics every this much sim time', 0.05, 60.0),
    ]


def _listened(pub) -> bool:
    """Someone subscribes (a stand-in publisher without the query counts as listening)."""
    if isinstance(pub, Publisher):
        return pub.get_subscription_count() > 0
    return True


class _Throttle:
    def __init__(self, logger):
        self._logger, self._last = logger, {}

    def warn(self, key, text):
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= _LOG_PERIOD_S:
            self._logger.warning(text)
            self._last[key] = now


class WalkingLayerNode(Node):
    def __init__(self, context=None, parameter_overrides=None, **kw):
        super().__init__('walking_layer', context=context, parameter_overrides=parameter_overrides,
                         automatically_declare_parameters_from_overrides=False, **kw)
        use_sim_time_by_default(self)
        self._throttle = _Throttle(self.get_logger())
        # sim time from /clock as raw bytes (no Python message per step); "now" for the late-sample check
        self._sim_clock = SimClock(self, clock_topic=True)
        self.cfg = declare_and_validate(self, node_specs())
        params = unflatten(declare_and_validate(self, walking_specs(load_walking_params())))
        model = declare_robot_model(self)
        try:
            compile_kernels(model=model, params=params)
            self.wc = WalkingController(model=model, params=params)
        except ValueError as e:     # the rules between parameters (e.g. contact.support_stay_n <= enter)
            if isinstance(e, ParameterError):
                raise e.with_source('walking_layer parameters') from None
            raise ParameterError(str(e), source='walking_layer parameters') from None
        self.counters = {'joint_states': 0, 'rejected_joint_states': 0, 'rejected_cmd_vel': 0,
                         'rejected_leg_loss': 0, 'commands': 0}
        self._perm = None
        self._perm_names = None
        self._next_gait = self._next_markers = self._next_diag = -1.0
        self._last_stamp = None
        self._published_lost = None
        self._published_detected = None
        # publishers
        self.pub_cmd = self.create_publisher(Float64MultiArray, Topics.JOINT_COMMANDS, QOS_COMMAND)
        self._cmd_msg = encode_joint_command(JointCommand(*(np.zeros((6, 3)) for _ in range(5))))
        self._markers_period = float(self.cfg['markers_period_s'])
        self.pub_gait = self.create_publisher(Float64MultiArray, Topics.GAIT_STATE, QOS_DEFAULT)
        self.pub_env = {pl: self.create_publisher(PolygonStamped, Topics.envelope(pl), QOS_LATCHED)
                        for pl in Topics.ENVELOPE_PLANES}
        self.pub_detected = self.create_publisher(String, Topics.LEG_LOSS_DETECTED, QOS_LATCHED)
        self.pub_diag = self.create_publisher(DiagnosticArray, Topics.DIAGNOSTICS, QOS_DEFAULT)
        self.pub_markers = self.create_publisher(MarkerArray, Topics.MARKERS, QOS_DEFAULT)
        # subscriptions; the 1 kHz streams as bytes of their fixed layout (crawler_msgs_py.ros.wire)
        self._js_wire, self._cmd_wire = wire('joint_states'), wire('joint_commands')
        self.create_subscription(JointState, Topics.JOINT_STATES, self._on_joint_states, QOS_CONTROLLER,
                                 raw=self._js_wire is not None)
        twist_type = TwistStamped if self.cfg['twist_stamped'] else Twist
        self.create_subscription(twist_type, Topics.CMD_VEL, self._on_cmd_vel, QOS_DEFAULT)
        # state topics: latched state from transient-local publishers and `ros2 topic pub` (volatile) alike
        self._state_subs = (StateSubscription(self, Bool, Topics.SAFETY_VALUE, self._on_safety),
                            StateSubscription(self, String, Topics.LEG_LOSS, self._on_leg_loss))
        self._publish_envelope(0.0)
        self._publish_detected(force=True)
        self.get_logger().info(
            f'walking_layer ready: safety value {int(self.wc.safety_value)}, reflexes '
            f'{"on" if any(self.wc.reflexes_configured) else "off"}, envelope '
            f'{"loaded" if self.wc.envelope is not None else "missing (" + self.wc.envelope_error + ")"}')

    # ------------------------------------------------------------------ inputs
    def _decode(self, msg) -> JointSample:
        """Like crawler_msgs_py.ros.decode_joint_state, but a leg with NaN/inf values is passed on (the failure
        detector reports it as a sensor dropout); a message with every value invalid is rejected. ``msg``: a
        JointState or its serialised bytes (the fixed layout of the emulator read in place, any other deserialised)."""
        if isinstance(msg, bytes):
            values = self._js_wire.decode(msg)
            if values is not None:      # contract order already
                return self._checked(JointSample(values['stamp'], values['position'].reshape(6, 3),
                                                 values['velocity'].reshape(6, 3), values['effort'].reshape(6, 3)))
            msg = deserialize(msg, JointState)
        names = tuple(msg.name)
        if names != self._perm_names:
            self._perm = joint_permutation(names)
            self._perm_names = names
        arrs = []
        for label, a, required in (('position', msg.position, True), ('velocity', msg.velocity, False),
                                   ('effort', msg.effort, True)):
            a = np.asarray(a, float)
            if a.size == 0 and not required:
                a = np.zeros(N_JOINTS)
            if a.shape != (N_JOINTS,):
                raise MessageError(f'joint_states: {label} has {a.size} values, expected {N_JOINTS}')
            arrs.append(a[self._perm].reshape(6, 3))
        return self._checked(JointSample(stamp_to_s(msg.header.stamp), *arrs))

    @staticmethod
    def _checked(sample: JointSample) -> JointSample:
        if math.isfinite(sample.position.sum() + sample.effort.sum()):    # every value finite (the 1 kHz case)
            return sample
        if not (np.isfinite(sample.position).all(1) & np.isfinite(sample.effort).all(1)).any():
            raise MessageError('joint_states: no leg with finite position and effort values')
        return sample

    def _on_joint_states(self, msg: JointState):
        try:
            sample = self._decode(msg)
        except MessageError as e:
            self.counters['rejected_joint_states'] += 1
            self._throttle.warn('joint_states', f'rejected joint_states: {e}')
            return
        t = sample.stamp_s
        if self._last_stamp is not None and t < self._last_stamp - 1e-6:
            self.get_logger().warning(f'clock jumped backwards ({self._last_stamp:.3f} -> {t:.3f} s): '
                                      'the emulator restarted, resetting the walking layer')
            self._next_gait = self._next_markers = self._next_diag = -1.0
        self._last_stamp = t
        self.counters['joint_states'] += 1
        sim = self._sim_clock
        if sim.active and sim.newest_s is not None:    # handled long after its stamp: no evidence for the detector
            self.wc.detector.note_sample_lag(sim.newest_s - t)
        try:
            cmd = self.wc.step(sample)
        except Exception as e:   # never crash the robot's controller: hold the last command, report
            self.counters['rejected_joint_states'] += 1
            self._throttle.warn('step', f'walking layer step failed: {type(e).__name__}: {e}')
            return
        pub = self.pub_cmd
        if isinstance(pub, Publisher) and self._cmd_wire is not None:
            msg_out = self._cmd_wire.encode(data=cmd.to_array())
        elif isinstance(pub, Publisher):    # reused message: an rclpy publisher serialises it synchronously
            msg_out = self._cmd_msg
            # array.array is the message's own storage type: no per-value conversion (3x cheaper)
            msg_out.data = array.array('d', cmd.to_array().tobytes())
        else:                             # a stand-in (tests) may keep the object: a fresh one
            msg_out = encode_joint_command(cmd)
        pub.publish(msg_out)
        self.counters['commands'] += 1
        if self.wc.events:
            for ev in self.wc.drain_events():
                k = ev['kind']
                if k in _LOGGED_EVENTS:
                    self.get_logger().info(f'{k}: ' + ', '.join(f'{a}={b}' for a, b in ev.items() if a != 'kind'))
        if self.wc.lost != self._published_lost:
            self._publish_envelope(t)
        if self.wc.detected_lost != self._published_detected:
            self._publish_detected()
        # non-essential outputs: only at their periods and only when someone listens
        if t >= self._next_gait:
            self._next_gait = t + self.cfg['gait_state_period_s']
            if _listened(self.pub_gait):
                self.pub_gait.publish(encode_gait_state(self.wc.gait_state()))
        if self._markers_period > 0 and t >= self._next_markers:
            self._next_markers = t + self._markers_period
            if _listened(self.pub_markers):
                self.pub_markers.publish(self._markers(t))
        if t >= self._next_diag:
            self._next_diag = t + self.cfg['diagnostics_period_s']
            if _listened(self.pub_diag):
                self.pub_diag.publish(make_diagnostics(t, self.diagnostics()))

    def _on_cmd_vel(self, msg):
        try:
            vx, vy, wz = decode_twist(msg)
        except MessageError as e:
            self.counters['rejected_cmd_vel'] += 1
            self._throttle.warn('cmd_vel', f'rejected cmd_vel: {e}; keeping {self.wc.applied}')
            return
        applied = self.wc.set_command(vx, vy, wz)
        if applied != (vx, vy, wz):
            self._throttle.warn('cmd_scaled', f'cmd_vel ({vx:.3f}, {vy:.3f}, {wz:.3f}) outside the feasible '
                                f'envelope: applied ({applied[0]:.3f}, {applied[1]:.3f}, {applied[2]:.3f}) '
                                f'[{self.wc.command_params.envelope_mode}]')

    def _on_safety(self, msg: Bool):
        self.wc.set_safety_value(bool(msg.data))
        self.get_logger().info(f'safety value {int(bool(msg.data))}')

    def _on_leg_loss(self, msg: String):
        try:
            legs = decode_leg_loss(msg.data)
        except MessageError as e:
            self.counters['rejected_leg_loss'] += 1
            self._throttle.warn('leg_loss', f'rejected leg_loss: {e}')
            return
        try:
            self.wc.set_leg_loss(legs)
        except ValueError as e:   # e.g. all legs lost: refused, the robot keeps its state and stands
            self.counters['rejected_leg_loss'] += 1
            self.get_logger().error(f'rejected leg_loss {msg.data!r}: {e}')
            return
        self.get_logger().info(f'leg_loss: {",".join(legs) or "all legs functional"} -> lost {self.wc.lost}')
        if self.wc.lost != self._published_lost:
            self._publish_envelope(self._last_stamp or 0.0)

    # ------------------------------------------------------------------ outputs
    def _publish_envelope(self, t):
        self._published_lost = self.wc.lost
        env = self.wc.envelope
        if env is None:
            return
        for pl, pub in self.pub_env.items():
            try:
                pub.publish(encode_envelope(env.polygon(pl), 'base_link', t))
            except (MessageError, KeyError, ValueError) as e:
                self._throttle.warn('envelope', f'envelope plane {pl}: {e}')

    def _publish_detected(self, force=False):
        det = self.wc.detected_lost
        if force or det != self._published_detected:
            self._published_detected = det
            self.pub_detected.publish(String(data=encode_leg_loss(det)))
            if det:
                reasons = '; '.join(f'{l}: {self.wc.detector.reason[LEGS.index(l)]}' for l in det)
                then = ('too few functional legs left: central stop until leg_loss clears them'
                        if self.wc.below_minimum_legs else 'walking on without them')
                self.get_logger().warning(f'failure detector: leg(s) {",".join(det)} failed ({reasons}); {then}')

    def diagnostics(self):
        out = self.wc.diagnostics()
        c = self.counters
        lvl = 1 if (c['rejected_joint_states'] or c['rejected_cmd_vel'] or c['rejected_leg_loss']) else 0
        out.append(('walking_layer/input', lvl, 'rejected input' if lvl else 'ok', dict(c)))
        return out

    def _markers(self, t) -> MarkerArray:
        arr = MarkerArray()
        out = self.wc.out
        if out is None:
            return arr
        stamp = s_to_stamp(t)

        def mk(mid, ns, mtype, rgba, scale=0.002):
            m = Marker()
            m.header.frame_id = 'base_link'
            m.header.stamp = stamp
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.scale.x = m.scale.y = m.scale.z = scale
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            m.pose.orientation.w = 1.0
            return m
        ang = np.linspace(0, 2 * math.pi, 25)
        r_aep = float(self.wc.coord_params.r_aep_nom_m)
        for i, leg in enumerate(LEGS):
            c = out.pep_centres[i]
            for ns, r, rgba, mid in (('aep', r_aep, (0.1, 0.8, 0.1, 0.8), i),
                                     ('pep', float(out.pep_radius_m[i]), (0.9, 0.2, 0.1, 0.8), 10 + i)):
                m = mk(mid, ns, Marker.LINE_STRIP, rgba)
                m.points = [Point(x=float(c[0] + r * math.cos(a)), y=float(c[1] + r * math.sin(a)),
                                  z=float(c[2])) for a in ang]
                arr.markers.append(m)
        feet = np.asarray(out.foot_targets_body)
        st = np.flatnonzero(np.asarray(out.phase) == 0)
        m = mk(20, 'support_polygon', Marker.LINE_STRIP, (0.2, 0.4, 1.0, 0.9), 0.003)
        if len(st) >= 2:
            pts = feet[st, :2]
            ctr = pts.mean(axis=0)
            order = np.argsort(np.arctan2(pts[:, 1] - ctr[1], pts[:, 0] - ctr[0]))
            z = float(np.mean(feet[st, 2]))
            m.points = [Point(x=float(pts[k, 0]), y=float(pts[k, 1]), z=z) for k in list(order) + [order[0]]]
        arr.markers.append(m)
        com = mk(21, 'com', Marker.SPHERE, (1.0, 1.0, 0.0, 1.0), 0.012)
        com.pose.position.z = float(np.mean(feet[:, 2]))
        arr.markers.append(com)
        return arr


def parameter_schema() -> Schema:
    """Every parameter of the node (its own, walking.yaml's sections, robot.*, the process's); the command line
    is checked against it."""
    return Schema(node_specs() + walking_specs(load_walking_params()) + list(ROBOT_SCHEMA) + process_specs(),
                  name='walking_layer')


def main(args=None):
    # Process parameters executor (default events) and realtime_priority (default none; crawler-bringup sets
    # fifo in realtime mode: the walking layer closes the 1 kHz loop with the emulator, its process sleeps until a
    # sample arrives and must then run before the machine's other processes).
    return run_node(WalkingLayerNode, args, executor='events', realtime_priority='none',
                    check_args=checked_arguments(parameter_schema, 'walking_layer'))


if __name__ == '__main__':
    import sys
    sys.exit(main())
