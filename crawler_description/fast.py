"""The leg kinematics kernel: FK, analytic IK, Jacobian and foot forces of the Crawler legs, once (sec. 3.3/3.4).

Compiled with numba (``crawler_description.jit.njit``, cached); ``NUMBA_DISABLE_JIT=1`` runs the same code as
Python. ``RobotModel`` (model.py) calls the array functions; the walking layer, the odometry and the emulator
use the model or, inside their own kernels, the per-leg functions:

- ``foot_and_planar_at``: the planar chain of eq. 3.6 (th2, th2 + th3, th2 + 2 th3 swung by th1 about z0) and
  the foot in base_link, with the sines/cosines the caller may reuse;
- ``ik_frame0``: eq. 3.8-3.12 from the foot in frame 0 (other atan2 branch behind the protraction axis, radial
  clamp onto the reachable shell, saturation to the joint ranges; ``reachable`` = neither was needed);
- ``jacobian_frame0``: eq. 3.7 in frame 0;
- ``foot_force_planar``: J^T f = -tau solved in frame 0 in closed form (eq. 6.12/6.13): the tangential force
  from the first row, Cramer's rule for the radial/vertical pair, mapped to base_link; NaN when singular
  (fully extended or folded leg); ``foot_force_planar_at_point`` the same for a force at a point of the
  distal link off the foot-sphere centre (the contact point of the rolling foot).

Geometry arrays (``LegGeometry``): ``frame0_to_body`` (6, 3, 3) = R_body_B R_B0 per leg, ``hips`` (6, 3),
``R_B0`` (3, 3), ``lengths`` (l1, l2, l3), ``limits`` (r_min, r_max, q_min (3), q_max (3)).
"""
import math

import numpy as np

from .jit import njit

_NAN = float('nan')


def nan_cos(x):
    """cos that returns NaN for a non-finite angle (numpy semantics) instead of raising ValueError."""
    return math.cos(x) if math.isfinite(x) else _NAN


def nan_sin(x):
    """sin that returns NaN for a non-finite angle (numpy semantics) instead of raising ValueError."""
    return math.sin(x) if math.isfinite(x) else _NAN


# --------------------------------------------------------------------------- per leg (numba device functions)
@njit
def planar_at(lengths, t2, t3):
    """The planar chain of eq. 3.6: (X, Z, cos/sin of th2, th2 + th3, th2 + 2 th3), X radial, Z in frame 0."""
    l1, l2, l3 = lengths[0], lengths[1], lengths[2]
    a23 = t2 + t3
    a223 = t2 + 2 * t3
    cA, sA = np.cos(t2), np.sin(t2)
    cB, sB = np.cos(a23), np.sin(a23)
    cC, sC = np.cos(a223), np.sin(a223)
    return l1 * cA + l2 * cB + l3 * cC, l1 * sA + l2 * sB + l3 * sC, cA, sA, cB, sB, cC, sC


@njit
def planar_points(lengths, t2, t3, X, Z):
    """``planar_at`` over arrays (m,) -> X, Z (m,)."""
    for k in range(t2.shape[0]):
        r = planar_at(lengths, t2[k], t3[k])
        X[k], Z[k] = r[0], r[1]


@njit
def foot_and_planar_at(frame0_to_body, hips, lengths, i, t1, t2, t3):
    """Leg ``i`` at joint angles (t1, t2, t3) -> (px, py, pz, c1, s1, cA, sA, cB, sB, cC, sC, X, Z): foot in
    base_link, cos/sin of t1, t2, t2 + t3, t2 + 2 t3, and the planar foot coordinates X (radial), Z (frame 0)."""
    c1, s1 = np.cos(t1), np.sin(t1)
    X, Z, cA, sA, cB, sB, cC, sC = planar_at(lengths, t2, t3)
    px, py = c1 * X, s1 * X
    M = frame0_to_body[i]
    return (hips[i, 0] + (M[0, 0] * px + M[0, 1] * py + M[0, 2] * Z),
            hips[i, 1] + (M[1, 0] * px + M[1, 1] * py + M[1, 2] * Z),
            hips[i, 2] + (M[2, 0] * px + M[2, 1] * py + M[2, 2] * Z),
            c1, s1, cA, sA, cB, sB, cC, sC, X, Z)


