"""Contact state per leg from the joint-torque-derived foot forces, with hysteresis (thesis sec. 6.3.2).

The thesis uses two torque thresholds: a higher one active in swing that detects the initial contact (and skips
the error-prone touch-down and loading phase), and a lower one active in stance that detects lift-off. Here both
act on the support force f_z (base_link) of each foot, f = -(J^T)^-1 tau, which is the same torque information
expressed in one number per leg, independent of the leg posture.
"""
import numpy as np

from crawler_description.jit import njit


@njit
def contact_hysteresis(forces, thresholds, state):
    """Contact state (6,) bool in place from the foot forces (6, 3): a leg out of contact touches down when its
    f_z exceeds ``thresholds[0]`` (enter), a leg in contact lifts off when it falls to ``thresholds[1]`` (stay) or
    below; NaN (singular leg) = no contact."""
    for i in range(state.shape[0]):
        state[i] = forces[i, 2] > (thresholds[1] if state[i] else thresholds[0])   # NaN > x is False


class ContactDetector:
    """The hysteresis of ``contact_hysteresis`` on its own arrays: ``thresholds`` (enter, stay) [N] and
    ``state`` (changed in place; the estimator's compiled update runs the same kernel on them)."""

    def __init__(self, enter_force_n: float, stay_force_n: float, n_legs: int = 6):
        self.thresholds = np.zeros(2)
        self.set_thresholds(enter_force_n, stay_force_n)
        self.state = np.zeros(n_legs, bool)

    @property
    def enter_force_n(self) -> float:
        return float(self.thresholds[0])

    @property
    def stay_force_n(self) -> float:
        return float(self.thresholds[1])

    def set_thresholds(self, enter_force_n: float, stay_force_n: float):
        self.thresholds[0], self.thresholds[1] = float(enter_force_n), float(stay_force_n)

    def reset(self):
        self.state[:] = False

    def update(self, foot_forces) -> np.ndarray:
        """foot_forces (6, 3) in base_link -> contact (6,) bool (a copy). NaN rows (singular leg) = no contact."""
        contact_hysteresis(np.ascontiguousarray(foot_forces, float), self.thresholds, self.state)
        return self.state.copy()
