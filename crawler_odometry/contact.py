"""Contact state per leg from the joint-torque-derived foot forces, with hysteresis (thesis sec. 6.3.2).

The thesis uses two torque thresholds: a higher one active in swing that detects the initial contact (and skips
the error-prone touch-down and loading phase), and a lower one active in stance that detects lift-off. Here both
act on the support force f_z (base_link) of each foot, f = -(J^T)^-1 tau, which is the same torque information
expressed in one number per leg, independent of the leg posture.
"""
import numpy as np


class ContactDetector:
    def __init__(self, enter_force_n: float, stay_force_n: float, n_legs: int = 6):
        self.enter_force_n = float(enter_force_n)
        self.stay_force_n = float(stay_force_n)
        self.state = np.zeros(n_legs, bool)

    def set_thresholds(self, enter_force_n: float, stay_force_n: float):
        self.enter_force_n, self.stay_force_n = float(enter_force_n), float(stay_force_n)

    def reset(self):
        self.state[:] = False

    def update_fz(self, fz) -> list:
        """Support forces f_z of the six feet (floats, NaN = singular leg = no contact) -> contact list of bool.
        The same hysteresis as :meth:`update`, in scalars (the estimator's 1 kHz path)."""
        enter, stay = self.enter_force_n, self.stay_force_n
        before = self.state.tolist()
        out = [f > (stay if s else enter) for f, s in zip(fz, before)]   # NaN > x is False
        if out != before:             # a new array only on a touch-down or lift-off (a list -> array costs 2 us)
            self.state = np.array(out, bool)
        return out

    def update(self, foot_forces: np.ndarray) -> np.ndarray:
        """foot_forces (6, 3) in base_link -> contact (6,) bool. NaN rows (singular leg) = no contact."""
        fz = np.nan_to_num(np.asarray(foot_forces, float)[:, 2], nan=-np.inf)
        threshold = np.where(self.state, self.stay_force_n, self.enter_force_n)
        self.state = fz > threshold
        return self.state.copy()
