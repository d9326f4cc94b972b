"""Time per leg-odometry update (must fit the 1 kHz joint_states stream with margin).

    .venv/bin/python bench/odometry_step.py [--seconds 5] [--log path/to/log.npz]

Prints mean / median / 99th percentile / max of LegOdometry.update over a synthetic tripod walk (or a recorded
log), and the share of the 1 ms budget.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from crawler_msgs_py.layout import JointSample
    from crawler_odometry.estimator import LegOdometry
    from crawler_odometry.synthetic import synth_walk
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0, help='synthetic walk duration')
    ap.add_argument('--log', default=None, help='a log.npz (scenario output) instead of the synthetic walk')
    args = ap.parse_args(argv)
    log = dict(np.load(args.log)) if args.log else synth_walk(duration_s=args.seconds, vx=0.06,
                                                              pitch_drift_rad_s=0.005)
    n = len(log['t'])
    samples = [JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3), log['velocity'][k].reshape(6, 3),
                           log['effort'][k].reshape(6, 3)) for k in range(n)]
    odo = LegOdometry()
    for s in samples[:200]:        # warm-up (imports, caches)
        odo.update(s)
    odo.reset()
    dt = np.empty(n)
    clock = time.perf_counter
    for k, s in enumerate(samples):
        t0 = clock()
        odo.update(s)
        dt[k] = clock() - t0
    us = dt * 1e6
    print(f'LegOdometry.update over {n} samples ({"log " + args.log if args.log else "synthetic tripod walk"}):')
    print(f'  mean {us.mean():.0f} us, median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us, '
          f'max {us.max():.0f} us')
    print(f'  = {us.mean() / 10:.0f} % of the 1 ms period at 1 kHz (mean), {np.percentile(us, 99) / 10:.0f} % (p99)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
