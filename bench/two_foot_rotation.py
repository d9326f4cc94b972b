"""The body's rotation about the line through the two feet of a two-foot increment (stage 1 while a leg is lost,
``stage1.two_foot_increment_lost_leg``): what ground truth says it is, whether the estimator's own tilt carries it,
and what the fused estimate would gain if it had it (ground truth used for measuring only).

    python bench/two_foot_rotation.py DIR/limp_leg_0 [--variants defaults,oracle,...] [--window 50]

Per two-foot span (consecutive two-foot increments) it prints the ground-truth rotation about the foot line against
the fused estimate's and against the change of stage 2's up vector (mean over W samples before the span and over
its last W samples). Then it replays the log once per variant, adding to the fused pose after each two-foot
increment (``LegOdometry.R`` / ``p``) a rotation phi about the foot line (body frame) and the translation that
pivots the body about its feet, -phi R (u x c) (c: the feet's centroid at t-1; its world-vertical part stays the
bridge's, as ``lost_leg_vertical_from_bridge`` does), and prints the suite's measures (``metrics.segment_errors``):

- ``oracle``: phi from ground truth; ``oracle-rotation``: the rotation only;
- ``oracle-discarded``: instead the ground-truth rotation in the discarded increments while a leg is lost
  (``oracle-discarded-tilt``: its tilt only, the estimator's yaw kept; ``oracle-both``: both oracles' rotations,
  no pivot translation; ``oracle-both-pivot``: with it, its vertical part included and
  ``lost_leg_vertical_from_bridge`` off);
- ``gravity-T-G``: phi = G x the change of stage 2's up vector (low-passed with time constant T s) about the line.

Docs: docs/odometry_misses.md, "Limp leg: the rotation the two-foot increments cannot see".
"""
import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from crawler_msgs_py.layout import JointSample
from crawler_odometry.estimator import LegOdometry
from crawler_odometry.evaluation import GaitStateReplay, gait_state_rows
from crawler_odometry.metrics import ground_truth_in_start_frame, segment_errors
from crawler_odometry.stage1 import S1_PREVIOUS_BUFFER, STATUS_DISCARDED, STATUS_INSUFFICIENT

FAULT_S = 5.0          # the limp courses' fault time: the tilt bias is taken after it


def _up_of_tilt(pitch, roll):
    """World up in base_link for a measured (pitch, roll)."""
    return Rotation.from_euler('ZYX', [0.0, pitch, roll]).as_matrix()[2]


def _about_line(u, up, d_up):
    """The rotation about the body-frame line u that changes the body-frame up vector by d_up (d up = -w x up)."""
    a = np.cross(u, up)
    return -float(d_up @ a) / float(a @ a)


def replay(log, variant='defaults'):
    """One pass of the estimator over ``log`` with ``variant`` (module docstring) -> (measures, per-sample arrays)."""
    t = np.asarray(log['t'], float)
    n = len(t)
    q = log['position'].reshape(n, 6, 3)
    tau = log['effort'].reshape(n, 6, 3)
    vel = log['velocity'].reshape(n, 6, 3)
    gait = gait_state_rows(log)
    p_gt, R_gt = ground_truth_in_start_frame(log)
    Rg = R_gt.as_matrix()
    full_pivot = variant == 'oracle-both-pivot'
    odo = LegOdometry(params={'stage1': {'lost_leg_vertical_from_bridge': False}} if full_pivot else None)
    schedule = GaitStateReplay()
    s1 = odo.stage1
    parts = variant.split('-')
    gravity = parts[0] == 'gravity'
    alpha = 0.001 / (float(parts[1]) + 0.001) if gravity else 0.0
    gain = float(parts[2]) if gravity else 0.0
    two_foot = variant in ('oracle', 'oracle-rotation', 'oracle-both', 'oracle-both-pivot') or gravity
    discarded = variant in ('oracle-discarded', 'oracle-discarded-tilt', 'oracle-both', 'oracle-both-pivot')
    P, Q, tilt = np.zeros((n, 3)), np.zeros((n, 4)), np.full((n, 2), np.nan)
    two, lines = np.zeros(n, bool), np.zeros((n, 3))
    up_lp = up_lp_previous = None
    for k in range(n):
        schedule.before(odo, float(t[k]), gait[k])
        R_before = odo.R.copy()
        e = odo.update(JointSample(float(t[k]), q[k], vel[k], tau[k]))
        tilt[k] = e.tilt_measured
        up_lp_previous = up_lp
        if math.isfinite(tilt[k, 0]):
            up = _up_of_tilt(*tilt[k])
            up_lp = up if up_lp is None else up_lp + alpha * (up - up_lp)
        lost = any(odo.lost)
        if k > 0 and lost and e.stage1_status == STATUS_DISCARDED and discarded:
            R_new = R_before @ (Rg[k - 1].T @ Rg[k])
            if variant == 'oracle-discarded-tilt':
                yaw = Rotation.from_matrix(odo.R).as_euler('ZYX')[0]
                _, pitch, roll = Rotation.from_matrix(R_new).as_euler('ZYX')
                R_new = Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix()
            odo.R = R_new
        feet = np.flatnonzero(s1.weights > 0.0)
        if k > 0 and lost and e.stage1_status == STATUS_INSUFFICIENT and len(feet) == 2:
            w, previous = s1.weights, s1.feet_buffers[1 - s1.record[S1_PREVIOUS_BUFFER]]
            a, b = feet
            u = previous[b] - previous[a]
            u /= np.linalg.norm(u)
            two[k], lines[k] = True, u
            phi = None
            if two_foot and not gravity:
                phi = float(Rotation.from_matrix(Rg[k - 1].T @ Rg[k]).as_rotvec() @ u)
            elif gravity and up_lp is not None and up_lp_previous is not None:
                phi = gain * _about_line(u, up_lp, up_lp - up_lp_previous)
            if phi is not None:
                R = odo.R.copy()
                if variant not in ('oracle-rotation', 'oracle-both'):
                    c = (w[a] * previous[a] + w[b] * previous[b]) / (w[a] + w[b])
                    dp = R @ (-phi * np.cross(u, c))
                    if not full_pivot:
                        dp[2] = 0.0
                    odo.p = odo.p + dp
                odo.R = R @ Rotation.from_rotvec(phi * u).as_matrix()
        P[k], Q[k] = odo.p, Rotation.from_matrix(odo.R).as_quat()
    R_est = Rotation.from_quat(Q)
    m = segment_errors(t, P, R_est, p_gt, R_gt)
    after = t > FAULT_S
    m['pitch_mean_after_deg'] = float(np.degrees(np.mean(R_est.as_euler('ZYX')[after, 1]
                                                         - R_gt.as_euler('ZYX')[after, 1])))
    Re = R_est.as_matrix()
    d_body = np.einsum('kji,kj->ki', Rg[:-1], np.diff(p_gt, axis=0))
    m['z_tilt_part_m'] = float(np.sum(np.einsum('kj,kj->k', (Re[:-1] - Rg[:-1])[:, 2, :], d_body)[after[:-1]]))
    return m, dict(t=t, two=two, lines=lines, Re=Re, Rg=Rg, tilt=tilt)


