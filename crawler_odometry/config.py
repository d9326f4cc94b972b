"""Parameters of the leg odometry: one spec table (``SPECS``, ``crawler_msgs_py.params.Param``) shared by the core
and the node, params/odometry.yaml holding the same values in ROS 2 format (node ``leg_odometry``, section
``odometry``; a test keeps the two equal).

The configuration the core works with is the nested dict of that section (``contact``, ``stage1``, ``stage2``,
``stage3``, ``covariance``, ``adaptation``, ...). ``resolve`` accepts what callers have at hand: None (file values),
the node's ``ros__parameters`` dict (with ``odometry``), or a (partial) ``odometry`` dict whose values win. Every
value is checked against its spec (range, type); a bad one raises ``crawler_msgs_py.params.ParameterError`` naming the key, e.g.
``parameter 'odometry.contact.enter_force_n' = -5: below the minimum 0.1``.

There are no per-case profiles: the estimator selects its parameter set itself (``adaptation``, thesis sec.
6.3.2: "initiated automatically by stronger reflex activations and height differences within the legs").
"""
import copy

from crawler_description.paths import flatten, load_ros_params, param_file
from crawler_msgs_py.params import Param, ParameterError, deep_update, unflatten

NODE_NAME = 'leg_odometry'
PREFIX = 'odometry.'


def _p(name, default, description, lo=None, hi=None):
    return Param(PREFIX + name, default, description, lo, hi)


def _pair(name, default, description, lo, hi):
    def check(v):
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            return 'expected [pitch, roll] values'
        return None
    return Param(PREFIX + name, default, description, lo, hi, check=check)


