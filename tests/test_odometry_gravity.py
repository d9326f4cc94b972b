"""Stage 2's support forces against the emulator's contact forces, and stage 3's extra tilt noise of neglected
increments and measurement noise from the force ratio (public APIs: Emulator, LegKernel, LegOdometry)."""
import math

import numpy as np
import pybullet as p

from crawler_description.model import LEGS, default_model
from crawler_hw_sim.emulator import Emulator
from crawler_msgs_py.layout import JointSample
from crawler_odometry.estimator import GRAVITY, LegOdometry
from crawler_odometry.kernel import LegKernel
from crawler_odometry.stage2 import LegGravity
from crawler_odometry.synthetic import synth_walk

MODEL = default_model()


def _contact_forces_body(emu):
    """(6, 3) PyBullet contact forces on the feet (normal + both friction directions), base_link, LEGS order."""
    cid, body = emu.client_id, emu.body
    names = {p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
             for j in range(p.getNumJoints(body, physicsClientId=cid))}
    feet = [names[f'{leg}_foot'] for leg in LEGS]
    f = np.zeros((6, 3))
    for c in p.getContactPoints(bodyA=body, physicsClientId=cid):
        if c[2] != body and c[3] in feet:
            f[feet.index(c[3])] += c[9] * np.array(c[7]) + c[10] * np.array(c[11]) + c[12] * np.array(c[13])
    R = np.array(p.getMatrixFromQuaternion(emu.base_pose()[1])).reshape(3, 3)
    return f @ R, R[2, :]            # rows R^T f; world up in base_link


def test_support_forces_at_the_contact_points_match_the_emulators_contact_forces():
    # Standing, the legs push against each other horizontally; at the rolling foot's contact point (one radius
    # below the centre) that horizontal force has a lever arm about the medial/distal axes which a force at the
    # sphere centre has not: measured +-0.075 N of x-force error per leg at the centre, 0.000 at the contact point
    with Emulator() as emu:
        sample = emu.reset()
        for _ in range(300):
            sample = emu.step()
        truth, up = _contact_forces_body(emu)
    kernel = LegKernel(MODEL, LegGravity(MODEL, GRAVITY).A)
    q, tau = (np.ascontiguousarray(a, float).reshape(6, 3) for a in (sample.position, sample.effort))
    errors = {}
    for name, radius in (('centre', 0.0), ('contact point', float(MODEL.params['foot_radius_m']))):
        kernel.compute_arrays(q, tau, up_gravity=up, up_roll=up, force_radius=radius)
        errors[name] = float(np.abs(kernel.support - truth)[:, :2].max())
    assert truth[:, 2].min() > 2.0, f'a foot carries no load standing: {truth[:, 2]}'
    assert errors['contact point'] < 0.005, f'horizontal support force error at the contact point: {errors}'
    assert errors['contact point'] < 0.5 * errors['centre'], f'the contact point does not beat the centre: {errors}'


def _positions(log, params):
    odo = LegOdometry(params=params)
    out = []
    for k in range(len(log['t'])):
        e = odo.update(JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3),
                                   log['velocity'][k].reshape(6, 3), log['effort'][k].reshape(6, 3)))
        out.append(np.r_[e.position, e.rpy])
    return np.array(out), e.discarded_increments


def test_extra_tilt_noise_of_neglected_increments_acts_only_with_a_lost_leg():
    # a sliding foot makes the fit discard increments; with six legs reported (no gait_state: none lost) the
    # extra process noise must leave the estimate untouched, without the lost-leg condition it must act
    log = synth_walk(duration_s=2.0, vx=0.04, slip_leg='L2', slip_velocity_m_s=0.2, slip_window=(0.5, 1.8))
    base = {'stage1': {'foot_contact_point': False},
            'stage2': {'force_at_contact_point': False, 'drive_inertia_kgm2': 0.0}}
    off, discarded = _positions(log, {**base, 'stage3': {'qp_neglected_rad2': [0.0, 0.0]}})
    assert discarded > 0, 'the sliding foot discarded no increment: the test misses its case'
    rule, _ = _positions(log, {**base, 'stage3': {'qp_neglected_rad2': [1e-4, 1e-4],
                                                  'qp_neglected_needs_lost_leg': True}})
    always, _ = _positions(log, {**base, 'stage3': {'qp_neglected_rad2': [1e-4, 1e-4],
                                                    'qp_neglected_needs_lost_leg': False}})
    assert np.array_equal(rule, off), 'the extra tilt noise acted without a lost leg'
    assert np.abs(always - off).max() > 1e-9, 'the extra tilt noise never acted on neglected increments'


def test_a_tilt_whose_force_matches_the_weight_counts_more_than_one_off_it():
    # stage 1 drifts in pitch (compliance-like); the exact synthetic forces equal the weight, so the adapted
    # measurement noise (below qm_rad2) pulls the drift back harder than the constant one. Scaled by 1.2 (an
    # impact, the body accelerating) the noise is capped at qm_rad2: exactly the constant filter.
    log = synth_walk(duration_s=6.0, vx=0.03, pitch_drift_rad_s=math.radians(0.5))
    base = {'stage1': {'foot_contact_point': False},
            'stage2': {'force_at_contact_point': False, 'drive_inertia_kgm2': 0.0}}
    adapted = {**base, 'stage3': {'qm_rad2': [0.05, 0.05], 'qm_floor_rad2': [0.02, 0.02],
                                  'qm_force_ratio_width': 0.02}}
    constant = {**base, 'stage3': {'qm_rad2': [0.05, 0.05], 'qm_force_ratio_width': 0.0}}
    lag = {}
    for name, params in (('adapted', adapted), ('constant', constant)):
        est, _ = _positions(log, params)
        lag[name] = float(np.degrees(np.abs(est[-2000:, 4]).mean()))     # the ground is level: pitch 0
    assert lag['adapted'] < 0.8 * lag['constant'], f'mean |pitch| over the last 2 s, deg: {lag}'
    heavy = dict(log, effort=np.asarray(log['effort']) * 1.2)
    assert np.array_equal(_positions(heavy, adapted)[0], _positions(heavy, constant)[0]), \
        'a measurement 20 % off the weight was weighted other than with qm_rad2'
