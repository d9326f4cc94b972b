#!/usr/bin/env python3
"""`make bench`: the speed targets of the stack as ONE table, each figure beside its target and beside the raw
PyBullet step (``pybullet.stepSimulation`` of the Crawler model) measured in this process right before and right
after the figure, so that a figure from a loaded machine can be read against the machine's speed at that moment.

    .venv/bin/python bench/run_all.py [--quick] [--only walking,odometry,...] [--out-dir bench] [--no-profile]

``--quick``: every part briefly (the table in about 3 minutes on a quiet 2-core machine); default: the full
measurement (about 10 minutes). Writes ``results.md`` (the table, what each row measured, the profiles) and
``results.json`` (every figure of every part) into ``--out-dir``. For the rows that miss their target a cProfile
of the matching code path is added (bench/profile_rows.py). Each part reuses the bench script named in its row;
this runner only chooses the sizes, takes the raw PyBullet step around it and compares with the targets.
Speed is measured here, never asserted in tests.
"""
import argparse
import contextlib
import datetime
import io
import json
import math
import os
import platform
import statistics
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for _p in (str(ROOT), str(HERE)):
    if _p not in sys.path:
        sys.path.insert(0, _p)
from benchlib import json_safe, markdown_table, text_table  # noqa: E402  (bench/ on sys.path)


@dataclass(frozen=True)
class Row:
    key: str
    part: str
    label: str
    op: str            # '<=', '<', '>=', or 'stated' (met when measured)
    target: float
    unit: str
    fmt: str = '.1f'

    def target_text(self):
        return 'stated' if self.op == 'stated' else f'{self.op} {self.target:g} {self.unit}'.strip()

    def met(self, value):
        if value is None or not math.isfinite(value):
            return None
        return {'<=': value <= self.target, '<': value < self.target, '>=': value >= self.target,
                'stated': True}[self.op]


ROWS = (
    Row('walking_step_us', 'walking', 'walking-layer step, median', '<=', 30, 'us', '.0f'),
    Row('odometry_update_us', 'odometry', 'odometry update, median', '<=', 20, 'us', '.0f'),
    Row('emulator_overhead_us', 'emulator', 'emulator overhead above the raw PyBullet step', '<=', 30, 'us', '.0f'),
    Row('batch_rtf', 'batch', 'batch runner real-time factor', '>=', 3, 'x', '.2f'),
    Row('batch_ceiling_pct', 'batch', 'batch runner share of the raw-PyBullet ceiling', '>=', 75, '%', '.0f'),
    Row('demo_rtf', 'demo', '`make demo` real-time factor', '>=', 1, 'x', '.2f'),
    Row('lockstep_rtf', 'lockstep', 'three nodes in lockstep, real-time factor', '>=', 1.2, 'x', '.2f'),
    Row('realtime_cpu_cores', 'realtime', 'realtime graph: CPU of the three nodes', '<=', 1.2, 'cores', '.2f'),
    Row('realtime_overrun_pct', 'realtime', 'realtime graph: overruns', '<', 0.3, '%', '.2f'),
    Row('sweep_min', 'sweep', 'full envelope sweep on 2 cores (estimated)', '<=', 8, 'min', '.1f'),
    Row('compile_cold_s', 'compile', 'first start, empty numba cache (per process)', 'stated', 0, 's', '.1f'),
    Row('compile_warm_s', 'compile', 'warm start, cached kernels (per process)', 'stated', 0, 's', '.1f'),
)
PARTS = ('walking', 'odometry', 'emulator', 'batch', 'sweep', 'compile', 'demo', 'lockstep', 'realtime')
SCRIPTS = {'walking': 'bench/walking_step.py', 'odometry': 'bench/odometry_step.py',
           'emulator': 'bench/graph_modes.py --skip-graph', 'batch': 'bench/graph_modes.py --skip-graph',
           'demo': 'bench/demo_rate.py', 'lockstep': 'bench/graph_modes.py',
           'realtime': 'bench/graph_realtime.py', 'sweep': 'bench/sweep_estimate.py',
           'compile': 'bench/compile_cost.py'}
