"""Stage 2: absolute pitch and roll from the joint torques (thesis sec. 6.2.2, eq. 6.12-6.15).

Quasi-static walking: the summed ground reaction force of the stance feet (base_link), f = sum -(J^T)^-1 tau,
balances gravity, so it points along world +z seen from the body.
"""
import math

import numpy as np

from crawler_description.jit import njit


@njit
def _tilt_of(fx, fy, fz):
    """Total support force (fx, fy, fz) in base_link -> (pitch beta, roll gamma) (eq. 6.14/6.15)."""
    gamma = math.atan2(fy, fz)
    return math.atan2(-fx, fy * math.sin(gamma) + fz * math.cos(gamma)), gamma


def tilt_from_force(f: np.ndarray):
    """Total support force in base_link -> (pitch beta, roll gamma) [rad] (eq. 6.14/6.15)."""
    beta, gamma = _tilt_of(float(f[0]), float(f[1]), float(f[2]))
    return float(beta), float(gamma)


class Stage2:
    def __init__(self, cfg: dict, weight_n: float):
        self.weight_n = float(weight_n)
        self._exclude_key, self._exclude = (), _NO_LEG    # the last ``exclude`` list and its array
        self.configure(cfg)

    def configure(self, cfg: dict):
        s = cfg['stage2']
        self.min_contacts = int(s['min_contacts'])
        self.min_force_ratio = float(s['min_force_ratio'])
        self.max_force_ratio = float(s['max_force_ratio'])
        self.support_force_n = float(s.get('support_force_n', 0.0))
        # the constants of ``support_tilt`` as one array (the estimator's compiled update passes it on)
        self.params = np.array((self.support_force_n, self.min_contacts, self.weight_n, self.min_force_ratio,
                                self.max_force_ratio), float)

    def measure(self, foot_forces, contact, exclude=None):
        """-> (pitch, roll, total force (3,)) or None when the force cannot be gravity (too few legs, impact).

        foot_forces (6, 3) and contact (6,) bool, as arrays or lists.
        With ``support_force_n`` > 0 the legs whose support force f_z exceeds it are summed instead of the
        stance legs of the contact detector: a leg loading or unloading below the (higher) contact thresholds
        still carries part of the weight, and its missing, partly horizontal, force would tilt the sum.
        ``exclude`` (6,) bool, optional: legs left out whatever their force (lost legs)."""
        forces = foot_forces if isinstance(foot_forces, np.ndarray) else np.array(foot_forces, float)
        contact = contact if isinstance(contact, np.ndarray) else np.array(contact, np.bool_)
        if exclude is None:
            exclude = _NO_LEG
        elif not isinstance(exclude, np.ndarray):
            key = tuple(exclude)      # the lost legs rarely change: convert the list only when it does
            if key != self._exclude_key:
                self._exclude_key, self._exclude = key, np.array(key, np.bool_)
            exclude = self._exclude
        ok, beta, gamma, fx, fy, fz = support_tilt(forces, contact, exclude, True, self.params)
        return (beta, gamma, np.array((fx, fy, fz))) if ok else None


_NO_LEG = np.zeros(6, np.bool_)


# the entries of ``Stage2.params``
SUPPORT_FORCE_N, MIN_CONTACTS, WEIGHT_N, MIN_FORCE_RATIO, MAX_FORCE_RATIO = range(5)


@njit
def force_ratio(fx, fy, fz, weight_n):
    """|f| / weight of a total support force: the gate of ``support_tilt`` and the weight of its measurement in
    stage 3 (``stage3.measurement_noise``)."""
    return math.sqrt(fx * fx + fy * fy + fz * fz) / weight_n


