"""Launch the Crawler graph on a machine with a full ROS 2 Jazzy install (ros2 launch crawler_bringup
crawler.launch.py): the same three nodes and parameter files as `crawler-bringup`.

    ros2 launch crawler_bringup crawler.launch.py mode:=lockstep terrain:=step scenario:=/path/to/scenario.yaml

Arguments: mode (realtime | fast | lockstep; default from hw_sim.yaml), terrain (flat | step | slope | gravel;
default from hw_sim.yaml), scenario (an extra ROS 2 parameter file given to every node, optional),
namespace, record (a bag directory: also runs bag_record), commands (a timeline for command_script).
If any node exits, the whole launch is shut down (as crawler-bringup does), with the node named in the log.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PARAM_FILES = {'hw_sim': ('robot.yaml', 'hw_sim.yaml'),
               'walking_layer': ('robot.yaml', 'walking.yaml', 'walking_reflexes.yaml'),
               'leg_odometry': ('robot.yaml', 'odometry.yaml')}
EXECUTABLES = {'hw_sim': ('crawler_hw_sim', 'hw_sim'), 'walking_layer': ('crawler_walking', 'walking_layer'),
               'leg_odometry': ('crawler_odometry', 'leg_odometry')}


def _params_dir():
    return os.environ.get('CRAWLER_PARAMS_DIR',
                          os.path.join(get_package_share_directory('crawler_bringup'), 'params'))


def _overrides_file(name, flat):
    import tempfile
    import yaml
    nested = {}
    for k, v in flat.items():
        d = nested
        for part in k.split('.')[:-1]:
            d = d.setdefault(part, {})
        d[k.split('.')[-1]] = v
    fd, path = tempfile.mkstemp(prefix=f'crawler_{name}_', suffix='.yaml')
    with os.fdopen(fd, 'w') as f:
        yaml.safe_dump({f'/**/{name}': {'ros__parameters': nested}}, f)
    return path


def _nodes(context, *args, **kwargs):
    pdir = _params_dir()
    mode = LaunchConfiguration('mode').perform(context)
    terrain = LaunchConfiguration('terrain').perform(context)
    scenario = LaunchConfiguration('scenario').perform(context)
    ns = LaunchConfiguration('namespace').perform(context)
    record = LaunchConfiguration('record').perform(context)
    commands = LaunchConfiguration('commands').perform(context)
    actions = []
    for name, (pkg, exe) in EXECUTABLES.items():
        params = [os.path.join(pdir, f) for f in PARAM_FILES[name] if os.path.isfile(os.path.join(pdir, f))]
        overrides = {}
        if name == 'hw_sim':
            if mode:
                overrides['mode'] = mode
            if terrain:
                overrides['terrain.type'] = terrain
        else:
            overrides['use_sim_time'] = True     # the emulator is the clock; never on hw_sim itself
        if scenario:
            params.append(scenario)
        if overrides:
            # A file with the node's own section, given last. A plain dict would be written under '/**' and,
            # merged with robot.yaml's '/**' section, lose against the node section of hw_sim.yaml (rcl applies
            # the sections in the order they first appear).
            params.append(_overrides_file(name, overrides))
        node = Node(package=pkg, executable=exe, name=name, namespace=ns, parameters=params, output='screen',
                    emulate_tty=True)
        actions.append(node)
        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=[
            LogInfo(msg=f'{name} exited: shutting the Crawler graph down'),
            EmitEvent(event=Shutdown(reason=f'{name} exited'))])))
    if record:
        actions.append(Node(package='crawler_bringup', executable='bag_record', name='bag_record', namespace=ns,
                            arguments=['-o', record], output='screen'))
    if commands:
        actions.append(Node(package='crawler_bringup', executable='command_script', name='command_script',
                            namespace=ns, arguments=[commands, '--hold'], output='screen'))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('mode', default_value='', description='realtime | fast | lockstep (hw_sim)'),
        DeclareLaunchArgument('terrain', default_value='', description='flat | step | slope | gravel (hw_sim)'),
        DeclareLaunchArgument('scenario', default_value='', description='extra parameter file for every node'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of every node'),
        DeclareLaunchArgument('record', default_value='', description='bag directory: also record the contract'),
        DeclareLaunchArgument('commands', default_value='', description='command timeline for command_script'),
        OpaqueFunction(function=_nodes),
    ])