SPECS = (
    # contact (sec. 6.3.2): two thresholds on the support force f_z of each foot, a higher one to enter stance
    _p('contact.enter_force_n', 4.0, 'support force f_z that starts a stance (skips touch-down and loading)',
       0.1, 100.0),
    _p('contact.stay_force_n', 3.0, 'support force f_z below which a stance ends (<= enter_force_n)', 0.0, 100.0),
    _p('contact.min_distal_inclination_deg', 0.0, 'a foot in contact whose distal link descends towards it by less '
       'than this angle [deg] to the ground (the stance-foot plane, else the estimate\'s horizontal), or rises, '
       'leaves the fit: the link\'s side touches the ground before the foot sphere and the foot centre is no '
       'fixed point (0 = off)', 0.0, 89.0),
    # stage 1 (sec. 6.2.1)
    Param(PREFIX + 'stage1.min_contacts', 3, 'feet needed for the rigid fit (>= 3, non-collinear)', 3, 6),
    _p('stage1.min_spread_m', 0.02, 'second singular value of the centred foot cloud (non-collinear)', 1e-6, 1.0),
    _p('stage1.slip_threshold_m', 1.0e-5, '1st threshold: rms fit residual per step that triggers the slip '
       'handling (drop the leg whose distances changed most)', 1e-9, 0.01),
    _p('stage1.discard_threshold_m', 8.0e-5, '2nd threshold: residual above it -> the increment is discarded',
       1e-9, 0.01),
    _p('stage1.invalid_window_s', 1.0, 'sliding window for counting discarded increments', 0.01, 60.0),
    Param(PREFIX + 'stage1.invalid_after_discards', 100, 'more discards than this in the window -> invalid', 0,
          100000),
    Param(PREFIX + 'stage1.foot_contact_point', True, 'pair the material contact points of the rolling spherical '
          'feet, not the sphere centres'),
    Param(PREFIX + 'stage1.contact_normal_from_feet', True, 'the rolling feet touch the ground along the normal of '
          'the plane through the stance feet (a slope\'s normal), not along gravity'),
    _p('stage1.fallback_force_n', 1.0, 'fewer than min_contacts feet in contact at both steps: feet carrying more '
       'than this at both steps join the fit (load-weighted) instead of the increment being lost (0 = off)', 0.0,
       100.0),
    _p('stage1.full_weight_force_n', 15.0, 'fit weight of a foot = min(1, f_z / this) (0 = binary weights)', 0.0,
       1000.0),
    Param(PREFIX + 'stage1.bridge_insufficient', True, 'an increment lost for want of three stance feet (a leg '
          'lost or lifting) is bridged by the mean body velocity of the last applied increments'),
    _p('stage1.rotation_threshold_m', 4.0e-5, 'an increment discarded at the 2nd threshold keeps the rotation of its '
       'slip-handled fit while the residual is at most this (0 = never): a sliding foot corrupts the translation '
       'first; only the translation is lost (or bridged)', 0.0, 1.0),
    Param(PREFIX + 'stage1.bridge_insufficient_needs_lost_leg', True, 'bridge an increment lost for want of three '
          'stance feet only while the walking layer reports a leg lost (gait_state): with six legs such a moment is '
          'a loading transient in which the body may sway back, with a leg lost the gait walks around the gap'),
    Param(PREFIX + 'stage1.two_foot_increment_lost_leg', True, 'while the walking layer reports a leg lost '
          '(gait_state), a step with exactly two stance feet takes their increment (the smallest rotation turning the '
          'line through them, the translation of their centroid) instead of the bridging velocity: the gait carries '
          'the body on two feet around the gap, and the body\'s yaw and sway over them are measured'),
    Param(PREFIX + 'stage1.lost_leg_vertical_from_bridge', True, 'the increments measured while a leg is lost '
          '(two_foot_increment_lost_leg, discarded_from_agreeing_feet_lost_leg) take their vertical part (along world '
          'up) from the bridging velocity: the body tips over the remaining feet unseen, which moves it mostly up or '
          'down'),
    Param(PREFIX + 'stage1.rolling_from_residual', True, 'a stance foot\'s rolling shift (foot_contact_point) is '
          'left out while the fit\'s rms residual is lower without it, low-passed over its stance '
          '(rolling_evidence_steps): a foot wedged between stones turns without rolling'),
    Param(PREFIX + 'stage1.rolling_evidence_steps', 200, 'time constant of that low-pass in fit steps (1 kHz: 0.2 s); '
          '1 = each step decides alone', 1, 100000),
    _p('stage1.discarded_agreement_m', 5.0e-6, 'with no leg lost, an increment discarded at the 2nd threshold is '
       'redone from the largest set of its stance feet whose mutual distances changed by at most this in the step '
       '(>= 3 feet: their rigid fit; 2: the smallest rotation turning the line through them and their centroid\'s '
       'translation): a foot sliding on a step face or a stone falls out; 0 = off (the discarded increment keeps '
       'only its rotation up to rotation_threshold_m)', 0.0, 0.01),
    Param(PREFIX + 'stage1.discarded_from_agreeing_feet_lost_leg', True, 'while the walking layer reports a leg '
          'lost (gait_state), an increment discarded at the 2nd threshold keeps the fit\'s rotation as configured '
          'and takes its translation from the stance feet that agree: each foot\'s own translation against that '
          'rotation, the one farthest from their median left out (five legs leave three-foot fits in which one '
          'foot slides)'),
    Param(PREFIX + 'stage1.bridge_discarded', False, 'an increment discarded at the 2nd threshold is bridged the '
          'same way'),
    Param(PREFIX + 'stage1.bridge_discarded_with_lost_leg', False, 'while the walking layer reports a leg lost '
          '(gait_state), an increment discarded at the 2nd threshold is bridged too: five legs leave no spare foot '
          'for the slip handling to drop'),
    _p('stage1.bridge_max_s', 1.0, 'no bridging once the last applied increment is this old (0 = never bridge)',
       0.0, 60.0),
    _p('stage1.bridge_time_constant_s', 1.0, 'low-pass of the applied increments giving the bridging velocity '
       '(about one gait cycle: the sway averages out)', 0.001, 60.0),
    # stage 2 (sec. 6.2.2)
    Param(PREFIX + 'stage2.min_contacts', 3, 'legs needed for a gravity measurement', 1, 6),
    _p('stage2.min_force_ratio', 0.5, '|sum f| / (m g) accepted range for a gravity measurement: low end', 0.01,
       10.0),
    _p('stage2.max_force_ratio', 1.6, '|sum f| / (m g) accepted range: high end', 0.01, 10.0),
    Param(PREFIX + 'stage2.init_tilt_from_torques', True, 'start frame = gravity-aligned body frame at the start'),
    Param(PREFIX + 'stage2.init_samples', 50, 'torque samples averaged for the initial tilt', 1, 100000),
    Param(PREFIX + 'stage2.compensate_leg_gravity', True, 'subtract the torques carrying the leg links'),
    _p('stage2.support_force_n', 1.0, 'legs with f_z above this make up the gravity vector (0 = the stance legs)',
       0.0, 100.0),
    _p('stage2.drive_inertia_kgm2', 5.0e-4, 'reflected inertia of each joint drive that the measured joint torque '
       'also accelerates: inertia x joint acceleration (from the joint velocities) comes off the torque before '
       'f = -(J^T)^-1 tau (the emulator\'s joint_armature_kgm2; 0 for a link-side torque sensor)', 0.0, 0.1),
    Param(PREFIX + 'stage2.force_at_contact_point', True, 'the foot force acts at the contact point of the '
          'spherical foot (radius foot_radius_m below the centre along the ground normal), not at its centre: '
          'the horizontal part of the force has a lever arm there about the medial and distal axes'),
    # stage 3 (sec. 6.2.3): per-step (1 kHz) covariances of the tilt error-state Kalman filter
    _pair('stage3.qp_rad2', [2.0e-8, 2.0e-8], 'process noise (pitch, roll) per step', 1e-15, 1.0),
    _pair('stage3.qp_neglected_rad2', [1.0e-6, 1.0e-6], 'extra process noise (pitch, roll) of a step whose stage-1 '
          'increment was neglected (discarded, or too few stance feet): the body may have tilted unseen', 0.0, 1.0),
    Param(PREFIX + 'stage3.qp_neglected_needs_lost_leg', True, 'qp_neglected_rad2 only while gait_state reports a '
          'leg lost: then the body tilts about the missing support while its increments are neglected; on rough '
          'ground with six legs a neglected increment is a slipping foot and stage 2 is no better'),
    _pair('stage3.qm_rad2', [0.05, 0.05], 'measurement noise (pitch, roll) of stage 2', 1e-12, 100.0),
    _pair('stage3.qm_floor_rad2', [0.02, 0.02], 'measurement noise (pitch, roll) of a stage-2 tilt whose total '
          'support force equals the weight m g (no vertical acceleration or impact); it grows with the force\'s '
          'deviation, up to qm_rad2', 1e-12, 100.0),
    _p('stage3.qm_force_ratio_width', 0.02, 'deviation of |sum f| / (m g) from 1 at which the measurement noise is '
       'twice qm_floor_rad2: qm = min(qm_rad2, qm_floor_rad2 (1 + (deviation / this)^2)); 0 = qm_rad2 always',
       0.0, 10.0),
    _pair('stage3.p0_rad2', [1.0e-4, 1.0e-4], 'initial covariance (pitch, roll)', 1e-12, 100.0),
    # published covariance
    _p('covariance.translation_noise_per_m', 0.02, '1-sigma odometry drift per metre travelled', 0.0, 10.0),
    _p('covariance.min_translation_std_m', 1.0e-6, 'floor per increment', 1e-12, 1.0),
    _p('covariance.yaw_noise_rad_per_rad', 0.04, '1-sigma yaw drift per radian turned', 0.0, 10.0),
    _p('twist_time_constant_s', 0.1, 'low-pass of the 1 kHz increments for the published twist', 0.0, 10.0),
    _p('clock_jump_back_s', 0.01, 'a stamp this far behind the last one = emulator restart', 1e-6, 1e6),
    # adaptation: what the estimator takes from the walking layer's gait_state, and its own parameter-set switch
    Param(PREFIX + 'adaptation.exclude_lost_legs', True, 'legs the walking layer reports lost (gait_state phase 2) '
          'never enter the fit or the gravity vector'),
    Param(PREFIX + 'adaptation.exclude_reflex_legs', True, 'legs in a search or elevator reflex (gait_state) never '
          'enter the fit; a gravity measurement with such a leg carrying load is skipped'),
    Param(PREFIX + 'adaptation.exclude_swing_legs', False, 'legs in swing (gait_state phase 1) never enter the fit'),
    _p('adaptation.rough_reflex_rate_per_s', 0.5, 'reflex activations per second (gait_state, all legs, over '
       'rough_window_s) that switch to the rough parameter set (0 = never by reflexes)', 0.0, 100.0),
    _p('adaptation.rough_height_deviation_m', 0.006, 'largest deviation of a stance foot from the plane through '
       'the stance feet that switches to the rough set (0 = never by heights)', 0.0, 1.0),
    _p('adaptation.rough_window_s', 4.0, 'window of the reflex rate and the foot-height deviation', 0.1, 600.0),
    _p('adaptation.rough_hold_s', 6.0, 'the rough set stays this long after the last trigger', 0.0, 600.0),
    _p('adaptation.rough.contact.stay_force_n', 2.5, 'rough set: stay threshold', 0.0, 100.0),
    _p('adaptation.rough.stage1.discard_threshold_m', 2.0e-5, 'rough set: 2nd slip threshold (sliding feet on '
       'stones and slopes: drop their increments)', 1e-9, 0.01),
    Param(PREFIX + 'adaptation.rough.stage1.foot_contact_point', True, 'rough set: rolling-foot pairing (false: '
          'the sphere centres, for feet that slide rather than roll)'),
    _pair('adaptation.rough.stage3.qp_rad2', [1.0e-8, 1.0e-8], 'rough set: process noise (pitch, roll)', 1e-15,
          1.0),
)
SPEC_BY_NAME = {s.name: s for s in SPECS}
MODES = ('level', 'rough')


