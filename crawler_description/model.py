"""DLR Crawler robot model: geometry, forward/inverse kinematics and Jacobians of the legs (thesis sec. 3.3/3.4).

Frames (REP-103): ``base_link`` x forward, y left, z up, origin at the centre of the common plane of the
proximal joints (the hip plane). Each leg has a base frame B at its proximal joint, parallel to the hip plane,
rotated about z so that the fully extended leg points along -y of B (Table 3.2: the 15 deg downward tilt is in
the DH row B->0). Joint angles th1, th2, th3 are the thesis' (th1 > 0 swings the foot towards -x of B, th2 > 0
lowers it, th3 > 0 flexes it; the distal joint follows th3 1:1).

All functions are vectorised: ``q`` has shape (..., 3) per leg or (6, 3) for the robot, positions (..., 3).
The arithmetic is the compiled kinematics kernel of ``fast.py`` (one FK, IK, Jacobian and foot-force solve).
"""
from dataclasses import dataclass, field

import numpy as np

from crawler_msgs_py.layout import LEGS

from . import fast as kernel

GRAVITY_M_S2 = 9.81   # the emulator's gravity, and the weight the walking layer and the estimator assume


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
        self.reach_max_m = self._planar_reach(max(0.0, self.q_min[2]))
        self.reach_min_m = self._planar_reach(self.q_max[2])
        self.geometry = kernel.LegGeometry(self)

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
    def planar(self, t2, t3):
        """The planar chain of eq. 3.6: (X radial, Z) of the foot in frame 0 for th2, th3 (arrays, same shape)."""
        t2, t3 = np.broadcast_arrays(np.asarray(t2, float), np.asarray(t3, float))
        X, Z = np.empty(t2.shape), np.empty(t2.shape)
        kernel.planar_points(np.array([self.l1, self.l2, self.l3]), np.ascontiguousarray(t2).reshape(-1),
                             np.ascontiguousarray(t3).reshape(-1), X.reshape(-1), Z.reshape(-1))
        return X, Z


    def _planar_reach(self, t3):
        """Distance hip -> foot with th2 = 0 and this th3."""
        X, Z = self.planar(0.0, t3)
        return float(np.hypot(X, Z))

    def fk_B(self, q: np.ndarray) -> np.ndarray:
        """Foot position in the leg base frame B (eq. 3.6), q (..., 3) -> (..., 3)."""
        q = np.asarray(q, float)
        out = np.empty(q.shape)
        g = self.geometry
        kernel.fk_points(g.B_frames, g.B_origins, g.lengths, _rows(q, 3), out.reshape(-1, 3))
        return out

    def jacobian_B(self, q: np.ndarray) -> np.ndarray:
        """Leg Jacobian d(p_B)/dq (eq. 3.7), q (..., 3) -> (..., 3, 3)."""
        q = np.asarray(q, float)
        out = np.empty(q.shape + (3,))
        rot = np.broadcast_to(self.geometry.R_B0, (max(1, q.size // 3), 3, 3))
        kernel.jacobians_points(rot, self.geometry.lengths, _rows(q, 3), out.reshape(-1, 3, 3))
        return out

    def ik_B(self, p_B: np.ndarray) -> IKResult:
        """Analytic inverse kinematics (eq. 3.8-3.12) in B, p (..., 3) (``fast.ik_frame0`` per point).

        Out-of-reach targets are clamped, never rejected: the target is moved radially (in the leg plane of
        th1) onto the reachable shell, then the angles are saturated to the joint ranges, like the joint
        controller's protective range (sec. 3.2). ``reachable`` says whether that was needed; ``error_m``
        how far the clamped foot is from the target. The flexed branch th3 >= 0 is returned.
        """
        p_B = np.asarray(p_B, float)
        q = np.empty(p_B.shape)
        reachable = np.empty(p_B.shape[:-1], bool)
        g = self.geometry
        kernel.ik_points_B(g.R_B0, g.lengths, g.limits, _rows(p_B, 3), q.reshape(-1, 3), reachable.reshape(-1))
        return IKResult(q=q, reachable=reachable, error_m=self._ik_error(q, p_B, reachable, self.fk_B))

    @staticmethod
    def _ik_error(q, target, reachable, fk):
        if reachable.all():             # exact solution: FK(q) = p up to rounding, skip the check's cost
            return np.zeros(reachable.shape)
        return np.linalg.norm(fk(q) - target, axis=-1)

    # ------------------------------------------------------------------ whole robot, base_link
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Foot positions of all six legs in base_link, q (..., 6, 3) -> (..., 6, 3)."""
        q = np.asarray(q, float)
        out = np.empty(q.shape)
        g = self.geometry
        kernel.fk_body(g.frame0_to_body, g.hips, g.lengths, _rows(q, 6, 3), out.reshape(-1, 6, 3))
        return out

    def jacobians(self, q: np.ndarray) -> np.ndarray:
        """Foot Jacobians of all six legs in base_link, (6, 3) -> (6, 3, 3)."""
        q = np.asarray(q, float)
        out = np.empty(q.shape + (3,))
        rot = np.broadcast_to(self.geometry.frame0_to_body, q.shape[:-2] + (6, 3, 3)).reshape(-1, 3, 3)
        kernel.jacobians_points(rot, self.geometry.lengths, _rows(q, 3), out.reshape(-1, 3, 3))
        return out

    def ik(self, p_body: np.ndarray) -> IKResult:
        """Joint angles for six foot targets in base_link (..., 6, 3), clamped as in :meth:`ik_B`."""
        p = np.asarray(p_body, float)
        q = np.empty(p.shape)
        reachable = np.empty(p.shape[:-1], bool)
        g = self.geometry
        kernel.ik_body(g.frame0_to_body, g.hips, g.lengths, g.limits, _rows(p, 6, 3), q.reshape(-1, 6, 3),
                       reachable.reshape(-1, 6))
        return IKResult(q=q, reachable=reachable, error_m=self._ik_error(q, p, reachable, self.fk))

    def foot_forces(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Ground reaction force on each foot in base_link from joint torques (eq. 6.12/6.13).

        ``tau`` (6, 3) is the joint torque the joints apply to the legs (``joint_states.effort``). In statics
        tau + J^T f = 0 for a force f acting on the foot, so f = -(J^T)^-1 tau: a standing robot gives f_z > 0
        (the support force, opposite to gravity). Singular legs (fully extended or folded) give NaN rows.
        """
        q = np.asarray(q, float)
        tau = np.broadcast_to(np.asarray(tau, float), q.shape)
        out = np.empty(q.shape)
        g = self.geometry
        kernel.foot_forces_body(g.frame0_to_body, g.hips, g.lengths, _rows(q, 6, 3), _rows(tau, 6, 3),
                                out.reshape(-1, 6, 3))
        return out

    def nominal_foot_positions(self, body_height_m: float = None, reach_m: float = None) -> np.ndarray:
        """Workspace-centre foot positions (6, 3) in base_link: below each hip at the body height, reach out."""
        h = self.nominal_body_height if body_height_m is None else body_height_m
        d = self.nominal_foot_reach if reach_m is None else reach_m
        p_B = np.tile([0.0, -d, -h], (6, 1))
        return self.b_to_body(p_B)

    def nominal_joint_angles(self, body_height_m: float = None) -> np.ndarray:
        return self.ik(self.nominal_foot_positions(body_height_m)).q


def _rows(a, *shape):
    """a as a C-contiguous float array of rows of the given trailing shape (what the kernels take)."""
    return np.ascontiguousarray(a, dtype=float).reshape((-1,) + shape)


_DEFAULT = None


def default_model() -> RobotModel:
    """The model of params/robot.yaml, loaded once."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = RobotModel.from_yaml()
    return _DEFAULT
