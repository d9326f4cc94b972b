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
import math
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


def _mid_eigenvalue(c00, c01, c02, c11, c12, c22):
    """Middle eigenvalue of a symmetric 3x3 matrix (closed form, Smith 1961), instead of numpy's eigvalsh."""
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    q = (c00 + c11 + c22) / 3.0
    if p1 == 0.0:
        return sorted((c00, c11, c22))[1]
    d0, d1, d2 = c00 - q, c11 - q, c22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1) / 6.0)
    if p == 0.0:
        return q
    # r = det((C - q I) / p) / 2
    r = (d0 * (d1 * d2 - c12 * c12) - c01 * (c01 * d2 - c12 * c02) + c02 * (c01 * c12 - d1 * c02)) / (2.0 * p ** 3)
    phi = math.acos(max(-1.0, min(1.0, r))) / 3.0
    e_max = q + 2.0 * p * math.cos(phi)
    e_min = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return 3.0 * q - e_max - e_min


def _fit_lists(p_prev, p_curr, w):
    """rigid_fit on lists of (x, y, z) rows and a list of weights -> (R (3, 3) ndarray, t (3,) tuple, rms,
    spread, n). Scalar sums; numpy only for the one 3x3 SVD (eq. 6.11)."""
    W = sx = sy = sz = cx = cy = cz = 0.0
    idx = []
    for i, wi in enumerate(w):
        if wi != 0.0:
            idx.append(i)
            a, b = p_prev[i], p_curr[i]
            W += wi
            sx += wi * a[0]
            sy += wi * a[1]
            sz += wi * a[2]
            cx += wi * b[0]
            cy += wi * b[1]
            cz += wi * b[2]
    sx, sy, sz, cx, cy, cz = sx / W, sy / W, sz / W, cx / W, cy / W, cz / W
    h00 = h01 = h02 = h10 = h11 = h12 = h20 = h21 = h22 = 0.0
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    A, B = [], []
    for i in idx:
        wi = w[i]
        a, b = p_prev[i], p_curr[i]
        ax, ay, az = a[0] - sx, a[1] - sy, a[2] - sz
        bx, by, bz = b[0] - cx, b[1] - cy, b[2] - cz
        A.append((ax, ay, az))
        B.append((bx, by, bz))
        wx, wy, wz = wi * ax, wi * ay, wi * az
        h00 += wx * bx; h01 += wx * by; h02 += wx * bz     # noqa: E702  H = sum w a b^T (eq. 6.5)
        h10 += wy * bx; h11 += wy * by; h12 += wy * bz     # noqa: E702
        h20 += wz * bx; h21 += wz * by; h22 += wz * bz     # noqa: E702
        c00 += wx * ax; c01 += wx * ay; c02 += wx * az     # noqa: E702  weighted scatter of the t-1 cloud
        c11 += wy * ay; c12 += wy * az; c22 += wz * az     # noqa: E702
    U, S, Vt = _svd(np.array(((h00, h01, h02), (h10, h11, h12), (h20, h21, h22))))
    R = (U @ Vt).T                       # = V U^T, eq. 6.11
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if det < 0.0:                        # reflection: flip the last column of V (sec. 6.2.1)
        Vt[2, :] = -Vt[2, :]
        R = (U @ Vt).T
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    t = (cx - (r00 * sx + r01 * sy + r02 * sz), cy - (r10 * sx + r11 * sy + r12 * sz),
         cz - (r20 * sx + r21 * sy + r22 * sz))           # eq. 6.2
    ss = 0.0
    for k, i in enumerate(idx):
        ax, ay, az = A[k]
        bx, by, bz = B[k]
        ex = bx - (r00 * ax + r01 * ay + r02 * az)
        ey = by - (r10 * ax + r11 * ay + r12 * az)
        ez = bz - (r20 * ax + r21 * ay + r22 * az)
        ss += w[i] * (ex * ex + ey * ey + ez * ez)
    rms = math.sqrt(max(ss, 0.0) / W)
    # Spread of the cloud perpendicular to its main axis: 0 for collinear feet.
    ev = _mid_eigenvalue(c00 / W, c01 / W, c02 / W, c11 / W, c12 / W, c22 / W)
    spread = math.sqrt(max(ev, 0.0))
    return R, t, rms, spread, len(idx)


def _numpy_svd_gufunc():
    """numpy's own LAPACK SVD gufunc (what np.linalg.svd calls, same results) without the ~4 us of argument
    checks per call; np.linalg.svd where that private entry point is missing (other numpy versions)."""
    try:
        from numpy.linalg import _umath_linalg
        gufunc = _umath_linalg.svd_f

        def svd(H):
            return gufunc(H, signature='d->ddd')
        H = np.array([[1.0, 2.0, 0.0], [0.5, -1.0, 3.0], [2.0, 0.0, 1.0]])
        if all(np.array_equal(a, b) for a, b in zip(svd(H), np.linalg.svd(H))):
            return svd
    except Exception:  # pragma: no cover - depends on the numpy version
        pass
    return np.linalg.svd  # pragma: no cover


