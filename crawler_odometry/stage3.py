"""Stage 3: error-state Kalman filter in feedback form fusing stage-1 and stage-2 pitch/roll (sec. 6.2.3).

State: the 2 tilt errors [d_beta, d_gamma]. A = H = I; feedback form: the corrected error is applied to the
orientation at once, so the predicted error is always 0 (eq. 6.16) and only P is propagated (eq. 6.17).
Rotations use the xyz convention of eq. 6.21: R = Rz(alpha) Ry(beta) Rx(gamma).

Small math-based rotation helpers live here too: the estimator runs at 1 kHz, where scipy's Rotation objects cost
more than the whole filter step. The filter correction, the pose composition with its uncertainty
(``fuse_increment``) and the output arrays of an estimate (``estimate_fill``) are numba kernels (scalar code,
``NUMBA_DISABLE_JIT=1`` runs them as Python).
"""
import math

import numpy as np

from crawler_description.jit import njit


def rot_x(g):
    c, s = math.cos(g), math.sin(g)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(b):
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_tilt(beta, gamma):
    """R_beta_gamma = Ry(beta) Rx(gamma) (eq. 6.21, right factor)."""
    return rot_y(beta) @ rot_x(gamma)


@njit
def _euler_of(R):
    """R (3, 3) = Rz(yaw) Ry(pitch) Rx(roll) -> (yaw, pitch, roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    return math.atan2(R[1, 0], R[0, 0]), pitch, math.atan2(R[2, 1], R[2, 2])


def euler_zyx(R):
    """R = Rz(yaw) Ry(pitch) Rx(roll) -> (yaw, pitch, roll) [rad]. R: (3, 3) array or 3 rows (lists)."""
    return tuple(float(v) for v in _euler_of(np.asarray(R, float)))


def split_yaw_tilt(R):
    """R -> (R_alpha, R_beta_gamma) with R = R_alpha R_beta_gamma."""
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    Ra = rot_z(yaw)
    return Ra, Ra.T @ R


@njit
def _quat_into(R, out):
    """Rotation matrix R (3, 3) -> unit quaternion (x, y, z, w), w >= 0, into out (4,) (Shepperd's method)."""
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        x, y, z, w = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        x, y, z, w = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        x, y, z, w = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    out[0], out[1], out[2], out[3] = x / n, y / n, z / n, w / n


def matrix_to_quat_xyzw(R):
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method). R: array or 3 rows."""
    out = np.empty(4)
    _quat_into(np.ascontiguousarray(R, float), out)
    return out


@njit
def _rotvec_of(R):
    """Rotation vector (axis * angle) of R (3, 3) -> (x, y, z)."""
    c = max(-1.0, min(1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    ang = math.acos(c)
    k = 1.0 if ang < 1e-9 else ang / math.sin(ang)
    return (R[2, 1] - R[1, 2]) / 2.0 * k, (R[0, 2] - R[2, 0]) / 2.0 * k, (R[1, 0] - R[0, 1]) / 2.0 * k


def rotvec(R):
    """Rotation vector (axis * angle) of R, for the small per-step increments (twist)."""
    return np.array(_rotvec_of(np.ascontiguousarray(R, float)))


def orthonormalize(R):
    U, _, Vt = np.linalg.svd(R)
    Rn = U @ Vt
    if np.linalg.det(Rn) < 0:
        U[:, 2] = -U[:, 2]
        Rn = U @ Vt
    return Rn


class TiltESKF:
    """2-state error-state KF (pitch, roll) in feedback configuration, eq. 6.16-6.26."""

    def __init__(self, cfg: dict):
        self.configure(cfg)
        self.P = self.P0.copy()

    def configure(self, cfg: dict):
        s = cfg['stage3']
        self.Qp = np.diag(np.asarray(s['qp_rad2'], float))
        self.Qp_neglected = np.diag(np.asarray(s.get('qp_neglected_rad2', (0.0, 0.0)), float))
        self.Qm = np.diag(np.asarray(s['qm_rad2'], float))
        self.Qm_floor = np.asarray(s.get('qm_floor_rad2', s['qm_rad2']), float)
        self.qm_force_ratio_width = float(s.get('qm_force_ratio_width', 0.0))
        self.P0 = np.diag(np.asarray(s['p0_rad2'], float))

    def reset(self):
        self.P = self.P0.copy()

    def predict(self):
        # eq. 6.16/6.17 with A = I: the fed-back error estimate is 0, only P grows.
        self.P = self.P + self.Qp

    def correct(self, R_pred: np.ndarray, beta_meas: float, gamma_meas: float, force_ratio: float = 1.0):
        """R_pred = wbR^-_t (eq. 6.22) -> (corrected wbR_t, innovation dz (2,), correction dx (2,)).
        ``force_ratio``: |sum f| / (m g) of the measurement (``measurement_noise``)."""
        R_corr, dz, dx = np.empty((3, 3)), np.empty(2), np.empty(2)
        Qm = measurement_noise(self.Qm, self.Qm_floor, self.qm_force_ratio_width, float(force_ratio))
        tilt_correct(np.ascontiguousarray(R_pred, float), float(beta_meas), float(gamma_meas), self.P, Qm,
                     R_corr, dz, dx)
        return R_corr, dz, dx


@njit
def measurement_noise(Qm, floor, width, force_ratio):
    """The measurement noise (2, 2) of a stage-2 tilt whose total support force is ``force_ratio`` times the
    weight: the diagonal min(Qm, floor (1 + ((force_ratio - 1) / width)^2)), Qm itself for ``width`` 0. The tilt
    error of stage 2 grows with that deviation (the body's vertical acceleration, impacts, legs loading below the
    force model): within 2 % of the weight 0.8-2.0 deg rms, beyond 5 % 3-5 deg (emulator, flat 60 mm/s)."""
    out = Qm.copy()
    if width > 0.0:
        x = (force_ratio - 1.0) / width
        for a in range(2):
            out[a, a] = min(Qm[a, a], floor[a] * (1.0 + x * x))
    return out


@njit
def tilt_correct(R_pred, beta_meas, gamma_meas, P, Qm, R_corr, dz, dx):
    """The correction of the filter (eq. 6.18-6.26): P (2, 2) updated in place, the corrected orientation into
    R_corr (3, 3) (may be R_pred itself), the innovation into dz (2,) and the applied correction into dx (2,)."""
    p00, p10 = R_pred[0, 0], R_pred[1, 0]
    p20, p21, p22 = R_pred[2, 0], R_pred[2, 1], R_pred[2, 2]
    # R_pred = R_alpha R_beta_gamma (split_yaw_tilt); the last row of R_beta_gamma = that of R_pred.
    yaw = math.atan2(p10, p00)
    ca, sa = math.cos(yaw), math.sin(yaw)
    cb, sb = math.cos(beta_meas), math.sin(beta_meas)
    cg, sg = math.cos(gamma_meas), math.sin(gamma_meas)
    # Last row of R_delta = R_beta_gamma rot_tilt(beta_meas, gamma_meas)^T (eq. 6.23), rot_tilt = Ry Rx.
    r20 = p20 * cb + p21 * (sb * sg) + p22 * (sb * cg)
    r21 = p21 * cg - p22 * sg
    r22 = p20 * -sb + p21 * (cb * sg) + p22 * (cb * cg)
    d_beta = math.asin(max(-1.0, min(1.0, -r20)))                 # eq. 6.24
    # eq. 6.25 as printed reads atan2(r21, r11), which is the z component of R_delta; the roll error of an
    # Ry Rx factorisation (eq. 6.21) is atan2(r32, r33), used here.
    d_gamma = math.atan2(r21, r22)
    P00, P01, P10, P11 = P[0, 0], P[0, 1], P[1, 0], P[1, 1]
    S00, S01, S10, S11 = P00 + Qm[0, 0], P01 + Qm[0, 1], P10 + Qm[1, 0], P11 + Qm[1, 1]   # H = I
    det = S00 * S11 - S01 * S10
    i00, i01, i10, i11 = S11 / det, -S01 / det, -S10 / det, S00 / det
    K00, K01 = P00 * i00 + P01 * i10, P00 * i01 + P01 * i11         # eq. 6.18
    K10, K11 = P10 * i00 + P11 * i10, P10 * i01 + P11 * i11
    dx0, dx1 = K00 * d_beta + K01 * d_gamma, K10 * d_beta + K11 * d_gamma   # eq. 6.19
    P[0, 0], P[0, 1] = (1.0 - K00) * P00 - K01 * P10, (1.0 - K00) * P01 - K01 * P11   # eq. 6.20
    P[1, 0], P[1, 1] = -K10 * P00 + (1.0 - K11) * P10, -K10 * P01 + (1.0 - K11) * P11
    # eq. 6.26: R = R_alpha rot_tilt(dx)^T R_beta_gamma with R_beta_gamma = R_alpha^T R_pred, i.e.
    # G R_pred with G = R_alpha rot_tilt(dx)^T R_alpha^T, written out (R_alpha = Rz(yaw)).
    cb, sb, cg, sg = math.cos(dx0), math.sin(dx0), math.cos(dx1), math.sin(dx1)
    # D^T = rot_tilt(dx)^T rows: (cb, 0, -sb), (sb sg, cg, cb sg), (sb cg, -sg, cb cg)
    d00, d01, d02 = cb, 0.0, -sb
    d10, d11, d12 = sb * sg, cg, cb * sg
    d20, d21, d22 = sb * cg, -sg, cb * cg
    # E = R_alpha D^T
    e00, e01, e02 = ca * d00 - sa * d10, ca * d01 - sa * d11, ca * d02 - sa * d12
    e10, e11, e12 = sa * d00 + ca * d10, sa * d01 + ca * d11, sa * d02 + ca * d12
    # G = E R_alpha^T (R_alpha^T rows: (ca, sa, 0), (-sa, ca, 0), (0, 0, 1))
    g00, g01, g02 = e00 * ca - e01 * sa, e00 * sa + e01 * ca, e02
    g10, g11, g12 = e10 * ca - e11 * sa, e10 * sa + e11 * ca, e12
    g20, g21, g22 = d20 * ca - d21 * sa, d20 * sa + d21 * ca, d22
    for b in range(3):
        c0, c1, c2 = R_pred[0, b], R_pred[1, b], R_pred[2, b]
        R_corr[0, b] = g00 * c0 + g01 * c1 + g02 * c2
        R_corr[1, b] = g10 * c0 + g11 * c1 + g12 * c2
        R_corr[2, b] = g20 * c0 + g21 * c1 + g22 * c2
    dz[0], dz[1] = d_beta, d_gamma
    dx[0], dx[1] = dx0, dx1


@njit
def _compose_transposed(A, B, out):
    """out = A @ B^T for (3, 3) arrays (out may not alias A or B)."""
    for a in range(3):
        for b in range(3):
            out[a, b] = A[a, 0] * B[b, 0] + A[a, 1] * B[b, 1] + A[a, 2] * B[b, 2]


# The estimator's pose state as one float vector (one argument for the compiled update):
# (name, start, shape); ``yaw_var`` is a scalar.
STATE_LAYOUT = (('R', 0, (3, 3)), ('R1', 9, (3, 3)), ('p', 18, (3,)), ('p1', 21, (3,)), ('pos_cov', 24, (3, 3)),
                ('pos_cov1', 33, (3, 3)), ('tilt_var1', 42, (2,)), ('v_body', 44, (3,)), ('w_body', 47, (3,)),
                ('twist_var', 50, (6,)), ('yaw_var', 56, ()))
STATE_SIZE = 57


def fusion_coeffs(filter_, translation_noise_per_m, min_translation_std_m, yaw_noise_rad_per_rad,
                  twist_time_constant_s):
    """The constants of ``fuse_increment`` as one array: the four uncertainty parameters, Qp, Qm and the extra
    process noise of a neglected increment (row-major), the measurement-noise floor (2,) and force-ratio width
    (``measurement_noise``)."""
    return np.concatenate([[translation_noise_per_m, min_translation_std_m, yaw_noise_rad_per_rad,
                            twist_time_constant_s], np.ravel(filter_.Qp), np.ravel(filter_.Qm),
                           np.ravel(filter_.Qp_neglected), filter_.Qm_floor,
                           [filter_.qm_force_ratio_width]]).astype(float)


@njit
def fuse_increment(state, P, coeffs, R_f, t_f, has_meas, initialised, beta_meas, gamma_meas, applied, n_used,
                   rms_m, dt, out, tilt_unseen, force_ratio):
    """One update of the poses and their uncertainty (``state``, ``STATE_LAYOUT``, and the filter's P, in place)
    from the stage-1 increment (R_f, t_f) and, when ``has_meas`` and ``initialised``, the stage-2 tilt
    (eq. 6.22-6.27), its measurement noise from the ``force_ratio`` |sum f| / (m g) (``measurement_noise``); then
    the arrays of the estimate into ``out`` (``estimate_fill``).

    Stage 1 alone: R1 <- R1 R_f^T, p1 <- p1 - R1 t_f. Fused: R <- correct(R R_f^T) (``tilt_correct``) or the
    prediction, P <- P + Qp first (eq. 6.16/6.17; + Qp_neglected when ``tilt_unseen``: the increment was not
    applied and the body may have tilted without stage 1 seeing it),
    p <- p - R t_f. When the increment was ``applied`` (fit
    accepted) the covariances and the low-passed twist follow, with ``coeffs`` (``fusion_coeffs``) and ``dt`` <= 0
    for no twist update:

    - per-increment translation variance from the fit residual (shared by n feet) plus a path-proportional
      term; the yaw variance grows with the rotation and the residual over the cloud's lever arm (0.1 m); yaw
      uncertainty swings the increment sideways (J = d(Rz(dpsi) d)/d(dpsi) = (-d_y, d_x, 0)); stage 1 has no
      absolute tilt, so its pitch/roll variance grows like the yaw variance;
    - twist: first-order low-pass of the increment over dt; its variance is that of a low-pass of white noise,
      a / (2 - a) of the input variance.
    """
    R, R1 = state[0:9].reshape((3, 3)), state[9:18].reshape((3, 3))
    p, p1 = state[18:21], state[21:24]
    pos_cov, pos_cov1 = state[24:33].reshape((3, 3)), state[33:42].reshape((3, 3))
    tilt_var1, v_body, w_body, twist_var = state[42:44], state[44:47], state[47:50], state[50:56]
    R_odo = R_f.T                        # body rotation during the step (feet moved by R_f)
    tmp = np.empty((3, 3))
    _compose_transposed(R1, R_f, tmp)
    R1[:, :] = tmp
    tx, ty, tz = t_f[0], t_f[1], t_f[2]
    for a in range(3):
        p1[a] = p1[a] - (R1[a, 0] * tx + R1[a, 1] * ty + R1[a, 2] * tz)
    _compose_transposed(R, R_f, tmp)      # R_pred
    for a in range(2):
        for b in range(2):
            P[a, b] = P[a, b] + coeffs[4 + 2 * a + b]
            if tilt_unseen:
                # the body's rotation during a neglected increment is unknown: the tilt may have changed more
                P[a, b] = P[a, b] + coeffs[12 + 2 * a + b]
    if has_meas and initialised:
        dz, dx = np.empty(2), np.empty(2)
        Qm = measurement_noise(coeffs[8:12].reshape((2, 2)), coeffs[16:18], coeffs[18], force_ratio)
        tilt_correct(tmp, beta_meas, gamma_meas, P, Qm, R, dz, dx)
    else:
        R[:, :] = tmp
    dx_w = -(R[0, 0] * tx + R[0, 1] * ty + R[0, 2] * tz)
    dy_w = -(R[1, 0] * tx + R[1, 1] * ty + R[1, 2] * tz)
    dz_w = -(R[2, 0] * tx + R[2, 1] * ty + R[2, 2] * tz)
    p[0], p[1], p[2] = p[0] + dx_w, p[1] + dy_w, p[2] + dz_w
    if applied:
        wx, wy, wz = _rotvec_of(R_odo)
        k_trans, min_std, k_yaw, twist_tau = coeffs[0], coeffs[1], coeffs[2], coeffs[3]
        step = math.sqrt(dx_w * dx_w + dy_w * dy_w + dz_w * dz_w)
        n = max(n_used, 1)
        var_t = rms_m ** 2 / n + min_std ** 2 + (k_trans * step) ** 2
        var_yaw = (k_yaw * abs(wz)) ** 2 + (rms_m ** 2 / n) / 0.1 ** 2
        jx, jy, yv = -dy_w, dx_w, state[56]
        sxy = yv * (jx * jy)
        for C in (pos_cov, pos_cov1):
            C[0, 0] += var_t + yv * (jx * jx)
            C[0, 1] += sxy
            C[1, 0] += sxy
            C[1, 1] += var_t + yv * (jy * jy)
            C[2, 2] += var_t
        state[56] = yv + var_yaw
        tilt_var1[0] += var_yaw
        tilt_var1[1] += var_yaw
        if dt > 0.0:
            a = dt / (twist_tau + dt) if twist_tau > 0 else 1.0
            v_body[0] = v_body[0] + a * (-tx / dt - v_body[0])
            v_body[1] = v_body[1] + a * (-ty / dt - v_body[1])
            v_body[2] = v_body[2] + a * (-tz / dt - v_body[2])
            w_body[0] = w_body[0] + a * (wx / dt - w_body[0])
            w_body[1] = w_body[1] + a * (wy / dt - w_body[1])
            w_body[2] = w_body[2] + a * (wz / dt - w_body[2])
            var_v = (rms_m ** 2 / n + min_std ** 2) / dt ** 2
            var_w = var_v / 0.1 ** 2
            for k in range(6):
                raw = var_v if k < 3 else var_w
                twist_var[k] = twist_var[k] + a * (raw * a / (2.0 - a) - twist_var[k]) if a < 1.0 else raw
    estimate_fill(state, P, has_meas, beta_meas, gamma_meas, out)


# The output buffer of ``estimate_fill`` (fields of OdometryEstimate): position 0:3,
# quaternion_xyzw 3:7, rpy 7:10, stage1_position 10:13, stage1_quaternion_xyzw 13:17, stage1_rpy 17:20,
# linear_velocity_body 20:23, angular_velocity_body 23:26, tilt_measured 26:28, then from ESTIMATE_MATRICES on the
# 6x6 pose_covariance, stage1_pose_covariance and twist_covariance (row-major).
ESTIMATE_MATRICES = 28
ESTIMATE_SIZE = ESTIMATE_MATRICES + 3 * 36


@njit
def estimate_fill(state, P, has_meas, beta_meas, gamma_meas, out):
    """The arrays of one ``OdometryEstimate`` into the flat buffer out (ESTIMATE_SIZE,) (layout above):
    positions, quaternions and roll/pitch/yaw of R and R1, velocities, the measured tilt (NaN without one), and
    the 6x6 covariances in ROS order (x y z, rot x y z; the filter's P is (pitch, roll))."""
    R, R1 = state[0:9].reshape((3, 3)), state[9:18].reshape((3, 3))
    out[:] = 0.0
    for a in range(3):
        out[a], out[10 + a], out[20 + a], out[23 + a] = state[18 + a], state[21 + a], state[44 + a], state[47 + a]
    _quat_into(R, out[3:7])
    yaw, pitch, roll = _euler_of(R)
    out[7], out[8], out[9] = roll, pitch, yaw
    _quat_into(R1, out[13:17])
    yaw, pitch, roll = _euler_of(R1)
    out[17], out[18], out[19] = roll, pitch, yaw
    out[26], out[27] = (beta_meas, gamma_meas) if has_meas else (np.nan, np.nan)
    m = ESTIMATE_MATRICES
    pose, cov1, twist = out[m:m + 36], out[m + 36:m + 72], out[m + 72:m + 108]
    for a in range(3):
        for b in range(3):
            pose[6 * a + b] = state[24 + 3 * a + b]
            cov1[6 * a + b] = state[33 + 3 * a + b]
    yaw_var = state[56]
    pose[21], pose[28], pose[35] = P[1, 1], P[0, 0], yaw_var
    pose[22] = pose[27] = P[0, 1]
    cov1[21], cov1[28], cov1[35] = state[43], state[42], yaw_var
    for k in range(6):
        twist[7 * k] = state[50 + k]