def spans(arrays, window=50):
    """Per two-foot span: ground-truth rotation about the foot line against the fused one and stage 2's."""
    two, lines, Re, Rg, tilt = (arrays[k] for k in ('two', 'lines', 'Re', 'Rg', 'tilt'))
    ks = np.flatnonzero(two)
    starts = [0] + [i for i in range(1, len(ks)) if ks[i] != ks[i - 1] + 1]
    ends = starts[1:] + [len(ks)]
    up_m = np.array([_up_of_tilt(*x) if math.isfinite(x[0]) else (np.nan,) * 3 for x in tilt])
    G, F, M = [], [], []
    for s, e in zip(starts, ends):
        k0, k1, u = ks[s] - 1, ks[e - 1], lines[ks[s]]
        G.append(_about_line(u, Rg[k0, 2], Rg[k1, 2] - Rg[k0, 2]))
        F.append(_about_line(u, Rg[k0, 2], Re[k1, 2] - Re[k0, 2]))
        w0, w1 = up_m[max(k0 - window, 0):k0 + 1], up_m[max(k1 - window + 1, 0):k1 + 1]
        w0, w1 = w0[np.isfinite(w0[:, 0])], w1[np.isfinite(w1[:, 0])]
        M.append(_about_line(u, Rg[k0, 2], w1.mean(0) - w0.mean(0)) if len(w0) and len(w1) else np.nan)
    G, F, M = map(np.array, (G, F, M))
    ok = np.isfinite(M)
    lengths = np.array(ends) - np.array(starts)

    def line(name, X, f):
        return '%s rms %.2f deg, corr %.2f, slope on ground truth %.2f' % (
            name, math.degrees(math.sqrt(np.mean(X[f] ** 2))), np.corrcoef(G[f], X[f])[0, 1],
            (X[f] @ G[f]) / (G[f] @ G[f]))
    return ('%d two-foot increments in %d spans (median %d samples); ground truth about the line: rms %.2f deg, '
            'mean %+.2f\n  %s\n  %s' % (len(ks), len(lengths), np.median(lengths),
                                       math.degrees(math.sqrt(np.mean(G ** 2))), math.degrees(np.mean(G)),
                                       line('fused', F, np.ones(len(G), bool)),
                                       line('stage-2 change (W=%d)' % window, M, ok)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('course', type=Path)
    ap.add_argument('--window', type=int, default=50, help="samples of stage 2's up vector averaged per span end")
    ap.add_argument('--variants', default='defaults,oracle,oracle-rotation,oracle-discarded,'
                                          'oracle-discarded-tilt,oracle-both,gravity-0.03-1,gravity-0.03-0.3,'
                                          'gravity-0.1-1')
    args = ap.parse_args(argv)
    log = dict(np.load(args.course / 'log.npz'))
    for i, variant in enumerate(args.variants.split(',')):
        m, arrays = replay(log, variant)
        if i == 0:
            print(args.course.name, spans(arrays, args.window))
        print('%s %-22s endpoint %.2f %%  z %+.2f cm  xy %.2f cm  0.5 m median %.1f %%  pitch rms %.2f deg  '
              'pitch mean after fault %+.2f deg  z tilt part %+.2f cm  yaw %+.1f deg' % (
                  args.course.name, variant, m['endpoint_pct'], 100 * m['z_error_m'], 100 * m['xy_error_m'],
                  m['rpe_median_pct'], m['pitch_rms_deg'], m['pitch_mean_after_deg'], 100 * m['z_tilt_part_m'],
                  m['yaw_error_deg']), flush=True)


if __name__ == '__main__':
    sys.exit(main())
