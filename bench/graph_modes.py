#!/usr/bin/env python3
"""Real-time factors (sim seconds per wall second) of the whole stack outside realtime mode, side by side with
the raw PyBullet step of the same model measured in the same run (the ceiling), as ratios:

  - raw ``pybullet.stepSimulation`` of the Crawler model and ``Emulator.step`` (state read + torque law),
  - the ROS-free batch cores in one loop (Emulator + WalkingController + LegOdometry, 1 ms steps), with the
    share of each core, and the batch runner itself (``crawler_bringup.batch.run_scenario``, flat_forward),
  - the full graph as processes (crawler-bringup's specs) in lockstep and fast modes, walking 40 mm/s,
  - the full graph in one process and one executor (crawler_bringup.demo.InProcessGraph, lockstep, lossless).
Targets: batch >= 3x real time, full graph in lockstep >= 1.2x real time.

Usage: bench/graph_modes.py [--sim-s 4] [--graph-s 15] [--json FILE] [--skip-graph] [--modes lockstep] [--priority nice|fifo]
"""
import argparse
import os
import sys
import tempfile
import time


HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
for p in (ROOT, HERE):
    if p not in sys.path:
        sys.path.insert(0, p)
from benchlib import print_table, walking_controller_without_timeout, write_json  # noqa: E402  (bench/ is sys.path[0])


