"""Evaluation of the leg odometry against ground truth (what Tables 6.1/6.2 and Fig. 6.3/6.4 report).

``evaluate_log(log)`` runs the estimator over the recorded joint states (the same ``LegOdometry.update`` the node
calls), expresses the ground truth in the odometry's start frame (gravity-aligned body frame at the start: the
ground-truth start position and yaw removed) and reports, for stage 1 alone and for the fused estimate:
- over the whole run: the measures of ``crawler_odometry.metrics.segment_errors`` (endpoint error in % of the
  smoothed ground-truth path, relative error over every 0.5 m, yaw error per 90 deg turned, pitch/roll rms, z);
- checkpoints at 0.5/1.0/1.5 m travelled in x of the start frame (Table 6.1) and at |yaw| = 30/60/90 deg (Table 6.2);
and, with ``out_dir``, writes TUM trajectories (for ``evo``), a markdown table, metrics JSON and plots.
"""
import json
import math
import os
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from crawler_msgs_py.layout import GAIT_GLOBAL_FIELDS, GAIT_LEG_FIELDS, GAIT_STATE_LENGTH, JointSample

from .estimator import LegOdometry
from .metrics import euler_angles, ground_truth_in_start_frame, json_safe, segment_errors, smoothed_path, turned_angle

X_CHECKPOINTS_M = (0.5, 1.0, 1.5)
YAW_CHECKPOINTS_DEG = (30.0, 60.0, 90.0)
STAGES = ('stage1', 'fused')
GAIT_STATE_PERIOD_S = 0.02    # the walking node's default gait_state_period_s: the replay has the node's rate


def gait_state_rows(log) -> np.ndarray:
    """The ``gait_state`` messages the walking node would have published, rebuilt from a scenario log (phase,
    reflex flags, applied command per sample): (N, GAIT_STATE_LENGTH); None when the log has no gait columns."""
    if 'phase' not in log or 'reflex' not in log:
        return None
    t = np.asarray(log['t'], float)
    n = len(t)
    out = np.zeros((n, GAIT_STATE_LENGTH))
    rows = out[:, :6 * len(GAIT_LEG_FIELDS)].reshape(n, 6, len(GAIT_LEG_FIELDS))
    rows[:, :, GAIT_LEG_FIELDS.index('phase')] = np.asarray(log['phase'])
    reflex_active = np.asarray(log['reflex']).reshape(n, 6, 3)
    for j, f in enumerate(('stretch', 'search', 'elevator')):
        rows[:, :, GAIT_LEG_FIELDS.index(f)] = reflex_active[:, :, j]
    if 'contact_est' in log:
        rows[:, :, GAIT_LEG_FIELDS.index('contact')] = np.asarray(log['contact_est'])
    g0 = 6 * len(GAIT_LEG_FIELDS)
    out[:, g0 + GAIT_GLOBAL_FIELDS.index('stamp_s')] = t
    if 'cmd' in log:
        for j, f in enumerate(('cmd_vx', 'cmd_vy', 'cmd_wz')):
            out[:, g0 + GAIT_GLOBAL_FIELDS.index(f)] = np.asarray(log['cmd'])[:, j]
    return out


class GaitStateReplay:
    """The walking node's ``gait_state`` publisher replayed from log rows: every ``GAIT_STATE_PERIOD_S`` the row of
    the sample before, handed to the estimator before the next joint sample (as the node receives it). It carries
    its schedule across calls, so a log fed in blocks (the batch runner's odometry process) gets the same
    messages at the same samples as one pass over the whole log."""

    def __init__(self, period_s=GAIT_STATE_PERIOD_S):
        self.period_s = float(period_s)
        self.next_s = -math.inf
        self.previous = None        # (t, row) of the last sample seen

    def before(self, odo: LegOdometry, t_s, row):
        """Called before the joint sample at ``t_s`` (its gait row ``row``) is fed to ``odo``."""
        if self.previous is not None and self.previous[0] >= self.next_s:
            odo.set_gait_state(self.previous[1])
            self.next_s = self.previous[0] + self.period_s - 1e-9
        self.previous = (t_s, row)


