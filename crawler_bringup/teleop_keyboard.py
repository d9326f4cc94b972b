"""teleop_keyboard: drive the Crawler from a terminal, like teleop_twist_keyboard.

    crawler-teleop-keyboard [--speed 0.05] [--turn 0.2] [--rate 10] [--stamped] [--ros-args ...]

Publishes ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with --stamped) at a fixed rate, ``safety_value``
(std_msgs/Bool, latched) and ``leg_loss`` (std_msgs/String, latched) on change. Commands are limited to the
feasible region the walking layer publishes on ``velocity_envelope/*`` (scaled back along their direction).
``TeleopLogic`` holds all key -> command logic (no rclpy, no terminal); the terminal shell is ``main``.
"""
import argparse
import math
import select
import sys
from dataclasses import dataclass, field
from typing import Dict, Optional, Set, Tuple

import numpy as np

from crawler_msgs_py.layout import LEGS, MessageError, decode_leg_loss, encode_leg_loss, point_in_polygon

HELP = """
Crawler keyboard teleop            (commands stay active until changed; k or space stops)
---------------------------------------------------------------------------------------
Moving:   u    i    o         forward-left / forward / forward-right (turning)
          j    k    l         turn left / STOP / turn right
          m    ,    .         backward-left / backward / backward-right
Holonomic (shift): U I O / J K L / M < >   the same with sideways (vy) instead of turning
Speeds:   q / z  all speeds +/- 10 %    w / x  linear only    e / c  angular only
Safety:   s  toggle the safety value (true = careful mode)
Legs:     1..6  declare leg L1 L2 L3 R1 R2 R3 lost / recovered     0  all legs functional
Quit:     Ctrl-C
"""

# key -> (x, y, th) direction, as teleop_twist_keyboard
MOVE_BINDINGS: Dict[str, Tuple[int, int, int]] = {
    'i': (1, 0, 0), 'o': (1, 0, -1), 'j': (0, 0, 1), 'l': (0, 0, -1), 'u': (1, 0, 1),
    ',': (-1, 0, 0), '.': (-1, 0, 1), 'm': (-1, 0, -1),
    'O': (1, -1, 0), 'I': (1, 0, 0), 'J': (0, 1, 0), 'L': (0, -1, 0), 'U': (1, 1, 0),
    '<': (-1, 0, 0), '>': (-1, -1, 0), 'M': (-1, 1, 0),
}
SPEED_BINDINGS: Dict[str, Tuple[float, float]] = {
    'q': (1.1, 1.1), 'z': (1 / 1.1, 1 / 1.1), 'w': (1.1, 1.0), 'x': (1 / 1.1, 1.0), 'e': (1.0, 1.1),
    'c': (1.0, 1 / 1.1),
}
STOP_KEYS = ('k', 'K', ' ')
LEG_KEYS = {str(i + 1): leg for i, leg in enumerate(LEGS)}
QUIT_KEYS = ('\x03', '\x04')      # Ctrl-C, Ctrl-D (raw mode delivers them as characters)

# Defaults inside the thesis' feasible region (max ~90 mm/s straight, ~20 deg/s turning, sec. 4.4).
DEFAULT_SPEED_M_S = 0.05
DEFAULT_TURN_RAD_S = 0.2
MAX_SPEED_M_S = 0.2          # hard caps on the scalars, whatever the envelope says
MAX_TURN_RAD_S = 1.0


