"""The optimised leg odometry (scalar kernels, issue 7 follow-up) gives the trajectory of the original numpy code.

``_Reference`` below is the implementation before the optimisation (crawler_odometry as of issue 7: RobotModel.fk /
foot_forces, numpy rigid fit with eigvalsh, np.cross rolling shift, matrix ESKF correction), kept verbatim in the
parts that produce the numbers, so that a later change of the package cannot silently move the estimate.
"""
import math

import numpy as np
import pytest

from crawler_description.model import default_model
from crawler_msgs_py.layout import JointSample
from crawler_odometry.estimator import GRAVITY, LegOdometry
from crawler_odometry.stage1 import STATUS_ACCEPTED_SLIP, STATUS_DROPPED, STATUS_OK
from crawler_odometry.stage2 import LegGravity, tilt_from_force
from crawler_odometry.stage3 import euler_zyx, orthonormalize, rot_tilt, rot_z, split_yaw_tilt
from crawler_odometry.synthetic import synth_walk

MODEL = default_model()


# ------------------------------------------------------------------------------ the original implementation
def _ref_rotvec(R):
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    ang = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return v if ang < 1e-9 else v * (ang / math.sin(ang))


def _ref_quat(R):
    m00, m11, m22 = float(R[0, 0]), float(R[1, 1]), float(R[2, 2])
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    q = np.array(q, float)
    if q[3] < 0:
        q = -q
    return q / np.linalg.norm(q)


def _ref_rigid_fit(p_prev, p_curr, w):
    W = w.sum()
    c_prev, c_curr = w @ p_prev / W, w @ p_curr / W
    a, b = p_prev - c_prev, p_curr - c_curr
    U, S, Vt = np.linalg.svd((a * w[:, None]).T @ b)
    V = Vt.T
    R = V @ U.T
    if np.linalg.det(R) < 0.0:
        V[:, 2] = -V[:, 2]
        R = V @ U.T
    t = c_curr - R @ c_prev
    res = b - a @ R.T
    rms = float(np.sqrt(max(float(w @ np.einsum('ij,ij->i', res, res)), 0.0) / W))
    ev = np.linalg.eigvalsh((a * w[:, None]).T @ a / W)
    return R, t, rms, float(np.sqrt(max(ev[1], 0.0))), int(np.count_nonzero(w))


def _ref_distance_change(p_prev, p_curr, w):
    m = w > 0
    d_prev = np.linalg.norm(p_prev[:, None, :] - p_prev[None, :, :], axis=-1)
    d_curr = np.linalg.norm(p_curr[:, None, :] - p_curr[None, :, :], axis=-1)
    out = (np.abs(d_curr - d_prev) * (m[:, None] & m[None, :])).sum(axis=1)
    out[~m] = -np.inf
    return out


