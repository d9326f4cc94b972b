"""Time per 6-leg coordination step (Coordinator.step incl. IK) and per command-step of the batch simulator.

Run: .venv/bin/python bench/coordinator_step.py [--steps N]
The walking layer runs one Coordinator.step per 1 kHz joint sample, so it must stay well under 1 ms.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from crawler_description import default_model  # noqa: E402
from crawler_walking.coordination import Coordinator, CoordinationParams, GaitBatch  # noqa: E402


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


def bench_leg_ik(steps):
    from crawler_walking.kinematics import LegKinematics
    m = default_model()
    k = LegKinematics(m)
    p = m.nominal_foot_positions()
    t0 = time.perf_counter()
    for _ in range(steps):
        k.ik(p)
    return (time.perf_counter() - t0) / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--steps', type=int, default=20000)
    a = ap.parse_args()
    t = bench_coordinator(a.steps) * 1e6
    print(f'Coordinator.step (6 legs, incl. IK + output): median {np.median(t):.1f} us, '
          f'mean {t.mean():.1f} us, p99 {np.percentile(t, 99):.1f} us, max {t.max():.1f} us '
          f'({a.steps} steps at 1 kHz, walking 50 mm/s + 3 deg/s)')
    print(f'  of which GaitBatch.step (n=1): {bench_core(a.steps // 4, 1) * 1e6:.1f} us, '
          f'IK of the 6 legs: walking-local LegKinematics.ik (used) {bench_leg_ik(a.steps // 4) * 1e6:.1f} us, '
          f'RobotModel.ik {bench_ik(a.steps // 4) * 1e6:.1f} us')
    for n in (100, 1000):
        print(f'GaitBatch.step n={n}: {bench_core(2000, n) * 1e6 / n:.2f} us per command-step')


if __name__ == '__main__':
    main()