# part -> profile of bench/profile_rows.py that shows where its time goes
PROFILES = {'walking': 'walking', 'odometry': 'odometry', 'emulator': 'emulator', 'batch': 'batch',
            'demo': 'graph', 'lockstep': 'graph', 'realtime': 'graph', 'sweep': 'sweep'}

SIZES = {
    'quick': {'record_s': 1.5, 'repeat': 2, 'raw_n': 1000, 'emu_n': 2000, 'batch_sim_s': 2.0, 'demo_s': 5.0,
              'lockstep_s': 8.0, 'realtime_s': 10.0, 'warmup_s': 3.0, 'sweep_stride': 8, 'margin_studies': 1,
              'profile_steps': 1000},
    'full': {'record_s': 4.0, 'repeat': 3, 'raw_n': 2000, 'emu_n': 5000, 'batch_sim_s': 6.0, 'demo_s': 0.0,
             'lockstep_s': 20.0, 'realtime_s': 60.0, 'warmup_s': 5.0, 'sweep_stride': 4, 'margin_studies': 2,
             'profile_steps': 3000},
}


def raw_step_us(n):
    """Raw PyBullet step [us] of the Crawler model in this process (best of interleaved blocks)."""
    from graph_modes import raw_steps
    raw_s, _ = raw_steps(n, rounds=4)
    return raw_s * 1e6


_RECORDED = {}


def recorded_walk(seconds):
    """joint_states samples of the emulator walking 40 mm/s (recorded once per run, shared by two parts)."""
    if seconds not in _RECORDED:
        from walking_step import record
        _RECORDED[seconds] = record(seconds)
    return _RECORDED[seconds]


# ------------------------------------------------------------------ parts: each returns (row figures, details)
def part_walking(z):
    import numpy as np
    from walking_step import replay
    samples, emu_s = recorded_walk(z['record_s'])
    runs = [replay(samples) for _ in range(z['repeat'])]
    best = min(runs, key=lambda r: float(np.median(r[0])))
    med = float(np.median(best[0]))
    return {'walking_step_us': med}, {
        'samples': len(samples), 'repeat': z['repeat'], 'median_us': med, 'mean_us': float(np.mean(best[0])),
        'p99_us': float(np.percentile(best[0], 99)), 'cpu_us_per_step': min(c for _, c in runs),
        'emulator_step_us_while_recording': emu_s * 1e6}


def part_odometry(z):
    import numpy as np
    from odometry_step import _time_core

    from crawler_odometry.estimator import LegOdometry
    samples, _ = recorded_walk(z['record_s'])
    runs = [_time_core(samples, LegOdometry) for _ in range(z['repeat'])]
    best = min(runs, key=lambda r: float(np.median(r)))
    med = float(np.median(best))
    return {'odometry_update_us': med}, {
        'samples': len(samples), 'input': 'emulator recording, walking 40 mm/s', 'median_us': med,
        'mean_us': float(np.mean(best)), 'p99_us': float(np.percentile(best, 99))}


