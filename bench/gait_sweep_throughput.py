#!/usr/bin/env python3
"""Throughput of the kinematic gait simulator (crawler_walking.gait_sim): commands x sim-seconds per wall second,
one process and ``--processes`` processes, at the full sweep's step (10 ms) and the quick sweep's (20 ms); and the
wall time of the envelope sweep (crawler-gait-sim sweep) that follows from it.

The full sweep (7 leg-loss configurations x 3 velocity planes, 180 s per command) is too long for a bench run;
its wall time is extrapolated from the measured throughput over its exact command count (an upper bound:
unstable commands are dropped early), both from the wall time and from the CPU time of the one-process run
(the machine is shared: the CPU figure carries less of the others' load); target <= 8 min on 2 cores. The raw
PyBullet step of the Crawler model is measured in the same run as a load reference. ``--run-quick`` also runs
the quick sweep for real and prints its wall time.

``--partial N`` runs every k-th command of the real full sweep (all seven configurations, 180 s, unstable commands
dropped as in the sweep) in one process and extrapolates the full sweep on 2 cores from its CPU time.

Usage: bench/gait_sweep_throughput.py [--commands 400] [--sim-s 20] [--processes 2] [--json FILE] [--run-quick]
       [--partial 350]
"""
import argparse
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
from benchlib import write_json  # noqa: E402  (bench/ is sys.path[0])
from graph_modes import raw_steps  # noqa: E402

TARGET_FULL_SWEEP_MIN = 8.0


def sweep_command_seconds(quick):
    """(number of simulated commands, command x sim seconds) of crawler_walking.sweep.run_sweep."""
    from crawler_walking.sweep import grid
    axes = grid(quick)
    per_config = sum(len(a) * len(b) for a, b in axes.values())
    n_configs = 7                     # intact, L1/L2/L3 lost, each with and without COG shift
    duration = 60.0 if quick else 180.0
    n = per_config * n_configs
    return n, n * duration


