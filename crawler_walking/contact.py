"""Contact and collision detection from joint torques (thesis sec. 4.4): no foot sensors, no ground truth.

The walking layer only knows joint angles and the measured joint torques. Two questions are asked per leg, with
thresholds that depend on the leg's state:

* ground support (stance, and the touch-down at the end of a swing): the joint torques are mapped to the ground
  reaction force on the foot, f = -(J^T)^-1 tau (``RobotModel.foot_forces``, eq. 6.12/6.13), and its vertical
  component in base_link is compared with two thresholds: a higher one to detect new support
  (``support_enter_n``) and a lower one to keep it (``support_stay_n``), the hysteresis the thesis also uses for
  its odometry (sec. 6.4). A stance leg that carries more than ``high_load_n`` is flagged ``high_load`` (the
  stretch reflex then reduces its extension).
* collision (swing, armed once the leg has been unloaded for ``arm_time_s`` after lift-off, so the unloading
  of the lift-off is not mistaken for one): a swinging leg carries almost nothing, so the torque of any joint above its own threshold
  (``collision_threshold_nm``, per joint: the distal pair is weaker) or a horizontal foot force above
  ``collision_force_n`` is a collision with an obstacle (the elevator reflex decides what to do with it).

Torques are low-pass filtered (first order, ``filter_time_s``) against the 1 kHz noise of contact impacts.
Near the fully extended singularity the force mapping is undefined; such legs fall back to the torque test.
"""
from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

from crawler_msgs_py.layout import LOST, STANCE, SWING

from .params_section import from_section


@dataclass
class ContactParams:
    support_enter_n: float = 1.5       # vertical foot force to detect ground support (N)
    support_stay_n: float = 0.7        # lower threshold to keep it (hysteresis)
    high_load_n: float = 14.0          # stance load that triggers the stretch-extension reduction
    collision_threshold_nm: Sequence[float] = (0.35, 0.35, 0.25)   # per joint (j1, j2, j3), swing only
    collision_force_n: float = 3.0     # horizontal foot force in swing counted as a collision
    filter_time_s: float = 0.004       # low-pass on the measured torques
    arm_time_s: float = 0.03           # swing: collision detection armed once the leg has been unloaded this long

    @classmethod
    def from_dict(cls, d: Optional[dict]) -> 'ContactParams':
        p = from_section(cls, d, 'contact')
        p.collision_threshold_nm = tuple(float(v) for v in p.collision_threshold_nm)
        if len(p.collision_threshold_nm) != 3:
            raise ValueError('contact.collision_threshold_nm: expected 3 values (j1, j2, j3)')
        if not 0.0 < p.support_stay_n <= p.support_enter_n:
            raise ValueError('contact: need 0 < support_stay_n <= support_enter_n')
        return p


class ContactState:
    """Result of one ``ContactDetector.update``: support, collision, high_load (6,) bool arrays and the
    estimated ground reaction force on each foot, ``force`` (6, 3) in base_link (N), built on first access
    (the walking layer's step does not read it; issue 7)."""
    __slots__ = ('support', 'collision', 'high_load', '_force', '_force_rows')

    def __init__(self, support, collision, high_load, force=None, force_rows=None):
        self.support = support
        self.collision = collision
        self.high_load = high_load
        self._force = force
        self._force_rows = force_rows

    @property
    def force(self) -> np.ndarray:
        if self._force is None:
            self._force = np.array(self._force_rows, float).reshape(6, 3)
        return self._force

    def __repr__(self):
        return (f'ContactState(support={self.support}, collision={self.collision}, high_load={self.high_load}, '
                f'force={self.force})')


