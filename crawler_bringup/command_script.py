"""command_script: play a YAML timeline of operator commands on sim time.

    crawler-command-script FILE.yaml [--rate 20] [--hold] [--ros-args ...]
    crawler-command-script demo_course          # a name is looked up in params/commands/, then scenarios/
    crawler-command-script step_up_4cm          # a scenario file (batch runner format) plays its commands

File format (times in sim seconds from the first /clock the script sees):

    end_s: 30.0                 # optional; default: the last event time
    segments:                   # optional named spans, used by reports (crawler-demo)
      - {name: flat walk, t0: 1.0, t1: 7.0}
    commands:
      - {t: 0.0, safety_value: true}
      - {t: 1.0, cmd_vel: [0.05, 0.0, 0.0]}          # vx [m/s], vy [m/s], wz [rad/s]
      - {t: 9.0, leg_loss: [L1]}                      # the lost legs ([] = all functional)
      - {t: 12.0, cmd_vel: [0.0, 0.0, 0.0], leg_loss: []}

``cmd_vel`` is republished at ``--rate`` (sim time) so a command timeout in the walking layer never trips;
``safety_value`` and ``leg_loss`` are latched and published when their event comes. ``CommandTimeline`` is the
ROS-free part (parsing, validation, what is due when); the demo and the batch runner can use it directly.
"""
import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

from crawler_msgs_py.layout import LEGS, MessageError, encode_leg_loss

KINDS = ('cmd_vel', 'safety_value', 'leg_loss')


class TimelineError(ValueError):
    """The command file is malformed; the text names the entry and the field."""


@dataclass(frozen=True)
class Event:
    t_s: float
    kind: str        # one of KINDS
    value: object    # (vx, vy, wz) | bool | tuple of lost legs


