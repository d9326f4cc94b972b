#!/usr/bin/env python3
"""Wall time of the full envelope sweep (`make sweep`, crawler-gait-sim sweep: 7 leg configurations x 3 velocity
planes, 180 s per command at 10 ms, then 8 stability-margin studies) estimated from a measured fraction of it.

How: every ``stride``-th value of each grid axis (centred, so the zero command stays in) gives about 1/stride^2
of each plane's commands spread over the whole plane, so the mix of stable commands (simulated the full 180 s)
and unstable ones (dropped at the first check after the transient) is that of the full grid. Each leg
configuration runs this subset through the sweep's own ``run_config`` (same duration, step, worker processes,
dropping of unstable commands); its wall time is scaled by the full / subset command count. The margin studies
all have the same size: ``margin_studies`` of the 8 run in full and are scaled by 8 / that number. Not included:
maps, plots and files (seconds). The kernels are compiled or loaded before the clock starts (the compile row
states that cost). Fixed costs per call (worker pool start) are scaled with the commands, so the estimate
leans high for small fractions.

Usage: bench/sweep_estimate.py [--stride 4] [--margin-studies 2] [--processes 2] [--json FILE]
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
for p in (ROOT, HERE):
    if p not in sys.path:
        sys.path.insert(0, p)
from benchlib import load_row, print_table, write_json  # noqa: E402  (bench/ on sys.path)

# as crawler_walking.sweep.run_sweep (full sweep)
CONFIGS = ((), False), (('L1',), False), (('L2',), False), (('L3',), False), \
    (('L1',), True), (('L2',), True), (('L3',), True)
MARGIN_STUDIES = (('forward', (), False), ('rearward', (), False)) + tuple(
    (leg + ('_cog' if cog else ''), (leg,), cog) for leg in ('L1', 'L2', 'L3') for cog in (False, True))
FULL_DURATION_S, FULL_DT_S = 180.0, 0.01
FULL_MARGIN_SPEEDS = np.round(np.arange(0.005, 0.0951, 0.005), 4)


def centred_subset(values, stride):
    return values[(len(values) // 2) % stride::stride]


def estimate_full_sweep(stride=4, margin_studies=2, processes=2):
    from crawler_walking.coordination import CoordinationParams
    from crawler_walking.envelope import config_name
    from crawler_walking.gait_sim import simulate
    from crawler_walking.sweep import grid, margin_study, run_config
    params = CoordinationParams()
    axes = grid(False)
    sub = {p: (centred_subset(a, stride), centred_subset(b, stride)) for p, (a, b) in axes.items()}
    n_full = sum(len(a) * len(b) for a, b in axes.values())
    n_sub = sum(len(a) * len(b) for a, b in sub.values())
    # compile / load every kernel the sweep calls before the clock starts (worker processes are forked)
    simulate(np.array([[0.04, 0.0, 0.0]]), duration_s=0.2, dt_s=FULL_DT_S, transient_s=0.0, drop_unstable=True)
    simulate(np.array([[0.04, 0.0, 0.0]]), duration_s=0.2, dt_s=FULL_DT_S, transient_s=0.0, margin=True)
    configs = {}
    for lost, cog in CONFIGS:
        name = config_name(lost) + ('_cog' if cog else '')
        t0 = time.perf_counter()
        maps, _ = run_config(lost, cog, sub, params, FULL_DURATION_S, FULL_DT_S, processes, name)
        wall = time.perf_counter() - t0
        configs[name] = {'wall_s': wall, 'commands': n_sub, 'scaled_wall_s': wall * n_full / n_sub,
                         'stable_fraction': float(np.mean(np.concatenate([m.ravel() for m in maps.values()])))}
    margins = {}
    for name, lost, cog in MARGIN_STUDIES[:max(1, margin_studies)]:
        waves = 'rearward' if name == 'rearward' else 'forward'
        t0 = time.perf_counter()
        margin_study(params, FULL_MARGIN_SPEEDS, FULL_DURATION_S, FULL_DT_S, lost, cog, waves)
        margins[name] = time.perf_counter() - t0
    margin_wall = float(np.mean(list(margins.values()))) * len(MARGIN_STUDIES)
    config_wall = sum(c['scaled_wall_s'] for c in configs.values())
    measured = sum(c['wall_s'] for c in configs.values()) + sum(margins.values())
    return {'stride': stride, 'processes': processes, 'commands_full': n_full * len(CONFIGS),
            'commands_run': n_sub * len(CONFIGS), 'fraction': n_sub / n_full, 'configs': configs,
            'margin_studies_run_s': margins, 'margins_scaled_wall_s': margin_wall,
            'configs_scaled_wall_s': config_wall, 'estimated_wall_s': config_wall + margin_wall,
            'measured_wall_s': measured,
            'how': f'every {stride}th grid value per axis ({n_sub} of {n_full} commands per configuration, '
                   f'all 7 configurations, {processes} processes) scaled by {n_full / n_sub:.1f}; '
                   f'{len(margins)} of {len(MARGIN_STUDIES)} margin studies scaled by '
                   f'{len(MARGIN_STUDIES) / len(margins):.1f}'}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--stride', type=int, default=4)
    ap.add_argument('--margin-studies', type=int, default=2)
    ap.add_argument('--processes', type=int, default=2)
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    r = estimate_full_sweep(a.stride, a.margin_studies, a.processes)
    rows = [(n, (f'{c["wall_s"]:6.1f} s for {c["commands"]} commands -> {c["scaled_wall_s"] / 60:5.1f} min '
                 f'(stable {c["stable_fraction"] * 100:.0f} %)')) for n, c in r['configs'].items()]
    n_margin = len(r['margin_studies_run_s'])
    rows += [('margin studies', f'{r["margins_scaled_wall_s"] / 60:.1f} min (from {n_margin} measured)'),
             ('full sweep, estimated', f'{r["estimated_wall_s"] / 60:.1f} min ({r["how"]})'),
             ('measured wall of this estimate', f'{r["measured_wall_s"]:.0f} s'),
             load_row()]
    print_table('full envelope sweep wall time, estimated from a fraction', rows)
    write_json(a.json, r)
    return 0


if __name__ == '__main__':
    sys.exit(main())
