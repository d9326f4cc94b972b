"""The thesis' odometry measures (ch. 6.3), per segment: one implementation for the suite, the evaluation CLI and
the demo report.

All measures compare an estimated trajectory with ground truth over a time segment [t0, t1], both expressed in the
frame of their own pose at t0 (drift accumulated before the segment is removed, so errors of different segments
cannot cancel):

- ``path_m``: travelled path of the ground truth, measured on a smoothed low-rate path (``smoothed_path``:
  ``PATH_RATE_HZ`` samples after a moving-average low-pass over about one gait cycle, applied twice), so the body
  sway and bobbing of the 1 kHz pose do not count as distance;
- ``endpoint_error_m`` / ``endpoint_pct``: position error at t1 in % of ``path_m`` (Table 6.1), with its
  horizontal and vertical (``z_error_m``) parts;
- ``rpe_median_pct`` / ``rpe_worst_pct``: relative error over every ``RPE_PIECE_M`` of path (start points every
  ``RPE_STRIDE_M``), in % of the piece;
- ``yaw_error_deg`` and ``yaw_per_90_deg`` = |yaw error| per 90 deg turned (Table 6.2; turned = the path of the
  smoothed yaw; only where at least ``MIN_TURN_DEG`` were turned);
- ``pitch_rms_deg`` / ``roll_rms_deg``: rms of the tilt errors over the segment;
- ``slip``: ground-truth slip of the stance feet in the world (``foot_slip``): the mean displacement of the feet in
  ground contact, summed over the segment. A proprioceptive estimator assumes stance feet fixed, so the net slip
  is an error it cannot see: the floor of the endpoint error.
"""
import math

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

PATH_RATE_HZ = 10.0          # the path is measured on 10 Hz samples ...
PATH_SMOOTH_S = 2.0          # ... low-passed by a moving average over about one gait cycle (applied twice)
RPE_PIECE_M = 0.5
RPE_STRIDE_M = 0.05
MIN_PATH_M = 0.10            # shorter segments get no % figures
MIN_TURN_DEG = 30.0
STAGES = ('stage1', 'fused')
SLIP_MIN_FORCE_N = 5.0      # feet carrying less (touch-down, lift-off) do not count in the slip


def _lowpass_grid(t, x, rate_hz=PATH_RATE_HZ, smooth_s=PATH_SMOOTH_S):
    """(grid, x on the grid after the low-pass); x (N, d)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float).reshape(len(t), -1)
    grid = np.arange(t[0], t[-1] + 0.5 / rate_hz, 1.0 / rate_hz)
    xg = np.stack([np.interp(grid, t, x[:, i]) for i in range(x.shape[1])], axis=-1)
    width = max(1, int(round(smooth_s * rate_hz)))
    if width > 1 and len(grid) > 2:
        # point reflection at both ends: a symmetric filter keeps a steady motion up to the ends exactly
        m = min(width, len(grid) - 1)
        xp = np.concatenate([2 * xg[0] - xg[m:0:-1], xg, 2 * xg[-1] - xg[-2:-m - 2:-1]])
        for _ in range(2):
            xp = uniform_filter1d(xp, size=width, axis=0, mode='nearest')
        xg = xp[m:m + len(grid)]
    return grid, xg


def smoothed_path(t, p, rate_hz=PATH_RATE_HZ, smooth_s=PATH_SMOOTH_S):
    """Cumulative travelled path (N,) at the samples t: measured on the low-passed ``rate_hz`` path."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return np.zeros(len(t))
    grid, pg = _lowpass_grid(t, p, rate_hz, smooth_s)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pg, axis=0), axis=1))])
    return np.interp(t, grid, s)


