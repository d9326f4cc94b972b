"""Contact state per leg from the joint-torque-derived foot forces, with hysteresis (thesis sec. 6.3.2), and the
legs whose foot is no point contact.

The thesis uses two torque thresholds: a higher one active in swing that detects the initial contact (and skips
the error-prone touch-down and loading phase), and a lower one active in stance that detects lift-off. Here both
act on the support force f_z (base_link) of each foot, f = -(J^T)^-1 tau, which is the same torque information
expressed in one number per leg, independent of the leg posture.

A loaded leg is not always standing on its foot sphere: the distal link is as thick as the foot, so when the
link lies flatter than some angle to the ground its side touches first and carries the load, with the sphere
just above the floor. The torques then read like stance (the force is real), but the foot centre is no fixed
point over the contact: the link pivots about the rim of its end instead of rolling on the sphere, so the foot
centre rises and falls with the link angle. Measured on the emulator (limp_leg_1, the hind leg beside the limp
one, 21 % of the samples after the fault): distal link 14 deg (median) below horizontal, its end's rim on the floor, the sphere
0.75 mm above it, f_z 10.2 N (9.7 N in true stance). PyBullet turns the 8 mm link cylinder into a convex hull
with a 1 mm collision margin, so there the rim touches before the 8 mm sphere below 27 deg (9 cos a > 8).
``flat_distal_links`` finds such legs from the joint angles and the ground normal (or the estimate's up); the
fit leaves them out when ``contact.min_distal_inclination_deg`` > 0. Off by default: on the suite's tuning half
no angle helped (limp_leg_0 5.05 % off, 5.01 at 20 deg, 5.3-6.6 at 15 / 24 / 35; fig_6_12_0 1.92 -> 2.42 % at 20).
"""
import math

import numpy as np

from crawler_description.jit import njit

# ContactDetector.thresholds: enter, stay [N], then the sine of the smallest distal-link inclination (0 = off)
THRESHOLD_ENTER, THRESHOLD_STAY, THRESHOLD_DISTAL_SIN = range(3)
THRESHOLD_COUNT = 3


@njit
def contact_hysteresis(forces, thresholds, state):
    """Contact state (6,) bool in place from the foot forces (6, 3): a leg out of contact touches down when its
    f_z exceeds ``thresholds[0]`` (enter), a leg in contact lifts off when it falls to ``thresholds[1]`` (stay) or
    below; NaN (singular leg) = no contact."""
    for i in range(state.shape[0]):
        state[i] = forces[i, 2] > (thresholds[1] if state[i] else thresholds[0])   # NaN > x is False


@njit
def flat_distal_links(frame0_to_body, q, up, thresholds, flat):
    """flat (6,) bool in place: the distal link of the leg at joint angles ``q`` (6, 3) descends towards its foot
    by less than the inclination of ``thresholds[THRESHOLD_DISTAL_SIN]`` (its sine; 0 = never) against the plane
    normal to ``up`` (3,, base_link), or rises towards it: its side, not the foot sphere, may touch the ground.
    The distal link turns with th2 + 2 th3 (the 1:1 coupling) in the leg plane of th1 (eq. 3.6). NaN: not flat."""
    min_sin = thresholds[THRESHOLD_DISTAL_SIN]
    for i in range(flat.shape[0]):
        if not min_sin > 0.0:
            flat[i] = False
            continue
        c1, s1 = math.cos(q[i, 0]), math.sin(q[i, 0])
        a = q[i, 1] + 2.0 * q[i, 2]
        cC, sC = math.cos(a), math.sin(a)
        d0, d1, d2 = c1 * cC, s1 * cC, sC       # knee -> foot in frame 0
        M = frame0_to_body[i]
        rise = 0.0
        for k in range(3):
            rise += up[k] * (M[k, 0] * d0 + M[k, 1] * d1 + M[k, 2] * d2)
        flat[i] = rise > -min_sin               # NaN > x is False


class ContactDetector:
    """The hysteresis of ``contact_hysteresis`` on its own arrays: ``thresholds`` (enter, stay [N], the sine of the
    smallest distal-link inclination of a fit foot: ``THRESHOLD_*``) and ``state`` (changed in place; the
    estimator's compiled update runs the same kernels on them)."""

    def __init__(self, enter_force_n: float, stay_force_n: float, n_legs: int = 6,
                 min_distal_inclination_deg: float = 0.0):
        self.thresholds = np.zeros(THRESHOLD_COUNT)
        self.set_thresholds(enter_force_n, stay_force_n, min_distal_inclination_deg)
        self.state = np.zeros(n_legs, bool)

    @property
    def enter_force_n(self) -> float:
        return float(self.thresholds[THRESHOLD_ENTER])

    @property
    def stay_force_n(self) -> float:
        return float(self.thresholds[THRESHOLD_STAY])

    @property
    def min_distal_inclination_deg(self) -> float:
        return math.degrees(math.asin(float(self.thresholds[THRESHOLD_DISTAL_SIN])))

    def set_thresholds(self, enter_force_n: float, stay_force_n: float, min_distal_inclination_deg: float = 0.0):
        self.thresholds[THRESHOLD_ENTER], self.thresholds[THRESHOLD_STAY] = float(enter_force_n), float(stay_force_n)
        self.thresholds[THRESHOLD_DISTAL_SIN] = math.sin(math.radians(float(min_distal_inclination_deg)))

    def reset(self):
        self.state[:] = False

    def update(self, foot_forces) -> np.ndarray:
        """foot_forces (6, 3) in base_link -> contact (6,) bool (a copy). NaN rows (singular leg) = no contact."""
        contact_hysteresis(np.ascontiguousarray(foot_forces, float), self.thresholds, self.state)
        return self.state.copy()

    def flat_distal_links(self, model, q, up) -> np.ndarray:
        """Joint angles q (6, 3) and world up (or the ground normal) in base_link (3,) -> (6,) bool: the legs
        whose distal link lies flatter than ``min_distal_inclination_deg`` (``flat_distal_links``)."""
        flat = np.zeros(self.state.shape[0], np.bool_)
        flat_distal_links(model.geometry.frame0_to_body, np.ascontiguousarray(q, float).reshape(-1, 3),
                          np.ascontiguousarray(up, float).reshape(3), self.thresholds, flat)
        return flat