@njit
def foot_force_planar(frame0_to_body, lengths, i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz):
    """Ground reaction force on foot ``i`` in base_link, f = -(J^T)^-1 tau, from the planar terms of
    ``foot_and_planar_at`` and the joint torques -> (fx, fy, fz); NaN when singular (X = 0 or det = 0)."""
    return foot_force_planar_at_point(frame0_to_body, lengths, i, c1, s1, cB, sB, cC, sC, X, Z, 0.0, 0.0, 0.0,
                                      tx, ty, tz)


@njit
def foot_force_planar_at_point(frame0_to_body, lengths, i, c1, s1, cB, sB, cC, sC, X, Z, dX, dT, dZ, tx, ty, tz):
    """``foot_force_planar`` for a force acting at a point of the distal link offset from the foot-sphere centre
    by (dX radial, dT tangential = along the leg-plane normal, dZ along z0) in frame 0: the contact point of a
    spherical foot lies one radius below the centre, along the ground normal, and a horizontal force there has a
    lever arm about the medial and distal axes that the centre does not (zero offset: the centre itself).
    The point turns with the leg: d/dth1 = X' e_t - dT e_r, d/dth2 = (-Z', X'), d/dth3 = (dX3 - 2 dZ,
    dZ3 + 2 dX) (the distal link turns by 2 dth3) with X' = X + dX, Z' = Z + dZ."""
    l2, l3x2 = lengths[1], 2 * lengths[2]
    Xc, Zc = X + dX, Z + dZ
    # J0^T f0 = -tau: Xc f_t - dT f_r = -tau1; [-Zc Xc; a b] (f_r, f_z) = (-tau2, -tau3).
    a = -(lengths[1] * sB + l3x2 * sC) - 2.0 * dZ
    b = l2 * cB + l3x2 * cC + 2.0 * dX
    det = -Zc * b - Xc * a
    if Xc == 0.0 or det == 0.0 or not (det == det):
        return _NAN, _NAN, _NAN
    fr = (Xc * tz - ty * b) / det
    fz = (Zc * tz + ty * a) / det
    ft = (dT * fr - tx) / Xc if dT != 0.0 else -tx / Xc
    fx, fy = c1 * fr - s1 * ft, s1 * fr + c1 * ft
    M = frame0_to_body[i]
    return (M[0, 0] * fx + M[0, 1] * fy + M[0, 2] * fz,
            M[1, 0] * fx + M[1, 1] * fy + M[1, 2] * fz,
            M[2, 0] * fx + M[2, 1] * fy + M[2, 2] * fz)


@njit
def foot_force_at(frame0_to_body, hips, lengths, i, t1, t2, t3, tx, ty, tz):
    """``foot_force_planar`` of leg ``i`` straight from its joint angles."""
    r = foot_and_planar_at(frame0_to_body, hips, lengths, i, t1, t2, t3)
    return foot_force_planar(frame0_to_body, lengths, i, r[3], r[4], r[7], r[8], r[9], r[10], r[11], r[12],
                             tx, ty, tz)


@njit
def ik_frame0(lengths, limits, x0, y0, z1):
    """Analytic IK (eq. 3.8-3.12) of a foot at (x0, y0, z1) in frame 0 -> (th1, th2, th3, reachable).

    Out-of-reach targets are clamped, never rejected: moved radially (in the leg plane of th1) onto the
    reachable shell, then the angles are saturated to the joint ranges, like the joint controller's protective
    range (sec. 3.2). The flexed branch th3 >= 0 is returned. A non-finite target gives NaN angles, unreachable."""
    if not (math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z1)):
        return _NAN, _NAN, _NAN, False
    l1, l2, l3 = lengths[0], lengths[1], lengths[2]
    r_min, r_max = limits[0], limits[1]
    t1 = math.atan2(y0, x0)
    # eq. 3.8 assumes the foot in front of the protraction axis; a strongly depressed leg reaches behind it
    # (negative leg-plane x): take the other atan2 branch so th1 stays near its +-37 deg range
    if abs(t1) > math.pi / 2:
        t1 = t1 - math.pi if t1 > 0 else t1 + math.pi
    x1 = math.cos(t1) * x0 + math.sin(t1) * y0
    r = math.hypot(x1, z1)
    r_cl = r_min if r < r_min else (r_max if r > r_max else r)
    clamped = r != r_cl
    if clamped:
        scale = r_cl / r if r > 1e-12 else 1.0
        x1, z1 = x1 * scale, z1 * scale
    A = l2 * (l1 + l3) / (4 * l1 * l3)
    C = (l1 ** 2 + l2 ** 2 + l3 ** 2 - 2 * l1 * l3 - r_cl * r_cl) / (4 * l1 * l3)
    v = A * A - C
    u = -A + math.sqrt(v if v > 0.0 else 0.0)
    t3 = math.acos(-1.0 if u < -1.0 else (1.0 if u > 1.0 else u))
    s3, c3 = math.sin(t3), math.cos(t3)
    t2 = math.atan2(z1, x1) - math.atan2(l2 * s3 + 2 * l3 * s3 * c3, l1 + l2 * c3 + l3 * (2 * c3 * c3 - 1))
    q1 = min(max(t1, limits[2]), limits[5])
    q2 = min(max(t2, limits[3]), limits[6])
    q3 = min(max(t3, limits[4]), limits[7])
    return q1, q2, q3, not (clamped or q1 != t1 or q2 != t2 or q3 != t3)


