"""ROS-free scenario runner: emulator + WalkingController (+ odometry evaluation) in one process.

``run_scenario(scenario, out_dir)`` steps the PyBullet emulator at 1 ms, answers every sample with the walking
layer's command (lockstep, deterministic, much faster than real time), follows the scenario's timeline (velocity
commands, safety value, leg-loss reports, emulator faults) and writes to ``out_dir``:

* ``summary.json``: distance_m (ground-truth displacement along the start heading), final_pose {x, y, z, roll,
  pitch, yaw} (m, deg), max_abs_roll_deg, max_abs_pitch_deg, fell, central_stops, neighbour_overlap_steps,
  reflex_activations {stretch, search, elevator}, mean_speed_mps, plus crossing, leg-loss and detector figures,
  and ``odometry`` (crawler_odometry.evaluation.evaluate_log) when that module is installed;
* ``log.npz``: t (N,), position/velocity/effort (N, 18, JOINT_NAMES order), gt_position (N, 3),
  gt_quaternion_xyzw (N, 4), phase (N, 6), cmd (N, 3), contact_gt (N, 6), contact_est (N, 6), reflex (N, 6, 3);
* ``gait.png`` (gait diagram + attitude) and ``trajectory.png`` (xy path, height).

The odometry only consumes joint samples, so with ``odometry_mode='process'`` it runs in a second process
(``OdometryProcess``) fed blocks of ``ODOMETRY_BLOCK_STEPS`` samples while the emulator and the walking layer
step: with a free core the evaluation then costs little more than its last block. ``odometry_mode='inline'``
evaluates the finished log in this process; the default 'auto' takes 'process' only when a core is free
(``choose_odometry_mode``). All give the same summary and files
(tests/test_batch_parallel.py). The loop itself keeps only what the log needs per step (rows of preallocated
arrays, the base pose straight from PyBullet); the fall test runs on the logged attitude afterwards.

Scenario files: ``params/scenarios/NAME.yaml`` (see README). Overrides (``--set``): the shorthands
``reflexes=on|off``, ``safety_value=0|1``, ``cog_shift=on|off``, ``stiffness_factor=X``, ``duration_s=X``, and
dotted keys into the scenario: ``walking.reflexes.stretch_speed_mps=0.05``, ``hw_sim.torque_noise_std_nm=0.01``,
``terrain.height_m=-0.05``.
"""
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from crawler_walking.gait_kernel import count_neighbour_overlaps

SHORTHANDS = ('reflexes', 'safety_value', 'cog_shift', 'stiffness_factor', 'duration_s')


# --------------------------------------------------------------------------- scenario files
def scenario_dir() -> Path:
    from crawler_description.paths import params_dir
    return params_dir() / 'scenarios'


def list_scenarios():
    return sorted(p.stem for p in scenario_dir().glob('*.yaml'))


def load_scenario(name_or_path) -> dict:
    p = Path(name_or_path)
    if not p.suffix:
        p = scenario_dir() / f'{name_or_path}.yaml'
    if not p.is_file():
        raise FileNotFoundError(f'scenario {name_or_path!r} not found ({p}); known: {", ".join(list_scenarios())}')
    with open(p) as f:
        sc = yaml.safe_load(f) or {}
    sc.setdefault('name', p.stem)
    return sc


def _parse_value(text):
    t = str(text).strip()
    low = t.lower()
    if low in ('on', 'true', 'yes'):
        return True
    if low in ('off', 'false', 'no'):
        return False
    try:
        return yaml.safe_load(t)
    except yaml.YAMLError:
        return t


def parse_overrides(items) -> dict:
    """['a.b=1', 'reflexes=off'] -> {'a.b': 1, 'reflexes': False}"""
    out = {}
    for it in items or ():
        if '=' not in it:
            raise ValueError(f'override {it!r}: expected key=value')
        k, v = it.split('=', 1)
        out[k.strip()] = _parse_value(v)
    return out


