"""Leg odometry core (thesis ch. 6) on synthetic data: rigid fit, slip handling, gravity tilt, fusion, profiles."""
import math

import numpy as np
import pytest

from crawler_description.model import LEGS, default_model
from crawler_msgs_py.layout import JointSample
from crawler_odometry import config as cfgmod
from crawler_odometry.estimator import LegOdometry
from crawler_odometry.stage1 import (STATUS_DISCARDED, STATUS_DROPPED, STATUS_INSUFFICIENT, Stage1,
                                     rigid_fit)
from crawler_odometry.stage3 import euler_zyx, rot_tilt, rot_x, rot_y, rot_z
from crawler_odometry.synthetic import static_torques, synth_walk

MODEL = default_model()
# The synthetic walk has point feet (no rolling spheres): switch the rolling-foot pairing off for exact data.
# point feet and massless drives, as the synthetic data (forces at the FK points, tau = -J^T f + link gravity)
POINT_FEET = {'stage1': {'foot_contact_point': False},
              'stage2': {'force_at_contact_point': False, 'drive_inertia_kgm2': 0.0}}


def _rot(yaw, pitch, roll):
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def _run(log, params=POINT_FEET, odo=None):
    odo = odo or LegOdometry(params=params)
    est = []
    for k in range(len(log['t'])):
        est.append(odo.update(JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3),
                                          log['velocity'][k].reshape(6, 3), log['effort'][k].reshape(6, 3))))
    return odo, est


def _gt_rel(log, k):
    from scipy.spatial.transform import Rotation
    p = log['gt_position']
    R0 = Rotation.from_quat(log['gt_quaternion_xyzw'][0])
    return Rotation.from_euler('z', R0.as_euler('ZYX')[0]).inv().apply(p[k] - p[0])


# --------------------------------------------------------------------------- stage 1
def test_rigid_fit_recovers_a_known_motion_of_the_foot_cloud_exactly():
    rng = np.random.default_rng(1)
    feet = MODEL.nominal_foot_positions()
    for _ in range(20):
        R = _rot(*rng.uniform(-0.3, 0.3, 3))
        t = rng.uniform(-0.02, 0.02, 3)
        fit = rigid_fit(feet, feet @ R.T + t, np.ones(6))
        assert np.allclose(fit.R, R, atol=1e-12), 'rotation of the foot cloud not recovered'
        assert np.allclose(fit.t, t, atol=1e-12), 'translation of the foot cloud not recovered'
        assert fit.rms_m < 1e-12


def test_rigid_fit_on_coplanar_feet_returns_a_rotation_not_a_reflection():
    feet = MODEL.nominal_foot_positions()          # all six feet in one plane: SVD may propose a reflection
    R = _rot(0.05, 0.0, 0.0)
    fit = rigid_fit(feet, feet @ R.T, np.array([1, 1, 1, 1, 0, 0.0]))
    assert np.linalg.det(fit.R) == pytest.approx(1.0), 'determinant fix missing (reflection returned)'
    assert np.allclose(fit.R, R, atol=1e-12)


def test_stage1_needs_three_non_collinear_feet():
    s1 = Stage1(cfgmod.resolve())
    feet = MODEL.nominal_foot_positions()
    two = np.array([1, 1, 0, 0, 0, 0], bool)
    s1.step(0.0, feet, two)
    assert s1.step(0.001, feet, two).status == STATUS_INSUFFICIENT
    collinear = feet.copy()
    collinear[:, 1] = 0.0                          # all feet on the x axis
    line = np.array([1, 1, 1, 0, 0, 0], bool)
    s1.step(0.002, collinear, line)
    step = s1.step(0.003, collinear, line)
    assert step.status == STATUS_INSUFFICIENT and not step.applied, 'collinear feet must not give an increment'


def test_a_slipping_foot_is_identified_and_dropped():
    cfg = cfgmod.resolve()
    s1 = Stage1(cfg)
    feet = MODEL.nominal_foot_positions()
    R, t = _rot(0.001, 0.0, 0.0), np.array([-6e-5, 0.0, 0.0])
    moved = feet @ R.T + t
    moved[4, 0] += 1e-3                            # R2 slides 1 mm within one step
    s1.step(0.0, feet, np.ones(6, bool))
    step = s1.step(0.001, moved, np.ones(6, bool))
    assert step.status == STATUS_DROPPED, f'slip not handled: status {step.status}'
    assert step.dropped_leg == 4, f'dropped leg {step.dropped_leg}, expected R2 (4)'
    assert np.allclose(step.R_f, R, atol=1e-12) and np.allclose(step.t_f, t, atol=1e-12), \
        'the motion of the remaining feet is not recovered exactly'


