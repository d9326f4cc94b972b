"""bag_record: record topics of the graph into a rosbag2 bag (MCAP default, sqlite3 by option) with rosbags.

    crawler-bag-record [-o BAG] [--storage mcap|sqlite3] [--all | TOPIC ...] [--time sim|wall] [--duration S] [--tf]
    crawler-bag-record --recover BAG [-o OUT]          # rewrite a bag whose recorder was killed

- Default topics: every topic of the contract (``Topics.contract()``); ``--all`` records whatever the graph has.
- Topics are found by name in the ROS graph (polled every 0.25 s, so a topic that appears later is picked up);
  the type comes from the graph too. Types that cannot be imported or have no definition in the ROS 2 Jazzy
  type store are reported and skipped, never crashed on.
- Raw subscriptions: the callback gets the CDR bytes as received and they go into the bag untouched
  (``serialize_message`` under Fast DDS returns buffers with trailing garbage, DESIGN.md).
- Subscription QoS: QOS_ESTIMATOR (reliable, depth 2000: every 1 kHz sample), best-effort only if a publisher is,
  transient-local when the publishers are latched. The publishers' QoS goes into the bag (offered_qos_profiles).
- Writing happens in a separate thread; the executor thread only queues bytes.
- Timestamps: ``--time sim`` (default) stamps each message with the latest /clock received (the emulator is the
  clock, so a bag replays on sim-time pacing; without any /clock publisher for ``--clock-wait`` s, default 1, it
  falls back to wall time); ``--time wall`` uses the receive wall time, like ros2 bag.
- Start: the contract topics are subscribed and the type store loaded (seconds; messages received meanwhile wait
  in memory), then ``[bag_record] ready`` is printed. A
  bag starts with the first message of every topic when the publishers start after that line and wait for
  their subscriptions to match before publishing (a publisher that sends at once loses its first ~40 ms to DDS
  matching, bench/bag_record_start.py). Until the first /clock, messages are held and get its stamp.
- SIGINT/SIGTERM close the bag cleanly and print the message counts. Every 0.1 s of wall time the MCAP chunk
  being filled is closed and the file flushed (sqlite3: committed), so a SIGKILL loses at most the messages
  received in the last 0.1 s (plus any writer backlog); ``--recover`` gets back everything before that.
  ``--recover`` is idempotent: a complete bag is left alone, an earlier recovery of the same bag is replaced.
"""
import argparse
import collections
import datetime
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Dict, Iterable, List, Optional

import rclpy
from rclpy.node import Node

from crawler_msgs_py.layout import Topics

from .bag_common import (CONTRACT_LATCHED, CONTRACT_TYPES, FLUSH_PERIOD_S, BagError, UnknownTypeError,
                         clock_ns_from_cdr, has_definition, import_msg_type, make_durable, make_executor,
                         prepare_for_recording, qos_to_rosbags, recover_bag, subscription_qos_for, typestore)

_WRITER_PERIOD_S = 0.01
_ADD = object()
ROBOT_DESCRIPTION = 'robot_description'
TF_TOPIC, TF_STATIC_TOPIC = '/tf', '/tf_static'
READY_TEXT = '[bag_record] ready'    # printed once the recorder is subscribed (see main)
STATUS_TEXT = '[bag_record] status'  # --status-period: counts received and on disk (safe from a SIGKILL)


