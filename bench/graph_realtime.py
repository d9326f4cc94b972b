#!/usr/bin/env python3
"""The full graph (hw_sim, walking_layer, leg_odometry as separate processes, as crawler-bringup starts them) in
realtime mode while walking: does the 1 kHz control loop hold on this machine?

This process plays the operator (safety value 1, cmd_vel 40 mm/s forward, republished at 10 Hz) and listens
only to ``diagnostics`` (1 Hz), so it adds almost no load. Figures (over the measured window, after a warm-up):
  - joint_states rate (steps published per wall second, from hw_sim's loop diagnostics),
  - command round trip: joint_states publish -> the matching command (answers_stamp_s == stamp) received by
    hw_sim's DDS reader (rmw received_timestamp), for the first answer of every sample whenever it arrives,
    p50 / p99 / max and the share above 1 ms and 2 ms; samples answered / never answered (within 16 steps) in %,
  - emulator period p50 / p99 / max, overruns (steps started > 1 period late) and late commands (samples whose
    answer had not arrived when the next step started) in %,
  - CPU % (of one core) and resident memory per node process (/proc).
Targets: p99 round trip < 2 ms, overruns < 0.5 %.

Usage: bench/graph_realtime.py [--duration 60] [--json FILE] [--priority fifo|nice|none] [--composed]
                              [--hw realtime_busy_wait_s=0.0001 ...] [--nice -10]
``--composed``: the three nodes in one process (crawler_bringup.composition) instead of three.
"""
import argparse
import io
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

CLK_TCK = os.sysconf('SC_CLK_TCK')
PAGE = os.sysconf('SC_PAGE_SIZE')


def isolated_env():
    """A domain id of our own and localhost discovery: parallel runs never talk to each other."""
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + (os.getpid() * 7) % 200))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ['PYTHONPATH'] = ROOT + os.pathsep + os.environ.get('PYTHONPATH', '')


