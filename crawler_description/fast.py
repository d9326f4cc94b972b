"""Scalar per-leg kinematics in plain ``math``: the shared core of the 1 kHz kernels.

``RobotModel`` is vectorised over the six legs; in Python its tens of numpy calls on (6, 3) arrays cost far
more than the arithmetic, so the per-sample kernels of the odometry (``crawler_odometry/kernel.py``) and the
walking layer (``crawler_walking/kinematics.py``) work leg by leg on floats. This module holds the part they
share, once:

- the constant rows of each leg: M = R_body_B R_B0 (frame 0 -> base_link, m00..m22 row-major) and the hip
  position h0..h2, as one flat 12-tuple per leg (``legs``);
- ``foot_and_planar``: the planar chain of eq. 3.6 (th2, th2 + th3, th2 + 2 th3 swung by th1 about z0) and the
  foot position in base_link, returning the sines/cosines so callers reuse them (same formulas as
  ``RobotModel.fk_B``);
- ``foot_force``: J^T f = -tau solved in frame 0 in closed form (eq. 6.12/6.13): the tangential force from the
  first row, Cramer's rule for the radial/vertical pair, then mapped to base_link. Singular legs (X = 0 or
  det = 0, fully extended/folded) return None; each caller decides (NaN row, or the numpy solve);
  ``foot_force_at`` is the same from the joint angles in one call (no foot position).

Functions take and return plain floats/tuples (no numpy) because they run 6 times per sample.
"""
import math

import numpy as np

_NAN = float('nan')
_cos, _sin = math.cos, math.sin


def nan_cos(x):
    """cos that returns NaN for a non-finite angle (numpy semantics) instead of raising ValueError."""
    return math.cos(x) if math.isfinite(x) else _NAN


def nan_sin(x):
    """sin that returns NaN for a non-finite angle (numpy semantics) instead of raising ValueError."""
    return math.sin(x) if math.isfinite(x) else _NAN


class FastLegs:
    """Precomputed per-leg rows of a ``RobotModel`` and the scalar FK / foot-force of one leg.

    ``foot_and_planar`` and ``foot_force`` are closures over the constants (set per instance in ``__init__``):
    free variables instead of ``self`` attribute look-ups keep the 6-per-sample calls cheap."""

    def __init__(self, model):
        l1, l2, l3 = self.l1, self.l2, self.l3 = float(model.l1), float(model.l2), float(model.l3)
        M = np.einsum('lij,jk->lik', model.R_body_B, model.R_B0)      # frame 0 -> base_link, per leg
        # (m00, m01, m02, m10, m11, m12, m20, m21, m22, h0, h1, h2) per leg
        legs = self.legs = [tuple(float(v) for v in M[i].ravel()) + tuple(float(v) for v in model.hip_positions[i])
                            for i in range(len(M))]
        l3x2 = 2 * l3

        def foot_and_planar(i, t1, t2, t3, cos=_cos, sin=_sin):
            """Leg ``i`` at joint angles (t1, t2, t3) ->
            ((px, py, pz), c1, s1, cA, sA, cB, sB, cC, sC, X, Z): foot in base_link, cos/sin of t1, t2,
            t2 + t3, t2 + 2 t3, and the planar foot coordinates X (radial) and Z in frame 0.

            ``cos``/``sin``: ``math`` by default (raises ValueError/OverflowError on absurd angles, the
            caller's cue to retry with ``nan_cos``/``nan_sin`` for NaN results)."""
            m00, m01, m02, m10, m11, m12, m20, m21, m22, h0, h1, h2 = legs[i]
            c1, s1 = cos(t1), sin(t1)
            a23 = t2 + t3
            a223 = t2 + 2 * t3
            cA, sA = cos(t2), sin(t2)
            cB, sB = cos(a23), sin(a23)
            cC, sC = cos(a223), sin(a223)
            X = l1 * cA + l2 * cB + l3 * cC
            Z = l1 * sA + l2 * sB + l3 * sC
            px, py = c1 * X, s1 * X
            return ((h0 + (m00 * px + m01 * py + m02 * Z),
                     h1 + (m10 * px + m11 * py + m12 * Z),
                     h2 + (m20 * px + m21 * py + m22 * Z)),
                    c1, s1, cA, sA, cB, sB, cC, sC, X, Z)

        def foot_force(i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz):
            """Ground reaction force on foot ``i`` in base_link, f = -(J^T)^-1 tau, from the planar terms of
            ``foot_and_planar`` and the joint torques (tx, ty, tz) -> (fx, fy, fz), or None when the leg is
            singular in closed form (X = 0 or det = 0 or NaN)."""
            # J0^T f0 = -tau: X f_t = -tau1; [-Z X; dX3 dZ3] (f_r, f_z) = (-tau2, -tau3).
            dX3 = -(l2 * sB + l3x2 * sC)
            dZ3 = l2 * cB + l3x2 * cC
            det = -Z * dZ3 - X * dX3
            if X == 0.0 or det == 0.0 or not (det == det):
                return None
            m00, m01, m02, m10, m11, m12, m20, m21, m22, _, _, _ = legs[i]
            ft = -tx / X
            fr = (X * tz - ty * dZ3) / det
            fz = (Z * tz + ty * dX3) / det
            fx, fy = c1 * fr - s1 * ft, s1 * fr + c1 * ft
            return (m00 * fx + m01 * fy + m02 * fz,
                    m10 * fx + m11 * fy + m12 * fz,
                    m20 * fx + m21 * fy + m22 * fz)

        def foot_force_at(i, t1, t2, t3, tx, ty, tz, cos=_cos, sin=_sin):
            """``foot_force`` of leg ``i`` straight from its joint angles, without the foot position: one call
            per leg for callers that need only the force (the walking layer's contact detection). Same
            operations, same results; None when singular."""
            c1, s1 = cos(t1), sin(t1)
            a23 = t2 + t3
            a223 = t2 + 2 * t3
            cB, sB = cos(a23), sin(a23)
            cC, sC = cos(a223), sin(a223)
            X = l1 * cos(t2) + l2 * cB + l3 * cC
            Z = l1 * sin(t2) + l2 * sB + l3 * sC
            return foot_force(i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)

        self.foot_and_planar = foot_and_planar
        self.foot_force = foot_force
        self.foot_force_at = foot_force_at
        self._model = model

    def __reduce__(self):
        # the closures do not pickle; rebuild from the model (multiprocessing, copies of kernels)
        return FastLegs, (self._model,)