def raw_steps(n=2000, rounds=5, clock=time.perf_counter):
    """(raw stepSimulation s/step, Emulator.step s/step) of the same model, this process. Interleaved in
    ``rounds`` blocks so that a change of the machine's load hits both alike; the best block of each counts.
    ``clock``: e.g. ``time.thread_time`` for CPU time, which leaves out the time other jobs hold the core."""
    import pybullet as pb
    from crawler_hw_sim.emulator import Emulator
    m = max(1, n // rounds)
    emu_b, raw_b = [], []
    with Emulator() as emu:
        emu.reset()
        for _ in range(rounds):
            t0 = clock()
            for _ in range(m):
                emu.step()
            emu_b.append((clock() - t0) / m)
            t0 = clock()
            for _ in range(m):
                pb.stepSimulation(physicsClientId=emu._cid)
            raw_b.append((clock() - t0) / m)
    return min(raw_b), min(emu_b)


def batch_cores(sim_s=4.0, vx=0.04):
    """Emulator + WalkingController + LegOdometry in one loop: wall per sim second, and each core's share."""
    from crawler_hw_sim.emulator import Emulator
    from crawler_odometry.estimator import LegOdometry
    emu = Emulator(terrain={'type': 'flat'})
    wc = walking_controller_without_timeout()
    odo = LegOdometry()
    s = emu.reset()
    wc.reset(s)
    wc.set_safety_value(True)
    wc.set_command(vx, 0.0, 0.0)
    n = int(round(sim_s / emu.dt_s))
    t_w = t_o = t_e = 0.0
    pc = time.perf_counter
    t_start = pc()
    for _ in range(n):
        a = pc()
        cmd = wc.step(s)
        b = pc()
        odo.update(s)
        c = pc()
        s = emu.step(cmd)
        t_e += pc() - c
        t_w += b - a
        t_o += c - b
    wall = pc() - t_start
    x = float(emu.ground_truth()['position'][0])
    emu.close()
    return {'sim_s': sim_s, 'wall_s': wall, 'rtf': sim_s / wall,
            'us_per_step': {'emulator': t_e / n * 1e6, 'walking': t_w / n * 1e6, 'odometry': t_o / n * 1e6,
                            'total': wall / n * 1e6}, 'distance_m': x}


def batch_runner(sim_s=4.0):
    """The batch runner as users call it (no plots, no log file): its own real-time factor for the walking loop
    and the whole call including the odometry evaluation, with the odometry in a second process fed blocks of
    samples while the loop runs (``odometry_mode='process'``) and in-process after the loop ('inline'); the
    runner's default 'auto' takes 'process' only when a core is free.
    ``cpu_us_per_step``: CPU time of this process per step of the whole call (less sensitive to other jobs)."""
    from crawler_bringup.batch import load_scenario, run_scenario
    sc = load_scenario('flat_forward')
    out = {'sim_s': sim_s}
    for mode in ('process', 'inline'):
        with tempfile.TemporaryDirectory() as d:
            t0, c0 = time.perf_counter(), time.process_time()
            summ = run_scenario(sc, d, overrides={'duration_s': sim_s}, progress=False, plots=False,
                                save_log=False, odometry_mode=mode)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[mode] = {'loop_rtf': float(summ['real_time_factor']), 'total_wall_s': wall, 'total_rtf': sim_s / wall,
                     'cpu_us_per_step': cpu / (sim_s * 1e3) * 1e6,
                     'odometry_evaluated': 'odometry' in summ and 'error' not in summ['odometry']}
    out.update(out['process'])        # at the top level as in the earlier JSON layout
    return out


def graph_processes(mode, seconds=15.0, warmup=3.0, priority=None):
    """The full graph as processes in ``mode``: sim seconds per wall second from hw_sim's loop diagnostics.
    ``priority`` 'nice' / 'fifo': every thread of the three processes to nice -10 (and their autogroups) or
    SCHED_FIFO 5 after the start (crawler-bringup raises priorities in realtime mode only)."""
    from graph_realtime import Graph, loop_windows, renice, set_fifo
    # diagnostics 5x per sim second: the sim time of the window edges is known to 0.2 s instead of 1 s
    with Graph(mode, hw_params={'diagnostics_period_s': 0.2}) as g:
        g.wait_walking()
        raised = None
        if priority == 'nice':
            raised = {n: renice(p, -10) for n, p in g.pids.items()}
        elif priority == 'fifo':
            raised = {n: set_fifo(p) for n, p in g.pids.items()}
        g.spin(warmup)
        l0, w0, cpu0 = g.latest('hw_sim: loop'), time.perf_counter(), g.cpu()
        g.spin(seconds)
        l1, w1 = g.latest('hw_sim: loop'), time.perf_counter()
        cpu = g.cpu()
        odo, walk = g.latest('leg_odometry: state'), g.latest('walking_layer/input')
        wins = [d for _, d in loop_windows(g.diag, w0)]
    sim = float(l1['sim_time_s']) - float(l0['sim_time_s'])
    steps = sim / 1e-3
    late = float(l1['late_commands']) - float(l0['late_commands'])
    return {'mode': mode, 'priority': priority, 'raised': raised, 'sim_s': sim, 'wall_s': w1 - w0,
            'rtf': sim / (w1 - w0),
            'late_command_pct': 100.0 * late / max(steps, 1),
            'walking_answers': int(walk['commands']) if walk else None,
            'odometry_updates': int(odo['updates']) if odo else None,
            'hw_steps': int(float(l1['sim_time_s']) / 1e-3),
            'windows': len(wins), 'cpu_s': cpu,
            # CPU time per simulated step of each process over the window: less sensitive to other jobs than the
            # real-time factor (a loaded machine delays the hops between the processes, not their work)
            'cpu_us_per_step': {n: (cpu[n] - cpu0[n]) / max(steps, 1) * 1e6 for n in cpu
                                if cpu[n] is not None and cpu0[n] is not None}}


def graph_in_process(sim_s=3.0):
    """The three nodes in one process and executor (lockstep, nothing lost), as the demo runs them."""
    import rclpy
    from graph_realtime import isolated_env
    from crawler_bringup.command_script import CommandTimeline
    from crawler_bringup.demo import InProcessGraph
    isolated_env()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        tl = CommandTimeline.from_dict({'end_s': sim_s + 10, 'commands': [
            {'t': 0.0, 'safety_value': True, 'leg_loss': [], 'cmd_vel': [0.04, 0.0, 0.0]}]}, 'bench')
        g = InProcessGraph(ctx, {'type': 'flat'}, tl, None, log=lambda *_: None)
        try:
            g.wait_ready()
            g.run_until(0.5)
            t0, s0 = time.perf_counter(), g.t
            g.run_until(0.5 + sim_s)
            wall, sim = time.perf_counter() - t0, g.t - s0
            late = g.hw.loop_stats['late_commands']
        finally:
            g.close()
    finally:
        rclpy.try_shutdown(context=ctx)
    return {'sim_s': sim, 'wall_s': wall, 'rtf': sim / wall, 'late_commands': late}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--sim-s', type=float, default=4.0, help='sim seconds of the batch measurements')
    ap.add_argument('--graph-s', type=float, default=15.0, help='wall seconds per graph mode')
    ap.add_argument('--skip-graph', action='store_true', help='only the ROS-free figures')
    ap.add_argument('--modes', default='paced,lockstep,fast',
                    help='graph modes measured as processes (comma-separated, default paced,lockstep,fast)')
    ap.add_argument('--priority', choices=('nice', 'fifo'),
                    help='also measure lockstep with every graph thread at nice -10 or SCHED_FIFO 5 (needs '
                         'CAP_SYS_NICE; on a machine shared with other jobs)')
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    modes = [m for m in a.modes.split(',') if m]
    res = {'cpu_count': os.cpu_count(), 'load_avg_1min_start': os.getloadavg()[0]}
    raw_s, emu_s = raw_steps()
    res['raw_pybullet_step_us'], res['emulator_step_us'] = raw_s * 1e6, emu_s * 1e6
    ceiling = 1e-3 / raw_s
    res['ceiling_rtf'] = ceiling
    res['batch_cores'] = batch_cores(a.sim_s)
    res['batch_runner'] = batch_runner(a.sim_s)
    if not a.skip_graph:
        res['graph_in_process_lockstep'] = graph_in_process(min(a.sim_s, 3.0))
        for mode in modes:
            res[f'graph_processes_{mode}'] = graph_processes(mode, a.graph_s)
        if a.priority:
            # lockstep only: its processes take turns (about one core in all); fast mode would hand SCHED_FIFO
            # whole cores
            res['graph_processes_lockstep_raised'] = graph_processes('lockstep', a.graph_s, priority=a.priority)
    # the ceiling again at the end: the load of the machine changes during the run
    raw2, _ = raw_steps(1000)
    res['raw_pybullet_step_us_end'] = raw2 * 1e6
    res['load_avg_1min_end'] = os.getloadavg()[0]

    def row(name, rtf, extra=''):
        return (name, f'{rtf:6.2f} x real time   {rtf / ceiling * 100:5.1f} % of the raw PyBullet ceiling{extra}')
    bc, br = res['batch_cores'], res['batch_runner']
    u = bc['us_per_step']
    rows = [('raw pybullet.stepSimulation (ceiling)', f'{raw_s * 1e6:6.0f} us/step = {ceiling:.2f} x real time '
                                                     f'(end of run: {raw2 * 1e6:.0f} us)'),
            row('Emulator.step alone', 1e-3 / emu_s),
            row('batch cores (emu + walking + odometry)', bc['rtf'],
                f'   [target >= 3x: {"MET" if bc["rtf"] >= 3 else "MISSED"}]'),
            ('  per step: emulator / walking / odometry', f'{u["emulator"]:.0f} / {u["walking"]:.0f} / '
                                                           f'{u["odometry"]:.0f} us (total {u["total"]:.0f} us)'),
            row('batch runner loop (run_scenario)', br['loop_rtf']),
            row('batch runner incl. odometry evaluation', br['total_rtf'],
                f'   [odometry process; inline: {br["inline"]["total_rtf"]:.2f} x]')]
    if not a.skip_graph:
        gi = res['graph_in_process_lockstep']
        rows.append(row('graph, one process + executor, lockstep', gi['rtf'], f'   late {gi["late_commands"]}'))
        for mode in modes:
            g = res[f'graph_processes_{mode}']
            tgt = (f'   [target >= 1.5x: {"MET" if g["rtf"] >= 1.5 else "MISSED"}]' if mode == 'lockstep' else '')
            late = f'   late {g["late_command_pct"]:.1f} %' if mode != 'fast' else ''
            rows.append(row(f'graph, 3 processes, {mode}', g['rtf'], late + tgt))
            rows.append((f'  {mode}: walking answers / odometry updates / samples',
                         f'{g["walking_answers"]} / {g["odometry_updates"]} / {g["hw_steps"]}'))
            rows.append((f'  {mode}: CPU per sim step', '  '.join(f'{n} {v:.0f} us'
                                                                for n, v in g['cpu_us_per_step'].items())))
        if a.priority:
            g = res['graph_processes_lockstep_raised']
            rows.append(row(f'graph, 3 processes, lockstep, {a.priority}', g['rtf'],
                            f'   late {g["late_command_pct"]:.1f} %   [target >= 1.5x: '
                            f'{"MET" if g["rtf"] >= 1.5 else "MISSED"}] (raised: {g["raised"]})'))
    rows.append(('load average (1 min) start / end, cores',
                 f'{res["load_avg_1min_start"]:.2f} / {res["load_avg_1min_end"]:.2f}, {res["cpu_count"]}'))
    print_table('real-time factors (sim s / wall s), same run, same model', rows)
    write_json(a.json, res)
    return 0


if __name__ == '__main__':
    sys.exit(main())
