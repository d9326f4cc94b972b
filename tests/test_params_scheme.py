"""The one parameter scheme (crawler_msgs_py.params) as every user of it sees it: files overlaid in order, strict
keys and types, one-line errors naming key and file; the robot model, walking.yaml and scenario overrides go
through it."""
import pytest

from crawler_msgs_py.params import (Param, ParameterError, Schema, deep_update, flatten, load_params_file,
                                    parse_assignment, parse_assignments, unflatten)

SCHEMA = Schema([Param('a.speed_mps', 0.1, 'speed', 0.0, 1.0), Param('a.count', 3, 'count', 1, 10),
                 Param('mode', 'x', 'mode', choices=('x', 'y')), Param('gains', [1.0, 2.0], 'gains', 0.0, None, length=2),
                 Param('on', True, 'switch')])


def test_layers_apply_in_order_and_each_value_is_checked_with_its_source(tmp_path):
    f1 = tmp_path / 'one.yaml'
    f1.write_text('/**:\n  ros__parameters:\n    a: {speed_mps: 0.2, count: 4}\nnode:\n  ros__parameters:\n'
                  '    a: {speed_mps: 0.3}\nother:\n  ros__parameters:\n    not_mine: 1\n')
    layers = [(load_params_file(f1, 'node'), str(f1)), ({'mode': 'y'}, '--set')]
    out = SCHEMA.resolve(layers)
    assert out == {'a.speed_mps': 0.3, 'a.count': 4, 'mode': 'y', 'gains': [1.0, 2.0], 'on': True}, \
        'the node section must win over /**, later layers over earlier ones, other nodes ignored'
    with pytest.raises(ParameterError) as e:
        SCHEMA.resolve(layers + [({'a': {'count': 11}}, 'late.yaml')])
    assert str(e.value) == "late.yaml: parameter 'a.count' = 11: above the maximum 10", str(e.value)


@pytest.mark.parametrize('values, text', [
    ({'a.sped_mps': 0.1}, "parameter 'a.sped_mps': unknown parameter (did you mean 'a.speed_mps'?)"),
    ({'on': 'yes'}, "parameter 'on' = 'yes': expected a bool"),
    ({'a.count': 2.5}, "parameter 'a.count' = 2.5: expected an integer"),
    ({'gains': [1.0]}, "parameter 'gains' = [1.0]: expected 2 elements"),
    ({'mode': 'z'}, "parameter 'mode' = 'z': expected one of ['x', 'y']"),
    ({'a.speed_mps': float('nan')}, "parameter 'a.speed_mps' = nan: must be finite"),
])
def test_bad_values_are_refused_naming_key_value_and_reason(values, text):
    with pytest.raises(ParameterError) as e:
        SCHEMA.check_all(values, 'f.yaml')
    assert str(e.value).startswith('f.yaml: ' + text), str(e.value)
    assert '\n' not in str(e.value)


