"""Scenario files of the batch runner (``params/scenarios/NAME.yaml``) and their ``--set`` overrides, checked
with the parameter scheme of crawler_msgs_py.params: unknown keys, wrong types and values outside the ranges of
the walking layer, the emulator and the terrain are refused with one line naming the key and the file.

Overrides: the shorthands ``reflexes=on|off``, ``safety_value=0|1``, ``cog_shift=on|off``, ``stiffness_factor=X``,
``duration_s=X`` (0 < X <= MAX_DURATION_S: the log is preallocated in memory), and dotted keys into the scenario: ``walking.reflexes.stretch_speed_mps=0.05``,
``hw_sim.torque_noise_std_nm=0.01``, ``terrain.height_m=-0.05``.
"""
import copy
from pathlib import Path

from crawler_msgs_py.params import ParameterError, Schema, flatten, parse_assignments, read_yaml

# the log is preallocated (~0.8 MB per simulated second): 10 min is 0.5 GB
MAX_DURATION_S = 600.0
SHORTHANDS = ('reflexes', 'safety_value', 'cog_shift', 'stiffness_factor', 'duration_s')
REFLEXES = ('stretch', 'search', 'elevator')
# top-level keys of a scenario file: description, timeline, parameter sections, checks
SCENARIO_KEYS = ('name', 'description', 'thesis', 'duration_s', 'terrain', 'commands', 'leg_loss', 'faults',
                 'safety_events', 'walking', 'hw_sim', 'odometry', 'reflexes', 'safety_value', 'expect', 'variants',
                 'joint_stiffness_factor')
_TIMELINE = ('commands', 'leg_loss', 'faults', 'safety_events')


def scenario_dir() -> Path:
    from crawler_description.paths import params_dir
    return params_dir() / 'scenarios'


def list_scenarios():
    return sorted(p.stem for p in scenario_dir().glob('*.yaml'))


def _walking_schema() -> Schema:
    from crawler_walking.params_section import walking_specs
    return Schema(walking_specs(), name='walking')


def _hw_sim_schema() -> Schema:
    from crawler_hw_sim.config import SCHEMA
    return SCHEMA


def check_scenario(sc: dict, source: str = 'scenario') -> dict:
    """The scenario's keys and parameter sections checked (ParameterError naming the key and ``source``);
    returns it."""
    if not isinstance(sc, dict):
        raise ParameterError('expected a mapping', source=source)
    for key in sc:
        if key not in SCENARIO_KEYS:
            raise ParameterError(f'unknown scenario key (known: {", ".join(SCENARIO_KEYS)})', key, source=source)
    for key in _TIMELINE:
        if not isinstance(sc.get(key) or [], list):
            raise ParameterError('expected a list of {t_s: ..., ...} entries', key, sc[key], source)
        for e in sc.get(key) or []:
            if not isinstance(e, dict):
                raise ParameterError('expected {t_s: ..., ...} entries', key, e, source)
    if 'duration_s' in sc:
        _duration(sc['duration_s'], source)
    if 'safety_value' in sc:
        _safety_value(sc['safety_value'], source)
    if 'joint_stiffness_factor' in sc:
        _stiffness_factor(sc['joint_stiffness_factor'], source)
    if 'reflexes' in sc:
        _reflexes(sc['reflexes'], source)
    for section, schema in (('walking', _walking_schema()), ('hw_sim', _hw_sim_schema())):
        values = sc.get(section) or {}
        if not isinstance(values, dict):
            raise ParameterError('expected a mapping', section, values, source)
        schema.check_all(flatten(values), source)
    terrain = sc.get('terrain') or {}
    if not isinstance(terrain, dict):
        raise ParameterError('expected a mapping', 'terrain', terrain, source)
    _hw_sim_schema().check_all(flatten(terrain, 'terrain.'), source)
    return sc


def load_scenario(name_or_path) -> dict:
    """A scenario by name (params/scenarios) or path, checked (``check_scenario``)."""
    p = Path(name_or_path)
    if not p.suffix:
        p = scenario_dir() / f'{name_or_path}.yaml'
    if not p.is_file():
        raise FileNotFoundError(f'scenario {name_or_path!r} not found ({p}); known: {", ".join(list_scenarios())}')
    sc = read_yaml(p, 'scenario file') or {}
    check_scenario(sc, str(p))
    sc.setdefault('name', p.stem)
    return sc


