"""ROS 2 node ``hw_sim``: the emulator core behind the topics of the contract (DESIGN.md).

Publishes ``/clock`` then ``joint_states`` every 1 ms physics step, ``ground_truth/odom`` every N steps,
``diagnostics`` once per ``diagnostics_period_s`` of sim time and ``robot_description`` once (latched: the URDF of
crawler_description.urdf, for robot_state_publisher, RViz, Foxglove); subscribes ``joint_commands`` and
``hw_sim/fault``. The node wires topics; when to step is ``crawler_hw_sim.loop`` (modes paced, realtime,
lockstep, fast; paced is the default). Like a ros2_control hardware component it offers read/write-like operations
(``poll_commands``, ``step``) and the loop lives elsewhere.

The node IS the clock: ``use_sim_time:=true`` is warned about and ignored at start, and refused at run time.
A second emulator on the domain (another publisher of /clock or joint_states) makes both clocks meaningless: a
starting hw_sim that finds one (within STARTUP_DISCOVERY_S) logs an error naming it and exits with code 2; a
running one reports a newcomer (error, diagnostics ERROR) and stops too (exit 2) only if it stays
OTHER_EMULATOR_GRACE_S.
"""
import array
import time

import numpy as np
import pybullet as pb
from rclpy.duration import Duration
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
from crawler_msgs_py.ros import (QOS_CLOCK_PUB, QOS_CONTROLLER, QOS_DEFAULT, QOS_LATCHED, QOS_SENSOR_PUB,
                                 deserialize, make_diagnostics, s_to_stamp, wire)

from . import config, rcl_direct
from .emulator import Emulator
from .faults import FaultError
from .loop import PACED_SLOW_RTF, AnswerTracker, Loop, LoopIO, LoopStats, Throttle

_LOOP_FIFO_PRIORITY = 10       # above node_utils.NODE_FIFO_PRIORITY (walking layer): the clock first
STARTUP_DISCOVERY_S = 1.0      # wall time a starting hw_sim looks for a running emulator on the domain
FLUSH_TIMEOUT_S = 0.5           # wall time the reliable streams get at exit to be acknowledged
OTHER_EMULATOR_GRACE_S = 5.0   # wall time a newcomer emulator gets to refuse by itself before this one stops
START_SUBSCRIBERS_WAIT_S = 120.0   # wall time for start_after_subscribers (a recorder loading on a busy machine)
# Seeing a reader matched is this side's half of the discovery handshake; until the reader has also matched this
# writer it drops what arrives (measured in crawler-bringup --record: the first 1 ms lost in 1 of 5 starts without
# this grace, the first 19 ms in 1 of 6 with it; 0.4 s in about 1 of 3 without any wait)
START_SUBSCRIBERS_GRACE_S = 0.5
EXIT_SECOND_EMULATOR = 2


