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

The FK and the force solve are the shared ``crawler_description.fast.FastLegs``; this module adds the
link-gravity torques and the rolling-foot shift. Results equal the numpy implementation up to rounding
(checked by tests/test_odometry_equivalence.py).
"""
import math

from crawler_description.fast import FastLegs, nan_cos, nan_sin

_NAN = float('nan')


class LegKernel:
    def __init__(self, model, gravity_coeffs=None):
        """``gravity_coeffs``: ``LegGravity.A`` (mass-weighted lever arms times g) or None (no compensation)."""
        self._fast = fast = FastLegs(model)
        self.l1, self.l2, self.l3 = fast.l1, fast.l2, fast.l3
        self.M = [leg[:9] for leg in fast.legs]
        self.hip = [leg[9:] for leg in fast.legs]
        self.A = None if gravity_coeffs is None else tuple(float(v) for v in gravity_coeffs)
        self._legs = fast.legs      # one flat tuple per leg for the loop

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
            return self._compute(q, tau, up_gravity, q_prev, up_roll, radius, nan_cos, nan_sin)

    def _compute(self, q, tau, up_gravity, q_prev, up_roll, radius, cos, sin):
        fast = self._fast
        foot_and_planar, foot_force = fast.foot_and_planar, fast.foot_force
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
        for i, (m00, m01, m02, m10, m11, m12, m20, m21, m22, _, _, _) in enumerate(self._legs):
            t1, t2, t3 = q[i]
            foot, c1, s1, cA, sA, cB, sB, cC, sC, X, Z = foot_and_planar(i, t1, t2, t3, cos, sin)
            append_foot(foot)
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
            f = foot_force(i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)
            append_force((_NAN, _NAN, _NAN) if f is None else f)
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