def test_slip_with_three_feet_is_discarded_and_many_discards_invalidate():
    cfg = cfgmod.resolve()
    cfg['stage1']['invalid_after_discards'] = 5
    s1 = Stage1(cfg)
    feet = MODEL.nominal_foot_positions()
    tripod = np.array([1, 0, 1, 0, 1, 0], bool)
    s1.step(0.0, feet, tripod)
    cur = feet.copy()
    for k in range(1, 8):
        cur = cur.copy()
        cur[0, 0] += 2e-3                         # L1 slides 2 mm per step: the cloud is not rigid
        step = s1.step(k * 1e-3, cur, tripod)
        assert step.status == STATUS_DISCARDED and np.allclose(step.t_f, 0.0), 'a bad increment was applied'
    assert s1.invalid(0.007), 'many discarded increments must invalidate the odometry'
    assert not s1.invalid(2.0), 'the invalid state must clear once the window has passed'


def test_a_discarded_increment_keeps_its_rotation_up_to_the_rotation_threshold():
    # The rough set discards residuals above 2e-5 m; a turning tripod with one foot creeping a little keeps the
    # fit's rotation (the body turned) but loses the translation, and a badly sliding foot loses both.
    cfg = cfgmod.mode_config(cfgmod.resolve(), 'rough')
    assert cfg['stage1']['discard_threshold_m'] < cfg['stage1']['rotation_threshold_m'], \
        'the rough set should discard below the rotation threshold (the case this test covers)'
    feet = MODEL.nominal_foot_positions()
    tripod = np.array([1, 0, 1, 0, 1, 0], bool)
    R, t = _rot(0.002, 0.0, 0.0), np.array([-3e-5, 0.0, 0.0])
    for creep_m, keeps in ((6e-5, True), (1e-3, False)):
        s1 = Stage1(cfg)
        moved = feet @ R.T + t
        moved[0, 0] += creep_m
        s1.step(0.0, feet, tripod)
        step = s1.step(0.001, moved, tripod)
        assert step.status == STATUS_DISCARDED, f'creep {creep_m} m: status {step.status}, expected discarded'
        assert np.allclose(step.t_f, 0.0), f'creep {creep_m} m: a discarded translation was applied'
        yaw = math.atan2(step.R_f[1, 0], step.R_f[0, 0])
        if keeps:
            assert step.rms_m <= cfg['stage1']['rotation_threshold_m'], f'residual {step.rms_m} above the limit'
            assert abs(yaw - 0.002) < 5e-4, f'rotation of the discarded fit not kept: yaw {yaw}, turned 0.002'
        else:
            assert np.allclose(step.R_f, np.eye(3)), f'rotation kept at residual {step.rms_m} (yaw {yaw})'


# --------------------------------------------------------------------------- stage 2
@pytest.mark.parametrize('pitch_deg, roll_deg', [(8.0, -5.0), (-12.0, 3.0), (0.0, 10.0)])
def test_gravity_vector_from_torques_of_a_tilted_static_robot(pitch_deg, roll_deg):
    R = rot_tilt(math.radians(pitch_deg), math.radians(roll_deg))
    q = MODEL.nominal_joint_angles()
    tau = static_torques(MODEL, q, R, weights=[1.0, 0.8, 1.2, 1.1, 0.9, 1.0])
    odo = LegOdometry(params=POINT_FEET)
    for k in range(100):
        est = odo.update(JointSample(k * 1e-3, q, np.zeros((6, 3)), tau))
    beta, gamma = np.degrees(est.tilt_measured)
    assert abs(beta - pitch_deg) < 0.5 and abs(gamma - roll_deg) < 0.5, \
        f'stage 2 tilt {beta:.2f}/{gamma:.2f} deg, expected {pitch_deg}/{roll_deg}'
    roll, pitch, _ = np.degrees(est.rpy)
    assert abs(pitch - pitch_deg) < 0.5 and abs(roll - roll_deg) < 0.5, \
        f'start frame not gravity aligned: pitch {pitch:.2f} roll {roll:.2f}'
    assert est.valid and est.n_contact == 6


# --------------------------------------------------------------------------- whole estimator
def test_walking_forward_is_tracked_exactly_with_ideal_data():
    log = synth_walk(duration_s=4.0, vx=0.03)
    _, est = _run(log)
    gt = _gt_rel(log, -1)
    assert np.linalg.norm(est[-1].position - gt) < 1e-6, f'{est[-1].position} vs ground truth {gt}'
    assert np.linalg.norm(est[-1].stage1_position - gt) < 1e-6
    assert est[-1].valid and est[-1].discarded_increments == 0
    assert est[-1].linear_velocity_body[0] == pytest.approx(0.03, abs=2e-3), 'twist (body velocity) wrong'


