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

from crawler_description.jit import njit
from crawler_msgs_py.layout import LEGS

from .columns import Column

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


# detector state: per-leg float columns, per-leg int columns, scalars (float / int)
(STALE_T, STALE_CMD, SCORE, MAX_SCORE, REASON_ERROR) = range(5)
LEG_FLOAT_COLUMNS = 5
REASON_CODE, REASON_JOINT, NEW_LEG = range(3)          # NEW_LEG: the newly failed legs of a step, in order
LEG_INT_COLUMNS = 3
ACC_DT, LAST_STAMP, SETTLE_UNTIL = range(3)
(N_SAMPLES, HAVE_LAST_ROWS, HAVE_LAST_CMD, HAVE_LAST_STAMP, LATE, DISCONTINUITIES, ANY_STALE) = range(7)
INT_SCALARS = 7
# reason codes
NO_REASON, DROPOUT_NONFINITE, DROPOUT_STALE, PERSISTENT = range(4)
# parameter vector
(P_STALE_TIME, P_STALE_MIN_COMMAND, P_TORQUE_RESIDUAL, P_TRACKING_ERROR, P_PERSIST_TIME, P_RECOVERY_RATE,
 P_CHECK_EVERY_N, P_MAX_SAMPLE_GAP, P_SETTLE_TIME, P_LIM1, P_LIM2, P_LIM3) = range(12)


@njit
def failure_step(prm, dt, t, pos, vel, eff, have_cmd, cmd_q, cmd_qd, cmd_k, cmd_d, cmd_ff, skip, legs, codes,
                 failed, rows, scalars, counts):
    """One sample of the detector (module docstring, rules 1 and 2) on its state arrays: ``legs`` (6,
    LEG_FLOAT_COLUMNS), ``codes`` (6, LEG_INT_COLUMNS), ``failed`` (6,) bool, ``rows`` (3, 6, 3) = last position,
    last effort, last commanded position, ``scalars`` (3,), ``counts`` (INT_SCALARS,). ``cmd_*`` (6, 3): the
    command answering the previous sample (used when ``have_cmd``). Returns the number of legs newly failed;
    their indices are ``codes[:k, NEW_LEG]``, their reasons in ``codes[:, REASON_CODE]``."""
    n_new = 0
    nonfinite = np.zeros(6, np.bool_)
    all_finite = True
    for i in range(6):
        for j in range(3):
            if not (math.isfinite(pos[i, j]) and math.isfinite(vel[i, j]) and math.isfinite(eff[i, j])):
                nonfinite[i] = True
                all_finite = False
    t_prev = scalars[LAST_STAMP]
    had_stamp = counts[HAVE_LAST_STAMP] != 0
    scalars[LAST_STAMP] = t
    counts[HAVE_LAST_STAMP] = 1
    if not had_stamp or not (0.0 < t - t_prev <= prm[P_MAX_SAMPLE_GAP]) or counts[LATE] != 0:
        counts[LATE] = 0
        if had_stamp:
            counts[DISCONTINUITIES] += 1
        scalars[SETTLE_UNTIL] = t + prm[P_SETTLE_TIME]
    settled = t >= scalars[SETTLE_UNTIL]
    if not settled:
        _restart_stale(legs, counts)
        scalars[ACC_DT] = 0.0
    elif counts[HAVE_LAST_ROWS] != 0:
        any_same = False
        same = np.zeros(6, np.bool_)
        for i in range(6):
            # == on floats: NaN never equals, -0.0 == 0.0 (frozen sensors repeat bit-identical values)
            same[i] = (pos[i, 0] == rows[0, i, 0] and pos[i, 1] == rows[0, i, 1] and pos[i, 2] == rows[0, i, 2]
                       and eff[i, 0] == rows[1, i, 0] and eff[i, 1] == rows[1, i, 1] and eff[i, 2] == rows[1, i, 2])
            any_same = any_same or same[i]
        if any_same:
            moved_known = have_cmd and counts[HAVE_LAST_CMD] != 0
            any_stale = False
            for i in range(6):
                moved = 0.0
                if moved_known:
                    moved = (abs(cmd_q[i, 0] - rows[2, i, 0]) + abs(cmd_q[i, 1] - rows[2, i, 1])
                             + abs(cmd_q[i, 2] - rows[2, i, 2]))
                legs[i, STALE_T] = legs[i, STALE_T] + dt if same[i] else 0.0
                legs[i, STALE_CMD] = legs[i, STALE_CMD] + moved if same[i] else 0.0
                any_stale = any_stale or legs[i, STALE_T] != 0.0 or legs[i, STALE_CMD] != 0.0
            counts[ANY_STALE] = 1 if any_stale else 0
        else:
            _restart_stale(legs, counts)
    for i in range(6):
        for j in range(3):
            rows[0, i, j] = pos[i, j]
            rows[1, i, j] = eff[i, j]
            if have_cmd:
                rows[2, i, j] = cmd_q[i, j]
    counts[HAVE_LAST_ROWS] = 1
    counts[HAVE_LAST_CMD] = 1 if have_cmd else 0
    # frozen readings while the leg is commanded to move: a measuring robot never repeats bit-identical
    # values then (standing still, e.g. in a central stop, is not blamed)
    if not all_finite or counts[ANY_STALE] != 0:
        for i in range(6):
            stale = legs[i, STALE_T] >= prm[P_STALE_TIME] and legs[i, STALE_CMD] > prm[P_STALE_MIN_COMMAND]
            if (nonfinite[i] or stale) and not skip[i] and not failed[i]:
                failed[i] = True
                codes[i, REASON_CODE] = DROPOUT_NONFINITE if nonfinite[i] else DROPOUT_STALE
                codes[n_new, NEW_LEG] = i
                n_new += 1
    if not settled:
        return n_new
    counts[N_SAMPLES] += 1
    scalars[ACC_DT] += dt
    every = int(prm[P_CHECK_EVERY_N])
    every = every if every > 1 else 1
    if have_cmd and counts[N_SAMPLES] % every == 0:
        acc_dt = scalars[ACC_DT]
        scalars[ACC_DT] = 0.0
        n_new = _persistence(prm, acc_dt, pos, vel, eff, cmd_q, cmd_qd, cmd_k, cmd_d, cmd_ff, nonfinite, skip,
                             legs, codes, failed, n_new)
    return n_new


