"""Launch the Crawler graph with ``ros2 launch crawler_bringup crawler.launch.py``: the processes of
``crawler-bringup`` (crawler_bringup.bringup.graph_specs: the same nodes, parameter files, mode default (paced),
scheduling priorities in realtime mode, recorder started first and the nodes once it is ready, so the bag
starts with the first message of every topic).

    ros2 launch crawler_bringup crawler.launch.py mode:=lockstep terrain:=step scenario:=/path/to/scenario.yaml

Arguments: mode (paced | realtime | lockstep | fast; default from hw_sim.yaml), terrain (flat | step | slope |
gravel, or type=step,height_m=0.04; default from hw_sim.yaml), scenario (a scenario name or file, as
``crawler-bringup --scenario``), namespace, record (a bag directory: also runs bag_record), commands (a timeline
for command_script). If any node exits, the whole launch is shut down, with the node named in the log; the
generated parameter files are removed at shutdown.

Only the ``launch`` package is used (plain processes, no launch_ros): the PyPI ROS wheels lack launch_ros'
dependency composition_interfaces. The ``ros2 launch`` command itself needs launch_ros, so on a PyPI-only machine
use ``crawler-bringup`` (same graph) instead.
"""
try:
    from launch import LaunchDescription
    from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, LogInfo, OpaqueFunction,
                                RegisterEventHandler)
    from launch.event_handlers import OnProcessExit, OnProcessIO, OnShutdown
    from launch.events import Shutdown
    from launch.substitutions import LaunchConfiguration
except ImportError as e:    # pragma: no cover - depends on the machine
    raise ImportError(f'crawler.launch.py needs the ROS 2 "launch" package ({e}); on a machine with only the PyPI '
                      'ROS wheels (no launch / launch_ros) run the same graph with `crawler-bringup` '
                      '(crawler_bringup.bringup)') from None

ARGUMENTS = (('mode', 'paced | realtime | lockstep | fast (hw_sim; default: hw_sim.yaml)'),
             ('terrain', 'flat | step | slope | gravel, or type=step,height_m=0.04 (hw_sim)'),
             ('scenario', 'scenario name or file, as crawler-bringup --scenario'),
             ('namespace', 'namespace of every node'),
             ('record', 'bag directory: also record the contract'),
             ('commands', 'command timeline for command_script'))


def _process(spec):
    return ExecuteProcess(cmd=spec.argv, name=spec.name, additional_env=spec.env, output='screen',
                          emulate_tty=True, sigterm_timeout='5', sigkill_timeout='5')


def _actions(context, *args, **kwargs):
    import shutil
    import tempfile
    from pathlib import Path

    from crawler_bringup.bringup import graph_specs
    value = {name: LaunchConfiguration(name).perform(context) for name, _ in ARGUMENTS}
    ns = value['namespace']
    odir = Path(tempfile.mkdtemp(prefix='crawler_launch_'))
    specs = graph_specs(value['mode'] or None, value['scenario'] or None, value['terrain'] or None,
                        ros_args=['-r', f'__ns:={ns}'] if ns else (), record=value['record'] or None,
                        commands=value['commands'] or None, overrides_dir=odir)
    actions = [RegisterEventHandler(OnShutdown(on_shutdown=[OpaqueFunction(
        function=lambda *_: shutil.rmtree(odir, ignore_errors=True))]))]
    started = {}
    for spec in specs:
        proc = _process(spec)
        started[spec.name] = proc
        if spec.start_after is None:
            actions.append(proc)
        else:
            actions.append(_start_on_output(started[spec.start_after[0]], spec.start_after[1], proc))
        if spec.name in ('hw_sim', 'walking_layer', 'leg_odometry'):
            actions.append(RegisterEventHandler(OnProcessExit(target_action=proc, on_exit=[
                LogInfo(msg=f'{spec.name} exited: shutting the Crawler graph down'),
                EmitEvent(event=Shutdown(reason=f'{spec.name} exited'))])))
    return actions


def _start_on_output(target, text, action):
    """``action`` once ``target`` prints a line containing ``text`` (stdout or stderr, once)."""
    fired = []

    def on_output(event):
        if not fired and text.encode() in event.text:
            fired.append(1)
            return [action]
        return None
    return RegisterEventHandler(OnProcessIO(target_action=target, on_stdout=on_output, on_stderr=on_output))


def generate_launch_description():
    return LaunchDescription([*(DeclareLaunchArgument(name, default_value='', description=text)
                                for name, text in ARGUMENTS),
                              OpaqueFunction(function=_actions)])
