"""Stage 1: joint-angles-based pose increment from the stance-foot point clouds at t-1 and t (thesis sec. 6.2.1).

The weighted least-squares rigid fit (eq. 6.1-6.11, Haralick et al. 1989) is solved with numpy's SVD; a negative
determinant is fixed by flipping the last column of V. Slip handling follows sec. 6.2.1 exactly: if the rms fit
residual exceeds a first threshold and more than three legs are in contact, the leg with the largest change of its
distances to all other stance legs is dropped (weight 0) and the fit repeated; if that does not suffice, or only
three legs are in contact, the residual is compared to a second threshold and the increment is accepted or
discarded. Many discards within a time window invalidate the odometry.

Convention: the fit maps the feet at t-1 onto the feet at t, p_t = R_f p_{t-1} + t_f (both in base_link).
Feet fixed in the world mean the body moved by the inverse: R_odo = R_f^T, and the body origin moved by
-R_t t_f expressed in the odom frame (eq. 6.22/6.27 with the body-motion sign).
"""
from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np

STATUS_OK = 'ok'
STATUS_DROPPED = 'dropped_leg'        # accepted after removing the slipping leg
STATUS_ACCEPTED_SLIP = 'accepted'     # residual between the two thresholds: accepted as is
STATUS_DISCARDED = 'discarded'        # residual above the second threshold: increment neglected
STATUS_INSUFFICIENT = 'insufficient'  # < 3 non-collinear feet in contact at both steps
STATUS_INIT = 'init'


@dataclass
class FitResult:
    R: np.ndarray          # (3, 3) rotation mapping the feet at t-1 onto the feet at t
    t: np.ndarray          # (3,)
    rms_m: float           # sqrt(sum w |residual|^2 / sum w)
    spread_m: float        # second singular value of the (weighted) centred cloud / sqrt(n): collinearity
    n: int


def rigid_fit(p_prev: np.ndarray, p_curr: np.ndarray, w: np.ndarray) -> FitResult:
    """Weighted rigid fit p_curr ~ R p_prev + t (eq. 6.2-6.11). Needs sum(w > 0) >= 3 for a unique R."""
    w = np.asarray(w, float)
    W = w.sum()
    c_prev = w @ p_prev / W
    c_curr = w @ p_curr / W
    a = p_prev - c_prev
    b = p_curr - c_curr
    H = (a * w[:, None]).T @ b          # = B^T of eq. 6.5: sum w (p_prev - c)(p_curr - c)^T
    U, S, Vt = np.linalg.svd(H)
    V = Vt.T
    R = V @ U.T                          # eq. 6.11
    if np.linalg.det(R) < 0.0:           # reflection: flip the last column of V (sec. 6.2.1)
        V[:, 2] = -V[:, 2]
        R = V @ U.T
    t = c_curr - R @ c_prev              # eq. 6.2
    res = b - a @ R.T
    rms = float(np.sqrt(max(float(w @ np.einsum('ij,ij->i', res, res)), 0.0) / W))
    # Spread of the cloud perpendicular to its main axis: 0 for collinear feet.
    ev = np.linalg.eigvalsh((a * w[:, None]).T @ a / W)
    spread = float(np.sqrt(max(ev[1], 0.0)))
    return FitResult(R, t, rms, spread, int(np.count_nonzero(w)))