@dataclass
class TeleopLogic:
    """Key presses -> (vx, vy, wz), safety value, lost legs. Pure logic: no ROS, no terminal."""
    speed: float = DEFAULT_SPEED_M_S
    turn: float = DEFAULT_TURN_RAD_S
    direction: Tuple[int, int, int] = (0, 0, 0)
    safety_value: bool = True
    lost: Set[str] = field(default_factory=set)
    envelope: Dict[str, np.ndarray] = field(default_factory=dict)   # plane -> (N, 2) polygon
    message: str = ''

    # ---------------------------------------------------------------- inputs
    def key(self, k: str) -> Optional[str]:
        """Apply one key. Returns what changed: 'cmd', 'safety', 'legs', 'quit', 'help' or None."""
        self.message = ''
        if k in QUIT_KEYS:
            return 'quit'
        if k in MOVE_BINDINGS:
            self.direction = MOVE_BINDINGS[k]
            return 'cmd'
        if k in STOP_KEYS:
            self.direction = (0, 0, 0)
            return 'cmd'
        if k in SPEED_BINDINGS:
            fs, ft = SPEED_BINDINGS[k]
            self.speed = min(MAX_SPEED_M_S, self.speed * fs)
            self.turn = min(MAX_TURN_RAD_S, self.turn * ft)
            return 'cmd'
        if k in ('s', 'S'):
            self.safety_value = not self.safety_value
            return 'safety'
        if k in LEG_KEYS:
            leg = LEG_KEYS[k]
            if leg in self.lost:
                self.lost.discard(leg)
            elif len(self.lost) >= len(LEGS) - 3:
                # fewer than 3 legs cannot stand: the walking layer would refuse it anyway, say it here
                self.message = f'refused: {leg} lost would leave fewer than 3 legs'
                return None
            else:
                self.lost.add(leg)
            return 'legs'
        if k == '0':
            self.lost.clear()
            return 'legs'
        if k in ('h', '?'):
            return 'help'
        return None

    def set_envelope(self, plane: str, polygon) -> None:
        self.envelope[plane] = np.asarray(polygon, float)

    def set_lost_from_topic(self, text: str) -> None:
        """Another source (the walking layer's detector, an operator) changed leg_loss: follow it."""
        try:
            self.lost = set(decode_leg_loss(text))
        except MessageError as e:
            self.message = str(e)

    # ---------------------------------------------------------------- outputs
    def raw_command(self) -> Tuple[float, float, float]:
        x, y, th = self.direction
        return x * self.speed, y * self.speed, th * self.turn

    def feasible(self, vx: float, vy: float, wz: float) -> bool:
        pts = {'vx_vy': (vx, vy), 'vx_wz': (vx, wz), 'vy_wz': (vy, wz)}
        return all(point_in_polygon(*pts[p], poly) for p, poly in self.envelope.items() if p in pts)

    def command(self) -> Tuple[float, float, float, bool]:
        """(vx, vy, wz, limited): the raw command scaled back along its direction into every envelope plane
        (bisection on the scale; the envelopes are star-shaped around the standing command 0)."""
        vx, vy, wz = self.raw_command()
        if not self.envelope or self.feasible(vx, vy, wz):
            return vx, vy, wz, False
        if not self.feasible(0.0, 0.0, 0.0):
            return 0.0, 0.0, 0.0, True
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if self.feasible(vx * mid, vy * mid, wz * mid):
                lo = mid
            else:
                hi = mid
        return vx * lo, vy * lo, wz * lo, True

    def legs_text(self) -> str:
        return encode_leg_loss(self.lost)

    def status(self) -> str:
        vx, vy, wz, limited = self.command()
        lost = self.legs_text() or 'none'
        s = (f'vx {vx * 1000:+6.1f} mm/s  vy {vy * 1000:+6.1f} mm/s  wz {math.degrees(wz):+6.1f} deg/s'
             f'{" (limited by envelope)" if limited else ""} | speed {self.speed * 1000:.0f} mm/s turn '
             f'{math.degrees(self.turn):.0f} deg/s | safety {"on" if self.safety_value else "off"} | lost {lost}')
        return s + (f' | {self.message}' if self.message else '')


# --------------------------------------------------------------------------- ROS shell
class TeleopNode:
    """Publishes what a TeleopLogic says; follows the envelope, safety value and leg loss on the graph."""

    def __init__(self, logic: TeleopLogic, stamped: bool = False, rate_hz: float = 10.0, context=None):
        import rclpy
        from geometry_msgs.msg import PolygonStamped, Twist, TwistStamped
        from std_msgs.msg import Bool, String
        from crawler_msgs_py.layout import Topics
        from crawler_msgs_py.ros import QOS_COMMAND, QOS_LATCHED, decode_envelope
        self.logic = logic
        self.node = rclpy.create_node('teleop_keyboard', context=context)
        self.stamped = stamped
        self._Twist, self._TwistStamped, self._Bool, self._String = Twist, TwistStamped, Bool, String
        self.cmd_pub = self.node.create_publisher(TwistStamped if stamped else Twist, Topics.CMD_VEL, QOS_COMMAND)
        self.safety_pub = self.node.create_publisher(Bool, Topics.SAFETY_VALUE, QOS_LATCHED)
        self.legs_pub = self.node.create_publisher(String, Topics.LEG_LOSS, QOS_LATCHED)

        def on_env(plane):
            def cb(msg):
                try:
                    logic.set_envelope(plane, decode_envelope(msg))
                except MessageError as e:
                    self.node.get_logger().warning(f'ignoring {Topics.envelope(plane)}: {e}',
                                                   throttle_duration_sec=5.0)
            return cb
        for plane in Topics.ENVELOPE_PLANES:
            self.node.create_subscription(PolygonStamped, Topics.envelope(plane), on_env(plane), QOS_LATCHED)
        self.node.create_subscription(Bool, Topics.SAFETY_VALUE,
                                      lambda m: setattr(logic, 'safety_value', bool(m.data)), QOS_LATCHED)
        self.node.create_subscription(String, Topics.LEG_LOSS, lambda m: logic.set_lost_from_topic(m.data),
                                      QOS_LATCHED)
        self.timer = self.node.create_timer(1.0 / rate_hz, self.publish_cmd)

    def publish_cmd(self):
        vx, vy, wz, _ = self.logic.command()
        t = self._Twist()
        t.linear.x, t.linear.y, t.angular.z = float(vx), float(vy), float(wz)
        if self.stamped:
            msg = self._TwistStamped()
            msg.header.stamp = self.node.get_clock().now().to_msg()
            msg.header.frame_id = 'base_link'
            msg.twist = t
            t = msg
        self.cmd_pub.publish(t)

    def apply(self, change: Optional[str]):
        if change == 'cmd':
            self.publish_cmd()
        elif change == 'safety':
            self.safety_pub.publish(self._Bool(data=self.logic.safety_value))
        elif change == 'legs':
            self.legs_pub.publish(self._String(data=self.logic.legs_text()))

    def stop(self):
        """A zero command before leaving: the robot must not keep walking on a stale command."""
        self.logic.direction = (0, 0, 0)
        self.publish_cmd()


