"""Shared output helpers of the bench scripts: an aligned figure table on stdout, tables in plain text and
Markdown, and the optional JSON file (strict JSON: NaN becomes null)."""
import json

from crawler_odometry.metrics import json_safe  # noqa: F401  (the one converter; re-exported for bench scripts)


def print_table(title, rows):
    """rows: (label, value text) pairs, printed under the title with the labels aligned."""
    w = max(len(r[0]) for r in rows)
    print(title)
    for k, v in rows:
        print(f'  {k:<{w}}  {v}')


def load_row():
    """The (label, value) row of the machine's load, printed by every bench table (figures carry the load)."""
    import os
    return 'load average (1 min), cores', f'{os.getloadavg()[0]:.2f}, {os.cpu_count()}'


def text_table(header, rows):
    """Columns aligned with two spaces between them, a dashed line under the header."""
    cells = [list(map(str, header))] + [list(map(str, r)) for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: '  '.join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip()
    return '\n'.join([line(cells[0]), '  '.join('-' * x for x in w)] + [line(r) for r in cells[1:]])


def markdown_table(header, rows):
    esc = lambda c: str(c).replace('|', '\\|')
    out = ['| ' + ' | '.join(map(esc, header)) + ' |', '|' + ' --- |' * len(header)]
    return '\n'.join(out + ['| ' + ' | '.join(map(esc, r)) + ' |' for r in rows])


def write_json(path, res):
    """Write the figures to ``path`` when one was given (``--json FILE``)."""
    if path:
        with open(path, 'w') as fh:
            json.dump(json_safe(res), fh, indent=2)


def fresh_process_runs(argv, runs=('cold (empty numba cache)', 'warm (cache filled)'), timeout_s=1800):
    """Run ``argv`` as fresh processes sharing one new, empty numba cache (NUMBA_CACHE_DIR = a temporary
    directory): the first run compiles every kernel it calls, the next ones load them. Returns
    [(label, wall seconds, stdout)]; the interpreter start and the imports are in every run."""
    import os
    import subprocess
    import tempfile
    import time
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    with tempfile.TemporaryDirectory(prefix='bench_numba_') as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=root + os.pathsep + os.environ.get('PYTHONPATH', ''))
        for label in runs:
            t0 = time.perf_counter()
            p = subprocess.run(argv, env=env, check=True, capture_output=True, text=True, timeout=timeout_s)
            out.append((label, time.perf_counter() - t0, p.stdout))
    return out


def compile_cost(code, runs=(('cold (empty numba cache)', True), ('warm (cache filled)', False))):
    """Wall seconds of a fresh interpreter running ``code``, first with an empty numba cache, then with that
    cache filled (``fresh_process_runs``). Returns [(label, seconds)]."""
    import sys
    return [(label, sec) for label, sec, _ in fresh_process_runs([sys.executable, '-c', code],
                                                                 tuple(r[0] for r in runs))]


def walking_controller_without_timeout(overrides=None):
    """A WalkingController with the package parameters and no command timeout: a bench sets its command once and
    holds it. ``overrides``: walking.yaml-shaped values that win."""
    from crawler_msgs_py.params import deep_update
    from crawler_walking.controller import WalkingController, load_walking_params
    walking_params = load_walking_params()
    walking_params.setdefault('commands', {})['timeout_s'] = 0.0
    deep_update(walking_params, overrides or {})
    return WalkingController(params=walking_params)