def test_turning_on_the_spot_yaw_is_tracked():
    log = synth_walk(duration_s=4.0, vx=0.0, wz=math.radians(10.0))
    _, est = _run(log)
    assert math.degrees(est[-1].rpy[2]) == pytest.approx(38.0, abs=0.01)
    assert math.degrees(est[-1].angular_velocity_body[2]) == pytest.approx(10.0, abs=0.5)


def test_the_filter_removes_an_injected_pitch_drift():
    log = synth_walk(duration_s=12.0, vx=0.03, pitch_drift_rad_s=math.radians(0.5))
    _, est = _run(log)
    stage1_pitch = abs(math.degrees(euler_zyx(_quat_to_R(est[-1].stage1_quaternion_xyzw))[1]))
    fused_pitch = abs(math.degrees(est[-1].rpy[1]))
    assert stage1_pitch > 4.0, f'the injected drift did not show in stage 1 ({stage1_pitch:.2f} deg)'
    assert fused_pitch < 1.0, f'fused pitch {fused_pitch:.2f} deg: drift not removed (stage 1: {stage1_pitch:.2f})'
    gt = _gt_rel(log, -1)
    assert np.linalg.norm(est[-1].position[[0, 2]] - gt[[0, 2]]) < \
        np.linalg.norm(est[-1].stage1_position[[0, 2]] - gt[[0, 2]]), 'fusion must beat stage 1 alone'


def _quat_to_R(q):
    from scipy.spatial.transform import Rotation
    return Rotation.from_quat(q).as_matrix()


def test_covariance_comes_from_the_data_and_grows_with_the_path():
    log = synth_walk(duration_s=3.0, vx=0.03)
    _, est = _run(log)
    c1, c2 = est[1000].pose_covariance, est[-1].pose_covariance
    assert np.all(np.diag(c2)[:3] > np.diag(c1)[:3]), 'position covariance must grow with the travelled path'
    assert np.allclose(c2, c2.T) and np.all(np.linalg.eigvalsh(c2) > -1e-15), 'covariance not symmetric PSD'
    assert 0 < c2[4, 4] < 1e-2, 'pitch variance should come from the Kalman filter P'


def test_clock_jump_back_reinitialises_without_moving_the_odom_frame():
    log = synth_walk(duration_s=3.0, vx=0.03)
    odo, est = _run({k: v[:2000] for k, v in log.items()})
    before = est[-1].position.copy()
    # Emulator restart: time starts again at 0, the robot stands somewhere else in its own frame.
    e = odo.update(JointSample(0.0, log['position'][0].reshape(6, 3), np.zeros((6, 3)),
                               log['effort'][0].reshape(6, 3)))
    assert e.reinitialised, 'a clock jump back must re-initialise the estimator'
    assert np.allclose(e.position, before), 'odom must stay continuous across a re-initialisation'
    for k in range(1, 500):
        e = odo.update(JointSample(k * 1e-3, log['position'][k].reshape(6, 3), np.zeros((6, 3)),
                                   log['effort'][k].reshape(6, 3)))
    assert not e.reinitialised and np.linalg.norm(e.position - before) < 0.02


def test_non_finite_sample_keeps_the_last_state():
    log = synth_walk(duration_s=0.5, vx=0.03)
    odo, est = _run(log)
    bad = log['position'][-1].reshape(6, 3).copy()
    bad[2, 1] = np.nan
    e = odo.update(JointSample(10.0, bad, np.zeros((6, 3)), log['effort'][-1].reshape(6, 3)))
    assert e is est[-1] and odo.rejected_samples == 1


def test_a_rejected_sample_leaves_the_trajectory_as_without_it():
    # the update rejects a non-finite sample before it changes any state (contacts, previous feet and forces,
    # parameter-set windows), so the rest of the walk is estimated exactly as if it had never come
    log = synth_walk(duration_s=1.0, vx=0.03)
    samples = [JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3), log['velocity'][k].reshape(6, 3),
                           log['effort'][k].reshape(6, 3)) for k in range(len(log['t']))]
    clean, with_bad = LegOdometry(), LegOdometry()
    for k, s in enumerate(samples):
        if k == 500:
            bad = s.effort.copy()
            bad[4, 2] = np.inf
            with_bad.update(JointSample(s.stamp_s - 0.0005, s.position, s.velocity, bad))
        a, b = clean.update(s), with_bad.update(s)
    assert with_bad.rejected_samples == 1, f'{with_bad.rejected_samples} samples rejected, expected the one bad one'
    assert np.array_equal(a.position, b.position) and np.array_equal(a.contact, b.contact), (
        f'a rejected sample changed the estimate: {a.position} vs {b.position}')