def defaults() -> dict:
    """The spec defaults as the nested ``odometry`` dict."""
    return unflatten({s.name[len(PREFIX):]: copy.deepcopy(s.default) for s in SPECS})


def load_file(path=None) -> dict:
    """The node section of params/odometry.yaml ({'odometry', 'publish_tf', ...}); {} if missing."""
    try:
        path = path or param_file('odometry.yaml')
        return load_ros_params(path, NODE_NAME)
    except FileNotFoundError:
        return {}


def base_config(file_params: dict = None) -> dict:
    cfg = defaults()
    fp = load_file() if file_params is None else file_params
    return deep_update(cfg, fp.get('odometry', {}) or {})


def resolve(params=None) -> dict:
    """-> the validated nested odometry config: file values, then ``params`` on top."""
    cfg = base_config()
    if isinstance(params, dict):
        deep_update(cfg, params.get('odometry', {}) if 'odometry' in params else params)
    elif params is not None:
        raise ParameterError(f'odometry params: expected a dict, got {type(params).__name__}')
    return validate(cfg)


def mode_config(cfg: dict, mode: str) -> dict:
    """The parameter set of ``mode``: the base values, with the ``adaptation.rough`` overrides for 'rough'."""
    if mode not in MODES:
        raise ParameterError(f'odometry mode {mode!r}: expected one of {MODES}')
    out = copy.deepcopy(cfg)
    if mode == 'rough':
        deep_update(out, cfg['adaptation']['rough'])
    return out


