"""Per-update leg kinematics of the odometry: one compiled pass over the six legs (numba, ``NUMBA_DISABLE_JIT=1``
runs the same code as Python).

The estimator needs, every 1 kHz sample, the foot positions (FK, eq. 3.6), the foot forces f = -(J^T)^-1 tau
(eq. 6.12/6.13, after subtracting the torques carrying the leg links, ``stage2.LegGravity``) and the rolling
shift of the spherical feet. All of it shares the same sines/cosines per leg and uses closed forms:

- FK of one leg and the force solve J^T f = -tau in its frame 0 are the shared ``crawler_description.fast``
  device functions (``foot_and_planar_at``, ``foot_force_planar``: one FK, one Jacobian in the stack); a singular
  leg (fully extended/folded) gives a NaN row like ``RobotModel.foot_forces``;
- this module adds the link-gravity torques (world up mapped into frame 0 with M = R_body_B R_B0) and the
  rolling-foot shift.

Results equal the numpy implementation up to rounding (checked by tests/test_odometry_equivalence.py).
"""
import math

import numpy as np

from crawler_description.fast import foot_and_planar_at, foot_force_planar
from crawler_description.jit import njit


# The constants of ``leg_terms`` as one array (one argument): frame0_to_body (6, 3, 3), hips (6, 3), lengths (3,),
# the link-gravity lever arms (3,), the foot radius.
_GEOMETRY_SIZE = 54 + 18 + 3 + 3 + 1


@njit
def leg_terms(geometry, q, tau, up_gravity, q_prev, up_roll, flags, out):
    """Six legs at joint angles ``q`` and torques ``tau`` (6, 3) -> out[0] feet, out[1] forces, out[2] shift, each
    (6, 3) in base_link. ``geometry``: see ``_GEOMETRY_SIZE``. ``flags`` (2,) bool: [0] subtract the link-gravity
    torques for world up ``up_gravity`` (3,) with the mass-weighted lever arms (``LegGravity.A``); [1] the rolling
    shift -r (w x up_roll) of each foot from the distal-link rotation w since ``q_prev``
    (``LegOdometry._rolling_correction``), else 0."""
    frame0_to_body, hips = geometry[0:54].reshape((6, 3, 3)), geometry[54:72].reshape((6, 3))
    lengths, radius = geometry[72:75], geometry[78]
    feet, forces, shift = out[0], out[1], out[2]
    A0, A1, A2 = geometry[75], geometry[76], geometry[77]
    A2c = A2 * 2.0
    ux, uy, uz = up_gravity[0], up_gravity[1], up_gravity[2]
    rx, ry, rz = up_roll[0], up_roll[1], up_roll[2]
    gravity, roll = flags[0], flags[1]
    for i in range(6):
        t1, t2, t3 = q[i, 0], q[i, 1], q[i, 2]
        r = foot_and_planar_at(frame0_to_body, hips, lengths, i, t1, t2, t3)
        feet[i, 0], feet[i, 1], feet[i, 2] = r[0], r[1], r[2]
        c1, s1, cA, sA, cB, sB, cC, sC, X, Z = r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11], r[12]
        M = frame0_to_body[i]
        tx, ty, tz = tau[i, 0], tau[i, 1], tau[i, 2]
        if gravity:
            # Torques holding the links against gravity (stage2.LegGravity.torques), world up in frame 0.
            v0 = M[0, 0] * ux + M[1, 0] * uy + M[2, 0] * uz
            v1 = M[0, 1] * ux + M[1, 1] * uy + M[2, 1] * uz
            v2 = M[0, 2] * ux + M[1, 2] * uy + M[2, 2] * uz
            Xg = cA * A0 + cB * A1 + cC * A2
            dX2 = -(sA * A0 + sB * A1 + sC * A2)
            dX3g = -(sB * A1 + sC * A2c)
            dZ3g = cB * A1 + cC * A2c
            tx -= -s1 * Xg * v0 + c1 * Xg * v1
            ty -= c1 * dX2 * v0 + s1 * dX2 * v1 + Xg * v2
            tz -= c1 * dX3g * v0 + s1 * dX3g * v1 + dZ3g * v2
        f = foot_force_planar(frame0_to_body, lengths, i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)
        forces[i, 0], forces[i, 1], forces[i, 2] = f[0], f[1], f[2]
        if roll:
            d23 = (t2 - q_prev[i, 1]) + 2.0 * (t3 - q_prev[i, 2])
            w0x, w0y, w0z = s1 * d23, -c1 * d23, t1 - q_prev[i, 0]
            wx = M[0, 0] * w0x + M[0, 1] * w0y + M[0, 2] * w0z
            wy = M[1, 0] * w0x + M[1, 1] * w0y + M[1, 2] * w0z
            wz = M[2, 0] * w0x + M[2, 1] * w0y + M[2, 2] * w0z
            # -r (w x up)
            shift[i, 0] = -radius * (wy * rz - wz * ry)
            shift[i, 1] = -radius * (wz * rx - wx * rz)
            shift[i, 2] = -radius * (wx * ry - wy * rx)
        else:
            shift[i, 0] = shift[i, 1] = shift[i, 2] = 0.0


