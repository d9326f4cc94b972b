"""DLR Crawler robot model: geometry, forward/inverse kinematics and Jacobians of the legs (thesis sec. 3.3/3.4).

Frames (REP-103): ``base_link`` x forward, y left, z up, origin at the centre of the common plane of the
proximal joints (the hip plane). Each leg has a base frame B at its proximal joint, parallel to the hip plane,
rotated about z so that the fully extended leg points along -y of B (Table 3.2: the 15 deg downward tilt is in
the DH row B->0). Joint angles th1, th2, th3 are the thesis' (th1 > 0 swings the foot towards -x of B, th2 > 0
lowers it, th3 > 0 flexes it; the distal joint follows th3 1:1).

All functions are vectorised: ``q`` has shape (..., 3) per leg or (6, 3) for the robot, positions (..., 3).
"""
from dataclasses import dataclass, field

import numpy as np


LEGS = ('L1', 'L2', 'L3', 'R1', 'R2', 'R3')


def _dh(phi, a, theta, d):
    """Craig's modified DH transform (eq. 3.5)."""
    c, s = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0, a],
                     [ca * s, ca * c, -sa, -d * sa],
                     [sa * s, sa * c, ca, d * ca],
                     [0.0, 0.0, 0.0, 1.0]])


@dataclass
class IKResult:
    q: np.ndarray            # (..., 3) joint angles, always inside the joint ranges
    reachable: np.ndarray    # (...,) bool: target reachable by the leg geometry and inside the joint ranges
    error_m: np.ndarray      # (...,) distance between the target and FK(q)


