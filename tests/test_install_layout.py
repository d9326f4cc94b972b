"""`ros2 run <pkg> <exe>` must work from an installed venv: ament index markers, package.xml, lib/<pkg>/<exe>.

The project is built and installed non-editable into a temporary prefix and the layout is checked with
ament_index_python, the library `ros2 run` itself uses to find executables.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXECUTABLES = {
    'crawler_hw_sim': {'hw_sim': 'crawler-hw-sim'},
    'crawler_walking': {'walking_layer': 'crawler-walking'},
    'crawler_odometry': {'leg_odometry': 'crawler-odometry'},
    'crawler_bringup': {'bringup': 'crawler-bringup', 'teleop_keyboard': 'crawler-teleop-keyboard',
                        'command_script': 'crawler-command-script', 'bag_record': 'crawler-bag-record',
                        'bag_play': 'crawler-bag-play', 'demo': 'crawler-demo'},
}
PACKAGES = ['crawler_msgs_py', 'crawler_description', *EXECUTABLES]


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    pfx = tmp_path_factory.mktemp('prefix')
    build = tmp_path_factory.mktemp('build')
    # --ignore-installed: never uninstall the project from the running venv while installing into the prefix
    proc = subprocess.run([sys.executable, '-m', 'pip', 'install', '-q', '--no-deps', '--no-build-isolation',
                           '--ignore-installed', '--prefix', str(pfx), str(ROOT)], capture_output=True, text=True,
                          cwd=build, env={**os.environ, 'PIP_NO_INPUT': '1'})
    assert proc.returncode == 0, f'non-editable install failed:\n{proc.stdout}\n{proc.stderr}'
    return pfx


def test_installing_into_a_prefix_leaves_the_running_install_alone(prefix):
    from importlib.metadata import PackageNotFoundError, distribution
    try:
        dist = distribution('crawler-stack')
    except PackageNotFoundError:
        if os.environ.get('CRAWLER_REQUIRE_INSTALLED'):
            pytest.fail('the project was uninstalled from the running venv by the prefix install')
        pytest.skip('the project is not installed in this interpreter (source checkout run)')
    import tomllib
    expected = tomllib.loads((ROOT / 'pyproject.toml').read_text())['project']['version']
    assert dist.version == expected, f'the running install is version {dist.version}, pyproject says {expected}'
    location = Path(dist.locate_file('')).resolve()
    assert prefix.resolve() not in (location, *location.parents), \
        f'the running interpreter now uses the prefix install ({location})'
    assert dist.files, 'the running install lost its file list (RECORD)'


def _ament(prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    return get_package_prefix, get_package_share_directory


def test_every_package_is_in_the_ament_index(prefix, monkeypatch):
    get_prefix, get_share = _ament(prefix, monkeypatch)
    for pkg in PACKAGES:
        assert Path(get_prefix(pkg)) == prefix, f'{pkg} not found in the ament index of the install'
        assert (Path(get_share(pkg)) / 'package.xml').is_file(), f'{pkg}: share/{pkg}/package.xml missing'


def test_ros2_run_executables_are_installed_where_ros2_run_looks(prefix, monkeypatch):
    get_prefix, _ = _ament(prefix, monkeypatch)
    for pkg, exes in EXECUTABLES.items():
        libdir = Path(get_prefix(pkg)) / 'lib' / pkg
        for exe, script in exes.items():
            path = libdir / exe
            assert path.is_file(), f'`ros2 run {pkg} {exe}` needs {path}'
            assert os.access(path, os.X_OK), f'{path} is not executable'
            text = path.read_text()
            assert f'bin/{script}' in text, f'{path} must exec the console script {script}'
            assert (prefix / 'bin' / script).is_file(), f'console script {script} missing from the install'


def test_parameter_files_are_installed(prefix, monkeypatch):
    _, get_share = _ament(prefix, monkeypatch)
    params = Path(get_share('crawler_bringup')) / 'params'
    for name in ('robot.yaml', 'hw_sim.yaml', 'walking.yaml', 'odometry.yaml'):
        assert (params / name).is_file(), f'{name} not installed to {params}'


def test_params_are_found_from_an_install_without_the_checkout(prefix, tmp_path):
    """crawler_description.paths falls back to share/crawler_bringup/params when the source tree is absent."""
    code = ('import sys; sys.path.insert(0, sys.argv[1]);'
            'import crawler_description.paths as p; print(p.params_dir())')
    site = next(prefix.glob('lib/python*/site-packages'))
    env = {k: v for k, v in os.environ.items() if k != 'CRAWLER_PARAMS_DIR'}
    env['AMENT_PREFIX_PATH'] = str(prefix)
    out = subprocess.run([sys.executable, '-c', code, str(site)], capture_output=True, text=True, env=env,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == prefix / 'share' / 'crawler_bringup' / 'params'
