"""Evaluation of the leg odometry against ground truth (what Tables 6.1/6.2 and Fig. 6.3/6.4 report).

``evaluate_log(log)`` runs the estimator over the recorded joint states (the same ``LegOdometry.update`` the node
calls), expresses the ground truth in the odometry's start frame (gravity-aligned body frame at the start: the
ground-truth start position and yaw removed) and reports, for stage 1 alone and for the fused estimate:
- at the end of the run: dx, dy, dz, position error (m and % of the travelled path), absolute yaw error, rms of the
  yaw/pitch/roll errors, KITTI-style drift over path segments;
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

from crawler_msgs_py.layout import JointSample

from .estimator import LegOdometry

X_CHECKPOINTS_M = (0.5, 1.0, 1.5)
YAW_CHECKPOINTS_DEG = (30.0, 60.0, 90.0)
KITTI_SEGMENTS_M = (0.25, 0.5, 1.0)
PATH_SAMPLE_S = 0.05          # the path length is measured on 20 Hz samples ...
PATH_SMOOTH_S = 2.0           # ... of the body position averaged over about one gait cycle
STAGES = ('stage1', 'fused')


def run_estimator(log, params=None, model=None, odometry: LegOdometry = None) -> dict:
    """Feed every joint-state sample of ``log`` to the estimator; -> arrays of both stages (N rows)."""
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
    start = time.perf_counter()
    for k in range(n):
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
    out['update_time_us'] = (time.perf_counter() - start) / max(n, 1) * 1e6
    out['t'] = t
    out['profile'] = odo.profile
    return out


def ground_truth_in_start_frame(log):
    """-> (positions (N, 3), rotations) of base_link in the gravity-aligned start frame of the robot."""
    p = np.asarray(log['gt_position'], float)
    R = Rotation.from_quat(np.asarray(log['gt_quaternion_xyzw'], float))
    yaw0 = R[0].as_euler('ZYX')[0]
    R0 = Rotation.from_euler('z', yaw0)
    return R0.inv().apply(p - p[0]), R0.inv() * R


def _euler(R: Rotation):
    """-> (N, 3) yaw (unwrapped), pitch, roll [rad] in the xyz convention of eq. 6.21."""
    e = R.as_euler('ZYX')
    e[:, 0] = np.unwrap(e[:, 0])
    return e


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def path_length(t, p):
    """Cumulative travelled path (N,) of the body: measured on PATH_SAMPLE_S samples after a moving average over
    PATH_SMOOTH_S, so that the sway and bobbing of the gait do not count as travel; interpolated back to t."""
    from scipy.ndimage import uniform_filter1d
    t = np.asarray(t, float)
    if len(t) < 2:
        return np.zeros(len(t))
    grid = np.arange(t[0], t[-1] + PATH_SAMPLE_S, PATH_SAMPLE_S)
    pg = np.stack([np.interp(grid, t, p[:, i]) for i in range(3)], axis=-1)
    width = max(1, int(round(PATH_SMOOTH_S / PATH_SAMPLE_S)))
    pg = uniform_filter1d(pg, size=width, axis=0, mode='nearest')
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pg, axis=0), axis=1))])
    return np.interp(t, grid, s)


def _metrics(k, t, p_est, e_est, p_gt, e_gt, s_path):
    """Errors of one estimate at sample k, rms over samples 0..k."""
    d = p_est[k] - p_gt[k]
    err = np.linalg.norm(d)
    L = float(s_path[k])
    de = e_est[:k + 1] - e_gt[:k + 1]
    de[:, 0] = _wrap(de[:, 0])
    rms = np.degrees(np.sqrt(np.mean(de ** 2, axis=0)))
    pos_rms = np.sqrt(np.mean((p_est[:k + 1] - p_gt[:k + 1]) ** 2, axis=0))
    return {'t_s': float(t[k]), 'dx_m': float(d[0]), 'dy_m': float(d[1]), 'dz_m': float(d[2]),
            'position_error_m': float(err), 'path_length_m': L,
            'position_error_pct': float(100.0 * err / L) if L > 1e-3 else float('nan'),
            'yaw_error_deg': float(abs(np.degrees(_wrap(e_est[k, 0] - e_gt[k, 0])))),
            'yaw_rms_deg': float(rms[0]), 'pitch_rms_deg': float(rms[1]), 'roll_rms_deg': float(rms[2]),
            'x_rms_m': float(pos_rms[0]), 'y_rms_m': float(pos_rms[1]), 'z_rms_m': float(pos_rms[2])}


def kitti_drift(t, p_est, R_est: Rotation, p_gt, R_gt: Rotation, s_path, segments=KITTI_SEGMENTS_M, step_s=0.5):
    """KITTI-style drift: relative-pose translation error over path segments of each length, in % of the
    segment length, and rotation error in deg/m; averaged over start points every ``step_s``."""
    out = {}
    if len(t) < 2:
        return out
    starts = np.searchsorted(t, np.arange(t[0], t[-1], step_s))
    for L in segments:
        errs, rot = [], []
        for i in starts:
            j = int(np.searchsorted(s_path, s_path[i] + L))
            if j >= len(t):
                break
            dg = R_gt[i].inv().apply(p_gt[j] - p_gt[i])
            de = R_est[i].inv().apply(p_est[j] - p_est[i])
            Rg = R_gt[i].inv() * R_gt[j]
            Re = R_est[i].inv() * R_est[j]
            errs.append(np.linalg.norm(de - dg) / L * 100.0)
            rot.append(np.degrees((Rg.inv() * Re).magnitude()) / L)
        if errs:
            out[f'{L:g}m'] = {'translation_pct': float(np.mean(errs)), 'rotation_deg_per_m': float(np.mean(rot)),
                              'segments': len(errs)}
    return out


def write_tum(path, t, p, quat_xyzw, rate_hz=100.0):
    """TUM trajectory format ('timestamp tx ty tz qx qy qz qw'), decimated to ``rate_hz``."""
    step = max(1, int(round(1.0 / (rate_hz * np.median(np.diff(t))))) if len(t) > 1 else 1)
    idx = np.arange(0, len(t), step)
    data = np.column_stack([t[idx], p[idx], quat_xyzw[idx]])
    np.savetxt(path, data, fmt='%.6f')


def evaluate_log(log, out_dir=None, params=None, model=None, label: str = None, run: dict = None) -> dict:
    """Run the estimator over ``log`` and compare both stages with the ground truth (see module docstring).

    ``run``: the output of :func:`run_estimator` on this log computed beforehand (the batch runner's odometry
    process runs it block by block while the simulation goes on); ``params``/``model`` are then not used."""
    if run is None:
        run = run_estimator(log, params=params, model=model)
    t = run['t']
    p_gt, R_gt = ground_truth_in_start_frame(log)
    e_gt = _euler(R_gt)
    s_path = path_length(t, p_gt)
    est = {'stage1': (run['stage1_position'], Rotation.from_quat(run['stage1_quat'])),
           'fused': (run['fused_position'], Rotation.from_quat(run['fused_quat']))}
    e_est = {k: _euler(R) for k, (_, R) in est.items()}
    result = {'label': label, 'profile': run['profile'], 'n_samples': int(len(t)),
              'duration_s': float(t[-1] - t[0]) if len(t) else 0.0,
              'update_time_us': float(run['update_time_us']),
              'valid_fraction': float(np.mean(run['valid'])) if len(t) else 0.0,
              'discarded_increments': int(run['discarded'][-1]) if len(t) else 0,
              'mean_contacts': float(np.mean(run['n_contact'])) if len(t) else 0.0,
              'gt_yaw_deg_end': float(np.degrees(e_gt[-1, 0])), 'gt_x_m_end': float(p_gt[-1, 0])}
    k_end = len(t) - 1
    for name, (p, R) in est.items():
        m = _metrics(k_end, t, p, e_est[name], p_gt, e_gt, s_path)
        m['kitti'] = kitti_drift(t, p, R, p_gt, R_gt, s_path)
        result[name] = m
    checkpoints = []
    for x in X_CHECKPOINTS_M:
        hit = np.flatnonzero(p_gt[:, 0] >= x)
        if hit.size:
            k = int(hit[0])
            checkpoints.append({'kind': 'x_m', 'value': x, 't_s': float(t[k]),
                                **{n: _metrics(k, t, est[n][0], e_est[n], p_gt, e_gt, s_path) for n in STAGES}})
    for a in YAW_CHECKPOINTS_DEG:
        hit = np.flatnonzero(np.abs(np.degrees(e_gt[:, 0])) >= a)
        if hit.size:
            k = int(hit[0])
            checkpoints.append({'kind': 'yaw_deg', 'value': a, 't_s': float(t[k]),
                                **{n: _metrics(k, t, est[n][0], e_est[n], p_gt, e_gt, s_path) for n in STAGES}})
    result['checkpoints'] = checkpoints
    if out_dir is not None:
        result['files'] = write_outputs(Path(out_dir), t, run, p_gt, R_gt, e_gt, est, e_est, result)
    return result


# --------------------------------------------------------------------------- outputs
def format_table(result) -> str:
    """Markdown table in the layout of Tables 6.1/6.2 (both stages)."""
    lines = ['| checkpoint | stage | dx cm | dy cm | dz cm | dp % | |dyaw| deg | yaw rms deg | pitch rms deg |'
             ' roll rms deg |', '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    rows = [(f'{c["value"]:g} {"m in x" if c["kind"] == "x_m" else "deg yaw"}', c) for c in result['checkpoints']]
    rows.append(('end of run', result))
    for label, c in rows:
        for st in STAGES:
            m = c[st]
            lines.append(f'| {label} | {st} | {100 * m["dx_m"]:.2f} | {100 * m["dy_m"]:.2f} | {100 * m["dz_m"]:.2f}'
                         f' | {m["position_error_pct"]:.2f} | {m["yaw_error_deg"]:.2f} | {m["yaw_rms_deg"]:.2f} |'
                         f' {m["pitch_rms_deg"]:.2f} | {m["roll_rms_deg"]:.2f} |')
    return '\n'.join(lines) + '\n'


def _json_safe(o):
    if isinstance(o, dict):
        return {k: _json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_safe(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return None if not math.isfinite(float(o)) else float(o)
    if isinstance(o, np.integer):
        return int(o)
    return o


def write_outputs(out: Path, t, run, p_gt, R_gt, e_gt, est, e_est, result) -> list:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    write_tum(out / 'ground_truth.tum', t, p_gt, R_gt.as_quat())
    write_tum(out / 'stage1.tum', t, run['stage1_position'], run['stage1_quat'])
    write_tum(out / 'fused.tum', t, run['fused_position'], run['fused_quat'])
    files += ['ground_truth.tum', 'stage1.tum', 'fused.tum']
    (out / 'odometry_table.md').write_text(
        f'# Leg odometry vs ground truth{" (" + result["label"] + ")" if result.get("label") else ""}\n\n'
        f'profile: {result["profile"]}, {result["n_samples"]} samples, {result["duration_s"]:.1f} s\n\n'
        + format_table(result))
    files.append('odometry_table.md')
    with open(out / 'odometry_metrics.json', 'w') as f:
        json.dump(_json_safe({k: v for k, v in result.items() if k != 'files'}), f, indent=2)
    files.append('odometry_metrics.json')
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
