"""Keyboard teleop: the key -> command logic directly, the envelope limit, and the terminal shell in a pty
(raw mode on, keys become cmd_vel / safety_value / leg_loss on the graph, terminal restored on exit)."""
import os
import pty
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest

from crawler_bringup.teleop_keyboard import TeleopLogic

ROOT = Path(__file__).resolve().parent.parent


def test_keys_set_direction_speed_and_stop():
    t = TeleopLogic(speed=0.05, turn=0.2)
    assert t.key('i') == 'cmd' and t.command()[:3] == (0.05, 0.0, 0.0)
    assert t.key('j') == 'cmd' and t.command()[:3] == (0.0, 0.0, 0.2), 'j must turn left (+wz, REP-103)'
    assert t.key('J') == 'cmd' and t.command()[:3] == (0.0, 0.05, 0.0), 'J must strafe left (+vy)'
    t.key('q')
    assert np.isclose(t.speed, 0.055) and np.isclose(t.turn, 0.22), 'q must raise both speeds by 10 %'
    t.key('x')
    assert np.isclose(t.speed, 0.05) and np.isclose(t.turn, 0.22), 'x lowers the linear speed only'
    t.key('k')
    assert t.command()[:3] == (0.0, 0.0, 0.0), 'k must stop'
    t.key('i')
    t.key(' ')
    assert t.command()[:3] == (0.0, 0.0, 0.0), 'space must stop'
    assert t.key('\x03') == 'quit'
    assert t.key('%') is None


def test_safety_toggle_and_leg_loss():
    t = TeleopLogic()
    assert t.safety_value is True, 'default is careful mode (safety value true)'
    assert t.key('s') == 'safety' and t.safety_value is False
    assert t.key('1') == 'legs' and t.legs_text() == 'L1'
    assert t.key('5') == 'legs' and t.legs_text() == 'L1,R2'
    assert t.key('1') == 'legs' and t.legs_text() == 'R2', 'a second press recovers the leg'
    t.key('2'), t.key('3')
    assert t.key('4') is None and 'refused' in t.message, 'fewer than 3 legs must be refused'
    assert t.key('0') == 'legs' and t.legs_text() == ''
    t.set_lost_from_topic('l3, r1')
    assert t.lost == {'L3', 'R1'}
    t.set_lost_from_topic('X9')
    assert t.lost == {'L3', 'R1'} and 'unknown leg' in t.message, 'a bad leg_loss message must not change state'


def test_commands_are_limited_to_the_envelope():
    t = TeleopLogic(speed=0.1, turn=0.3)
    square = lambda a, b: np.array([[-a, -b], [a, -b], [a, b], [-a, b]])  # noqa: E731
    t.set_envelope('vx_vy', square(0.04, 0.03))
    t.set_envelope('vx_wz', square(0.04, 0.2))
    t.set_envelope('vy_wz', square(0.03, 0.2))
    t.key('u')     # forward + left turn: vx 0.1 (limit 0.04), wz 0.3 (limit 0.2)
    vx, vy, wz, limited = t.command()
    assert limited and vx == pytest.approx(0.04, abs=1e-6) and wz == pytest.approx(0.12, abs=1e-6), \
        f'command must be scaled back along its direction to the envelope boundary, got {vx, vy, wz}'
    assert 'limited' in t.status()
    t.speed = 0.01
    t.turn = 0.02
    assert t.command()[3] is False, 'a feasible command is not changed'




@pytest.mark.ros
def test_terminal_in_a_pty_publishes_and_restores(ros_context, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import Twist
    from std_msgs.msg import Bool, String
    from crawler_msgs_py.ros import QOS_COMMAND, QOS_LATCHED
    node = rclpy.create_node('teleop_sink', context=ros_context)
    cmds, safety, legs = [], [], []
    node.create_subscription(Twist, 'cmd_vel', lambda m: cmds.append((m.linear.x, m.linear.y, m.angular.z)),
                             QOS_COMMAND)
    node.create_subscription(Bool, 'safety_value', lambda m: safety.append(m.data), QOS_LATCHED)
    node.create_subscription(String, 'leg_loss', lambda m: legs.append(m.data), QOS_LATCHED)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)

    def spin_until(cond, timeout_s=20.0):
        t_end = time.monotonic() + timeout_s
        while not cond() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
        return cond()

    master, slave = pty.openpty()
    before = termios.tcgetattr(slave)
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.teleop_keyboard', '--rate', '20'],
                            stdin=slave, stdout=slave, stderr=subprocess.PIPE, cwd=ROOT, env=env)
    try:
        assert spin_until(lambda: len(cmds) > 0), 'teleop never published cmd_vel'
        raw = termios.tcgetattr(slave)
        assert not raw[3] & termios.ICANON and not raw[3] & termios.ECHO, 'terminal not in raw mode'
        os.write(master, b'i')
        assert spin_until(lambda: cmds and cmds[-1][0] > 0.04), f'"i" did not drive forward: {cmds[-3:]}'
        os.write(master, b's3')
        assert spin_until(lambda: safety and legs), 'safety toggle / leg loss not published'
        assert safety[-1] is False and legs[-1] == 'L3'
        os.write(master, b'\x03')
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, proc.stderr.read().decode()
    assert spin_until(lambda: cmds[-1] == (0.0, 0.0, 0.0), 5.0), 'no stop command sent on exit'
    after = termios.tcgetattr(slave)
    assert after == before, 'terminal attributes not restored on exit'
    os.close(master)
    os.close(slave)
    node.destroy_node()