class _Reference:
    """Original LegOdometry.update (pose, covariance, twist), same configuration as the package's."""

    def __init__(self, params=None):
        cur = LegOdometry(params=params)          # only for the resolved configuration
        self.cfg = cur.cfg
        c, s1, s2, s3, cv = (self.cfg[k] for k in ('contact', 'stage1', 'stage2', 'stage3', 'covariance'))
        self.enter, self.stay = c['enter_force_n'], c['stay_force_n']
        self.s1 = s1
        self.s2 = s2
        self.Qp, self.Qm = np.diag(s3['qp_rad2']), np.diag(s3['qm_rad2'])
        self.P = np.diag(np.asarray(s3['p0_rad2'], float))
        self.k_trans, self.min_std = cv['translation_noise_per_m'], cv['min_translation_std_m']
        self.k_yaw, self.tau_tw = cv['yaw_noise_rad_per_rad'], self.cfg['twist_time_constant_s']
        self.radius = float(MODEL.params.get('foot_radius_m', 0.0)) if s1.get('foot_contact_point', True) else 0.0
        self.lg = LegGravity(MODEL, GRAVITY) if s2.get('compensate_leg_gravity', True) else None
        self.M = np.einsum('lij,jk->lik', MODEL.R_body_B, MODEL.R_B0)
        self.weight = float(MODEL.total_mass) * GRAVITY
        self.R, self.R1, self.p, self.p1 = np.eye(3), np.eye(3), np.zeros(3), np.zeros(3)
        self.pos_cov, self.yaw_var = np.zeros((3, 3)), 0.0
        self.v, self.w, self.twist_var = np.zeros(3), np.zeros(3), np.zeros(6)
        self.state = np.zeros(6, bool)
        self.prev_feet = self.prev_contact = self.q_prev = self.up_guess = self.last_t = None
        self.fz_prev = self.load = None     # load-dependent fit weights (stage1.full_weight_force_n)
        self.init_f, self.init_n, self.n_upd = np.zeros(3), 0, 0
        self.initialised = not s2['init_tilt_from_torques']

    def _fit_step(self, feet, contact, shift):
        prev_feet, prev_contact = self.prev_feet, self.prev_contact
        self.prev_feet, self.prev_contact = feet.copy(), contact.copy()
        if shift is not None:
            feet = feet + shift
        eye, zero = np.eye(3), np.zeros(3)
        if prev_feet is None:
            return eye, zero, None
        w = (contact & prev_contact).astype(float)
        if self.load is not None:
            w = np.where(contact & prev_contact, self.load, 0.0)
        s = self.s1
        if np.count_nonzero(w > 0) < s['min_contacts']:
            return eye, zero, None

        def usable(f):
            return f[4] >= s['min_contacts'] and f[3] >= s['min_spread_m'] / 2.0
        fit = _ref_rigid_fit(prev_feet, feet, w)
        if not usable(fit):
            return eye, zero, None
        if fit[2] <= s['slip_threshold_m']:
            return fit[0], fit[1], fit
        if fit[4] > 3:
            dropped = int(np.argmax(_ref_distance_change(prev_feet, feet, w)))
            w2 = w.copy()
            w2[dropped] = 0.0
            fit2 = _ref_rigid_fit(prev_feet, feet, w2)
            if usable(fit2):
                fit = fit2
                if fit[2] <= s['slip_threshold_m']:
                    return fit[0], fit[1], fit
        if fit[2] <= s['discard_threshold_m']:
            return fit[0], fit[1], fit
        return eye, zero, None

    def _correct(self, R_pred, beta, gamma):
        R_a, R_bg = split_yaw_tilt(R_pred)
        R_delta = R_bg @ rot_tilt(beta, gamma).T
        dz = np.array([math.asin(max(-1.0, min(1.0, -float(R_delta[2, 0])))),
                       math.atan2(float(R_delta[2, 1]), float(R_delta[2, 2]))])
        K = self.P @ np.linalg.inv(self.P + self.Qm)
        dx = K @ dz
        self.P = (np.eye(2) - K) @ self.P
        return R_a @ rot_tilt(dx[0], dx[1]).T @ R_bg

    def update(self, t, q, tau):
        dt = None if self.last_t is None else t - self.last_t
        self.last_t = t
        feet = MODEL.fk(q)
        shift = None
        if self.radius > 0.0 and self.q_prev is not None:
            dq = q - self.q_prev
            d23 = dq[:, 1] + 2.0 * dq[:, 2]
            w0 = np.stack([np.sin(q[:, 0]) * d23, -np.cos(q[:, 0]) * d23, dq[:, 0]], axis=-1)
            shift = -self.radius * np.cross(np.einsum('lij,lj->li', self.M, w0), self.R[2, :])
        self.q_prev = q.copy()
        if self.lg is not None:
            up = self.R[2, :] if self.initialised else self.up_guess
            if up is not None:
                tau = tau - self.lg.torques(q, up)
        forces = MODEL.foot_forces(q, tau)
        fz = np.nan_to_num(forces[:, 2], nan=-np.inf)
        self.state = fz > np.where(self.state, self.stay, self.enter)
        contact = self.state.copy()
        fw = float(self.s1.get('full_weight_force_n', 0.0))
        if fw > 0:
            prev = self.fz_prev if self.fz_prev is not None else forces[:, 2]
            self.load = np.minimum(1.0, np.minimum(forces[:, 2], prev) / fw)
        self.fz_prev = forces[:, 2].copy()
        R_f, t_f, fit = self._fit_step(feet, contact, shift)
        meas = None
        support = float(self.s2.get('support_force_n', 0.0))
        s2_legs = np.nan_to_num(forces[:, 2], nan=-np.inf) > support if support > 0 else contact
        if np.count_nonzero(s2_legs) >= self.s2['min_contacts']:
            f = np.nansum(forces[s2_legs], axis=0)
            if self.s2['min_force_ratio'] <= float(np.linalg.norm(f)) / self.weight <= self.s2['max_force_ratio']:
                meas = (*tilt_from_force(f), f)
        if not self.initialised and meas is not None:
            first = self.up_guess is None and self.lg is not None
            self.up_guess = meas[2] / np.linalg.norm(meas[2])
            if not first:
                self.init_f += meas[2]
                self.init_n += 1
            if self.init_n >= max(1, int(self.s2['init_samples'])):
                beta, gamma = tilt_from_force(self.init_f / self.init_n)
                self.R = rot_z(euler_zyx(self.R)[0]) @ rot_tilt(beta, gamma)
                self.R1 = rot_z(euler_zyx(self.R1)[0]) @ rot_tilt(beta, gamma)
                self.initialised = True
        R_odo = R_f.T
        self.R1 = self.R1 @ R_odo
        self.p1 = self.p1 - self.R1 @ t_f
        R_pred = self.R @ R_odo
        self.P = self.P + self.Qp
        self.R = self._correct(R_pred, meas[0], meas[1]) if (meas is not None and self.initialised) else R_pred
        d = -(self.R @ t_f)
        self.p = self.p + d
        self.n_upd += 1
        if self.n_upd % 1000 == 0:
            self.R, self.R1 = orthonormalize(self.R), orthonormalize(self.R1)
        if fit is not None:
            n = max(fit[4], 1)
            var_t = fit[2] ** 2 / n + self.min_std ** 2 + (self.k_trans * float(np.linalg.norm(d))) ** 2
            J = np.array([-d[1], d[0], 0.0])
            self.pos_cov += var_t * np.eye(3) + self.yaw_var * np.outer(J, J)
            self.yaw_var += (self.k_yaw * abs(float(_ref_rotvec(R_odo)[2]))) ** 2 + (fit[2] ** 2 / n) / 0.1 ** 2
            if dt is not None and dt > 0:
                a = dt / (self.tau_tw + dt) if self.tau_tw > 0 else 1.0
                self.v += a * (-t_f / dt - self.v)
                self.w += a * (_ref_rotvec(R_odo) / dt - self.w)
                var_v = (fit[2] ** 2 / n + self.min_std ** 2) / dt ** 2
                raw = np.array([var_v] * 3 + [var_v / 0.1 ** 2] * 3)
                self.twist_var += a * (raw * a / (2.0 - a) - self.twist_var) if a < 1.0 else raw - self.twist_var
        return contact


