"""Per-update leg kinematics of the odometry in scalar ``math``: one pass over the six legs.

The estimator needs, every 1 kHz sample, the foot positions (FK, eq. 3.6), the foot forces f = -(J^T)^-1 tau
(eq. 6.12/6.13, after subtracting the torques carrying the leg links, ``stage2.LegGravity``) and the rolling
shift of the spherical feet. ``RobotModel`` computes each of these with tens of numpy calls on (6, 3) arrays,
which in Python costs far more than the arithmetic (~0.3 ms per sample). Here all of it shares the same
sines/cosines per leg and uses closed forms:

- FK and Jacobian of one leg in its frame 0 (planar chain th2, th2 + th3, th2 + 2 th3 swung by th1 about z0),
  mapped to base_link with the constant M = R_body_B R_B0 (same formulas as ``RobotModel.fk_B/jacobian_B``);
- J^T f = -tau solved in frame 0: the structure of J0 splits it into the tangential force (first row) and a
  2 x 2 system for the radial/vertical force (Cramer's rule). A singular leg (X = 0 or det = 0, fully
  extended/folded) gives a NaN row like ``RobotModel.foot_forces``.

Results equal the numpy implementation up to rounding (checked by tests/test_odometry_equivalence.py).
"""
import math

import numpy as np

_NAN = float('nan')


def _nan_cos(x):
    return math.cos(x) if math.isfinite(x) else _NAN


def _nan_sin(x):
    return math.sin(x) if math.isfinite(x) else _NAN


class LegKernel:
    def __init__(self, model, gravity_coeffs=None):
        """``gravity_coeffs``: ``LegGravity.A`` (mass-weighted lever arms times g) or None (no compensation)."""
        self.l1, self.l2, self.l3 = float(model.l1), float(model.l2), float(model.l3)
        M = np.einsum('lij,jk->lik', model.R_body_B, model.R_B0)      # frame 0 -> base_link, per leg
        self.M = [tuple(float(v) for v in Mi.ravel()) for Mi in M]
        self.hip = [tuple(float(v) for v in h) for h in model.hip_positions]
        self.A = None if gravity_coeffs is None else tuple(float(v) for v in gravity_coeffs)
        self._legs = [self.M[i] + self.hip[i] for i in range(6)]      # one flat tuple per leg for the loop

    def compute(self, q, tau, up_gravity=None, q_prev=None, up_roll=None, radius=0.0):
        """q, tau: 6 rows of 3 floats (lists). -> (feet, forces, shift).

        feet, forces: lists of 6 (x, y, z) tuples in base_link (forces from tau minus the link-gravity torques
        for world-up ``up_gravity`` in base_link, if given and the kernel has gravity coefficients).
        shift: None, or the rolling shift of each foot (``LegOdometry._rolling_correction``) when ``q_prev``,
        ``up_roll`` (world up used for the contact point) and ``radius`` > 0 are given.
        """
        try:
            return self._compute(q, tau, up_gravity, q_prev, up_roll, radius, math.cos, math.sin)
        except (ValueError, OverflowError):
            # Absurd but finite angles (t2 + 2 t3 overflowing to inf): NaN like numpy, never an exception.
            return self._compute(q, tau, up_gravity, q_prev, up_roll, radius, _nan_cos, _nan_sin)

    def _compute(self, q, tau, up_gravity, q_prev, up_roll, radius, cos, sin):
        l1, l2, l3 = self.l1, self.l2, self.l3
        A = self.A if up_gravity is not None else None
        if A is not None:
            A0, A1, A2 = A
            A2c = A2 * 2.0
            ux, uy, uz = up_gravity
        roll = q_prev is not None and up_roll is not None and radius > 0.0
        if roll:
            rx, ry, rz = up_roll
            shift = []
        else:
            shift = None
        feet, forces = [], []
        append_foot, append_force = feet.append, forces.append
        for i, (m00, m01, m02, m10, m11, m12, m20, m21, m22, h0, h1, h2) in enumerate(self._legs):
            t1, t2, t3 = q[i]
            c1, s1 = cos(t1), sin(t1)
            a23 = t2 + t3
            a223 = t2 + 2 * t3
            cA, sA = cos(t2), sin(t2)
            cB, sB = cos(a23), sin(a23)
            cC, sC = cos(a223), sin(a223)
            X = l1 * cA + l2 * cB + l3 * cC
            Z = l1 * sA + l2 * sB + l3 * sC
            px, py = c1 * X, s1 * X
            append_foot((h0 + (m00 * px + m01 * py + m02 * Z),
                         h1 + (m10 * px + m11 * py + m12 * Z),
                         h2 + (m20 * px + m21 * py + m22 * Z)))
            tx, ty, tz = tau[i]
            if A is not None:
                # Torques holding the links against gravity (stage2.LegGravity.torques), world up in frame 0.
                v0 = m00 * ux + m10 * uy + m20 * uz
                v1 = m01 * ux + m11 * uy + m21 * uz
                v2 = m02 * ux + m12 * uy + m22 * uz
                Xg = cA * A0 + cB * A1 + cC * A2
                dX2 = -(sA * A0 + sB * A1 + sC * A2)
                dX3g = -(sB * A1 + sC * A2c)
                dZ3g = cB * A1 + cC * A2c
                tx -= -s1 * Xg * v0 + c1 * Xg * v1
                ty -= c1 * dX2 * v0 + s1 * dX2 * v1 + Xg * v2
                tz -= c1 * dX3g * v0 + s1 * dX3g * v1 + dZ3g * v2
            # J0^T f0 = -tau: X f_t = -tau1; [-Z X; dX3 dZ3] (f_r, f_z) = (-tau2, -tau3).
            dX3 = -(l2 * sB + 2 * l3 * sC)
            dZ3 = l2 * cB + 2 * l3 * cC
            det = -Z * dZ3 - X * dX3
            if X == 0.0 or det == 0.0 or not (det == det):
                append_force((_NAN, _NAN, _NAN))
            else:
                ft = -tx / X
                fr = (X * tz - ty * dZ3) / det
                fz = (Z * tz + ty * dX3) / det
                fx, fy = c1 * fr - s1 * ft, s1 * fr + c1 * ft
                append_force((m00 * fx + m01 * fy + m02 * fz,
                              m10 * fx + m11 * fy + m12 * fz,
                              m20 * fx + m21 * fy + m22 * fz))
            if roll:
                qp = q_prev[i]
                d23 = (t2 - qp[1]) + 2.0 * (t3 - qp[2])
                w0x, w0y, w0z = s1 * d23, -c1 * d23, t1 - qp[0]
                wx = m00 * w0x + m01 * w0y + m02 * w0z
                wy = m10 * w0x + m11 * w0y + m12 * w0z
                wz = m20 * w0x + m21 * w0y + m22 * w0z
                # -r (w x up)
                shift.append((-radius * (wy * rz - wz * ry), -radius * (wz * rx - wx * rz),
                              -radius * (wx * ry - wy * rx)))
        return feet, forces, shift