def run_estimator(log, params=None, model=None, odometry: LegOdometry = None, gait_state=True,
                  replay: GaitStateReplay = None) -> dict:
    """Feed every joint-state sample of ``log`` to the estimator; -> arrays of both stages (N rows).

    ``gait_state``: also replay the walking layer's gait state of the log (``gait_state_rows``) every
    ``GAIT_STATE_PERIOD_S``, the last one published before each sample, as the node receives it; ``replay``: the
    schedule of that replay kept over consecutive calls with the same ``odometry`` (a log fed in blocks)."""
    odo = odometry or LegOdometry(model=model, params=params)
    t = np.asarray(log['t'], float)
    q = np.asarray(log['position'], float).reshape(len(t), 6, 3)
    tau = np.asarray(log['effort'], float).reshape(len(t), 6, 3)
    vel = np.asarray(log['velocity'], float).reshape(len(t), 6, 3) if 'velocity' in log else np.zeros_like(q)
    n = len(t)
    out = {k: np.zeros((n, d)) for k, d in (('fused_position', 3), ('fused_quat', 4), ('stage1_position', 3),
                                            ('stage1_quat', 4), ('tilt_measured', 2))}
    out['valid'] = np.zeros(n, bool)
    out['n_contact'] = np.zeros(n, int)
    out['contact'] = np.zeros((n, 6), bool)
    out['discarded'] = np.zeros(n, int)
    out['pos_std'] = np.zeros(n)
    out['mode'] = np.zeros(n, '<U5')
    gait = gait_state_rows(log) if gait_state else None
    if gait is not None and replay is None:
        replay = GaitStateReplay()
    start = time.perf_counter()
    for k in range(n):
        if gait is not None:
            replay.before(odo, float(t[k]), gait[k])
        e = odo.update(JointSample(float(t[k]), q[k], vel[k], tau[k]))
        out['fused_position'][k] = e.position
        out['fused_quat'][k] = e.quaternion_xyzw
        out['stage1_position'][k] = e.stage1_position
        out['stage1_quat'][k] = e.stage1_quaternion_xyzw
        out['tilt_measured'][k] = e.tilt_measured
        out['valid'][k] = e.valid
        out['n_contact'][k] = e.n_contact
        out['contact'][k] = e.contact
        out['discarded'][k] = e.discarded_increments
        out['pos_std'][k] = math.sqrt(max(float(np.trace(e.pose_covariance[:3, :3])), 0.0))
        out['mode'][k] = e.mode
    out['update_time_us'] = (time.perf_counter() - start) / max(n, 1) * 1e6
    out['t'] = t
    out['mode_switches'] = odo.mode_switches
    return out


def write_tum(path, t, p, quat_xyzw, rate_hz=100.0):
    """TUM trajectory format ('timestamp tx ty tz qx qy qz qw'), decimated to ``rate_hz``."""
    step = max(1, int(round(1.0 / (rate_hz * np.median(np.diff(t))))) if len(t) > 1 else 1)
    idx = np.arange(0, len(t), step)
    data = np.column_stack([t[idx], p[idx], quat_xyzw[idx]])
    np.savetxt(path, data, fmt='%.6f')


def evaluate_log(log, out_dir=None, params=None, model=None, label: str = None, run: dict = None,
                 plots: bool = True) -> dict:
    """Run the estimator over ``log`` and compare both stages with the ground truth (see module docstring).

    ``run``: the output of :func:`run_estimator` on this log computed beforehand (the batch runner's odometry
    process runs it block by block while the simulation goes on); ``params``/``model`` are then not used.
    ``plots``: with ``out_dir``, also draw the two figures (about 1.5 s of matplotlib per call; the batch runner
    leaves them out when asked for no plots)."""
    if run is None:
        run = run_estimator(log, params=params, model=model)
    t = run['t']
    p_gt, R_gt = ground_truth_in_start_frame(log)
    e_gt = euler_angles(R_gt)
    est = {'stage1': (run['stage1_position'], Rotation.from_quat(run['stage1_quat'])),
           'fused': (run['fused_position'], Rotation.from_quat(run['fused_quat']))}
    e_est = {k: euler_angles(R) for k, (_, R) in est.items()}
    result = {'label': label, 'mode_switches': int(run.get('mode_switches', 0)), 'n_samples': int(len(t)),
              'duration_s': float(t[-1] - t[0]) if len(t) else 0.0,
              'update_time_us': float(run['update_time_us']),
              'valid_fraction': float(np.mean(run['valid'])) if len(t) else 0.0,
              'discarded_increments': int(run['discarded'][-1]) if len(t) else 0,
              'mean_contacts': float(np.mean(run['n_contact'])) if len(t) else 0.0,
              'gt_yaw_deg_end': float(np.degrees(e_gt[-1, 0])), 'gt_x_m_end': float(p_gt[-1, 0])}
    if 'mode' in run and len(t):
        result['rough_fraction'] = float(np.mean(np.asarray(run['mode']) == 'rough'))
    kw = dict(s_path=smoothed_path(t, p_gt), turned=turned_angle(t, e_gt[:, 0]), yaw_gt=e_gt[:, 0])

    def measures(name, t1=None):
        p, R = est[name]
        return segment_errors(t, p, R, p_gt, R_gt, t1=t1, yaw_est=e_est[name][:, 0], **kw)
    for name in STAGES:
        result[name] = measures(name)
    checkpoints = []
    for x in X_CHECKPOINTS_M:
        hit = np.flatnonzero(p_gt[:, 0] >= x)
        if hit.size:
            k = int(hit[0])
            checkpoints.append({'kind': 'x_m', 'value': x, 't_s': float(t[k]),
                                **{n: measures(n, t[k]) for n in STAGES}})
    for a in YAW_CHECKPOINTS_DEG:
        hit = np.flatnonzero(np.abs(np.degrees(e_gt[:, 0])) >= a)
        if hit.size:
            k = int(hit[0])
            checkpoints.append({'kind': 'yaw_deg', 'value': a, 't_s': float(t[k]),
                                **{n: measures(n, t[k]) for n in STAGES}})
    result['checkpoints'] = checkpoints
    if out_dir is not None:
        result['files'] = write_outputs(Path(out_dir), t, run, p_gt, R_gt, e_gt, est, e_est, result, plots)
    return result


