"""``njit``: numba's ``njit(cache=True)`` for the kernels of every package, with a writable cache location.

numba caches compiled kernels in ``__pycache__`` beside each source file, falling back to the user-wide
``~/.cache/numba`` when that is not writable (a system-wide install). When neither is writable (read-only home,
containers), ``NUMBA_CACHE_DIR`` is pointed at the temporary directory, so a cold start compiles once per machine
boot instead of once per process. ``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python (debugging).
"""
import os
import tempfile

import numba


def _writable(path):
    probe = path
    while probe and not os.path.exists(probe):
        probe = os.path.dirname(probe)
    return bool(probe) and os.access(probe, os.W_OK)


def _ensure_cache_location():
    if os.environ.get('NUMBA_CACHE_DIR'):
        return
    here = os.path.dirname(os.path.abspath(__file__))
    user = os.path.join(os.environ.get('XDG_CACHE_HOME') or os.path.expanduser('~/.cache'), 'numba')
    if not (_writable(here) or _writable(user)):
        numba.config.CACHE_DIR = os.path.join(tempfile.gettempdir(), f'numba-cache-{os.getuid()}')


_ensure_cache_location()


def njit(fn=None, **kw):
    """``numba.njit(cache=True, **kw)``; usable bare (``@njit``) or with options (``@njit(inline='always')``)."""
    kw.setdefault('cache', True)
    if fn is None:
        return lambda f: numba.njit(**kw)(f)
    return numba.njit(**kw)(fn)
