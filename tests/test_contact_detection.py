"""Torque-based contact and collision detection (thesis sec. 4.4): synthetic torques from known foot forces."""
import numpy as np
import pytest

from crawler_description.model import default_model
from crawler_walking.contact import ContactDetector, ContactParams

from crawler_msgs_py.layout import SWING  # noqa: E402


@pytest.fixture(scope='module')
def model():
    return default_model()


def torques_for(model, q, f):
    """Joint torques of the legs for ground reaction forces f (6, 3) on the feet: tau = -J^T f."""
    J = model.jacobians(q)
    return -np.einsum('lji,lj->li', J, f)


def test_standing_legs_are_supported_and_an_unloaded_leg_is_not(model):
    q = model.nominal_joint_angles()
    f = np.tile([0.0, 0.0, 5.3], (6, 1))
    f[2] = 0.0                                   # L3 carries nothing (a hole under the foot)
    det = ContactDetector(model)
    st = det.update(q, torques_for(model, q, f), np.zeros(6, int), 0.001)
    assert st.support.tolist() == [True, True, False, True, True, True], \
        f'support from torques wrong: {st.support}, estimated f_z {st.force[:, 2].round(2)}'
    assert np.allclose(st.force[:, 2], f[:, 2], atol=1e-6), 'foot force estimate must invert tau = -J^T f'


def test_support_hysteresis_enter_high_stay_low(model):
    p = ContactParams(support_enter_n=2.0, support_stay_n=0.8, filter_time_s=0.0)
    q = model.nominal_joint_angles()
    det = ContactDetector(model, p)
    mid = np.tile([0.0, 0.0, 1.2], (6, 1))      # between the two thresholds
    assert not det.update(q, torques_for(model, q, mid), np.zeros(6, int), 0.001).support.any(), \
        'a load below the enter threshold must not create support'
    det.update(q, torques_for(model, q, mid * 3), np.zeros(6, int), 0.001)
    assert det.update(q, torques_for(model, q, mid), np.zeros(6, int), 0.001).support.all(), \
        'a supported leg must keep support down to the lower (stay) threshold'
    low = np.tile([0.0, 0.0, 0.5], (6, 1))
    assert not det.update(q, torques_for(model, q, low), np.zeros(6, int), 0.001).support.any()


def test_collision_in_swing_only_after_the_lift_off_unloading(model):
    p = ContactParams(filter_time_s=0.0, arm_time_s=0.03)
    q = model.nominal_joint_angles()
    det = ContactDetector(model, p)
    phase = np.zeros(6, int)
    loaded = torques_for(model, q, np.tile([0.0, 0.0, 8.0], (6, 1)))
    det.update(q, loaded, phase, 0.001)
    phase[0] = SWING
    # the first milliseconds of a swing the leg still unloads: not a collision
    st = det.update(q, loaded, phase, 0.001)
    assert not st.collision[0], 'the load at lift-off must not be reported as a collision'
    free = np.zeros((6, 3))
    for _ in range(40):
        st = det.update(q, free, phase, 0.001)
    assert not st.collision.any()
    hit = np.zeros((6, 3))
    hit[0] = torques_for(model, q, np.tile([-6.0, 0.0, 2.0], (6, 1)))[0]   # obstacle in front of L1
    st = det.update(q, hit, phase, 0.001)
    assert st.collision[0] and not st.collision[1:].any(), f'collision of the swinging L1 expected: {st.collision}'
    # stance legs never report collisions, whatever their load
    assert not det.update(q, loaded * 3, np.zeros(6, int), 0.001).collision.any()


def test_nan_leg_is_neither_supported_nor_colliding(model):
    q = model.nominal_joint_angles()
    tau = torques_for(model, q, np.tile([0.0, 0.0, 5.0], (6, 1)))
    tau[4] = np.nan
    st = ContactDetector(model).update(q, tau, np.zeros(6, int), 0.001)
    assert not st.support[4] and st.support[[0, 1, 2, 3, 5]].all()


def test_unknown_or_inconsistent_parameters_raise():
    with pytest.raises(ValueError, match='unknown'):
        ContactParams.from_dict({'support_enter': 1.0})
    with pytest.raises(ValueError, match='support_stay_n'):
        ContactParams.from_dict({'support_enter_n': 1.0, 'support_stay_n': 2.0})
