#!/usr/bin/env python3
"""Where the batch runner's time goes: CPU time per simulated step of ``crawler_bringup.batch.run_scenario``
(flat_forward), split into parts, beside the raw PyBullet step (``pybullet.stepSimulation`` of the Crawler model,
thread CPU time, ``graph_modes.raw_steps``) measured in the same process right before and right after.

Each part is the exclusive thread CPU time of the public calls it names (timers wrap them; nested timed calls are
subtracted from their caller, each timer costs about 1 us):
  set-up        ``Emulator()`` (URDF), ``WalkingController()`` and the parameter files;
  reset         ``Emulator.reset`` without its physics: world build; its physics steps (settling) are counted
                under "physics, settling";
  physics       ``pybullet.stepSimulation`` in the scenario's steps (the ceiling's own call);
  emulator      ``Emulator.step`` without stepSimulation (command check, compliance law, joint state reads);
  walking       ``WalkingController.step``;
  ground truth  ``Emulator.ground_truth_into`` (base pose, foot contacts, foot states: the log's PyBullet reads);
  loop          ``run_loop`` minus all of the above (the log rows, the timeline, feeding the odometry process);
  after         summary (``summarize``: foot slip, margins), the odometry evaluation (inline, or the wait for the
                odometry process), log file and plots: the rest of the call.
The whole call's CPU time is also given, and its wall time as a real-time factor. Figures "per step" divide by
the scenario's steps; "raw" divides by the mean raw step of this process (compare across machine loads).

Usage: bench/batch_profile.py [--sim-s 2] [--odometry inline|process|off] [--plots] [--save-log] [--json FILE]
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
from benchlib import load_row, print_table, write_json  # noqa: E402

CLOCK = time.thread_time


class Timers:
    """Exclusive CPU time per name: a timed call's time minus the timed calls inside it."""

    def __init__(self):
        self.total, self.calls, self._stack = {}, {}, []

    def wrap(self, name, fn):
        def timed(*args, **kw):
            self._stack.append(0.0)
            t0 = CLOCK()
            try:
                return fn(*args, **kw)
            finally:
                dt = CLOCK() - t0
                inner = self._stack.pop()
                self.total[name] = self.total.get(name, 0.0) + dt - inner
                self.calls[name] = self.calls.get(name, 0) + 1
                if self._stack:
                    self._stack[-1] += dt
        timed.__wrapped__ = fn
        return timed


class _PhysicsModule:
    """pybullet with ``stepSimulation`` timed (name set per phase: settling or the scenario's steps)."""

    def __init__(self, module, timers):
        self.__dict__.update({k: getattr(module, k) for k in dir(module) if not k.startswith('__') and k != 'stepSimulation'})
        self._timed = {k: timers.wrap(k, module.stepSimulation) for k in ('physics, settling', 'physics')}
        self.phase = 'physics, settling'

    def stepSimulation(self, *a, **kw):
        return self._timed[self.phase](*a, **kw)