@njit
def jacobian_frame0(lengths, t1, t2, t3, J0):
    """Leg Jacobian d(p_0)/dq (eq. 3.7) in frame 0 into J0 (3, 3)."""
    l2, l3 = lengths[1], lengths[2]
    X, Z, _, _, cB, sB, cC, sC = planar_at(lengths, t2, t3)
    dX3 = -(l2 * sB + 2 * l3 * sC)
    dZ3 = l2 * cB + 2 * l3 * cC
    c1, s1 = np.cos(t1), np.sin(t1)
    J0[0, 0], J0[1, 0], J0[2, 0] = -s1 * X, c1 * X, 0.0
    J0[0, 1], J0[1, 1], J0[2, 1] = c1 * -Z, s1 * -Z, X
    J0[0, 2], J0[1, 2], J0[2, 2] = c1 * dX3, s1 * dX3, dZ3


# --------------------------------------------------------------------------- arrays of legs / points
@njit
def ik_body(frame0_to_body, hips, lengths, limits, targets, q, reachable):
    """IK of foot targets (m, 6, 3) in base_link -> q (m, 6, 3), reachable (m, 6)."""
    for r in range(targets.shape[0]):
        for i in range(6):
            M = frame0_to_body[i]
            dx = targets[r, i, 0] - hips[i, 0]
            dy = targets[r, i, 1] - hips[i, 1]
            dz = targets[r, i, 2] - hips[i, 2]
            x0 = M[0, 0] * dx + M[1, 0] * dy + M[2, 0] * dz
            y0 = M[0, 1] * dx + M[1, 1] * dy + M[2, 1] * dz
            z1 = M[0, 2] * dx + M[1, 2] * dy + M[2, 2] * dz
            q[r, i, 0], q[r, i, 1], q[r, i, 2], reachable[r, i] = ik_frame0(lengths, limits, x0, y0, z1)


