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
  A leg still loaded ``loaded_swing_arm_s`` after lift-off did not lift its foot (measured: the middle legs at
  the edge of an 8 cm step down, body pitched 15-20 deg, drag the foot over the upper plane through the whole
  swing); detection is then armed too, so that load counts as the collision it is (0 = off).

Torques are low-pass filtered (first order, ``filter_time_s``) against the 1 kHz noise of contact impacts.
Near the fully extended singularity the force mapping is undefined; such legs fall back to the torque test.
"""
from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

from crawler_description.fast import foot_force_at
from crawler_description.jit import njit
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
    loaded_swing_arm_s: float = 0.15   # ... or once it has swung this long without unloading (0 = off)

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
    estimated ground reaction force on each foot, ``force`` (6, 3) in base_link (N)."""
    __slots__ = ('support', 'collision', 'high_load', 'force')

    def __init__(self, support, collision, high_load, force):
        self.support = support
        self.collision = collision
        self.high_load = high_load
        self.force = force

    def __repr__(self):
        return (f'ContactState(support={self.support}, collision={self.collision}, high_load={self.high_load}, '
                f'force={self.force})')


@njit
def contact_step(frame0_to_body, hips, lengths, q, tau, phase, dt, thresholds, joint_thresholds, filtered,
                 first, prev_support, prev_phase, timers, armed, support, collision, high_load, force):
    """One detection step of the six legs (see the module docstring). ``thresholds`` = (support_enter_n,
    support_stay_n, high_load_n, collision_force_n, filter_time_s, arm_time_s, loaded_swing_arm_s),
    ``joint_thresholds`` (3,) the collision torques. State arrays: ``filtered`` torques (6, 3), ``prev_support``,
    ``prev_phase``, ``armed`` (6,), ``timers`` (2, 6) (quiet time, time since lift-off), updated in place;
    results into ``support``, ``collision``, ``high_load`` (6,)
    and ``force`` (6, 3) (foot forces, 0 where singular or not finite)."""
    enter, stay, high_n, collision_force, filter_time, arm_time = (thresholds[0], thresholds[1], thresholds[2],
                                                                   thresholds[3], thresholds[4], thresholds[5])
    loaded_arm = thresholds[6]
    quiet_t, swing_t = timers[0], timers[1]
    a = 1.0 if (first or filter_time <= 0) else min(1.0, dt / filter_time)
    for i in range(6):
        finite = True
        for k in range(3):
            if not math.isfinite(tau[i, k] + q[i, k]):
                finite = False
        for k in range(3):
            t = tau[i, k] if finite else 0.0
            filtered[i, k] = t if first else filtered[i, k] + a * (t - filtered[i, k])
        if finite:
            fx, fy, fz = foot_force_at(frame0_to_body, hips, lengths, i, q[i, 0], q[i, 1], q[i, 2],
                                       filtered[i, 0], filtered[i, 1], filtered[i, 2])
        else:
            fx, fy, fz = foot_force_at(frame0_to_body, hips, lengths, i, 0.0, 0.0, 0.0,
                                       filtered[i, 0], filtered[i, 1], filtered[i, 2])
        # singular (fully extended) legs: torque test only
        fx = fx if math.isfinite(fx) else 0.0
        fy = fy if math.isfinite(fy) else 0.0
        fz = fz if math.isfinite(fz) else 0.0
        force[i, 0], force[i, 1], force[i, 2] = fx, fy, fz
        # Hysteresis: a leg already supported keeps support down to the lower threshold.
        supported = fz > (stay if prev_support[i] else enter) and finite
        swing = phase[i] == SWING
        loaded = False
        if swing:        # the load test matters only in swing (collision, quiet time)
            loaded = (abs(filtered[i, 0]) > joint_thresholds[0] or abs(filtered[i, 1]) > joint_thresholds[1]
                      or abs(filtered[i, 2]) > joint_thresholds[2] or math.hypot(fx, fy) > collision_force)
        # A leg that has just lifted off still unloads: collisions count only after it was quiet once.
        if swing and prev_phase[i] != SWING:
            quiet_t[i] = 0.0
            swing_t[i] = 0.0
            armed[i] = False
        elif not swing:
            armed[i] = False
        if swing and not loaded and fz < stay:
            quiet_t[i] += dt
        elif not armed[i]:
            quiet_t[i] = 0.0
        if swing:
            swing_t[i] += dt
        if swing and (quiet_t[i] >= arm_time or (loaded_arm > 0.0 and swing_t[i] >= loaded_arm)):
            armed[i] = True
        collision[i] = swing and armed[i] and finite and loaded
        high_load[i] = phase[i] == STANCE and fz > high_n
        support[i] = supported and phase[i] != LOST
        prev_support[i] = support[i]
        prev_phase[i] = phase[i]


class ContactDetector:
    """Contact and collision detection of the six legs (``contact_step``), with its filter and arming state."""

    def __init__(self, model, params: ContactParams = None):
        self.model = model
        self.p = params or ContactParams()
        p = self.p
        self._thresholds = np.array([p.support_enter_n, p.support_stay_n, p.high_load_n, p.collision_force_n,
                                     p.filter_time_s, p.arm_time_s, p.loaded_swing_arm_s], float)
        self._joint_thresholds = np.asarray(p.collision_threshold_nm, float)
        self.reset()

    def reset(self):
        # state and results in few arrays (each array a compiled call takes costs its unboxing): rows (6, 3)
        # filtered torques, foot forces; flags (6,) previous support, armed; results (6,) support, collision,
        # high load
        self._rows = np.zeros((2, 6, 3))
        self._flags = np.zeros((2, 6), bool)
        self._results = np.zeros((3, 6), bool)
        self._first = np.ones(1, bool)
        self._prev_phase = np.full(6, STANCE, np.int64)
        self._timers = np.zeros((2, 6))      # quiet time, time since lift-off
        self._filtered, self.force = self._rows
        self._prev_support, self._armed = self._flags
        # results of the last step, written in place by the kernel
        self.support, self.collision, self.high_load = self._results

    def kernel_arrays(self) -> tuple:
        """(thresholds, joint_thresholds, rows (filtered, force), first (1,), flags (prev_support, armed),
        prev_phase, timers (quiet time, time since lift-off), results (support, collision, high_load)): this
        detector's state for ``contact_step``
        (``first[0]`` as the scalar), for a caller that runs the kernel inside its own."""
        return (self._thresholds, self._joint_thresholds, self._rows, self._first, self._flags, self._prev_phase,
                self._timers, self._results)

    @property
    def state(self) -> ContactState:
        """The results of the last step (copies)."""
        return ContactState(self.support.copy(), self.collision.copy(), self.high_load.copy(), self.force.copy())

    def update(self, q: np.ndarray, tau: np.ndarray, phase: np.ndarray, dt_s: float) -> ContactState:
        """q, tau (6, 3) measured; phase (6,) 0 stance / 1 swing / 2 lost (the walking layer's own state)."""
        g = self.model.geometry
        contact_step(g.frame0_to_body, g.hips, g.lengths, np.asarray(q, float), np.asarray(tau, float),
                     np.asarray(phase, np.int64), float(dt_s), self._thresholds, self._joint_thresholds,
                     self._filtered, bool(self._first[0]), self._prev_support, self._prev_phase, self._timers,
                     self._armed, self.support, self.collision, self.high_load, self.force)
        self._first[0] = False
        return self.state

    @property
    def armed(self) -> np.ndarray:
        """(6,) bool: collision detection armed (swinging legs unloaded for arm_time_s)."""
        return self._armed.copy()
