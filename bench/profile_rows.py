#!/usr/bin/env python3
"""Where the time goes: cProfile of the walking step, the odometry update, the emulator step, the batch runner's
loop, the demo's in-process graph and the gait simulator of the sweep, top entries by own time.

Each profiled call includes building its objects; the YAML parsing of the parameter files is left out of the
listing. cProfile adds a fixed cost to every Python call, so the shares of many small Python calls are inflated against
compiled code (a numba kernel is one call, its inside invisible); read the entries as "which Python-level work is
left", not as exact shares. Used by run_all.py for the rows that miss their target.

``--stages``: the parts of the walking step inside its one compiled call (``walking_stages``), which cProfile
cannot see.

Usage: bench/profile_rows.py [--only walking,odometry,...] [--steps 2000] [--top 12] [--stages]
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


def walking_stages(samples, every=10, repeat=5):
    """Median us per part of ``WalkingController.step`` over the recorded samples: the Python around the fused
    kernel, entering the kernel (argument unboxing, timed with a kernel that takes the same arguments and does
    nothing) and each stage's compiled work. The stage figures come from re-running ``walking_step`` from each
    stage on copies of the state of every ``every``-th step (``repeat`` times, best of); a stage's figure is the
    difference between starting before it and after it. Returns [(part, us)]."""
    import statistics
    import time

    import numpy as np

    from benchlib import walking_controller_without_timeout
    from crawler_description.jit import njit
    from crawler_walking import step_kernel as SK

    @njit(cache=False)
    def entry_only(*args):
        return 0

    def copies(args):
        return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)

    kernel = SK.walking_step
    kernel_s, captured = [], []
    pc = time.perf_counter

    def timed(*args):
        if len(kernel_s) % every == 0 and args[0] == SK.SENSE:
            captured.append(copies(args))        # the state before this step
        a = pc()
        r = kernel(*args)
        kernel_s.append(pc() - a)
        return r

    wc = walking_controller_without_timeout()
    wc.reset(samples[0])
    wc.set_command(0.04, 0.0, 0.0)
    step_s = []
    SK.walking_step = timed
    try:
        for s in samples:
            a = pc()
            wc.step(s)
            step_s.append(pc() - a)
    finally:
        SK.walking_step = kernel
    entry_only(*captured[0])

    def best_median(stage):
        runs = []
        for _ in range(repeat):
            ts = []
            for args in captured:
                c = copies(args)
                fn, c = (entry_only, c) if stage is None else (kernel, (stage,) + c[1:])
                a = pc()
                fn(*c)
                ts.append(pc() - a)
            runs.append(statistics.median(ts))
        return min(runs) * 1e6

    t = {st: best_median(st) for st in (None, SK.SENSE, SK.REFLEXES, SK.COORDINATION, SK.COMMAND)}
    step_us, kernel_us = statistics.median(step_s) * 1e6, statistics.median(kernel_s) * 1e6
    return [('whole step (WalkingController.step)', step_us),
            ('Python around the kernel (clock, timeout, inputs, JointCommand)', step_us - kernel_us),
            ('walking_step call', kernel_us),
            ('  entering it (unboxing about 60 array arguments)', t[None]),
            ('  failure detection', t[SK.SENSE] - t[SK.REFLEXES]),
            ('  contacts + reflexes', t[SK.REFLEXES] - t[SK.COORDINATION]),
            ('  coordination + leg history', t[SK.COORDINATION] - t[SK.COMMAND]),
            ('  one IK + command', t[SK.COMMAND] - t[None])]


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
    ap.add_argument('--stages', action='store_true', help='also time the parts of the fused walking step')
    a = ap.parse_args(argv)
    from walking_step import record
    samples, _ = record(a.steps / 1000.0)
    t = targets(a.steps, samples)
    if a.stages:
        walking_stages(samples)              # compile / load caches
        print(f'== walking stages: WalkingController.step, {len(samples)} recorded samples, median us')
        for part, us in walking_stages(samples):
            print(f'  {part:<66} {us:6.1f}')
        print()
    for name in a.only.split(','):
        label, make = t[name]
        fn = make()
        fn()                           # compile / load caches, first-call costs out of the profile
        _, text, total = profile_call(fn, a.top)
        print(f'== {name}: {label} ({total:.2f} s profiled)\n{text}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
