"""bag_play: replay a rosbag2 bag (MCAP or sqlite3) on its original timing, publishing the recorded bytes raw.

    crawler-bag-play BAG [--rate R] [--start-offset S] [--topics T ...] [--loop] [--clock]

- Timing: the bag timestamps (sim time when recorded with ``bag_record --time sim``), scaled by ``--rate``.
- ``--clock``: publish /clock at each message's bag time (before the message), so nodes with use_sim_time run
  on the bag's time; the recorded /clock topic is then not replayed (one clock source only).
  Typical offline re-run of the odometry on a recorded walk:
      crawler-odometry --ros-args -p use_sim_time:=true &
      crawler-bag-play walk_bag --clock --topics joint_states
- ``--start-offset S`` skips the first S seconds; the last message of each latched topic before that point
  (velocity envelope, safety value, leg loss) is still published first, as a late joiner would get it.
- Raw publishing: the serialized CDR is sent as is, no deserialise/serialise round trip.
- Topics whose type is not installed here are reported and skipped; a truncated or unclosed bag is refused with
  a clear message (and the recovery command).
"""
import argparse
import signal
import sys
import threading
import time
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

import rclpy
from rclpy.node import Node

from .bag_common import (BagError, UnknownTypeError, clock_cdr_from_ns, import_msg_type, open_reader,
                         publisher_qos_for_replay)


def _norm(t: str) -> str:
    return t if t.startswith('/') else '/' + t


class BagPlayer(Node):
    """Publishes the messages of ``bag``; ``run()`` paces them on the wall clock, ``step()`` (tests, offline
    re-runs in-process) publishes the next one immediately."""

    def __init__(self, bag, topics: Optional[Iterable[str]] = None, rate: float = 1.0,
                 start_offset_s: float = 0.0, loop: bool = False, clock: bool = False,
                 node_name: str = 'bag_play', context=None, log=print, **node_kwargs):
        super().__init__(node_name, context=context, **node_kwargs)
        if not rate > 0:
            raise BagError(f'rate must be > 0, got {rate}')
        if start_offset_s < 0:
            raise BagError(f'start offset must be >= 0, got {start_offset_s}')
        self.bag = bag
        self.rate = float(rate)
        self.loop = loop
        self.clock = clock
        self.start_offset_ns = int(start_offset_s * 1e9)
        self._log = log
        reader = open_reader(bag)     # BagError for a missing / truncated bag, before anything is published
        try:
            self.start_ns = reader.start_time
            self.end_ns = reader.end_time
            conns = list(reader.connections)
        finally:
            reader.close()
        wanted = None if not topics else {_norm(t) for t in topics}
        self.published: Dict[str, int] = {}
        self.skipped: Dict[str, str] = {}
        self._pubs: Dict[str, object] = {}
        self._latched = set()
        present = {c.topic for c in conns}
        for t in sorted((wanted or set()) - present):
            self.skipped[t] = 'not in the bag'
        for c in conns:
            if wanted is not None and c.topic not in wanted:
                continue
            if clock and c.topic == '/clock':
                continue    # the player is the clock source
            if c.topic in self._pubs:
                continue
            try:
                cls = import_msg_type(c.msgtype)
            except UnknownTypeError as e:
                self.skipped[c.topic] = str(e)
                continue
            offered = c.ext.offered_qos_profiles if hasattr(c.ext, 'offered_qos_profiles') else []
            qos = publisher_qos_for_replay(offered)
            if qos.durability.name == 'TRANSIENT_LOCAL':
                self._latched.add(c.topic)
            self._pubs[c.topic] = self.create_publisher(cls, c.topic, qos)
            self.published[c.topic] = 0
        for t, why in self.skipped.items():
            self._log(f'[bag_play] not replaying {t}: {why}')
        self._clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock
            from crawler_msgs_py.ros import QOS_CLOCK_PUB
            self._clock_pub = self.create_publisher(Clock, '/clock', QOS_CLOCK_PUB)
        self._last_clock_ns = None
        self._iter: Optional[Iterator] = None
        self.loops_done = 0

    @property
    def topics(self) -> List[str]:
        return sorted(self._pubs)

    def publisher(self, topic: str):
        return self._pubs[_norm(topic)]

    # ------------------------------------------------------------------ message stream
    def _one_pass(self) -> Iterator[Tuple[str, int, bytes]]:
        reader = open_reader(self.bag)
        try:
            conns = [c for c in reader.connections if c.topic in self._pubs]
            t_first = self.start_ns + self.start_offset_ns
            held: Dict[str, Tuple[int, bytes]] = {}
            released = self.start_offset_ns == 0
            for conn, t, raw in reader.messages(connections=conns):
                if t < t_first:
                    if conn.topic in self._latched:
                        held[conn.topic] = (t, bytes(raw))
                    continue
                if not released:
                    for topic, (_, data) in held.items():   # late-joiner view of the latched state
                        yield topic, t, data
                    released = True
                yield conn.topic, t, bytes(raw)
        except BagError:
            raise
        except Exception as e:
            raise BagError(f'bag {self.bag}: storage damaged while reading ({type(e).__name__}: {e}); '
                           f'try `crawler-bag-record --recover {self.bag}`') from None
        finally:
            reader.close()

    def _stream(self) -> Iterator[Tuple[str, int, bytes]]:
        while True:
            yield from self._one_pass()
            self.loops_done += 1
            if not self.loop:
                return

    def publish(self, topic: str, t_ns: int, data: bytes):
        if self._clock_pub is not None and t_ns != self._last_clock_ns:
            self._clock_pub.publish(clock_cdr_from_ns(t_ns))
            self._last_clock_ns = t_ns
        self._pubs[topic].publish(data)
        self.published[topic] += 1

    def step(self) -> Optional[Tuple[str, int]]:
        """Publish the next message now; (topic, bag time ns) or None at the end."""
        if self._iter is None:
            self._iter = self._stream()
        try:
            topic, t, data = next(self._iter)
        except StopIteration:
            return None
        self.publish(topic, t, data)
        return topic, t

    def run(self, stop: Optional[threading.Event] = None, progress_period_s: float = 0.0) -> Dict[str, int]:
        """Replay on the bag's timing scaled by ``rate``; returns {topic: messages published}."""
        stop = stop or threading.Event()
        wall0 = None
        pass_base_ns = 0
        last_t = None
        last_progress = time.monotonic()
        for topic, t, data in self._stream():
            if stop.is_set():
                break
            if last_t is not None and t < last_t:   # a new loop: keep wall time running forward
                pass_base_ns += last_t - t
            last_t = t
            bag_elapsed = (t + pass_base_ns - self.start_ns - self.start_offset_ns) / 1e9
            if wall0 is None:
                wall0 = time.monotonic() - bag_elapsed / self.rate
            delay = wall0 + bag_elapsed / self.rate - time.monotonic()
            if delay > 0:
                stop.wait(delay)
                if stop.is_set():
                    break
            self.publish(topic, t, data)
            if progress_period_s and time.monotonic() - last_progress > progress_period_s:
                last_progress = time.monotonic()
                self._log(f'[bag_play] t = {(t - self.start_ns) / 1e9:8.3f} s of '
                          f'{(self.end_ns - self.start_ns) / 1e9:.3f} s')
        return dict(self.published)


