"""Stage 3: error-state Kalman filter in feedback form fusing stage-1 and stage-2 pitch/roll (sec. 6.2.3).

State: the 2 tilt errors [d_beta, d_gamma]. A = H = I; feedback form: the corrected error is applied to the
orientation at once, so the predicted error is always 0 (eq. 6.16) and only P is propagated (eq. 6.17).
Rotations use the xyz convention of eq. 6.21: R = Rz(alpha) Ry(beta) Rx(gamma).

Small math-based rotation helpers live here too: the estimator runs at 1 kHz in Python, where scipy's Rotation
objects cost more than the whole filter step.
"""
import math

import numpy as np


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


def euler_zyx(R):
    """R = Rz(yaw) Ry(pitch) Rx(roll) -> (yaw, pitch, roll) [rad]. R: (3, 3) array or 3 rows (lists)."""
    (r00, _, _), (r10, _, _), (r20, r21, r22) = R.tolist() if isinstance(R, np.ndarray) else R
    pitch = math.asin(max(-1.0, min(1.0, -float(r20))))
    roll = math.atan2(float(r21), float(r22))
    yaw = math.atan2(float(r10), float(r00))
    return yaw, pitch, roll


def split_yaw_tilt(R):
    """R -> (R_alpha, R_beta_gamma) with R = R_alpha R_beta_gamma."""
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    Ra = rot_z(yaw)
    return Ra, Ra.T @ R


def matrix_to_quat_xyzw(R):
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method). R: array or 3 rows."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R if isinstance(R, list) else np.asarray(R, float).tolist()
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    x, y, z, w = q
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return np.array((x / n, y / n, z / n, w / n))


def rotvec(R):
    """Rotation vector (axis * angle) of R, for the small per-step increments (twist)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.asarray(R, float).tolist()
    c = max(-1.0, min(1.0, (m00 + m11 + m22 - 1.0) / 2.0))
    ang = math.acos(c)
    v = ((m21 - m12) / 2.0, (m02 - m20) / 2.0, (m10 - m01) / 2.0)
    k = 1.0 if ang < 1e-9 else ang / math.sin(ang)
    return np.array((v[0] * k, v[1] * k, v[2] * k))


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
        self.Qm = np.diag(np.asarray(s['qm_rad2'], float))
        self._Qm = self.Qm.tolist()
        self.P0 = np.diag(np.asarray(s['p0_rad2'], float))

    def reset(self):
        self.P = self.P0.copy()

    def predict(self):
        # eq. 6.16/6.17 with A = I: the fed-back error estimate is 0, only P grows.
        self.P = self.P + self.Qp

    def correct(self, R_pred: np.ndarray, beta_meas: float, gamma_meas: float):
        """R_pred = wbR^-_t (eq. 6.22) -> (corrected wbR_t, innovation dz (2,), correction dx (2,))."""
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = R_pred.tolist()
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
        (P00, P01), (P10, P11) = self.P.tolist()
        (Q00, Q01), (Q10, Q11) = self._Qm
        S00, S01, S10, S11 = P00 + Q00, P01 + Q01, P10 + Q10, P11 + Q11   # H = I
        det = S00 * S11 - S01 * S10
        i00, i01, i10, i11 = S11 / det, -S01 / det, -S10 / det, S00 / det
        K00, K01 = P00 * i00 + P01 * i10, P00 * i01 + P01 * i11         # eq. 6.18
        K10, K11 = P10 * i00 + P11 * i10, P10 * i01 + P11 * i11
        dx0, dx1 = K00 * d_beta + K01 * d_gamma, K10 * d_beta + K11 * d_gamma   # eq. 6.19
        self.P = np.array((((1.0 - K00) * P00 - K01 * P10, (1.0 - K00) * P01 - K01 * P11),
                           (-K10 * P00 + (1.0 - K11) * P10, -K10 * P01 + (1.0 - K11) * P11)))   # eq. 6.20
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
        G = np.array(((e00 * ca - e01 * sa, e00 * sa + e01 * ca, e02),
                      (e10 * ca - e11 * sa, e10 * sa + e11 * ca, e12),
                      (d20 * ca - d21 * sa, d20 * sa + d21 * ca, d22)))
        R_corr = G @ R_pred
        return R_corr, np.array((d_beta, d_gamma)), np.array((dx0, dx1))
