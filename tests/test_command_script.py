"""command_script: timeline parsing and validation (clear errors), what is due when, and the node publishing
the timeline on sim time driven by /clock."""
import time

import pytest

from crawler_bringup.command_script import CommandTimeline, TimelineError, resolve_path


def test_parse_orders_events_and_state_at():
    tl = CommandTimeline.from_dict({'end_s': 5, 'commands': [
        {'t': 2.0, 'cmd_vel': [0.05, 0, 0.1]},
        {'t': 0, 'safety_value': False, 'leg_loss': 'r2, L1'},
        {'t': 3.0, 'leg_loss': []},
    ]})
    assert [(e.t_s, e.kind) for e in tl.events] == [(0.0, 'safety_value'), (0.0, 'leg_loss'), (2.0, 'cmd_vel'),
                                                   (3.0, 'leg_loss')]
    assert tl.events[1].value == ('L1', 'R2'), 'legs must be normalised to LEGS order and upper case'
    assert tl.state_at(2.5) == ((0.05, 0.0, 0.1), False, ('L1', 'R2'))
    assert tl.state_at(3.0)[2] == ()
    assert [e.kind for e in tl.due(0.0)] == ['safety_value', 'leg_loss']
    assert tl.due(1.0) == []
    assert [e.t_s for e in tl.due(10.0)] == [2.0, 3.0] and tl.finished
    assert tl.end_s == 5.0


@pytest.mark.parametrize('doc, match', [
    ({'commands': [{'cmd_vel': [0, 0, 0]}]}, 'needs a time'),
    ({'commands': [{'t': -1, 'cmd_vel': [0, 0, 0]}]}, 'finite number >= 0'),
    ({'commands': [{'t': 1, 'cmd_vel': [0, 0]}]}, r'commands\[0\]: cmd_vel'),
    ({'commands': [{'t': 1, 'cmd_vel': [0, float('nan'), 0]}]}, 'finite'),
    ({'commands': [{'t': 1, 'leg_loss': ['X7']}]}, 'unknown leg'),
    ({'commands': [{'t': 1, 'safety_value': 'yes'}]}, 'true or false'),
    ({'commands': [{'t': 1, 'fly': 1}]}, 'unknown command'),
    ({'commands': [{'t': 1}]}, 'no command'),
    ({'cmds': []}, 'commands'),
    ({'commands': [{'t': 4, 'cmd_vel': [0, 0, 0]}], 'end_s': 2}, 'before the last event'),
])
def test_malformed_timelines_are_refused_with_the_entry_named(doc, match):
    with pytest.raises(TimelineError, match=match):
        CommandTimeline.from_dict(doc, 'f.yaml')


def test_shipped_command_files_are_valid():
    for name in ('demo_course', 'walk_forward'):
        tl = CommandTimeline.load(name)
        assert tl.events and tl.end_s > 0, name
    demo = CommandTimeline.load('demo_course')
    kinds = {e.kind for e in demo.events}
    assert kinds == {'cmd_vel', 'safety_value', 'leg_loss'}
    assert any(e.kind == 'leg_loss' and e.value for e in demo.events) and demo.state_at(demo.end_s)[2] == (), \
        'the demo course must lose a leg and recover it'
    with pytest.raises(TimelineError, match='not found'):
        resolve_path('no_such_timeline')


def test_cli_refuses_a_bad_file(tmp_path, capsys):
    from crawler_bringup.command_script import main
    f = tmp_path / 'bad.yaml'
    f.write_text('commands:\n  - {t: 1, cmd_vel: [1, 2]}\n')
    assert main([str(f)]) == 2
    assert 'cmd_vel' in capsys.readouterr().err


@pytest.mark.ros
def test_node_plays_the_timeline_on_sim_time(ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import Twist
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Bool, String
    from crawler_bringup.command_script import make_node
    from crawler_msgs_py.ros import QOS_CLOCK_PUB, QOS_COMMAND, QOS_LATCHED, s_to_stamp
    tl = CommandTimeline.from_dict({'end_s': 0.5, 'commands': [
        {'t': 0.0, 'safety_value': False},
        {'t': 0.1, 'cmd_vel': [0.04, 0.0, 0.0]},
        {'t': 0.3, 'leg_loss': ['R3']},
    ]})
    node = make_node(tl, rate_hz=20.0, context=ros_context, log=lambda *_: None)
    drv = rclpy.create_node('driver', context=ros_context)
    clock = drv.create_publisher(Clock, '/clock', QOS_CLOCK_PUB)
    got = {'cmd': [], 'safety': [], 'legs': []}
    t_now = [0.0]
    drv.create_subscription(Twist, 'cmd_vel', lambda m: got['cmd'].append((t_now[0], m.linear.x)), QOS_COMMAND)
    drv.create_subscription(Bool, 'safety_value', lambda m: got['safety'].append(m.data), QOS_LATCHED)
    drv.create_subscription(String, 'leg_loss', lambda m: got['legs'].append((t_now[0], m.data)), QOS_LATCHED)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(drv)
    t_end = time.monotonic() + 5
    while drv.count_subscribers('/clock') < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    for _ in range(10):
        ex.spin_once(timeout_sec=0.02)
    for i in range(0, 700):            # 0.7 s of sim time at 1 kHz, spinning after each tick (DESIGN.md)
        t_now[0] = 100.0 + i * 1e-3    # the timeline counts from the first clock seen
        clock.publish(Clock(clock=s_to_stamp(t_now[0])))
        for _ in range(3):
            ex.spin_once(timeout_sec=0.0)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    assert got['safety'] == [False]
    assert got['legs'] and got['legs'][0][1] == 'R3' and got['legs'][0][0] >= 100.3 - 0.01, got['legs']
    moving = [t for t, vx in got['cmd'] if vx > 0]
    assert moving and min(moving) >= 100.1 - 0.01, 'cmd_vel published before its time'
    assert len(got['cmd']) >= 10, f'cmd_vel must be republished at 20 Hz sim time, got {len(got["cmd"])}'
    assert node.done, 'the node must report the end of the timeline'
    node.destroy_node()
    drv.destroy_node()


def test_batch_runner_scenarios_play_as_timelines():
    """crawler-command-script / crawler-bringup --scenario accept the scenario files of params/scenarios."""
    import math
    tl = CommandTimeline.load('leg_loss_L1')
    assert tl.end_s == 80.0
    assert tl.state_at(30.0) == ((0.03, 0.0, 0.0), True, ('L1',))
    assert tl.state_at(61.0)[2] == ()
    tl = CommandTimeline.from_dict({'duration_s': 5, 'commands': [{'t_s': 1, 'vx_mps': 0.01, 'wz_dps': 10}]})
    assert tl.state_at(2.0)[0] == (0.01, 0.0, pytest.approx(math.radians(10)))
    with pytest.raises(TimelineError, match=r'leg_loss\[0\]'):
        CommandTimeline.from_dict({'duration_s': 5, 'leg_loss': [{'t_s': 1, 'lost': ['Q1']}]})