# ------------------------------------------------------------------------------ the comparison
def _compare(log, params=None):
    ref, cur = _Reference(params), LegOdometry(params=params)
    worst = {'position': 0.0, 'stage1_position': 0.0, 'quaternion': 0.0, 'pos_cov': 0.0, 'yaw_var': 0.0,
             'velocity': 0.0}
    statuses, contact_mismatch = set(), 0
    for k in range(len(log['t'])):
        q, tau = log['position'][k].reshape(6, 3), log['effort'][k].reshape(6, 3)
        c_ref = ref.update(float(log['t'][k]), q, tau)
        e = cur.update(JointSample(float(log['t'][k]), q, np.zeros((6, 3)), tau))
        statuses.add(e.stage1_status)
        contact_mismatch += int(np.any(c_ref != e.contact))
        worst['position'] = max(worst['position'], float(np.abs(e.position - ref.p).max()))
        worst['stage1_position'] = max(worst['stage1_position'], float(np.abs(e.stage1_position - ref.p1).max()))
        worst['quaternion'] = max(worst['quaternion'], float(np.abs(e.quaternion_xyzw - _ref_quat(ref.R)).max()))
        worst['pos_cov'] = max(worst['pos_cov'], float(np.abs(e.pose_covariance[:3, :3] - ref.pos_cov).max()))
        worst['yaw_var'] = max(worst['yaw_var'], abs(e.pose_covariance[5, 5] - ref.yaw_var))
        worst['velocity'] = max(worst['velocity'], float(np.abs(e.linear_velocity_body - ref.v).max()))
    return worst, statuses, contact_mismatch