class ContactDetector:
    def __init__(self, model, params: ContactParams = None):
        self.model = model
        self.p = params or ContactParams()
        self._thr = np.asarray(self.p.collision_threshold_nm, float)
        self._thr_f = tuple(float(v) for v in self._thr)
        self.reset()

    def reset(self):
        self._tau = None                       # filtered torques, 6 lists of 3 floats
        self.support = np.zeros(6, bool)
        self._support = [False] * 6
        self._prev_phase = [STANCE] * 6
        self._quiet_t = [0.0] * 6
        self._armed = [False] * 6
        self.state = ContactState(np.zeros(6, bool), np.zeros(6, bool), np.zeros(6, bool), np.zeros((6, 3)))

    def update(self, q: np.ndarray, tau: np.ndarray, phase: np.ndarray, dt_s: float) -> ContactState:
        """q, tau (6, 3) measured; phase (6,) 0 stance / 1 swing / 2 lost (the walking layer's own state)."""
        # One scalar pass over the legs (issue 7: numpy calls on (6, 3) arrays cost more than the arithmetic).
        p = self.p
        isfin = math.isfinite
        ql = np.asarray(q, float).tolist()
        tl = np.asarray(tau, float).tolist()
        ph = np.asarray(phase).tolist()
        finite = [True] * 6
        for i in range(6):
            qi, ti = ql[i], tl[i]
            # NaN/inf in either propagates into the sum
            if not (isfin(ti[0] + qi[0]) and isfin(ti[1] + qi[1]) and isfin(ti[2] + qi[2])):
                finite[i] = False
                tl[i] = [0.0, 0.0, 0.0]
                ql[i] = [0.0, 0.0, 0.0]
        if self._tau is None:
            ft = self._tau = [list(r) for r in tl]
        else:
            a = 1.0 if p.filter_time_s <= 0 else min(1.0, dt_s / p.filter_time_s)
            ft = self._tau
            for fi, ti in zip(ft, tl):
                fi[0] += a * (ti[0] - fi[0])
                fi[1] += a * (ti[1] - fi[1])
                fi[2] += a * (ti[2] - fi[2])
        f = self.model.foot_forces(np.array(ql), np.array(ft)).tolist()
        thr0, thr1, thr2 = self._thr_f
        stay, enter, cforce, high_n, arm_t = (p.support_stay_n, p.support_enter_n, p.collision_force_n,
                                              p.high_load_n, p.arm_time_s)
        support, collision, high = [False] * 6, [False] * 6, [False] * 6
        forces = []
        prev_support, quiet_t, armed, prev_phase = self._support, self._quiet_t, self._armed, self._prev_phase
        for i in range(6):
            fx, fy, fz = f[i]
            # singular (fully extended) legs: torque test only
            if not isfin(fx):
                fx = 0.0
            if not isfin(fy):
                fy = 0.0
            if not isfin(fz):
                fz = 0.0
            forces.append((fx, fy, fz))
            # Hysteresis: a leg already supported keeps support down to the lower threshold.
            sup = fz > (stay if prev_support[i] else enter) and finite[i]
            # A leg that has just lifted off still unloads: collisions count only after it was quiet once.
            phi = ph[i]
            swing = phi == SWING
            if swing:       # the load test matters only in swing (collision, quiet time)
                t0, t1, t2 = ft[i]
                loaded = abs(t0) > thr0 or abs(t1) > thr1 or abs(t2) > thr2 or math.hypot(fx, fy) > cforce
            else:
                loaded = False
            if swing and prev_phase[i] != SWING:
                quiet_t[i] = 0.0
                armed[i] = False
            elif not swing:
                armed[i] = False
            if swing and not loaded and fz < stay:
                quiet_t[i] = quiet_t[i] + dt_s
            elif not armed[i]:
                quiet_t[i] = 0.0
            if swing and quiet_t[i] >= arm_t:
                armed[i] = True
            collision[i] = swing and armed[i] and finite[i] and loaded
            high[i] = phi == STANCE and fz > high_n
            support[i] = sup and phi != LOST
        self._prev_phase = ph
        self._support = support
        self.support = np.array(support)
        self.state = ContactState(self.support, np.array(collision), np.array(high), force_rows=forces)
        return self.state

    @property
    def armed(self) -> np.ndarray:
        """(6,) bool: collision detection armed (swinging legs unloaded for arm_time_s)."""
        return np.array(self._armed)