def test_bad_parameters_are_rejected_naming_the_key():
    for params, key in (({'contact': {'enter_force_n': -5}}, 'enter_force_n'),
                        ({'stage3': {'qm_rad2': [-1.0, 0.05]}}, 'qm_rad2'),
                        ({'contact': {'enter_force_n': 1.0, 'stay_force_n': 2.0}}, 'stay_force_n'),
                        ({'stage1': {'no_such_key': 1.0}}, 'no_such_key'),
                        ({'adaptation': {'rough_hold_s': 'long'}}, 'rough_hold_s')):
        with pytest.raises(cfgmod.ParameterError, match=key):
            LegOdometry(params=params)


def test_the_file_holds_every_spec_within_its_range():
    """params/odometry.yaml and crawler_odometry.config.SPECS: the same keys, file values valid."""
    from crawler_description.paths import flatten
    file_keys = set(flatten(cfgmod.load_file()['odometry'], cfgmod.PREFIX))
    assert file_keys == set(cfgmod.SPEC_BY_NAME), f'file vs specs: {file_keys ^ set(cfgmod.SPEC_BY_NAME)}'
    cfgmod.validate(cfgmod.base_config())


def _gait_state(lost=(), search=()):
    from crawler_msgs_py.layout import GaitState
    g = GaitState()
    for leg in lost:
        g.legs[leg]['phase'] = 2.0
    for leg in search:
        g.legs[leg]['search'] = 1.0
    return g


def test_lost_and_searching_legs_never_enter_the_fit_or_the_gravity_vector():
    log = synth_walk(duration_s=1.0, vx=0.03, stand_s=0.2)
    odo = LegOdometry(params={'stage1': {'foot_contact_point': False}})
    odo.set_gait_state(_gait_state(lost=('L2',), search=('R1',)))
    for k in range(len(log['t'])):
        e = odo.update(JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3),
                                   log['velocity'][k].reshape(6, 3), log['effort'][k].reshape(6, 3)))
        assert not e.contact[LEGS.index('L2')] and not e.contact[LEGS.index('R1')], \
            f'a lost / searching leg was used in the fit at t = {log["t"][k]:.3f} s'
    # the measured tilt with L2 left out of the sum is not the measured tilt of all legs
    forces = np.tile((0.0, 0.0, 34.3 / 6), (6, 1))
    forces[LEGS.index('L2')] = (5.0, 0.0, 34.3 / 6)
    assert odo.stage2.measure(forces, [True] * 6, [leg == 'L2' for leg in LEGS])[0] == pytest.approx(0.0, abs=1e-9)


def test_the_parameter_set_switches_by_itself_on_reflex_activity_and_back():
    log = synth_walk(duration_s=2.5, vx=0.03, stand_s=0.2)
    odo = LegOdometry(params={'adaptation': {'rough_reflex_rate_per_s': 1.0, 'rough_window_s': 1.0,
                                             'rough_hold_s': 0.5}})
    quiet, busy = _gait_state().to_array(), _gait_state(search=('L1', 'R2')).to_array()
    modes = []
    for k in range(len(log['t'])):
        t = float(log['t'][k])
        g = busy if (0.3 < t < 0.5 and k % 40 < 20) else quiet    # reflexes firing every 40 ms for 0.2 s
        g[6 * 8] = t
        odo.set_gait_state(g)
        modes.append(odo.update(JointSample(t, log['position'][k].reshape(6, 3), log['velocity'][k].reshape(6, 3),
                                            log['effort'][k].reshape(6, 3))).mode)
    assert modes[100] == 'level' and 'rough' in modes[300:600], 'reflex activity must select the rough set'
    assert modes[-1] == 'level', 'the level set must come back once the reflexes are quiet'
    assert odo.contact.stay_force_n == odo.cfg['contact']['stay_force_n']


def test_rolling_foot_correction_pairs_the_material_contact_point():
    odo = LegOdometry()
    q = MODEL.nominal_joint_angles()
    dq = np.zeros((6, 3))
    dq[:, 2] = 1e-3                      # flex: the distal link turns by d(th2 + 2 th3) = 2 mrad
    corr = odo._rolling_correction(q, dq)
    r = MODEL.params['foot_radius_m']
    # |dtheta x up| = 2 mrad for a horizontal rotation axis: the shift is r * 2 mrad, horizontal.
    assert np.allclose(np.linalg.norm(corr, axis=1), r * 2e-3, rtol=1e-6)
    assert np.allclose(corr[:, 2], 0.0, atol=1e-12), 'a rolling foot shifts horizontally'