_svd = _numpy_svd_gufunc()


def rigid_fit(p_prev: np.ndarray, p_curr: np.ndarray, w: np.ndarray) -> FitResult:
    """Weighted rigid fit p_curr ~ R p_prev + t (eq. 6.2-6.11). Needs sum(w > 0) >= 3 for a unique R."""
    R, t, rms, spread, n = _fit_lists(np.asarray(p_prev, float).tolist(), np.asarray(p_curr, float).tolist(),
                                      np.asarray(w, float).tolist())
    return FitResult(R, np.array(t), rms, spread, n)


def distance_change(p_prev: np.ndarray, p_curr: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per leg: sum over the other weighted legs of |d_ij(t) - d_ij(t-1)|; legs with w = 0 get -inf."""
    p_prev, p_curr = np.asarray(p_prev, float), np.asarray(p_curr, float)
    m = np.asarray(w) > 0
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

    def step(self, stamp_s: float, feet, contact, shift=None, load=None) -> Stage1Step:
        """feet (6, 3), contact (6,) bool; ``shift`` (6, 3), optional: added to the current feet for this step's
        fit only (foot rolling). Arrays or lists of rows (the estimator passes lists: no numpy per call).
        ``load`` (6,) optional, in (0, 1]: weight of each leg in contact at both steps instead of 1 (the
        weighted fit of eq. 6.1 with load-dependent weights, see ``LegOdometry``)."""
        feet = feet.tolist() if isinstance(feet, np.ndarray) else list(feet)
        contact = contact.tolist() if isinstance(contact, np.ndarray) else list(contact)
        prev_feet, prev_contact = self.prev_feet, self.prev_contact
        self.prev_feet, self.prev_contact = feet, contact
        if shift is not None:
            if isinstance(shift, np.ndarray):
                shift = shift.tolist()
            feet = [(f[0] + s[0], f[1] + s[1], f[2] + s[2]) for f, s in zip(feet, shift)]
        if prev_feet is None:
            return Stage1Step(np.eye(3), np.zeros(3), STATUS_INIT, 0.0, 0, np.zeros(len(feet)))
        if load is None:
            w = [1.0 if (c and pc) else 0.0 for c, pc in zip(contact, prev_contact)]   # contact at both steps
        else:
            w = [lw if (c and pc) else 0.0 for c, pc, lw in zip(contact, prev_contact, load)]
        n_w = sum(1 for x in w if x > 0.0)
        if n_w < self.min_contacts:
            return self._neglect(stamp_s, STATUS_INSUFFICIENT, w, 0.0, n=n_w)
        R, t, rms, spread, n = _fit_lists(prev_feet, feet, w)
        if not self._usable_n(n, spread):
            return self._neglect(stamp_s, STATUS_INSUFFICIENT, w, rms, n=n)
        if rms <= self.slip_threshold_m:
            return Stage1Step(R, np.array(t), STATUS_OK, rms, n, np.array(w))
        dropped = None
        if n > 3:
            # The leg whose distances to the other stance legs changed most is the slipping one.
            dropped = int(np.argmax(distance_change(prev_feet, feet, w)))
            w2 = list(w)
            w2[dropped] = 0.0
            fit2 = _fit_lists(prev_feet, feet, w2)
            if self._usable_n(fit2[4], fit2[3]):
                (R, t, rms, spread, n), w = fit2, w2
                if rms <= self.slip_threshold_m:
                    return Stage1Step(R, np.array(t), STATUS_DROPPED, rms, n, np.array(w), dropped)
            else:
                dropped = None
        if rms <= self.discard_threshold_m:
            return Stage1Step(R, np.array(t), STATUS_ACCEPTED_SLIP, rms, n, np.array(w), dropped)
        return self._neglect(stamp_s, STATUS_DISCARDED, w, rms, dropped, n=n)

    def _usable_n(self, n: int, spread_m: float) -> bool:
        return n >= self.min_contacts and spread_m >= self.min_spread_m / 2.0

    def _neglect(self, stamp_s, status, w, rms, dropped=None, n=None) -> Stage1Step:
        self._discards.append(stamp_s)
        self.discarded_total += 1
        w = np.asarray(w, float)
        return Stage1Step(np.eye(3), np.zeros(3), status, rms, int(np.count_nonzero(w)) if n is None else n, w,
                          dropped)
