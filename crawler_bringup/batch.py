"""ROS-free scenario runner: emulator + WalkingController (+ odometry evaluation) in one process.

``run_scenario(scenario, out_dir)`` steps the PyBullet emulator at 1 ms, answers every sample with the walking
layer's command (lockstep, deterministic, much faster than real time), follows the scenario's timeline (velocity
commands, safety value, leg-loss reports, emulator faults) and writes to ``out_dir``:

* ``summary.json``: distance_m (ground-truth displacement along the start heading), final_pose {x, y, z, roll,
  pitch, yaw} (m, deg), max_abs_roll_deg, max_abs_pitch_deg, fell, central_stops, neighbour_overlap_steps,
  reflex_activations {stretch, search, elevator}, mean_speed_mps, plus crossing, leg-loss and detector figures,
  ``real_time_factor`` (sim s over the wall time of the scenario's steps, ``wall_time_s``), ``reset_wall_time_s``
  (the emulator's reset before them: world build, settling) and ``odometry``
  (crawler_odometry.evaluation.evaluate_log; its figures only with ``plots``) when that module is installed;
* ``log.npz``: t (N,), position/velocity/effort (N, 18, JOINT_NAMES order), gt_position (N, 3),
  gt_quaternion_xyzw (N, 4), phase (N, 6), cmd (N, 3), contact_gt (N, 6), contact_est (N, 6), reflex (N, 6, 3);
* ``gait.png`` (gait diagram + attitude) and ``trajectory.png`` (xy path, height).

The odometry only consumes joint samples and the walking layer's gait state, so with ``odometry_mode='process'``
it runs in a second process (``OdometryProcess``) fed blocks of ``ODOMETRY_BLOCK_STEPS`` samples while the emulator and the walking layer
step: with a free core the evaluation then costs little more than its last block. ``odometry_mode='inline'``
evaluates the finished log in this process; the default 'auto' takes 'process' only when a core is free
(``choose_odometry_mode``). All give the same summary and files
(tests/test_batch_parallel.py). The loop itself keeps only what the log needs per step (rows of preallocated
arrays, the base pose straight from PyBullet); the fall test runs on the logged attitude afterwards.

Scenario files and ``--set`` overrides: ``scenario_file`` (checked like node parameters); the loop:
``closed_loop``; the odometry process: ``odometry_process``; summary.json: ``scenario_summary``; pictures:
``scenario_plots``. The names other tools use are importable from here.
"""
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from crawler_odometry.metrics import json_safe

from .closed_loop import event_queues, new_log, run_loop
from .odometry_process import (ODOMETRY_BLOCK_STEPS, ODOMETRY_MODES, STREAMED, OdometryProcess,  # noqa: F401
                               choose_odometry_mode, concat_runs)
from .scenario_file import (MAX_DURATION_S, SHORTHANDS, apply_overrides, check_scenario,  # noqa: F401
                            list_scenarios, load_scenario, parse_overrides, scenario_dir, scenario_walking_params)
from .scenario_plots import plot_run
from .scenario_summary import count_neighbour_overlaps, summarize  # noqa: F401

DEFAULT_DURATION_S = 30.0


def run_scenario(scenario: dict, out_dir, overrides=None, progress=True, plots=True, save_log=True,
                 odometry=True, odometry_mode='auto') -> dict:
    """Run one scenario (see the module docstring). ``odometry``: evaluate the leg odometry against ground
    truth; ``odometry_mode``: 'process' (a second process fed blocks of samples while the loop runs, falling
    back to 'inline' where no child process can be started), 'inline' (after the loop, in this process) or
    'auto' (default: 'process' when a core is free, see ``choose_odometry_mode``). All give the same
    summary['odometry']."""
    from crawler_hw_sim.emulator import DT_S, Emulator
    from crawler_walking.controller import WalkingController
    if odometry_mode not in ODOMETRY_MODES:
        raise ValueError(f'odometry_mode = {odometry_mode!r}: expected one of {ODOMETRY_MODES}')
    sc = check_scenario(apply_overrides(scenario, overrides), f"scenario {scenario.get('name', '')}".strip())
    name = sc.get('name', 'scenario')
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duration = float(sc.get('duration_s', DEFAULT_DURATION_S))
    terrain = dict(sc.get('terrain') or {'type': 'flat'})
    n = int(round(duration / DT_S))
    log = new_log(n)
    odo_proc = None
    evaluate = odometry and importlib.util.find_spec('crawler_odometry.evaluation') is not None
    if odometry_mode == 'auto':
        odometry_mode = choose_odometry_mode()
    if evaluate and odometry_mode == 'process' and n > 0:
        try:
            odo_proc = OdometryProcess(log, plots=plots)
        except (AssertionError, OSError, RuntimeError):   # e.g. inside a daemonic pool worker: no children
            odo_proc = None
    emu = None
    try:
        emu = Emulator(params=dict(sc.get('hw_sim') or {}), terrain=terrain)
        wparams = scenario_walking_params(sc)
        wc = WalkingController(params=wparams)
        wc.set_safety_value(bool(wparams.get('safety', {}).get('safety_value', True)))
        queues = event_queues(sc)
        wall, reset_wall, fell_at, yaw0, p0, emu_stats = run_loop(emu, wc, queues, log, n, name, duration, progress,
                                                                  odo_proc, float(sc.get('joint_stiffness_factor', 1.0)))
    except BaseException:
        if odo_proc is not None:
            odo_proc.close()
        raise
    finally:
        if emu is not None:
            emu.close()
    if odo_proc is not None:
        odo_proc.finish(out)        # the evaluation runs while this process summarizes, writes and plots
    summary = summarize(sc, log, wc, yaw0, p0, fell_at, wall)
    summary['reset_wall_time_s'] = reset_wall
    summary['emulator'] = {k: (float(v) if isinstance(v, (float, np.floating)) else int(v))
                           for k, v in emu_stats.items()}
    if save_log:
        np.savez(out / 'log.npz', **log)
    if plots:
        plot_run(log, out, name, sc)
    if odo_proc is not None:
        summary['odometry'] = odo_proc.result()
    elif evaluate:
        try:
            from crawler_odometry.evaluation import evaluate_log
            summary['odometry'] = json_safe(evaluate_log(log, out_dir=str(out), plots=plots))
        except Exception as e:      # the walking result stays valid; say why odometry is missing
            summary['odometry'] = {'error': f'{type(e).__name__}: {e}'}
    with open(out / 'summary.json', 'w') as f:
        json.dump(json_safe(summary), f, indent=2)
    if progress:
        print(f'[{name}] done: distance {summary["distance_m"]:.3f} m, fell {summary["fell"]}, '
              f'wall {wall:.1f} s ({duration / max(wall, 1e-9):.1f}x real time)', file=sys.stderr, flush=True)
    return summary