# --------------------------------------------------------------------------- outputs
def format_table(result) -> str:
    """Markdown table in the layout of Tables 6.1/6.2 (both stages; measures of ``metrics.segment_errors``)."""
    lines = ['| checkpoint | stage | dx cm | dy cm | dz cm | dp % of path | 0.5 m RPE median % | dyaw deg |'
             ' pitch rms deg | roll rms deg |', '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    rows = [(f'{c["value"]:g} {"m in x" if c["kind"] == "x_m" else "deg yaw"}', c) for c in result['checkpoints']]
    rows.append(('end of run', result))
    for label, c in rows:
        for st in STAGES:
            m = c[st]
            lines.append(f'| {label} | {st} | {100 * m["dx_m"]:.2f} | {100 * m["dy_m"]:.2f} | {100 * m["dz_m"]:.2f}'
                         f' | {m["endpoint_pct"]:.2f} | {m["rpe_median_pct"]:.2f} | {m["yaw_error_deg"]:+.2f} |'
                         f' {m["pitch_rms_deg"]:.2f} | {m["roll_rms_deg"]:.2f} |')
    return '\n'.join(lines) + '\n'


def write_outputs(out: Path, t, run, p_gt, R_gt, e_gt, est, e_est, result, plots=True) -> list:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    write_tum(out / 'ground_truth.tum', t, p_gt, R_gt.as_quat())
    write_tum(out / 'stage1.tum', t, run['stage1_position'], run['stage1_quat'])
    write_tum(out / 'fused.tum', t, run['fused_position'], run['fused_quat'])
    files += ['ground_truth.tum', 'stage1.tum', 'fused.tum']
    (out / 'odometry_table.md').write_text(
        f'# Leg odometry vs ground truth{" (" + result["label"] + ")" if result.get("label") else ""}\n\n'
        f'{result["mode_switches"]} parameter-set switches, {result["n_samples"]} samples, '
        f'{result["duration_s"]:.1f} s\n\n'
        + format_table(result))
    files.append('odometry_table.md')
    with open(out / 'odometry_metrics.json', 'w') as f:
        json.dump(json_safe({k: v for k, v in result.items() if k != 'files'}), f, indent=2)
    files.append('odometry_metrics.json')
    if plots:
        files += plot_run(out, t, p_gt, e_gt, est, e_est, run, result.get('label'))
    return files


def plot_run(out: Path, t, p_gt, e_gt, est, e_est, run, label=None, prefix='odometry') -> list:
    """Fig. 6.3-like paths (xz, xy) and Fig. 6.4-like Euler angles over time, both stages vs ground truth."""
    os.environ.setdefault('MPLBACKEND', 'Agg')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    style = {'gt': dict(color='k', lw=1.5, label='ground truth'),
             'stage1': dict(color='tab:orange', lw=1.0, ls='--', label='joint-angles-based (stage 1)'),
             'fused': dict(color='tab:blue', lw=1.2, label='leg odometry (fusion)')}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, (i, j, name) in zip(axes, ((0, 2, 'xz'), (0, 1, 'xy'))):
        ax.plot(p_gt[:, i], p_gt[:, j], **style['gt'])
        for st in STAGES:
            ax.plot(est[st][0][:, i], est[st][0][:, j], **style[st])
        ax.set_xlabel(f'{"xyz"[i]} in m')
        ax.set_ylabel(f'{"xyz"[j]} in m')
        ax.set_title(f'path, {name} plane')
        ax.axis('equal')
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    if label:
        fig.suptitle(label)
    fig.tight_layout()
    f1 = f'{prefix}_paths.png'
    fig.savefig(out / f1, dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, i, name in zip(axes, (0, 1, 2), ('yaw', 'pitch', 'roll')):
        ax.plot(t, np.degrees(e_gt[:, i]), **style['gt'])
        for st in STAGES:
            ax.plot(t, np.degrees(e_est[st][:, i]), **style[st])
        if i > 0:
            meas = np.degrees(run['tilt_measured'][:, i - 1])
            ax.plot(t, meas, color='tab:green', lw=0.4, alpha=0.35, label='joint-torques-based (stage 2)')
        ax.set_ylabel(f'{name} in deg')
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=8, loc='best')
    axes[-1].set_xlabel('t in s')
    fig.tight_layout()
    f2 = f'{prefix}_euler.png'
    fig.savefig(out / f2, dpi=110)
    plt.close(fig)
    return [f1, f2]