def test_unreadable_files_name_the_file(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1\n')
    with pytest.raises(ParameterError, match=r'bad\.yaml: YAML syntax error \(line 2'):
        load_params_file(bad)
    with pytest.raises(ParameterError, match=r'missing\.yaml: cannot read params file'):
        load_params_file(tmp_path / 'missing.yaml')
    shape = tmp_path / 'shape.yaml'
    shape.write_text('node: [1, 2]\n')
    with pytest.raises(ParameterError, match="section 'node'"):
        load_params_file(shape, 'node')


def test_nested_helpers_are_inverse_and_merge_by_section():
    nested = {'a': {'b': {'c': 1}, 'd': [1, 2]}, 'e': 'x'}
    assert unflatten(flatten(nested)) == nested
    dst = {'a': {'b': {'c': 1, 'k': 2}}}
    deep_update(dst, {'a': {'b': {'c': 5}}, 'f': {'g': 1}})
    assert dst == {'a': {'b': {'c': 5, 'k': 2}}, 'f': {'g': 1}}
    with pytest.raises(ParameterError, match="'a' is a value"):
        unflatten({'a': 1, 'a.b': 2})


def test_command_line_values_parse_like_yaml_with_on_off_words():
    assert parse_assignments(['a.b=1', 'r=off', 'x=[1, 2]', 'd=1e9', 's=text']) == \
        {'a.b': 1, 'r': False, 'x': [1, 2], 'd': 1e9, 's': 'text'}
    assert parse_assignment('on=ON') == ('on', True)
    for bad in ('novalue', '=1', ''):
        with pytest.raises(ParameterError, match='expected KEY=VALUE'):
            parse_assignment(bad)


def test_robot_yaml_values_are_checked_wherever_they_come_from(tmp_path):
    from crawler_description.model import RobotModel
    from crawler_description.robot_params import robot_params
    assert RobotModel.from_yaml(overrides={'friction': 0.5}).params['friction'] == 0.5
    with pytest.raises(ParameterError, match=r"robot\.stiffness_high_nm_per_rad.*below the minimum"):
        RobotModel.from_yaml(overrides={'stiffness_high_nm_per_rad': [-16.0, 12.0, 12.0]})
    f = tmp_path / 'robot.yaml'
    f.write_text('/**:\n  ros__parameters:\n    robot:\n      joint_min_deg: [40.0, -55.0, -20.0]\n')
    with pytest.raises(ParameterError, match=r'robot\.yaml: .*joint 1: joint_min_deg 40.0 must be below'):
        robot_params(path=f)
    f.write_text('/**:\n  ros__parameters:\n    robot:\n      l1_mm: 75.0\n')
    with pytest.raises(ParameterError, match=r"robot\.yaml: parameter 'robot\.l1_mm': unknown parameter"):
        robot_params(path=f)


@pytest.mark.ros
def test_a_node_builds_its_robot_model_from_its_parameters():
    """``--params-file my_robot.yaml`` / ``-p robot.*`` reach the model a node uses (not only robot.yaml)."""
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from crawler_description.robot_params import declare_robot_model
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = Node('robot_test', context=ctx, parameter_overrides=[
            Parameter('robot.stiffness_low_nm_per_rad', value=[9.0, 6.0, 6.0])])
        model = declare_robot_model(node)
        assert model.stiffness_low[0] == 9.0, 'the robot.* parameter did not reach the model'
        assert node.get_parameter('robot.friction').value == 0.8, 'robot.yaml values are the declared defaults'
        node.destroy_node()
        bad = Node('robot_test_bad', context=ctx, parameter_overrides=[
            Parameter('robot.stiffness_low_nm_per_rad', value=[-9.0, 6.0, 6.0])])
        with pytest.raises(ParameterError, match=r"robot\.stiffness_low_nm_per_rad.*below the minimum"):
            declare_robot_model(bad)
        bad.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_walking_yaml_is_strict_about_keys_types_and_ranges(tmp_path):
    from crawler_walking.controller import load_walking_params
    f = tmp_path / 'walking.yaml'
    for body, text in (('contact:\n      support_enter_nn: 1.5', "'contact.support_enter_nn': unknown parameter"),
                       ('reflexes:\n      stretch_enabled: maybe', "'reflexes.stretch_enabled' = 'maybe'"),
                       ('coordination:\n      r_pep_nom_m: -0.04', "'coordination.r_pep_nom_m' = -0.04: below"),
                       ('coordination:\n      waves: sideways', "'coordination.waves' = 'sideways': expected one of"),
                       ('weights:\n      k1_mm: {L9L2: 10.0}', "'weights.k1_mm.L9L2': unknown parameter")):
        f.write_text(f'walking_layer:\n  ros__parameters:\n    {body}\n')
        with pytest.raises(ParameterError) as e:
            load_walking_params(f)
        assert str(e.value).startswith(f'{f}: ') and text in str(e.value), str(e.value)
    assert load_walking_params()['coordination']['r_pep_nom_m'] == 0.04, 'the package file must load'


def test_scenario_overrides_are_checked_and_duration_is_bounded():
    from crawler_bringup.scenario_file import MAX_DURATION_S, apply_overrides, load_scenario
    sc = load_scenario('flat_forward')
    out = apply_overrides(sc, ['reflexes=off', 'safety_value=0', 'stiffness_factor=1', 'duration_s=12',
                               'walking.reflexes.stretch_speed_mps=0.05', 'terrain.height_m=-0.05',
                               'hw_sim.torque_noise_std_nm=0.01'])
    assert (out['reflexes'], out['safety_value'], out['duration_s']) == (False, False, 12.0)
    assert out['walking']['leg_loss']['stiffness_factor'] == 1.0
    assert out['walking']['reflexes']['stretch_speed_mps'] == 0.05
    assert out['terrain']['height_m'] == -0.05 and out['hw_sim']['torque_noise_std_nm'] == 0.01
    for bad, text in (('nonsense=1', "'nonsense' = 1: unknown override"),
                      ('reflexes=maybe', "'reflexes' = 'maybe'"), ('safety_value=7', "'safety_value' = 7"),
                      ('duration_s=1e9', f'(0, {MAX_DURATION_S:g}]'),
                      ('walking.contact.support_enter_n=-1', "'walking.contact.support_enter_n' = -1"),
                      ('hw_sim.no_such=1', "'hw_sim.no_such' = 1: unknown parameter"),
                      ('terrain.type=lava', "'terrain.type' = 'lava'")):
        with pytest.raises(ParameterError) as e:
            apply_overrides(sc, [bad])
        assert str(e.value).startswith('--set: ') and text in str(e.value), str(e.value)


def test_scenario_files_are_checked(tmp_path):
    from crawler_bringup.scenario_file import list_scenarios, load_scenario
    for name in list_scenarios():
        load_scenario(name)          # every package scenario passes
    f = tmp_path / 'typo.yaml'
    f.write_text('duration_s: 5.0\nterrain: {type: step, hieght_m: 0.04}\n')
    with pytest.raises(ParameterError, match=r"typo\.yaml: parameter 'terrain\.hieght_m': unknown parameter"):
        load_scenario(f)
    f.write_text('duraton_s: 5.0\n')
    with pytest.raises(ParameterError, match=r"typo\.yaml: parameter 'duraton_s': unknown scenario key"):
        load_scenario(f)


def test_odometry_spec_defaults_are_the_shipped_yaml_values():
    """A user of the core without params/odometry.yaml (``config.defaults()``) gets the estimator the node runs:
    every spec default equals the value the shipped file gives it."""
    from crawler_odometry import config
    from crawler_msgs_py.params import flatten
    shipped = flatten(config.base_config(), config.PREFIX)
    differ = {s.name: (s.default, shipped[s.name]) for s in config.SPECS if shipped.get(s.name) != s.default}
    assert not differ, f'spec default vs params/odometry.yaml: {differ}'