def throughput(n_cmd, sim_s, dt_s, processes):
    from crawler_walking.gait_sim import simulate, simulate_parallel
    rng = np.random.default_rng(0)
    cmds = np.c_[rng.uniform(-0.08, 0.08, n_cmd), rng.uniform(-0.05, 0.05, n_cmd),
                 np.deg2rad(rng.uniform(-20, 20, n_cmd))]
    simulate(cmds[:2], duration_s=1.0, dt_s=dt_s, transient_s=0.5)       # kernels loaded / compiled
    t0, c0 = time.perf_counter(), time.process_time()
    if processes > 1:
        simulate_parallel(cmds, processes=processes, quiet=True, duration_s=sim_s, dt_s=dt_s, transient_s=5.0)
    else:
        simulate(cmds, duration_s=sim_s, dt_s=dt_s, transient_s=5.0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {'commands': n_cmd, 'sim_s': sim_s, 'dt_s': dt_s, 'processes': processes, 'wall_s': wall,
           'command_sim_s_per_wall_s': n_cmd * sim_s / wall}
    if processes == 1:
        out['command_sim_s_per_cpu_s'] = n_cmd * sim_s / cpu
    return out


def partial_sweep(n_sample):
    """CPU seconds of every k-th command of the full sweep (7 configurations, 180 s at 10 ms, drop_unstable),
    and the full sweep's CPU seconds extrapolated from it."""
    from crawler_walking.gait_sim import simulate
    from crawler_walking.sweep import CONFIGS, grid, sweep_commands
    cmds, _ = sweep_commands(grid(False))
    stride = max(1, len(cmds) * len(CONFIGS) // max(1, n_sample))
    cpu = 0.0
    sampled = 0
    for c, (lost, cog) in enumerate(CONFIGS):
        part = cmds[c % stride::stride]
        c0 = time.process_time()
        simulate(part, lost=lost, cog_shift=cog, duration_s=180.0, dt_s=0.01, drop_unstable=True)
        cpu += time.process_time() - c0
        sampled += len(part)
    return {'sampled_commands': sampled, 'cpu_s': cpu, 'full_commands': len(cmds) * len(CONFIGS),
            'extrapolated_cpu_s': cpu * len(cmds) * len(CONFIGS) / sampled}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--commands", type=int, default=400)
    ap.add_argument('--sim-s', type=float, default=20.0)
    ap.add_argument('--processes', type=int, default=2)
    ap.add_argument('--run-quick', action='store_true', help='also run the quick envelope sweep (long)')
    ap.add_argument('--partial', type=int, default=0, help='run about N commands of the real full sweep')
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    res = {'cpu_count': os.cpu_count(), 'load_avg_1min': os.getloadavg()[0], 'runs': [],
           'raw_pybullet_step_us': raw_steps()[0] * 1e6}
    for dt in (0.01, 0.02):
        for procs in sorted({1, a.processes}):
            res['runs'].append(throughput(a.commands, a.sim_s, dt, procs))
    best = {dt: max(r['command_sim_s_per_wall_s'] for r in res['runs'] if r['dt_s'] == dt) for dt in (0.01, 0.02)}
    per_cpu = {r['dt_s']: r['command_sim_s_per_cpu_s'] for r in res['runs'] if 'command_sim_s_per_cpu_s' in r}
    for quick, dt in ((False, 0.01), (True, 0.02)):
        n, cs = sweep_command_seconds(quick)
        res['quick_sweep' if quick else 'full_sweep'] = {
            'commands': n, 'command_sim_s': cs, 'dt_s': dt,
            'extrapolated_wall_s': cs / best[dt],
            'extrapolated_2_core_cpu_s': cs / (2 * per_cpu[dt])}
    if a.run_quick:
        from crawler_walking.sweep import run_sweep
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            run_sweep(d, quick=True, processes=a.processes, envelope_dir=os.path.join(d, 'env'))
            res['quick_sweep']['measured_wall_s'] = time.perf_counter() - t0
    print(f'gait simulator throughput ({a.commands} random commands x {a.sim_s:.0f} s, transient 5 s); '
          f'raw PyBullet step {res["raw_pybullet_step_us"]:.0f} us in the same run (load reference)')
    for r in res['runs']:
        print(f'  dt {r["dt_s"] * 1000:.0f} ms, {r["processes"]} process(es): {r["command_sim_s_per_wall_s"]:8.0f} '
              f'command x sim-s per wall s  ({r["wall_s"]:.1f} s wall, '
              f'{r["command_sim_s_per_wall_s"] / r["dt_s"] / 1e3:.0f} k command-steps/s)')
    for key, label in (('full_sweep', 'full envelope sweep'), ('quick_sweep', 'quick envelope sweep')):
        s = res[key]
        line = (f'  {label}: {s["commands"]} commands x {s["command_sim_s"] / s["commands"]:.0f} s at '
                f'{s["dt_s"] * 1000:.0f} ms -> {s["extrapolated_wall_s"] / 60:.1f} min wall (extrapolated, '
                f'upper bound: unstable commands stop early); from the CPU time of one process on 2 cores: '
                f'{s["extrapolated_2_core_cpu_s"] / 60:.1f} min'
                + (f' (target <= {TARGET_FULL_SWEEP_MIN:.0f} min)' if key == 'full_sweep' else ''))
        if 'measured_wall_s' in s:
            line += f'; measured {s["measured_wall_s"] / 60:.1f} min'
        print(line)
    if a.partial:
        ps = res['partial_sweep'] = partial_sweep(a.partial)
        print(f'  partial full sweep: {ps["sampled_commands"]} of {ps["full_commands"]} commands (7 configurations, '
              f'180 s, unstable dropped): {ps["cpu_s"]:.1f} CPU s -> full sweep {ps["extrapolated_cpu_s"] / 60:.1f} '
              f'CPU min = {ps["extrapolated_cpu_s"] / 120:.1f} min on 2 cores (target <= {TARGET_FULL_SWEEP_MIN:.0f} '
              f'min; without the margin studies)')
    print(f'  load average (1 min) {res["load_avg_1min"]:.2f}, {res["cpu_count"]} cores')
    write_json(a.json, res)
    return 0


if __name__ == '__main__':
    sys.exit(main())