def part_emulator(z):
    from graph_modes import raw_steps
    # CPU time of this thread: the difference of two wall-clock figures drowns in the load of other jobs
    raw_s, emu_s = raw_steps(z['emu_n'], rounds=10, clock=time.thread_time)
    raw_w, emu_w = raw_steps(z['emu_n'] // 2, rounds=5)
    return {'emulator_overhead_us': (emu_s - raw_s) * 1e6, 'emulator_overhead_us_per_raw': emu_s / raw_s - 1.0,
            'emulator_overhead_us_note': 'thread CPU time'}, {
        'raw_pybullet_step_cpu_us': raw_s * 1e6, 'emulator_step_cpu_us': emu_s * 1e6, 'steps': z['emu_n'],
        'ratio': emu_s / raw_s, 'wall': {'raw_pybullet_step_us': raw_w * 1e6, 'emulator_step_us': emu_w * 1e6,
                                         'overhead_us': (emu_w - raw_w) * 1e6}}


def part_batch(z, raw_before_us):
    """run_scenario's loop real-time factor (the scenario's steps, wall clock) against the ceiling 1 ms / raw step,
    the raw step (wall clock, as the factor) the mean of the one right before and the one right after the runs;
    then the same run profiled (bench/batch_profile.py: thread CPU per part, load-insensitive), whose in-loop
    physics share is the CPU-time form of the same ratio."""
    from batch_profile import LOOP_PARTS, profile
    from graph_modes import batch_runner
    batch_runner(0.05)       # kernels loaded from the numba cache first (a per-process cost: the compile rows)
    r = batch_runner(z['batch_sim_s'])
    raw_after_us = raw_step_us(z['raw_n'])
    ceiling = 1e3 / statistics.mean((raw_before_us, raw_after_us))
    prof = profile(z['batch_sim_s'], 'inline')
    parts = prof['parts_cpu_us_per_step']
    loop_cpu = sum(parts.get(k, 0.0) for k in LOOP_PARTS)
    return {'batch_rtf': r['loop_rtf'], 'batch_ceiling_pct': 100.0 * r['loop_rtf'] / ceiling}, {
        **r, 'figure': "run_scenario's real_time_factor (the scenario's steps), odometry in a second process",
        'ceiling_rtf': ceiling, 'raw_step_us': {'before': raw_before_us, 'after': raw_after_us},
        'profile': prof, 'loop_cpu_us_per_step': loop_cpu,
        'physics_share_of_loop_cpu_pct': 100.0 * parts.get('physics', 0.0) / loop_cpu if loop_cpu else None}


def part_demo(z):
    from demo_rate import demo_rate
    r = demo_rate(z['demo_s'])
    return {'demo_rtf': r['rtf']}, r


def part_lockstep(z):
    from graph_modes import graph_processes
    r = graph_processes('lockstep', z['lockstep_s'], warmup=z['warmup_s'])
    return {'lockstep_rtf': r['rtf']}, r


def part_realtime(z):
    from graph_realtime import measure_realtime
    r = measure_realtime(z['realtime_s'], z['warmup_s'])
    cpu = [c for c in r['cpu_pct'].values() if c is not None]
    return {'realtime_cpu_cores': sum(cpu) / 100.0 if cpu else float('nan'),
            'realtime_overrun_pct': r['overrun_pct']}, r


def part_sweep(z):
    from sweep_estimate import estimate_full_sweep
    with contextlib.redirect_stderr(io.StringIO()):        # the sweep's progress lines
        r = estimate_full_sweep(z['sweep_stride'], z['margin_studies'], processes=2)
    return {'sweep_min': r['estimated_wall_s'] / 60.0}, r


def part_compile(z):
    from compile_cost import compile_cost
    r = compile_cost()
    return {'compile_cold_s': r['cold_to_first_step_s'], 'compile_warm_s': r['warm_to_first_step_s'],
            'compile_cold_s_note': f'CPU {r["cold"]["cpu_s"]:.1f} s',
            'compile_warm_s_note': f'CPU {r["warm"]["cpu_s"]:.1f} s'}, r


def run_part(name, z):
    fn = globals()[f'part_{name}']
    before = raw_step_us(z['raw_n'])
    t0 = time.perf_counter()
    err = None
    try:
        figures, details = fn(z, before) if name == 'batch' else fn(z)
    except Exception as e:  # noqa: BLE001 - one broken part must not hide the others' rows
        figures, details, err = {}, {}, f'{type(e).__name__}: {e}'
        traceback.print_exc()
    wall = time.perf_counter() - t0
    after = raw_step_us(z['raw_n'])
    return {'figures': figures, 'details': details, 'error': err, 'wall_s': wall,
            'raw_step_us': {'before': before, 'after': after}, 'load_avg_1min': os.getloadavg()[0]}


def row_cells(row, res, quick):
    cmd = f'bench/run_all.py{" --quick" if quick else ""} --only {row.part}'
    if res is None:
        return [row.label, 'not run', row.target_text(), '-', '-', cmd]
    v = res['figures'].get(row.key)
    raw = res['raw_step_us']
    raw_text = f'{raw["before"]:.0f} / {raw["after"]:.0f} us'
    if v is None:
        return [row.label, f'error: {res["error"]}'[:80], row.target_text(), '-', raw_text, cmd]
    met = row.met(v)
    fig = f'{v:{row.fmt}} {row.unit}'
    if row.unit == 'us':                # the same figure in raw steps: comparable across machine loads
        per_raw = res['figures'].get(row.key + '_per_raw', v / statistics.mean(raw.values()))
        fig += f' ({per_raw:.2f} raw steps)'
    if row.unit == 'x' and row.key != 'batch_rtf':   # a real-time factor against the raw-step ceiling
        fig += f' ({v * statistics.mean(raw.values()) / 10:.0f} % of the raw-step ceiling)'
    if res['figures'].get(row.key + '_note'):
        fig += f' ({res["figures"][row.key + "_note"]})'
    return [row.label, fig, row.target_text(), {True: 'yes', False: 'NO', None: '-'}[met], raw_text, cmd]


HEADER = ('row', 'figure', 'target', 'met', 'raw PyBullet step before / after', 'command')


def describe(results, sizes):
    """What each measured part did, one line each (for results.md)."""
    lines = []
    d = {k: r['details'] for k, r in results.items() if r['details']}
    if 'walking' in d:
        w = d['walking']
        lines.append(f'- walking: WalkingController.step replayed over {w["samples"]} samples recorded from the '
                     f'emulator (flat, 40 mm/s), best median of {w["repeat"]} replays; mean {w["mean_us"]:.0f} us, '
                     f'p99 {w["p99_us"]:.0f} us, CPU {w["cpu_us_per_step"]:.0f} us/step ({SCRIPTS["walking"]}).')
    if 'odometry' in d:
        o = d['odometry']
        lines.append(f'- odometry: LegOdometry.update over the same {o["samples"]} samples; mean {o["mean_us"]:.0f} '
                     f'us, p99 {o["p99_us"]:.0f} us ({SCRIPTS["odometry"]}).')
    if 'emulator' in d:
        e = d['emulator']
        lines.append(f'- emulator: Emulator.step {e["emulator_step_cpu_us"]:.0f} us vs raw stepSimulation '
                     f'{e["raw_pybullet_step_cpu_us"]:.0f} us of thread CPU time, interleaved blocks, best block of '
                     f'each (ratio {e["ratio"]:.2f}); wall clock {e["wall"]["emulator_step_us"]:.0f} vs '
                     f'{e["wall"]["raw_pybullet_step_us"]:.0f} us.')
    if 'batch' in d:
        b = d['batch']
        pr = b['profile']
        parts = pr['parts_cpu_us_per_step']
        per = ', '.join(f'{k} {parts[k]:.0f}' for k in ('physics', 'emulator', 'walking', 'ground truth', 'loop')
                        if k in parts)
        lines.append(f'- batch: crawler_bringup.batch.run_scenario flat_forward, {b["sim_s"]:g} sim s: loop real-time '
                     f'factor {b["loop_rtf"]:.2f} x over the scenario\'s steps (odometry process; the emulator\'s '
                     f'reset before them is set-up), whole call incl. set-up and the odometry evaluation '
                     f'{b["total_rtf"]:.2f} x (inline: {b["inline"]["total_rtf"]:.2f} x); ceiling = 1 ms / mean raw '
                     f'step before and after the runs ({b["raw_step_us"]["before"]:.0f} / '
                     f'{b["raw_step_us"]["after"]:.0f} us) = {b["ceiling_rtf"]:.2f} x. Profiled run (thread CPU us '
                     f'per step, bench/batch_profile.py): {per}; physics = {b["physics_share_of_loop_cpu_pct"]:.0f} % '
                     f'of the loop\'s CPU; whole call {pr["cpu_us_per_step"]:.0f} us/step.')
    if 'demo' in d:
        m = d['demo']
        length = f'--duration {m["duration_arg_s"]:g}' if m['duration_arg_s'] else 'the whole course'
        lines.append(f'- demo: crawler-demo as a fresh process, {length}, no GIF: simulated {m["sim_s"]:.1f} s in '
                     f'{m["wall_s"]:.1f} s (its own figure), whole process {m["process_wall_s"]:.0f} s.')
    if 'lockstep' in d:
        g = d['lockstep']
        lines.append(f'- lockstep: crawler-bringup\'s three processes in lockstep walking 40 mm/s, '
                     f'{g["wall_s"]:.0f} s wall after warm-up: {g["sim_s"]:.1f} sim s, late commands '
                     f'{g["late_command_pct"]:.1f} %.')
    if 'realtime' in d:
        r = d['realtime']
        cpu = ', '.join(f'{n} {c:.0f} %' for n, c in r['cpu_pct'].items() if c is not None)
        lines.append(f'- realtime: the three processes in realtime mode walking 40 mm/s for {r["duration_s"]:.0f} s: '
                     f'CPU {cpu}; {r["overruns"]} overruns of {r["steps"]} steps; real-time factor '
                     f'{r["real_time_factor"]:.3f}; round trip p99 {r["roundtrip_ms"]["p99"]:.2f} ms.')
    if 'sweep' in d:
        s = d['sweep']
        lines.append(f'- sweep: {s["how"]}; measured {s["measured_wall_s"]:.0f} s for {s["commands_run"]} of '
                     f'{s["commands_full"]} commands ({SCRIPTS["sweep"]} explains the extrapolation).')
    if 'compile' in d:
        c = d['compile']
        per = ', '.join(f'{k} {v:.1f} s' for k, v in c['compile_s'].items())
        lines.append(f'- compile: a fresh process imports the stack and calls each kernel group once, '
                     f'NUMBA_CACHE_DIR an empty temporary directory (cold) and then the same directory (warm): '
                     f'{c["cold_to_first_step_s"]:.1f} s vs {c["warm_to_first_step_s"]:.1f} s to the last first '
                     f'call (CPU {c["cold"]["cpu_s"]:.1f} s vs {c["warm"]["cpu_s"]:.1f} s); compiling per group '
                     f'(cold - warm wall): {per}; process wall '
                     f'{c["cold"]["process_wall"]:.1f} / {c["warm"]["process_wall"]:.1f} s.')
    for k, r in results.items():
        if r['error']:
            lines.append(f'- {k}: FAILED: {r["error"]}')
    return lines


def run_profiles(missed_parts, z, top=12):
    """cProfile of the code path behind each missed part (once per profile target)."""
    from profile_rows import profile_call, targets
    names = []
    for p in missed_parts:
        if PROFILES.get(p) and PROFILES[p] not in names:
            names.append(PROFILES[p])
    if not names:
        return {}
    samples = recorded_walk(z['record_s'])[0] if {'walking', 'odometry'} & set(names) else []
    t = targets(z['profile_steps'], samples)
    out = {}
    for name in names:
        label, make = t[name]
        try:
            fn = make()
            fn()                        # first call: compile / load caches, start-up out of the profile
            _, text, total = profile_call(fn, top)
            out[name] = {'label': label, 'profiled_s': total, 'top': text}
        except Exception as e:  # noqa: BLE001 - a failed profile must not lose the table
            out[name] = {'label': label, 'error': f'{type(e).__name__}: {e}'}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument('--quick', action='store_true', help='every part briefly (about 3 min)')
    ap.add_argument('--only', default='', help=f'comma-separated parts of {",".join(PARTS)}')
    ap.add_argument('--out-dir', default=str(HERE), help='where results.md / results.json go (default bench/)')
    ap.add_argument('--no-profile', action='store_true', help='no profiles of the missed rows')
    a = ap.parse_args(argv)
    only = [p for p in a.only.split(',') if p] or list(PARTS)
    unknown = set(only) - set(PARTS)
    if unknown:
        ap.error(f'unknown parts {sorted(unknown)}; expected some of {",".join(PARTS)}')
    z = SIZES['quick' if a.quick else 'full']
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    t_start = time.perf_counter()
    started = datetime.datetime.now().isoformat(timespec='seconds')
    load0 = os.getloadavg()
    results = {}
    for name in (p for p in PARTS if p in only):
        print(f'== {name} ...', flush=True)
        results[name] = r = run_part(name, z)
        print(f'   {r["wall_s"]:.0f} s, raw step {r["raw_step_us"]["before"]:.0f} / '
              f'{r["raw_step_us"]["after"]:.0f} us, {json.dumps(json_safe(r["figures"]))}'
              f'{"  ERROR " + r["error"] if r["error"] else ""}', flush=True)
    cells = [row_cells(row, results.get(row.part), a.quick) for row in ROWS]
    missed = [row.part for row, c in zip(ROWS, cells) if c[3] == 'NO']
    profiles = {} if a.no_profile else run_profiles(missed, z)
    total = time.perf_counter() - t_start
    machine = (f'{platform.node()}: {os.cpu_count()} cores, Python {platform.python_version()}, '
               f'{platform.machine()}; load average (1 min) {load0[0]:.2f} at the start, '
               f'{os.getloadavg()[0]:.2f} at the end')
    title = f'speed targets ({"--quick" if a.quick else "full"} run {started}, {total / 60:.1f} min)'
    print('\n' + title + '\n' + text_table(HEADER, cells))
    met = sum(c[3] == 'yes' for c in cells)
    print(f'{met} of {len(ROWS)} rows met; {machine}')

    md = ['# Benchmark results', '', (f'`bench/run_all.py{" --quick" if a.quick else ""}`, {started}, '
                                      f'{total / 60:.1f} min. Machine {machine}.'), '',
          ('Each figure stands beside the raw PyBullet step (`pybullet.stepSimulation` of the Crawler model) '
          'measured in the same process right before and right after it: on a machine shared with other jobs read '
          'the figures against it (a quiet 2-core machine steps in 150-250 us). The "raw steps" figure is the '
          'time figure divided by the mean raw step; a real-time factor is also given as its share of the '
           'raw-step ceiling (1 ms / raw step).'), '',
          markdown_table(HEADER, cells), '', f'{met} of {len(ROWS)} rows met.', '', '## What each row measured', '',
          *describe(results, z), '']
    if profiles:
        md += ['## Where the time goes (rows that miss)', '',
               ('cProfile of the code path behind each missed row (bench/profile_rows.py), sorted by own time '
               '(tottime). cProfile charges a fixed cost to every Python call, so many small Python calls look '
               'bigger against compiled kernels (a numba kernel is one entry).'), '']
        for name, p in profiles.items():
            md += [f'### {name}: {p["label"]}' + (f' ({p["profiled_s"]:.2f} s profiled)' if 'top' in p else ''),
                   '', '```', p.get('top') or p.get('error', ''), '```', '']
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.md').write_text('\n'.join(md))
    (out / 'results.json').write_text(json.dumps(json_safe({
        'started': started, 'quick': a.quick, 'sizes': z, 'machine': machine, 'wall_s': total,
        'rows': [{'key': row.key, 'label': row.label, 'target': row.target_text(),
                  'value': (results.get(row.part) or {}).get('figures', {}).get(row.key),
                  'met': c[3], 'raw_step_us': (results.get(row.part) or {}).get('raw_step_us'),
                  'command': c[5]} for row, c in zip(ROWS, cells)],
        'parts': results, 'profiles': profiles}), indent=1))
    print(f'wrote {out / "results.md"} and {out / "results.json"}')
    return 1 if any(r['error'] for r in results.values()) else 0


if __name__ == '__main__':
    sys.exit(main())