def apply_overrides(scenario: dict, overrides) -> dict:
    sc = copy.deepcopy(scenario)
    if isinstance(overrides, (list, tuple)):
        overrides = parse_overrides(overrides)
    for key, value in (overrides or {}).items():
        if key == 'reflexes':
            sc['reflexes'] = bool(value) if not isinstance(value, dict) else value
        elif key == 'safety_value':
            sc['safety_value'] = bool(int(value))
        elif key == 'cog_shift':
            sc.setdefault('walking', {}).setdefault('leg_loss', {})['apply_cog_shift'] = bool(value)
        elif key == 'stiffness_factor':
            sc.setdefault('walking', {}).setdefault('leg_loss', {})['stiffness_factor'] = float(value)
        elif key == 'duration_s':
            sc['duration_s'] = float(value)
        elif '.' in key:
            parts = key.split('.')
            d = sc
            for p in parts[:-1]:
                d = d.setdefault(p, {})
                if not isinstance(d, dict):
                    raise ValueError(f'override {key!r}: {p!r} is not a section')
            d[parts[-1]] = value
        elif key in ('name', 'terrain', 'commands', 'leg_loss', 'faults'):
            raise ValueError(f'override {key!r}: edit the scenario file instead')
        else:
            sc[key] = value
    return sc


def scenario_walking_params(sc: dict) -> dict:
    """The walking-layer parameter dict for a scenario: params/walking.yaml, then the scenario's ``walking``
    section, then its reflex and safety settings."""
    from crawler_walking.controller import _deep_update, load_walking_params
    P = load_walking_params()
    _deep_update(P, sc.get('walking') or {})
    P.setdefault('commands', {})['timeout_s'] = 0.0     # the timeline is the command source
    ref = sc.get('reflexes', True)
    if isinstance(ref, dict):
        P.setdefault('reflexes', {}).update({f'{k}_enabled': bool(v) for k, v in ref.items()})
    else:
        P.setdefault('reflexes', {}).update({f'{k}_enabled': bool(ref) for k in ('stretch', 'search', 'elevator')})
    if 'safety_value' in sc:
        P.setdefault('safety', {})['safety_value'] = bool(sc['safety_value'])
    return P


# --------------------------------------------------------------------------- odometry in a second process
ODOMETRY_MODES = ('auto', 'process', 'inline')
ODOMETRY_BLOCK_STEPS = 250          # joint samples per message to the odometry process
_STREAMED = ('t', 'position', 'velocity', 'effort')     # what the estimator consumes, sent while the loop runs


def _concat_runs(parts):
    """Join the per-block outputs of ``run_estimator`` (same estimator object throughout) into the output
    of one call over the whole log: per-sample arrays concatenated, the update time averaged over samples."""
    if len(parts) == 1:
        return parts[0]
    out = {}
    n = [len(p['t']) for p in parts]
    for key, last in parts[-1].items():
        if key == 'update_time_us':
            out[key] = float(sum(p[key] * k for p, k in zip(parts, n)) / max(sum(n), 1))
        elif isinstance(last, np.ndarray) and all(isinstance(p.get(key), np.ndarray) and len(p[key]) == k
                                                     for p, k in zip(parts, n)):
            out[key] = np.concatenate([p[key] for p in parts])
        else:
            out[key] = last
    return out


def _evaluate_with_run(log, run, out_dir):
    """``crawler_odometry.evaluation.evaluate_log`` on an estimator run computed beforehand (block by block)."""
    from crawler_odometry.evaluation import evaluate_log
    return evaluate_log(log, out_dir=out_dir, run=run)


def _preload_plotting():
    """Import matplotlib (Agg) while the first blocks are still on their way: the evaluation's plots at the
    end then do not pay the import (the runner waits for that tail)."""
    import os
    os.environ.setdefault('MPLBACKEND', 'Agg')
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot  # noqa: F401
    except Exception:       # the evaluation reports its own plotting errors
        pass


