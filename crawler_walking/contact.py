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
from dataclasses import dataclass, fields
from typing import Optional, Sequence

import numpy as np

STANCE, SWING, LOST = 0, 1, 2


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
        d = dict(d or {})
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f'contact: unknown parameter(s) {sorted(unknown)}')
        p = cls(**d)
        p.collision_threshold_nm = tuple(float(v) for v in p.collision_threshold_nm)
        if len(p.collision_threshold_nm) != 3:
            raise ValueError('contact.collision_threshold_nm: expected 3 values (j1, j2, j3)')
        if not 0.0 < p.support_stay_n <= p.support_enter_n:
            raise ValueError('contact: need 0 < support_stay_n <= support_enter_n')
        return p


@dataclass
class ContactState:
    support: np.ndarray      # (6,) bool: ground support detected
    collision: np.ndarray    # (6,) bool: unexpected load in swing
    high_load: np.ndarray    # (6,) bool: stance load above high_load_n
    force: np.ndarray        # (6, 3) estimated ground reaction force on each foot, base_link (N)


class ContactDetector:
    def __init__(self, model, params: ContactParams = None):
        self.model = model
        self.p = params or ContactParams()
        self._thr = np.asarray(self.p.collision_threshold_nm, float)
        self.reset()

    def reset(self):
        self._tau = None
        self.support = np.zeros(6, bool)
        self._prev_phase = np.zeros(6, int)
        self._quiet_t = np.zeros(6)
        self.armed = np.zeros(6, bool)
        self.state = ContactState(np.zeros(6, bool), np.zeros(6, bool), np.zeros(6, bool), np.zeros((6, 3)))

    def update(self, q: np.ndarray, tau: np.ndarray, phase: np.ndarray, dt_s: float) -> ContactState:
        """q, tau (6, 3) measured; phase (6,) 0 stance / 1 swing / 2 lost (the walking layer's own state)."""
        tau = np.asarray(tau, float)
        finite = np.isfinite(tau + q).all(axis=1)       # NaN/inf in either propagates into the sum
        if not finite.all():
            tau = np.where(finite[:, None], tau, 0.0)
            q = np.where(finite[:, None], q, 0.0)
        if self._tau is None:
            self._tau = tau.copy()
        else:
            a = 1.0 if self.p.filter_time_s <= 0 else min(1.0, dt_s / self.p.filter_time_s)
            self._tau += a * (tau - self._tau)
        f = self.model.foot_forces(q, self._tau)
        f = np.where(np.isfinite(f), f, 0.0)      # singular (fully extended) legs: torque test only
        fz = f[:, 2]
        # Hysteresis: a leg already supported keeps support down to the lower threshold.
        thr = np.where(self.support, self.p.support_stay_n, self.p.support_enter_n)
        support = (fz > thr) & finite
        over = np.any(np.abs(self._tau) > self._thr, axis=1)
        horiz = np.hypot(f[:, 0], f[:, 1]) > self.p.collision_force_n
        loaded = over | horiz
        # A leg that has just lifted off still unloads: collisions count only after it was quiet once.
        swing = phase == SWING
        started = swing & (self._prev_phase != SWING)
        self._quiet_t[started] = 0.0
        self.armed[started | ~swing] = False
        quiet = swing & ~loaded & (fz < self.p.support_stay_n)
        self._quiet_t = np.where(quiet, self._quiet_t + dt_s, np.where(self.armed, self._quiet_t, 0.0))
        self.armed |= swing & (self._quiet_t >= self.p.arm_time_s)
        self._prev_phase = np.asarray(phase).copy()
        collision = swing & self.armed & finite & loaded
        high = (phase == STANCE) & (fz > self.p.high_load_n)
        support &= phase != LOST
        self.support = support
        self.state = ContactState(support, collision, high, f)
        return self.state
