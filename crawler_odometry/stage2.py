"""Stage 2: absolute pitch and roll from the joint torques (thesis sec. 6.2.2, eq. 6.12-6.15).

Quasi-static walking: the summed ground reaction force of the stance feet (base_link), f = sum -(J^T)^-1 tau,
balances gravity, so it points along world +z seen from the body.
"""
import math

import numpy as np


def tilt_from_force(f: np.ndarray):
    """Total support force in base_link -> (pitch beta, roll gamma) [rad] (eq. 6.14/6.15)."""
    fx, fy, fz = float(f[0]), float(f[1]), float(f[2])
    gamma = math.atan2(fy, fz)
    beta = math.atan2(-fx, fy * math.sin(gamma) + fz * math.cos(gamma))
    return beta, gamma


class Stage2:
    def __init__(self, cfg: dict, weight_n: float):
        self.weight_n = float(weight_n)
        self.configure(cfg)

    def configure(self, cfg: dict):
        s = cfg['stage2']
        self.min_contacts = int(s['min_contacts'])
        self.min_force_ratio = float(s['min_force_ratio'])
        self.max_force_ratio = float(s['max_force_ratio'])

    def measure(self, foot_forces: np.ndarray, contact: np.ndarray):
        """-> (pitch, roll, total force (3,)) or None when the force cannot be gravity (too few legs, impact)."""
        if np.count_nonzero(contact) < self.min_contacts:
            return None
        f = np.nansum(foot_forces[contact], axis=0)
        ratio = float(np.linalg.norm(f)) / self.weight_n
        if not (self.min_force_ratio <= ratio <= self.max_force_ratio):
            return None
        beta, gamma = tilt_from_force(f)
        return beta, gamma, f
