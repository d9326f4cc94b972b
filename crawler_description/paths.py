"""Where the parameter files live, in a source checkout and in an installed prefix."""
import os
import sys
from pathlib import Path

_PKG_WITH_PARAMS = 'crawler_bringup'  # params/ is installed to share/crawler_bringup/params


def params_dir() -> Path:
    """Directory holding robot.yaml, hw_sim.yaml, ..., scenarios/ and envelopes/.

    Order: $CRAWLER_PARAMS_DIR, the checkout's params/ (source or editable install), the ament share
    directory of crawler_bringup (non-editable install, also found on a full ROS 2 machine).
    """
    env = os.environ.get('CRAWLER_PARAMS_DIR')
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent.parent / 'params'
    if (here / 'robot.yaml').is_file():
        return here
    candidates = [Path(sys.prefix) / 'share' / _PKG_WITH_PARAMS / 'params']
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.insert(0, Path(get_package_share_directory(_PKG_WITH_PARAMS)) / 'params')
    except Exception:  # not indexed (source run) or ament_index missing: fall through
        pass
    for c in candidates:
        if (c / 'robot.yaml').is_file():
            return c
    raise FileNotFoundError('params/robot.yaml not found: set CRAWLER_PARAMS_DIR or install the project')


def param_file(name: str) -> Path:
    """Path of a parameter file by name ('robot', 'hw_sim.yaml', 'scenarios/flat_forward')."""
    p = params_dir() / name
    if p.suffix != '.yaml' and not p.is_dir():
        p = p.with_name(p.name + '.yaml')
    return p


def load_ros_params(path, node_name: str = None) -> dict:
    """Read a ROS 2 parameter file and return the flat-or-nested ``ros__parameters`` dict.

    Merges the ``/**`` wildcard section with the section of ``node_name`` (node section wins), like rcl does.
    """
    import yaml
    with open(path) as f:
        doc = yaml.safe_load(f) or {}
    out = {}
    for key in ('/**', node_name, f'/{node_name}' if node_name else None):
        if key and key in doc:
            _deep_update(out, doc[key].get('ros__parameters', {}))
    return out


def _deep_update(dst: dict, src: dict):
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _deep_update(dst[k], v)
        else:
            dst[k] = v


def flatten(d: dict, prefix: str = '') -> dict:
    """Nested dict -> {'a.b.c': value}, the names ROS 2 parameters take."""
    out = {}
    for k, v in d.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out