class HwSimNode(Node):
    """The emulator node; ``spin()`` runs the loop (``run_node`` calls it)."""

    def __init__(self, context=None, overrides: dict = None, model=None, terrain: dict = None,
                 node_name: str = 'hw_sim', **node_kw):
        po = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        super().__init__(node_name, context=context, parameter_overrides=po or None, **node_kw)
        self.p = declare_and_validate(self, config.SPECS)
        if model is None:
            model = declare_robot_model(self)
        self._throttle = Throttle(self.get_logger().warning)
        if self.get_parameter('use_sim_time').value:
            # The emulator produces /clock; listening to it would deadlock its own time.
            self.get_logger().warning('use_sim_time=true ignored on hw_sim: it is the clock')
            self.set_parameters([Parameter('use_sim_time', value=False)])
        try:
            self.emu = Emulator(model=model, params=dict(self.p), terrain=terrain)
        except ValueError as e:
            raise ParameterError(str(e)) from None
        except RuntimeError as e:   # e.g. gui=true without a display
            raise ParameterError(f"parameter 'gui' = {self.p['gui']}: {e}") from None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.mode = self.p['mode']
        self.exit_code = 0
        self._clock_pub = self.create_publisher(Clock, Topics.CLOCK, QOS_CLOCK_PUB)
        self._js_pub = self.create_publisher(JointState, Topics.JOINT_STATES, QOS_SENSOR_PUB)
        self._gt_pub = self.create_publisher(Odometry, Topics.GROUND_TRUTH, QOS_SENSOR_PUB)
        self._diag_pub = self.create_publisher(DiagnosticArray, Topics.DIAGNOSTICS, QOS_DEFAULT)
        self._description_pub = self.create_publisher(String, Topics.ROBOT_DESCRIPTION, QOS_LATCHED)
        # the 1 kHz streams as bytes of their fixed layout (crawler_msgs_py.ros.wire): no message objects per step
        self._js_wire, self._clock_wire, self._cmd_wire = wire('joint_states'), wire('clock'), wire('joint_commands')
        self._gt_wire = wire('ground_truth')
        self._gt_pose, self._gt_twist = np.zeros(43), np.zeros(42)      # covariances stay zero: exact values
        self._cmd_sub = self.create_subscription(Float64MultiArray, Topics.JOINT_COMMANDS, self._on_command,
                                                 QOS_CONTROLLER, raw=self._cmd_wire is not None)
        self._fault_sub = self.create_subscription(String, Topics.FAULTS, self._on_fault, QOS_DEFAULT)
        self._js = JointState()
        self._js.name = list(JOINT_NAMES)
        self._clock_msg = Clock()
        self._odom = Odometry()
        self._odom.header.frame_id = 'world'
        self._odom.child_frame_id = 'base_link'
        self.stats = LoopStats(self.emu.dt_s)
        self.answers = AnswerTracker(self.emu.dt_s, self.stats)
        self.last_diagnostics = {}
        self._commander_present = False
        self._gt_listeners = True
        self._stop = False
        self._direct_service = None
        self._own_ex = None
        self._other_checked = time.monotonic()
        self._other_since = None
        self._sample = self.emu.reset()
        from crawler_description.urdf import urdf_string
        self._description_pub.publish(String(data=urdf_string(self.emu.model)))
        self.get_logger().info(
            f'hw_sim ready: mode {self.mode}, terrain {self.emu.terrain_spec["type"]}, '
            f'robot {self.emu.model.total_mass:.2f} kg, hip height '
            f'{self.emu.ground_truth()["position"][2] * 1000:.1f} mm')

    @property
    def loop_stats(self) -> dict:
        """The loop's counters over the whole run (late commands, overruns, answered samples, ...)."""
        return self.stats.counters

    # ------------------------------------------------------------------ callbacks
    def _on_set_parameters(self, params):
        """Run-time changes of the writable parameters (read-only ones are refused by rclpy itself)."""
        from rcl_interfaces.msg import SetParametersResult
        updates = {}
        for prm in params:
            if prm.name == 'use_sim_time' and prm.value:
                return SetParametersResult(successful=False, reason='hw_sim is the clock: use_sim_time stays false')
            spec = config.SPEC_BY_NAME.get(prm.name)
            if spec is None:
                continue           # use_sim_time=false and the other built-in parameters
            try:
                updates[prm.name] = config.check_value(prm.name, prm.value)
            except ParameterError as e:
                return SetParametersResult(successful=False, reason=str(e))
        self.p.update(updates)
        self.emu.params.update({k: v for k, v in updates.items() if k in self.emu.params})
        if updates:
            self.get_logger().info(f'parameters changed: {updates}')
        return SetParametersResult(successful=True)

    def _on_command(self, msg, received_ns: int = 0):
        """A joint_commands message (Float64MultiArray, or its serialised bytes)."""
        emu = self.emu
        if isinstance(msg, bytes):
            values = self._cmd_wire.decode(msg)
            data = values['data'] if values is not None else deserialize(msg, Float64MultiArray).data
        else:
            data = msg.data
        if not emu.accept_command(data):
            self._throttle.warn('cmd', f'rejected joint_commands: {emu.last_rejection} '
                                       f'(total {emu.stats["rejected_commands"]}); keeping the last valid one')
            return
        self.answers.answer(emu.last_command_stamp_s, received_ns)

    def _on_fault(self, msg: String):
        try:
            what = self.emu.apply_fault_command(msg.data)
        except FaultError as e:
            self.stats.counters['rejected_faults'] += 1
            self._throttle.warn('fault', f'rejected hw_sim/fault {msg.data!r}: {e}')
            return
        self.get_logger().info(f'fault: {what}')

    # ------------------------------------------------------------------ read / write
    def poll_commands(self, limit: int = 50) -> int:
        """Take pending joint_commands directly from the subscription (an executor spin costs ~0.5 ms in rclpy,
        too much for every 1 ms step); the executor still serves them when it spins."""
        try:
            return rcl_direct.take_messages(self._cmd_sub, self._on_command, limit)
        except Exception as e:   # InvalidHandle at shutdown: nothing to take any more
            if self.context.ok():
                self._throttle.warn('poll', f'taking joint_commands failed: {e}')
            return 0

    def step(self):
        """One physics step, then its publication (clock, joint_states, ground truth, diagnostics)."""
        t0 = time.perf_counter()
        s = self.emu.step()
        t1 = time.perf_counter()
        self._sample = s
        self._publish(s)
        self.stats.step_timed(t1 - t0, time.perf_counter() - t0)

    # ------------------------------------------------------------------ publishing
    def _publish(self, s):
        t = s.stamp_s
        if self._clock_wire is not None:
            self._clock_pub.publish(self._clock_wire.encode(stamp=t))
        else:
            self._clock_msg.clock = s_to_stamp(t)
            self._clock_pub.publish(self._clock_msg)
        if self._js_wire is not None:
            raw = self._js_wire.encode(stamp=t, position=s.position, velocity=s.velocity, effort=s.effort)
            pub_ns = time.time_ns()
            self._js_pub.publish(raw)
        else:
            js = self._js
            js.header.stamp = s_to_stamp(t)
            js.position = array.array('d', s.position.tobytes())
            js.velocity = array.array('d', s.velocity.tobytes())
            js.effort = array.array('d', s.effort.tobytes())
            pub_ns = time.time_ns()
            self._js_pub.publish(js)
        self.answers.published(t, pub_ns, self._commander_present)
        self.stats.published()
        n = self.emu.stats['steps']
        if n % 200 == 0:   # ground truth costs ~0.1 ms per step: only when someone listens (graph checked at 5 Hz)
            self._gt_listeners = self._gt_pub.get_subscription_count() > 0
        if self._gt_listeners and n % self.p['ground_truth_every_n'] == 0:
            self._publish_ground_truth(t)
        period_steps = max(1, int(round(self.p['diagnostics_period_s'] / self.emu.dt_s)))
        if n % period_steps == 0 and n > 0:
            self._publish_diagnostics(t)

    def _publish_ground_truth(self, t: float):
        gt = self.emu.ground_truth()
        q = gt['quaternion_xyzw']
        # nav_msgs/Odometry: twist in the child frame (base_link)
        base_to_world = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        v, w = base_to_world.T @ gt['linear_velocity'], base_to_world.T @ gt['angular_velocity']
        if self._gt_wire is not None:
            self._gt_pose[:3], self._gt_pose[3:7], self._gt_twist[:3], self._gt_twist[3:6] = gt['position'], q, v, w
            self._gt_pub.publish(self._gt_wire.encode(stamp=t, pose=self._gt_pose, twist=self._gt_twist))
            return
        o = self._odom
        o.header.stamp = s_to_stamp(t)
        pp = o.pose.pose
        pp.position.x, pp.position.y, pp.position.z = (float(x) for x in gt['position'])
        pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w = (float(x) for x in q)
        tw = o.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in v)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in w)
        self._gt_pub.publish(o)

    def diagnostics_values(self) -> dict:
        """The figures of the last diagnostics window (also used by the bench); starts the next window."""
        return {'mode': self.mode, 'sim_time_s': self.emu.time_s, **self.stats.window(self.emu.stats['steps'])}

    def _loop_status(self, loop: dict):
        """(level, text) of the loop: realtime below 950 Hz or paced below PACED_SLOW_RTF x real time warn."""
        rtf = loop['real_time_factor']
        if self.mode == 'paced':
            if rtf < PACED_SLOW_RTF:
                return 1, f'paced {rtf:.2f}x real time: slowed down, the graph answers slower than real time'
            return 0, f'paced {rtf:.2f}x real time'
        if self.mode == 'realtime' and loop['rate_hz'] < 950:
            return 1, f'realtime {loop["rate_hz"]:.0f} Hz: below 1 kHz'
        return 0, f'{self.mode} {loop["rate_hz"]:.0f} Hz ({rtf:.2f}x real time)'

    def _publish_diagnostics(self, t, loop_override=None):
        emu = self.emu
        loop = self.diagnostics_values()
        self.last_diagnostics = loop
        st = emu.stats
        state = emu.command_state()
        lvl_loop, text_loop = loop_override or self._loop_status(loop)
        faults = emu.faults.active()
        statuses = [
            ('hw_sim: loop', lvl_loop, text_loop, loop),
            ('hw_sim: commands', 1 if state == 'hold' else 0, state,
             {'state': state, 'hold': state == 'hold', 'accepted_commands': st['accepted_commands'],
              'rejected_commands': st['rejected_commands'], 'last_rejection': emu.last_rejection,
              'hold_events': st['hold_events'], 'resumes': st['resumes'],
              'late_commands': self.stats.counters['late_commands']}),
            ('hw_sim: faults', 1 if faults else 0, ', '.join(faults) if faults else 'none',
             {'active': len(faults), 'injected': st['faults_injected'],
              'rejected_faults': self.stats.counters['rejected_faults']}),
            ('hw_sim: physics', 0, 'ok', {'steps': st['steps'],
                                         'max_coupling_error_rad': st['max_coupling_error_rad'],
                                         'terrain': emu.terrain_spec['type']}),
        ]
        self._diag_pub.publish(make_diagnostics(t, statuses))

    # ------------------------------------------------------------------ graph
    def other_emulators(self) -> list:
        """Other publishers of /clock or joint_states on the domain ('namespace/name'), i.e. a second emulator
        or a bag replay: either makes every consumer's time meaningless."""
        found = []
        for topic, mine in ((Topics.CLOCK, self._clock_pub), (Topics.JOINT_STATES, self._js_pub)):
            infos = self.get_publishers_info_by_topic(topic)
            if len(infos) > 1:
                me = (self.get_namespace().rstrip('/') + '/' + self.get_name())
                names = sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos})
                others = [n for n in names if n != me] or [me + ' (a second one)']
                found.append(f'{mine.topic_name}: {", ".join(others)}')
        return found

    def refuse_beside_other_emulator(self) -> bool:
        """At start: wait up to STARTUP_DISCOVERY_S for the graph, and stop (exit code 2) if another emulator is
        there already. The running one wins: it only stops if the newcomer stays (``_check_other_emulator``)."""
        t_end = time.monotonic() + STARTUP_DISCOVERY_S
        while not self._stop and self.context.ok():
            found = self.other_emulators()
            if found:
                self._stop_for_other_emulator(found, 'already runs on this domain')
                return True
            if time.monotonic() >= t_end:
                return False
            time.sleep(0.05)
        return False

    def start_subscribers_missing(self) -> list:
        """The nodes of ``start_after_subscribers`` that are not yet subscribed (and matched) to joint_states.
        A volatile reader that matches a writer after its first samples never gets them, so a recorder started
        first still lost the first 0.4 s of a run in about 1 of 3 starts (DDS discovery under load)."""
        names = [n.strip() for n in self.p['start_after_subscribers'].split(',') if n.strip()]
        if not names:
            return []
        infos = self.get_subscriptions_info_by_topic(self._js_pub.topic_name)
        have = {i.node_name for i in infos}
        missing = [n for n in names if n not in have]
        if not missing and self._js_pub.get_subscription_count() < len(infos):
            missing = ['(discovered, not yet matched)']
        return missing

    def wait_for_start_subscribers(self) -> bool:
        """Before the first sample: wait until every node of ``start_after_subscribers`` reads joint_states, then
        START_SUBSCRIBERS_GRACE_S; False (and a warning) after START_SUBSCRIBERS_WAIT_S or a stop."""
        if not self.p['start_after_subscribers'].strip():
            return True
        missing = self.start_subscribers_missing()
        if missing:
            self.get_logger().info(f'waiting for {", ".join(missing)} to subscribe to joint_states before the '
                                   'first sample (start_after_subscribers)')
        t_end = time.monotonic() + START_SUBSCRIBERS_WAIT_S
        while missing:
            if self._stop or not self.context.ok():
                return False
            if time.monotonic() >= t_end:
                self.get_logger().warning(f'{", ".join(missing)} did not subscribe to joint_states within '
                                          f'{START_SUBSCRIBERS_WAIT_S:.0f} s: starting without')
                return False
            time.sleep(0.02)
            missing = self.start_subscribers_missing()
        time.sleep(START_SUBSCRIBERS_GRACE_S)
        return True

    def _check_other_emulator(self, steps: int):
        """While running, about once per wall second: another emulator that appeared gets
        OTHER_EMULATOR_GRACE_S to refuse by itself (diagnostics ERROR meanwhile); if it stays, this one stops."""
        now = time.monotonic()
        if now - self._other_checked < 1.0 or not self.context.ok():
            return
        self._other_checked = now
        found = self.other_emulators()
        if not found:
            self._other_since = None
            return
        if self._other_since is None:
            self._other_since = now
            text = (f'another emulator appeared ({"; ".join(found)}); it should refuse to start beside this one; if '
                    f'it stays {OTHER_EMULATOR_GRACE_S:.0f} s, this one stops too')
            self.get_logger().error(text)
            self._publish_diagnostics(self.emu.time_s, loop_override=(2, text))
        elif now - self._other_since > OTHER_EMULATOR_GRACE_S:
            self._stop_for_other_emulator(found, 'stayed on this domain')

    def _stop_for_other_emulator(self, found, what):
        text = (f'another emulator {what} ({"; ".join(found)}): two clocks make every consumer\'s time '
                'meaningless; hw_sim stops (exit 2). Stop the other one or use another ROS_DOMAIN_ID')
        self.get_logger().error(text)
        self._publish_diagnostics(self.emu.time_s, loop_override=(2, text))
        self.exit_code = EXIT_SECOND_EMULATOR
        self._stop = True

    # ------------------------------------------------------------------ loop
    def request_stop(self):
        self._stop = True

    def _done(self, until):
        if self._stop or not self.context.ok():
            return True
        d = self.p['duration_s']
        if d > 0 and self.emu.time_s >= d - 1e-9:
            return True
        return bool(until is not None and until())

    def spin(self, executor=None, until=None):
        """Run the loop until ``duration_s``, shutdown, ``request_stop()``, ``until()`` or a second emulator.

        ``executor``: spin this one (e.g. a test's executor holding other nodes too); default: an own
        SingleThreadedExecutor on the node's context, served without spinning it (``_service_own_executor``).
        """
        own = executor is None
        ex = executor or SingleThreadedExecutor(context=self.context)
        if own:
            ex.add_node(self)
            self._own_ex = ex
        io = _NodeIO(self, ex, own)
        if own and self.refuse_beside_other_emulator():   # a process of its own: the graph is the domain's
            ex.remove_node(self)
            ex.shutdown(timeout_sec=0)
            return self.exit_code
        self.wait_for_start_subscribers()
        self._raise_priority()
        self.stats.start_window(self.emu.stats['steps'])
        self._publish(self._sample)
        loop = Loop(self.mode, self.emu.dt_s, self.stats, lockstep_timeout_s=self.p['lockstep_timeout_s'],
                    busy_wait_s=self.p['realtime_busy_wait_s'], service_every_n=self.p['executor_every_n'])
        try:
            loop.run(io, lambda: self._done(until))
        finally:
            if own:
                ex.remove_node(self)
                ex.shutdown(timeout_sec=0)
        return self.exit_code

    def _raise_priority(self):
        """Best effort: realtime mode every thread at nice -10 (Linux nice is per thread), SCHED_FIFO 10 on
        request for the loop thread and, when the node is alone in its process, the middleware threads too
        (crawler_msgs_py.node_utils.raise_priority). Paced mode: at most nice -10, never SCHED_FIFO (the loop
        sleeps and waits, it must never own a core). Lockstep and fast: normal priority."""
        kind = self.p['realtime_priority']
        if self.mode == 'paced' and kind == 'fifo':
            kind = 'nice'
        if kind == 'none' or self.mode not in ('realtime', 'paced'):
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
                if sub is not self._cmd_sub:
                    rcl_direct.take_messages(sub, lambda msg, _ns, cb=sub.callback: cb(msg), 8)
            for srv in self.services:
                rcl_direct.take_service_requests(srv, 4)
        except Exception as e:
            if not self.context.ok():
                return     # InvalidHandle at shutdown
            self._throttle.warn('service', f'serving the fault topic / parameter services directly failed '
                                           f'({type(e).__name__}: {e}); using the executor')
            self._direct_service = False

    def close(self):
        """Before the node goes: let the reliable streams deliver what was published (a recorder that stops after
        the emulator must get the last step's joint_states too, not only its clock), then end PyBullet."""
        for pub in (self._js_pub, self._gt_pub):
            try:
                pub.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT_S))
            except Exception:   # the context is already gone (shutdown by another path): nothing to flush
                pass
        self.emu.close()