@njit
def finite_joints(q, tau):
    """True when every joint angle and torque ((6, 3) arrays) is finite."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not (math.isfinite(q[i, j]) and math.isfinite(tau[i, j])):
                return False
    return True


_NO_UP = np.zeros(3)


class LegKernel:
    """``leg_terms`` of one robot model with its output arrays preallocated (reused by every call)."""

    def __init__(self, model, gravity_coeffs=None):
        """``gravity_coeffs``: ``LegGravity.A`` (mass-weighted lever arms times g) or None (no compensation)."""
        g = model.geometry
        self.has_gravity = gravity_coeffs is not None
        self.A = np.array(gravity_coeffs if gravity_coeffs is not None else (0.0, 0.0, 0.0), float)
        self._geometry = np.concatenate([g.frame0_to_body.ravel(), g.hips.ravel(), g.lengths, self.A, [0.0]])
        assert self._geometry.shape == (_GEOMETRY_SIZE,)
        self._out = np.zeros((3, 6, 3))
        self.feet, self.forces, self.shift = self._out
        self._flags = np.zeros(2, np.bool_)

    def compute_arrays(self, q, tau, up_gravity=None, q_prev=None, up_roll=None, radius=0.0):
        """q, tau: (6, 3) float arrays; up_gravity, up_roll: (3,) arrays or None -> (feet, forces, shifted)
        as this kernel's own (6, 3) arrays, overwritten by the next call (copy what you keep); ``shifted``:
        whether ``self.shift`` holds a rolling shift (else it is zero)."""
        flags = self._flags
        flags[0] = gravity = self.has_gravity and up_gravity is not None
        flags[1] = roll = q_prev is not None and up_roll is not None and radius > 0.0
        geometry = self._geometry
        geometry[-1] = radius
        leg_terms(geometry, q, tau, up_gravity if gravity else _NO_UP, q_prev if roll else q,
                  up_roll if roll else _NO_UP, flags, self._out)
        return self.feet, self.forces, roll

    def compute(self, q, tau, up_gravity=None, q_prev=None, up_roll=None, radius=0.0):
        """q, tau: 6 rows of 3 floats (lists or arrays). -> (feet, forces, shift) as lists of 6 (x, y, z) rows.

        feet, forces in base_link (forces from tau minus the link-gravity torques for world-up ``up_gravity`` in
        base_link, if given and the kernel has gravity coefficients).
        shift: None, or the rolling shift of each foot (``LegOdometry._rolling_correction``) when ``q_prev``,
        ``up_roll`` (world up used for the contact point) and ``radius`` > 0 are given.
        """
        def arr(x, shape):
            return None if x is None else np.ascontiguousarray(np.asarray(x, float).reshape(shape))
        feet, forces, roll = self.compute_arrays(arr(q, (6, 3)), arr(tau, (6, 3)), arr(up_gravity, 3),
                                                 arr(q_prev, (6, 3)), arr(up_roll, 3), radius)
        return ([tuple(r) for r in feet.tolist()], [tuple(r) for r in forces.tolist()],
                [tuple(r) for r in self.shift.tolist()] if roll else None)
