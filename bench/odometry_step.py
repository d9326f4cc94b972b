"""Time per leg-odometry update (must fit the 1 kHz joint_states stream with margin).

    .venv/bin/python bench/odometry_step.py [--seconds 5] [--log path/to/log.npz] [--node] [--repeat 3]
    .venv/bin/python bench/odometry_step.py --log LOG --compare '{"stage1": {"rolling_from_residual": false}}'

Prints mean / median / 99th percentile / max of LegOdometry.update over a synthetic tripod walk (or a recorded
log), and the share of the 1 ms budget. ``--node`` also times the node callback (``LegOdometryNode._on_joint_state``:
decode + update + publish ``odom``, with and without a subscriber on ``odom/stage1``) on a private DDS domain.
``--repeat N`` runs the core timing N times and reports each (the machine is shared: note its load, printed
first; ``--cpu`` adds a run timed in thread CPU time, ``--stages`` the time of each stage). Each run stands beside the raw PyBullet step of the Crawler model (``pybullet.stepSimulation``) measured
in the same process right before and after it (``--no-raw``: skip), so that a loaded machine can be read off. The package is imported from the environment if it is importable there (so that
``PYTHONPATH=/some/other/checkout`` times that one), else from this checkout. ``--compare JSON`` (repeatable) times
the estimator with those parameters on top of the defaults beside the defaults, alternating in the same process
``--repeat`` times: the cost of an option as a ratio a loaded machine cannot skew much.
"""
import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def _stats(us):
    return (f'mean {us.mean():.0f} us, median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us, '
            f'max {us.max():.0f} us')


def _time_core(samples, LegOdometry, clock=time.perf_counter, params=None):
    odo = LegOdometry(params=params)
    for s in samples[:200]:        # warm-up (imports, caches)
        odo.update(s)
    odo.reset()
    dt = np.empty(len(samples))
    for k, s in enumerate(samples):
        t0 = clock()
        odo.update(s)
        dt[k] = clock() - t0
    return dt * 1e6


def _time_stages(samples, LegOdometry, clock=time.perf_counter):
    """Median wall time per update of each stage, by wrapping each stage's entry point (about 0.1-0.2 us of
    wrapper per call, charged to the stage) -> (median update us, [(stage, us per update)]), the rest of the
    update being the Python glue between the stages. Works on this checkout and on the code before the kernels
    (``PYTHONPATH=<old checkout>``: there stage 3 is ``TiltESKF.correct`` plus the covariance and twist methods)."""
    from crawler_odometry import estimator as est_module
    odo = LegOdometry()
    for s in samples[:200]:
        odo.update(s)
    odo.reset()
    spent = {}

    def wrap(owner, name, label):
        f = getattr(owner, name)

        def timed(*a, **k):
            t0 = clock()
            r = f(*a, **k)
            spent.setdefault(label, []).append(clock() - t0)
            return r
        setattr(owner, name, timed)
    from crawler_odometry import kernel as kernel_module
    if hasattr(kernel_module, 'odometry_step'):
        # one compiled call per update: time it whole (the Python around it is the glue)
        wrap(kernel_module, 'odometry_step', 'compiled update (kernel.odometry_step)')
        wrap(odo, '_adapt_before_legs', 'parameter-set switch, decided before')
        wrap(odo, '_adapt', 'parameter-set switch (_adapt, every 20th)')
    else:
        kernel = odo._kernel
        wrap(kernel, 'compute_arrays' if hasattr(kernel, 'compute_arrays') else 'compute', 'legs: FK, forces, shift')
        wrap(odo.contact, 'update_fz', 'contact hysteresis')
        wrap(odo, '_adapt', 'parameter-set switch (_adapt)')
        wrap(odo.stage1, 'step', 'stage 1: fit + slip handling')
        wrap(odo.stage2, 'measure', 'stage 2: tilt from the forces')
        label3 = 'stage 3: filter, poses, covariance, twist'
        if hasattr(est_module, 'fuse_increment'):
            wrap(est_module, 'fuse_increment', label3)
        else:
            for owner, name in ((odo.filter, 'correct'), (odo, '_propagate_covariance'), (odo, '_update_twist')):
                wrap(owner, name, label3)
    wrap(odo, '_estimate', 'estimate output (_estimate)')
    total = np.empty(len(samples))
    for k, s in enumerate(samples):
        t0 = clock()
        odo.update(s)
        total[k] = clock() - t0
    med = float(np.median(total)) * 1e6
    rows = [(label, float(np.median(v)) * 1e6 * len(v) / len(samples)) for label, v in spent.items()]
    return med, rows + [('glue in update (the rest)', med - sum(us for _, us in rows))]