@njit
def _restart_stale(legs, counts):
    if counts[ANY_STALE] != 0:
        for i in range(6):
            legs[i, STALE_T] = 0.0
            legs[i, STALE_CMD] = 0.0
        counts[ANY_STALE] = 0


@njit
def _persistence(prm, dt, pos, vel, eff, cmd_q, cmd_qd, cmd_k, cmd_d, cmd_ff, nonfinite, skip, legs, codes, failed,
                 n_new):
    """The limp/locked-leg test (module doc, rule 2). NaN behaves as in numpy: comparisons with it are false,
    and the saturation keeps a NaN torque."""
    for i in range(6):
        bad = False
        for j in range(3):
            e = cmd_q[i, j] - pos[i, j]
            th = cmd_k[i, j] * e + cmd_d[i, j] * (cmd_qd[i, j] - vel[i, j]) + cmd_ff[i, j]
            lim = prm[P_LIM1 + j]
            if th < -lim:
                th = -lim
            elif th > lim:
                th = lim
            if abs(eff[i, j] - th) > prm[P_TORQUE_RESIDUAL] or abs(e) > prm[P_TRACKING_ERROR]:
                bad = True
                break
        if skip[i]:
            s = 0.0
        elif bad and not nonfinite[i]:
            s = legs[i, SCORE] + dt
        else:
            s = legs[i, SCORE] - prm[P_RECOVERY_RATE] * dt
            s = s if s > 0.0 else 0.0
        legs[i, SCORE] = s
        if s > legs[i, MAX_SCORE]:
            legs[i, MAX_SCORE] = s
    for i in range(6):
        if legs[i, SCORE] > prm[P_PERSIST_TIME] and not failed[i] and not skip[i]:
            failed[i] = True
            j_max, e_max = 0, -1.0
            for j in range(3):            # first largest error, as np.argmax
                a = abs(cmd_q[i, j] - pos[i, j])
                if a > e_max:
                    j_max, e_max = j, a
            codes[i, REASON_CODE] = PERSISTENT
            codes[i, REASON_JOINT] = j_max
            legs[i, REASON_ERROR] = cmd_q[i, j_max] - pos[i, j_max]
            codes[n_new, NEW_LEG] = i
            n_new += 1
    return n_new