def get(cfg: dict, path: str):
    node = cfg
    for part in path.split('.'):
        if not isinstance(node, dict) or part not in node:
            raise ParameterError(f"parameter '{PREFIX}{path}' missing")
        node = node[part]
    return node


def validate(cfg: dict) -> dict:
    """Every key known and within its spec; the cross checks of the thresholds. -> cfg."""
    flat = flatten(cfg, PREFIX)
    for name, value in flat.items():
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            raise ParameterError('unknown parameter (known: see crawler_odometry.config.SPECS)', name)
        if isinstance(spec.default, bool):
            if not isinstance(value, bool):
                raise ParameterError('expected true or false', name, value)
        elif isinstance(spec.default, (int, float, list)):
            vals = value if isinstance(value, (list, tuple)) else [value]
            if isinstance(spec.default, list) != isinstance(value, (list, tuple)) or any(
                    isinstance(v, bool) or not isinstance(v, (int, float)) for v in vals):
                raise ParameterError(f'expected {"a list of numbers" if isinstance(spec.default, list) else "a number"}',
                                     name, value)
        spec.validate(value)
    for name in SPEC_BY_NAME:
        if name not in flat:
            raise ParameterError('missing', name)
    for mode in MODES:
        m = cfg if mode == 'level' else deep_update(copy.deepcopy(cfg), cfg['adaptation']['rough'])
        if get(m, 'contact.stay_force_n') > get(m, 'contact.enter_force_n'):
            key = 'contact.stay_force_n' if mode == 'level' else 'adaptation.rough.contact.stay_force_n'
            raise ParameterError(f"parameter '{PREFIX}{key}' = {get(m, 'contact.stay_force_n')}: must not exceed "
                              f"odometry.contact.enter_force_n (sec. 6.3.2: the entry threshold is the higher one)")
    for key in ('stage1.discard_threshold_m', 'adaptation.rough.stage1.discard_threshold_m'):
        if get(cfg, key) < get(cfg, 'stage1.slip_threshold_m'):
            raise ParameterError(f"parameter '{PREFIX}{key}' = {get(cfg, key)}: must be >= stage1.slip_threshold_m")
    if get(cfg, 'stage2.max_force_ratio') < get(cfg, 'stage2.min_force_ratio'):
        raise ParameterError("parameter 'odometry.stage2.max_force_ratio' must be >= stage2.min_force_ratio")
    return cfg
