"""What an odometry error is made of, measured on one course log of the suite (ground truth used here only).

    python -m crawler_bringup.odometry_breakdown DIR/COURSE [DIR/COURSE ...] [--params JSON]

Per course, for the fused estimate:
- the endpoint error split along / across the motion, the part the heading error makes, and the ground-truth
  motion over the neglected increments (``metrics.error_parts``);
- the yaw error split per sample k (fit weights: the estimator's stance set at k-1 and k, its load weights):
  ``E - G = (E - A) + (A - B) + (B - G)`` with E the estimator's yaw increment, A the yaw of the rigid fit of its
  own forward-kinematics feet, B that fit of the ground-truth feet in the ground-truth body frame, G the
  ground-truth yaw increment. E - A: slip handling, load weights, discards and bridges; A - B: kinematics (the
  drives' elasticity, the rolling feet); B - G: the world rotation of the stance-foot cloud (foot slip: the floor
  no proprioceptive estimator can see with that stance set). B with the ground-truth stance set instead
  (``contact_gt``, foot above 5 N) against B with the estimator's set: the cost of contact misclassification;
- the gravity vector (stage 2) against the ground-truth pitch / roll: mean bias and rms while measured;
- per leg: false / missed stance of the estimator's fit set against ground truth.
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from crawler_odometry.evaluation import run_estimator
from crawler_odometry.metrics import error_parts, ground_truth_in_start_frame, smoothed_path
from crawler_odometry.stage1 import rigid_fit_into

from crawler_description.model import LEGS


def _yaw_of(R):
    return math.atan2(R[1, 0], R[0, 0])


def _fit_yaws(feet, w_both):
    """Yaw of the fit mapping feet[k-1] onto feet[k] (base_link) per sample -> body yaw increments (N,)."""
    n = len(feet)
    out = np.zeros(n)
    R, t = np.empty((3, 3)), np.empty(3)
    for k in range(1, n):
        w = w_both[k]
        used = w > 0
        finite = np.isfinite(feet[k - 1][used]).all() and np.isfinite(feet[k][used]).all()
        if np.count_nonzero(used) < 3 or not finite:
            continue
        rigid_fit_into(np.ascontiguousarray(feet[k - 1]), np.ascontiguousarray(feet[k]), w, R, t)
        out[k] = -_yaw_of(R)          # the feet turn one way in the body frame when the body turns the other
    return out


def breakdown(d: Path, params=None) -> dict:
    log = dict(np.load(d / 'log.npz'))
    run = run_estimator(log, params=params)
    t = run['t']
    n = len(t)
    p_gt, R_gt = ground_truth_in_start_frame(log)
    R_est = Rotation.from_quat(run['fused_quat'])
    yaw_gt = np.unwrap(R_gt.as_euler('ZYX')[:, 0])
    yaw_est = np.unwrap(R_est.as_euler('ZYX')[:, 0])
    p_est = run['fused_position']
    s = smoothed_path(t, p_gt)
    neglected = np.diff(run['discarded'], prepend=run['discarded'][:1]) > 0
    parts = error_parts(p_est, yaw_est, p_gt, yaw_gt, 0, n - 1, neglected)
    path = float(s[-1] - s[0])
    err = float(np.linalg.norm((p_est[-1] - p_est[0])[:2] - (p_gt[-1] - p_gt[0])[:2]))

    # feet: FK of the estimator (sphere centres, motor-side angles) and ground truth in the ground-truth body frame
    from crawler_odometry.kernel import LegKernel
    from crawler_description.model import default_model
    kern = LegKernel(default_model(), None)
    q = np.asarray(log['position'], float).reshape(n, 6, 3)
    tau = np.asarray(log['effort'], float).reshape(n, 6, 3)
    fk = np.empty((n, 6, 3))
    fz = np.empty((n, 6))
    for k in range(n):
        feet, forces, _ = kern.compute(q[k].tolist(), tau[k].tolist(), None, None, None, 0.0)
        fk[k] = feet
        fz[k] = np.asarray(forces)[:, 2]
    Rw = Rotation.from_quat(np.asarray(log['gt_quaternion_xyzw'], float)).as_matrix()
    pw = np.asarray(log['gt_position'], float)
    fw = np.asarray(log['foot_position'], float)
    gt_body = np.einsum('nji,nlj->nli', Rw, fw - pw[:, None, :])
    c_est = np.asarray(run['contact'], bool)
    fz0 = np.nan_to_num(fz)
    load = np.clip(np.minimum(fz0, np.r_[fz0[:1], fz0[:-1]]) / 15.0, 0.0, 1.0)    # the estimator's load weights
    w_est = (c_est & np.r_[c_est[:1], c_est[:-1]]) * load
    c_gt = (np.asarray(log['contact_gt']) > 0.5) & (np.nan_to_num(fz) > 5.0)
    w_gt = (c_gt & np.r_[c_gt[:1], c_gt[:-1]]) * load
    E = np.r_[0.0, np.diff(yaw_est)]
    G = np.r_[0.0, np.diff(yaw_gt)]
    A = _fit_yaws(fk, w_est)
    B = _fit_yaws(gt_body, w_est)
    Bg = _fit_yaws(gt_body, w_gt)
    deg = math.degrees
    yaw = {'total_deg': deg(float((E - G).sum())),
           'estimator_vs_own_fit_deg': deg(float((E - A).sum())),
           'kinematics_deg': deg(float((A - B).sum())),
           'foot_cloud_world_rotation_deg': deg(float((B - G).sum())),
           'gt_contact_set_world_rotation_deg': deg(float((Bg - G).sum())),
           'neglected_samples_deg': deg(float((E - G)[neglected].sum()))}
    lost = np.asarray(log['phase']) == 2
    any_lost = lost.any(axis=1)
    yaw['while_a_leg_lost_deg'] = deg(float((E - G)[any_lost].sum()))
    mode = np.asarray(run['mode'])
    yaw['rough_set_deg'] = deg(float((E - G)[mode == 'rough'].sum()))
    # stage 2 against ground truth
    tm = np.asarray(run['tilt_measured'])
    ok = np.isfinite(tm).all(axis=1)
    e_gt = R_gt.as_euler('ZYX')
    e_est = R_est.as_euler('ZYX')
    grav = {'measured_fraction': float(ok.mean()),
            'pitch_bias_deg': deg(float(np.mean(tm[ok, 0] - e_gt[ok, 1]))) if ok.any() else float('nan'),
            'roll_bias_deg': deg(float(np.mean(tm[ok, 1] - e_gt[ok, 2]))) if ok.any() else float('nan'),
            'pitch_rms_deg': (deg(float(np.sqrt(np.mean((tm[ok, 0] - e_gt[ok, 1]) ** 2)))) if ok.any()
                              else float('nan')),
            'fused_pitch_bias_deg': deg(float(np.mean(e_est[:, 1] - e_gt[:, 1]))),
            'fused_roll_bias_deg': deg(float(np.mean(e_est[:, 2] - e_gt[:, 2])))}
    legs = {}
    for i, leg in enumerate(LEGS):
        on = np.asarray(log['contact_gt'])[:, i] > 0.5
        legs[leg] = {'false_stance': float(np.mean(c_est[:, i] & ~on)),
                     'missed_stance': float(np.mean(~c_est[:, i] & c_gt[:, i])),
                     'lost_fraction': float(lost[:, i].mean())}
    return {'course': d.name, 'path_m': path, 'endpoint_xy_pct': 100 * err / path, 'z_error_cm':
            100 * float((p_est[-1, 2] - p_est[0, 2]) - (p_gt[-1, 2] - p_gt[0, 2])),
            'along_pct': 100 * parts['along_m'] / path, 'across_pct': 100 * parts['across_m'] / path,
            'from_yaw_pct': [100 * x / path for x in parts['yaw_part_m']],
            'lost_pct': [100 * x / path for x in parts['lost_m']],
            'neglected_fraction': float(neglected.mean()), 'rough_fraction': float(np.mean(mode == 'rough')),
            'yaw': yaw, 'gravity': grav, 'legs': legs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('dirs', nargs='+')
    ap.add_argument('--params', default=None)
    a = ap.parse_args(argv)
    params = json.loads(a.params) if a.params else None
    for d in a.dirs:
        r = breakdown(Path(d), params)
        print(json.dumps(r, indent=None, default=float))
        sys.stdout.flush()


if __name__ == '__main__':
    main()
