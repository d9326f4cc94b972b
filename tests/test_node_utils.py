"""crawler_msgs_py.node_utils.use_sim_time_by_default against the installed rclpy: the walking layer and the leg
odometry run on sim time unless the user's command line or parameter file says otherwise."""
import pytest

from conftest import unique_domain_id


@pytest.fixture
def context_with_args(request):
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(args=request.param, context=ctx, domain_id=unique_domain_id())
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


def _node(ctx, name='sim_time_probe'):
    from rclpy.node import Node

    from crawler_msgs_py.node_utils import use_sim_time_by_default
    node = Node(name, context=ctx)
    return node, use_sim_time_by_default(node)


@pytest.mark.parametrize('context_with_args', [[]], indirect=True)
def test_sim_time_is_the_default_and_the_clock_follows(context_with_args):
    node, value = _node(context_with_args)
    try:
        assert value is True and node.get_parameter('use_sim_time').value is True, \
            'without an override use_sim_time must default to true'
        assert node.get_clock().ros_time_is_active, "rclpy's TimeSource must follow the re-declared parameter"
    finally:
        node.destroy_node()


@pytest.mark.parametrize('context_with_args', [['--ros-args', '-p', 'use_sim_time:=false']], indirect=True)
def test_command_line_false_is_kept(context_with_args):
    node, value = _node(context_with_args)
    try:
        assert value is False and node.get_parameter('use_sim_time').value is False, \
            '-p use_sim_time:=false on the command line must win over the default'
        assert not node.get_clock().ros_time_is_active
    finally:
        node.destroy_node()


def test_parameter_file_false_is_kept(tmp_path):
    import rclpy
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    use_sim_time: false\n')
    ctx = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=ctx, domain_id=unique_domain_id())
    try:
        node, value = _node(ctx)
        assert value is False, 'use_sim_time: false in a --params-file must win over the default'
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_constructor_override_is_kept(ros_context):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from crawler_msgs_py.node_utils import use_sim_time_by_default
    node = Node('sim_time_probe', context=ros_context, parameter_overrides=[Parameter('use_sim_time', value=False)])
    try:
        assert use_sim_time_by_default(node) is False, 'a parameter_overrides entry must win over the default'
    finally:
        node.destroy_node()