def _odometry_process_main(blocks, results):
    """Entry point of the odometry process: ('block', {t, position, velocity, effort}) messages are run
    through one LegOdometry as they arrive; ('finish', rest of the log, out_dir) evaluates and answers."""
    try:
        from crawler_odometry.estimator import LegOdometry
        from crawler_odometry.evaluation import run_estimator
        odo = LegOdometry()
        _preload_plotting()
        parts, streamed = [], []
        while True:
            msg = blocks.get()
            if msg[0] == 'block':
                parts.append(run_estimator(msg[1], odometry=odo))
                streamed.append(msg[1])
            elif msg[0] == 'finish':
                _, rest, out_dir = msg
                log = dict(rest)
                if not streamed:
                    raise ValueError('empty log: no joint samples to evaluate')
                for key in _STREAMED:
                    log[key] = np.concatenate([b[key] for b in streamed])
                run = _concat_runs(parts)
                results.put(('ok', _jsonable(_evaluate_with_run(log, run, out_dir))))
                return
            else:
                return                      # 'stop': the run was abandoned
    except Exception as e:                  # reported in summary['odometry'], the walking result stays valid
        results.put(('error', f'{type(e).__name__}: {e}'))


def choose_odometry_mode() -> str:
    """'process' when the machine has spare CPU (1-min load average below the number of cores), else
    'inline': the odometry process only gains where it does not take CPU time from the emulator + walking loop.
    Measured on 2 cores, flat_forward 8 s: load 1.5: process 1.7x, inline 1.4x real time; load 2.5 (the other
    core busy): process 1.3x, inline 1.4x."""
    import os
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:         # not available on this platform
        return 'process' if cores >= 2 else 'inline'
    return 'process' if cores >= 2 and load < cores else 'inline'


class OdometryProcess:
    """The leg odometry evaluation of a batch run in a second process (2 cores: it runs while the emulator
    and the walking layer step). The odometry only consumes joint samples, so it is fed blocks of
    ``block_steps`` samples through a queue (no per-step message, sending never blocks the loop) and gives
    the same result as ``evaluate_log`` on the whole log afterwards (tests/test_batch_parallel.py)."""

    def __init__(self, log, block_steps=ODOMETRY_BLOCK_STEPS):
        import multiprocessing as mp
        import threading
        # fork: the child starts at once and needs no re-import of the caller's __main__ (spawn re-runs an
        # unguarded script); only from a single-threaded process, before the emulator exists (run_scenario)
        safe_fork = threading.active_count() == 1 and 'fork' in mp.get_all_start_methods()
        ctx = mp.get_context('fork' if safe_fork else 'spawn')
        self._log = log
        self.block_steps = int(block_steps)
        self._sent = 0
        self._blocks = ctx.Queue()
        self._results = ctx.Queue()
        self._proc = ctx.Process(target=_odometry_process_main, args=(self._blocks, self._results),
                                 name='crawler-batch-odometry', daemon=True)
        self._proc.start()

    def feed(self, n_done):
        """Rows [sent, n_done) of the log are complete: send them once a block is full."""
        if n_done - self._sent >= self.block_steps:
            self._send(n_done)

    def _send(self, upto):
        a, lg = self._sent, self._log
        self._blocks.put(('block', {k: lg[k][a:upto].copy() for k in _STREAMED}))
        self._sent = upto

    def finish(self, out_dir):
        """The log is complete: send its last rows and the rest of it (ground truth, ...); the evaluation
        (metrics, TUM files, plots in ``out_dir``) then runs in the odometry process."""
        n = len(self._log['t'])
        if self._sent < n:
            self._send(n)
        self._blocks.put(('finish', {k: v for k, v in self._log.items() if k not in _STREAMED}, str(out_dir)))

    def result(self, timeout_s=None) -> dict:
        """Wait for the evaluation -> the evaluate_log result (or {'error': why}); the process is ended.
        Default timeout: 10 min plus 2 ms per sample (the estimator needs well under 1 ms per sample)."""
        import queue
        if timeout_s is None:
            timeout_s = 600.0 + 2e-3 * len(self._log['t'])
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                try:
                    status, value = self._results.get(timeout=0.5)
                    return value if status == 'ok' else {'error': value}
                except queue.Empty:
                    if not self._proc.is_alive():
                        return {'error': f'odometry process ended (exit code {self._proc.exitcode}) without a result'}
                    if time.monotonic() > deadline:
                        return {'error': f'odometry process gave no result within {timeout_s:.0f} s'}
        finally:
            self.close()

    def close(self):
        if self._proc.is_alive():
            try:
                self._blocks.put(('stop',))
            except (ValueError, OSError):
                pass
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=2.0)
        for q in (self._blocks, self._results):
            q.close()
            q.cancel_join_thread()      # the process has ended: nothing left to deliver