def build_parser():
    p = argparse.ArgumentParser(prog='crawler-bag-play', description=__doc__.split('\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('bag', help='bag directory (or its .mcap / .db3 file)')
    p.add_argument('-r', '--rate', type=float, default=1.0, help='playback rate factor (default 1)')
    p.add_argument('--start-offset', type=float, default=0.0, help='skip the first S seconds of the bag')
    p.add_argument('--topics', nargs='+', help='replay only these topics')
    p.add_argument('-l', '--loop', action='store_true', help='start again at the end')
    p.add_argument('--clock', action='store_true', help='publish /clock from the bag timestamps')
    p.add_argument('--wait-subscribers', type=float, default=1.0,
                   help='wall seconds to let subscribers match before the first message (default 1)')
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from rclpy.signals import SignalHandlerOptions
    from crawler_msgs_py.node_utils import cli_arguments
    args = build_parser().parse_args(cli_arguments('crawler-bag-play', argv))
    stop = threading.Event()
    rclpy.init(args=['crawler-bag-play'] + argv, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    player = None
    code = 0
    try:
        player = BagPlayer(args.bag, topics=args.topics, rate=args.rate, start_offset_s=args.start_offset,
                           loop=args.loop, clock=args.clock)
        if not player.topics:
            print('[bag_play] ERROR: nothing to replay', file=sys.stderr)
            return 1
        print(f'[bag_play] replaying {args.bag}: {", ".join(player.topics)} at rate {args.rate}')
        stop.wait(max(0.0, args.wait_subscribers))   # discovery: a message published before matching is lost
        counts = player.run(stop, progress_period_s=5.0)
        for t, n in sorted(counts.items()):
            print(f'[bag_play]   {t:32s} {n:8d} messages')
    except BagError as e:
        print(f'[bag_play] ERROR: {e}', file=sys.stderr)
        code = 1
    finally:
        if player is not None:
            player.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
