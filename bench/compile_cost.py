#!/usr/bin/env python3
"""Compile cost of the numba kernels, per process: a fresh process with an empty numba cache (first start after an
install or a kernel change) and one with the cache that first process left (every later start).

Each probe process (this script with ``--probe``) imports the stack, builds an Emulator, and then times the first
call of each group of kernels: the walking layer (WalkingController: gait, reflexes, contact detection, one IK of
crawler_description.fast), the odometry (LegOdometry) and the gait simulator of the sweeps (gait_sim.simulate).
The first call compiles (empty cache) or loads the cached machine code (warm cache). The cache location is
``NUMBA_CACHE_DIR`` pointed at a temporary directory, so the checkout's own cache is neither used nor changed.

Usage: bench/compile_cost.py [--json FILE]
"""
import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)
from benchlib import fresh_process_runs, load_row, print_table, walking_controller_without_timeout, write_json  # noqa: E402  (bench/ on sys.path)

GROUPS = ('import', 'emulator', 'walking', 'odometry', 'gait_sim')


def probe():
    """Run in the fresh process: seconds per stage, printed as one JSON line."""
    t = {}
    t0 = time.perf_counter()
    import numpy as np

    from crawler_hw_sim.emulator import Emulator
    from crawler_odometry.estimator import compile_kernels as compile_odometry
    from crawler_walking.gait_sim import simulate
    t['import'] = time.perf_counter() - t0
    a = time.perf_counter()
    emu = Emulator(terrain={'type': 'flat'})
    sample = emu.reset()
    t['emulator'] = time.perf_counter() - a
    a = time.perf_counter()
    wc = walking_controller_without_timeout()
    wc.reset(sample)
    wc.set_command(0.04, 0.0, 0.0)
    wc.step(sample)
    t['walking'] = time.perf_counter() - a
    a = time.perf_counter()
    compile_odometry()          # a throwaway estimator's first samples: every odometry kernel (stage 1 from the 2nd)
    t['odometry'] = time.perf_counter() - a
    a = time.perf_counter()
    simulate(np.array([[0.04, 0.0, 0.0]]), duration_s=0.2, dt_s=0.01, transient_s=0.0)
    t['gait_sim'] = time.perf_counter() - a
    emu.close()
    t['total'] = time.perf_counter() - t0
    t['cpu_s'] = time.process_time()        # CPU of this process so far, interpreter start included
    print(json.dumps(t))


def compile_cost():
    """{'cold': stage seconds, 'warm': stage seconds, 'compile_s': cold - warm of the kernel stages}; each also
    has 'process_wall' (interpreter start to exit)."""
    runs = fresh_process_runs([sys.executable, os.path.abspath(__file__), '--probe'], ('cold', 'warm'))
    res = {}
    for label, wall, stdout in runs:
        res[label] = json.loads(stdout.strip().splitlines()[-1])
        res[label]['process_wall'] = wall
    cold, warm = res['cold'], res['warm']
    kernels = ('walking', 'odometry', 'gait_sim')
    return {'cold': cold, 'warm': warm, 'compile_s': {k: cold[k] - warm[k] for k in kernels},
            'cold_to_first_step_s': cold['total'], 'warm_to_first_step_s': warm['total']}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--probe', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    if a.probe:
        probe()
        return 0
    r = compile_cost()
    rows = [(f'{g}', f'{r["cold"][g]:6.2f} s cold   {r["warm"][g]:6.2f} s warm') for g in GROUPS]
    rows += [('total in the process', f'{r["cold"]["total"]:6.2f} s cold   {r["warm"]["total"]:6.2f} s warm'),
             ('CPU time of the process to the last first call',
              f'{r["cold"]["cpu_s"]:6.2f} s cold   {r["warm"]["cpu_s"]:6.2f} s warm'),
             ('process wall (interpreter start to exit)',
              f'{r["cold"]["process_wall"]:6.2f} s cold   {r["warm"]["process_wall"]:6.2f} s warm'),
             load_row()]
    print_table('numba compile cost per process (first call of each kernel group)', rows)
    write_json(a.json, r)
    return 0


if __name__ == '__main__':
    sys.exit(main())