def proc_cpu_s(pid):
    """utime + stime of a process and all its threads [s], None when it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            parts = f.read().rsplit(')', 1)[1].split()
        return (int(parts[11]) + int(parts[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return None


def thread_cpu_s(pid):
    """{thread id: (thread name, utime + stime [s])} of a process (/proc/PID/task), {} when it is gone."""
    out = {}
    try:
        tids = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f'/proc/{pid}/task/{tid}/stat') as f:
                head, rest = f.read().rsplit(')', 1)
            parts = rest.split()
            out[int(tid)] = (head.split('(', 1)[1], (int(parts[11]) + int(parts[12])) / CLK_TCK)
        except (OSError, IndexError, ValueError):
            pass
    return out


def thread_cpu_delta(t0, t1, steps):
    """CPU per simulated step [us] of each thread name between two ``thread_cpu_s`` readings (threads of one
    name summed), largest first."""
    per = {}
    for tid, (name, c1) in t1.items():
        c0 = t0.get(tid, (name, 0.0))[1]
        per[name] = per.get(name, 0.0) + (c1 - c0) / max(steps, 1) * 1e6
    return dict(sorted(per.items(), key=lambda kv: -kv[1]))


def proc_rss_mb(pid):
    try:
        with open(f'/proc/{pid}/statm') as f:
            return int(f.read().split()[1]) * PAGE / 2 ** 20
    except (OSError, IndexError, ValueError):
        return None


def wpct(values, weights, q):
    """Weighted percentile of per-window figures (weights: samples per window)."""
    v, w = np.asarray(values, float), np.asarray(weights, float)
    if not v.size or w.sum() <= 0:
        return float('nan')
    o = np.argsort(v)
    c = np.cumsum(w[o]) / w.sum()
    return float(v[o][min(np.searchsorted(c, q / 100.0), v.size - 1)])


class Graph:
    """Starts the graph (processes via crawler_bringup.bringup, or one composed process), plays the operator,
    collects diagnostics. Use as a context manager; ``close()`` stops every process it started."""

    def __init__(self, mode='realtime', priority=None, composed=False, vx=0.04, hw_params=None):
        import rclpy
        from rclpy.node import Node
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from std_msgs.msg import Bool, String
        from crawler_bringup import bringup
        from crawler_msgs_py.layout import Topics
        from crawler_msgs_py.ros import QOS_DEFAULT, QOS_LATCHED, diagnostics_to_dict, stamp_to_s
        isolated_env()
        hw = dict(hw_params or {})
        if priority:
            hw['realtime_priority'] = priority
        self.log = io.StringIO()
        if composed:
            argv = [sys.executable, '-m', 'crawler_bringup.composition', '--mode', mode]
            for k, v in hw.items():
                argv += ['--hw', f'{k}={v}']
            specs = [bringup.ProcessSpec('composed', argv, {'PYTHONUNBUFFERED': '1'})]
        else:
            specs = bringup.build_specs(mode=mode, overrides_dir=_tmpdir())
            if hw:
                # a last params file with hw_sim's own section: wins over hw_sim.yaml
                hs = specs[0]
                hs.argv += ['--params-file', str(bringup.write_overrides(
                    'hw_sim', {'mode': mode, **hw}, _tmpdir()))]
        self.group = bringup.ProcessGroup(specs, out=self.log)
        self.group.start()
        self.pids = {n: p.pid for n, p in self.group.procs.items()}
        rclpy.init()
        self.rclpy = rclpy
        self.node = Node('bench_operator')
        self.diag = []          # (wall time, {status: dict})
        self._stamp_to_s = stamp_to_s

        def on_diag(msg):
            self.diag.append((time.perf_counter(), stamp_to_s(msg.header.stamp), diagnostics_to_dict(msg)))
        self.node.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, on_diag, QOS_DEFAULT)
        self.pub_safety = self.node.create_publisher(Bool, Topics.SAFETY_VALUE, QOS_LATCHED)
        self.pub_loss = self.node.create_publisher(String, Topics.LEG_LOSS, QOS_LATCHED)
        self.pub_cmd = self.node.create_publisher(Twist, Topics.CMD_VEL, QOS_DEFAULT)
        self.pub_safety.publish(Bool(data=True))
        self.pub_loss.publish(String(data=''))
        tw = Twist()
        tw.linear.x = float(vx)
        self.node.create_timer(0.1, lambda: self.pub_cmd.publish(tw))

    def spin(self, seconds):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
            dead = self.group.first_exited()
            if dead:
                raise RuntimeError(f'{dead} exited with {self.group.procs[dead].returncode}:\n'
                                   + self.log.getvalue()[-3000:])

    def latest(self, status):
        for _, _, d in reversed(self.diag):
            if status in d:
                return d[status]
        return None

    def wait_walking(self, timeout_s=60.0):
        """Until hw_sim reports commands accepted (the walking layer answers)."""
        end = time.perf_counter() + timeout_s
        while time.perf_counter() < end:
            self.spin(0.2)
            c = self.latest('hw_sim: commands')
            if c and int(c['accepted_commands']) > 100:
                return
        raise RuntimeError('the walking layer never answered:\n' + self.log.getvalue()[-3000:])

    def cpu(self):
        return {n: proc_cpu_s(p) for n, p in self.pids.items()}

    def threads(self):
        return {n: thread_cpu_s(p) for n, p in self.pids.items()}

    def close(self):
        global _TMP
        try:
            self.node.destroy_node()
            self.rclpy.try_shutdown()
        finally:
            self.group.stop(grace_s=3.0)
            if _TMP is not None:        # the generated parameter files
                import shutil
                shutil.rmtree(_TMP, ignore_errors=True)
                _TMP = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_TMP = None


def _tmpdir():
    global _TMP
    if _TMP is None:
        import tempfile
        from pathlib import Path
        _TMP = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    return _TMP


def loop_windows(diag, t_from):
    return [(tw, d['hw_sim: loop']) for tw, _, d in diag if tw >= t_from and 'hw_sim: loop' in d]


def renice(pid, nice):
    """Every thread of a process to ``nice`` (Linux nice is per thread); False without the permission."""
    try:
        for tid in os.listdir(f'/proc/{pid}/task'):
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)
    except OSError:
        return False
    try:
        # with sched_autogroup (each bringup node is its own session) thread nice values only count inside the
        # session: the session's autogroup nice is what decides the share against other sessions
        with open(f'/proc/{pid}/autogroup', 'w') as f:
            f.write(str(nice))
    except OSError:
        pass
    return True


def set_fifo(pid, priority=5):
    """Every thread of a process to SCHED_FIFO ``priority``; False without the permission."""
    try:
        for tid in os.listdir(f'/proc/{pid}/task'):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        return False
    return True


def measure_realtime(duration=60.0, warmup=5.0, priority=None, composed=False, hw_params=None, nice=None,
                     mode='realtime'):
    with Graph(mode, priority=priority, composed=composed, hw_params=hw_params) as g:
        g.wait_walking()
        reniced = None
        if nice is not None:
            reniced = {n: renice(pid, nice) for n, pid in g.pids.items() if n != 'hw_sim'}
        g.spin(warmup)
        c0, w0, th0 = g.cpu(), time.perf_counter(), g.threads()
        l0, k0 = g.latest('hw_sim: loop'), g.latest('hw_sim: commands')
        g.spin(duration)
        c1, w1, th1 = g.cpu(), time.perf_counter(), g.threads()
        l1, k1 = g.latest('hw_sim: loop'), g.latest('hw_sim: commands')
        wins = [d for _, d in loop_windows(g.diag, w0 + 1.1)]
        rss = {n: proc_rss_mb(p) for n, p in g.pids.items()}
        walk, odo = g.latest('walking_layer/input'), g.latest('leg_odometry: state')
        odo_state = {k: odo.get(k) for k in ('valid', 'rejected_samples', 'updates')} if odo else None
        cpu_pct = {n: (100.0 * (c1[n] - c0[n]) / (w1 - w0) if c0[n] is not None and c1[n] is not None else None)
                   for n in c0}
    if not wins or l0 is None or l1 is None:
        raise RuntimeError('no hw_sim loop diagnostics in the measured window')
    f = lambda k: np.array([float(w[k]) for w in wins])   # noqa: E731
    d = lambda k: float(l1[k]) - float(l0[k])              # noqa: E731
    steps = (float(l1['sim_time_s']) - float(l0['sim_time_s'])) / 1e-3
    n_rt = f('roundtrip_n')
    answered, late = d('answered_steps'), d('late_commands')
    # every sample's first answer, whenever it arrived (hw_sim matches the last 16 samples); older emulators
    # without the figure: the answers before the next step
    n_ans = d('answered_samples') if 'answered_samples' in l1 else answered
    n_unans = d('unanswered_samples') if 'unanswered_samples' in l1 else float('nan')
    res = {
        'mode': mode, 'composed': composed, 'duration_s': duration, 'cpu_count': os.cpu_count(),
        'load_avg_1min': os.getloadavg()[0],
        'joint_states_hz': steps / (w1 - w0) if w1 > w0 else 0.0,
        'real_time_factor': steps * 1e-3 / (w1 - w0) if w1 > w0 else 0.0,
        'roundtrip_ms': {'p50': wpct(f('roundtrip_ms_p50'), n_rt, 50),
                         'p99': wpct(f('roundtrip_ms_p99'), n_rt, 50),
                         'p99_worst_window': float(f('roundtrip_ms_p99').max()),
                         'max': float(f('roundtrip_ms_max').max())},
        'roundtrip_over_1ms_pct': 100.0 * d('roundtrips_over_1ms') / max(n_ans, 1),
        'roundtrip_over_2ms_pct': 100.0 * d('roundtrips_over_2ms') / max(n_ans, 1),
        'answered_pct': 100.0 * n_ans / max(steps, 1),
        'unanswered_pct': 100.0 * n_unans / max(steps, 1),
        'period_ms': {'p50': float(np.median(f('period_p50_ms'))), 'p99': float(np.median(f('period_p99_ms'))),
                      'p99_worst_window': float(f('period_p99_ms').max()), 'max': float(f('period_max_ms').max())},
        'steps': int(steps), 'overruns': int(d('overruns')), 'resyncs': int(d('resyncs')),
        'overrun_pct': 100.0 * d('overruns') / max(steps, 1),
        'late_commands': int(late), 'late_command_pct': 100.0 * late / max(answered + late, 1),
        'emulator_step_us_p50': float(np.median(f('step_us_p50'))),
        'emulator_work_us_p50': float(np.median(f('work_us_p50'))),
        'spin_margin_us': float(np.median(f('spin_margin_us'))) if 'spin_margin_us' in wins[0] else float('nan'),
        'commands_received_hz': (float(k1['accepted_commands']) - float(k0['accepted_commands'])) / (w1 - w0),
        'stale_answers': int(d('stale_answers')),
        'cpu_pct': cpu_pct, 'rss_mb': rss,
        'cpu_us_per_step': {n: (c1[n] - c0[n]) / max(steps, 1) * 1e6 for n in c0
                            if c0[n] is not None and c1[n] is not None},
        'thread_cpu_us_per_step': {n: thread_cpu_delta(th0[n], th1[n], steps) for n in th0}, 'consumers_nice': nice, 'reniced': reniced,
        'walking_layer_input': walk, 'odometry': odo_state,
    }
    return res


def print_realtime(res):
    rt, per = res['roundtrip_ms'], res['period_ms']
    target_rt = ('MET' if rt['p99'] < 2.0 and res['roundtrip_over_2ms_pct'] < 1.0
                 and res.get('answered_pct', 100.0) > 99.0 else 'MISSED')
    target_ov = 'MET' if res['overrun_pct'] < 0.5 else 'MISSED'
    if res.get('answered_pct', 0.0) < 1.0 and res['late_command_pct'] > 99.0:
        target_rt = 'MISSED'
        rt_text = 'no sample was answered before the next step'
    else:
        rt_text = f'{rt["p50"]:.3f} / {rt["p99"]:.3f} ({rt["p99_worst_window"]:.3f}) / {rt["max"]:.3f} ms'
    rows = [('joint_states rate (real-time factor)', f'{res["joint_states_hz"]:.1f} Hz '
                                                      f'({res.get("real_time_factor", 0.0):.3f}x)'),
            ('commands received by hw_sim', f'{res["commands_received_hz"]:.1f} Hz, answering samples older '
                                            f'than the previous step: {res["stale_answers"]}'),
            ('round trip p50 / p99 (worst 1-s window) / max', f'{rt_text}   [target p99 < 2 ms: {target_rt}]'),
            ('samples answered / never answered', f'{res["answered_pct"]:.2f} % / {res["unanswered_pct"]:.2f} %'),
            ('round trips > 1 ms / > 2 ms', f'{res["roundtrip_over_1ms_pct"]:.2f} % / '
                                             f'{res["roundtrip_over_2ms_pct"]:.2f} %'),
            ('emulator period p50 / p99 (worst window) / max',
             f'{per["p50"]:.3f} / {per["p99"]:.3f} ({per["p99_worst_window"]:.3f}) / {per["max"]:.3f} ms'),
            ('overruns / resyncs', f'{res["overruns"]} of {res["steps"]} steps = {res["overrun_pct"]:.3f} % / '
                                   f'{res["resyncs"]}   [target < 0.5 %: {target_ov}]'),
            ('late commands (answer after the next step: applied 1 step later)',
             f'{res["late_commands"]} = {res["late_command_pct"]:.3f} %'),
            ('emulator step / step + publish p50', f'{res["emulator_step_us_p50"]:.0f} / '
                                                   f'{res["emulator_work_us_p50"]:.0f} us'),
            ('final spin before each deadline (median of the windows)', f'{res.get("spin_margin_us", 0.0):.0f} us')]
    for n, c in res['cpu_pct'].items():
        rows.append((f'{n}: CPU / RSS', f'{c:.0f} % / {res["rss_mb"][n]:.0f} MB' if c is not None else 'gone'))
        per = res.get('thread_cpu_us_per_step', {}).get(n)
        if per:
            rows.append((f'  {n}: CPU per sim step by thread', ', '.join(
                f'{t} {v:.0f}' for t, v in per.items() if v >= 5) + ' us'))
    if res.get('consumers_nice') is not None:
        rows.append(('walking_layer / leg_odometry reniced to', f'{res["consumers_nice"]} ({res["reniced"]})'))
    known = [c for c in res['cpu_pct'].values() if c is not None]
    rows.append(('CPU of the graph (all nodes)', f'{sum(known) / 100:.2f} cores   [target <= 1.2 cores: '
                                                 f'{"MET" if sum(known) <= 120 else "MISSED"}]'))
    rows.append(('load average (1 min), cores', f'{res["load_avg_1min"]:.2f}, {res["cpu_count"]}'))
    w = max(len(r[0]) for r in rows)
    print(f'full graph, {res["mode"]} mode, walking 40 mm/s, {res["duration_s"]:.0f} s'
          f'{" (composed: one process)" if res["composed"] else " (three processes)"}')
    for k, v in rows:
        print(f'  {k:<{w}}  {v}')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--duration', type=float, default=60.0, help='measured wall time [s] (default 60)')
    ap.add_argument('--warmup', type=float, default=5.0)
    ap.add_argument('--priority', choices=('fifo', 'nice', 'none'), help="hw_sim realtime_priority (default: "
                    "the node's, fifo)")
    ap.add_argument('--mode', default='realtime', choices=('realtime', 'paced'),
                    help='emulator mode (default realtime; paced: the default of hw_sim, capped at real time)')
    ap.add_argument('--composed', action='store_true', help='the three nodes in one process')
    ap.add_argument('--hw', action='append', metavar='KEY=VALUE',
                    help='hw_sim parameter, e.g. realtime_busy_wait_s=0.0001 (repeatable)')
    ap.add_argument('--nice', type=int, help='experiment: renice walking_layer and leg_odometry (all threads) '
                    'to this value after the start, e.g. -10 like hw_sim (needs CAP_SYS_NICE)')
    ap.add_argument('--json', help='write the figures to this file')
    a = ap.parse_args(argv)
    from crawler_bringup.composition import parse_hw
    res = measure_realtime(a.duration, a.warmup, a.priority, a.composed, parse_hw(a.hw), a.nice, a.mode)
    res['hw_params'] = parse_hw(a.hw)
    print_realtime(res)
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(_finite_or_none(res), fh, indent=2)
    return 0


def _finite_or_none(o):
    """Strict JSON: NaN (no sample answered in time) becomes null."""
    if isinstance(o, dict):
        return {k: _finite_or_none(v) for k, v in o.items()}
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


if __name__ == '__main__':
    sys.exit(main())
