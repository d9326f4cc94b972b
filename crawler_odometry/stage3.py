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
    """R = Rz(yaw) Ry(pitch) Rx(roll) -> (yaw, pitch, roll) [rad]."""
    pitch = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return yaw, pitch, roll


def split_yaw_tilt(R):
    """R -> (R_alpha, R_beta_gamma) with R = R_alpha R_beta_gamma."""
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    Ra = rot_z(yaw)
    return Ra, Ra.T @ R


def matrix_to_quat_xyzw(R):
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method)."""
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


def rotvec(R):
    """Rotation vector (axis * angle) of R, for the small per-step increments (twist)."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    ang = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if ang < 1e-9:
        return v
    return v * (ang / math.sin(ang))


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
        self.P0 = np.diag(np.asarray(s['p0_rad2'], float))

    def reset(self):
        self.P = self.P0.copy()

    def predict(self):
        # eq. 6.16/6.17 with A = I: the fed-back error estimate is 0, only P grows.
        self.P = self.P + self.Qp

    def correct(self, R_pred: np.ndarray, beta_meas: float, gamma_meas: float):
        """R_pred = wbR^-_t (eq. 6.22) -> (corrected wbR_t, innovation dz (2,), correction dx (2,))."""
        R_a, R_bg = split_yaw_tilt(R_pred)
        R_delta = R_bg @ rot_tilt(beta_meas, gamma_meas).T           # eq. 6.23
        d_beta = math.asin(max(-1.0, min(1.0, -float(R_delta[2, 0]))))  # eq. 6.24
        # eq. 6.25 as printed reads atan2(r21, r11), which is the z component of R_delta; the roll error of an
        # Ry Rx factorisation (eq. 6.21) is atan2(r32, r33), used here.
        d_gamma = math.atan2(float(R_delta[2, 1]), float(R_delta[2, 2]))
        dz = np.array([d_beta, d_gamma])
        S = self.P + self.Qm                                          # H = I
        K = self.P @ np.linalg.inv(S)                                 # eq. 6.18
        dx = K @ dz                                                   # eq. 6.19
        self.P = (np.eye(2) - K) @ self.P                             # eq. 6.20
        R_delta_cor = rot_tilt(dx[0], dx[1])
        R_corr = R_a @ R_delta_cor.T @ R_bg                           # eq. 6.26
        return R_corr, dz, dx