class BagRecorder(Node):
    """Records ``topics`` (None = the contract, ``record_all`` = every topic of the graph) into ``out``."""

    def __init__(self, out, topics: Optional[Iterable[str]] = None, record_all: bool = False,
                 storage: str = 'mcap', time_source: str = 'sim', node_name: str = 'bag_record',
                 context=None, discovery_period_s: float = 0.25, log=print, threaded: bool = True,
                 presubscribe: bool = True, derive_tf: bool = False, tf_period_s: float = 0.02,
                 status_period_s: float = 0.0, clock_wait_s: float = 1.0, **node_kwargs):
        super().__init__(node_name, context=context, **node_kwargs)
        from rosbags.rosbag2 import StoragePlugin, Writer
        if storage not in ('mcap', 'sqlite3'):
            raise BagError(f'unknown storage {storage!r}: expected mcap or sqlite3')
        if time_source not in ('sim', 'wall'):
            raise BagError(f'unknown time source {time_source!r}: expected sim or wall')
        self._log = log
        self.out = Path(out)
        self.record_all = record_all
        # the contract, and the robot model hw_sim publishes latched (viewers need it next to /tf)
        wanted = list((*Topics.contract(), ROBOT_DESCRIPTION) if topics is None else topics)
        self.wanted = list(dict.fromkeys(self._resolve(t) for t in wanted))
        self.time_source = time_source
        # With threaded=True every writer call happens in the writer thread (sqlite3 objects are bound to the
        # thread that created them).
        self._writer = Writer(self.out, version=8,
                              storage_plugin=StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3)
        self.error: Optional[str] = None
        self._subs: Dict[str, object] = {}
        self._conns: Dict[str, object] = {}
        self.received: Dict[str, int] = {}
        self.written: Dict[str, int] = {}
        self.types: Dict[str, str] = {}
        self.skipped: Dict[str, str] = {}
        self._clock_ns: Optional[int] = None
        self._clock_in_graph = False
        self._closed = False
        self._added = set()       # topics whose bag connection is queued
        self._mismatch = set()
        self._tf = _TfDeriver(self, tf_period_s) if derive_tf else None
        self._tf_types = derive_tf
        self.durable = 0                   # messages a SIGKILL can no longer lose
        self._clock_wait_ns = int(clock_wait_s * 1e9)
        self._status_period_s = status_period_s
        self._last_status = 0.0
        # deque.append is atomic and wakes nobody: the writer thread drains it every few ms (no GIL ping-pong
        # per message). In-process use next to other nodes (threaded=False) writes in the callback instead.
        self._queue: 'collections.deque' = collections.deque()
        self._pending: List[tuple] = []      # messages waiting for the first /clock
        self._threaded = threaded
        self._stop_writer = threading.Event()
        self._opened = threading.Event()
        # Set once the type store (and, for derive_tf, the serializers) is loaded: seconds (3.3 s measured on a
        # loaded machine). Until then received messages wait in memory, where a SIGKILL loses them; the ready
        # line of main() is printed after it.
        self.writer_ready = threading.Event()
        if threaded:
            self._thread = threading.Thread(target=self._write_loop, name='bag_writer', daemon=True)
            self._thread.start()
            self._opened.wait()
        else:
            self._thread = None
            self._open()
            self._load_types()
        if self.error:
            raise BagError(self.error)
        self._timer = self.create_timer(discovery_period_s, self.discover)
        if presubscribe:
            self.presubscribe()
        self.discover()

    # ------------------------------------------------------------------ graph discovery
    def _resolve(self, name: str) -> str:
        try:
            return self.resolve_topic_name(name)
        except Exception:   # older rclpy: expand relative names against the namespace by hand
            if name.startswith('/'):
                return name
            ns = self.get_namespace().rstrip('/')
            return f'{ns}/{name}'

    def presubscribe(self):
        """Subscribe right away to the wanted topics whose type the contract fixes, so the first messages of
        nodes started together with the recorder are not lost to the discovery poll. The bag connection (with
        the publishers' QoS) is made when the publisher shows up in the graph or its first message arrives."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from crawler_msgs_py.ros import QOS_ESTIMATOR
        for name in self.wanted:
            rel = name[len(self.get_namespace().rstrip('/')) + 1:] if not name == '/clock' else name
            type_name = CONTRACT_TYPES.get(rel)
            if type_name is None or name in self._subs:
                continue
            latched = rel in CONTRACT_LATCHED
            # a transient-local reader only matches transient-local writers: the contract's latched topics
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10 if latched else QOS_ESTIMATOR.depth,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            try:
                msg_cls = import_msg_type(type_name)
            except UnknownTypeError as e:
                self._skip(name, str(e))
                continue
            self._subscribe(name, type_name, msg_cls, qos)

    def _subscribe(self, name, type_name, msg_cls, qos):
        self.types[name] = type_name
        self.received[name] = 0
        self.written[name] = 0
        is_clock = name == '/clock'
        self._subs[name] = self.create_subscription(
            msg_cls, name, (lambda data, n=name, k=is_clock: self._on_raw(n, k, data)), qos, raw=True)
        self._log(f'[bag_record] recording {name} ({type_name})')

    def _add_connection(self, name) -> bool:
        """Queue the bag connection of ``name`` with its publishers' offered QoS (once); False if no publisher
        is known yet. FIFO: the writer adds it before any message of the topic."""
        if name in self._added:
            return True
        infos = self.get_publishers_info_by_topic(name)
        if not infos:
            return False
        self._added.add(name)
        self._submit((_ADD, name, self.types[name], [qos_to_rosbags(i.qos_profile) for i in infos]))
        return True

    def discover(self):
        """Subscribe to every wanted topic that has appeared in the graph (called periodically)."""
        if self._closed:
            return
        self._clock_in_graph = self.count_publishers('/clock') > 0
        for name, types in self.get_topic_names_and_types():
            if name in self.skipped:
                continue
            if name in self._subs:
                if name not in self._added and self.types[name] in types:
                    self._add_connection(name)
                elif self.types[name] not in types and name not in self._mismatch:
                    self._mismatch.add(name)
                    self._log(f'[bag_record] {name} is published as {types}, the contract says '
                              f'{self.types[name]}: not recorded')
                continue
            if not self.record_all and name not in self.wanted:
                continue
            if len(types) != 1:
                self._skip(name, f'published with several types {types}')
                continue
            type_name = types[0]
            try:
                msg_cls = import_msg_type(type_name)
            except UnknownTypeError as e:
                self._skip(name, str(e))
                continue
            if not has_definition(type_name):
                self._skip(name, f'type {type_name!r} has no definition in the ROS 2 Jazzy type store')
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue   # only subscribers so far: wait for a publisher to learn its QoS
            self._subscribe(name, type_name, msg_cls, subscription_qos_for([i.qos_profile for i in infos]))
            self._add_connection(name)

    def _skip(self, name, why):
        self.skipped[name] = why
        self._log(f'[bag_record] not recording {name}: {why}')

    # ------------------------------------------------------------------ receive (executor thread)
    def _on_raw(self, name, is_clock, data: bytes):
        if is_clock:
            try:
                self._clock_ns = clock_ns_from_cdr(data)
            except BagError:
                pass
        wall = time.time_ns()
        # None before the first /clock: the writer stamps it with the first clock
        t = wall if self.time_source == 'wall' else self._clock_ns
        if name not in self._added and not self._add_connection(name):
            # a message from a publisher the graph does not list yet: offered QoS unknown, record without
            self._added.add(name)
            self._submit((_ADD, name, self.types[name], []))
        self.received[name] += 1
        self._submit((name, t, wall, data))

    # ------------------------------------------------------------------ write (own thread)
    def _submit(self, item):
        if self._threaded:
            self._queue.append(item)
        else:
            self._handle(item)

    def _open(self):
        try:
            self._writer.open()
            prepare_for_recording(self._writer)
        except Exception as e:   # e.g. the output directory exists: rosbags refuses to overwrite
            self.error = f'cannot create bag {self.out}: {e}'
        self._last_flush = time.monotonic()
        self._opened.set()

    def _load_types(self):
        ts = typestore()
        if self._tf_types:
            # rosbags generates a type's (de)serializer on first use (~1 s here): now, not in the middle of the run
            for name in ('sensor_msgs/msg/JointState', 'nav_msgs/msg/Odometry', 'std_msgs/msg/String',
                         'tf2_msgs/msg/TFMessage'):
                ts.get_msgdef(name)
        self.writer_ready.set()

    def _write_loop(self):
        self._open()
        if self.error:
            return
        self._load_types()     # subscriptions exist meanwhile: their messages queue up, none is lost
        while not self._stop_writer.is_set():
            self._stop_writer.wait(_WRITER_PERIOD_S)
            self._drain_queue()
        self._drain_queue()
        self._finish()

    def _drain_queue(self):
        q = self._queue
        n = 0
        while q:
            self._handle(q.popleft())
            n += 1
            if n % 512 == 0:     # a long backlog (machine under load) must not hold back the flush
                self._housekeeping()
        self._housekeeping()

    def _handle(self, item):
        try:
            if item[0] is _ADD:
                _, name, type_name, qos = item
                self._conns[name] = self._writer.add_connection(name, type_name, typestore=typestore(),
                                                                offered_qos_profiles=qos)
                return
            name, t, wall, data = item
            if t is None:
                self._pending.append(item)
                return
            for p in self._pending:
                self._write(p[0], t, p[3])
            self._pending.clear()
            self._write(name, t, data)
            if self._tf is not None:
                self._tf.after(name, t, data)
        except Exception as e:     # report, keep the recording alive
            self.error = f'{type(e).__name__}: {e}'
            self._log(f'[bag_record] write failed: {self.error}')
        if not self._threaded:
            self._housekeeping()

    def _housekeeping(self):
        pending = self._pending
        if pending and not self._clock_in_graph and time.time_ns() - pending[0][2] > self._clock_wait_ns:
            # No /clock in the graph: sim time cannot be had, fall back to receive wall time.
            self.time_source = 'wall'
            self._log(f'[bag_record] no /clock publisher for {self._clock_wait_ns / 1e9:g} s: stamping with wall time')
            for p in pending:
                self._write(p[0], p[2], p[3])
            pending.clear()
        if time.monotonic() - self._last_flush >= FLUSH_PERIOD_S:
            self._last_flush = time.monotonic()
            try:
                make_durable(self._writer)
                self.durable = sum(self.written.values())
            except Exception as e:
                self._log(f'[bag_record] flush failed: {e}')
            if self._status_period_s > 0 and self._last_flush - self._last_status >= self._status_period_s:
                self._last_status = self._last_flush
                self._log(f'{STATUS_TEXT}: {sum(self.received.values())} received, {self.durable} durable')

    def _finish(self):
        try:
            # Messages that never saw a clock (no /clock in the graph): wall time is the only stamp left.
            for p in self._pending:
                self._write(p[0], p[2], p[3])
            self._pending.clear()
            self._writer.close()
        except Exception as e:
            self.error = f'closing the bag failed: {type(e).__name__}: {e}'
            self._log(f'[bag_record] {self.error}')

    def _write(self, name, t, data):
        self._writer.write(self._conns[name], int(t), data)
        self.written[name] += 1

    # ------------------------------------------------------------------ status / close
    @property
    def recording(self) -> List[str]:
        """Topics with a publisher and a bag connection (pre-subscribed topics join when they appear)."""
        return sorted(self._added)

    def backlog(self) -> int:
        """Messages received but not yet in the bag."""
        return sum(self.received.values()) - sum(self.written.values())

    def close(self) -> Dict[str, int]:
        """Stop receiving, write what is queued, close the bag; returns {topic: messages written}."""
        if self._closed:
            return dict(self.written)
        self._closed = True
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._timer.cancel()
        if self._thread is not None:
            self._stop_writer.set()
            self._thread.join()
        elif self._writer.storage is not None:
            self._finish()
        missing = [t for t in self.wanted if t not in self._added and t not in self.skipped]
        for t in list(self.written):
            if t not in self._added:      # pre-subscribed, but no publisher ever appeared: not in the bag
                del self.written[t]
        self._log(f'[bag_record] closed {self.out}')
        for name in sorted(self.written):
            self._log(f'[bag_record]   {name:32s} {self.written[name]:8d} messages ({self.types[name]})')
        for name in missing:
            self._log(f'[bag_record]   {name:32s} never published')
        for name, why in self.skipped.items():
            self._log(f'[bag_record]   {name:32s} skipped: {why}')
        return dict(self.written)


class _TfDeriver:
    """Writes /tf (body pose + revolute joints, every ``period_s`` of bag time) and, once, /tf_static (fixed
    joints) into the recorder's bag from the messages it records (crawler_bringup.bag_tf). The body pose is
    odom -> base_link from the odometry when it is recorded (what the odometry node puts on /tf where tf2_msgs
    imports), else world -> base_link from ground_truth/odom. The URDF is the recorded robot_description; if none
    arrived before the first transform, crawler_description's URDF is written as robot_description too."""

    def __init__(self, rec: 'BagRecorder', period_s: float):
        self.rec = rec
        self.period_ns = int(period_s * 1e9)
        self.js_topic = rec._resolve(Topics.JOINT_STATES)
        self.odom_topic = rec._resolve(Topics.ODOM)
        self.gt_topic = rec._resolve(Topics.GROUND_TRUTH)
        self.rd_topic = rec._resolve(ROBOT_DESCRIPTION)
        self.latest: Dict[str, bytes] = {}
        self.next_ns = None
        self.tree = None
        self.conn = None

    def after(self, name, t, data):
        if name in (self.js_topic, self.odom_topic, self.gt_topic, self.rd_topic):
            self.latest[name] = data
        elif name in (TF_TOPIC, TF_STATIC_TOPIC):
            return
        rec = self.rec
        if TF_TOPIC in rec._subs:      # the graph publishes /tf itself: record that, derive nothing
            return
        pose = self.odom_topic if self.odom_topic in rec._added else self.gt_topic
        if self.js_topic not in self.latest or pose not in self.latest or (self.next_ns is not None
                                                                          and t < self.next_ns):
            return
        self.next_ns = t + self.period_ns
        from .bag_tf import UrdfTree, body_transform, tf_message
        ts = typestore()
        if self.tree is None:
            self._start(ts, t, UrdfTree, tf_message)
        js = ts.deserialize_cdr(self.latest[self.js_topic], 'sensor_msgs/msg/JointState')
        od = ts.deserialize_cdr(self.latest[pose], 'nav_msgs/msg/Odometry')
        msg = tf_message(ts, t, [body_transform(od), *self.tree.moving(dict(zip(js.name, js.position)))])
        rec._writer.write(self.conn, t, ts.serialize_cdr(msg, 'tf2_msgs/msg/TFMessage'))
        rec.written[TF_TOPIC] = rec.written.get(TF_TOPIC, 0) + 1

    def _start(self, ts, t, UrdfTree, tf_message):
        rec = self.rec
        urdf = None
        if self.rd_topic in self.latest:
            urdf = ts.deserialize_cdr(self.latest[self.rd_topic], 'std_msgs/msg/String').data
        else:
            from crawler_description.model import RobotModel
            from crawler_description.urdf import urdf_string
            urdf = urdf_string(RobotModel.from_yaml())
            rec._log('[bag_record] no robot_description recorded yet: writing crawler_description\'s URDF')
            if self.rd_topic not in rec._conns:
                rec._conns[self.rd_topic] = rec._writer.add_connection(
                    self.rd_topic, 'std_msgs/msg/String', typestore=ts, offered_qos_profiles=[_latched_qos()])
                rec.types[self.rd_topic] = 'std_msgs/msg/String'
                rec._added.add(self.rd_topic)
            rec._writer.write(rec._conns[self.rd_topic], t,
                              ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=urdf), 'std_msgs/msg/String'))
            rec.written[self.rd_topic] = rec.written.get(self.rd_topic, 0) + 1
        self.tree = UrdfTree(urdf)
        static = rec._writer.add_connection(TF_STATIC_TOPIC, 'tf2_msgs/msg/TFMessage', typestore=ts,
                                            offered_qos_profiles=[_latched_qos()])
        rec._writer.write(static, t, ts.serialize_cdr(tf_message(ts, t, self.tree.static()),
                                                      'tf2_msgs/msg/TFMessage'))
        rec.written[TF_STATIC_TOPIC] = 1
        rec.types[TF_STATIC_TOPIC] = rec.types[TF_TOPIC] = 'tf2_msgs/msg/TFMessage'
        rec._added |= {TF_STATIC_TOPIC, TF_TOPIC}
        self.conn = rec._writer.add_connection(TF_TOPIC, 'tf2_msgs/msg/TFMessage', typestore=ts)


