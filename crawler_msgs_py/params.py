"""The one parameter scheme of the stack: ``Param`` specs, a ``Schema`` of them, the loader of ROS 2 parameter
files and ``key=value`` overrides, and one error type. Shared by the ROS-free cores, the nodes, the batch runner
and the CLIs (no rclpy import at module level: the descriptor is built only when a node asks for it).

Loading is always the same: defaults of the schema, then each parameter file in order (its ``/**`` section, then
the node's own), then ``key=value`` overrides; nested sections are flattened to ROS names (``contact.enter_force_n``)
and every value is checked against its spec (unknown key, wrong type, range, choices) as it is applied, so an error
names the key and the file (or override) it came from, on one line.
"""
import copy
from dataclasses import dataclass
from typing import Any, Callable, Iterable, List, Optional, Sequence, Tuple

_MISSING = object()

# Parameters every rclpy node has, and prefixes of parameters rclpy itself declares on demand.
ROS_BUILTIN = ('use_sim_time', 'start_type_description_service')
ROS_BUILTIN_PREFIXES = ('qos_overrides.',)


class ParameterError(ValueError):
    """An invalid parameter: unknown key, wrong type, out of range, unreadable file. ``str()`` is one line:
    ``<source>: parameter '<key>' = <value>: <reason>`` (parts that are not known are left out)."""

    def __init__(self, reason: str, key: Optional[str] = None, value: Any = _MISSING, source: Optional[str] = None):
        self.reason, self.key, self.value, self.source = str(reason), key, value, source
        super().__init__(self._text())

    def _text(self) -> str:
        head = ''
        if self.key is not None:
            head = f'parameter {self.key!r}' + ('' if self.value is _MISSING else f' = {self.value!r}') + ': '
        text = head + self.reason
        if self.source:
            text = f'{self.source}: {text}'
        return ' '.join(text.split())     # one line, whatever the reason contained

    def with_source(self, source: Optional[str]) -> 'ParameterError':
        """The same error, naming where the value came from (kept if already known)."""
        if self.source or not source:
            return self
        return ParameterError(self.reason, self.key, self.value, source)


def _type_name(default) -> str:
    if isinstance(default, bool):
        return 'a bool (true/false)'
    if isinstance(default, int):
        return 'an integer'
    if isinstance(default, float):
        return 'a number'
    if isinstance(default, str):
        return 'a string'
    return type(default).__name__


def _coerce_scalar(default, value, strict_float: bool):
    """value converted to the type of default, or _MISSING when it has another type."""
    if default is None:
        return value
    if isinstance(default, bool):
        return value if isinstance(value, bool) else _MISSING
    if isinstance(value, bool):
        return _MISSING
    if isinstance(default, int):
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer() and not strict_float:
            return int(value)
        return _MISSING
    if isinstance(default, float):
        if isinstance(value, float):
            return value
        if isinstance(value, int) and not strict_float:
            return float(value)
        return _MISSING
    if isinstance(default, str):
        return value if isinstance(value, str) else _MISSING
    return value