def parse_overrides(items) -> dict:
    """['a.b=1', 'reflexes=off'] -> {'a.b': 1, 'reflexes': False}"""
    return parse_assignments(items, '=', source='--set')


def _duration(value, source):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= MAX_DURATION_S:
        raise ParameterError(f'expected a number of seconds in (0, {MAX_DURATION_S:g}] (the log is '
                             'preallocated in memory)', 'duration_s', value, source)
    return float(value)


def _stiffness_factor(value, source):
    # scales every commanded joint stiffness (closed_loop.run_loop): ch. 6's medium and doubled settings
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 10:
        raise ParameterError('expected a factor in (0, 10]', 'joint_stiffness_factor', value, source)
    return float(value)


def _safety_value(value, source):
    if value in (0, 1) and not isinstance(value, float):    # 0, 1, true, false
        return bool(value)
    raise ParameterError('expected 0 or 1 (sec. 4.4)', 'safety_value', value, source)


def _reflexes(value, source):
    if isinstance(value, bool):
        return value
    if isinstance(value, dict) and set(value) <= set(REFLEXES) and all(isinstance(v, bool) for v in value.values()):
        return dict(value)
    raise ParameterError(f'expected on/off, or {{{", ".join(REFLEXES)}: on/off}}', 'reflexes', value, source)


def apply_overrides(scenario: dict, overrides, source: str = '--set') -> dict:
    """A copy of the scenario with the overrides applied, each key and value checked."""
    sc = copy.deepcopy(scenario)
    if isinstance(overrides, (list, tuple)):
        overrides = parse_overrides(overrides)
    walking = _walking_schema()
    for key, value in (overrides or {}).items():
        if key == 'reflexes':
            sc['reflexes'] = _reflexes(value, source)
        elif key == 'safety_value':
            sc['safety_value'] = _safety_value(value, source)
        elif key == 'cog_shift':
            v = walking.check('leg_loss.apply_cog_shift', value, source)
            sc.setdefault('walking', {}).setdefault('leg_loss', {})['apply_cog_shift'] = v
        elif key == 'stiffness_factor':
            v = walking.check('leg_loss.stiffness_factor', value, source)
            sc.setdefault('walking', {}).setdefault('leg_loss', {})['stiffness_factor'] = v
        elif key == 'duration_s':
            sc['duration_s'] = _duration(value, source)
        elif key.startswith('walking.'):
            _set(sc, key, _check_in(walking, key, value, source))
        elif key.startswith('hw_sim.'):
            _set(sc, key, _check_in(_hw_sim_schema(), key, value, source))
        elif key.startswith('terrain.'):
            _set(sc, key, _hw_sim_schema().check(key, value, source))
        elif key in ('name', 'terrain', 'commands', 'leg_loss', 'faults', 'safety_events'):
            raise ParameterError('edit the scenario file instead', key, source=source)
        else:
            raise ParameterError(f'unknown override (known: {", ".join(SHORTHANDS)}, walking.*, hw_sim.*, '
                                 'terrain.*)', key, value, source)
    return sc


def _check_in(schema, key, value, source):
    """``section.name=value`` checked as ``name`` of the section's schema; the error names the whole key."""
    try:
        return schema.check(key.split('.', 1)[1], value)
    except ParameterError as e:
        raise ParameterError(e.reason, key, value, source) from None


def _set(sc, key, value):
    parts = key.split('.')
    d = sc
    for p in parts[:-1]:
        d = d.setdefault(p, {})
    d[parts[-1]] = value


def scenario_walking_params(sc: dict) -> dict:
    """The walking-layer parameter dict for a scenario: params/walking.yaml, then the scenario's ``walking``
    section, then its reflex and safety settings."""
    from crawler_msgs_py.params import deep_update
    from crawler_walking.controller import load_walking_params
    params = load_walking_params()
    deep_update(params, sc.get('walking') or {})
    params.setdefault('commands', {})['timeout_s'] = 0.0     # the timeline is the command source
    ref = sc.get('reflexes', True)
    if isinstance(ref, dict):
        params.setdefault('reflexes', {}).update({f'{k}_enabled': bool(v) for k, v in ref.items()})
    else:
        params.setdefault('reflexes', {}).update({f'{k}_enabled': bool(ref) for k in REFLEXES})
    if 'safety_value' in sc:
        params.setdefault('safety', {})['safety_value'] = bool(sc['safety_value'])
    return params