def _latched_qos():
    """Offered QoS of a latched publisher (reliable, transient local), so a player republishes it latched."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
               QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


def default_bag_name() -> str:
    return datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def build_parser():
    p = argparse.ArgumentParser(prog='crawler-bag-record', description=__doc__.split('\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('topics', nargs='*', help='topics to record (default: every topic of the contract)')
    p.add_argument('-o', '--output', help='bag directory to create (default: rosbag2_<date-time>)')
    p.add_argument('-a', '--all', action='store_true', help='record every topic of the graph')
    p.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--time', choices=('sim', 'wall'), default='sim',
                   help='message timestamps: latest /clock (default) or receive wall time')
    p.add_argument('--duration', type=float, default=0.0, help='stop after this many wall seconds (0 = never)')
    p.add_argument('--tf', action='store_true',
                   help='also write /tf and /tf_static computed from odom (else ground_truth/odom), joint_states '
                        'and robot_description, where no node can publish tf2_msgs (PyPI wheels)')
    p.add_argument('--clock-wait', type=float, default=1.0, metavar='S',
                   help='--time sim: wall seconds to hold messages for a /clock publisher before stamping with wall '
                        'time (default 1; a supervisor starting the emulator after the recorder passes more)')
    p.add_argument('--status-period', type=float, default=0.0, metavar='S',
                   help='print the messages received and durable (safe from a SIGKILL) every S wall seconds')
    p.add_argument('--recover', metavar='BAG', help='rewrite a bag whose recorder was killed, then exit')
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from crawler_msgs_py.node_utils import cli_arguments
    args = build_parser().parse_args(cli_arguments('crawler-bag-record', argv))
    if args.recover:
        try:
            res = recover_bag(args.recover, args.output)
        except BagError as e:
            print(f'[bag_record] ERROR: {e}', file=sys.stderr)
            return 1
        if res.output is None:
            print(f'[bag_record] {res.source} is complete (closed by its recorder): nothing to recover')
            return 0
        print(f'[bag_record] recovered {res.source} -> {res.output}'
              f'{" (replacing an earlier recovery)" if res.replaced else ""}'
              f' ({res.truncated_bytes} trailing bytes of an unfinished chunk dropped)')
        for t, n in sorted(res.counts.items()):
            print(f'[bag_record]   {t:32s} {n:8d} messages')
        for t, why in res.skipped.items():
            print(f'[bag_record]   {t:32s} skipped: {why}')
        return 0
    stop = threading.Event()
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=['crawler-bag-record'] + argv, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rec = None
    try:
        rec = BagRecorder(args.output or default_bag_name(), topics=args.topics or None, record_all=args.all,
                          derive_tf=args.tf, status_period_s=args.status_period, clock_wait_s=args.clock_wait,
                          storage=args.storage,
                          time_source=args.time, log=lambda line: print(line, flush=True))
        ex = make_executor()
        ex.add_node(rec)
        # A supervisor (bringup) starts the publishers after this line: the subscriptions then exist before the
        # first message, and the recorder can make what it gets durable at once.
        while not rec.writer_ready.is_set() and not stop.is_set() and rec.error is None:
            ex.spin_once(timeout_sec=0.05)
        print(f'{READY_TEXT}: subscribed to {len(rec._subs)} topics, writing {rec.out}', flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else float('inf')
        while not stop.is_set() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
    except BagError as e:
        print(f'[bag_record] ERROR: {e}', file=sys.stderr)
        return 1
    except Exception as e:  # e.g. the output exists: say it in one line
        print(f'[bag_record] ERROR: {type(e).__name__}: {e}', file=sys.stderr)
        return 1
    finally:
        if rec is not None:
            rec.close()
            rec.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