def profile(sim_s=2.0, odometry='inline', plots=False, save_log=False):
    import crawler_bringup.batch as B
    import crawler_hw_sim.emulator as EM
    import crawler_odometry.evaluation as EV
    from crawler_walking.controller import WalkingController
    from graph_modes import raw_steps
    sc = B.load_scenario('flat_forward')
    run = dict(progress=False, plots=plots, save_log=save_log, odometry=odometry != 'off',
               odometry_mode='inline' if odometry == 'off' else odometry)
    with tempfile.TemporaryDirectory() as d:      # kernels from the numba cache, first-call costs paid
        B.run_scenario(sc, d, overrides={'duration_s': 0.05}, **run)
    raw_before, _ = raw_steps(1000, rounds=4, clock=CLOCK)
    tm = Timers()
    physics = _PhysicsModule(EM.p, tm)
    patches = [(EM, 'p', physics), (EM.Emulator, '__init__', None), (EM.Emulator, 'reset', None),
               (EM.Emulator, 'step', None), (EM.Emulator, 'ground_truth_into', None),
               (EM.Emulator, 'base_pose', None), (EM.Emulator, 'foot_contacts', None),   # the log's reads before
               (EM.Emulator, 'foot_states_world', None),                              # ground_truth_into
               (WalkingController, '__init__', None), (WalkingController, 'step', None),
               (B, 'run_loop', None), (B, 'summarize', None), (B, 'plot_run', None), (EV, 'evaluate_log', None),
               (B.OdometryProcess, 'result', None), (B.np, 'savez', None)]
    names = {'__init__': 'set-up', 'reset': 'reset (world build)', 'step': None, 'ground_truth_into': 'ground truth',
             'base_pose': 'ground truth', 'foot_contacts': 'ground truth', 'foot_states_world': 'ground truth',
             'run_loop': 'loop', 'summarize': 'after: summary', 'plot_run': 'after: plots',
             'evaluate_log': 'after: odometry evaluation', 'result': 'after: odometry evaluation',
             'savez': 'after: log file'}
    saved = []
    for owner, attr, value in patches:
        if not hasattr(owner, attr):
            continue
        saved.append((owner, attr, getattr(owner, attr)))
        if value is None:
            name = names[attr] or ('walking' if owner is WalkingController else 'emulator')
            value = tm.wrap(name, getattr(owner, attr))
        setattr(owner, attr, value)
    emulator_step = EM.Emulator.step

    def step(self, *a, **kw):           # settling is over once the scenario steps
        physics.phase = 'physics'
        return emulator_step(self, *a, **kw)
    EM.Emulator.step = step
    n = int(round(sim_s * 1e3))
    try:
        with tempfile.TemporaryDirectory() as d:
            t0, c0 = time.perf_counter(), CLOCK()
            summary = tm.wrap('after: other', B.run_scenario)(sc, d, overrides={'duration_s': sim_s}, **run)
            wall, cpu = time.perf_counter() - t0, CLOCK() - c0
    finally:
        for owner, attr, value in reversed(saved):
            setattr(owner, attr, value)
    raw_after, _ = raw_steps(1000, rounds=4, clock=CLOCK)
    raw = 0.5 * (raw_before + raw_after)
    parts = {k: v / n * 1e6 for k, v in tm.total.items()}
    return {'sim_s': sim_s, 'odometry': odometry, 'plots': plots, 'save_log': save_log, 'steps': n,
            'raw_step_cpu_us': {'before': raw_before * 1e6, 'after': raw_after * 1e6},
            'parts_cpu_us_per_step': parts, 'cpu_us_per_step': cpu / n * 1e6, 'wall_s': wall,
            'whole_call_rtf': sim_s / wall, 'loop_rtf': float(summary['real_time_factor']),
            'reset_wall_s': summary.get('reset_wall_time_s'), 'raw_mean_us': raw * 1e6}


LOOP_PARTS = ('physics', 'emulator', 'walking', 'ground truth', 'loop')     # the scenario's steps
ORDER = ('set-up', 'reset (world build)', 'physics, settling', 'physics', 'emulator', 'walking', 'ground truth',
         'loop', 'after: summary', 'after: odometry evaluation', 'after: log file', 'after: plots', 'after: other')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--sim-s', type=float, default=2.0)
    ap.add_argument('--odometry', choices=('inline', 'process', 'off'), default='inline')
    ap.add_argument('--plots', action='store_true')
    ap.add_argument('--save-log', action='store_true')
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    r = profile(a.sim_s, a.odometry, a.plots, a.save_log)
    raw = r['raw_mean_us']
    rows = [load_row(), ('raw PyBullet step, thread CPU before / after',
                         f'{r["raw_step_cpu_us"]["before"]:.0f} / {r["raw_step_cpu_us"]["after"]:.0f} us')]
    per = r['parts_cpu_us_per_step']
    for k in ORDER:
        if k in per:
            rows.append((k, f'{per[k]:7.1f} us/step  ({per[k] / raw:.3f} raw steps)'))
    loop = sum(per.get(k, 0.0) for k in LOOP_PARTS)
    rows += [("the scenario's steps (" + ' + '.join(LOOP_PARTS) + ')',
              f'{loop:7.1f} us/step  ({loop / raw:.2f} raw steps; physics {100 * per.get("physics", 0) / loop:.0f} %)'),
             ('whole call, CPU of this thread', f'{r["cpu_us_per_step"]:7.1f} us/step  '
                                                f'({r["cpu_us_per_step"] / raw:.2f} raw steps)'),
             ('loop real-time factor (scenario steps)', f'{r["loop_rtf"]:.2f} x; ceiling 1 ms / raw = '
                                                        f'{1e3 / raw:.2f} x'),
             ('whole call real-time factor (wall)', f'{r["whole_call_rtf"]:.2f} x ({r["wall_s"]:.2f} s)')]
    print_table(f'batch runner, flat_forward {a.sim_s:g} sim s, odometry {a.odometry}, plots {a.plots}, '
                f'log file {a.save_log}', rows)
    write_json(a.json, r)


if __name__ == '__main__':
    main()