@njit
def ik_points_B(R_B0, lengths, limits, points, q, reachable):
    """IK of points (m, 3) in leg base frames B -> q (m, 3), reachable (m,)."""
    for k in range(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        x0 = R_B0[0, 0] * px + R_B0[1, 0] * py + R_B0[2, 0] * pz
        y0 = R_B0[0, 1] * px + R_B0[1, 1] * py + R_B0[2, 1] * pz
        z1 = R_B0[0, 2] * px + R_B0[1, 2] * py + R_B0[2, 2] * pz
        q[k, 0], q[k, 1], q[k, 2], reachable[k] = ik_frame0(lengths, limits, x0, y0, z1)


@njit
def fk_points(frames, origins, lengths, q, out):
    """Foot positions (eq. 3.6) of joint angles q (m, 3) in the frame given by frames[0] (3, 3) (frame 0 -> that
    frame) and origins[0] (3,) -> out (m, 3); e.g. frames = R_B0[None], origins = 0 for the leg base frame B."""
    for k in range(q.shape[0]):
        r = foot_and_planar_at(frames, origins, lengths, 0, q[k, 0], q[k, 1], q[k, 2])
        out[k, 0], out[k, 1], out[k, 2] = r[0], r[1], r[2]


@njit
def fk_body(frame0_to_body, hips, lengths, q, out):
    """Foot positions in base_link of joint angles q (m, 6, 3) -> out (m, 6, 3)."""
    for r in range(q.shape[0]):
        for i in range(6):
            f = foot_and_planar_at(frame0_to_body, hips, lengths, i, q[r, i, 0], q[r, i, 1], q[r, i, 2])
            out[r, i, 0], out[r, i, 1], out[r, i, 2] = f[0], f[1], f[2]


@njit
def jacobians_points(rotations, lengths, q, out):
    """Jacobians (m, 3, 3) = rotations[k] @ J0(q[k]) of joint angles q (m, 3); rotations (m, 3, 3)."""
    J0 = np.empty((3, 3))
    for k in range(q.shape[0]):
        jacobian_frame0(lengths, q[k, 0], q[k, 1], q[k, 2], J0)
        R = rotations[k]
        for a in range(3):
            for b in range(3):
                out[k, a, b] = R[a, 0] * J0[0, b] + R[a, 1] * J0[1, b] + R[a, 2] * J0[2, b]


@njit
def foot_forces_body(frame0_to_body, hips, lengths, q, tau, out):
    """Foot forces (m, 6, 3) in base_link from joint angles and torques (m, 6, 3); NaN rows when singular."""
    for r in range(q.shape[0]):
        for i in range(6):
            out[r, i, 0], out[r, i, 1], out[r, i, 2] = foot_force_at(
                frame0_to_body, hips, lengths, i, q[r, i, 0], q[r, i, 1], q[r, i, 2],
                tau[r, i, 0], tau[r, i, 1], tau[r, i, 2])


class LegGeometry:
    """The constant arrays of a ``RobotModel`` the kernels take (see the module docstring)."""

    def __init__(self, model):
        self.lengths = np.array([model.l1, model.l2, model.l3], float)
        self.frame0_to_body = np.ascontiguousarray(np.einsum('lij,jk->lik', model.R_body_B, model.R_B0))
        self.hips = np.ascontiguousarray(model.hip_positions, dtype=float)
        self.R_B0 = np.ascontiguousarray(model.R_B0, dtype=float)
        self.limits = np.concatenate([[model.reach_min_m, model.reach_max_m], model.q_min, model.q_max]).astype(float)
        self.B_frames = self.R_B0[None].copy()           # fk_points in the leg base frame B
        self.B_origins = np.zeros((1, 3))


class FastLegs:
    """Per-leg FK / foot force of a ``RobotModel`` as plain-float calls (the odometry kernel's interface):
    ``foot_and_planar(i, t1, t2, t3)``, ``foot_force(i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)`` (None when
    singular), ``foot_force_at(i, t1, t2, t3, tx, ty, tz)``; ``legs``: per leg the 12-tuple (M row-major, hip)."""

    def __init__(self, model):
        self._model = model
        g = self.geometry = model.geometry
        self.l1, self.l2, self.l3 = (float(v) for v in g.lengths)
        self.legs = [tuple(float(v) for v in g.frame0_to_body[i].ravel()) + tuple(float(v) for v in g.hips[i])
                     for i in range(6)]

    def foot_and_planar(self, i, t1, t2, t3, cos=None, sin=None):
        """((px, py, pz), c1, s1, cA, sA, cB, sB, cC, sC, X, Z); non-finite angles give NaN (``cos``/``sin``
        are accepted for compatibility and not needed)."""
        g = self.geometry
        r = foot_and_planar_at(g.frame0_to_body, g.hips, g.lengths, i, float(t1), float(t2), float(t3))
        return ((r[0], r[1], r[2]),) + tuple(r[3:])

    def foot_force(self, i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz):
        g = self.geometry
        f = foot_force_planar(g.frame0_to_body, g.lengths, i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)
        return None if f[0] != f[0] else f

    def foot_force_at(self, i, t1, t2, t3, tx, ty, tz, cos=None, sin=None):
        g = self.geometry
        f = foot_force_at(g.frame0_to_body, g.hips, g.lengths, i, float(t1), float(t2), float(t3), tx, ty, tz)
        return None if f[0] != f[0] else f

    def __reduce__(self):
        return FastLegs, (self._model,)
