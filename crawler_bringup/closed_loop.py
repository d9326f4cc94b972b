"""The closed loop of the batch runner, ROS-free: the PyBullet emulator stepped at 1 ms, every sample answered by
the walking controller's command (lockstep, deterministic), the scenario's timeline (velocity commands, leg-loss
reports, emulator faults, safety value) applied when due, one log row per step."""
import math
import sys
import time

import numpy as np


def timeline(items, key='t_s'):
    return sorted(items or [], key=lambda e: float(e.get(key, 0.0)))


def rpy_deg(quat_xyzw):
    from scipy.spatial.transform import Rotation
    return Rotation.from_quat(quat_xyzw).as_euler('xyz', degrees=True)


def event_queues(sc):
    """[(kind, entries sorted by t_s)] in the order the kinds are applied within one step."""
    return [('command', timeline(sc.get('commands') or [{'t_s': 0.0}])), ('leg_loss', timeline(sc.get('leg_loss'))),
            ('fault', timeline(sc.get('faults'))), ('safety', timeline(sc.get('safety_events')))]


def apply_event(kind, e, wc, emu):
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


# What the log holds per step (shape after the step count); the columns of the joint arrays are JOINT_NAMES.
LOG_FIELDS = (('t', ()), ('position', (18,)), ('velocity', (18,)), ('effort', (18,)), ('gt_position', (3,)),
              ('gt_quaternion_xyzw', (4,)), ('phase', (6,)), ('cmd', (3,)), ('contact_gt', (6,)),
              ('contact_est', (6,)), ('reflex', (6, 3)), ('cmd_requested', (3,)),
              ('foot_position', (6, 3)), ('foot_velocity', (6, 3)))     # PyBullet foot ground truth (foot_slip.py)


def reflex_row(reflexes, row):
    """Write the log's reflex flags of the last step, (6, 3) stretch / search / elevator, into ``row``: the
    ``ReflexOutput`` flags (the stretch one also while the leg is still extended), read from the reflexes' state
    arrays instead of building that object (10-15 us per step). tests/test_batch_log.py holds both equal."""
    row[:, 0] = reflexes.stretch_active | (reflexes.ext > 1e-4)
    row[:, 1] = reflexes.kernel_arrays()[1][2]          # the kernel's search_active result
    row[:, 2] = reflexes.elevator_active


def new_log(n: int) -> dict:
    """The preallocated log of n steps (zeros)."""
    return {k: np.zeros((n,) + shape) for k, shape in LOG_FIELDS}


def run_loop(emu, wc, queues, log, n, name, duration, progress, odo_proc, stiffness_factor=1.0):
    """The 1 ms lockstep loop: timeline events, walking step, log row, emulator step. ``stiffness_factor``
    scales every commanded joint stiffness (scenario key ``joint_stiffness_factor``: the thesis' medium and
    doubled stiffness settings of ch. 6).
    -> (wall time s of the scenario's n steps, wall time s of the emulator's reset before them (world build and
    settling), fall time or None, start yaw rad, start position, emulator statistics)."""
    t0_wall = time.time()
    sample = emu.reset()
    wc.reset(sample)
    gt0 = emu.ground_truth()
    yaw0 = math.radians(rpy_deg(gt0['quaternion_xyzw'])[2])
    p0 = np.asarray(gt0['position'], float)
    # row views of the preallocated log (no reshape, no dict look-up per step)
    log_t = log['t']
    log_position, log_velocity, log_effort = (log[k].reshape(n, 6, 3) for k in ('position', 'velocity', 'effort'))
    log_base_position, log_base_quaternion = log['gt_position'], log['gt_quaternion_xyzw']
    log_phase, log_applied, log_requested = log['phase'], log['cmd'], log['cmd_requested']
    log_contact_true, log_contact_estimated, log_reflex = log['contact_gt'], log['contact_est'], log['reflex']
    log_foot_position, log_foot_velocity = log['foot_position'], log['foot_velocity']
    ground_truth_into = emu.ground_truth_into
    heads = [0] * len(queues)        # next entry of each queue

    def next_due():
        return min((float(q[h].get('t_s', 0.0)) for (_, q), h in zip(queues, heads) if h < len(q)),
                   default=math.inf)
    next_event_s = next_due()
    requested = (0.0, 0.0, 0.0)
    next_report = 5.0
    t0_steps = time.time()             # after the emulator's reset (world build, settling): the scenario's steps
    for k in range(n):
        t = sample.stamp_s
        if next_event_s <= t + 1e-9:          # the queues are only looked at when an entry is due
            for qi, (kind, q) in enumerate(queues):
                while heads[qi] < len(q) and float(q[heads[qi]].get('t_s', 0.0)) <= t + 1e-9:
                    r = apply_event(kind, q[heads[qi]], wc, emu)
                    if r is not None:
                        requested = r
                    heads[qi] += 1
            next_event_s = next_due()
        cmd = wc.step(sample)
        if stiffness_factor != 1.0:
            cmd.stiffness = cmd.stiffness * stiffness_factor
        log_t[k] = t
        log_position[k] = sample.position
        log_velocity[k] = sample.velocity
        log_effort[k] = sample.effort
        ground_truth_into(log_base_position[k], log_base_quaternion[k], log_contact_true[k], log_foot_position[k],
                          log_foot_velocity[k])
        # the walking layer's state after its step, read from its state arrays (the lazily built result objects
        # wc.out / wc.reflex_output would cost 30-50 us per step to build)
        log_phase[k] = wc.coord.phase
        log_applied[k] = wc.applied
        log_requested[k] = requested
        log_contact_estimated[k] = wc.contact.support
        reflex_row(wc.reflexes, log_reflex[k])
        sample = emu.step(cmd)
        if odo_proc is not None:
            odo_proc.feed(k + 1)
        if progress and t >= next_report:
            next_report += 5.0
            d = float(np.dot(log_base_position[k, :2] - p0[:2], [math.cos(yaw0), math.sin(yaw0)]))
            print(f'[{name}] t = {t:5.1f}/{duration:.0f} s  distance {d:+.3f} m  '
                  f'(wall {time.time() - t0_wall:.1f} s)', file=sys.stderr, flush=True)
    wall = time.time() - t0_steps
    return wall, t0_steps - t0_wall, fell_at(log), yaw0, p0, dict(emu.stats)


def fell_at(log):
    """Time of the first sample with |roll| or |pitch| above 50 deg (None: it did not fall)."""
    if len(log['t']) == 0:
        return None
    rpy = rpy_deg(log['gt_quaternion_xyzw'])
    over = np.flatnonzero((np.abs(rpy[:, 0]) > 50.0) | (np.abs(rpy[:, 1]) > 50.0))
    return float(log['t'][over[0]]) if over.size else None
