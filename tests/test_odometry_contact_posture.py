"""Leg odometry contact: a loaded leg whose distal link lies flat is not a stance foot of the fit
(``odometry.contact.min_distal_inclination_deg``; crawler_odometry/contact.py)."""
import math

import numpy as np

from crawler_description.model import LEGS, default_model
from crawler_msgs_py.layout import JointSample
from crawler_odometry.contact import ContactDetector
from crawler_odometry.estimator import LegOdometry
from crawler_odometry.synthetic import static_torques

MODEL = default_model()
L3 = LEGS.index('L3')
# the posture of the healthy hind leg beside a limp one while its distal link, not its foot, touched the floor
# (emulator, limp_leg_1, median): distal link 14 deg below horizontal
FLAT_L3_DEG = (6.7, -7.9, 79.2)


def _standing(q, samples=80, params=None):
    """The estimator after ``samples`` identical joint samples of a robot standing level in posture q (6, 3),
    every leg carrying its share of the weight -> the last estimate."""
    odo = LegOdometry(params=params)
    tau = static_torques(MODEL, q, np.eye(3))
    est = None
    for k in range(samples):
        est = odo.update(JointSample(0.001 * k, q, np.zeros((6, 3)), tau))
    return est


def test_flat_distal_link_is_found_from_the_joint_angles():
    q = np.asarray(MODEL.nominal_joint_angles(), float).reshape(6, 3)
    det = ContactDetector(4.0, 3.0, min_distal_inclination_deg=20.0)
    assert math.isclose(det.min_distal_inclination_deg, 20.0), det.min_distal_inclination_deg
    assert not det.flat_distal_links(MODEL, q, (0.0, 0.0, 1.0)).any(), \
        'the nominal stance posture has steep distal links: no leg may count as flat'
    q[L3] = np.radians(FLAT_L3_DEG)
    flat = det.flat_distal_links(MODEL, q, (0.0, 0.0, 1.0))
    assert flat.tolist() == [i == L3 for i in range(6)], f'only L3 lies flat (14 deg), got {flat}'
    off = ContactDetector(4.0, 3.0)
    assert not off.flat_distal_links(MODEL, q, (0.0, 0.0, 1.0)).any(), '0 deg switches the test off'


def test_loaded_leg_with_a_flat_distal_link_leaves_the_fit():
    q = np.asarray(MODEL.nominal_joint_angles(), float).reshape(6, 3)
    q[L3] = np.radians(FLAT_L3_DEG)
    on = _standing(q, params={'contact': {'min_distal_inclination_deg': 20.0}})
    assert on.contact.tolist() == [i != L3 for i in range(6)], \
        f'L3 carries load but stands on its distal link: it must leave the fit, got {on.contact}'
    off = _standing(q, params={'contact': {'min_distal_inclination_deg': 0.0}})
    assert off.contact.all(), f'switched off (0 deg), every loaded leg is a stance foot, got {off.contact}'
