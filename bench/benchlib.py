"""Shared output helpers of the bench scripts: an aligned figure table on stdout, and the optional JSON file."""
import json


def print_table(title, rows):
    """rows: (label, value text) pairs, printed under the title with the labels aligned."""
    w = max(len(r[0]) for r in rows)
    print(title)
    for k, v in rows:
        print(f'  {k:<{w}}  {v}')


def write_json(path, res):
    """Write the figures to ``path`` when one was given (``--json FILE``)."""
    if path:
        with open(path, 'w') as fh:
            json.dump(res, fh, indent=2)


def compile_cost(code, runs=(('cold (empty numba cache)', True), ('warm (cache filled)', False))):
    """Wall seconds of a fresh interpreter running ``code`` (after the imports), first with an empty numba cache
    (NUMBA_CACHE_DIR = a new temporary directory: every kernel compiles), then again with that cache filled.
    Returns [(label, seconds)]; the import and interpreter start are in both."""
    import os
    import subprocess
    import sys
    import tempfile
    import time
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=root + os.pathsep + os.environ.get('PYTHONPATH', ''))
        for label, _ in runs:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, '-c', code], env=env, check=True, capture_output=True)
            out.append((label, time.perf_counter() - t0))
    return out
