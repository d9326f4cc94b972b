"""Detect a failed leg from its own joint states (beyond the thesis, which is told by an operator, ch. 5).

Rule (per leg, evaluated every sample; a leg already lost is not evaluated):

1. Sensor dropout: any NaN/inf value of the leg (position, velocity or effort), or the leg's position and
   effort values bit-identical for ``stale_time_s`` while the leg's own commanded angles moved by more than
   ``stale_min_command_rad`` (a frozen sensor: a leg that is driven never reports bit-identical readings; a
   leg held still, e.g. during a central stop, is not blamed).
2. Limp or locked leg: the joint controller's own law predicts the torque, tau_hat = sat(K (q_d - q) +
   D (qd_d - qd) + tau_ff). A joint is *inconsistent* when the measured torque differs from tau_hat by more than
   ``torque_residual_nm`` (a limp joint produces no torque although the law asks for it) or when the tracking
   error |q_d - q| exceeds ``tracking_error_rad`` (a locked joint does not follow). Contacts and reflexes also
   produce tracking errors, but short ones; only persistence counts: a leaky integrator per leg rises with dt
   while any joint of the leg is inconsistent and falls at ``recovery_rate`` x dt otherwise; the leg is declared
   failed when it exceeds ``persist_time_s``.

The commands compared are the ones the walking layer sent for the previous sample (the answer to it).
Measured false-alarm behaviour: see README (flat walking, steps, gravel: no detection with the defaults).
"""
from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np

from crawler_msgs_py.layout import LEGS
from .params_section import from_section


@dataclass
class FailureDetectionParams:
    enabled: bool = True
    stale_time_s: float = 0.05
    stale_min_command_rad: float = 0.002   # ... while the leg's commands moved at least this much (sum |dq|)
    torque_residual_nm: float = 0.6
    tracking_error_rad: float = 0.45
    persist_time_s: float = 0.6
    recovery_rate: float = 0.5
    check_every_n: int = 5            # the persistence test runs every n samples (its time scale is 0.6 s)

    @classmethod
    def from_dict(cls, d: Optional[dict]) -> 'FailureDetectionParams':
        p = from_section(cls, d, 'failure_detection')
        for name in ('stale_time_s', 'torque_residual_nm', 'tracking_error_rad', 'persist_time_s'):
            v = getattr(p, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f'failure_detection.{name} = {v!r}: must be > 0')
        return p


class FailureDetector:
    def __init__(self, model, params: FailureDetectionParams = None):
        self.model = model
        self.p = params or FailureDetectionParams()
        self.reset()

    _no_skip = np.zeros(6, bool)
    _no_skip.flags.writeable = False
    _all_finite = np.zeros(6, bool)      # 'nonfinite' when every value is finite; shared, never written
    _all_finite.flags.writeable = False

    def reset(self):
        self._last_pos = None
        self._last_eff = None
        self._stale_t = np.zeros(6)
        self._stale_cmd = np.zeros(6)
        self._last_cmd_pos = None
        self.score = np.zeros(6)
        self.failed = np.zeros(6, bool)
        self.reason = [''] * 6
        self.max_score = np.zeros(6)       # for the false-alarm statistics
        self._n = 0
        self._acc_dt = 0.0

    def clear(self, legs=None):
        idx = range(6) if legs is None else [LEGS.index(l) for l in legs]
        for i in idx:
            self.failed[i] = False
            self.score[i] = 0.0
            self._stale_t[i] = 0.0
            self.reason[i] = ''

    def detected(self) -> Tuple[str, ...]:
        return tuple(l for i, l in enumerate(LEGS) if self.failed[i])

    def update(self, dt: float, sample, cmd, skip=None) -> Tuple[str, ...]:
        """Returns the legs newly declared failed by this sample. ``cmd`` is the JointCommand answering the
        previous sample (None at start); ``skip`` (6,) bool marks legs not to evaluate (already lost)."""
        if not self.p.enabled:
            return ()
        pos, vel, eff = (np.asarray(a, float) for a in (sample.position, sample.velocity, sample.effort))
        skip = self._no_skip if skip is None else np.asarray(skip, bool)
        new = []
        # a finite total means every value is finite (NaN/inf propagate); only otherwise look per leg
        if math.isfinite(float(pos.sum()) + float(vel.sum()) + float(eff.sum())):
            nonfinite = self._all_finite
        else:
            nonfinite = ~(np.all(np.isfinite(pos), 1) & np.all(np.isfinite(vel), 1) & np.all(np.isfinite(eff), 1))
        if self._last_pos is not None:
            same = ((pos == self._last_pos) & (eff == self._last_eff)).all(1)
            if same.any():
                moved = np.zeros(6)
                if cmd is not None and self._last_cmd_pos is not None:
                    moved = np.abs(np.asarray(cmd.position) - self._last_cmd_pos).sum(axis=1)
                self._stale_t = np.where(same, self._stale_t + dt, 0.0)
                self._stale_cmd = np.where(same, self._stale_cmd + moved, 0.0)
            elif self._stale_t.any() or self._stale_cmd.any():
                self._stale_t = np.zeros(6)
                self._stale_cmd = np.zeros(6)
        self._last_pos, self._last_eff = pos.copy(), eff.copy()
        self._last_cmd_pos = None if cmd is None else np.array(cmd.position, float)
        # frozen readings while the leg is commanded to move: a measuring robot never repeats bit-identical
        # values then (standing still, e.g. in a central stop, is not blamed)
        if nonfinite is self._all_finite and not self._stale_t.any():
            cand = ()          # the common case: nothing frozen, nothing non-finite
        else:
            stale = (self._stale_t >= self.p.stale_time_s) & (self._stale_cmd > self.p.stale_min_command_rad)
            cand = np.flatnonzero((nonfinite | stale) & ~skip & ~self.failed)
        for i in cand:
            self.failed[i] = True
            self.reason[i] = 'sensor dropout (NaN/inf)' if nonfinite[i] else 'sensor dropout (stale values)'
            new.append(LEGS[i])
        self._n += 1
        self._acc_dt += dt
        if cmd is not None and self._n % max(1, int(self.p.check_every_n)) == 0:
            dt, self._acc_dt = self._acc_dt, 0.0
            with np.errstate(invalid='ignore'):
                err = np.asarray(cmd.position) - pos
                tau_hat = (np.asarray(cmd.stiffness) * err + np.asarray(cmd.damping) * (np.asarray(cmd.velocity)
                           - vel) + np.asarray(cmd.torque_ff))
                lim = self.model.max_joint_torque
                tau_hat = np.clip(tau_hat, -lim, lim)
                bad = (np.abs(eff - tau_hat) > self.p.torque_residual_nm) | (np.abs(err) > self.p.tracking_error_rad)
            bad_leg = np.any(bad, axis=1) & ~nonfinite & ~skip
            self.score = np.where(bad_leg, self.score + dt, np.maximum(0.0, self.score - self.p.recovery_rate * dt))
            self.score[skip] = 0.0
            self.max_score = np.maximum(self.max_score, self.score)
            for i in np.flatnonzero((self.score > self.p.persist_time_s) & ~self.failed & ~skip):
                self.failed[i] = True
                j = int(np.argmax(np.abs(err[i])))
                self.reason[i] = (f'persistent tracking error / torque inconsistent with command '
                                  f'(joint {j + 1}: error {np.degrees(err[i, j]):.1f} deg)')
                new.append(LEGS[i])
        return tuple(new)
