"""Load-dependent fit weights (stage 1) and the support-force threshold of the gravity vector (stage 2).

Both are tuning options of the thesis' algorithm (sec. 6.2.1 weighted fit, sec. 6.3.2 contact thresholds) that
the emulator runs needed: lightly loaded feet (touch-down, lift-off) slide and should pull the fit less, and a
loading/unloading leg below the contact thresholds still carries part of the weight.
"""
import numpy as np
import pytest

from crawler_description.model import default_model
from crawler_msgs_py.layout import JointSample
from crawler_odometry import config as cfgmod
from crawler_odometry.estimator import LegOdometry
from crawler_odometry.stage1 import STATUS_OK, Stage1
from crawler_odometry.stage2 import Stage2, tilt_from_force
from crawler_odometry.synthetic import synth_walk

MODEL = default_model()


def _stage1_no_slip_handling():
    cfg = cfgmod.resolve()
    cfg['stage1']['slip_threshold_m'] = 1.0        # isolate the weighting from the slip handling
    cfg['stage1']['discard_threshold_m'] = 1.0
    return Stage1(cfg)


def _translation_error(load):
    s1 = _stage1_no_slip_handling()
    feet = MODEL.nominal_foot_positions()
    t_true = np.array([-3e-5, 0.0, 0.0])
    moved = feet + t_true
    moved[0] += (2e-5, 2e-5, 0.0)               # L1, barely loaded, slides 28 um in this step
    s1.step(0.0, feet, np.ones(6, bool), None, load)
    step = s1.step(0.001, moved, np.ones(6, bool), None, load)
    assert step.status == STATUS_OK
    return float(np.linalg.norm(step.t_f - t_true)), step


def test_unit_load_weights_equal_the_thesis_binary_weights():
    e_bin, s_bin = _translation_error(None)
    e_one, s_one = _translation_error([1.0] * 6)
    assert np.allclose(s_bin.R_f, s_one.R_f, atol=1e-15) and np.allclose(s_bin.t_f, s_one.t_f, atol=1e-15), \
        'weights of 1 must reproduce the binary-weight fit exactly'


def test_a_lightly_loaded_sliding_foot_pulls_the_fit_less():
    e_bin, _ = _translation_error(None)
    e_w, step = _translation_error([0.1, 1.0, 1.0, 1.0, 1.0, 1.0])
    assert step.weights[0] == pytest.approx(0.1), f'the load weight must reach the fit, got {step.weights}'
    assert e_w < e_bin / 4.0, (f'down-weighting the sliding foot must shrink the increment error: '
                               f'{e_w * 1e6:.2f} um vs {e_bin * 1e6:.2f} um with binary weights')


def test_load_weighting_keeps_ideal_walking_exact_and_is_validated():
    log = synth_walk(duration_s=3.0, vx=0.03)
    odo = LegOdometry(params={'stage1': {'foot_contact_point': False, 'full_weight_force_n': 15.0}})
    assert odo.full_weight_force_n == 15.0
    e = None
    for k in range(len(log['t'])):
        e = odo.update(JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3),
                                   log['velocity'][k].reshape(6, 3), log['effort'][k].reshape(6, 3)))
    from scipy.spatial.transform import Rotation
    R0 = Rotation.from_quat(log['gt_quaternion_xyzw'][0])
    gt = Rotation.from_euler('z', R0.as_euler('ZYX')[0]).inv().apply(log['gt_position'][-1] - log['gt_position'][0])
    err = np.linalg.norm(e.stage1_position - gt)
    assert err < 1e-6, f'load weights must not bias a rigid foot cloud: stage 1 off by {err:.2e} m'
    with pytest.raises(cfgmod.ParameterError, match='full_weight_force_n'):
        LegOdometry(params={'stage1': {'full_weight_force_n': -1.0}})
    with pytest.raises(cfgmod.ParameterError, match='support_force_n'):
        LegOdometry(params={'stage2': {'support_force_n': float('nan')}})


def test_gravity_vector_counts_loading_legs_above_the_support_threshold():
    cfg = cfgmod.resolve()
    weight = 34.3
    # Four stance legs carry most of the weight straight up; L1 is loading (2 N, below the contact thresholds)
    # and pushes backwards, balanced by a forward push of the stance legs: the true total is vertical.
    forces = np.zeros((6, 3))
    forces[1:5] = (0.1, 0.0, (weight - 2.0) / 4.0)
    forces[0] = (-0.4, 0.0, 2.0)
    forces[5] = (0.0, 0.0, 0.2)                 # swing leg: noise of the torque mapping, stays out
    contact = np.array([False, True, True, True, True, False])
    cfg['stage2']['support_force_n'] = 0.0
    beta_contact, _, _ = Stage2(cfg, weight).measure(forces, contact)
    cfg['stage2']['support_force_n'] = 1.0
    beta_support, gamma_support, f = Stage2(cfg, weight).measure(forces, contact)
    assert np.allclose(f, forces[:5].sum(axis=0)), f'legs above 1 N must be summed, got {f}'
    assert abs(beta_support) < 1e-12 and abs(gamma_support) < 1e-12, 'the full support force is vertical'
    assert abs(np.degrees(beta_contact)) > 0.5, 'leaving the loading leg out must tilt the measurement'
    assert tilt_from_force(f) == pytest.approx((beta_support, gamma_support))