def distance_change(p_prev: np.ndarray, p_curr: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per leg: sum over the other weighted legs of |d_ij(t) - d_ij(t-1)|; legs with w = 0 get -inf."""
    m = w > 0
    d_prev = np.linalg.norm(p_prev[:, None, :] - p_prev[None, :, :], axis=-1)
    d_curr = np.linalg.norm(p_curr[:, None, :] - p_curr[None, :, :], axis=-1)
    change = np.abs(d_curr - d_prev) * (m[:, None] & m[None, :])
    out = change.sum(axis=1)
    out[~m] = -np.inf
    return out


@dataclass
class Stage1Step:
    R_f: np.ndarray
    t_f: np.ndarray
    status: str
    rms_m: float
    n_used: int
    weights: np.ndarray
    dropped_leg: Optional[int] = None

    @property
    def applied(self) -> bool:
        return self.status in (STATUS_OK, STATUS_DROPPED, STATUS_ACCEPTED_SLIP)


class Stage1:
    """Point-cloud matching of consecutive stance-foot configurations with slip handling."""

    def __init__(self, cfg: dict):
        self.configure(cfg)
        self.prev_feet = None
        self.prev_contact = None
        self._discards = deque()
        self.discarded_total = 0

    def configure(self, cfg: dict):
        s = cfg['stage1']
        self.min_contacts = int(s['min_contacts'])
        self.min_spread_m = float(s['min_spread_m'])
        self.slip_threshold_m = float(s['slip_threshold_m'])
        self.discard_threshold_m = float(s['discard_threshold_m'])
        self.invalid_window_s = float(s['invalid_window_s'])
        self.invalid_after_discards = int(s['invalid_after_discards'])

    def reset(self):
        self.prev_feet = None
        self.prev_contact = None
        self._discards.clear()

    def discards_in_window(self, stamp_s: float) -> int:
        while self._discards and self._discards[0] < stamp_s - self.invalid_window_s:
            self._discards.popleft()
        return len(self._discards)

    def invalid(self, stamp_s: float) -> bool:
        return self.discards_in_window(stamp_s) > self.invalid_after_discards

    def _usable(self, fit: FitResult) -> bool:
        return fit.n >= self.min_contacts and fit.spread_m >= self.min_spread_m / 2.0

    def step(self, stamp_s: float, feet: np.ndarray, contact: np.ndarray, shift: np.ndarray = None) -> Stage1Step:
        """``shift`` (6, 3), optional: added to the current feet for this step's fit only (foot rolling)."""
        prev_feet, prev_contact = self.prev_feet, self.prev_contact
        self.prev_feet, self.prev_contact = feet.copy(), contact.copy()
        if shift is not None:
            feet = feet + shift
        eye, zero = np.eye(3), np.zeros(3)
        if prev_feet is None:
            return Stage1Step(eye, zero, STATUS_INIT, 0.0, 0, np.zeros(len(feet)))
        w = (contact & prev_contact).astype(float)   # valid contact at both time steps
        if np.count_nonzero(w) < self.min_contacts:
            return self._neglect(stamp_s, STATUS_INSUFFICIENT, w, 0.0)
        fit = rigid_fit(prev_feet, feet, w)
        if not self._usable(fit):
            return self._neglect(stamp_s, STATUS_INSUFFICIENT, w, fit.rms_m)
        if fit.rms_m <= self.slip_threshold_m:
            return Stage1Step(fit.R, fit.t, STATUS_OK, fit.rms_m, fit.n, w)
        dropped = None
        if fit.n > 3:
            # The leg whose distances to the other stance legs changed most is the slipping one.
            dropped = int(np.argmax(distance_change(prev_feet, feet, w)))
            w2 = w.copy()
            w2[dropped] = 0.0
            fit2 = rigid_fit(prev_feet, feet, w2)
            if self._usable(fit2):
                fit, w = fit2, w2
                if fit.rms_m <= self.slip_threshold_m:
                    return Stage1Step(fit.R, fit.t, STATUS_DROPPED, fit.rms_m, fit.n, w, dropped)
            else:
                dropped = None
        if fit.rms_m <= self.discard_threshold_m:
            return Stage1Step(fit.R, fit.t, STATUS_ACCEPTED_SLIP, fit.rms_m, fit.n, w, dropped)
        return self._neglect(stamp_s, STATUS_DISCARDED, w, fit.rms_m, dropped)

    def _neglect(self, stamp_s, status, w, rms, dropped=None) -> Stage1Step:
        self._discards.append(stamp_s)
        self.discarded_total += 1
        return Stage1Step(np.eye(3), np.zeros(3), status, rms, int(np.count_nonzero(w)), w, dropped)
