"""ROS 2 node ``leg_odometry``: a thin adapter around ``crawler_odometry.estimator.LegOdometry``.

In: ``joint_states`` (every sample, QOS_ESTIMATOR) and the walking layer's ``gait_state`` (lost legs, legs in
reflexes, reflex activations: ``LegOdometry.set_gait_state``, the same call the batch evaluation makes). Out:
``odom`` (nav_msgs/Odometry odom -> base_link, with covariance), ``odom/stage1`` (joint-angles-only estimate, for
comparison), ``/tf`` where tf2_msgs imports, and ``diagnostics`` (with the parameter set the estimator chose).
Event-driven: one estimator update per received sample, stamped with the sample's time. Parameters:
params/odometry.yaml, one ROS parameter per ``crawler_odometry.config.SPECS`` row (range in the descriptor), all
settable at run time; there are no profiles to select, the estimator switches its parameter set itself.
"""
import math

import numpy as np

from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.publisher import Publisher

from crawler_description.robot_params import ROBOT_SCHEMA, declare_robot_model
from crawler_msgs_py.layout import LEGS, MessageError, Topics
from crawler_msgs_py.node_utils import (Param, ParameterError, checked_arguments, declare_and_validate, process_specs,
                                        run_node, use_sim_time_by_default)
from crawler_msgs_py.params import Schema, flatten, unflatten
from crawler_msgs_py.ros import (QOS_DEFAULT, QOS_ESTIMATOR, SimClock, decode_joint_state, make_diagnostics,
                                 set_stamp, wire)

from . import config as cfgmod
from .config import NODE_NAME
from .estimator import LegOdometry, compile_kernels

try:  # not on the PyPI wheels; the same transform always travels as Odometry
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

DIAG_NAME = 'leg_odometry: state'


def _yaml_value(v):
    # ROS parameters cannot hold mixed/empty lists; odometry values are numbers, lists of numbers or bools.
    if isinstance(v, list):
        return [float(x) for x in v]
    return v


def node_specs(file_params: dict = None) -> list:
    """[Param] of the node: its own and one per ``crawler_odometry.config.SPECS`` row (value from the file)."""
    file_params = cfgmod.load_file() if file_params is None else file_params
    specs = [
        Param('publish_tf', bool(file_params.get('publish_tf', True)),
              'publish odom -> base_link on /tf (only where tf2_msgs can be imported)'),
        Param('diagnostics_period_s', float(file_params.get('diagnostics_period_s', 0.5)),
              'sim time between diagnostics messages', min=0.01, max=60.0),
        Param('reject_log_period_s', float(file_params.get('reject_log_period_s', 2.0)),
              'rate limit of the log line for rejected joint_states', min=0.0, max=600.0),
        Param('odom_period_s', float(file_params.get('odom_period_s', 0.0)),
              'sim time between odom (and odom/stage1, /tf) messages; 0 = every joint_states sample (the estimator '
              'runs every sample either way)', min=0.0, max=10.0),
    ]
    try:
        base = cfgmod.validate(cfgmod.base_config(file_params))
    except cfgmod.ParameterError as e:
        raise ParameterError(f'params/odometry.yaml: {e}') from None
    for name, value in flatten(base, cfgmod.PREFIX).items():
        spec = cfgmod.SPEC_BY_NAME[name]
        specs.append(Param(name, _yaml_value(value), spec.description, spec.min, spec.max, check=spec.check))
    return specs


def parameter_schema() -> Schema:
    """Every parameter of the node (its own, robot.*, the process's); the command line is checked against it."""
    return Schema(node_specs() + list(ROBOT_SCHEMA) + process_specs(), name=NODE_NAME)


def _period_due(stamp_s: float, last_s: float, period_s: float, tolerance_s: float = 0.0) -> bool:
    """A periodic output is due: ``period_s`` (less ``tolerance_s``) of sim time since the last, or the clock
    went back."""
    return stamp_s - last_s >= period_s - tolerance_s or stamp_s < last_s


