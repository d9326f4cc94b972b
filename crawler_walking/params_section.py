"""The walking layer's parameters as ``crawler_msgs_py.params`` specs: one Param per key of each walking.yaml
section, built from the parameter dataclass of that section (no rclpy). The same specs check a section dict in
the cores (``from_section``), declare the node's ROS parameters and check the batch runner's ``walking`` section.

Every number of the walking layer is a magnitude (radius, speed, time, force, weight, factor): the default
range is [0, inf); all are read-only in the node (read once at start; a restart applies a change). A dataclass
narrows the range with ``PARAM_RANGES = {field: (min, max)}`` and may name choices
with ``PARAM_CHOICES = {field: (...)}``. Cross-field rules stay in the dataclass's ``from_dict``.
"""
from dataclasses import MISSING, fields
from typing import Dict, Optional

from crawler_msgs_py.params import Param, ParameterError, Schema, flatten


def _default(f):
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    raise TypeError(f'{f.name}: a parameter field needs a default')


def _ros_value(v, as_float: bool):
    """A default in the form a ROS parameter holds it (lists, floats where the field is a float)."""
    if isinstance(v, tuple):
        v = list(v)
    if isinstance(v, list):
        return [float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else x for x in v]
    if as_float and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    return v


def section_specs(cls, section: str, file_names: Optional[Dict[str, str]] = None,
                  only: Optional[tuple] = None, defaults: Optional[dict] = None) -> list:
    """[Param] for the fields of ``cls`` in walking.yaml section ``section``: ROS name ``section.key`` (dict
    fields, e.g. weight tables, one Param per table key: ``weights.k1_mm.L3L2``). ``file_names`` maps a field
    to its key in the file; ``only`` limits the fields; ``defaults`` ({file key: value}) replaces the code
    defaults (the values of walking.yaml)."""
    ranges = getattr(cls, 'PARAM_RANGES', {})
    choices = getattr(cls, 'PARAM_CHOICES', {})
    file_names = file_names or {}
    out = []
    for f in fields(cls):
        if only is not None and f.name not in only:
            continue
        key = file_names.get(f.name, f.name)
        default = _default(f)
        if defaults is not None and key in defaults:
            default = defaults[key]
        as_float = f.type is float or isinstance(_default(f), float)
        lo, hi = ranges.get(f.name, (0.0, None))
        desc = f'walking layer {section}.{key} (params/walking.yaml)'
        if isinstance(default, dict):
            for k, v in default.items():
                out.append(Param(f'{section}.{key}.{k}', _ros_value(v, True), desc + f', entry {k}', lo, hi,
                                 read_only=True))
            continue
        out.append(Param(f'{section}.{key}', _ros_value(default, as_float), desc, lo, hi, read_only=True,
                         choices=choices.get(f.name)))
    return out


def check_section(specs, d, section: str, source: Optional[str] = None) -> dict:
    """The section dict checked against the specs (unknown keys, types, ranges) -> nested, typed dict."""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise ParameterError(f'expected a mapping, got {type(d).__name__}', section, source=source)
    schema = Schema(specs, name=section)
    flat = schema.check_all(flatten(d, section + '.'), source)
    out: dict = {k: {} for k, v in d.items() if isinstance(v, dict)}   # a table given replaces the whole table
    n = len(section) + 1
    for name, v in flat.items():
        key, _, entry = name[n:].partition('.')
        if entry:
            out.setdefault(key, {})[entry] = v
        else:
            out[key] = v
    return out


def from_section(cls, d, section: str, source: Optional[str] = None):
    """``cls(**d)`` for the ``section`` dict (None = all defaults), every value checked against the section's
    specs; ParameterError (a ValueError) naming ``section.key``."""
    return cls(**check_section(section_specs(cls, section), d, section, source))


def walking_specs(defaults: Optional[dict] = None) -> list:
    """[Param] of every walking.yaml section (coordination, weights, leg_loss, trajectory, body, contact,
    reflexes, commands, failure_detection, safety, posture); ``defaults``: nested values replacing the code's."""
    from .contact import ContactParams
    from .controller import CommandParams, SafetyParams
    from .coordination import CoordinationParams
    from .failure_detection import FailureDetectionParams
    from .posture import PostureParams
    from .reflexes import ReflexParams
    d = defaults or {}
    out = CoordinationParams.specs(d)
    for cls, section in ((ContactParams, 'contact'), (ReflexParams, 'reflexes'), (CommandParams, 'commands'),
                         (FailureDetectionParams, 'failure_detection'), (SafetyParams, 'safety'),
                         (PostureParams, 'posture')):
        out += section_specs(cls, section, defaults=d.get(section))
    return out


def load_walking_file(path) -> dict:
    """The nested walking-layer parameters of a ROS 2 parameter file (node ``walking_layer``), every key and
    value checked (ParameterError naming the key and the file)."""
    from crawler_msgs_py.params import load_params_file, unflatten
    values = load_params_file(path, 'walking_layer')
    return unflatten(Schema(walking_specs(), name='walking_layer').check_all(flatten(values), str(path)))