@dataclass
class RobotModel:
    """Parameters of params/robot.yaml (key ``robot``) and the kinematics built on them."""
    params: dict = field(repr=False)

    def __post_init__(self):
        p = self.params
        self.l1, self.l2, self.l3 = float(p['l1_m']), float(p['l2_m']), float(p['l3_m'])
        self.q_min = np.deg2rad(np.asarray(p['joint_min_deg'], float))
        self.q_max = np.deg2rad(np.asarray(p['joint_max_deg'], float))
        self.alpha_leg = np.deg2rad(float(p['alpha_leg_deg']))
        self.beta_leg = np.deg2rad(float(p['beta_leg_deg']))
        self.stiffness_low = np.asarray(p['stiffness_low_nm_per_rad'], float)
        self.stiffness_high = np.asarray(p['stiffness_high_nm_per_rad'], float)
        self.damping = np.asarray(p['damping_nms_per_rad'], float)
        self.max_joint_torque = np.asarray(p['max_joint_torque_nm'], float)
        self.nominal_body_height = float(p['nominal_body_height_m'])
        self.nominal_foot_reach = float(p['nominal_foot_reach_m'])
        self.body_mass = float(p['body_mass_kg'])
        self.leg_link_masses = np.asarray(p['leg_link_masses_kg'], float)
        self.total_mass = self.body_mass + len(LEGS) * float(self.leg_link_masses.sum())
        # Row B->0 of Table 3.2: rotation (15/180 + 1) pi about x, then pi/2 about z; no translation.
        self.R_B0 = _dh(np.pi + self.alpha_leg, 0.0, np.pi / 2, 0.0)[:3, :3]
        lb, bb1, bb2 = float(p['lb_m']), float(p['bb1_m']), float(p['bb2_m'])
        # Yaw of B about body z: the extended leg (-y of B) points outwards, front/hind legs at beta_leg to
        # the body xz-plane (R1: 90 deg - beta, i.e. 40 deg).
        yaw_fh = np.pi / 2 - self.beta_leg
        base = {'L1': ((lb / 2, bb2 / 2), np.pi - yaw_fh), 'L2': ((0.0, bb1 / 2), np.pi),
                'L3': ((-lb / 2, bb2 / 2), -np.pi + yaw_fh), 'R1': ((lb / 2, -bb2 / 2), yaw_fh),
                'R2': ((0.0, -bb1 / 2), 0.0), 'R3': ((-lb / 2, -bb2 / 2), -yaw_fh)}
        self.hip_positions = np.array([[base[l][0][0], base[l][0][1], 0.0] for l in LEGS])
        self.hip_yaws = np.array([base[l][1] for l in LEGS])
        c, s = np.cos(self.hip_yaws), np.sin(self.hip_yaws)
        self.R_body_B = np.zeros((6, 3, 3))
        self.R_body_B[:, 0, 0], self.R_body_B[:, 0, 1] = c, -s
        self.R_body_B[:, 1, 0], self.R_body_B[:, 1, 1] = s, c
        self.R_body_B[:, 2, 2] = 1.0
        self._R_B_body = np.ascontiguousarray(np.swapaxes(self.R_body_B, 1, 2))
        # Planar reach limits of the l1-l2-l3 chain (th3 in [0, th3_max]), for out-of-reach clamping.
        self._r_max = self._planar_reach(max(0.0, self.q_min[2]))
        self._r_min = self._planar_reach(self.q_max[2])

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_yaml(cls, path=None, overrides: dict = None, layers=()) -> 'RobotModel':
        """Load ``robot.*`` from a ROS 2 parameter file (default: params/robot.yaml), then the (values, source)
        ``layers`` and ``overrides`` (``{'l1_m': 0.08}``) on top; every value checked against
        ``robot_params.ROBOT_SCHEMA`` (ParameterError naming the key and the file)."""
        from .robot_params import robot_params
        extra = [({'robot': dict(overrides)}, 'robot overrides')] if overrides else []
        return cls(robot_params(list(layers) + extra, path=path))

    # ------------------------------------------------------------------ leg base frames
    def leg_index(self, leg: str) -> int:
        try:
            return LEGS.index(leg)
        except ValueError:
            raise ValueError(f'unknown leg {leg!r}, expected one of {", ".join(LEGS)}') from None

    def leg_base_pose(self, leg: str):
        """(position (3,), rotation (3, 3)) of the leg base frame B in base_link."""
        i = self.leg_index(leg)
        return self.hip_positions[i].copy(), self.R_body_B[i].copy()

    def b_to_body(self, p_B: np.ndarray) -> np.ndarray:
        """(6, 3) points in each leg's B frame -> base_link."""
        return self.hip_positions + np.matmul(self.R_body_B, p_B[..., None])[..., 0]

    def body_to_b(self, p_body: np.ndarray) -> np.ndarray:
        """(6, 3) points in base_link -> each leg's B frame."""
        return np.matmul(self._R_B_body, (p_body - self.hip_positions)[..., None])[..., 0]

    # ------------------------------------------------------------------ kinematics in B
    def _planar(self, t2, t3):
        l1, l2, l3 = self.l1, self.l2, self.l3
        a2, a23, a223 = t2, t2 + t3, t2 + 2 * t3
        X = l1 * np.cos(a2) + l2 * np.cos(a23) + l3 * np.cos(a223)
        Z = l1 * np.sin(a2) + l2 * np.sin(a23) + l3 * np.sin(a223)
        return X, Z

    def _planar_reach(self, t3):
        X, Z = self._planar(0.0, t3)
        return float(np.hypot(X, Z))

    def fk_B(self, q: np.ndarray) -> np.ndarray:
        """Foot position in the leg base frame B (eq. 3.6), q (..., 3) -> (..., 3)."""
        q = np.asarray(q, float)
        t1, t2, t3 = q[..., 0], q[..., 1], q[..., 2]
        X, Z = self._planar(t2, t3)
        p0 = np.stack([np.cos(t1) * X, np.sin(t1) * X, Z], axis=-1)
        return p0 @ self.R_B0.T

    def jacobian_B(self, q: np.ndarray) -> np.ndarray:
        """Leg Jacobian d(p_B)/dq (eq. 3.7), q (..., 3) -> (..., 3, 3)."""
        q = np.asarray(q, float)
        l2, l3 = self.l2, self.l3
        t1, t2, t3 = q[..., 0], q[..., 1], q[..., 2]
        X, Z = self._planar(t2, t3)
        a23, a223 = t2 + t3, t2 + 2 * t3
        dX3 = -(l2 * np.sin(a23) + 2 * l3 * np.sin(a223))
        dZ3 = l2 * np.cos(a23) + 2 * l3 * np.cos(a223)
        c1, s1 = np.cos(t1), np.sin(t1)
        J0 = np.empty(q.shape[:-1] + (3, 3))
        J0[..., 0, 0], J0[..., 1, 0], J0[..., 2, 0] = -s1 * X, c1 * X, 0.0
        J0[..., 0, 1], J0[..., 1, 1], J0[..., 2, 1] = c1 * -Z, s1 * -Z, X
        J0[..., 0, 2], J0[..., 1, 2], J0[..., 2, 2] = c1 * dX3, s1 * dX3, dZ3
        return np.matmul(self.R_B0, J0)

    def ik_B(self, p_B: np.ndarray) -> IKResult:
        """Analytic inverse kinematics (eq. 3.8-3.12) in B, p (..., 3).

        Out-of-reach targets are clamped, never rejected: the target is moved radially (in the leg plane of
        th1) onto the reachable shell, then the angles are saturated to the joint ranges, like the joint
        controller's protective range (sec. 3.2). ``reachable`` says whether that was needed; ``error_m``
        how far the clamped foot is from the target. The flexed branch th3 >= 0 is returned.
        """
        p_B = np.asarray(p_B, float)
        p0 = p_B @ self.R_B0            # R_B0^T p, rows
        x0, y0, z1 = p0[..., 0], p0[..., 1], p0[..., 2]
        t1 = np.arctan2(y0, x0)
        # eq. 3.8 assumes the foot in front of the protraction axis; a strongly depressed leg reaches behind it
        # (negative leg-plane x): take the other atan2 branch so th1 stays near its +-37 deg range
        behind = np.abs(t1) > np.pi / 2
        if behind.any():
            t1 = np.where(behind, t1 - np.pi * np.sign(t1), t1)
        x1 = np.cos(t1) * x0 + np.sin(t1) * y0
        r = np.hypot(x1, z1)
        r_cl = np.clip(r, self._r_min, self._r_max)
        clamped = r != r_cl
        if clamped.any():               # move the target radially onto the reachable shell
            scale = np.where(r > 1e-12, r_cl / np.maximum(r, 1e-12), 1.0)
            x1, z1 = x1 * scale, z1 * scale
        l1, l2, l3 = self.l1, self.l2, self.l3
        A = l2 * (l1 + l3) / (4 * l1 * l3)
        C = (l1 ** 2 + l2 ** 2 + l3 ** 2 - 2 * l1 * l3 - r_cl * r_cl) / (4 * l1 * l3)
        u = -A + np.sqrt(np.maximum(A * A - C, 0.0))
        t3 = np.arccos(np.clip(u, -1.0, 1.0))
        s3, c3 = np.sin(t3), np.cos(t3)
        t2 = np.arctan2(z1, x1) - np.arctan2(l2 * s3 + 2 * l3 * s3 * c3, l1 + l2 * c3 + l3 * (2 * c3 * c3 - 1))
        q = np.stack([t1, t2, t3], axis=-1)
        q_sat = np.clip(q, self.q_min, self.q_max)
        saturated = np.any(q_sat != q, axis=-1)
        reachable = ~(clamped | saturated)
        if reachable.all():             # exact solution: FK(q) = p up to rounding, skip the check's cost
            err = np.zeros(reachable.shape)
        else:
            err = np.linalg.norm(self.fk_B(q_sat) - p_B, axis=-1)
        return IKResult(q=q_sat, reachable=reachable, error_m=err)

    # ------------------------------------------------------------------ whole robot, base_link
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Foot positions of all six legs in base_link, q (6, 3) -> (6, 3)."""
        return self.b_to_body(self.fk_B(q))

    def jacobians(self, q: np.ndarray) -> np.ndarray:
        """Foot Jacobians of all six legs in base_link, (6, 3) -> (6, 3, 3)."""
        return np.matmul(self.R_body_B, self.jacobian_B(q))

    def ik(self, p_body: np.ndarray) -> IKResult:
        """Joint angles for six foot targets in base_link (6, 3), clamped as in :meth:`ik_B`."""
        return self.ik_B(self.body_to_b(np.asarray(p_body, float)))

    def foot_forces(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Ground reaction force on each foot in base_link from joint torques (eq. 6.12/6.13).

        ``tau`` (6, 3) is the joint torque the joints apply to the legs (``joint_states.effort``). In statics
        tau + J^T f = 0 for a force f acting on the foot, so f = -(J^T)^-1 tau: a standing robot gives f_z > 0
        (the support force, opposite to gravity). Singular legs (fully extended) give NaN rows.
        """
        JT = np.swapaxes(self.jacobians(q), -1, -2)
        tau = np.asarray(tau, float)
        try:
            return -np.linalg.solve(JT, tau[..., None])[..., 0]
        except np.linalg.LinAlgError:
            out = np.full(tau.shape, np.nan)
            for i in range(tau.shape[0]):
                try:
                    out[i] = -np.linalg.solve(JT[i], tau[i])
                except np.linalg.LinAlgError:
                    pass
            return out

    def nominal_foot_positions(self, body_height_m: float = None, reach_m: float = None) -> np.ndarray:
        """Workspace-centre foot positions (6, 3) in base_link: below each hip at the body height, reach out."""
        h = self.nominal_body_height if body_height_m is None else body_height_m
        d = self.nominal_foot_reach if reach_m is None else reach_m
        p_B = np.tile([0.0, -d, -h], (6, 1))
        return self.b_to_body(p_B)

    def nominal_joint_angles(self, body_height_m: float = None) -> np.ndarray:
        return self.ik(self.nominal_foot_positions(body_height_m)).q


_DEFAULT = None


def default_model() -> RobotModel:
    """The model of params/robot.yaml, loaded once."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = RobotModel.from_yaml()
    return _DEFAULT