class CommandTimeline:
    def __init__(self, events: Sequence[Event], end_s: Optional[float] = None, name: str = ''):
        self.events: List[Event] = sorted(events, key=lambda e: e.t_s)
        last = self.events[-1].t_s if self.events else 0.0
        self.end_s = last if end_s is None else float(end_s)
        if self.end_s < last:
            raise TimelineError(f'{name}: end_s {self.end_s} is before the last event at {last} s')
        self.name = name
        self.segments: List[Tuple[str, float, float]] = []
        self._next = 0

    # ---------------------------------------------------------------- parsing
    @classmethod
    def from_scenario(cls, doc: dict, name: str = '<scenario>') -> 'CommandTimeline':
        """A scenario file of params/scenarios (the batch runner's format: ``commands`` with t_s, vx_mps, vy_mps,
        wz_dps; ``leg_loss`` with t_s, lost; ``safety_value`` 0/1; ``duration_s``) as a timeline."""
        events = []
        if 'safety_value' in doc:
            events.append(Event(0.0, 'safety_value', bool(doc['safety_value'])))
        for key, kind in (('commands', 'cmd_vel'), ('leg_loss', 'leg_loss')):
            items = doc.get(key) or []
            if not isinstance(items, list):
                raise TimelineError(f'{name}: "{key}" must be a list')
            for i, e in enumerate(items):
                where = f'{name}: {key}[{i}]'
                if not isinstance(e, dict) or 't_s' not in e:
                    raise TimelineError(f'{where}: each entry needs a time "t_s"')
                t = e['t_s']
                if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
                    raise TimelineError(f'{where}: t_s = {t!r} must be a finite number >= 0 [s]')
                if kind == 'cmd_vel':
                    v = [e.get('vx_mps', 0.0), e.get('vy_mps', 0.0), math.radians(e.get('wz_dps', 0.0))
                         if isinstance(e.get('wz_dps', 0.0), (int, float)) else e.get('wz_dps')]
                else:
                    v = e.get('lost', [])
                events.append(Event(float(t), kind, cls._value(kind, v, where)))
        end_s = doc.get('duration_s')
        tl = cls(events, float(end_s) if isinstance(end_s, (int, float)) else None, name)
        return tl

    @staticmethod
    def is_scenario(doc) -> bool:
        return isinstance(doc, dict) and ('duration_s' in doc or any(
            isinstance(e, dict) and 't_s' in e for e in (doc.get('commands') or [])))

    @classmethod
    def from_dict(cls, doc: dict, name: str = '<dict>') -> 'CommandTimeline':
        if cls.is_scenario(doc):
            return cls.from_scenario(doc, name)
        if not isinstance(doc, dict) or 'commands' not in doc:
            raise TimelineError(f'{name}: expected a mapping with a "commands" list')
        unknown = set(doc) - {'commands', 'end_s', 'description', 'segments'}
        if unknown:
            raise TimelineError(f'{name}: unknown top-level key(s) {sorted(unknown)}')
        entries = doc['commands']
        if not isinstance(entries, list):
            raise TimelineError(f'{name}: "commands" must be a list')
        events = []
        for i, e in enumerate(entries):
            where = f'{name}: commands[{i}]'
            if not isinstance(e, dict) or 't' not in e:
                raise TimelineError(f'{where}: each command needs a time "t"')
            t = e['t']
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
                raise TimelineError(f'{where}: t = {t!r} must be a finite number >= 0 [s]')
            keys = set(e) - {'t'}
            if not keys:
                raise TimelineError(f'{where}: no command (one of {KINDS})')
            bad = keys - set(KINDS)
            if bad:
                raise TimelineError(f'{where}: unknown command(s) {sorted(bad)}, expected {KINDS}')
            for kind in KINDS:
                if kind in e:
                    events.append(Event(float(t), kind, cls._value(kind, e[kind], where)))
        end_s = doc.get('end_s')
        if end_s is not None and (isinstance(end_s, bool) or not isinstance(end_s, (int, float))
                                  or not math.isfinite(end_s)):
            raise TimelineError(f'{name}: end_s = {end_s!r} must be a number [s]')
        tl = cls(events, end_s, name)
        tl.segments = cls._segments(doc.get('segments') or [], name)
        return tl

    @staticmethod
    def _segments(items, name):
        """Optional named time spans (for reports): [{name, t0, t1}]."""
        out = []
        for i, s in enumerate(items):
            ok = (isinstance(s, dict) and isinstance(s.get('name'), str)
                  and all(isinstance(s.get(k), (int, float)) and not isinstance(s.get(k), bool) for k in ('t0', 't1'))
                  and s['t1'] > s['t0'] >= 0)
            if not ok:
                raise TimelineError(f'{name}: segments[{i}] = {s!r} must be {{name, t0, t1}} with 0 <= t0 < t1')
            out.append((s['name'], float(s['t0']), float(s['t1'])))
        return out

    @staticmethod
    def _value(kind, v, where):
        if kind == 'cmd_vel':
            if (not isinstance(v, (list, tuple)) or len(v) != 3
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                    or not all(math.isfinite(x) for x in v)):
                raise TimelineError(f'{where}: cmd_vel = {v!r} must be [vx m/s, vy m/s, wz rad/s], finite')
            return tuple(float(x) for x in v)
        if kind == 'safety_value':
            if not isinstance(v, bool):
                raise TimelineError(f'{where}: safety_value = {v!r} must be true or false')
            return v
        if isinstance(v, str):
            v = [x for x in v.split(',') if x.strip()]
        if not isinstance(v, (list, tuple)):
            raise TimelineError(f'{where}: leg_loss = {v!r} must be a list of legs ({", ".join(LEGS)})')
        legs = [str(x).strip().upper() for x in v]
        try:
            encode_leg_loss(legs)
        except MessageError as e:
            raise TimelineError(f'{where}: {e}') from None
        return tuple(leg for leg in LEGS if leg in legs)

    @classmethod
    def load(cls, path_or_name) -> 'CommandTimeline':
        import yaml
        p = resolve_path(path_or_name)
        with open(p) as f:
            try:
                doc = yaml.safe_load(f)
            except yaml.YAMLError as e:
                raise TimelineError(f'{p}: not valid YAML ({e})') from None
        return cls.from_dict(doc, str(p))

    # ---------------------------------------------------------------- playing
    def reset(self):
        self._next = 0

    def due(self, t_s: float) -> List[Event]:
        """Events with time <= t_s not returned before, in order."""
        out = []
        while self._next < len(self.events) and self.events[self._next].t_s <= t_s + 1e-9:
            out.append(self.events[self._next])
            self._next += 1
        return out

    def state_at(self, t_s: float) -> Tuple[Tuple[float, float, float], bool, Tuple[str, ...]]:
        """(cmd_vel, safety_value, lost legs) in force at t_s (defaults: standing, careful mode, no loss)."""
        cmd, safety, lost = (0.0, 0.0, 0.0), True, ()
        for e in self.events:
            if e.t_s > t_s + 1e-9:
                break
            if e.kind == 'cmd_vel':
                cmd = e.value
            elif e.kind == 'safety_value':
                safety = e.value
            else:
                lost = e.value
        return cmd, safety, lost

    @property
    def finished(self) -> bool:
        return self._next >= len(self.events)