# --------------------------------------------------------------------------- runner
def _timeline(items, key='t_s'):
    return sorted(items or [], key=lambda e: float(e.get(key, 0.0)))


def _rpy_deg(quat_xyzw):
    from scipy.spatial.transform import Rotation
    return Rotation.from_quat(quat_xyzw).as_euler('xyz', degrees=True)


def run_scenario(scenario: dict, out_dir, overrides=None, progress=True, plots=True, save_log=True,
                 odometry=True, odometry_mode='auto') -> dict:
    """Run one scenario (see the module docstring). ``odometry``: evaluate the leg odometry against ground
    truth; ``odometry_mode``: 'process' (a second process fed blocks of samples while the loop runs, falling
    back to 'inline' where no child process can be started), 'inline' (after the loop, in this process) or
    'auto' (default: 'process' when a core is free, see ``choose_odometry_mode``). All give the same
    summary['odometry']."""
    import importlib.util
    from crawler_hw_sim.emulator import DT_S, Emulator
    from crawler_walking.controller import WalkingController
    if odometry_mode not in ODOMETRY_MODES:
        raise ValueError(f'odometry_mode = {odometry_mode!r}: expected one of {ODOMETRY_MODES}')
    sc = apply_overrides(scenario, overrides)
    name = sc.get('name', 'scenario')
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duration = float(sc.get('duration_s', 30.0))
    terrain = dict(sc.get('terrain') or {'type': 'flat'})
    n = int(round(duration / DT_S))
    log = {k: np.zeros(s) for k, s in (('t', (n,)), ('position', (n, 18)), ('velocity', (n, 18)),
                                       ('effort', (n, 18)), ('gt_position', (n, 3)),
                                       ('gt_quaternion_xyzw', (n, 4)), ('phase', (n, 6)), ('cmd', (n, 3)),
                                       ('contact_gt', (n, 6)), ('contact_est', (n, 6)),
                                       ('reflex', (n, 6, 3)), ('cmd_requested', (n, 3)))}
    odo_proc = None
    evaluate = odometry and importlib.util.find_spec('crawler_odometry.evaluation') is not None
    if odometry_mode == 'auto':
        odometry_mode = choose_odometry_mode()
    if evaluate and odometry_mode == 'process' and n > 0:
        try:
            odo_proc = OdometryProcess(log)
        except (AssertionError, OSError, RuntimeError):   # e.g. inside a daemonic pool worker: no children
            odo_proc = None
    emu = None
    try:
        emu = Emulator(params=dict(sc.get('hw_sim') or {}), terrain=terrain)
        wparams = scenario_walking_params(sc)
        wc = WalkingController(params=wparams)
        wc.set_safety_value(bool(wparams.get('safety', {}).get('safety_value', True)))
        queues = _event_queues(sc)
        wall, fell_at, yaw0, p0, emu_stats = _loop(emu, wc, queues, log, n, name, duration, progress, odo_proc)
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
            summary['odometry'] = _jsonable(evaluate_log(log, out_dir=str(out)))
        except Exception as e:      # the walking result stays valid; say why odometry is missing
            summary['odometry'] = {'error': f'{type(e).__name__}: {e}'}
    with open(out / 'summary.json', 'w') as f:
        json.dump(_jsonable(summary), f, indent=2)
    if progress:
        print(f'[{name}] done: distance {summary["distance_m"]:.3f} m, fell {summary["fell"]}, '
              f'wall {wall:.1f} s ({duration / max(wall, 1e-9):.1f}x real time)', file=sys.stderr, flush=True)
    return summary


def _event_queues(sc):
    """[(kind, entries sorted by t_s)] in the order the kinds are applied within one step."""
    return [('command', _timeline(sc.get('commands') or [{'t_s': 0.0}])), ('leg_loss', _timeline(sc.get('leg_loss'))),
            ('fault', _timeline(sc.get('faults'))), ('safety', _timeline(sc.get('safety_events')))]