def _raw_step_us(n=1000, clock=time.perf_counter):
    """Raw PyBullet step [us] of the Crawler model in this process (best of interleaved blocks)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from graph_modes import raw_steps
    return raw_steps(n, rounds=4, clock=clock)[0] * 1e6


def _time_node(samples, n_max=3000):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from nav_msgs.msg import Odometry
    from crawler_msgs_py.ros import make_joint_state
    from crawler_odometry.node import LegOdometryNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('BENCH_DOMAIN_ID', 97)))
    out = {}
    try:
        node = LegOdometryNode(context=ctx)
        peer = rclpy.create_node('odometry_bench_peer', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(peer)
        msgs = [make_joint_state(s.stamp_s, s.position, s.velocity, s.effort) for s in samples[:n_max]]
        for label, with_stage1 in (('odom only', False), ('odom + odom/stage1 subscribed', True)):
            sub = peer.create_subscription(Odometry, 'odom/stage1', lambda m: None, 10) if with_stage1 else None
            if sub is not None:
                t_end = time.monotonic() + 2.0
                while node.pub_stage1.get_subscription_count() == 0 and time.monotonic() < t_end:
                    ex.spin_once(timeout_sec=0.05)
            node.odo.reset()
            node._last_diag = -np.inf
            dt = np.empty(len(msgs))
            for k, m in enumerate(msgs):
                t0 = time.perf_counter()
                node._on_joint_state(m)
                dt[k] = time.perf_counter() - t0
            out[label] = dt * 1e6
            if sub is not None:
                peer.destroy_subscription(sub)
        node.destroy_node()
        peer.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    return out


def main(argv=None):
    if importlib.util.find_spec('crawler_odometry') is None:
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from crawler_msgs_py.layout import JointSample
    import crawler_odometry
    from crawler_odometry.estimator import LegOdometry
    from crawler_odometry.synthetic import synth_walk
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0, help='synthetic walk duration')
    ap.add_argument('--log', default=None, help='a log.npz (scenario output) instead of the synthetic walk')
    ap.add_argument('--repeat', type=int, default=1, help='core timing runs')
    ap.add_argument('--stages', action='store_true', help='also the median time of each stage (wrapped calls)')
    ap.add_argument('--cpu', action='store_true', help='also time in thread CPU time (update and raw step)')
    ap.add_argument('--no-raw', action='store_true', help='skip the raw PyBullet step beside each run')
    ap.add_argument('--node', action='store_true', help='also time the node callback (rclpy, private domain)')
    ap.add_argument('--compare', action='append', default=[], metavar='JSON',
                    help='odometry parameters on top of the defaults, timed beside the defaults (repeatable)')
    args = ap.parse_args(argv)
    compare = [json.loads(text) for text in args.compare]
    log = dict(np.load(args.log)) if args.log else synth_walk(duration_s=args.seconds, vx=0.06,
                                                              pitch_drift_rad_s=0.005)
    n = len(log['t'])
    samples = [JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3), log['velocity'][k].reshape(6, 3),
                           log['effort'][k].reshape(6, 3)) for k in range(n)]
    load = os.getloadavg()
    print(f'package {Path(crawler_odometry.__file__).parent}; load average {load[0]:.2f} {load[1]:.2f} '
          f'{load[2]:.2f} on {os.cpu_count()} cores')
    print(f'LegOdometry.update over {n} samples ({"log " + args.log if args.log else "synthetic tripod walk"}):')
    raw = None if args.no_raw else _raw_step_us
    if compare:
        variants = [('defaults', None)] + [(text, params) for text, params in zip(args.compare, compare)]
        medians = {label: [] for label, _ in variants}
        for _ in range(max(1, args.repeat)):
            for label, params in variants:
                medians[label].append(float(np.median(_time_core(samples, LegOdometry, params=params))))
        base = np.median(medians['defaults'])
        for label, values in medians.items():
            print(f'  {label}: median update {np.median(values):.1f} us ({np.median(values) / base:.2f} x the '
                  f'defaults; runs {", ".join(f"{v:.1f}" for v in values)})')
        return 0
    for _ in range(max(1, args.repeat)):
        before = raw() if raw else None
        us = _time_core(samples, LegOdometry)
        after = raw() if raw else None
        print(f'  {_stats(us)}')
        print(f'  = {us.mean() / 10:.0f} % of the 1 ms period at 1 kHz (mean), '
              f'{np.percentile(us, 99) / 10:.0f} % (p99)')
        if raw:
            print(f'  raw PyBullet step before / after: {before:.0f} / {after:.0f} us; median update = '
                  f'{np.median(us) / (0.5 * (before + after)):.3f} raw steps')
        if args.cpu:
            # thread CPU time leaves out the time other jobs hold the core (a loaded, shared machine)
            cpu = _time_core(samples, LegOdometry, clock=time.thread_time)
            raw_cpu = raw(clock=time.thread_time) if raw else None
            print(f'  thread CPU time: update median {np.median(cpu):.1f} us'
                  + (f', raw PyBullet step {raw_cpu:.0f} us = {np.median(cpu) / raw_cpu:.3f} raw steps'
                     if raw else ''))
    if args.stages:
        before = raw() if raw else None
        med, rows = _time_stages(samples, LegOdometry)
        after = raw() if raw else None
        print(f'per stage (medians x calls per update; the wrappers add ~0.2 us each), update median {med:.1f} us'
              + (f', raw PyBullet step {before:.0f} / {after:.0f} us' if raw else '') + ':')
        for label, us in rows:
            print(f'  {label:45s} {us:6.1f} us  {100 * us / med:3.0f} %')
    if args.node:
        for label, us in _time_node(samples).items():
            print(f'node callback (decode + update + publish, {label}), {len(us)} samples: {_stats(us)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
