"""Stage 1: joint-angles-based pose increment from the stance-foot point clouds at t-1 and t (thesis sec. 6.2.1).

The weighted least-squares rigid fit (eq. 6.1-6.11, Haralick et al. 1989) gives R = V U^T from the SVD of the
3x3 cross-covariance, a negative determinant fixed by flipping the last column of V; the compiled kernel
(``rigid_fit_into``, numba) computes that same optimal rotation as Horn's unit quaternion in scalar code. Slip handling follows sec. 6.2.1 exactly: if the rms fit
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

from crawler_description.jit import njit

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


@njit
def _mid_eigenvalue(c00, c01, c02, c11, c12, c22):
    """Middle eigenvalue of a symmetric 3x3 matrix (closed form, Smith 1961)."""
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    q = (c00 + c11 + c22) / 3.0
    if p1 == 0.0:
        lo, hi = min(c00, c11), max(c00, c11)
        return lo if c22 < lo else (hi if c22 > hi else c22)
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


@njit
def _best_rotation(H, R):
    """The rotation R maximising trace(R H^T)... i.e. sum w b . (R a) for H = sum w a b^T -> R (3, 3).

    This is the solution of eq. 6.11 (R = V U^T from the SVD H = U S V^T, the last column of V flipped when that
    would be a reflection, sec. 6.2.1) computed as Horn's unit quaternion (1987): the eigenvector of the largest
    eigenvalue of the symmetric 4x4 matrix N(H), found by cyclic Jacobi rotations in scalar code. Both give the
    optimal proper rotation, unique for non-collinear feet; this form needs no LAPACK call (3x3 SVD through
    numpy costs more than the whole fit)."""
    sxx, sxy, sxz = H[0, 0], H[0, 1], H[0, 2]
    syx, syy, syz = H[1, 0], H[1, 1], H[1, 2]
    szx, szy, szz = H[2, 0], H[2, 1], H[2, 2]
    N = np.empty((4, 4))
    V = np.eye(4)
    N[0, 0], N[0, 1], N[0, 2], N[0, 3] = sxx + syy + szz, syz - szy, szx - sxz, sxy - syx
    N[1, 1], N[1, 2], N[1, 3] = sxx - syy - szz, sxy + syx, szx + sxz
    N[2, 2], N[2, 3] = -sxx + syy - szz, syz + szy
    N[3, 3] = -sxx - syy + szz
    for a in range(4):
        for b in range(a):
            N[a, b] = N[b, a]
    for _ in range(60):
        off = 0.0
        scale = 0.0
        for a in range(4):
            scale += abs(N[a, a])
            for b in range(a + 1, 4):
                off += abs(N[a, b])
        if off <= 1e-22 * scale or off == 0.0:
            break
        for a in range(3):
            for b in range(a + 1, 4):
                apq = N[a, b]
                if apq == 0.0:
                    continue
                theta = (N[b, b] - N[a, a]) / (2.0 * apq)
                tt = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    tt = -tt
                c = 1.0 / math.sqrt(tt * tt + 1.0)
                s = tt * c
                for k in range(4):          # N <- N G (columns a, b)
                    nka, nkb = N[k, a], N[k, b]
                    N[k, a], N[k, b] = c * nka - s * nkb, s * nka + c * nkb
                for k in range(4):          # N <- G^T N (rows a, b)
                    nak, nbk = N[a, k], N[b, k]
                    N[a, k], N[b, k] = c * nak - s * nbk, s * nak + c * nbk
                for k in range(4):
                    vka, vkb = V[k, a], V[k, b]
                    V[k, a], V[k, b] = c * vka - s * vkb, s * vka + c * vkb
    best = 0
    for a in range(1, 4):
        if N[a, a] > N[best, best]:
            best = a
    q0, qx, qy, qz = V[0, best], V[1, best], V[2, best], V[3, best]
    n2 = q0 * q0 + qx * qx + qy * qy + qz * qz
    q0, qx, qy, qz = q0 / math.sqrt(n2), qx / math.sqrt(n2), qy / math.sqrt(n2), qz / math.sqrt(n2)
    R[0, 0] = q0 * q0 + qx * qx - qy * qy - qz * qz
    R[0, 1] = 2.0 * (qx * qy - q0 * qz)
    R[0, 2] = 2.0 * (qx * qz + q0 * qy)
    R[1, 0] = 2.0 * (qx * qy + q0 * qz)
    R[1, 1] = q0 * q0 - qx * qx + qy * qy - qz * qz
    R[1, 2] = 2.0 * (qy * qz - q0 * qx)
    R[2, 0] = 2.0 * (qx * qz - q0 * qy)
    R[2, 1] = 2.0 * (qy * qz + q0 * qx)
    R[2, 2] = q0 * q0 - qx * qx - qy * qy + qz * qz


@njit
def rigid_fit_into(p_prev, p_curr, w, R, t):
    """Weighted rigid fit p_curr ~ R p_prev + t (eq. 6.2-6.11) of (m, 3) clouds with weights w (m,) into R (3, 3)
    and t (3,) -> (rms, spread, n): rms = sqrt(sum w |residual|^2 / sum w), spread = square root of the middle
    eigenvalue of the weighted scatter of the t-1 cloud (0 for collinear feet), n = number of weighted legs."""
    W = sx = sy = sz = cx = cy = cz = 0.0
    n = 0
    for i in range(w.shape[0]):
        wi = w[i]
        if wi != 0.0:
            n += 1
            W += wi
            sx += wi * p_prev[i, 0]
            sy += wi * p_prev[i, 1]
            sz += wi * p_prev[i, 2]
            cx += wi * p_curr[i, 0]
            cy += wi * p_curr[i, 1]
            cz += wi * p_curr[i, 2]
    sx, sy, sz, cx, cy, cz = sx / W, sy / W, sz / W, cx / W, cy / W, cz / W
    H = np.zeros((3, 3))
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    for i in range(w.shape[0]):
        wi = w[i]
        if wi == 0.0:
            continue
        ax, ay, az = p_prev[i, 0] - sx, p_prev[i, 1] - sy, p_prev[i, 2] - sz
        bx, by, bz = p_curr[i, 0] - cx, p_curr[i, 1] - cy, p_curr[i, 2] - cz
        wx, wy, wz = wi * ax, wi * ay, wi * az
        H[0, 0] += wx * bx; H[0, 1] += wx * by; H[0, 2] += wx * bz     # noqa: E702  H = sum w a b^T (eq. 6.5)
        H[1, 0] += wy * bx; H[1, 1] += wy * by; H[1, 2] += wy * bz     # noqa: E702
        H[2, 0] += wz * bx; H[2, 1] += wz * by; H[2, 2] += wz * bz     # noqa: E702
        c00 += wx * ax; c01 += wx * ay; c02 += wx * az     # noqa: E702  weighted scatter of the t-1 cloud
        c11 += wy * ay; c12 += wy * az; c22 += wz * az     # noqa: E702
    _best_rotation(H, R)
    t[0] = cx - (R[0, 0] * sx + R[0, 1] * sy + R[0, 2] * sz)           # eq. 6.2
    t[1] = cy - (R[1, 0] * sx + R[1, 1] * sy + R[1, 2] * sz)
    t[2] = cz - (R[2, 0] * sx + R[2, 1] * sy + R[2, 2] * sz)
    ss = 0.0
    for i in range(w.shape[0]):
        wi = w[i]
        if wi == 0.0:
            continue
        ax, ay, az = p_prev[i, 0] - sx, p_prev[i, 1] - sy, p_prev[i, 2] - sz
        ex = (p_curr[i, 0] - cx) - (R[0, 0] * ax + R[0, 1] * ay + R[0, 2] * az)
        ey = (p_curr[i, 1] - cy) - (R[1, 0] * ax + R[1, 1] * ay + R[1, 2] * az)
        ez = (p_curr[i, 2] - cz) - (R[2, 0] * ax + R[2, 1] * ay + R[2, 2] * az)
        ss += wi * (ex * ex + ey * ey + ez * ez)
    rms = math.sqrt(max(ss, 0.0) / W)
    # Spread of the cloud perpendicular to its main axis: 0 for collinear feet.
    ev = _mid_eigenvalue(c00 / W, c01 / W, c02 / W, c11 / W, c12 / W, c22 / W)
    return rms, math.sqrt(max(ev, 0.0)), n


def rigid_fit(p_prev: np.ndarray, p_curr: np.ndarray, w: np.ndarray) -> FitResult:
    """Weighted rigid fit p_curr ~ R p_prev + t (eq. 6.2-6.11). Needs sum(w > 0) >= 3 for a unique R."""
    R, t = np.empty((3, 3)), np.empty(3)
    rms, spread, n = rigid_fit_into(np.ascontiguousarray(p_prev, float), np.ascontiguousarray(p_curr, float),
                                    np.ascontiguousarray(w, float), R, t)
    return FitResult(R, t, rms, spread, n)


@njit
def distance_change_into(p_prev, p_curr, w, out):
    """Per leg into out (m,): sum over the other weighted legs of |d_ij(t) - d_ij(t-1)|; legs with w = 0: -inf."""
    m = w.shape[0]
    for i in range(m):
        if not w[i] > 0.0:
            out[i] = -np.inf
            continue
        acc = 0.0
        for j in range(m):
            if w[j] > 0.0:
                dx, dy, dz = p_prev[i, 0] - p_prev[j, 0], p_prev[i, 1] - p_prev[j, 1], p_prev[i, 2] - p_prev[j, 2]
                ex, ey, ez = p_curr[i, 0] - p_curr[j, 0], p_curr[i, 1] - p_curr[j, 1], p_curr[i, 2] - p_curr[j, 2]
                acc += abs(math.sqrt(ex * ex + ey * ey + ez * ez) - math.sqrt(dx * dx + dy * dy + dz * dz))
        out[i] = acc


@njit
def two_foot_fit_into(p_prev, p_curr, w, min_spread_m, R, t):
    """The increment of a step with exactly two weighted feet (w (m,)), in the fit's convention p_curr ~ R p_prev +
    t, into R (3, 3) and t (3,) -> whether the two feet allow it (both, finite, at least ``min_spread_m`` apart).
    Two fixed feet fix the body's motion except its rotation about the line through them: R is the smallest
    rotation turning that line at t-1 into the line at t (it carries the yaw and the tilt across the line), t maps
    the feet's weighted centroid. The body's tipping about the line itself is not seen (that part stays an error)."""
    a = -1
    b = -1
    for i in range(w.shape[0]):
        if w[i] > 0.0:
            if a < 0:
                a = i
            elif b < 0:
                b = i
            else:
                return False
    if b < 0:
        return False
    ux, uy, uz = p_prev[b, 0] - p_prev[a, 0], p_prev[b, 1] - p_prev[a, 1], p_prev[b, 2] - p_prev[a, 2]
    vx, vy, vz = p_curr[b, 0] - p_curr[a, 0], p_curr[b, 1] - p_curr[a, 1], p_curr[b, 2] - p_curr[a, 2]
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    nv = math.sqrt(vx * vx + vy * vy + vz * vz)
    if not (nu >= min_spread_m and nv >= min_spread_m):       # also False for NaN (a singular leg)
        return False
    ux, uy, uz, vx, vy, vz = ux / nu, uy / nu, uz / nu, vx / nv, vy / nv, vz / nv
    c = ux * vx + uy * vy + uz * vz
    if c <= 0.0:
        return False                                           # the line turned by 90 deg or more in 1 ms
    # Rodrigues with k = u x v: R = I + [k]x + [k]x^2 / (1 + c) (no cancellation for the tiny angles of 1 ms)
    kx, ky, kz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    f = 1.0 / (1.0 + c)
    R[0, 0] = 1.0 - f * (ky * ky + kz * kz)
    R[0, 1] = -kz + f * kx * ky
    R[0, 2] = ky + f * kx * kz
    R[1, 0] = kz + f * kx * ky
    R[1, 1] = 1.0 - f * (kx * kx + kz * kz)
    R[1, 2] = -kx + f * ky * kz
    R[2, 0] = -ky + f * kx * kz
    R[2, 1] = kx + f * ky * kz
    R[2, 2] = 1.0 - f * (kx * kx + ky * ky)
    wa, wb = w[a], w[b]
    W = wa + wb
    cx = (wa * p_prev[a, 0] + wb * p_prev[b, 0]) / W
    cy = (wa * p_prev[a, 1] + wb * p_prev[b, 1]) / W
    cz = (wa * p_prev[a, 2] + wb * p_prev[b, 2]) / W
    for k in range(3):
        t[k] = (wa * p_curr[a, k] + wb * p_curr[b, k]) / W - (R[k, 0] * cx + R[k, 1] * cy + R[k, 2] * cz)
    return True


@njit
def agreeing_feet_translation_into(p_prev, p_curr, w, R, t):
    """The translation of a discarded fit from the stance feet that agree, into t (3,) -> whether there were at
    least three weighted feet (w (m,)). With the fit's rotation R (3, 3) kept, each foot has its own translation
    t_i = p_curr_i - R p_prev_i (its velocity in the body frame against the fit); the foot farthest from their
    componentwise median is left out (the one sliding: with three feet a residual cannot tell which) and t is the
    weighted mean of the others' translations."""
    m = w.shape[0]
    idx = np.empty(m, np.int64)
    ti = np.empty((m, 3))
    k = 0
    for i in range(m):
        if w[i] > 0.0:
            idx[k] = i
            for a in range(3):
                ti[k, a] = p_curr[i, a] - (R[a, 0] * p_prev[i, 0] + R[a, 1] * p_prev[i, 1] + R[a, 2] * p_prev[i, 2])
            k += 1
    if k < 3:
        return False
    med = np.empty(3)
    for a in range(3):
        med[a] = np.median(ti[:k, a])
    odd, far = -1, -1.0
    for j in range(k):
        dx, dy, dz = ti[j, 0] - med[0], ti[j, 1] - med[1], ti[j, 2] - med[2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 > far:
            odd, far = j, d2
    W = 0.0
    t[0] = t[1] = t[2] = 0.0
    for j in range(k):
        if j != odd:
            wj = w[idx[j]]
            W += wj
            for a in range(3):
                t[a] += wj * ti[j, a]
    for a in range(3):
        t[a] /= W
    return True


@njit
def agreeing_subset_fit_into(p_prev, p_curr, w, agreement_m, min_spread_m, R, t):
    """The increment of a discarded step from the largest set of its weighted feet (w (m,)) that agree with each
    other, into R (3, 3) and t (3,) in the fit's convention -> the number of feet used (0: no such set, R and t
    untouched). Two feet agree when their distance changed by at most ``agreement_m`` in the step (a rigid pair:
    neither slides relative to the other); the set is the largest in which every pair agrees, the more loaded one
    of equal size. Three or more non-collinear feet give their rigid fit, two their ``two_foot_fit_into``
    increment. A foot sliding on a step face or a stone changes its distances to all the others, so it falls out;
    feet sliding together with the body (the whole stance set) cannot be told apart this way."""
    m = w.shape[0]
    agree = np.zeros((m, m), np.bool_)
    for i in range(m):
        if not w[i] > 0.0:
            continue
        for j in range(i + 1, m):
            if not w[j] > 0.0:
                continue
            dx, dy, dz = p_prev[i, 0] - p_prev[j, 0], p_prev[i, 1] - p_prev[j, 1], p_prev[i, 2] - p_prev[j, 2]
            ex, ey, ez = p_curr[i, 0] - p_curr[j, 0], p_curr[i, 1] - p_curr[j, 1], p_curr[i, 2] - p_curr[j, 2]
            change = abs(math.sqrt(ex * ex + ey * ey + ez * ez) - math.sqrt(dx * dx + dy * dy + dz * dz))
            agree[i, j] = agree[j, i] = change <= agreement_m        # False for NaN
    best_mask, best_count, best_weight = 0, 0, 0.0
    for mask in range(1, 1 << m):
        count, weight, ok = 0, 0.0, True
        for i in range(m):
            if mask & (1 << i):
                if not w[i] > 0.0:
                    ok = False
                    break
                for j in range(i):
                    if mask & (1 << j) and not agree[i, j]:
                        ok = False
                        break
                if not ok:
                    break
                count += 1
                weight += w[i]
        if ok and count >= 2 and (count > best_count or (count == best_count and weight > best_weight)):
            best_mask, best_count, best_weight = mask, count, weight
    if best_count < 2:
        return 0
    ws = np.zeros(m)
    for i in range(m):
        if best_mask & (1 << i):
            ws[i] = w[i]
    R2, t2 = np.empty((3, 3)), np.empty(3)
    if best_count >= 3:
        rms, spread, n = rigid_fit_into(p_prev, p_curr, ws, R2, t2)
        if not spread >= min_spread_m / 2.0:
            return 0
    elif not two_foot_fit_into(p_prev, p_curr, ws, min_spread_m, R2, t2):
        return 0
    R[:, :] = R2
    t[:] = t2
    return best_count


def distance_change(p_prev: np.ndarray, p_curr: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per leg: sum over the other weighted legs of |d_ij(t) - d_ij(t-1)|; legs with w = 0 get -inf."""
    w = np.ascontiguousarray(w, float)
    out = np.empty(len(w))
    distance_change_into(np.ascontiguousarray(p_prev, float), np.ascontiguousarray(p_curr, float), w, out)
    return out


_OK, _DROPPED, _ACCEPTED_SLIP, _DISCARDED, _INSUFFICIENT, _INIT = range(6)   # status codes of the kernels
_STATUS = (STATUS_OK, STATUS_DROPPED, STATUS_ACCEPTED_SLIP, STATUS_DISCARDED, STATUS_INSUFFICIENT, STATUS_INIT)
# Stage 1's record between steps (int): whether it has the previous step's feet, and which buffer holds them
S1_HAVE_PREVIOUS, S1_PREVIOUS_BUFFER = range(2)


def status_name(code: int) -> str:
    """The status string of a stage-1 status code of the kernels."""
    return _STATUS[code]


def applied_code(code: int) -> bool:
    """Whether a stage-1 status code means the increment enters the pose (fit accepted)."""
    return code <= _ACCEPTED_SLIP


@njit
def _identity(R, t):
    for a in range(3):
        t[a] = 0.0
        for b in range(3):
            R[a, b] = 1.0 if a == b else 0.0


@njit
def stage1_fit(prev_feet, feet, shift, w, limits, R, t, fit_feet, kept_feet, rolling_evidence):
    """The slip-handled fit of one step (sec. 6.2.1, see the module docstring) -> (status code, rms, n, dropped
    leg or -1) with R (3, 3), t (3,) (identity when neglected) and w (6,) updated in place (the dropped leg's weight
    0). The current feet enter the fit shifted by ``shift`` (6, 3), written to the scratch ``fit_feet``, and are
    copied to ``kept_feet`` (the next step's previous feet).
    ``limits``: (min_contacts, min_spread_m, slip_threshold_m, discard_threshold_m, rotation_threshold_m,
    rolling_gain): a discarded increment whose residual is at most rotation_threshold_m keeps the fit's rotation
    (R); only its translation is zero. With rolling_gain > 0 ``rolling_evidence`` (6,) low-passes, per stance foot
    and with that gain per step, how much lower the fit's residual is without the foot's rolling shift; a foot whose
    evidence is positive enters the fit without it (before the slip handling): a foot wedged between stones turns
    without rolling. The evidence restarts with every stance."""
    min_contacts, min_spread_m, slip_threshold_m, discard_threshold_m = limits[0], limits[1], limits[2], limits[3]
    keep_rotation_m = limits[4]
    m = w.shape[0]
    n_w = 0
    for i in range(m):
        kept_feet[i, 0], kept_feet[i, 1], kept_feet[i, 2] = feet[i, 0], feet[i, 1], feet[i, 2]
        fit_feet[i, 0], fit_feet[i, 1], fit_feet[i, 2] = (feet[i, 0] + shift[i, 0], feet[i, 1] + shift[i, 1],
                                                          feet[i, 2] + shift[i, 2])
        if w[i] > 0.0:
            n_w += 1
    if n_w < min_contacts:
        _identity(R, t)
        return _INSUFFICIENT, 0.0, n_w, -1
    rms, spread, n = rigid_fit_into(prev_feet, fit_feet, w, R, t)
    gain = limits[5]
    if gain > 0.0 and n >= min_contacts:
        R1, t1 = np.empty((3, 3)), np.empty(3)
        unrolled = False
        for i in range(m):
            if not w[i] > 0.0:
                rolling_evidence[i] = 0.0
                continue
            if shift[i, 0] == 0.0 and shift[i, 1] == 0.0 and shift[i, 2] == 0.0:
                continue
            fit_feet[i, 0], fit_feet[i, 1], fit_feet[i, 2] = feet[i, 0], feet[i, 1], feet[i, 2]
            rms1, _, _ = rigid_fit_into(prev_feet, fit_feet, w, R1, t1)
            fit_feet[i, 0], fit_feet[i, 1], fit_feet[i, 2] = (feet[i, 0] + shift[i, 0], feet[i, 1] + shift[i, 1],
                                                              feet[i, 2] + shift[i, 2])
            rolling_evidence[i] += gain * ((rms - rms1) - rolling_evidence[i])
        for i in range(m):
            if w[i] > 0.0 and rolling_evidence[i] > 0.0:
                fit_feet[i, 0], fit_feet[i, 1], fit_feet[i, 2] = feet[i, 0], feet[i, 1], feet[i, 2]
                unrolled = True
        if unrolled:
            rms, spread, n = rigid_fit_into(prev_feet, fit_feet, w, R, t)
    if not (n >= min_contacts and spread >= min_spread_m / 2.0):
        _identity(R, t)
        return _INSUFFICIENT, rms, n, -1
    if rms <= slip_threshold_m:
        return _OK, rms, n, -1
    dropped = -1
    if n > 3:
        # The leg whose distances to the other stance legs changed most is the slipping one.
        change = np.empty(m)
        distance_change_into(prev_feet, fit_feet, w, change)
        dropped = 0
        for i in range(1, m):
            if change[i] > change[dropped]:
                dropped = i
        w2 = w.copy()
        w2[dropped] = 0.0
        R2, t2 = np.empty((3, 3)), np.empty(3)
        rms2, spread2, n2 = rigid_fit_into(prev_feet, fit_feet, w2, R2, t2)
        if n2 >= min_contacts and spread2 >= min_spread_m / 2.0:
            R[:, :] = R2
            t[:] = t2
            rms, n = rms2, n2
            w[dropped] = 0.0
            if rms <= slip_threshold_m:
                return _DROPPED, rms, n, dropped
        else:
            dropped = -1
    if rms <= discard_threshold_m:
        return _ACCEPTED_SLIP, rms, n, dropped
    if rms <= keep_rotation_m:
        # the translation is what a sliding foot corrupts; the rotation of the (slip-handled) fit stays
        t[0] = t[1] = t[2] = 0.0
    else:
        _identity(R, t)
    return _DISCARDED, rms, n, dropped


@njit
def stage1_step(feet, shift, contact, load, use_load, prev_contact, feet_buffers, record, limits, R, t, fit_feet,
                w, rolling_evidence):
    """One step of stage 1 on its own arrays -> (status code, rms, n, dropped leg or -1), R (3, 3), t (3,) and the
    weights w (6,) in place. The weight of a leg is 1 (or its ``load`` when ``use_load``) when it is in ``contact``
    at both steps, else 0 (eq. 6.1); ``prev_contact`` (6,) bool and the two ``feet_buffers`` (2, 6, 3) with
    ``record`` (S1_*) carry the previous step, ``rolling_evidence`` (6,) the rolling test's (``stage1_fit``); the
    first step after a reset only keeps the feet (``_INIT``)."""
    m = w.shape[0]
    if record[S1_HAVE_PREVIOUS] == 0:
        for i in range(m):
            feet_buffers[0, i, 0], feet_buffers[0, i, 1], feet_buffers[0, i, 2] = feet[i, 0], feet[i, 1], feet[i, 2]
            prev_contact[i] = contact[i]
            w[i] = 0.0
        record[S1_HAVE_PREVIOUS], record[S1_PREVIOUS_BUFFER] = 1, 0
        _identity(R, t)
        return _INIT, 0.0, 0, -1
    for i in range(m):
        w[i] = (load[i] if use_load else 1.0) if (contact[i] and prev_contact[i]) else 0.0   # contact at both steps
        prev_contact[i] = contact[i]
    previous = record[S1_PREVIOUS_BUFFER]
    # the current feet go into the other buffer: the next step's previous feet
    result = stage1_fit(feet_buffers[previous], feet, shift, w, limits, R, t, fit_feet, feet_buffers[1 - previous],
                        rolling_evidence)
    record[S1_PREVIOUS_BUFFER] = 1 - previous
    return result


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
    """Point-cloud matching of consecutive stance-foot configurations with slip handling.

    Its arrays (public: the estimator's compiled update runs ``stage1_step`` on them): ``feet_buffers``,
    ``record``, ``prev_contact``, ``limits``, the latest fit ``R_f``, ``t_f`` and ``weights``, ``fit_feet``
    (scratch)."""

    def __init__(self, cfg: dict):
        self.configure(cfg)
        self._discards = deque()
        self.discarded_total = 0
        self.feet_buffers = np.zeros((2, 6, 3))      # the feet at t-1 and t, alternately
        self.record = np.zeros(2, np.int64)
        self.prev_contact = np.zeros(6, np.bool_)
        self.fit_feet = np.zeros((6, 3))
        self.weights = np.zeros(6)
        self.rolling_evidence = np.zeros(6)          # the rolling test's, per foot (stage1_fit)
        self._no_shift = np.zeros((6, 3))
        self._no_load = np.ones(6)
        self.R_f, self.t_f = np.eye(3), np.zeros(3)   # the fit of the latest step

    def configure(self, cfg: dict):
        s = cfg['stage1']
        self.min_contacts = int(s['min_contacts'])
        self.min_spread_m = float(s['min_spread_m'])
        self.slip_threshold_m = float(s['slip_threshold_m'])
        self.discard_threshold_m = float(s['discard_threshold_m'])
        self.invalid_window_s = float(s['invalid_window_s'])
        self.invalid_after_discards = int(s['invalid_after_discards'])
        self.rotation_threshold_m = float(s.get('rotation_threshold_m', 0.0))
        self.rolling_from_residual = bool(s.get('rolling_from_residual', False))
        rolling_gain = 1.0 / max(1, int(s.get('rolling_evidence_steps', 1))) if self.rolling_from_residual else 0.0
        self.limits = np.array((self.min_contacts, self.min_spread_m, self.slip_threshold_m,
                                self.discard_threshold_m, self.rotation_threshold_m, rolling_gain), float)

    @property
    def prev_feet(self):
        """The previous step's feet (6, 3), or None after a reset."""
        return self.feet_buffers[self.record[S1_PREVIOUS_BUFFER]] if self.record[S1_HAVE_PREVIOUS] else None

    def reset(self):
        self.record[:] = 0
        self.prev_contact[:] = False
        self.rolling_evidence[:] = 0.0
        self._discards.clear()

    def count_discard(self, stamp_s: float):
        """A neglected increment (discarded or insufficient) at ``stamp_s``: for the invalid window and the total."""
        self._discards.append(stamp_s)
        self.discarded_total += 1

    def discards_in_window(self, stamp_s: float) -> int:
        while self._discards and self._discards[0] < stamp_s - self.invalid_window_s:
            self._discards.popleft()
        return len(self._discards)

    def invalid(self, stamp_s: float) -> bool:
        return self.discards_in_window(stamp_s) > self.invalid_after_discards

    def step(self, stamp_s: float, feet, contact, shift=None, load=None) -> Stage1Step:
        """feet (6, 3), contact (6,) bool; ``shift`` (6, 3), optional: added to the current feet for this step's
        fit only (foot rolling). Arrays or lists of rows; ``feet`` is copied. ``load`` (6,) optional, in (0, 1]:
        weight of each leg in contact at both steps instead of 1 (the weighted fit of eq. 6.1 with load-dependent
        weights, see ``LegOdometry``). The result's ``R_f``, ``t_f`` and ``weights`` are this stage's arrays,
        overwritten by the next step (copy what you keep). The estimator runs the same ``stage1_step`` inside its
        compiled update."""
        feet = np.ascontiguousarray(feet, float)
        contact = np.ascontiguousarray(contact, np.bool_)
        shift = self._no_shift if shift is None else np.ascontiguousarray(shift, float)
        use_load = load is not None
        load = np.ascontiguousarray(load, float) if use_load else self._no_load
        code, rms, n, dropped = stage1_step(feet, shift, contact, load, use_load, self.prev_contact,
                                            self.feet_buffers, self.record, self.limits, self.R_f, self.t_f,
                                            self.fit_feet, self.weights, self.rolling_evidence)
        if code == _INIT:
            return Stage1Step(np.eye(3), np.zeros(3), STATUS_INIT, 0.0, 0, np.zeros(len(contact)))
        if code >= _DISCARDED:
            self.count_discard(stamp_s)
        return Stage1Step(self.R_f, self.t_f, _STATUS[code], rms, n, self.weights, None if dropped < 0 else dropped)