class RawTerminal:
    """termios raw mode on a tty for the lifetime of the ``with`` block; restored on any exit."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdin
        self.fd = None
        self.saved = None

    def __enter__(self):
        import termios
        import tty
        if self.stream.isatty():
            self.fd = self.stream.fileno()
            self.saved = termios.tcgetattr(self.fd)
            tty.setraw(self.fd)
        return self

    def read_key(self, timeout_s: float) -> Optional[str]:
        r, _, _ = select.select([self.stream], [], [], timeout_s)
        if not r:
            return None
        if self.fd is not None:
            import os
            b = os.read(self.fd, 1)
            return b.decode(errors='replace') if b else '\x04'
        ch = self.stream.read(1)
        return ch if ch else '\x04'   # EOF on a pipe: quit like Ctrl-D

    def __exit__(self, *exc):
        if self.saved is not None:
            import termios
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)
        return False


def main(argv=None) -> int:
    import signal
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from crawler_msgs_py.node_utils import cli_arguments, init_ros
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(prog='crawler-teleop-keyboard', description=__doc__.split('\n')[0])
    p.add_argument('--speed', type=float, default=DEFAULT_SPEED_M_S, help='initial linear speed [m/s]')
    p.add_argument('--turn', type=float, default=DEFAULT_TURN_RAD_S, help='initial turn rate [rad/s]')
    p.add_argument('--rate', type=float, default=10.0, help='cmd_vel publish rate [Hz]')
    p.add_argument('--stamped', action='store_true', help='publish geometry_msgs/TwistStamped')
    args = p.parse_args(cli_arguments('crawler-teleop-keyboard', argv))
    if not (0 < args.speed <= MAX_SPEED_M_S and 0 < args.turn <= MAX_TURN_RAD_S and args.rate > 0):
        print(f'[teleop] ERROR: need 0 < speed <= {MAX_SPEED_M_S}, 0 < turn <= {MAX_TURN_RAD_S}, rate > 0',
              file=sys.stderr)
        return 2
    err = init_ros(['crawler-teleop-keyboard'] + argv, signal_handler_options=SignalHandlerOptions.NO)
    if err is not None:
        print(f'crawler-teleop-keyboard: {err}', file=sys.stderr)
        return 2
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    logic = TeleopLogic(speed=args.speed, turn=args.turn)
    tele = TeleopNode(logic, stamped=args.stamped, rate_hz=args.rate)
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(tele.node)
    out = sys.stdout

    def show(text):
        # raw mode: no automatic carriage return
        out.write('\r' + text.replace('\n', '\r\n') + '\x1b[K')
        out.flush()
    try:
        with RawTerminal() as term:
            show(HELP)
            out.write('\r\n')
            while not stopping:
                ex.spin_once(timeout_sec=0.0)
                k = term.read_key(0.05)
                if k is None:
                    continue
                change = logic.key(k)
                if change == 'quit':
                    break
                if change == 'help':
                    show(HELP)
                    out.write('\r\n')
                tele.apply(change)
                show(logic.status())
            tele.stop()
            ex.spin_once(timeout_sec=0.05)
    finally:
        out.write('\r\n')
        out.flush()
        tele.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
