#!/usr/bin/env python3
"""Benchmark of the hw_sim node in realtime mode: does the loop hold 1 kHz on this machine?

Starts ``hw_sim`` (realtime) in its own process and, unless ``--no-commander``, a stand-in walking layer in a
second process that answers every joint_states sample with an impedance command (the command path under load).
This process subscribes ``joint_states`` (every sample, depth 2000) and ``diagnostics`` and reports:
  - achieved joint_states rate seen by the subscriber, lost samples (gaps in the 1 ms stamps),
  - publish period p50/p99/max and overruns as measured by the node itself (diagnostics windows),
  - inter-arrival p50/p99/max at the subscriber,
  - the emulator step time inside the loop (PyBullet step + state read + torque command of the same model, same
    run, the node's priority): the ceiling of the loop rate; and, for reference, the same step and a bare
    stepSimulation measured in this (normal-priority) process right after the run.

Usage: bench/hw_sim_rate.py [--duration S] [--json FILE] [--no-commander]
"""
import argparse
import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
from benchlib import print_table, write_json  # noqa: E402  (bench/ is sys.path[0])


def commander_main(duration):
    """Stand-in walking layer: one nominal impedance command per received joint_states sample."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from crawler_description import default_model
    from crawler_hw_sim.emulator import make_command
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_COMMAND, QOS_CONTROLLER, stamp_to_s
    rclpy.init()
    node = Node('bench_commander')
    m = default_model()
    base = make_command(m, m.nominal_joint_angles()).to_array()
    pub = node.create_publisher(Float64MultiArray, Topics.JOINT_COMMANDS, QOS_COMMAND)
    msg = Float64MultiArray()

    def on_js(js):
        base[-1] = stamp_to_s(js.header.stamp)
        msg.data = base.tolist()
        pub.publish(msg)
    node.create_subscription(JointState, Topics.JOINT_STATES, on_js, QOS_CONTROLLER)
    end = time.monotonic() + duration
    try:
        while rclpy.ok() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.try_shutdown()


def raw_step_time(n=3000):
    """PyBullet step of the same model, no ROS: (raw stepSimulation us, emulator.step us)."""
    import pybullet as p
    from crawler_hw_sim.emulator import Emulator
    with Emulator() as emu:
        emu.reset()
        t0 = time.perf_counter()
        for _ in range(n):
            emu.step()
        step_us = (time.perf_counter() - t0) / n * 1e6
        t0 = time.perf_counter()
        for _ in range(n):
            p.stepSimulation(physicsClientId=emu._cid)
        raw_us = (time.perf_counter() - t0) / n * 1e6
    return raw_us, step_us


def pct(a, q):
    return float(np.percentile(a, q)) if len(a) else float('nan')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--duration', type=float, default=20.0, help='measured wall time [s] (default 20)')
    ap.add_argument('--json', help='write the figures to this file')
    ap.add_argument('--priority', default='fifo', choices=('none', 'nice', 'fifo'),
                    help='realtime_priority parameter of the node (default fifo, as the node)')
    ap.add_argument('--sub-nice', type=int, default=0,
                    help='nice value of this (subscriber) process, e.g. -10 so the measurement keeps up on a '
                         'loaded machine (default 0: like an ordinary consumer)')
    ap.add_argument('--no-commander', action='store_true', help='no stand-in walking layer')
    ap.add_argument('--role', default='bench', help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == 'commander':
        commander_main(a.duration)
        return 0

    import rclpy
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_DEFAULT, QOS_ESTIMATOR, diagnostics_to_dict, stamp_to_s

    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    warmup = 3.0
    total = a.duration + warmup + 2.0
    procs = [subprocess.Popen([sys.executable, '-m', 'crawler_hw_sim.node', '--ros-args', '-p', 'mode:=realtime',
                               '-p', f'duration_s:={total:.1f}', '-p', 'diagnostics_period_s:=1.0',
                               '-p', f'realtime_priority:={a.priority}'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]
    if not a.no_commander:
        procs.append(subprocess.Popen([sys.executable, os.path.abspath(__file__), '--role', 'commander',
                                       '--duration', f'{total + 5:.1f}'], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    if a.sub_nice:
        try:
            for tid in os.listdir('/proc/self/task'):
                os.setpriority(os.PRIO_PROCESS, int(tid), a.sub_nice)
        except OSError as e:
            print(f'--sub-nice {a.sub_nice} not permitted ({e}); measuring at normal priority')
    rclpy.init()
    node = Node('bench_hw_sim_rate')
    n_js = 0
    cap = int((a.duration + 5) * 1100)
    recv = np.zeros(cap)
    stamps = np.zeros(cap)
    diags = []
    state = {'measuring': False}

    def on_js(msg):
        nonlocal n_js
        if state['measuring'] and n_js < cap:
            recv[n_js] = time.perf_counter()
            stamps[n_js] = stamp_to_s(msg.header.stamp)
            n_js += 1

    def on_diag(msg):
        d = diagnostics_to_dict(msg)
        if state['measuring'] and 'hw_sim: loop' in d:
            diags.append(d)

    node.create_subscription(JointState, Topics.JOINT_STATES, on_js, QOS_ESTIMATOR)
    node.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, on_diag, QOS_DEFAULT)
    t_start = time.perf_counter()
    try:
        while time.perf_counter() - t_start < warmup:
            rclpy.spin_once(node, timeout_sec=0.05)
        state['measuring'] = True
        t_meas = time.perf_counter()
        while time.perf_counter() - t_meas < a.duration:
            rclpy.spin_once(node, timeout_sec=0.05)
        state['measuring'] = False
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        errs = ''
        for pr in procs:
            try:
                out = pr.communicate(timeout=15)[1]
                errs += out or ''
            except subprocess.TimeoutExpired:
                pr.terminate()
                pr.wait(timeout=5)
    recv, stamps = recv[:n_js], stamps[:n_js]
    if n_js < 2:
        print('no joint_states received; node stderr:\n' + errs[-3000:])
        return 1
    span = recv[-1] - recv[0]
    inter = np.diff(recv) * 1e3
    expected = int(round((stamps[-1] - stamps[0]) / 0.001)) + 1
    loop = [d['hw_sim: loop'] for d in diags]
    f = lambda k: np.array([float(x[k]) for x in loop]) if loop else np.array([np.nan])  # noqa: E731
    raw_us, emu_us = raw_step_time()
    res = {
        'duration_s': a.duration, 'realtime_priority': a.priority, 'subscriber_nice': a.sub_nice,
        'commander': not a.no_commander, 'cpu_count': os.cpu_count(),
        'load_avg_1min': os.getloadavg()[0],
        'subscriber_rate_hz': (n_js - 1) / span, 'samples_received': n_js, 'samples_published': expected,
        'samples_lost': expected - n_js,
        'sim_rate_hz': (stamps[-1] - stamps[0]) / span * 1000.0,
        'node_rate_hz_mean': float(np.nanmean(f('rate_hz'))), 'node_rate_hz_min': float(np.nanmin(f('rate_hz'))),
        'node_period_p50_ms': float(np.nanmedian(f('period_p50_ms'))),
        'node_period_p99_ms_worst_window': float(np.nanmax(f('period_p99_ms'))),
        'node_period_max_ms': float(np.nanmax(f('period_max_ms'))),
        'overruns': int(float(loop[-1]['overruns'])) - int(float(loop[0]['overruns'])) if len(loop) > 1 else 0,
        'resyncs': int(float(loop[-1]['resyncs'])) if loop else 0,
        'recv_interarrival_p50_ms': pct(inter, 50), 'recv_interarrival_p99_ms': pct(inter, 99),
        'recv_interarrival_max_ms': float(inter.max()),
        'loop_step_us_p50': float(np.nanmedian(f('step_us_p50'))),
        'loop_step_us_p99': float(np.nanmax(f('step_us_p99'))),
        'loop_work_us_p50': float(np.nanmedian(f('work_us_p50'))),
        'loop_work_us_p99': float(np.nanmax(f('work_us_p99'))),
        'raw_pybullet_step_us': raw_us, 'emulator_step_us_no_ros': emu_us,
        'ceiling_hz': 1e6 / max(float(np.nanmedian(f('step_us_p50'))), 1.0),
    }
    rows = [('joint_states rate at subscriber', f'{res["subscriber_rate_hz"]:.1f} Hz'),
            ('samples received / published (lost)', f'{n_js} / {expected} ({res["samples_lost"]})'),
            ('sim time / wall time', f'{res["sim_rate_hz"] / 1000:.4f}'),
            ('node loop rate mean (min window)', f'{res["node_rate_hz_mean"]:.1f} ({res["node_rate_hz_min"]:.1f}) Hz'),
            ('publish period p50 / p99 (worst window) / max',
             f'{res["node_period_p50_ms"]:.3f} / {res["node_period_p99_ms_worst_window"]:.3f} / '
             f'{res["node_period_max_ms"]:.3f} ms'),
            ('overruns (> 1 period late) / resyncs', f'{res["overruns"]} / {res["resyncs"]}'),
            ('subscriber inter-arrival p50 / p99 / max',
             f'{res["recv_interarrival_p50_ms"]:.3f} / {res["recv_interarrival_p99_ms"]:.3f} / '
             f'{res["recv_interarrival_max_ms"]:.3f} ms'),
            ('emulator step in the loop p50 / p99 (ceiling)',
             f'{res["loop_step_us_p50"]:.0f} / {res["loop_step_us_p99"]:.0f} us  -> {res["ceiling_hz"]:.0f} Hz'),
            ('step + publish (clock, joint_states, odom) p50 / p99',
             f'{res["loop_work_us_p50"]:.0f} / {res["loop_work_us_p99"]:.0f} us'),
            ('after the run, bench process: emulator.step / raw stepSimulation',
             f'{emu_us:.0f} / {raw_us:.0f} us'),
            ('node realtime_priority / subscriber nice', f'{a.priority} / {a.sub_nice}'),
            ('commander process (walking stand-in)', 'yes' if res['commander'] else 'no'),
            ('load average (1 min), cores', f'{res["load_avg_1min"]:.2f}, {res["cpu_count"]}')]
    print_table(f'hw_sim realtime benchmark, {a.duration:.0f} s', rows)
    write_json(a.json, res)
    return 0


if __name__ == '__main__':
    sys.exit(main())