class LegOdometryNode(Node):
    def __init__(self, **kwargs):
        super().__init__('leg_odometry', **kwargs)
        use_sim_time_by_default(self)
        # sim time from the joint_states stamps: no Python /clock callback at 1 kHz
        self._sim_clock = SimClock(self)
        self.p = declare_and_validate(self, node_specs())
        model = declare_robot_model(self)
        try:
            # compile (or load from numba's cache) before "ready", so the first sample does not wait for it
            compile_kernels(model=model, params=self._estimator_params(self.p))
            self.odo = LegOdometry(model=model, params=self._estimator_params(self.p))
        except cfgmod.ParameterError as e:
            raise ParameterError(str(e)) from None
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.pub_odom = self.create_publisher(Odometry, Topics.ODOM, QOS_DEFAULT)
        self.pub_stage1 = self.create_publisher(Odometry, Topics.ODOM_STAGE1, QOS_DEFAULT)
        from diagnostic_msgs.msg import DiagnosticArray
        self.pub_diag = self.create_publisher(DiagnosticArray, Topics.DIAGNOSTICS, QOS_DEFAULT)
        self.pub_tf = (self.create_publisher(TFMessage, Topics.TF, QOS_DEFAULT)
                       if TFMessage is not None and self.p['publish_tf'] else None)
        # as bytes of the emulator's fixed layout: decode_joint_state reads them in place (crawler_msgs_py.ros.wire)
        self.sub = self.create_subscription(type(_joint_state_msg()), Topics.JOINT_STATES, self._on_joint_state,
                                            QOS_ESTIMATOR, raw=wire('joint_states') is not None)
        self.sub_gait = self.create_subscription(Float64MultiArray, Topics.GAIT_STATE, self._on_gait_state,
                                                 QOS_DEFAULT)
        self._odom_wire = wire('odom')
        self.rejected = 0
        self._last_reject_log = -math.inf
        self._last_reject_reason = ''
        self._last_diag = -math.inf
        self._last_odom = -math.inf
        self._last_reinit_s = None
        self.n_updates = 0
        self._msg = Odometry()
        self._msg1 = Odometry()
        self._tf = None
        for m in (self._msg, self._msg1):
            m.header.frame_id = 'odom'
            m.child_frame_id = 'base_link'
        self.get_logger().info(f'leg odometry ready, listening on {self.resolve_topic_name(Topics.JOINT_STATES)}'
                               f' and {self.resolve_topic_name(Topics.GAIT_STATE)}')
        self._mode = self.odo.mode

    # ------------------------------------------------------------------ parameters
    @staticmethod
    def _estimator_params(p: dict) -> dict:
        nested = unflatten({k: v for k, v in p.items() if k.startswith(cfgmod.PREFIX)})
        return {'odometry': nested.get('odometry', {})}

    def _on_set_parameters(self, params):
        new = dict(self.p)
        for prm in params:
            if prm.name not in new:
                continue   # use_sim_time etc.
            v = prm.value
            if isinstance(self.p[prm.name], float) and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            new[prm.name] = v
        try:
            cfg = cfgmod.resolve(self._estimator_params(new))
            for spec_name in ('diagnostics_period_s', 'reject_log_period_s', 'odom_period_s'):
                if not (isinstance(new[spec_name], (int, float)) and new[spec_name] >= 0):
                    raise cfgmod.ParameterError(f'parameter {spec_name!r} must be >= 0')
        except cfgmod.ParameterError as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.p = new
        self.odo.set_config(cfg)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ input
    def _reject(self, stamp_s: float, reason: str):
        self.rejected += 1
        self._last_reject_reason = reason
        now = self.get_clock().now().nanoseconds * 1e-9
        if now - self._last_reject_log >= self.p['reject_log_period_s'] or now < self._last_reject_log:
            self._last_reject_log = now
            self.get_logger().warning(f'rejected joint_states ({self.rejected} so far): {reason}')

    def _on_gait_state(self, msg):
        self.odo.set_gait_state(msg.data)      # a malformed one is ignored by the estimator

    def _on_joint_state(self, msg):
        try:
            sample = decode_joint_state(msg)
        except MessageError as e:
            self._reject(0.0, str(e))
            return
        except Exception as e:  # malformed message of any kind: never crash the node
            self._reject(0.0, f'{type(e).__name__}: {e}')
            return
        self._sim_clock.set(sample.stamp_s)
        est = self.odo.update(sample)
        if est is None:
            return
        if est.reinitialised:
            self._last_reinit_s = sample.stamp_s
            self.get_logger().warning(
                f'clock jumped back to {sample.stamp_s:.3f} s (emulator restart?): odometry re-initialised, '
                f'odom continues from the last pose')
        self.n_updates += 1
        if est.mode != self._mode:
            self._mode = est.mode
            self.get_logger().info(f'odometry parameter set -> {est.mode!r} (reflex activity / foot heights)')
        # decimated output for in-process graphs whose every 1 kHz message costs an executor event per reader;
        # the tolerance keeps a 10 ms period on every 10th 1 ms sample despite float stamps
        if est.reinitialised or _period_due(sample.stamp_s, self._last_odom, self.p['odom_period_s'], 1e-6):
            self._last_odom = sample.stamp_s
            self._publish(est)
        if est.reinitialised or _period_due(sample.stamp_s, self._last_diag, self.p['diagnostics_period_s']):
            self._last_diag = sample.stamp_s
            self._publish_diagnostics(est)

    # ------------------------------------------------------------------ output
    def _publish_odometry(self, pub, m: Odometry, est, position, quat, cov):
        if self._odom_wire is not None and self.pub_tf is None and isinstance(pub, Publisher):
            # as bytes of the fixed layout (crawler_msgs_py.ros.wire): no message conversion per sample
            pub.publish(self._odom_wire.encode(
                stamp=est.stamp_s, pose=np.concatenate((position, quat, cov.reshape(36))),
                twist=np.concatenate((est.linear_velocity_body, est.angular_velocity_body,
                                      est.twist_covariance.reshape(36)))))
        else:
            pub.publish(self._fill(m, est, position, quat, cov))

    def _fill(self, m: Odometry, est, position, quat, cov):
        # 1 kHz path: the message object is reused, the (fresh, float64) arrays of the estimate are assigned to
        # the fixed-size covariance fields as they are (rosidl takes ndarrays without a per-element copy).
        set_stamp(m.header.stamp, est.stamp_s)
        pose = m.pose.pose
        pp, o = pose.position, pose.orientation
        pp.x, pp.y, pp.z = position.tolist()
        o.x, o.y, o.z, o.w = quat.tolist()
        m.pose.covariance = cov.reshape(36)
        tw = m.twist.twist
        lin, ang = tw.linear, tw.angular
        lin.x, lin.y, lin.z = est.linear_velocity_body.tolist()
        ang.x, ang.y, ang.z = est.angular_velocity_body.tolist()
        m.twist.covariance = est.twist_covariance.reshape(36)
        return m

    def _publish(self, est):
        self._publish_odometry(self.pub_odom, self._msg, est, est.position, est.quaternion_xyzw,
                               est.pose_covariance)
        if _has_subscribers(self.pub_stage1):    # comparison output: only built when someone listens
            self._publish_odometry(self.pub_stage1, self._msg1, est, est.stage1_position,
                                   est.stage1_quaternion_xyzw, est.stage1_pose_covariance)
        if self.pub_tf is not None:  # pragma: no cover - needs tf2_msgs
            if self._tf is None:
                self._tf = TransformStamped()
                self._tf.header.frame_id, self._tf.child_frame_id = 'odom', 'base_link'
                self._tf_msg = TFMessage(transforms=[self._tf])
            tf = self._tf
            tf.header.stamp = self._msg.header.stamp
            tr, r = tf.transform.translation, tf.transform.rotation
            tr.x, tr.y, tr.z = est.position.tolist()
            r.x, r.y, r.z, r.w = est.quaternion_xyzw.tolist()
            self.pub_tf.publish(self._tf_msg)

    def _publish_diagnostics(self, est):
        legs = ','.join(leg for leg, c in zip(LEGS, est.contact) if c)
        if not est.valid and est.status.startswith('invalid'):
            level, message = 2, est.status
        elif est.reinitialised or (self._last_reinit_s is not None and est.stamp_s - self._last_reinit_s < 2.0):
            level, message = 1, 're-initialised after a clock jump back (emulator restart); odom continuous'
        elif not est.valid:
            level, message = 1, est.status
        elif self.rejected and self._last_reject_reason:
            level, message = 1, f'ok; rejected joint_states: {self._last_reject_reason}'
        else:
            level, message = 0, 'ok'
        values = {'legs_in_contact': legs or '-', 'n_contact': est.n_contact, 'valid': est.valid,
                  'discarded_increments': est.discarded_increments, 'discards_in_window': est.discards_in_window,
                  'invalid_after_discards': self.odo.stage1.invalid_after_discards,
                  'stage1_status': est.stage1_status, 'fit_rms_m': float(est.fit_rms_m),
                  'dropped_leg': est.dropped_leg or '-', 'parameter_set': est.mode,
                  'reinitialisations': self.odo.reinit_count, 'rejected_samples': self.rejected,
                  'updates': self.n_updates}
        self.pub_diag.publish(make_diagnostics(est.stamp_s, [(DIAG_NAME, level, message, values)]))


def _has_subscribers(pub) -> bool:
    count = getattr(pub, 'get_subscription_count', None)
    return count is None or count() > 0     # stand-in publishers (tests, tools) without the count get everything


def _joint_state_msg():
    from sensor_msgs.msg import JointState
    return JointState()


def main(args=None):
    # Process parameters executor (default events) and realtime_priority (default none; crawler-bringup sets
    # nice in realtime mode: not in the control loop, it takes every sample with a deep queue and may lag).
    return run_node(LegOdometryNode, args, executor='events', realtime_priority='none',
                    check_args=checked_arguments(parameter_schema, NODE_NAME))


if __name__ == '__main__':
    raise SystemExit(main())
