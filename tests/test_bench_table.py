"""`make bench` (bench/run_all.py) prints the speed targets as one table: every target row is there with its
target, a 'met' column and the raw PyBullet step beside it, and results.md / results.json are written. Runs one
cheap part (the emulator overhead); the other rows must still be listed (as not run). Times are never asserted."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROW_LABELS = ('walking-layer step', 'odometry update', 'emulator overhead above the raw PyBullet step',
              'batch runner real-time factor', 'batch runner share of the raw-PyBullet ceiling',
              '`make demo` real-time factor', 'three nodes in lockstep', 'realtime graph: CPU of the three nodes',
              'realtime graph: overruns', 'full envelope sweep', 'first start, empty numba cache',
              'warm start, cached kernels')


def test_quick_table_lists_every_target_with_a_met_column(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    p = subprocess.run([sys.executable, str(ROOT / 'bench' / 'run_all.py'), '--quick', '--only', 'emulator',
                        '--no-profile', '--out-dir', str(tmp_path)], env=env, capture_output=True, text=True,
                       timeout=600, check=False)
    assert p.returncode == 0, f'run_all.py failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}'
    header = next((ln for ln in p.stdout.splitlines() if ln.startswith('row ')), '')
    for col in ('figure', 'target', 'met', 'raw PyBullet step', 'command'):
        assert col in header, f'column {col!r} missing from the table header {header!r}'
    md = (tmp_path / 'results.md').read_text()
    for label in ROW_LABELS:
        assert label in p.stdout, f'target row {label!r} missing from the printed table:\n{p.stdout}'
        assert label in md, f'target row {label!r} missing from results.md'
    res = json.loads((tmp_path / 'results.json').read_text())
    rows = {r['key']: r for r in res['rows']}
    assert len(rows) == len(ROW_LABELS), f'expected {len(ROW_LABELS)} rows in results.json, got {sorted(rows)}'
    emu = rows['emulator_overhead_us']
    assert emu['met'] in ('yes', 'NO'), f'the measured row has no met verdict: {emu}'
    assert emu['raw_step_us']['before'] > 0 and emu['raw_step_us']['after'] > 0, \
        f'no raw PyBullet step beside the measured row: {emu}'
    assert all(r['met'] == '-' for k, r in rows.items() if k != 'emulator_overhead_us'), \
        'rows of parts that did not run must not claim a verdict'