def _apply_event(kind, e, wc, emu):
    if kind == 'command':
        requested = (float(e.get('vx_mps', 0.0)), float(e.get('vy_mps', 0.0)),
                     math.radians(float(e.get('wz_dps', 0.0))))
        wc.set_command(*requested)
        return requested
    if kind == 'leg_loss':
        wc.set_leg_loss(tuple(e.get('lost') or ()))
    elif kind == 'fault':
        f = dict(e)
        f.pop('t_s')
        fk = f.pop('kind')
        if fk == 'clear':
            emu.clear_faults(f.get('leg'))
        else:
            emu.inject_fault(fk, f.pop('leg'), f.pop('joint', None), **f)
    else:
        wc.set_safety_value(bool(e['value']))
    return None


def _base_pose_reader(emu):
    """() -> (position, quaternion_xyzw) of the base: straight from PyBullet (the 3 us call) when the emulator
    exposes its body and client, else through ``ground_truth()`` (which also builds velocities and angles)."""
    body, cid = getattr(emu, 'body', None), getattr(emu, '_cid', None)
    if body is not None and cid is not None:
        import pybullet
        get = pybullet.getBasePositionAndOrientation
        return lambda: get(body, physicsClientId=cid)

    def via_ground_truth():
        gt = emu.ground_truth()
        return gt['position'], gt['quaternion_xyzw']
    return via_ground_truth


def _loop(emu, wc, queues, log, n, name, duration, progress, odo_proc):
    """The 1 ms lockstep loop: timeline events, walking step, log row, emulator step."""
    t0_wall = time.time()
    sample = emu.reset()
    wc.reset(sample)
    gt0 = emu.ground_truth()
    yaw0 = math.radians(_rpy_deg(gt0['quaternion_xyzw'])[2])
    p0 = np.asarray(gt0['position'], float)
    base_pose = _base_pose_reader(emu)
    # row views of the preallocated log (no reshape, no dict look-up per step)
    L_t, L_pos, L_vel, L_eff = (log['t'], log['position'].reshape(n, 6, 3), log['velocity'].reshape(n, 6, 3),
                                log['effort'].reshape(n, 6, 3))
    L_gp, L_gq, L_ph, L_cmd, L_req = (log['gt_position'], log['gt_quaternion_xyzw'], log['phase'], log['cmd'],
                                      log['cmd_requested'])
    L_cgt, L_cest, L_rx = log['contact_gt'], log['contact_est'], log['reflex']
    foot_contacts = emu.foot_contacts
    reflexes = wc.reflexes
    heads = [0] * len(queues)        # next entry of each queue

    def next_due():
        return min((float(q[h].get('t_s', 0.0)) for (_, q), h in zip(queues, heads) if h < len(q)),
                   default=math.inf)
    next_ev = next_due()
    requested = (0.0, 0.0, 0.0)
    next_report = 5.0
    for k in range(n):
        t = sample.stamp_s
        if next_ev <= t + 1e-9:          # the queues are only looked at when an entry is due
            for qi, (kind, q) in enumerate(queues):
                while heads[qi] < len(q) and float(q[heads[qi]].get('t_s', 0.0)) <= t + 1e-9:
                    r = _apply_event(kind, q[heads[qi]], wc, emu)
                    if r is not None:
                        requested = r
                    heads[qi] += 1
            next_ev = next_due()
        cmd = wc.step(sample)
        L_t[k] = t
        L_pos[k] = sample.position
        L_vel[k] = sample.velocity
        L_eff[k] = sample.effort
        L_gp[k], L_gq[k] = base_pose()
        L_ph[k] = wc.out.phase
        L_cmd[k] = wc.applied
        L_req[k] = requested
        L_cgt[k] = foot_contacts()
        L_cest[k] = wc.contact.support
        rx = wc.reflex_output
        r = L_rx[k]
        r[:, 0] = rx.stretch_active | (reflexes.ext > 1e-4)
        r[:, 1] = rx.search_active
        r[:, 2] = rx.elevator_active
        sample = emu.step(cmd)
        if odo_proc is not None:
            odo_proc.feed(k + 1)
        if progress and t >= next_report:
            next_report += 5.0
            d = float(np.dot(L_gp[k, :2] - p0[:2], [math.cos(yaw0), math.sin(yaw0)]))
            print(f'[{name}] t = {t:5.1f}/{duration:.0f} s  distance {d:+.3f} m  '
                  f'(wall {time.time() - t0_wall:.1f} s)', file=sys.stderr, flush=True)
    wall = time.time() - t0_wall
    return wall, _fell_at(log), yaw0, p0, dict(emu.stats)