@dataclass
class Param:
    """One parameter: ROS name (dots for sections), default (its type is the parameter's type), description
    (with the unit where the name does not carry it), optional range, choices, length of a list, extra check
    (returns an error text or None) and whether it may change at run time."""
    name: str
    default: Any
    description: str
    min: Optional[float] = None
    max: Optional[float] = None
    read_only: bool = False
    choices: Optional[tuple] = None
    check: Optional[Callable[[Any], Optional[str]]] = None   # returns an error text or None
    length: Optional[int] = None                             # lists: required number of elements

    def coerce(self, value, strict_float: bool = False):
        """The value in the parameter's type (ints accepted for floats unless ``strict_float``: rclpy refuses
        an integer for a double parameter, so ROS parameter files are checked with it); ParameterError if
        the type is wrong."""
        d = self.default
        if isinstance(d, (list, tuple)):
            if not isinstance(value, (list, tuple)):
                raise ParameterError(f'expected a list, got {type(value).__name__}', self.name, value)
            if self.length is not None and len(value) != self.length:
                raise ParameterError(f'expected {self.length} elements, got {len(value)}', self.name, value)
            if not d:
                return list(value)
            out = [_coerce_scalar(d[0], v, strict_float) for v in value]
            if any(v is _MISSING for v in out):
                hint = ' (write 1.0, not 1)' if strict_float and isinstance(d[0], float) else ''
                raise ParameterError(f'expected a list of {_type_name(d[0])}s{hint}', self.name, value)
            return out
        v = _coerce_scalar(d, value, strict_float)
        if v is _MISSING:
            hint = ' (write 1.0, not 1)' if strict_float and isinstance(d, float) and isinstance(value, int) else ''
            raise ParameterError(f'expected {_type_name(d)}{hint}', self.name, value)
        return v

    def validate(self, value):
        """Choices, finiteness, range and the extra check of an already typed value; returns it."""
        if self.choices is not None and value not in self.choices:
            raise ParameterError(f'expected one of {list(self.choices)}', self.name, value)
        vals = value if isinstance(value, (list, tuple)) else [value]
        for v in vals:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if v != v or v in (float('inf'), float('-inf')):
                raise ParameterError('must be finite', self.name, value)
            if self.min is not None and v < self.min:
                raise ParameterError(f'below the minimum {self.min}', self.name, value)
            if self.max is not None and v > self.max:
                raise ParameterError(f'above the maximum {self.max}', self.name, value)
        if self.check is not None:
            err = self.check(value)
            if err:
                raise ParameterError(err, self.name, value)
        return value

    def parse(self, value, strict_float: bool = False):
        """coerce + validate."""
        return self.validate(self.coerce(value, strict_float))

    def descriptor(self):
        """The rcl ParameterDescriptor (description, range, read-only) nodes declare the parameter with."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        rng = f' [{self.min}, {self.max}]' if self.min is not None or self.max is not None else ''
        if self.choices:
            d.additional_constraints = f'one of {list(self.choices)}'
        elif rng:
            d.additional_constraints = f'range{rng}'
        scalar = self.default
        if self.min is not None and self.max is not None and not isinstance(scalar, (bool, list, tuple, str)):
            if isinstance(scalar, int):
                d.integer_range = [IntegerRange(from_value=int(self.min), to_value=int(self.max), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(self.min),
                                                             to_value=float(self.max), step=0.0)]
        return d


class Schema:
    """The parameters of one node or core, by flat ROS name. ``open_prefixes``: sections whose keys are not
    known in advance (e.g. a table keyed by leg pair); their values are only checked for being finite numbers
    when they are numbers."""

    def __init__(self, params: Iterable[Param], name: str = '', open_prefixes: Sequence[str] = ()):
        self.params = {}
        for p in params:
            if p.name in self.params:
                raise ValueError(f'{name}: parameter {p.name!r} specified twice')
            self.params[p.name] = p
        self.name = name
        self.open_prefixes = tuple(open_prefixes)

    def __iter__(self):
        return iter(self.params.values())

    def __contains__(self, key):
        return key in self.params

    def __add__(self, other: 'Schema') -> 'Schema':
        return Schema(list(self) + list(other), self.name or other.name, self.open_prefixes + other.open_prefixes)

    def defaults(self) -> dict:
        return {k: copy.deepcopy(p.default) for k, p in self.params.items()}

    def _open(self, key: str) -> bool:
        return any(key.startswith(pre) for pre in self.open_prefixes + ROS_BUILTIN_PREFIXES) or key in ROS_BUILTIN

    def check(self, key: str, value, source: Optional[str] = None, strict_float: bool = False):
        """One value checked against its spec (unknown key, type, range) -> the typed value."""
        spec = self.params.get(key)
        try:
            if spec is None:
                if self._open(key):
                    return value
                raise ParameterError(f'unknown parameter{_did_you_mean(key, self.params)}', key)
            return spec.parse(value, strict_float)
        except ParameterError as e:
            raise e.with_source(source) from None

    def check_all(self, flat: dict, source: Optional[str] = None, strict_float: bool = False) -> dict:
        return {k: self.check(k, v, source, strict_float) for k, v in flat.items()}

    def resolve(self, layers: Iterable[Tuple[dict, Optional[str]]] = (), strict_float: bool = False) -> dict:
        """Defaults, then each (flat or nested values, source) layer in order -> complete flat dict."""
        out = self.defaults()
        for values, source in layers:
            out.update(self.check_all(flatten(values or {}), source, strict_float))
        return out


def _did_you_mean(key: str, known) -> str:
    import difflib
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.8)
    return f' (did you mean {close[0]!r}?)' if close else ''


# --------------------------------------------------------------------------- nested dicts
def flatten(d: dict, prefix: str = '') -> dict:
    """Nested dict -> {'a.b.c': value}, the names ROS 2 parameters take."""
    out = {}
    for k, v in (d or {}).items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def unflatten(flat: dict) -> dict:
    """{'a.b.c': value} -> nested dict (the inverse of flatten)."""
    out: dict = {}
    for k, v in flat.items():
        parts = k.split('.')
        d = out
        for p in parts[:-1]:
            nxt = d.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ParameterError(f'{p!r} is a value, not a section', k)
            d = nxt
        d[parts[-1]] = v
    return out


def deep_update(dst: dict, src: dict) -> dict:
    """Merge ``src`` into ``dst`` section by section (values of src win, copied); returns dst."""
    for k, v in (src or {}).items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            deep_update(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)
    return dst


# --------------------------------------------------------------------------- files
def read_yaml(path, what: str = 'params file'):
    """The YAML document of a file; ParameterError naming the file when it is missing or not YAML."""
    import yaml
    try:
        with open(path) as f:
            # libyaml's parser where PyYAML has it: the same documents, 8-10x faster than the pure-Python one
            # (walking.yaml 19 -> 2 ms; every node start and batch run reads several files)
            return yaml.load(f, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
    except OSError as e:
        raise ParameterError(f'cannot read {what}: {e.strerror or e}', source=str(path)) from None
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark is not None else ''
        problem = getattr(e, 'problem', None) or str(e)
        raise ParameterError(f'YAML syntax error{where}: {problem}', source=str(path)) from None


def load_params_file(path, node_name: Optional[str] = None) -> dict:
    """The nested ``ros__parameters`` of a ROS 2 parameter file for ``node_name``: the ``/**`` wildcard
    section merged with the node's own (``name``, ``/name``, ``/**/name`` or ``/*/name``; the node section wins),
    like rcl does."""
    doc = read_yaml(path)
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ParameterError('expected a mapping of node names to {ros__parameters: ...}', source=str(path))
    out: dict = {}
    names = (node_name, f'/{node_name}', f'/**/{node_name}', f'/*/{node_name}') if node_name else ()
    for key in ('/**',) + names:
        if key and key in doc:
            sec = doc[key]
            if not isinstance(sec, dict) or not isinstance(sec.get('ros__parameters', {}), dict):
                raise ParameterError(f'section {key!r}: expected {{ros__parameters: {{...}}}}', source=str(path))
            deep_update(out, sec.get('ros__parameters') or {})
    return out


# --------------------------------------------------------------------------- key=value overrides
_WORDS = {'on': True, 'true': True, 'yes': True, 'off': False, 'false': False, 'no': False}


def parse_value(text: str):
    """A command-line value: on/off/true/false/yes/no as bools, else YAML (numbers, lists), else the text."""
    import yaml
    t = str(text).strip()
    if t.lower() in _WORDS:
        return _WORDS[t.lower()]
    try:
        value = yaml.safe_load(t)
    except yaml.YAMLError:
        return t
    if isinstance(value, str):
        try:
            return float(value)     # 1e9, which YAML 1.1 reads as a string
        except ValueError:
            pass
    return value


def parse_assignment(text: str, sep: str = '=', source: str = 'override') -> Tuple[str, Any]:
    """'a.b=1' -> ('a.b', 1); ParameterError naming the text when it has no key or separator."""
    key, found, value = str(text).partition(sep)
    key = key.strip()
    if not found or not key:
        raise ParameterError(f'{text!r}: expected KEY{sep}VALUE', source=source)
    return key, parse_value(value)


def parse_assignments(items: Iterable[str], sep: str = '=', source: str = 'override') -> dict:
    """['a.b=1', 'reflexes=off'] -> {'a.b': 1, 'reflexes': False} (later ones win)."""
    out = {}
    for it in items or ():
        k, v = parse_assignment(it, sep, source)
        out[k] = v
    return out


# --------------------------------------------------------------------------- the ROS command line
_ROS_FLAGS_WITH_VALUE = ('-r', '--remap', '--log-level', '--log-config-file', '-e', '--enclave')


def ros_parameter_sources(argv: Sequence[str]) -> List[Tuple[str, str]]:
    """[('file', path) | ('param', 'name:=value')] in command-line order, from the ``--ros-args`` parts of
    argv (rcl applies them in this order: later ones win)."""
    out, in_ros = [], False
    args = list(argv or ())
    i = 0
    while i < len(args):
        a = args[i]
        if a == '--ros-args':
            in_ros = True
        elif a == '--' and in_ros:
            in_ros = False
        elif in_ros and a == '--params-file':
            out.append(('file', args[i + 1] if i + 1 < len(args) else ''))
            i += 1
        elif in_ros and a in ('-p', '--param'):
            out.append(('param', args[i + 1] if i + 1 < len(args) else ''))
            i += 1
        elif in_ros and a in _ROS_FLAGS_WITH_VALUE:
            i += 1
        i += 1
    return out


def check_ros_arguments(argv: Sequence[str], schema: Schema, node_name: str) -> List[Tuple[dict, str]]:
    """Check every ``--params-file`` and ``-p`` of the command line against the node's schema before rcl
    reads them (rcl reports a YAML error or a bad ``-p`` as a traceback and ignores unknown keys).

    Returns the layers [(flat values, source)] in order. Raises ParameterError (one line, naming the key and
    the file or the ``-p`` argument).
    """
    layers = []
    for kind, text in ros_parameter_sources(argv):
        if kind == 'file':
            if not text:
                raise ParameterError('--params-file needs a file name', source='command line')
            flat = flatten(load_params_file(text, node_name))
            layers.append((schema.check_all(flat, text, strict_float=True), text))
        else:
            source = f'-p {text}'
            key, found, value = text.partition(':=')
            if not found or not key.strip():
                raise ParameterError('expected -p NAME:=VALUE', source=source)
            key = key.strip()
            if ':' in key:          # node-specific: -p node_name:param:=value
                node, _, key = key.rpartition(':')
                if node.lstrip('/') != node_name:
                    continue
            import yaml
            try:
                parsed = yaml.safe_load(value)
            except yaml.YAMLError:
                raise ParameterError('the value is not valid YAML', key, value, source) from None
            layers.append(({key: schema.check(key, parsed, source, strict_float=True)}, source))
    return layers