# the reference has one parameter set: the automatic switch (tested in test_odometry_core) stays off here, and
# none of the later additions (fallback feet, ground normal from the feet, bridged increments, the rolling shift
# kept by the residual, discarded fits redone from the agreeing feet, stage 2's support forces at the contact
# point and without the drive inertia, stage 3's measurement noise from the force ratio)
_STAGE2_AS_REFERENCE = {'force_at_contact_point': False, 'drive_inertia_kgm2': 0.0}
FIXED_SET = {'adaptation': {'rough_height_deviation_m': 0.0, 'rough_reflex_rate_per_s': 0.0},
             'stage1': {'fallback_force_n': 0.0, 'contact_normal_from_feet': False, 'bridge_insufficient': False,
                        'rolling_from_residual': False, 'discarded_agreement_m': 0.0},
             'stage2': _STAGE2_AS_REFERENCE, 'stage3': {'qm_force_ratio_width': 0.0}}


@pytest.mark.parametrize('name,kwargs,params', [
    ('tilted turning walk with a slipping foot', dict(duration_s=2.5, vx=0.03, wz=0.2, ground_pitch=0.05,
                                                       slip_leg='L1', slip_velocity_m_s=0.15,
                                                       slip_window=(1.0, 1.3)), FIXED_SET),
    ('fast walk with a compliance-like pitch drift', dict(duration_s=3.0, vx=0.05, pitch_drift_rad_s=0.005),
     FIXED_SET),
    ('point feet, no link-gravity compensation, other thresholds',
     dict(duration_s=2.0, vx=0.04, wz=-0.1, ground_roll=0.04),
     {**FIXED_SET, 'contact': {'enter_force_n': 4.0, 'stay_force_n': 2.5}, 'stage3': {'qp_rad2': [2e-8, 2e-8], 'qm_force_ratio_width': 0.0},
      'stage1': {**FIXED_SET['stage1'], 'foot_contact_point': False}, 'stage2': {**_STAGE2_AS_REFERENCE, 'compensate_leg_gravity': False}}),
])
def test_optimised_estimator_reproduces_the_original_trajectory(name, kwargs, params):
    # Walks whose legs stay away from the fully extended (singular) posture: there f = -(J^T)^-1 tau is
    # rounding noise times 1e16 in either implementation, and the two cannot agree.
    log = synth_walk(**kwargs)
    worst, statuses, contact_mismatch = _compare(log, params)
    assert contact_mismatch == 0, f'{name}: contact states differ from the original in {contact_mismatch} samples'
    assert worst['position'] < 1e-9 and worst['stage1_position'] < 1e-9, \
        f'{name}: the trajectory moved by more than 1e-9 m against the original implementation: {worst}'
    assert worst['quaternion'] < 1e-9, f'{name}: orientation differs from the original: {worst}'
    assert worst['pos_cov'] < 1e-12 and worst['yaw_var'] < 1e-12 and worst['velocity'] < 1e-9, \
        f'{name}: covariance / twist differ from the original: {worst}'
    assert STATUS_OK in statuses, f'{name}: the comparison never ran an accepted fit ({statuses})'
    if 'slip_leg' in kwargs:
        assert {STATUS_DROPPED, STATUS_ACCEPTED_SLIP} <= statuses, \
            f'{name}: the slip handling was not exercised ({statuses}), the comparison misses that path'