class FailureDetector:
    """The detector of the six legs (``failure_step``) with its state; ``score``, ``max_score`` (6,) and
    ``failed`` (6,) bool are views of the state arrays, ``reason`` a list of six strings ('' = functional)."""
    score = Column('_legs', SCORE)
    max_score = Column('_legs', MAX_SCORE)        # for the false-alarm statistics

    def __init__(self, model, params: FailureDetectionParams = None):
        self.model = model
        self.p = params or FailureDetectionParams()
        p = self.p
        lim = tuple(float(v) for v in np.broadcast_to(model.max_joint_torque, (3,)))   # per joint j1..j3
        self._prm = np.array([p.stale_time_s, p.stale_min_command_rad, p.torque_residual_nm, p.tracking_error_rad,
                              p.persist_time_s, p.recovery_rate, max(1, int(p.check_every_n)), p.max_sample_gap_s,
                              p.settle_time_s, *lim], float)
        self._no_command = np.zeros((6, 3))
        self.reset()

    _no_skip = np.zeros(6, bool)
    _no_skip.flags.writeable = False

    def reset(self):
        self._legs = np.zeros((6, LEG_FLOAT_COLUMNS))
        self._codes = np.zeros((6, LEG_INT_COLUMNS), np.int64)
        self.failed = np.zeros(6, bool)
        self._rows = np.zeros((3, 6, 3))
        self._scalars = np.array([0.0, 0.0, -math.inf])
        self._counts = np.zeros(INT_SCALARS, np.int64)
        self.reason = [''] * 6

    @property
    def discontinuities(self) -> int:
        """Samples that were not evidence (gaps, repeats, jumps, late)."""
        return int(self._counts[DISCONTINUITIES])

    def kernel_arrays(self) -> tuple:
        """(parameters, legs, codes, failed, rows, scalars, counts): this detector's arguments of ``failure_step``
        (the parameters first, the state after ``skip``), for a caller that runs the kernel inside its own (it then
        passes the returned count to ``newly_failed``)."""
        return self._prm, self._legs, self._codes, self.failed, self._rows, self._scalars, self._counts

    def newly_failed(self, n_new) -> Tuple[str, ...]:
        """The legs of the last ``failure_step`` that returned ``n_new``, their reasons written to ``reason``."""
        new = []
        for k in range(n_new):
            i = int(self._codes[k, NEW_LEG])
            code = self._codes[i, REASON_CODE]
            if code == PERSISTENT:
                j = int(self._codes[i, REASON_JOINT])
                self.reason[i] = (f'persistent tracking error / torque inconsistent with command '
                                  f'(joint {j + 1}: error {math.degrees(self._legs[i, REASON_ERROR]):.1f} deg)')
            else:
                self.reason[i] = 'sensor dropout (NaN/inf)' if code == DROPOUT_NONFINITE else \
                    'sensor dropout (stale values)'
            new.append(LEGS[i])
        return tuple(new)

    def clear(self, legs=None):
        idx = range(6) if legs is None else [LEGS.index(l) for l in legs]
        for i in idx:
            self.failed[i] = False
            self._legs[i, SCORE] = 0.0
            self._legs[i, STALE_T] = 0.0
            self.reason[i] = ''
        self._counts[ANY_STALE] = bool(self._legs[:, STALE_T].any() or self._legs[:, STALE_CMD].any())

    def note_late_sample(self):
        """The next sample is late: answered well after its stamp (the caller knows, e.g. from its clock)."""
        self._counts[LATE] = 1

    def note_sample_lag(self, lag_s: float):
        """The next sample is handled ``lag_s`` after its stamp (the caller's clock); late above
        ``max_sample_lag_s``."""
        if lag_s > self.p.max_sample_lag_s:
            self._counts[LATE] = 1

    def detected(self) -> Tuple[str, ...]:
        return tuple(l for i, l in enumerate(LEGS) if self.failed[i])

    def update(self, dt: float, sample, cmd, skip=None) -> Tuple[str, ...]:
        """Returns the legs newly declared failed by this sample. ``cmd`` is the JointCommand answering the
        previous sample (None at start); ``skip`` (6,) bool marks legs not to evaluate (already lost)."""
        if not self.p.enabled:
            return ()
        z = self._no_command
        c = (z, z, z, z, z) if cmd is None else tuple(
            float_rows(a) for a in (cmd.position, cmd.velocity, cmd.stiffness, cmd.damping, cmd.torque_ff))
        prm, *state = self.kernel_arrays()
        n_new = failure_step(prm, float(dt), float(sample.stamp_s), float_rows(sample.position),
                             float_rows(sample.velocity), float_rows(sample.effort), cmd is not None, *c,
                             self._no_skip if skip is None else np.asarray(skip, bool), *state)
        return self.newly_failed(n_new) if n_new else ()


def float_rows(a):
    """(6, 3) float64 rows, C-contiguous and writable, without a copy when they already are (one compiled version
    of the kernels: numba compiles another for each array layout, and read-only arrays are one)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=float).reshape(6, 3)
