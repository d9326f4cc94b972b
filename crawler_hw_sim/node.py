"""ROS 2 node ``hw_sim``: the emulator core behind the topics of the contract (DESIGN.md).

Publishes ``/clock`` then ``joint_states`` every 1 ms physics step, ``ground_truth/odom`` every N steps and
``diagnostics`` once per ``diagnostics_period_s`` of sim time; subscribes ``joint_commands`` and ``hw_sim/fault``.
The node IS the clock, so it paces its own loop (``spin()``; rclpy timers do not hold 1 kHz) and never runs with
use_sim_time. Modes: realtime (wall-clock paced, sleep in the executor then busy-wait to the deadline),
fast (as fast as possible), lockstep (wait for the command answering each sample, bounded by a wall timeout).
"""
import array
import time

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from crawler_msgs_py.layout import JOINT_NAMES, Topics
from crawler_description.robot_params import ROBOT_SCHEMA, declare_robot_model
from crawler_msgs_py.node_utils import (ParameterError, checked_arguments, declare_and_validate, raise_priority,
                                        run_node)
from crawler_msgs_py.ros import (QOS_CLOCK_PUB, QOS_CONTROLLER, QOS_DEFAULT, QOS_SENSOR_PUB, make_diagnostics,
                                 s_to_stamp)

from . import config
from .emulator import Emulator
from .faults import FaultError

_LOG_PERIOD_S = 1.0           # rate limit of repeated warnings (wall time)
_RESYNC_LAG_S = 0.05          # realtime: this far behind -> give up catching up, restart the schedule
_WINDOW = 4096                # ring buffer of loop periods per diagnostics window
_LOOP_FIFO_PRIORITY = 10       # above node_utils.NODE_FIFO_PRIORITY (walking layer): the clock first
_RING = 16                    # published samples whose answers are matched (round trip, unanswered)


class _Throttle:
    """At most one log line per key and period; counts what it suppressed."""

    def __init__(self, logger):
        self._logger, self._last, self._suppressed = logger, {}, {}

    def warn(self, key, text):
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= _LOG_PERIOD_S:
            n = self._suppressed.pop(key, 0)
            self._logger.warning(text + (f' ({n} similar suppressed)' if n else ''))
            self._last[key] = now
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1


