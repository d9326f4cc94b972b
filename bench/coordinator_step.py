"""Time per 6-leg coordination step (Coordinator.step, the n = 1 call of the gait kernel) and per command-step of
the batch simulator (the same kernel, n robots), beside the raw PyBullet step of the Crawler model measured in the
same run (the machine is shared: compare the ratio).

Run: .venv/bin/python bench/coordinator_step.py [--steps N]
The walking layer runs one Coordinator.step per 1 kHz joint sample, so it must stay well under 1 ms.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from crawler_description import default_model  # noqa: E402
from crawler_walking.coordination import Coordinator, CoordinationParams, GaitBatch  # noqa: E402
from graph_modes import raw_steps  # noqa: E402


def bench_coordinator(steps, dt=0.001):
    c = Coordinator(default_model(), CoordinationParams())
    c.set_command(0.05, 0.01, 0.05)
    for _ in range(3000):            # into the steady gait (swings, touch-downs, mechanism 0 all active)
        c.step(dt)
    t = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        c.step(dt)
        t[k] = time.perf_counter() - t0
    return t


def bench_core(steps, n, dt=0.001):
    m = default_model()
    p = CoordinationParams()
    b = GaitBatch(m.nominal_foot_positions(p.height_m, p.reach_m), p, n=n)
    b.set_command(np.tile([0.05, 0.01, 0.05], (n, 1)))
    for _ in range(500):
        b.step(dt)
    t0 = time.perf_counter()
    for _ in range(steps):
        b.step(dt)
    return (time.perf_counter() - t0) / steps


def bench_ik(steps):
    m = default_model()
    p = m.nominal_foot_positions()
    t0 = time.perf_counter()
    for _ in range(steps):
        m.ik(p)
    return (time.perf_counter() - t0) / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--steps', type=int, default=20000)
    a = ap.parse_args()
    raw_us = raw_steps()[0] * 1e6
    t = bench_coordinator(a.steps) * 1e6
    print(f'raw PyBullet step of the Crawler model: {raw_us:.0f} us (same run, reference)')
    print(f'Coordinator.step (6 legs, gait kernel n=1 + output): median {np.median(t):.1f} us '
          f'({np.median(t) / raw_us:.2f} x raw step), mean {t.mean():.1f} us, p99 {np.percentile(t, 99):.1f} us, '
          f'max {t.max():.1f} us ({a.steps} steps at 1 kHz, walking 50 mm/s + 3 deg/s)')
    print(f'  of which GaitBatch.step (n=1): {bench_core(a.steps // 4, 1) * 1e6:.1f} us; '
          f'RobotModel.ik of the 6 legs (kinematics kernel): {bench_ik(a.steps // 4) * 1e6:.1f} us')
    for n in (100, 1000):
        print(f'GaitBatch.step n={n}: {bench_core(2000, n) * 1e6 / n:.2f} us per command-step')


if __name__ == '__main__':
    main()
