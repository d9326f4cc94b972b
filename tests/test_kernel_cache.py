"""The numba cache key (crawler_description.jit): every kernel source counts, the ROS shells do not."""
import pathlib

from crawler_description import jit

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _sources():
    for package in jit.KERNEL_PACKAGES:
        yield from sorted((ROOT / package).glob('*.py'))


def test_node_shells_are_left_out_of_the_cache_key():
    shells = {p.relative_to(ROOT).as_posix() for p in _sources() if jit.is_shell_source(p.read_bytes())}
    for node in ('crawler_walking/node.py', 'crawler_odometry/node.py', 'crawler_hw_sim/node.py'):
        assert node in shells, f'{node} imports rclpy but would still change the numba cache key'


def test_every_kernel_module_is_part_of_the_cache_key():
    for path in _sources():
        source = path.read_bytes()
        if b'@njit' in source or b'njit(' in source:
            assert not jit.is_shell_source(source), (
                f'{path.relative_to(ROOT)} defines kernels but imports rclpy: its kernels would be cached '
                'without a key, and the functional core must not import rclpy')


def test_cache_key_is_stable_for_unchanged_sources():
    assert jit.sources_hash() == jit.sources_hash()
    assert jit.cache_directory().endswith('crawler-' + jit.sources_hash())
