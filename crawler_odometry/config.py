"""Parameters of the leg odometry: defaults (= params/odometry.yaml), profiles per gait/terrain/stiffness, merging.

The configuration is a nested dict like the ``odometry`` section of params/odometry.yaml. ``resolve`` accepts
whatever the callers have at hand: None (file defaults), a profile name, the whole ``ros__parameters`` dict of the
node (with ``odometry``, ``profiles``, ``profile``), or just an ``odometry`` dict, possibly partial.
"""
import copy

from crawler_description.paths import load_ros_params, param_file

NODE_NAME = 'leg_odometry'

# Built-in copy of the base values, used when params/odometry.yaml cannot be found; the file wins.
BUILTIN = {
    'contact': {'enter_force_n': 3.0, 'stay_force_n': 1.5},
    'stage1': {'min_contacts': 3, 'min_spread_m': 0.02, 'slip_threshold_m': 1.0e-5,
               'discard_threshold_m': 8.0e-5, 'invalid_window_s': 1.0, 'invalid_after_discards': 100,
               'foot_contact_point': True, 'full_weight_force_n': 15.0},
    'stage2': {'min_contacts': 3, 'min_force_ratio': 0.5, 'max_force_ratio': 1.6,
               'init_tilt_from_torques': True, 'init_samples': 50, 'compensate_leg_gravity': True,
               'support_force_n': 1.0},
    'stage3': {'qp_rad2': [2.0e-8, 2.0e-8], 'qm_rad2': [0.05, 0.05], 'p0_rad2': [1.0e-4, 1.0e-4]},
    'covariance': {'translation_noise_per_m': 0.02, 'min_translation_std_m': 1.0e-6,
                   'yaw_noise_rad_per_rad': 0.04},
    'twist_time_constant_s': 0.1,
    'clock_jump_back_s': 0.01,
}


class ConfigError(ValueError):
    """A bad odometry parameter; the message names it."""


def deep_update(dst: dict, src: dict) -> dict:
    for k, v in (src or {}).items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            deep_update(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)
    return dst


def load_file(path=None) -> dict:
    """The node section of params/odometry.yaml ({'profile', 'odometry', 'profiles', ...}); {} if missing."""
    try:
        path = path or param_file('odometry.yaml')
        return load_ros_params(path, NODE_NAME)
    except FileNotFoundError:
        return {}


def base_config(file_params: dict = None) -> dict:
    cfg = copy.deepcopy(BUILTIN)
    fp = load_file() if file_params is None else file_params
    return deep_update(cfg, fp.get('odometry', {}))


def profiles(file_params: dict = None) -> dict:
    fp = load_file() if file_params is None else file_params
    return copy.deepcopy(fp.get('profiles', {}) or {})


def resolve(params=None, profile: str = None):
    """-> (config dict, profiles dict, active profile name or None)."""
    file_params = load_file()
    profs = profiles(file_params)
    base = base_config(file_params)
    active = file_params.get('profile')
    override = {}
    if isinstance(params, str):
        active = params
    elif isinstance(params, dict):
        if 'odometry' in params or 'profiles' in params or 'profile' in params:
            # The layout of params/odometry.yaml (node parameters): `odometry` is the base, the profile on top.
            deep_update(base, params.get('odometry', {}) or {})
            deep_update(profs, params.get('profiles', {}) or {})
            active = params.get('profile', active)
        else:
            override = params   # a plain (partial) odometry dict: explicit values win over the profile
    elif params is not None:
        raise ConfigError(f'odometry params: expected a dict or a profile name, got {type(params).__name__}')
    if profile is not None:
        active = profile
    if active in ('', None):
        active = None
    elif active not in profs:
        raise ConfigError(f'parameter "profile" = {active!r}: unknown profile, expected one of {sorted(profs)}')
    cfg = copy.deepcopy(base)
    if active:
        deep_update(cfg, profs[active])
    deep_update(cfg, override)   # explicit values win over the profile
    validate(cfg)
    return cfg, profs, active


def _pos(cfg, path, allow_zero=False):
    v = get(cfg, path)
    vals = v if isinstance(v, (list, tuple)) else [v]
    for x in vals:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or x != x or x in (float('inf'), float('-inf')):
            raise ConfigError(f'parameter "odometry.{path}" = {v!r}: must be a finite number')
        if x < 0 or (x == 0 and not allow_zero):
            raise ConfigError(f'parameter "odometry.{path}" = {v!r}: must be {"" if allow_zero else "> 0"}'
                              f'{">= 0" if allow_zero else ""}')
    return v


def get(cfg: dict, path: str):
    node = cfg
    for part in path.split('.'):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f'parameter "odometry.{path}" missing')
        node = node[part]
    return node


def validate(cfg: dict):
    for p in ('contact.enter_force_n', 'contact.stay_force_n', 'stage1.min_spread_m', 'stage1.slip_threshold_m',
              'stage1.discard_threshold_m', 'stage1.invalid_window_s', 'stage2.min_force_ratio',
              'stage2.max_force_ratio', 'stage3.qp_rad2', 'stage3.qm_rad2', 'stage3.p0_rad2',
              'covariance.min_translation_std_m', 'clock_jump_back_s'):
        _pos(cfg, p)
    for p in ('covariance.translation_noise_per_m', 'covariance.yaw_noise_rad_per_rad', 'twist_time_constant_s',
              'stage1.invalid_after_discards', 'stage2.init_samples', 'stage2.support_force_n',
              'stage1.full_weight_force_n'):
        _pos(cfg, p, allow_zero=True)
    if get(cfg, 'contact.stay_force_n') > get(cfg, 'contact.enter_force_n'):
        raise ConfigError('parameter "odometry.contact.stay_force_n" must not exceed contact.enter_force_n '
                          '(sec. 6.3.2: the entry threshold is the higher one)')
    if get(cfg, 'stage1.discard_threshold_m') < get(cfg, 'stage1.slip_threshold_m'):
        raise ConfigError('parameter "odometry.stage1.discard_threshold_m" must be >= stage1.slip_threshold_m')
    if int(get(cfg, 'stage1.min_contacts')) < 3:
        raise ConfigError('parameter "odometry.stage1.min_contacts" must be >= 3 (rigid fit, sec. 6.2.1)')
    for p in ('stage3.qp_rad2', 'stage3.qm_rad2', 'stage3.p0_rad2'):
        v = get(cfg, p)
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ConfigError(f'parameter "odometry.{p}" = {v!r}: expected [pitch, roll] variances')
    return cfg
