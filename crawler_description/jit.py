"""``njit``: numba's ``njit(cache=True)`` for the kernels of every package, with a cache that cannot go stale.

numba keys a cached kernel on its own source file only: a kernel that calls kernels of other files (the fused
walking step calls the contact, reflex, gait and IK kernels) is loaded from the cache after one of those files
changed, with the old callees compiled into it. So the cache lives in a directory named after a hash of the
sources of every kernel package (``crawler-<hash>`` under ``NUMBA_CACHE_DIR``, else ``~/.cache/numba``, else the
temporary directory when neither is writable): any change of any kernel source starts a fresh cache, and
unchanged sources share one. The ROS shells (modules that import rclpy) are left out of the hash: the functional
core never imports them, so no kernel or frozen constant can come from them, and editing a node does not cost a
recompile (``python -m crawler_bringup.compile_kernels`` fills it after an install).
Directories of other source versions unused for a week are removed. ``NUMBA_DISABLE_JIT=1`` runs every kernel
as plain Python (debugging).
"""
import hashlib
import os
import re
import shutil
import tempfile
import time

import numba

KERNEL_PACKAGES = ('crawler_description', 'crawler_walking', 'crawler_odometry', 'crawler_hw_sim',
                   'crawler_msgs_py')
STALE_AFTER_S = 7 * 24 * 3600.0


def _writable(path):
    probe = path
    while probe and not os.path.exists(probe):
        probe = os.path.dirname(probe)
    return bool(probe) and os.access(probe, os.W_OK)


_RCLPY_IMPORT = re.compile(rb'^\s*(import rclpy|from rclpy)', re.MULTILINE)


def is_shell_source(source: bytes) -> bool:
    """True for a ROS shell module (it imports rclpy): no kernel can depend on it."""
    return _RCLPY_IMPORT.search(source) is not None


def sources_hash() -> str:
    """Hash of the Python sources of the kernel packages (names and contents), the ROS shells left out."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    digest = hashlib.sha1(numba.__version__.encode())
    for package in KERNEL_PACKAGES:
        folder = os.path.join(root, package)
        if not os.path.isdir(folder):
            continue
        for name in sorted(os.listdir(folder)):
            if name.endswith('.py'):
                with open(os.path.join(folder, name), 'rb') as f:
                    source = f.read()
                if not is_shell_source(source):
                    digest.update(name.encode())
                    digest.update(source)
    return digest.hexdigest()[:16]


def _remove_stale(base, keep):
    now = time.time()
    try:
        names = os.listdir(base)
    except OSError:
        return
    for name in names:
        path = os.path.join(base, name)
        try:
            if name.startswith('crawler-') and name != keep and now - os.path.getmtime(path) > STALE_AFTER_S:
                shutil.rmtree(path, ignore_errors=True)
        except OSError:
            pass


def cache_directory() -> str:
    """Where numba caches the kernels of these sources."""
    base = os.environ.get('NUMBA_CACHE_DIR')
    if not base:
        base = os.path.join(os.environ.get('XDG_CACHE_HOME') or os.path.expanduser('~/.cache'), 'numba')
        if not _writable(base):
            base = os.path.join(tempfile.gettempdir(), f'numba-cache-{os.getuid()}')
    return os.path.join(base, 'crawler-' + sources_hash())


def _ensure_cache_location():
    path = cache_directory()
    try:
        os.makedirs(path, exist_ok=True)
        os.utime(path)                       # in use: not stale
    except OSError:
        pass
    _remove_stale(os.path.dirname(path), os.path.basename(path))
    numba.config.CACHE_DIR = path


_ensure_cache_location()


def njit(fn=None, **kw):
    """``numba.njit(cache=True, **kw)``; usable bare (``@njit``) or with options (``@njit(inline='always')``)."""
    kw.setdefault('cache', True)
    if fn is None:
        return lambda f: numba.njit(**kw)(f)
    return numba.njit(**kw)(fn)
