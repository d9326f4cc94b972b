"""Synthetic joint-state logs with exact ground truth, for tests, the benchmark and the evaluation harness.

A kinematic tripod walk: the body follows a constant twist (vx, vy, wz) in the horizontal plane (optionally on a
tilted ground plane), stance feet stay fixed in the world, swing feet move on an arc to the next foothold; joint
angles come from the analytic IK, joint torques from statics tau = -J^T f with the robot's weight shared by the
stance feet, plus the torques carrying the leg links (stage2.LegGravity). Optional errors: a compliance-like pitch drift seen by the
joint angles (stance feet sink/extend linearly with their x position, sec. 6.3.1) and a slipping foot.
The log has the layout of the scenario runner's log.npz (see crawler_odometry.evaluation.evaluate_log).
"""
import numpy as np

from crawler_description.model import GRAVITY_M_S2 as GRAVITY, LEGS, default_model

from .stage2 import LegGravity
from .stage3 import matrix_to_quat_xyzw, rot_tilt, rot_z

GROUP_A = ('L1', 'R2', 'L3')   # tripod groups


def _rotz_stack(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def static_torques(model, q, R_world_body, weights=None):
    """Joint torques (6, 3) of a static robot: each foot carries its share of m g (world +z), tau = -J^T f."""
    w = np.ones(6) if weights is None else np.asarray(weights, float)
    f_world = np.zeros((6, 3))
    f_world[:, 2] = model.total_mass * GRAVITY * w / w.sum()
    f_body = f_world @ R_world_body          # rows: R^T f
    J = model.jacobians(q)
    return -np.einsum('lji,lj->li', J, f_body) + LegGravity(model, GRAVITY).torques(q, R_world_body[2, :])


def synth_walk(model=None, duration_s=6.0, dt=0.001, vx=0.03, vy=0.0, wz=0.0, ground_pitch=0.0, ground_roll=0.0,
               period_s=2.0, duty=0.6, step_height_m=0.02, pitch_drift_rad_s=0.0, slip_leg=None,
               slip_velocity_m_s=0.0, slip_window=(0.0, 0.0), stand_s=0.2):
    """-> dict of arrays: t (N,), position/velocity/effort (N, 18), gt_position (N, 3), gt_quaternion_xyzw (N, 4),
    gt_contact (N, 6)."""
    model = model or default_model()
    n = int(round(duration_s / dt)) + 1
    t = np.arange(n) * dt
    tm = np.clip(t - stand_s, 0.0, None)              # stand still first (initial tilt from the torques)
    yaw = wz * tm
    R_ground = rot_tilt(ground_pitch, ground_roll)
    # Planar body motion in the ground plane: constant twist in the body frame.
    if abs(wz) > 1e-12:
        xg = (vx * np.sin(yaw) + vy * (np.cos(yaw) - 1.0)) / wz
        yg = (vx * (1.0 - np.cos(yaw)) + vy * np.sin(yaw)) / wz
    else:
        xg, yg = vx * tm, vy * tm
    h = model.nominal_body_height
    pos_plane = np.stack([xg, yg, np.full(n, h)], axis=-1)
    Rz = _rotz_stack(yaw)
    R_body = np.einsum('ij,njk->nik', R_ground, Rz)   # world <- body
    X = pos_plane @ R_ground.T
    nominal = model.nominal_foot_positions()           # base_link, the stance centre of each foot
    stance_len = duty * period_s
    offsets = np.array([0.0 if leg in GROUP_A else 0.5 for leg in LEGS])
    feet_world = np.zeros((n, 6, 3))
    contact = np.zeros((n, 6), bool)

    def foothold(leg_i, t_td):
        # Touch down where the nominal foot will be at mid-stance (so it sweeps symmetric about the centre).
        tmid = t_td + stance_len / 2.0
        k = int(np.clip(round(tmid / dt), 0, n - 1))
        if tmid > t[-1]:   # extrapolate the twist beyond the run
            k = n - 1
        p = X[k] + R_body[k] @ nominal[leg_i]
        return p - R_ground[:, 2] * (R_ground[:, 2] @ p)   # project onto the ground plane through the origin

    for i in range(6):
        # Leg cycle: stance for duty*period, then swing. Times are in the moving part (after stand_s).
        ph = (tm / period_s + offsets[i]) % 1.0
        walking = t >= stand_s
        in_stance = (ph < duty) | ~walking
        cyc = np.floor(tm / period_s + offsets[i])
        t_td = (cyc - offsets[i]) * period_s               # touch-down time of the current cycle (moving time)
        for k in range(n):
            if not walking[k]:
                feet_world[k, i] = X[0] + R_body[0] @ nominal[i]
                feet_world[k, i] -= R_ground[:, 2] * (R_ground[:, 2] @ feet_world[k, i])
                contact[k, i] = True
                continue
            if in_stance[k]:
                if t_td[k] <= 0.0:     # the stance already under way at the start of walking: standing foothold
                    p = X[0] + R_body[0] @ nominal[i]
                    p = p - R_ground[:, 2] * (R_ground[:, 2] @ p)
                else:
                    p = foothold(i, t_td[k])
                feet_world[k, i] = p
                contact[k, i] = True
            else:
                s = (ph[k] - duty) / (1.0 - duty)              # 0..1 through the swing
                t_lo = t_td[k]
                p0 = (X[0] + R_body[0] @ nominal[i]) if t_lo <= 0.0 else foothold(i, t_lo)
                if t_lo <= 0.0:
                    p0 = p0 - R_ground[:, 2] * (R_ground[:, 2] @ p0)
                p1 = foothold(i, t_lo + period_s)
                feet_world[k, i] = p0 + (p1 - p0) * s + R_ground[:, 2] * step_height_m * np.sin(np.pi * s)
    # A slipping foot: it slides along world x while in stance within the slip window.
    if slip_leg is not None:
        i = LEGS.index(slip_leg)
        active = (t >= slip_window[0]) & (t < slip_window[1])
        shift = np.cumsum(active & contact[:, i]) * slip_velocity_m_s * dt
        feet_world[:, i, 0] += shift
    feet_body = np.einsum('nji,nlj->nli', R_body, feet_world - X[:, None, :])
    feet_seen = feet_body.copy()
    if pitch_drift_rad_s:
        # Compliance-like error (sec. 6.3.1): during its stance each foot appears to sink/extend in proportion
        # to its x position, which looks like a steady pitch rotation to every increment of stage 1.
        since_td = np.zeros((n, 6))
        for i in range(6):
            run = 0.0
            for k in range(1, n):
                run = run + dt if (contact[k, i] and contact[k - 1, i]) else 0.0
                since_td[k, i] = run
        theta = pitch_drift_rad_s * since_td
        feet_seen[..., 2] = feet_body[..., 2] - theta * feet_body[..., 0]
    ik = model.ik_B(np.einsum('lji,nlj->nli', model.R_body_B, feet_seen - model.hip_positions))
    q = ik.q
    # Torques from the true forces: the stance feet share the weight (world +z).
    w = contact.astype(float)
    f_world = np.zeros((n, 6, 3))
    f_world[..., 2] = model.total_mass * GRAVITY * w / np.maximum(w.sum(axis=1, keepdims=True), 1.0)
    f_body = np.einsum('nji,nlj->nli', R_body, f_world)
    J = np.einsum('lij,nljk->nlik', model.R_body_B, model.jacobian_B(q))
    tau = -np.einsum('nlji,nlj->nli', J, f_body)
    lg = LegGravity(model, GRAVITY)          # the legs carry their own links too (robot.yaml masses)
    for k in range(n):
        tau[k] += lg.torques(q[k], R_body[k, 2, :])
    qd = np.gradient(q, dt, axis=0)
    quat = np.array([matrix_to_quat_xyzw(R) for R in R_body])
    return {'t': t, 'position': q.reshape(n, 18), 'velocity': qd.reshape(n, 18), 'effort': tau.reshape(n, 18),
            'gt_position': X, 'gt_quaternion_xyzw': quat, 'gt_contact': contact,
            'ik_reachable': ik.reachable}


def static_tilted(model=None, pitch=0.0, roll=0.0, duration_s=0.5, dt=0.001):
    """A robot standing still on a plane tilted by (pitch, roll): the log of synth_walk with zero speed."""
    return synth_walk(model, duration_s=duration_s, dt=dt, vx=0.0, ground_pitch=pitch, ground_roll=roll,
                      stand_s=duration_s + 1.0)


__all__ = ['synth_walk', 'static_tilted', 'static_torques', 'rot_z']