def test_scalar_kernels_match_the_numpy_model_on_random_postures():
    from crawler_odometry.kernel import LegKernel
    from crawler_odometry.stage1 import rigid_fit
    rng = np.random.default_rng(7)
    lg = LegGravity(MODEL, GRAVITY)
    kernel = LegKernel(MODEL, lg.A)
    for _ in range(50):
        q = np.clip(MODEL.nominal_joint_angles() + rng.normal(0.0, 0.2, (6, 3)), MODEL.q_min, MODEL.q_max)
        q[:, 2] = np.maximum(q[:, 2], 0.05)          # away from the extended (singular) leg
        tau = rng.normal(0.0, 1.0, (6, 3))
        up = rng.normal(0.0, 0.1, 3) + [0.0, 0.0, 1.0]
        up /= np.linalg.norm(up)
        feet, forces, _ = kernel.compute(q.tolist(), tau.tolist(), up.tolist())
        assert np.allclose(feet, MODEL.fk(q), rtol=0, atol=1e-15), 'kernel FK differs from RobotModel.fk'
        f_ref = MODEL.foot_forces(q, tau - lg.torques(q, up))
        assert np.allclose(forces, f_ref, rtol=1e-12, atol=1e-12), 'kernel foot forces differ from RobotModel'
        w = (rng.random(6) > 0.3).astype(float)
        if w.sum() < 3:
            w[:3] = 1.0
        R = rot_z(rng.normal()) @ rot_tilt(rng.normal(0, 0.1), rng.normal(0, 0.1))
        moved = MODEL.fk(q) @ R.T + rng.normal(0.0, 1e-3, 3) + rng.normal(0.0, 1e-5, (6, 3))
        fit, ref = rigid_fit(MODEL.fk(q), moved, w), _ref_rigid_fit(MODEL.fk(q), moved, w)
        assert np.allclose(fit.R, ref[0], atol=1e-13) and np.allclose(fit.t, ref[1], atol=1e-15), 'rigid fit R, t'
        assert abs(fit.rms_m - ref[2]) < 1e-15 and abs(fit.spread_m - ref[3]) < 1e-12 and fit.n == ref[4], \
            f'rigid fit rms/spread: {fit.rms_m, fit.spread_m} vs {ref[2:4]}'


def test_an_estimate_kept_by_the_caller_does_not_change_with_later_updates():
    # The compiled update changes the estimator's state arrays in place; every estimate must own its arrays.
    log = synth_walk(duration_s=0.8, vx=0.05)
    odo = LegOdometry()
    kept, copies = [], []
    for k in range(len(log['t'])):
        e = odo.update(JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3), np.zeros((6, 3)),
                                   log['effort'][k].reshape(6, 3)))
        if k in (300, 500):
            kept.append(e)
            copies.append({f: np.array(getattr(e, f)) for f in ('position', 'quaternion_xyzw', 'pose_covariance',
                                                                  'linear_velocity_body', 'twist_covariance')})
    assert np.linalg.norm(odo.p - copies[0]['position']) > 1e-3, 'the walk did not move the estimate'
    for e, c in zip(kept, copies):
        for f, v in c.items():
            assert np.array_equal(getattr(e, f), v, equal_nan=True), f'a kept estimate changed its {f}'
    R = odo.R.copy()
    odo.R = np.eye(3)
    assert np.array_equal(odo.R, np.eye(3)) and not np.array_equal(R, np.eye(3)), 'assigning the orientation failed'
