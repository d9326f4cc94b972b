"""Time per walking-layer step (WalkingController.step), the budget being the 1 ms control period; target
<= 30 us median, printed beside the raw PyBullet step of the Crawler model measured in the same run (the machine
is shared: compare the ratio). Also the compile cost of the numba kernels: a fresh process with an empty cache
(cold) and with the cache filled (warm), each constructing a WalkingController and stepping it once.

Records joint_states samples of a short emulator run (flat ground, 40 mm/s, the robot walking), then replays
them through a fresh WalkingController and prints mean / median / p99 / max per step, for the default
parameters and with all reflexes + failure detection off (the coordination share). Besides the wall-clock
figures it prints the CPU time of this thread per step (``time.thread_time``): on a machine shared with other
jobs the wall figures carry their load, the CPU figure much less. Speed is printed, never asserted.
``--stages`` adds where the time of the default step goes (``profile_rows.walking_stages``): the Python around the
one compiled call, entering it, and each stage inside it.
Usage: .venv/bin/python bench/walking_step.py [--seconds 4] [--repeat 3] [--node] [--no-compile] [--stages]
"""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import compile_cost, walking_controller_without_timeout  # noqa: E402
from graph_modes import raw_steps  # noqa: E402

TARGET_US = 30.0
COMPILE_PROBE = ('from crawler_hw_sim.emulator import Emulator\n'
                 'from crawler_walking.controller import WalkingController\n'
                 'emu = Emulator(terrain={"type": "flat"}); s = emu.reset(); wc = WalkingController(); wc.reset(s)\n'
                 'wc.set_command(0.04, 0.0, 0.0); wc.step(s); emu.close()\n')


def record(seconds):
    from crawler_hw_sim.emulator import Emulator
    emu = Emulator(terrain={'type': 'flat'})
    wc = walking_controller_without_timeout()
    s = emu.reset()
    wc.reset(s)
    wc.set_command(0.04, 0.0, 0.0)
    out = []
    t_emu = 0.0
    for _ in range(int(seconds * 1000)):
        cmd = wc.step(s)
        a = time.perf_counter()
        s = emu.step(cmd)
        t_emu += time.perf_counter() - a
        out.append(s)
    emu.close()
    return out, t_emu / len(out)


def replay(samples, overrides=None):
    wc = walking_controller_without_timeout(overrides)
    wc.reset(samples[0])
    wc.set_command(0.04, 0.0, 0.0)
    dts = np.empty(len(samples))
    pc = time.perf_counter
    cpu0 = time.thread_time()
    for k, s in enumerate(samples):
        a = pc()
        wc.step(s)
        dts[k] = pc() - a
    cpu_us = (time.thread_time() - cpu0) / len(samples) * 1e6
    return dts * 1e6, cpu_us


def node_callback(samples):
    """us per WalkingLayerNode joint_states callback (decode + step + publish; no subscribers: the periodic
    topics are skipped), real rclpy publishers on a private domain."""
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from crawler_msgs_py.layout import JOINT_NAMES
    from crawler_msgs_py.ros import s_to_stamp
    from crawler_walking.node import WalkingLayerNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('BENCH_DOMAIN_ID', '87')))
    node = WalkingLayerNode(context=ctx, parameter_overrides=[Parameter('use_sim_time', value=True),
                                                              Parameter('commands.timeout_s', value=0.0)])
    node.wc.set_command(0.04, 0.0, 0.0)
    msgs = []
    for s in samples:
        m = JointState()
        m.header.stamp = s_to_stamp(s.stamp_s)
        m.name = list(JOINT_NAMES)
        m.position, m.velocity, m.effort = (np.asarray(a, float).reshape(18).tolist()
                                            for a in (s.position, s.velocity, s.effort))
        msgs.append(m)
    dts = np.empty(len(msgs))
    try:
        for k, m in enumerate(msgs):
            a = time.perf_counter()
            node._on_joint_states(m)
            dts[k] = time.perf_counter() - a
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return dts * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=4.0)
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--node', action='store_true', help='also time the node callback (rclpy, no subscribers)')
    ap.add_argument('--no-compile', action='store_true', help='skip the compile-cost runs (two fresh processes)')
    ap.add_argument('--stages', action='store_true', help='also time the parts of the step (Python, kernel entry, '
                    'each stage inside the one compiled call)')
    a = ap.parse_args(argv)
    samples, emu_us = record(a.seconds)
    raw_s, _ = raw_steps()
    print(f'machine load (1/5/15 min): {" ".join(f"{x:.2f}" for x in os.getloadavg())} on {os.cpu_count()} cores')
    print(f'recorded {len(samples)} samples; emulator step {emu_us * 1e6:.0f} us; raw PyBullet step '
          f'{raw_s * 1e6:.0f} us (same run, reference)')
    configs = (('default (reflexes + contact + failure detection)', None),
               ('reflexes and failure detection off', {'reflexes': {'stretch_enabled': False,
                                                                    'search_enabled': False,
                                                                    'elevator_enabled': False},
                                                       'failure_detection': {'enabled': False}}))
    for label, ov in configs:
        runs = [replay(samples, ov) for _ in range(a.repeat)]
        best, _ = min(runs, key=lambda r: float(np.mean(r[0])))
        cpu = min(c for _, c in runs)
        print(f'{label}: mean {np.mean(best):.0f} us, median {statistics.median(best):.0f} us, '
              f'p99 {np.percentile(best, 99):.0f} us, max {best.max():.0f} us, '
              f'steps over 1 ms {int((best > 1000).sum())}/{len(best)}; CPU {cpu:.0f} us/step  '
              f'(best of {a.repeat}); median = {statistics.median(best) / (raw_s * 1e6):.2f} x raw PyBullet step; '
              f'target <= {TARGET_US:.0f} us')
    if a.stages:
        from profile_rows import walking_stages
        walking_stages(samples[:200])        # compile the timing helpers
        print(f'where the default step goes (median us; raw PyBullet step {raw_s * 1e6:.0f} us):')
        for part, us in walking_stages(samples):
            print(f'  {part:<66} {us:6.1f}')
    if not a.no_compile:
        for label, sec in compile_cost(COMPILE_PROBE):
            print(f'first WalkingController step in a fresh process, {label}: {sec:.1f} s (incl. imports + emulator)')
    if a.node:
        d = node_callback(samples)
        print(f'node joint_states callback: mean {np.mean(d):.0f} us, median {statistics.median(d):.0f} us, '
              f'p99 {np.percentile(d, 99):.0f} us')


if __name__ == '__main__':
    main()