def resolve_path(path_or_name) -> Path:
    p = Path(path_or_name)
    if p.is_file():
        return p
    from crawler_description.paths import params_dir
    for sub in ('commands', 'scenarios'):
        for cand in (params_dir() / sub / p.name, params_dir() / sub / (p.name + '.yaml')):
            if cand.is_file():
                return cand
    raise TimelineError(f'command file {path_or_name!r} not found (nor in {params_dir() / "commands"} or '
                        f'{params_dir() / "scenarios"})')


# --------------------------------------------------------------------------- ROS shell
def make_node(timeline: CommandTimeline, rate_hz: float = 20.0, hold: bool = False, context=None,
              log=print):
    """A node playing ``timeline`` on sim time (/clock). Its ``done`` attribute turns true at end_s."""
    from rclpy.node import Node
    from geometry_msgs.msg import Twist
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Bool, String
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_COMMAND, QOS_LATCHED, make_twist, stamp_to_s

    class CommandScriptNode(Node):
        def __init__(self):
            # No use_sim_time: the node's own /clock subscription below is its time base; rclpy's time source
            # would add a second /clock subscription (1 kHz callbacks) for nothing.
            super().__init__('command_script', context=context)
            self.timeline = timeline
            self.done = False
            self.t0 = None
            self.cmd = (0.0, 0.0, 0.0)
            self._last_cmd_pub = -math.inf
            self.cmd_pub = self.create_publisher(Twist, Topics.CMD_VEL, QOS_COMMAND)
            self.safety_pub = self.create_publisher(Bool, Topics.SAFETY_VALUE, QOS_LATCHED)
            self.legs_pub = self.create_publisher(String, Topics.LEG_LOSS, QOS_LATCHED)
            # Own /clock subscription: one step per emulator tick, whatever rclpy's time source does.
            self.create_subscription(Clock, Topics.CLOCK, self.on_clock, QOS_COMMAND)

        def on_clock(self, msg):
            now = stamp_to_s(msg.clock)
            if self.t0 is None or now < self.t0:      # first clock, or the emulator restarted
                if self.t0 is not None:
                    log(f'[command_script] clock jumped back to {now:.3f} s: timeline restarted')
                    self.timeline.reset()
                self.t0 = now
            t = now - self.t0
            for e in self.timeline.due(t):
                log(f'[command_script] t = {t:7.3f} s  {e.kind} = {e.value}')
                if e.kind == 'cmd_vel':
                    self.cmd = e.value
                    self._publish_cmd(t)
                elif e.kind == 'safety_value':
                    self.safety_pub.publish(Bool(data=e.value))
                else:
                    self.legs_pub.publish(String(data=encode_leg_loss(e.value)))
            if t - self._last_cmd_pub >= 1.0 / rate_hz:
                self._publish_cmd(t)
            if not hold and t >= self.timeline.end_s and self.timeline.finished and not self.done:
                self.done = True
                log(f'[command_script] timeline {self.timeline.name} finished at t = {t:.3f} s')

        def _publish_cmd(self, t):
            self.cmd_pub.publish(make_twist(*self.cmd))
            self._last_cmd_pub = t

    return CommandScriptNode()


def main(argv=None) -> int:
    import signal
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from crawler_msgs_py.node_utils import cli_arguments, init_ros
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(prog='crawler-command-script', description=__doc__.split('\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument('file', help='timeline YAML file, or a name in params/commands/')
    p.add_argument('--rate', type=float, default=20.0, help='cmd_vel republish rate [Hz sim time]')
    p.add_argument('--hold', action='store_true', help='keep running (and republishing) after the end')
    args = p.parse_args(cli_arguments('crawler-command-script', argv))
    try:
        timeline = CommandTimeline.load(args.file)
    except TimelineError as e:
        print(f'[command_script] ERROR: {e}', file=sys.stderr)
        return 2
    stop = []
    err = init_ros(['crawler-command-script'] + argv, signal_handler_options=SignalHandlerOptions.NO)
    if err is not None:
        print(f'crawler-command-script: {err}', file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    node = make_node(timeline, rate_hz=args.rate, hold=args.hold)
    from .bag_common import make_executor
    ex = make_executor()     # 1 kHz /clock callbacks: the cheap executor
    ex.add_node(node)
    print(f'[command_script] {timeline.name}: {len(timeline.events)} commands over {timeline.end_s:.1f} s '
          f'(sim time), waiting for /clock')
    try:
        while not stop and not node.done:
            ex.spin_once(timeout_sec=0.1)
        node.cmd = (0.0, 0.0, 0.0)   # leave the robot standing, not walking on a stale command
        node._publish_cmd(0.0)
        ex.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
