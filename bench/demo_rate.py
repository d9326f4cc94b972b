#!/usr/bin/env python3
"""Real-time factor of `make demo`: crawler-demo run as a fresh process (the in-process graph in lockstep, the bag
recorder, the report), its own "simulated X s in Y s wall" figure (the course loop, from the first step to the
end of the course, without start-up and report), and the wall time of the whole process.

Usage: bench/demo_rate.py [--duration S] (default: the whole course, 31 s) [--json FILE]
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if HERE not in sys.path:
    sys.path.insert(0, HERE)
from benchlib import load_row, print_table, write_json  # noqa: E402  (bench/ on sys.path)

SIMULATED = re.compile(r'simulated ([0-9.]+) s in ([0-9.]+) s wall')
CPU = re.compile(r'process CPU ([0-9.]+) us per 1 ms step')


def demo_rate(duration_s=0.0, gif_frames=0):
    """{'sim_s', 'wall_s', 'rtf', 'process_wall_s'}; ``duration_s`` 0: the whole course. No GIF by default (its
    frames are rendered after the run and do not change the real-time factor)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory(prefix='bench_demo_') as d:
        argv = [sys.executable, '-m', 'crawler_bringup.demo', '--out', d, '--gif-frames', str(gif_frames)]
        if duration_s:
            argv += ['--duration', f'{duration_s:g}']
        t0 = time.perf_counter()
        p = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=3600, cwd=ROOT, check=False)
        wall = time.perf_counter() - t0
    m = SIMULATED.search(p.stdout)
    if p.returncode != 0 or not m:
        raise RuntimeError(f'crawler-demo failed ({p.returncode}):\n{(p.stdout + p.stderr)[-2000:]}')
    sim, loop_wall = float(m.group(1)), float(m.group(2))
    cpu = CPU.search(p.stdout)
    return {'sim_s': sim, 'wall_s': loop_wall, 'rtf': sim / max(loop_wall, 1e-9), 'process_wall_s': wall,
            'duration_arg_s': duration_s, 'cpu_us_per_step': float(cpu.group(1)) if cpu else None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--duration', type=float, default=0.0)
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    r = demo_rate(a.duration)
    print_table('make demo (crawler-demo, fresh process)', [
        ('course loop: sim / wall', f'{r["sim_s"]:.1f} s / {r["wall_s"]:.1f} s = {r["rtf"]:.2f} x real time'),
        ('course loop: process CPU per simulated 1 ms step',
         f'{r["cpu_us_per_step"]:.0f} us' if r['cpu_us_per_step'] is not None else 'not printed'),
        ('whole process (start, course, report)', f'{r["process_wall_s"]:.1f} s'),
        load_row()])
    write_json(a.json, r)
    return 0


if __name__ == '__main__':
    sys.exit(main())