def turned_angle(t, yaw_unwrapped):
    """Cumulative |yaw| turned (N,) [rad], on the low-passed yaw (the gait's yaw wobble is not turning)."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return np.zeros(len(t))
    grid, yg = _lowpass_grid(t, yaw_unwrapped)
    s = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(yg[:, 0])))])
    return np.interp(t, grid, s)


def euler_angles(R: Rotation):
    """-> (N, 3) yaw (unwrapped), pitch, roll [rad] (R = Rz Ry Rx, eq. 6.21)."""
    e = R.as_euler('ZYX')
    e[:, 0] = np.unwrap(e[:, 0])
    return e


def _yaw(R: Rotation):
    return euler_angles(R)[:, 0]


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _relative(p, yaw, i, j):
    """Displacement from sample i to j in the gravity-aligned frame of the heading at i (both trajectories are in
    gravity-aligned frames; the tilt errors are measured on their own)."""
    c, s = math.cos(yaw[i]), math.sin(yaw[i])
    dx, dy, dz = (p[j] - p[i]).tolist()
    return np.array((c * dx + s * dy, -s * dx + c * dy, dz))


def rpe(p_est, yaw_est, p_gt, yaw_gt, s_path, i0, i1, piece=RPE_PIECE_M, stride=RPE_STRIDE_M):
    """Relative translation errors in % of ``piece`` for all pieces of path inside [i0, i1]."""
    errs = []
    s0 = s_path[i0]
    while True:
        i = i0 + int(np.searchsorted(s_path[i0:i1 + 1], s0))
        j = i0 + int(np.searchsorted(s_path[i0:i1 + 1], s_path[i] + piece))
        if j > i1 or i > i1:
            break
        de = _relative(p_est, yaw_est, i, j)
        dg = _relative(p_gt, yaw_gt, i, j)
        errs.append(100.0 * float(np.linalg.norm(de - dg)) / piece)
        s0 = s_path[i] + stride
    return np.asarray(errs)


def segment_errors(t, p_est, R_est: Rotation, p_gt, R_gt: Rotation, t0=None, t1=None, s_path=None, turned=None,
                   slip=None, yaw_est=None, yaw_gt=None) -> dict:
    """The measures of the module docstring for one estimate over [t0, t1] (default: the whole run)."""
    t = np.asarray(t, float)
    s_path = smoothed_path(t, p_gt) if s_path is None else s_path
    yaw_gt = _yaw(R_gt) if yaw_gt is None else yaw_gt
    yaw_est = _yaw(R_est) if yaw_est is None else yaw_est
    turned = turned_angle(t, yaw_gt) if turned is None else turned
    i0 = min(int(np.searchsorted(t, t[0] if t0 is None else t0)), len(t) - 1)
    i1 = int(np.searchsorted(t, t[-1] if t1 is None else t1, side='right')) - 1
    i1 = max(min(i1, len(t) - 1), i0)
    path = float(s_path[i1] - s_path[i0])
    d = _relative(p_est, yaw_est, i0, i1) - _relative(p_gt, yaw_gt, i0, i1)
    err = float(np.linalg.norm(d))
    dyaw = float(np.degrees(_wrap((yaw_est[i1] - yaw_est[i0]) - (yaw_gt[i1] - yaw_gt[i0]))))
    turned_deg = float(np.degrees(turned[i1] - turned[i0]))
    e_est = R_est[i0:i1 + 1].as_euler('ZYX')
    e_gt = R_gt[i0:i1 + 1].as_euler('ZYX')
    tilt = np.degrees(_wrap(e_est[:, 1:] - e_gt[:, 1:]))
    z_rel = (p_est[i0:i1 + 1, 2] - p_est[i0, 2]) - (p_gt[i0:i1 + 1, 2] - p_gt[i0, 2])
    # largest error within the segment (heading of the segment start removed from both, as for the endpoint)
    rel = []
    for p, yw in ((p_est, yaw_est), (p_gt, yaw_gt)):
        c, s_ = math.cos(yw[i0]), math.sin(yw[i0])
        dd = p[i0:i1 + 1] - p[i0]
        rel.append(np.stack([c * dd[:, 0] + s_ * dd[:, 1], -s_ * dd[:, 0] + c * dd[:, 1], dd[:, 2]], axis=1))
    max_err = float(np.linalg.norm(rel[0] - rel[1], axis=1).max())
    r = rpe(p_est, yaw_est, p_gt, yaw_gt, s_path, i0, i1)
    ok = path >= MIN_PATH_M
    out = {'t0_s': float(t[i0]), 't1_s': float(t[i1]), 'path_m': path,
           'net_motion_m': float(np.linalg.norm(p_gt[i1] - p_gt[i0])),
           'endpoint_error_m': err, 'endpoint_pct': 100.0 * err / path if ok else float('nan'),
           'max_error_m': max_err,
           'dx_m': float(d[0]), 'dy_m': float(d[1]), 'dz_m': float(d[2]),
           'xy_error_m': float(np.hypot(d[0], d[1])), 'z_error_m': float(d[2]),
           'z_rms_m': float(np.sqrt(np.mean(z_rel ** 2))),
           'rpe_median_pct': float(np.median(r)) if r.size else float('nan'),
           'rpe_worst_pct': float(np.max(r)) if r.size else float('nan'), 'rpe_pieces': int(r.size),
           'yaw_error_deg': dyaw, 'turned_deg': turned_deg,
           'yaw_per_90_deg': abs(dyaw) * 90.0 / turned_deg if turned_deg >= MIN_TURN_DEG else float('nan'),
           'pitch_rms_deg': float(np.sqrt(np.mean(tilt[:, 0] ** 2))),
           'roll_rms_deg': float(np.sqrt(np.mean(tilt[:, 1] ** 2)))}
    if slip is not None:
        # feet that roll (material point) or slide (sphere centre): the smaller net slip is the floor
        nets = [float(np.linalg.norm((slip[k][i1] - slip[k][i0])[:2])) for k in ('cum', 'cum_centre') if k in slip]
        tot = float(slip['total'][i1] - slip['total'][i0])
        n = min(nets)
        out['slip'] = {'net_m': n, 'total_m': tot, 'net_pct': 100.0 * n / path if ok else float('nan')}
    return out


# --------------------------------------------------------------------------- ground-truth foot slip
def stance_slip(step_m, counted, load=None, horizontal=False) -> dict:
    """The slip of the stance feet from their world motion: the one implementation behind the suite's slip
    floor (``foot_slip``) and the scenario summary's per-leg slip (``crawler_bringup.foot_slip``).

    ``step_m`` (N, 6, 3): world displacement of each foot point from sample k-1 to k; ``counted`` (N, 6): the foot
    stands on the ground at k (non-finite steps never count); ``load`` (N, 6): support forces weighting the mean
    (None: equal weights); ``horizontal``: only the x, y parts count (sliding along the ground).
    -> {'leg_step_m': (N, 6) slid length of each counted foot per sample (0 elsewhere), 'counted': (N, 6),
    'cum': (N, 3) cumulative (load-weighted) mean step of the counted feet, 'total': (N,) cumulative length of
    that mean step, 'per_leg_m': (6,) slip path of each leg weighted by its share of the load}."""
    step = np.array(step_m, float)
    if horizontal:
        step[..., 2] = 0.0
    counted = np.asarray(counted, bool) & np.isfinite(step).all(-1)
    step = np.where(counted[..., None], step, 0.0)
    w = counted * (1.0 if load is None else np.clip(np.nan_to_num(np.asarray(load, float)), 0.0, None))
    w_sum = w.sum(axis=1, keepdims=True)
    w = np.divide(w, w_sum, out=np.zeros_like(w), where=w_sum > 0.0)
    mean = np.einsum('nl,nld->nd', w, step)
    length = np.linalg.norm(step, axis=-1)
    return {'leg_step_m': length, 'counted': counted, 'cum': np.cumsum(mean, axis=0),
            'total': np.cumsum(np.linalg.norm(mean, axis=1)), 'per_leg_m': (w * length).sum(axis=0)}


def foot_slip(log, model=None, drive_stiffness_nm_per_rad=None, radius_m=None) -> dict:
    """Ground-truth slip of the stance feet: per sample, the load-weighted mean world displacement of the material
    contact points of the feet in ground contact (``contact_gt``) at both samples -> {'cum': (N, 3) cumulative
    vector, 'total': (N,) cumulative length, 'per_leg_m': (6,) load-weighted slip path of each leg}; 'cum_centre': the same for the
    sphere centres (feet that slide instead of rolling; the report takes the smaller of the two nets).
    Load weights (support force f_z from the joint torques, the share of the total): a foot touching down or
    lifting off moves while it carries almost nothing, and its motion is not slip the body rides on.

    Foot points: the ground-truth base pose times the forward kinematics of the link angles (the measured
    motor-side angle minus tau / k of the elastic drives), shifted by the rolling of the spherical feet (the same
    kernel as stage 1, ``LegKernel.compute``), so pure rolling is not counted as slip."""
    from crawler_description.model import default_model

    from .kernel import LegKernel
    model = model or default_model()
    if drive_stiffness_nm_per_rad is None:
        from crawler_hw_sim.config import SPEC_BY_NAME
        drive_stiffness_nm_per_rad = float(SPEC_BY_NAME['drive_stiffness_nm_per_rad'].default)
    t = np.asarray(log['t'], float)
    n = len(t)
    q = np.asarray(log['position'], float).reshape(n, 6, 3)
    tau = np.asarray(log['effort'], float).reshape(n, 6, 3)
    if drive_stiffness_nm_per_rad > 0:
        q = q - tau / drive_stiffness_nm_per_rad
    R = Rotation.from_quat(np.asarray(log['gt_quaternion_xyzw'], float))
    Rm = R.as_matrix()
    p = np.asarray(log['gt_position'], float)
    contact = np.asarray(log['contact_gt']) > 0.5
    kern = LegKernel(model, None)
    radius = float(model.params.get('foot_radius_m', 0.0)) if radius_m is None else float(radius_m)
    step = np.full((n, 6, 3), np.nan)          # material contact point: from k-1 (centre) to k (rolled back)
    step_c = np.full((n, 6, 3), np.nan)        # sphere centre
    load = np.zeros((n, 6))
    prev_world = None
    for k in range(n):
        ql = q[k].tolist()
        up = Rm[k][2].tolist()
        feet, forces, shift = kern.compute(ql, tau[k].tolist(), None, q[k - 1].tolist() if k else None,
                                           up if k else None, radius)
        feet = np.asarray(feet)
        feet_now = feet + np.asarray(shift) if shift is not None else feet   # the point that touched at k-1
        centre = p[k] + feet @ Rm[k].T
        if prev_world is not None:
            step[k] = p[k] + feet_now @ Rm[k].T - prev_world
            step_c[k] = centre - prev_world
            load[k] = np.nan_to_num(np.asarray(forces)[:, 2], nan=0.0)
        prev_world = centre
    counted = contact & np.r_[np.zeros((1, 6), bool), contact[:-1]] & (load > SLIP_MIN_FORCE_N)
    material = stance_slip(step, counted, load)
    centre = stance_slip(step_c, counted & np.isfinite(step).all(-1), load)
    return {'cum': material['cum'], 'cum_centre': centre['cum'], 'total': material['total'],
            'per_leg_m': material['per_leg_m']}


# --------------------------------------------------------------------------- a whole course
def ground_truth_in_start_frame(log):
    """-> (positions (N, 3), rotations) of base_link in the gravity-aligned start frame of the robot."""
    p = np.asarray(log['gt_position'], float)
    R = Rotation.from_quat(np.asarray(log['gt_quaternion_xyzw'], float))
    yaw0 = R[0].as_euler('ZYX')[0]
    R0 = Rotation.from_euler('z', yaw0)
    return R0.inv().apply(p - p[0]), R0.inv() * R


def trajectory_errors(t, est: dict, p_gt, R_gt, segments=(), slip=None) -> dict:
    """``est``: {stage: (positions, Rotation)} -> {'whole': {stage: measures}, 'segments': [{'name', stage: ...}]}."""
    s_path = smoothed_path(t, p_gt)
    yaw_gt = _yaw(R_gt)
    turned = turned_angle(t, yaw_gt)
    yaws = {st: _yaw(R) for st, (_, R) in est.items()}
    kw = dict(s_path=s_path, turned=turned, slip=slip, yaw_gt=yaw_gt)
    res = {'whole': {st: segment_errors(t, p, R, p_gt, R_gt, yaw_est=yaws[st], **kw)
                     for st, (p, R) in est.items()}, 'segments': []}
    for name, t0, t1 in segments:
        row = {'name': name}
        for st, (p, R) in est.items():
            row[st] = segment_errors(t, p, R, p_gt, R_gt, t0, t1, yaw_est=yaws[st], **kw)
        res['segments'].append(row)
    return res


def evaluate_course_log(log, params=None, run=None, segment_s=None, slip=True) -> dict:
    """Run the estimator over a course log (joint states + the walking layer's gait state) and measure both stages
    over the whole course and over ``segment_s``-long segments (None: 10 s)."""
    from .evaluation import run_estimator
    if run is None:
        run = run_estimator(log, params=params)
    t = run['t']
    p_gt, R_gt = ground_truth_in_start_frame(log)
    est = {'stage1': (run['stage1_position'], Rotation.from_quat(run['stage1_quat'])),
           'fused': (run['fused_position'], Rotation.from_quat(run['fused_quat']))}
    seg = 10.0 if segment_s is None else segment_s
    edges = np.arange(t[0], t[-1] + 1e-9, seg)
    if len(edges) < 2 or t[-1] - edges[-1] > 0.5 * seg:
        edges = np.append(edges, t[-1])
    else:
        edges[-1] = t[-1]
    segments = [(f'{a:.0f}-{b:.0f} s', a, b) for a, b in zip(edges[:-1], edges[1:])]
    sl = foot_slip(log) if slip and 'contact_gt' in log else None
    res = trajectory_errors(t, est, p_gt, R_gt, segments, sl)
    out = dict(res['whole'])
    out['segments'] = res['segments']
    out['update_time_us'] = float(run['update_time_us'])
    out['valid_fraction'] = float(np.mean(run['valid'])) if len(t) else 0.0
    out['mean_contacts'] = float(np.mean(run['n_contact'])) if len(t) else 0.0
    out['discarded_increments'] = int(run['discarded'][-1]) if len(t) else 0
    if 'contact_gt' in log:
        out['contact_agreement'] = float(np.mean(run['contact'] == (np.asarray(log['contact_gt']) > 0.5)))
    if sl is not None:
        out['slip_per_leg_m'] = sl['per_leg_m'].tolist()
    if 'mode' in run:
        m = np.asarray(run['mode'])
        out['mode_fractions'] = {str(k): float(np.mean(m == k)) for k in np.unique(m)}
    try:
        from .evo_check import evo_figures
        out['evo'] = evo_figures(t, run['fused_position'], run['fused_quat'], p_gt, R_gt.as_quat())
    except ImportError:        # evo is the optional extra 'eval'
        pass
    out['traces'] = {'t': t[::100], 'gt': p_gt[::100], 'stage1': run['stage1_position'][::100],
                     'fused': run['fused_position'][::100], 's_path': smoothed_path(t, p_gt)[::100]}
    return out


def json_safe(o):
    """Nested dicts/lists/tuples as JSON: numpy values as Python ones, non-finite floats as None, and any other
    object as its string (the one converter for every JSON the project writes)."""
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if hasattr(o, 'tolist') and not isinstance(o, (str, bytes)):   # numpy array or scalar
        return json_safe(o.tolist())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if o is None or isinstance(o, (str, int, bool)):
        return o
    return str(o)
