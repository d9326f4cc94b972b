"""Stage 1 on rough ground with all legs walking: a discarded fit is redone from the stance feet that agree with
each other (``stage1.discarded_agreement_m``), so the body's motion while a foot slides on a step face or a stone is
measured instead of lost; a foot's rolling shift is kept only where it lowers the fit's residual
(``stage1.rolling_from_residual``: a foot wedged between stones does not roll)."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crawler_description.model import default_model
from crawler_msgs_py.layout import JointSample
from crawler_odometry.estimator import LegOdometry
from crawler_odometry.evaluation import run_estimator
from crawler_odometry.stage1 import agreeing_subset_fit_into
from crawler_odometry.synthetic import synth_walk

FEET = default_model().nominal_foot_positions()


def _moved(R_body, d_body, slide):
    """The six feet seen after the body turned by R_body and moved by d_body (feet fixed in the world), plus
    ``slide`` (6, 3) of their own -> (previous feet, current feet)."""
    prev = FEET.copy()
    return prev, (prev - d_body) @ R_body + slide


def test_the_feet_that_agree_give_the_body_motion_the_sliding_ones_hide():
    R_body = Rotation.from_euler('z', 1e-3).as_matrix()
    d_body = np.array([3e-5, -1e-5, 2e-6])
    slide = np.zeros((6, 3))
    slide[0] = (4e-4, 0.0, 0.0)                         # L1 slides forward on a step face
    slide[4] = (0.0, -3e-4, 1e-4)                       # R2 slides sideways and up
    prev, curr = _moved(R_body, d_body, slide)
    R, t = np.eye(3), np.zeros(3)
    assert agreeing_subset_fit_into(prev, curr, np.ones(6), 1e-5, 0.02, R, t) == 4, 'the four feet standing agree'
    assert np.allclose(R, R_body.T, atol=1e-9), 'rotation of the four standing feet expected'
    assert np.allclose(-R.T @ t, d_body, atol=1e-9), f'body motion {-R.T @ t} m, expected {d_body}'


def test_two_agreeing_feet_give_their_increment_and_no_agreement_gives_none():
    R_body = Rotation.from_euler('z', 1e-3).as_matrix()
    d_body = np.array([3e-5, 0.0, 0.0])
    # L1, L3 and R2 slide, each its own way (no two keep their distance); L2 and R1 stand
    slide = np.array([(4e-4, 1e-4, 0), (0, 0, 0), (-2e-4, 3e-4, 0), (0, 0, 0), (1e-4, -4e-4, 0), (0, 0, 0)], float)
    prev, curr = _moved(R_body, d_body, slide)
    w = np.array([1.0, 1.0, 1.0, 0.0, 1.0, 0.0])        # L1, L2, L3, R2 in the fit
    R, t = np.eye(3), np.zeros(3)
    assert agreeing_subset_fit_into(prev, curr, w, 1e-5, 0.02, R, t) == 0, \
        'L2 is the only standing foot of the fit: no pair agrees'
    w[3] = 1.0                                           # R1 joins: L2 and R1 agree
    assert agreeing_subset_fit_into(prev, curr, w, 1e-5, 0.02, R, t) == 2
    assert math.degrees(math.atan2(R[0, 1], R[0, 0])) == pytest.approx(math.degrees(1e-3), rel=1e-6), \
        'the yaw of the body from the line through the two standing feet'
    assert np.allclose(-R.T @ t, d_body, atol=1e-9), f'body motion {-R.T @ t} m, expected {d_body}'


def test_a_foot_sliding_in_a_three_foot_stance_no_longer_loses_the_body_motion():
    """Tripod walk at 30 mm/s turning 0.15 rad/s; for 0.1 s L1 slides at 0.25 m/s while it is one of three
    stance feet: every increment of that time is discarded. The two standing feet measure the body's motion and
    turn over the slide (within 10 %); without the refit about half of both is lost."""
    log = synth_walk(duration_s=1.4, stand_s=0.2, vx=0.03, wz=0.15, slip_leg='L1', slip_velocity_m_s=0.25,
                     slip_window=(1.0, 1.1))
    a, b = 950, 1150
    gt_xy = np.linalg.norm(log['gt_position'][b, :2] - log['gt_position'][a, :2])
    gt_yaw = np.diff(Rotation.from_quat(log['gt_quaternion_xyzw'][[a, b]]).as_euler('ZYX')[:, 0])[0]
    moved = {}
    for agreement in (0.0, 1e-5):
        odo = LegOdometry(params={'stage1': {'discarded_agreement_m': agreement, 'foot_contact_point': False}})
        status, pose = [], {}
        for k in range(b + 1):
            e = odo.update(JointSample(float(log['t'][k]), log['position'][k].reshape(6, 3),
                                       log['velocity'][k].reshape(6, 3), log['effort'][k].reshape(6, 3)))
            status.append(e.stage1_status)
            if k in (a, b):
                pose[k] = (e.position.copy(), e.rpy[2])
        assert status[a:b].count('discarded') >= 90, f'the slide should discard its fits: {status[a:b].count("discarded")}'
        moved[agreement] = (np.linalg.norm(pose[b][0][:2] - pose[a][0][:2]), pose[b][1] - pose[a][1])
    (xy_on, yaw_on), (xy_off, yaw_off) = moved[1e-5], moved[0.0]
    assert xy_on == pytest.approx(gt_xy, rel=0.1), f'refit: {1e3 * xy_on:.2f} mm over the slide, truth {1e3 * gt_xy:.2f}'
    assert yaw_on == pytest.approx(gt_yaw, rel=0.1), \
        f'refit: {math.degrees(yaw_on):.2f} deg over the slide, truth {math.degrees(gt_yaw):.2f}'
    assert xy_off < 0.7 * gt_xy and abs(yaw_off) < 0.7 * abs(gt_yaw), \
        f'without the refit the discarded steps should lose motion: {1e3 * xy_off:.2f} mm, {math.degrees(yaw_off):.2f} deg'


def test_feet_that_do_not_roll_lose_their_rolling_shift():
    """Synthetic walk at 40 mm/s whose feet are points fixed in the world (they turn without rolling): the rolling
    shift of the spherical feet (``foot_contact_point``) is then a pure error, +6.5 mm over 112 mm here. Kept only
    where it lowers the fit's residual, most of it goes."""
    log = synth_walk(duration_s=3.0, stand_s=0.2, vx=0.04)
    truth = log['gt_position'][-1] - log['gt_position'][0]
    error = {}
    for on in (True, False):
        run = run_estimator(log, params={'stage1': {'rolling_from_residual': on}}, gait_state=False)
        error[on] = float(np.linalg.norm(run['fused_position'][-1] - run['fused_position'][0] - truth))
    assert error[False] > 0.03 * np.linalg.norm(truth), \
        f'the rolling shift should be an error on this walk: {1e3 * error[False]:.2f} mm'
    assert error[True] < 0.3 * error[False], \
        f'with the residual test {1e3 * error[True]:.2f} mm, without {1e3 * error[False]:.2f} mm'