def _fell_at(log):
    """Time of the first sample with |roll| or |pitch| above 50 deg (None: it did not fall)."""
    if len(log['t']) == 0:
        return None
    rpy = _rpy_deg(log['gt_quaternion_xyzw'])
    over = np.flatnonzero((np.abs(rpy[:, 0]) > 50.0) | (np.abs(rpy[:, 1]) > 50.0))
    return float(log['t'][over[0]]) if over.size else None


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.bool_, bool)):
        return bool(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    return o


def _interval_stats(t, rpy, yaw_unwrapped, t_a, t_b):
    m = (t >= t_a) & (t < t_b)
    if m.sum() < 10:
        return None
    tt = t[m]
    yaw = yaw_unwrapped[m]
    rate = float(np.polyfit(tt, yaw, 1)[0]) if tt[-1] > tt[0] else 0.0
    roll, pitch = rpy[m, 0], rpy[m, 1]
    return {'t_from_s': float(t_a), 't_to_s': float(t_b), 'yaw_drift_dps': rate,
            'pitch_min_deg': float(pitch.min()), 'pitch_max_deg': float(pitch.max()),
            'roll_min_deg': float(roll.min()), 'roll_max_deg': float(roll.max()),
            'pitch_amplitude_deg': float(np.percentile(pitch, 98) - np.percentile(pitch, 2)),
            'roll_amplitude_deg': float(np.percentile(roll, 98) - np.percentile(roll, 2))}


def summarize(sc, log, wc, yaw0, p0, fell_at, wall) -> dict:
    t = log['t']
    pos = log['gt_position']
    rpy = _rpy_deg(log['gt_quaternion_xyzw'])
    yaw_u = np.degrees(np.unwrap(np.radians(rpy[:, 2])))
    heading = np.array([math.cos(yaw0), math.sin(yaw0)])
    disp = pos[-1, :2] - p0[:2]
    dist = float(np.dot(disp, heading))
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    skip = t >= min(1.0, 0.1 * duration)     # the first second: start-up transients of the gait
    phase = log['phase']
    counts = wc.counters
    stance_durations = []
    for i in range(6):
        s = (phase[:, i] == 0).astype(int)
        edges = np.flatnonzero(np.diff(s))
        for a, b in zip(edges[:-1], edges[1:]):
            if s[a + 1] == 1:
                stance_durations.append(t[b] - t[a])
    cstop_steps = int(0)
    summary = {
        'scenario': sc.get('name'),
        'duration_s': duration,
        'distance_m': dist,
        'lateral_m': float(np.dot(disp, [-heading[1], heading[0]])),
        'final_pose': {'x': float(pos[-1, 0]), 'y': float(pos[-1, 1]), 'z': float(pos[-1, 2]),
                       'roll': float(rpy[-1, 0]), 'pitch': float(rpy[-1, 1]), 'yaw': float(rpy[-1, 2])},
        'yaw_change_deg': float(yaw_u[-1] - yaw_u[0]),
        'max_abs_roll_deg': float(np.abs(rpy[skip, 0]).max()),
        'max_abs_pitch_deg': float(np.abs(rpy[skip, 1]).max()),
        'fell': fell_at is not None,
        'fell_at_s': fell_at,
        'central_stops': int(counts['central_stop']),
        'neighbour_overlap_steps': count_neighbour_overlaps(phase),
        'reflex_activations': dict(wc.reflexes.activations),
        'mean_speed_mps': dist / duration if duration > 0 else 0.0,
        'needs_higher_level': bool(wc.reflex_output.needs_higher_level),
        'stance_duration_mean_s': float(np.mean(stance_durations)) if stance_durations else None,
        'stance_duration_cv': (float(np.std(stance_durations) / np.mean(stance_durations))
                               if len(stance_durations) > 2 else None),
        'swing_count': int(np.sum(np.diff((phase == 1).astype(int), axis=0) == 1)),
        'safety_value': bool(wc.safety_value),
        'reflexes': dict(zip(('stretch', 'search', 'elevator'), wc.reflexes_configured)),
        'detected_lost': list(wc.detected_lost),
        'leg_loss_detections': list(wc.detection_log),
        # largest persistence score of the failure detector (s; it declares a leg failed above persist_time_s)
        'failure_detection_max_score_s': float(wc.detector.max_score.max()),
        'events': {k: int(v) for k, v in counts.items()},
        'contact_agreement': float(np.mean(log['contact_est'][skip] == log['contact_gt'][skip])),
        'wall_time_s': wall,
        'real_time_factor': duration / max(wall, 1e-9),
    }
    terr = sc.get('terrain') or {}
    if terr.get('type') in ('step', 'slope'):
        edge = float(terr.get('distance_m', 0.3))
        # Crossed: the whole robot (hind feet ~0.17 m behind the body centre) is past the edge.
        summary['edge_distance_m'] = edge
        summary['crossed'] = bool(pos[-1, 0] > edge + 0.2)
    elif terr.get('type') == 'fig6_12_course':
        from crawler_hw_sim.terrain import course_completed
        summary['crossed'] = course_completed(terr, pos[-1])
    ll = _timeline(sc.get('leg_loss'))
    if ll:
        t_loss = float(ll[0]['t_s'])
        t_rec = float(ll[1]['t_s']) if len(ll) > 1 else float(t[-1])
        # leave the first 5 s after the loss out: the adapted gait emerges within 5-15 s (sec. 5.2)
        summary['leg_loss'] = {
            'lost': list(ll[0].get('lost') or ()),
            'before': _interval_stats(t, rpy, yaw_u, 5.0, t_loss),
            'during': _interval_stats(t, rpy, yaw_u, t_loss + 5.0, t_rec),
            'after': _interval_stats(t, rpy, yaw_u, t_rec + 5.0, float(t[-1]) + 1e-3),
        }
        m = (t >= t_loss) & (t < t_rec)
        if m.any():
            i0, i1 = np.flatnonzero(m)[[0, -1]]
            summary['leg_loss']['distance_during_m'] = float(np.dot(pos[i1, :2] - pos[i0, :2], heading))
            summary['distance_during_loss_m'] = summary['leg_loss']['distance_during_m']
    return summary


# --------------------------------------------------------------------------- plots
def plot_run(log, out, name, sc=None):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from crawler_walking.plots import draw_gait
    t = log['t']
    rpy = _rpy_deg(log['gt_quaternion_xyzw'])
    fig, ax = plt.subplots(2, 1, figsize=(11, 6), sharex=True, gridspec_kw={'height_ratios': [2, 1]})
    draw_gait(ax[0], t, log['phase'], reflex=log['reflex'],
              title=f'{name}: gait (grey = swing, red hatch = lost; dots: stretch red, search green, elevator brown)')
    ax[1].plot(t, rpy[:, 0], label='roll')
    ax[1].plot(t, rpy[:, 1], label='pitch')
    ax[1].plot(t, rpy[:, 2] - rpy[0, 2], label='yaw - yaw0')
    ax[1].set_ylabel('deg')
    ax[1].set_xlabel('t [s]')
    ax[1].legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(out) / 'gait.png', dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    p = log['gt_position']
    ax[0].plot(p[:, 0], p[:, 1])
    ax[0].plot(p[0, 0], p[0, 1], 'go')
    ax[0].plot(p[-1, 0], p[-1, 1], 'rs')
    ax[0].set_aspect('equal', adjustable='datalim')
    ax[0].set_xlabel('x [m]')
    ax[0].set_ylabel('y [m]')
    ax[0].set_title(f'{name}: ground-truth path')
    ax[1].plot(p[:, 0], p[:, 2])
    ax[1].set_xlabel('x [m]')
    ax[1].set_ylabel('z [m]')
    terr = (sc or {}).get('terrain') or {}
    if terr.get('type') == 'step':
        ax[1].axvline(float(terr.get('distance_m', 0.3)), color='gray', ls='--', label='edge')
        ax[1].legend()
    ax[1].set_title('body height over x')
    fig.tight_layout()
    fig.savefig(Path(out) / 'trajectory.png', dpi=90)
    plt.close(fig)
