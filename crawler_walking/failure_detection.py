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

Evidence only from a continuous, timely stream: both rules compare a sample with the command answering the one
before, which is only meaningful when the emulator applied that command. A sample is *discontinuous* when its stamp
is not 0 < gap <= ``max_sample_gap_s`` after the previous one (missing samples, a forward clock jump, the same
sample twice, a backward jump) or when the caller marks it late (``note_late_sample``: the walking layer answered
it long after its stamp, so the emulator ran on an older command or held its posture stiffly, the emulator's
'hold'). After a discontinuity, for ``settle_time_s`` of sample time, neither rule gathers evidence: the stale
timers restart and the persistence integrator is frozen (it neither rises nor falls, so a real fault seen between
disturbances is still found). NaN/inf readings stay a dropout at once: no timing makes a sensor produce them.

Minimum legs: the detector's findings obey the operator's rule (at least ``MIN_FUNCTIONAL_LEGS`` functional legs,
see ``leg_set_with_minimum``); below it the walking layer stops instead of walking on.
"""
import math
from collections.abc import Sequence
from dataclasses import dataclass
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
    max_sample_gap_s: float = 0.0025  # a larger stamp gap (missed samples at 1 kHz) is a discontinuity
    settle_time_s: float = 0.1        # no evidence gathered this long after a discontinuity
    max_sample_lag_s: float = 0.003   # a sample handled later than this after its stamp is late

    @classmethod
    def from_dict(cls, d: Optional[dict]) -> 'FailureDetectionParams':
        p = from_section(cls, d, 'failure_detection')
        for name in ('stale_time_s', 'torque_residual_nm', 'tracking_error_rad', 'persist_time_s',
                     'max_sample_gap_s', 'max_sample_lag_s'):
            v = getattr(p, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f'failure_detection.{name} = {v!r}: must be > 0')
        if not (np.isfinite(p.settle_time_s) and p.settle_time_s >= 0):
            raise ValueError(f'failure_detection.settle_time_s = {p.settle_time_s!r}: must be >= 0')
        return p


# fewest functional legs a leg-loss report may leave: statically stable walking needs 3 legs in stance while one
# swings (the operator's leg_loss and the detector obey the same rule)
MIN_FUNCTIONAL_LEGS = 4


def leg_set_with_minimum(operator: Sequence[str], detected: Sequence[str], applied: Sequence[str],
                         min_functional: int = MIN_FUNCTIONAL_LEGS) -> tuple[tuple[str, ...], bool]:
    """The lost legs the walking layer acts on, and whether the detector's findings went below the minimum.

    Operator and detected legs together when at least ``min_functional`` legs stay functional. Otherwise the
    operator's legs (already checked against the minimum) plus the detected legs that were already applied while
    that still fits, and ``below_minimum`` True: the walking layer then stops (central stop) and reports instead
    of walking on without the newly detected legs."""
    union = set(operator) | set(detected)
    if len(LEGS) - len(union) >= min_functional:
        return tuple(l for l in LEGS if l in union), False
    keep = set(operator) | (set(applied) & set(detected))
    if len(LEGS) - len(keep) < min_functional:
        keep = set(operator)
    return tuple(l for l in LEGS if l in keep), True


class FailureDetector:
    def __init__(self, model, params: FailureDetectionParams = None):
        self.model = model
        self.p = params or FailureDetectionParams()
        self._lim = tuple(float(v) for v in np.broadcast_to(model.max_joint_torque, (3,)))   # per joint j1..j3
        self.reset()

    _no_skip = np.zeros(6, bool)
    _no_skip.flags.writeable = False
    _all_finite = np.zeros(6, bool)      # 'nonfinite' when every value is finite; shared, never written
    _all_finite.flags.writeable = False

    def reset(self):
        self._last_pos = None              # previous sample's position / effort rows (lists of 3 floats)
        self._last_eff = None
        self._stale_t = np.zeros(6)
        self._stale_cmd = np.zeros(6)
        self._any_stale = False            # = self._stale_t.any() or self._stale_cmd.any()
        self._last_cmd_pos = None
        self.score = np.zeros(6)
        self.failed = np.zeros(6, bool)
        self.reason = [''] * 6
        self.max_score = np.zeros(6)       # for the false-alarm statistics
        self._n = 0
        self._acc_dt = 0.0
        self._last_stamp = None
        self._settle_until = -math.inf     # sample time before which no evidence is gathered
        self._late = False                 # the next sample was marked late by the caller
        self.discontinuities = 0           # samples that were not evidence (gaps, repeats, jumps, late)

    def _persistence(self, dt, pl, vl, el, cmd, nonfinite, skip, new):
        """The limp/locked-leg test (module doc, rule 2) over the rows of this sample, leg by leg in scalar
        Python (the same element-wise formulas as numpy on (6, 3) arrays, about 3x cheaper). NaN
        behaves as in numpy: comparisons with it are false, and min(max(x, lo), hi) keeps a NaN x."""
        p = self.p
        cq, ck, cd, cv, cf = (np.asarray(a, float).tolist() for a in (cmd.position, cmd.stiffness, cmd.damping,
                                                                        cmd.velocity, cmd.torque_ff))
        lim = self._lim
        res, trk, rate = p.torque_residual_nm, p.tracking_error_rad, p.recovery_rate
        nf, sk, failed = nonfinite.tolist(), skip.tolist(), self.failed.tolist()
        score, ms = self.score.tolist(), self.max_score.tolist()
        for i in range(6):
            bad = False
            qi, ki, di, vi, fi, pi, wi, ei = cq[i], ck[i], cd[i], cv[i], cf[i], pl[i], vl[i], el[i]
            for j in range(3):
                e = qi[j] - pi[j]
                th = ki[j] * e + di[j] * (vi[j] - wi[j]) + fi[j]
                th = min(max(th, -lim[j]), lim[j])          # np.clip(tau_hat, -lim, lim)
                if abs(ei[j] - th) > res or abs(e) > trk:
                    bad = True
                    break
            if sk[i]:
                s = 0.0
            elif bad and not nf[i]:
                s = score[i] + dt
            else:
                s = max(0.0, score[i] - rate * dt)
            score[i] = s
            if s > ms[i]:
                ms[i] = s
        self.score = np.array(score)
        self.max_score = np.array(ms)
        for i in range(6):
            if score[i] > p.persist_time_s and not failed[i] and not sk[i]:
                self.failed[i] = True
                err = [cq[i][j] - pl[i][j] for j in range(3)]
                j = max(range(3), key=lambda k: abs(err[k]))     # first largest, as np.argmax
                self.reason[i] = (f'persistent tracking error / torque inconsistent with command '
                                  f'(joint {j + 1}: error {math.degrees(err[j]):.1f} deg)')
                new.append(LEGS[i])

    def clear(self, legs=None):
        idx = range(6) if legs is None else [LEGS.index(l) for l in legs]
        for i in idx:
            self.failed[i] = False
            self.score[i] = 0.0
            self._stale_t[i] = 0.0
            self.reason[i] = ''
        self._any_stale = bool(self._stale_t.any() or self._stale_cmd.any())

    def note_late_sample(self):
        """The next sample is late: answered well after its stamp (the caller knows, e.g. from its clock)."""
        self._late = True

    def note_sample_lag(self, lag_s: float):
        """The next sample is handled ``lag_s`` after its stamp (the caller's clock); late above
        ``max_sample_lag_s``."""
        if lag_s > self.p.max_sample_lag_s:
            self._late = True

    def _restart_stale(self):
        if self._any_stale:
            self._stale_t = np.zeros(6)
            self._stale_cmd = np.zeros(6)
            self._any_stale = False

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
        # Rows as lists (six list comparisons cost less than the numpy calls on (6, 3) arrays).
        # List == compares the floats like numpy's == (fresh float objects: NaN never equals, -0.0 == 0.0).
        pl, el = pos.tolist(), eff.tolist()
        # a finite total means every value is finite (NaN/inf propagate); only otherwise look per leg
        if math.isfinite(sum(map(sum, pl)) + float(vel.sum()) + sum(map(sum, el))):
            nonfinite = self._all_finite
        else:
            nonfinite = ~(np.all(np.isfinite(pos), 1) & np.all(np.isfinite(vel), 1) & np.all(np.isfinite(eff), 1))
        t, t_prev = float(sample.stamp_s), self._last_stamp
        self._last_stamp = t
        if t_prev is None or not (0.0 < t - t_prev <= self.p.max_sample_gap_s) or self._late:
            self._late = False
            if t_prev is not None:
                self.discontinuities += 1
            self._settle_until = t + self.p.settle_time_s
        settled = t >= self._settle_until
        lp, le = self._last_pos, self._last_eff
        if not settled:
            self._restart_stale()
            self._acc_dt = 0.0
        elif lp is not None:
            same = [pl[i] == lp[i] and el[i] == le[i] for i in range(6)]
            if True in same:
                same = np.array(same)
                moved = np.zeros(6)
                if cmd is not None and self._last_cmd_pos is not None:
                    moved = np.abs(np.asarray(cmd.position) - self._last_cmd_pos).sum(axis=1)
                self._stale_t = np.where(same, self._stale_t + dt, 0.0)
                self._stale_cmd = np.where(same, self._stale_cmd + moved, 0.0)
                self._any_stale = bool(self._stale_t.any() or self._stale_cmd.any())
            else:
                self._restart_stale()
        self._last_pos, self._last_eff = pl, el
        self._last_cmd_pos = None if cmd is None else np.array(cmd.position, float)
        # frozen readings while the leg is commanded to move: a measuring robot never repeats bit-identical
        # values then (standing still, e.g. in a central stop, is not blamed)
        if nonfinite is self._all_finite and not self._any_stale:
            cand = ()          # the common case: nothing frozen, nothing non-finite
        else:
            stale = (self._stale_t >= self.p.stale_time_s) & (self._stale_cmd > self.p.stale_min_command_rad)
            cand = np.flatnonzero((nonfinite | stale) & ~skip & ~self.failed)
        for i in cand:
            self.failed[i] = True
            self.reason[i] = 'sensor dropout (NaN/inf)' if nonfinite[i] else 'sensor dropout (stale values)'
            new.append(LEGS[i])
        if not settled:
            return tuple(new)
        self._n += 1
        self._acc_dt += dt
        if cmd is not None and self._n % max(1, int(self.p.check_every_n)) == 0:
            dt, self._acc_dt = self._acc_dt, 0.0
            self._persistence(dt, pl, vel.tolist(), el, cmd, nonfinite, skip, new)
        return tuple(new)
