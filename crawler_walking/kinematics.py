"""Per-step leg kinematics of the walking layer in scalar ``math`` (issue 7: the 1 kHz step budget).

``RobotModel.ik`` and ``RobotModel.foot_forces`` are vectorised over the six legs, which in Python costs tens
of numpy calls on (6, 3) arrays per use, far more than the arithmetic. The walking layer calls them every
sample, so this module computes the same formulas leg by leg with shared sines/cosines (the technique of
``crawler_odometry/kernel.py``):

- IK: eq. 3.8-3.12 exactly as ``RobotModel.ik_B`` (other atan2 branch behind the protraction axis, radial
  clamp onto the reachable shell, saturation to the joint ranges, ``reachable`` = neither was needed), with
  base_link -> frame 0 in one constant matrix per leg, M^T = (R_body_B R_B0)^T;
- foot forces: J^T f = -tau solved in frame 0 in closed form by the shared
  ``crawler_description.fast.FastLegs`` (tangential force from the first row, Cramer's rule for the
  radial/vertical pair); a leg singular in closed form (fully extended or folded) is handed to
  ``RobotModel.foot_forces``, so it gets exactly the numpy result (NaN, or the huge values of a solve that
  rounding made non-singular).

Results equal the numpy implementation up to rounding (tests/test_walking_equivalence.py). Non-finite
inputs fall back to the numpy implementation, so edge cases keep its exact semantics.
"""
import math

import numpy as np

from crawler_description.fast import FastLegs

_atan2, _cos, _sin, _sqrt, _acos, _hypot, _pi = math.atan2, math.cos, math.sin, math.sqrt, math.acos, math.hypot, math.pi
_isfinite = math.isfinite


class LegKinematics:
    def __init__(self, model):
        self.model = model
        self._fast = fast = FastLegs(model)
        l1, l2, l3 = self.l1, self.l2, self.l3 = fast.l1, fast.l2, fast.l3
        self._legs = fast.legs          # (M = R_body_B R_B0 row-major, hip) per leg
        self._qmin = tuple(float(v) for v in model.q_min)
        self._qmax = tuple(float(v) for v in model.q_max)
        self._rmin, self._rmax = float(model._r_min), float(model._r_max)
        # the constants of ik_B, evaluated in the same order
        self._A = l2 * (l1 + l3) / (4 * l1 * l3)
        self._K = l1 ** 2 + l2 ** 2 + l3 ** 2 - 2 * l1 * l3
        self._D = 4 * l1 * l3

    # ------------------------------------------------------------------ IK
    def ik(self, p_body):
        """p_body (6, 3) base_link -> (q (6, 3) array, reachable (6,) bool array), as ``RobotModel.ik``."""
        rows = p_body.tolist() if isinstance(p_body, np.ndarray) else [list(r) for r in p_body]
        q, reach = self._ik_rows(rows)
        if q is None:
            r = self.model.ik(np.asarray(p_body, float))
            return r.q, r.reachable
        return np.array(q), np.array(reach)

    def ik_rows_where(self, p_body, mask):
        """IK of the legs where ``mask`` (6,) is set: (list of (leg, (q1, q2, q3), reachable)) or None when
        an input is not finite (then use ``ik``). Same numbers as the rows of ``ik``."""
        rows = p_body.tolist()
        legs = [i for i, m in enumerate(mask.tolist()) if m]
        q, reach = self._ik_rows([rows[i] for i in legs], [self._legs[i] for i in legs])
        if q is None:
            return None
        return list(zip(legs, q, reach))

    def _ik_rows(self, rows, legs=None):
        l1, l2, l3 = self.l1, self.l2, self.l3
        A, K, D = self._A, self._K, self._D
        AA = A * A
        rmin, rmax = self._rmin, self._rmax
        qmin0, qmin1, qmin2 = self._qmin
        qmax0, qmax1, qmax2 = self._qmax
        half_pi = _pi / 2
        out, reach = [], []
        for (m00, m01, m02, m10, m11, m12, m20, m21, m22, h0, h1, h2), (px, py, pz) in zip(
                self._legs if legs is None else legs, rows):
            dx, dy, dz = px - h0, py - h1, pz - h2
            x0 = m00 * dx + m10 * dy + m20 * dz
            y0 = m01 * dx + m11 * dy + m21 * dz
            z1 = m02 * dx + m12 * dy + m22 * dz
            if not _isfinite(x0 + y0 + z1):
                return None, None
            t1 = _atan2(y0, x0)
            if abs(t1) > half_pi:
                t1 = t1 - _pi if t1 > 0 else t1 + _pi
            x1 = _cos(t1) * x0 + _sin(t1) * y0
            r = _hypot(x1, z1)
            r_cl = rmin if r < rmin else (rmax if r > rmax else r)
            clamped = r != r_cl
            if clamped:
                scale = r_cl / r if r > 1e-12 else 1.0
                x1, z1 = x1 * scale, z1 * scale
            C = (K - r_cl * r_cl) / D
            v = AA - C
            u = -A + _sqrt(v if v > 0.0 else 0.0)
            t3 = _acos(-1.0 if u < -1.0 else (1.0 if u > 1.0 else u))
            s3, c3 = _sin(t3), _cos(t3)
            t2 = _atan2(z1, x1) - _atan2(l2 * s3 + 2 * l3 * s3 * c3, l1 + l2 * c3 + l3 * (2 * c3 * c3 - 1))
            a = qmin0 if t1 < qmin0 else (qmax0 if t1 > qmax0 else t1)
            b = qmin1 if t2 < qmin1 else (qmax1 if t2 > qmax1 else t2)
            c = qmin2 if t3 < qmin2 else (qmax2 if t3 > qmax2 else t3)
            out.append((a, b, c))
            reach.append(not (clamped or a != t1 or b != t2 or c != t3))
        return out, reach

    # ------------------------------------------------------------------ foot forces
    def foot_forces(self, q, tau):
        """q, tau (6, 3) finite -> (6, 3) array, f = -(J^T)^-1 tau in base_link (as RobotModel.foot_forces)."""
        ql = q.tolist() if isinstance(q, np.ndarray) else q
        tl = tau.tolist() if isinstance(tau, np.ndarray) else tau
        return np.array(self.foot_forces_rows(ql, tl))

    def foot_forces_rows(self, ql, tl):
        foot_force_at = self._fast.foot_force_at
        try:
            # None: singular (below)
            out = [foot_force_at(i, t1, t2, t3, tx, ty, tz)
                   for i, ((t1, t2, t3), (tx, ty, tz)) in enumerate(zip(ql, tl))]
        except (ValueError, OverflowError):     # absurd angles: the numpy semantics (NaN, no exception)
            return self.model.foot_forces(np.asarray(ql, float), np.asarray(tl, float)).tolist()
        if None in out:
            # An exactly singular leg in closed form (fully extended/folded): the numpy LU solve of the rounded
            # base_link Jacobian may still return (huge) finite values; take its rows so the results match.
            ref = self.model.foot_forces(np.asarray(ql, float), np.asarray(tl, float)).tolist()
            out = [tuple(ref[i]) if r is None else r for i, r in enumerate(out)]
        return out