@njit
def support_tilt(forces, contact, exclude, use_exclude, params):
    """``Stage2.measure`` as a kernel -> (ok, pitch, roll, fx, fy, fz): the sum of the forces (6, 3) of the legs in
    ``contact`` (or, with ``support_force_n`` > 0, of those whose f_z exceeds it) not in ``exclude`` (when
    ``use_exclude``), NaN entries counted as 0 (numpy nansum); ok = at least ``min_contacts`` legs and
    |f| / weight within the ratio bounds. ``params``: ``Stage2.params``."""
    support_force_n, min_contacts, weight_n = params[SUPPORT_FORCE_N], params[MIN_CONTACTS], params[WEIGHT_N]
    min_force_ratio, max_force_ratio = params[MIN_FORCE_RATIO], params[MAX_FORCE_RATIO]
    fx = fy = fz = 0.0
    n = 0
    for i in range(forces.shape[0]):
        use = forces[i, 2] > support_force_n if support_force_n > 0.0 else contact[i]    # NaN > x is False
        if not use or (use_exclude and exclude[i]):
            continue
        n += 1
        x, y, z = forces[i, 0], forces[i, 1], forces[i, 2]
        if x == x:
            fx += x
        if y == y:
            fy += y
        if z == z:
            fz += z
    if n < min_contacts:
        return False, 0.0, 0.0, fx, fy, fz
    ratio = force_ratio(fx, fy, fz, weight_n)
    if not (min_force_ratio <= ratio <= max_force_ratio):
        return False, 0.0, 0.0, fx, fy, fz
    beta, gamma = _tilt_of(fx, fy, fz)
    return True, beta, gamma, fx, fy, fz


class LegGravity:
    """Joint torques that hold the leg links against gravity, to subtract before f = -(J^T)^-1 tau.

    The measured joint torque of a stance leg is -J^T f plus the torque carrying the leg's own links; the
    latter, mapped through (J^T)^-1, looks like a foot force that is not vertical and biases the tilt of eq.
    6.14/6.15 (and the contact forces of swing legs). Links as in robot.yaml / the URDF: proximal l1, medial
    l2, distal l3 with their masses at the link midpoints, in the planar chain of angles th2, th2 + th3,
    th2 + 2 th3 (distal coupled to medial), swung by th1 about z of frame 0.
    """

    def __init__(self, model, gravity=9.81):
        m1, m2, m3 = (float(v) for v in model.leg_link_masses)
        l1, l2, l3 = model.l1, model.l2, model.l3
        # Mass-weighted lever arms of the three chain angles (sum over the links' midpoints).
        self.A = np.array([m1 * l1 / 2 + (m2 + m3) * l1, m2 * l2 / 2 + m3 * l2, m3 * l3 / 2]) * gravity
        self.c3 = np.array([0.0, 1.0, 2.0])          # d(phi_i)/d(th3)
        self.M0 = np.einsum('lij,jk->lik', model.R_body_B, model.R_B0)   # frame 0 -> base_link

    def torques(self, q: np.ndarray, up_body: np.ndarray) -> np.ndarray:
        """(6, 3) drive torques holding the links, q (6, 3), up_body = world up in base_link (3,)."""
        up0 = np.einsum('lji,j->li', self.M0, up_body)                 # up in each leg's frame 0
        t1, t2, t3 = q[:, 0], q[:, 1], q[:, 2]
        phi = t2[:, None] + self.c3[None, :] * t3[:, None]            # (6, 3)
        c, s = np.cos(phi), np.sin(phi)
        X = c @ self.A
        dX2, dZ2 = -(s @ self.A), c @ self.A
        dX3, dZ3 = -(s @ (self.A * self.c3)), c @ (self.A * self.c3)
        c1, s1 = np.cos(t1), np.sin(t1)
        tau = np.empty((len(q), 3))
        tau[:, 0] = -s1 * X * up0[:, 0] + c1 * X * up0[:, 1]
        tau[:, 1] = c1 * dX2 * up0[:, 0] + s1 * dX2 * up0[:, 1] + dZ2 * up0[:, 2]
        tau[:, 2] = c1 * dX3 * up0[:, 0] + s1 * dX3 * up0[:, 1] + dZ3 * up0[:, 2]
        return tau
