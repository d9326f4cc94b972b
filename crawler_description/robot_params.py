"""The ``robot.*`` parameters of params/robot.yaml as one schema (thesis Table 3.1, Table 3.2, Appendix A): every
node declares them (so ``--params-file my_robot.yaml`` works like CRAWLER_PARAMS_DIR) and the ROS-free tools load
them through the same checks. Ranges are physical plausibility limits, wide around the Crawler's values: they
catch sign and unit errors (a negative stiffness would start a node that then rejects every command).
"""
from dataclasses import replace

from crawler_msgs_py.params import Param, ParameterError, Schema, load_params_file

SECTION = 'robot'


def _r(name, default, description, lo, hi, length=None):
    return Param(f'{SECTION}.{name}', default, description, lo, hi, read_only=True, length=length)


ROBOT_SCHEMA = Schema((
    _r('body_mass_kg', 3.02, 'simulated body mass (Appendix A; total 3.5 kg with the legs)', 0.01, 100.0),
    _r('body_inertia_kgm2', [0.0153, 0.0221, 0.0313], 'Jxx, Jyy, Jzz about the body COM', 1e-7, 10.0, 3),
    _r('body_size_m', [0.29, 0.15, 0.04], 'collision box (x, y, z), centred on the hip plane', 1e-3, 5.0, 3),
    _r('lb_m', 0.25, 'front-to-hind leg base distance (Table 3.2)', 1e-3, 5.0),
    _r('bb1_m', 0.22, 'width between the middle leg bases', 1e-3, 5.0),
    _r('bb2_m', 0.176, 'width between the front/hind leg bases', 1e-3, 5.0),
    _r('alpha_leg_deg', 15.0, 'downward tilt of each leg base (DH row B->0)', -90.0, 90.0),
    _r('beta_leg_deg', 50.0, 'front/hind legs w.r.t. the body xz-plane', -90.0, 90.0),
    _r('l1_m', 0.075, 'proximal link length (Table 3.1)', 1e-3, 2.0),
    _r('l2_m', 0.04, 'medial link length', 1e-3, 2.0),
    _r('l3_m', 0.04, 'distal link length', 1e-3, 2.0),
    _r('leg_link_masses_kg', [0.04, 0.02, 0.02], 'proximal, medial, distal link masses', 0.0, 10.0, 3),
    _r('link_radius_m', 0.008, 'collision cylinder radius of the leg links', 1e-4, 0.1),
    _r('foot_radius_m', 0.008, 'collision sphere at the foot tip (the FK point is its centre)', 1e-4, 0.1),
    _r('joint_min_deg', [-37.0, -55.0, -20.0], 'lower joint limits (proximal, medial, distal)', -180.0, 180.0, 3),
    _r('joint_max_deg', [37.0, 75.0, 105.0], 'upper joint limits (proximal, medial, distal)', -180.0, 180.0, 3),
    _r('max_joint_velocity_dps', 360.0, 'joint velocity limit', 1.0, 10000.0),
    _r('max_joint_torque_nm', [2.5, 2.5, 1.5], 'joint torque limits (proximal, medial, distal)', 1e-3, 100.0, 3),
    _r('stiffness_low_nm_per_rad', [8.0, 6.0, 6.0], 'low joint stiffness (Appendix A)', 1e-3, 1e4, 3),
    _r('stiffness_high_nm_per_rad', [16.0, 12.0, 12.0], 'high joint stiffness (Appendix A)', 1e-3, 1e4, 3),
    _r('damping_nms_per_rad', [0.2, 0.2, 0.1], 'joint damping (Appendix A)', 0.0, 100.0, 3),
    _r('base_sensor_offset_m', 0.028, 'base-joint torque sensor offset from the axes (sec. 3.2)', 0.0, 0.5),
    _r('friction', 0.8, 'foot-ground friction coefficient (Appendix A)', 0.0, 10.0),
    _r('nominal_body_height_m', 0.085, 'nominal stance: foot below the hip plane by this much', 1e-3, 2.0),
    _r('nominal_foot_reach_m', 0.072, 'nominal stance: foot this far out along -y of B (workspace centre)',
       1e-3, 2.0),
), name='robot')


def check_robot(flat: dict, source=None) -> dict:
    """Cross-checks of a complete flat ``robot.*`` dict (joint ranges, stiffness order); returns it."""
    for i, (lo, hi) in enumerate(zip(flat[f'{SECTION}.joint_min_deg'], flat[f'{SECTION}.joint_max_deg'])):
        if lo >= hi:
            raise ParameterError(f'joint {i + 1}: joint_min_deg {lo} must be below joint_max_deg {hi}',
                                 f'{SECTION}.joint_min_deg', flat[f'{SECTION}.joint_min_deg'], source)
    return flat


def robot_flat(layers=(), path=None, strict_float: bool = False) -> dict:
    """Flat ``robot.*`` parameters: the schema defaults, params/robot.yaml (or ``path``), then the
    (values, source) layers in order; every value checked (ParameterError naming key and file)."""
    from .paths import param_file
    path = str(path or param_file('robot.yaml'))
    flat = ROBOT_SCHEMA.resolve([(load_params_file(path), path)] + list(layers), strict_float=strict_float)
    return check_robot(flat, path)


def nested(flat: dict) -> dict:
    """{'robot.l1_m': ...} -> {'l1_m': ...}: the dict RobotModel takes."""
    return {k.split('.', 1)[1]: v for k, v in flat.items() if k.startswith(SECTION + '.')}


def robot_params(layers=(), path=None, strict_float: bool = False) -> dict:
    """``robot_flat`` as the dict RobotModel takes."""
    return nested(robot_flat(layers, path, strict_float))


def robot_specs(path=None) -> list:
    """ROBOT_SCHEMA with the values of params/robot.yaml as defaults: what a node declares."""
    values = robot_flat(path=path)
    return [replace(p, default=values[p.name]) for p in ROBOT_SCHEMA]


def declare_robot_model(node, source: str = 'robot parameters'):
    """Declare ``robot.*`` on a node (read-only; ``--params-file robot.yaml`` and ``-p robot.l1_m:=...`` set
    them) and build the RobotModel from the values; ParameterError naming the bad one."""
    from crawler_msgs_py.node_utils import declare_and_validate
    from .model import RobotModel
    flat = declare_and_validate(node, robot_specs())
    return RobotModel(nested(check_robot(flat, source)))
