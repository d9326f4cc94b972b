"""Where the parameter files live, in a source checkout and in an installed prefix."""
import os
from pathlib import Path

from crawler_msgs_py.params import flatten, load_params_file  # noqa: F401  (the one loader, re-exported)

_DISTRIBUTION = 'crawler-stack'     # the pip distribution whose data files include params/


def _installed_params_dir():
    """params/ of the installed distribution: the directory of the ``params/robot.yaml`` its file list names
    (wherever pyproject's data-files put it), or None."""
    from importlib import metadata
    try:
        files = metadata.files(_DISTRIBUTION) or ()
    except metadata.PackageNotFoundError:
        return None
    for f in files:
        parts = Path(str(f)).parts
        if parts[-2:] == ('params', 'robot.yaml'):
            p = Path(f.locate()).resolve()
            if p.is_file():
                return p.parent
    return None


def params_dir() -> Path:
    """Directory holding robot.yaml, hw_sim.yaml, ..., scenarios/ and envelopes/.

    Order: $CRAWLER_PARAMS_DIR, the checkout's params/ (source or editable install), the params/ installed with
    the distribution (non-editable install).
    """
    env = os.environ.get('CRAWLER_PARAMS_DIR')
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent.parent / 'params'
    if (here / 'robot.yaml').is_file():
        return here
    installed = _installed_params_dir()
    if installed is not None:
        return installed
    raise FileNotFoundError('params/robot.yaml not found: set CRAWLER_PARAMS_DIR or install the project')


def param_file(name: str) -> Path:
    """Path of a parameter file by name ('robot', 'hw_sim.yaml', 'scenarios/flat_forward')."""
    p = params_dir() / name
    if p.suffix != '.yaml' and not p.is_dir():
        p = p.with_name(p.name + '.yaml')
    return p


def load_ros_params(path, node_name: str = None) -> dict:
    """The nested ``ros__parameters`` of a ROS 2 parameter file for ``node_name`` (``/**`` merged with the node's
    section, like rcl); see crawler_msgs_py.params.load_params_file."""
    return load_params_file(path, node_name)