class HwSimNode(Node):
    """The emulator node; ``spin()`` runs the paced loop (``run_node`` calls it)."""

    def __init__(self, context=None, overrides: dict = None, model=None, terrain: dict = None,
                 node_name: str = 'hw_sim', **node_kw):
        po = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        super().__init__(node_name, context=context, parameter_overrides=po or None, **node_kw)
        self.p = declare_and_validate(self, config.SPECS)
        if model is None:
            model = declare_robot_model(self)
        self._throttle = _Throttle(self.get_logger())
        if self.get_parameter('use_sim_time').value:
            # The emulator produces /clock; listening to it would deadlock its own time.
            self.get_logger().warning('use_sim_time=true ignored on hw_sim: it is the clock')
            self.set_parameters([Parameter('use_sim_time', value=False)])
        emu_params = {k: v for k, v in self.p.items()}
        try:
            self.emu = Emulator(model=model, params=emu_params, terrain=terrain)
        except ValueError as e:
            raise ParameterError(str(e)) from None
        except RuntimeError as e:   # e.g. gui=true without a display
            raise ParameterError(f"parameter 'gui' = {self.p['gui']}: {e}") from None
        self._specs = config.SPEC_BY_NAME
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.mode = self.p['mode']
        self._clock_pub = self.create_publisher(Clock, Topics.CLOCK, QOS_CLOCK_PUB)
        self._js_pub = self.create_publisher(JointState, Topics.JOINT_STATES, QOS_SENSOR_PUB)
        self._gt_pub = self.create_publisher(Odometry, Topics.GROUND_TRUTH, QOS_SENSOR_PUB)
        self._diag_pub = self.create_publisher(DiagnosticArray, Topics.DIAGNOSTICS, QOS_DEFAULT)
        self._cmd_sub = self.create_subscription(Float64MultiArray, Topics.JOINT_COMMANDS, self._on_command,
                                                 QOS_CONTROLLER)
        self._fault_sub = self.create_subscription(String, Topics.FAULTS, self._on_fault, QOS_DEFAULT)
        self._js = JointState()
        self._js.name = list(JOINT_NAMES)
        self._clock_msg = Clock()
        self._odom = Odometry()
        self._odom.header.frame_id = 'world'
        self._odom.child_frame_id = 'base_link'
        # loop statistics
        self._periods = np.zeros(_WINDOW)
        self._step_us = np.zeros(_WINDOW)     # emulator step: physics + state read + torque command
        self._work_us = np.zeros(_WINDOW)     # step + publishing clock, joint_states, ground truth
        self._nper = 0
        self._last_pub_wall = None
        self._window_start = (time.perf_counter(), 0)
        self.loop_stats = {'overruns': 0, 'resyncs': 0, 'late_commands': 0, 'rejected_faults': 0,
                           'stale_answers': 0, 'answered_steps': 0, 'roundtrips_over_1ms': 0,
                           'roundtrips_over_2ms': 0, 'answered_samples': 0, 'unanswered_samples': 0}
        # Round trip joint_states publish -> matching command received by this node's DDS reader (the rmw's
        # received_timestamp, system clock): the latency of the whole control path, independent of when the
        # loop polls. One value per answered sample, per diagnostics window.
        self._rt_ms = np.zeros(_WINDOW)
        self._nrt = 0
        self._pub_ns = 0
        # the last _RING published samples (step number, publish time): an answer arriving after the next step
        # still gets its round trip measured (realtime: the emulator applies it one step later)
        self._ring_step = np.full(_RING, -1, dtype=np.int64)
        self._ring_ns = np.zeros(_RING, dtype=np.int64)
        self._ring_answered = np.zeros(_RING, bool)
        self.last_diagnostics = {}
        self._answered = False
        self._published_stamp = None
        self._commander_present = False
        self._gt_listeners = True
        self._stop = False
        self._cmd_ws = None
        self._direct_service = None
        self._own_ex = None
        self._sample = self.emu.reset()
        self.get_logger().info(
            f'hw_sim ready: mode {self.mode}, terrain {self.emu.terrain_spec["type"]}, '
            f'robot {self.emu.model.total_mass:.2f} kg, hip height '
            f'{self.emu.ground_truth()["position"][2] * 1000:.1f} mm')

    # ------------------------------------------------------------------ callbacks
    def _on_set_parameters(self, params):
        """Run-time changes of the writable parameters (read-only ones are refused by rclpy itself)."""
        from rcl_interfaces.msg import SetParametersResult
        updates = {}
        for prm in params:
            spec = self._specs.get(prm.name)
            if spec is None:
                continue           # use_sim_time and friends
            try:
                updates[prm.name] = config.check_value(prm.name, prm.value)
            except ParameterError as e:
                return SetParametersResult(successful=False, reason=str(e))
        self.p.update(updates)
        self.emu.params.update({k: v for k, v in updates.items() if k in self.emu.params})
        if updates:
            self.get_logger().info(f'parameters changed: {updates}')
        return SetParametersResult(successful=True)

    def _on_command(self, msg: Float64MultiArray, received_ns: int = 0):
        emu = self.emu
        if not emu.accept_command(msg.data):
            self._throttle.warn('cmd', f'rejected joint_commands: {emu.last_rejection} '
                                       f'(total {emu.stats["rejected_commands"]}); keeping the last valid one')
            return
        stamp = emu.last_command_stamp_s
        if self._published_stamp is not None:
            if abs(stamp - self._published_stamp) < 0.5 * emu.dt_s:
                self._answered = True
            elif self._published_stamp - stamp > 2.5 * emu.dt_s:
                self.loop_stats['stale_answers'] += 1    # answers a sample older than the previous step
            # round trip of the first answer to each of the last _RING samples, whenever it arrives
            k = int(round(stamp / emu.dt_s))
            i = k % _RING
            if self._ring_step[i] == k and not self._ring_answered[i]:
                self._ring_answered[i] = True
                self.loop_stats['answered_samples'] += 1
                if received_ns:
                    rt = (received_ns - int(self._ring_ns[i])) * 1e-6
                    if self._nrt < _WINDOW:
                        self._rt_ms[self._nrt] = rt
                        self._nrt += 1
                    self.loop_stats['roundtrips_over_1ms'] += rt > 1.0
                    self.loop_stats['roundtrips_over_2ms'] += rt > 2.0

    def _on_fault(self, msg: String):
        try:
            what = self.emu.apply_fault_command(msg.data)
        except FaultError as e:
            self.loop_stats['rejected_faults'] += 1
            self._throttle.warn('fault', f'rejected hw_sim/fault {msg.data!r}: {e}')
            return
        self.get_logger().info(f'fault: {what}')

    # ------------------------------------------------------------------ publishing
    def _publish(self, s):
        t = s.stamp_s
        stamp = s_to_stamp(t)
        self._clock_msg.clock = stamp
        self._clock_pub.publish(self._clock_msg)
        js = self._js
        js.header.stamp = stamp
        js.position = array.array('d', s.position.tobytes())
        js.velocity = array.array('d', s.velocity.tobytes())
        js.effort = array.array('d', s.effort.tobytes())
        self._pub_ns = time.time_ns()
        self._js_pub.publish(js)
        self._published_stamp = t
        self._answered = False
        n = self.emu.stats['steps']
        k = int(round(t / self.emu.dt_s))
        i = k % _RING
        if self._ring_step[i] >= 0 and not self._ring_answered[i] and self._commander_present:
            self.loop_stats['unanswered_samples'] += 1    # no answer within _RING steps
        self._ring_step[i], self._ring_ns[i], self._ring_answered[i] = k, self._pub_ns, False
        if n % 200 == 0:   # ground truth costs ~0.1 ms per step: only when someone listens (graph checked at 5 Hz)
            self._gt_listeners = self._gt_pub.get_subscription_count() > 0
        if self._gt_listeners and n % self.p['ground_truth_every_n'] == 0:
            self._publish_ground_truth(stamp)
        now = time.perf_counter()
        if self._last_pub_wall is not None and self._nper < _WINDOW:
            self._periods[self._nper] = now - self._last_pub_wall
            self._nper += 1
        self._last_pub_wall = now
        period_steps = max(1, int(round(self.p['diagnostics_period_s'] / self.emu.dt_s)))
        if n % period_steps == 0 and n > 0:
            self._publish_diagnostics(t)

    def _publish_ground_truth(self, stamp):
        gt = self.emu.ground_truth()
        o = self._odom
        o.header.stamp = stamp
        pp = o.pose.pose
        pp.position.x, pp.position.y, pp.position.z = (float(v) for v in gt['position'])
        q = gt['quaternion_xyzw']
        pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w = (float(v) for v in q)
        # nav_msgs/Odometry: twist in the child frame (base_link)
        import pybullet as pb
        R = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        v, w = R.T @ gt['linear_velocity'], R.T @ gt['angular_velocity']
        tw = o.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in v)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in w)
        self._gt_pub.publish(o)

    def diagnostics_values(self) -> dict:
        """The figures of the last diagnostics window (also used by the bench)."""
        now = time.perf_counter()
        w0, n0 = self._window_start
        steps = self.emu.stats['steps'] - n0
        per = self._periods[:self._nper] * 1e3
        rt = self._rt_ms[:self._nrt]
        su = self._step_us[:min(steps, _WINDOW)]
        wu = self._work_us[:min(steps, _WINDOW)]
        d = {'mode': self.mode, 'sim_time_s': self.emu.time_s,
             'rate_hz': steps / (now - w0) if now > w0 else 0.0,
             'period_p50_ms': float(np.percentile(per, 50)) if per.size else 0.0,
             'period_p99_ms': float(np.percentile(per, 99)) if per.size else 0.0,
             'period_max_ms': float(per.max()) if per.size else 0.0,
             'step_us_p50': float(np.percentile(su, 50)) if su.size else 0.0,
             'step_us_p99': float(np.percentile(su, 99)) if su.size else 0.0,
             'work_us_p50': float(np.percentile(wu, 50)) if wu.size else 0.0,
             'work_us_p99': float(np.percentile(wu, 99)) if wu.size else 0.0,
             'roundtrip_n': int(rt.size),
             'roundtrip_ms_p50': float(np.percentile(rt, 50)) if rt.size else 0.0,
             'roundtrip_ms_p99': float(np.percentile(rt, 99)) if rt.size else 0.0,
             'roundtrip_ms_max': float(rt.max()) if rt.size else 0.0,
             **self.loop_stats}
        self._nrt = 0
        self._window_start = (now, self.emu.stats['steps'])
        self._nper = 0
        return d

    def _publish_diagnostics(self, t):
        emu = self.emu
        loop = self.diagnostics_values()
        self.last_diagnostics = loop
        st = emu.stats
        state = emu.command_state()
        lvl_loop = 1 if (self.mode == 'realtime' and loop['rate_hz'] < 950) else 0
        cmd_level = 1 if state == 'hold' else 0
        faults = emu.faults.active()
        statuses = [
            ('hw_sim: loop', lvl_loop, f'{self.mode} {loop["rate_hz"]:.0f} Hz', loop),
            ('hw_sim: commands', cmd_level, state,
             {'state': state, 'hold': state == 'hold', 'accepted_commands': st['accepted_commands'],
              'rejected_commands': st['rejected_commands'], 'last_rejection': emu.last_rejection,
              'hold_events': st['hold_events'], 'resumes': st['resumes'],
              'late_commands': self.loop_stats['late_commands']}),
            ('hw_sim: faults', 1 if faults else 0, ', '.join(faults) if faults else 'none',
             {'active': len(faults), 'injected': st['faults_injected'],
              'rejected_faults': self.loop_stats['rejected_faults']}),
            ('hw_sim: physics', 0, 'ok', {'steps': st['steps'],
                                         'max_coupling_error_rad': st['max_coupling_error_rad'],
                                         'terrain': emu.terrain_spec['type']}),
        ]
        self._diag_pub.publish(make_diagnostics(t, statuses))

    # ------------------------------------------------------------------ loop
    def request_stop(self):
        self._stop = True

    def _step(self):
        t0 = time.perf_counter()
        s = self.emu.step()
        t1 = time.perf_counter()
        i = (self.emu.stats['steps'] - self._window_start[1] - 1) % _WINDOW
        self._step_us[i] = (t1 - t0) * 1e6
        self._sample = s
        self._publish(s)
        self._work_us[i] = (time.perf_counter() - t0) * 1e6

    def _done(self, until):
        if self._stop or not self.context.ok():
            return True
        d = self.p['duration_s']
        if d > 0 and self.emu.time_s >= d - 1e-9:
            return True
        return bool(until is not None and until())

    def spin(self, executor=None, until=None):
        """Run the loop until ``duration_s``, shutdown, ``request_stop()`` or ``until()`` is true.

        ``executor``: spin this one (e.g. a test's executor holding other nodes too); default: an own
        SingleThreadedExecutor on the node's context.
        """
        own = executor is None
        ex = executor or SingleThreadedExecutor(context=self.context)
        if own:
            ex.add_node(self)
            service = self._service_own_executor
            self._own_ex = ex
        else:
            def service():
                ex.spin_once(timeout_sec=0)
        self._raise_priority()
        dt = self.emu.dt_s
        busy = self.p['realtime_busy_wait_s']
        lockstep_timeout = self.p['lockstep_timeout_s']
        every = self.p['executor_every_n']
        self._window_start = (time.perf_counter(), self.emu.stats['steps'])
        self._publish(self._sample)
        next_t = time.perf_counter()
        emu = self.emu
        try:
            while not self._done(until):
                n = emu.stats['steps']
                if self.mode == 'realtime':
                    next_t += dt
                    # Slack of the period: other callbacks (faults, parameters) every few steps, sleep, then
                    # busy-wait the last part (sleep overshoots by ~0.1 ms), then take the newest commands.
                    if n % every == 0:
                        service()
                    rem = next_t - time.perf_counter() - busy
                    if rem > 0:
                        time.sleep(rem)
                    while time.perf_counter() < next_t:
                        pass
                    lag = time.perf_counter() - next_t
                    if lag > dt:
                        self.loop_stats['overruns'] += 1
                        if lag > _RESYNC_LAG_S:
                            self.loop_stats['resyncs'] += 1
                            next_t = time.perf_counter()
                    self._poll_commands()
                    if n % 100 == 0:
                        self._commander_present = self.count_publishers(Topics.JOINT_COMMANDS) > 0
                    if self._commander_present:
                        # realtime: a sample whose answer has not arrived by the next step is a late command
                        if self._answered:
                            self.loop_stats['answered_steps'] += 1
                        else:
                            self.loop_stats['late_commands'] += 1
                elif self.mode == 'lockstep':
                    if n % 100 == 0:
                        self._commander_present = self.count_publishers(Topics.JOINT_COMMANDS) > 0
                    self._poll_commands()
                    if n % every == 0 or not self._commander_present:
                        service()
                    if self._commander_present and not self._answered:
                        deadline = time.perf_counter() + lockstep_timeout
                        while self.context.ok():
                            rem = deadline - time.perf_counter()
                            if rem <= 0:
                                self.loop_stats['late_commands'] += 1
                                break
                            if own:
                                # The commanders are other processes: block on the command subscription alone
                                # (an executor spin_once rebuilds its whole wait set in Python, ~0.3 ms).
                                self._wait_for_command(min(rem, 0.01))
                            else:
                                # A shared executor: it wakes on the command and runs in-process commanders.
                                ex.spin_once(timeout_sec=min(rem, 0.001))
                            if self._answered or (self._poll_commands() and self._answered):
                                break
                else:   # fast
                    self._poll_commands()
                    if n % every == 0:
                        service()
                self._step()
        finally:
            if own:
                ex.remove_node(self)
                ex.shutdown(timeout_sec=0)

    def _raise_priority(self):
        """Best effort: every thread at nice -10 (Linux nice is per thread), SCHED_FIFO 10 on request for the
        loop thread and, when the node is alone in its process, the middleware threads too
        (crawler_msgs_py.node_utils.raise_priority)."""
        kind = self.p['realtime_priority']
        if kind == 'none' or self.mode != 'realtime':
            return
        # The middleware threads deliver the commands: as normal threads they queued behind other processes
        # (measured: 7 % of the samples never answered and 11 % overruns, against 0 % and 1 % at SCHED_FIFO).
        # With other nodes' Python threads in the process (composition, GIL-bound) the loop thread only, as before.
        import threading
        alone = threading.active_count() == 1
        text, failed = raise_priority(kind, fifo_priority=_LOOP_FIFO_PRIORITY,
                                      fifo_threads='all' if alone else 'self')
        if failed is not None:
            self.get_logger().warning(f'realtime_priority={kind}: could not raise the priority fully ({failed}); '
                                      f'{text}')
        else:
            self.get_logger().info(f'realtime_priority={kind}: {text}'
                                   + (f' at priority {_LOOP_FIFO_PRIORITY} (the loop thread'
                                      + (' and the middleware threads)' if alone else ' only)')
                                      if kind == 'fifo' else ''))

    def _service_own_executor(self):
        """Serve the fault topic and the parameter services by taking from them directly, as an executor would:
        about 5 us per idle entity, where a SingleThreadedExecutor spin_once costs 0.3-0.7 ms (its wait set is
        rebuilt in Python and the rmw wait itself yields the core; measured under load), which delayed every
        executor_every_n-th step. joint_commands are not served here: the loop takes them itself. Any other
        entity (a timer, a client) or an unexpected error: the executor's spin_once as before."""
        if self._direct_service is None:
            import threading
            self._direct_service = (threading.active_count() == 1
                                    and not (list(self.timers) or list(self.clients) or list(self.guards)))
        if not self._direct_service:
            self._own_ex.spin_once(timeout_sec=0)
            return
        try:
            for sub in self.subscriptions:
                if sub is self._cmd_sub:
                    continue
                for _ in range(8):
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, sub.raw)
                    if got is None:
                        break
                    sub.callback(got[0])
            for srv in self.services:
                for _ in range(4):
                    with srv.handle:
                        taken = srv.handle.service_take_request(srv.srv_type.Request)
                    request, header = taken if taken is not None else (None, None)
                    if header is None:
                        break
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        except Exception as e:
            if not self.context.ok():
                return     # InvalidHandle at shutdown
            self._throttle.warn('service', f'serving the fault topic / parameter services directly failed '
                                           f'({type(e).__name__}: {e}); using the executor')
            self._direct_service = False

    def _wait_for_command(self, timeout_s: float):
        """Block until joint_commands has data or ``timeout_s`` passes (an rcl wait set holding only that
        subscription, built once)."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        sub = self._cmd_sub
        try:
            if self._cmd_ws is None:
                with self.context.handle:
                    self._cmd_ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self.context.handle)
            ws = self._cmd_ws
            with sub.handle:
                ws.clear_entities()
                ws.add_subscription(sub.handle)
                ws.wait(int(timeout_s * 1e9))
        except Exception as e:   # InvalidHandle at shutdown
            if self.context.ok():
                self._throttle.warn('wait', f'waiting for joint_commands failed: {e}')
                time.sleep(min(timeout_s, 0.001))

    def _poll_commands(self, limit: int = 50) -> int:
        """Take pending joint_commands directly from the subscription (an executor spin costs ~0.5 ms in
        rclpy, too much for every 1 ms step); the executor still serves them when it spins."""
        sub = self._cmd_sub
        n = 0
        try:
            with sub.handle:
                while n < limit:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
                    if info is None:
                        break
                    self._on_command(info[0], info[1].get('received_timestamp') or 0)
                    n += 1
        except Exception as e:   # InvalidHandle at shutdown: nothing to take any more
            if self.context.ok():
                self._throttle.warn('poll', f'taking joint_commands failed: {e}')
        return n

    def close(self):
        self.emu.close()


def parameter_schema():
    """Every parameter of the node: config.SPECS and robot.*; the command line is checked against it."""
    return config.SCHEMA + ROBOT_SCHEMA


def main(args=None):
    return run_node(HwSimNode, args, check_args=checked_arguments(parameter_schema(), 'hw_sim'))


if __name__ == '__main__':
    raise SystemExit(main())
