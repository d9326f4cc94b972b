#!/usr/bin/env python3
"""Where the time goes: cProfile of the walking step, the odometry update, the emulator step, the batch runner's
loop, the demo's in-process graph and the gait simulator of the sweep, top entries by own time.

Each profiled call includes building its objects; the YAML parsing of the parameter files is left out of the
listing. cProfile adds a fixed cost to every Python call, so the shares of many small Python calls are inflated against
compiled code (a numba kernel is one call, its inside invisible); read the entries as "which Python-level work is
left", not as exact shares. Used by run_all.py for the rows that miss their target.

Usage: bench/profile_rows.py [--only walking,odometry,...] [--steps 2000] [--top 12]
"""
import argparse
import cProfile
import io
import os
import pstats
import re
import site
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
for p in (ROOT, HERE):
    if p not in sys.path:
        sys.path.insert(0, p)

_PREFIXES = sorted({ROOT + os.sep, *(s + os.sep for s in site.getsitepackages())}, key=len, reverse=True)


def profile_call(fn, top=12):
    """(fn's result, the top ``top`` entries by own time as text, total profiled seconds)."""
    pr = cProfile.Profile()
    pr.enable()
    try:
        out = fn()
    finally:
        pr.disable()
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf)
    # set-up left out: the parameter files' YAML parsing (each part builds its objects inside the profiled call)
    st.sort_stats('tottime').print_stats(r'^(?!.*yaml)', top)
    text = buf.getvalue()
    for pre in _PREFIXES:
        text = text.replace(pre, '')
    lines = text.splitlines()
    # keep the column header and the entries, drop pstats' preamble
    start = next((i for i, ln in enumerate(lines) if ln.strip().startswith('ncalls')), 0)
    total = re.search(r'in ([0-9.]+) seconds', text)
    return out, '\n'.join(ln.rstrip() for ln in lines[start:] if ln.strip()), float(total.group(1)) if total else 0.0


def walking(samples):
    from walking_step import replay
    return lambda: replay(samples)


def odometry(samples):
    from odometry_step import _time_core

    from crawler_odometry.estimator import LegOdometry
    return lambda: _time_core(samples, LegOdometry)


def emulator(steps):
    from crawler_hw_sim.emulator import Emulator

    def run():
        with Emulator() as emu:
            emu.reset()
            for _ in range(steps):
                emu.step()
    return run


def batch(sim_s):
    """The batch runner as users call it, odometry evaluated in this process after the loop."""
    from crawler_bringup.batch import load_scenario, run_scenario

    def run():
        with tempfile.TemporaryDirectory() as d:
            return run_scenario(load_scenario('flat_forward'), d, overrides={'duration_s': sim_s}, progress=False,
                                plots=False, save_log=False, odometry_mode='inline')
    return run


def in_process_graph(sim_s):
    """The demo's graph: hw_sim (lockstep), walking_layer, leg_odometry in one process and executor."""
    from graph_modes import graph_in_process
    return lambda: graph_in_process(sim_s)


def sweep(n_commands, sim_s):
    import numpy as np

    from crawler_walking.gait_sim import simulate
    rng = np.random.default_rng(0)
    cmds = np.c_[rng.uniform(-0.08, 0.08, n_commands), rng.uniform(-0.05, 0.05, n_commands),
                 np.deg2rad(rng.uniform(-20, 20, n_commands))]
    return lambda: simulate(cmds, duration_s=sim_s, dt_s=0.01, transient_s=5.0, drop_unstable=True)


def targets(steps, samples):
    """name -> (description, zero-argument callable) for every profile this module knows."""
    sim_s = steps / 1000.0
    return {
        'walking': (f'WalkingController.step, {len(samples)} recorded samples', lambda: walking(samples)),
        'odometry': (f'LegOdometry.update, {len(samples)} recorded samples', lambda: odometry(samples)),
        'emulator': (f'Emulator.step, {steps} steps after reset (its settling steps included)',
                     lambda: emulator(steps)),
        'batch': (f'run_scenario flat_forward, {sim_s:g} sim s, odometry inline', lambda: batch(sim_s)),
        'graph': (f'in-process graph (the demo), lockstep, {sim_s:g} sim s', lambda: in_process_graph(sim_s)),
        'sweep': ('gait_sim.simulate, 200 commands x 20 s at 10 ms', lambda: sweep(200, 20.0)),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--only', default='walking,odometry,emulator,batch,graph,sweep')
    ap.add_argument('--steps', type=int, default=2000)
    ap.add_argument('--top', type=int, default=12)
    a = ap.parse_args(argv)
    from walking_step import record
    samples, _ = record(a.steps / 1000.0)
    t = targets(a.steps, samples)
    for name in a.only.split(','):
        label, make = t[name]
        fn = make()
        fn()                           # compile / load caches, first-call costs out of the profile
        _, text, total = profile_call(fn, a.top)
        print(f'== {name}: {label} ({total:.2f} s profiled)\n{text}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