class _NodeIO(LoopIO):
    """The node as the loop's hardware: its own executor served directly (a process of its own), or a shared
    executor spun (a test or a composed process with in-process commanders)."""

    def __init__(self, node: HwSimNode, executor, own: bool):
        self.node, self.ex, self.own = node, executor, own
        self._waiter = rcl_direct.SubscriptionWaiter(node.context, node._cmd_sub) if own else None

    def step(self):
        self.node.step()

    def poll(self) -> int:
        return self.node.poll_commands()

    def service(self):
        if self.own:
            self.node._service_own_executor()
        else:
            self.ex.spin_once(timeout_sec=0)

    def wait(self, timeout_s: float):
        if not self.own:
            # a shared executor: it wakes on the command and runs in-process commanders
            self.ex.spin_once(timeout_sec=min(timeout_s, 0.001))
            return
        try:
            # the commanders are other processes: block on the command subscription alone
            self._waiter.wait(timeout_s)
        except Exception as e:   # InvalidHandle at shutdown
            if self.node.context.ok():
                self.node._throttle.warn('wait', f'waiting for joint_commands failed: {e}')
                time.sleep(min(timeout_s, 0.001))

    def answered(self) -> bool:
        return self.node.answers.newest_answered

    def commander_present(self) -> bool:
        node = self.node
        try:
            node._commander_present = node.count_publishers(Topics.JOINT_COMMANDS) > 0
        except Exception:   # the context went down under us: the loop's done() ends it next
            if node.context.ok():
                raise
        return node._commander_present

    def check_graph(self, steps: int):
        self.node._check_other_emulator(steps)


def parameter_schema():
    """Every parameter of the node: config.SPECS and robot.*; the command line is checked against it."""
    return config.SCHEMA + ROBOT_SCHEMA


def main(args=None):
    return run_node(HwSimNode, args, check_args=checked_arguments(parameter_schema, 'hw_sim'))


if __name__ == '__main__':
    raise SystemExit(main())
