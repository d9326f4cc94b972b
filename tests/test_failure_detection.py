"""Failed-leg detection from joint states: the documented rule on synthetic data, and in the loop on the
emulator (a limp leg and a frozen sensor are found; normal walking gives no false alarm)."""
import numpy as np
import pytest

from crawler_description.model import default_model
from crawler_msgs_py.layout import LEGS, JointCommand, JointSample
from crawler_walking.failure_detection import FailureDetectionParams, FailureDetector

DT = 0.001


@pytest.fixture(scope='module')
def model():
    return default_model()


def command(model, q):
    return JointCommand(q.copy(), np.zeros((6, 3)), np.tile(model.stiffness_low, (6, 1)),
                        np.tile(model.damping, (6, 1)), np.zeros((6, 3)))


def consistent_sample(model, t, q_cmd, err=None):
    """A leg that follows the impedance law: torque = K (q_d - q)."""
    q = q_cmd - (0.0 if err is None else err)
    tau = np.tile(model.stiffness_low, (6, 1)) * (q_cmd - q)
    return JointSample(t, q, np.zeros((6, 3)), tau)


def test_consistent_legs_with_short_disturbances_are_never_flagged(model):
    det = FailureDetector(model)
    q0 = model.nominal_joint_angles()
    rng = np.random.default_rng(1)
    cmd = None
    for k in range(5000):
        q_cmd = q0 + 0.2 * np.sin(k * DT * 2.0 + np.arange(6)[:, None])
        err = np.zeros((6, 3))
        if 1000 <= k % 2000 < 1300:       # a 0.3 s collision-like tracking error, every 2 s
            err[2, 1] = 0.6
        s = consistent_sample(model, k * DT, q_cmd + rng.normal(0, 1e-4, (6, 3)), err)
        assert det.update(DT, s, cmd) == ()
        cmd = command(model, s.position + err)
    assert not det.failed.any(), f'false alarm: {det.reason}'


def test_nan_readings_are_a_dropout_at_once(model):
    det = FailureDetector(model)
    q = model.nominal_joint_angles()
    s = consistent_sample(model, 0.0, q)
    s.effort[3, 2] = np.nan
    assert det.update(DT, s, None) == ('R1',)
    assert 'NaN' in det.reason[3]


def test_frozen_readings_of_a_driven_leg_are_a_dropout(model):
    p = FailureDetectionParams(stale_time_s=0.05)
    det = FailureDetector(model, p)
    q0 = model.nominal_joint_angles()
    frozen = None
    found = None
    cmd = None
    for k in range(200):
        q_cmd = q0 + 0.1 * np.sin(k * DT * 5.0)
        s = consistent_sample(model, k * DT, q_cmd)
        if k >= 50:
            if frozen is None:
                frozen = (s.position[4].copy(), s.effort[4].copy())
            s.position[4], s.effort[4] = frozen
        new = det.update(DT, s, cmd)
        cmd = command(model, q_cmd)
        if new:
            found = (k, new)
            break
    assert found is not None and found[1] == ('R2',), f'stale leg not detected: {found}'
    assert 50 + 50 <= found[0] <= 50 + 60, f'detected after {found[0] - 50} ms, expected ~stale_time_s'
    # a robot standing perfectly still (no command motion) is not blamed
    det2 = FailureDetector(model, p)
    s = consistent_sample(model, 0.0, q0)
    for k in range(500):
        assert det2.update(DT, JointSample(k * DT, s.position, s.velocity, s.effort), command(model, q0)) == ()


def test_limp_leg_is_detected_after_the_persistence_time(model):
    p = FailureDetectionParams(persist_time_s=0.6)
    det = FailureDetector(model, p)
    q0 = model.nominal_joint_angles()
    cmd = command(model, q0)
    t_found = None
    for k in range(2000):
        s = consistent_sample(model, k * DT, q0)
        if k >= 100:   # L2 limp: it sags 0.3 rad and produces no torque although the law asks for 1.8 Nm
            s.position[1] = q0[1] + np.array([0.0, 0.3, -0.3])
            s.effort[1] = 0.0
        new = det.update(DT, s, cmd)
        if new:
            t_found = k * DT
            assert new == ('L2',)
            break
    assert t_found is not None, 'limp leg not detected'
    assert 0.1 + 0.6 - 0.01 <= t_found <= 0.1 + 0.6 + 0.02, f'detected at {t_found:.3f} s'
    assert 'inconsistent' in det.reason[1]


def test_in_the_loop_limp_leg_on_the_emulator_is_detected_and_walking_goes_on(model):
    from crawler_hw_sim.emulator import Emulator
    from crawler_walking.controller import WalkingController, load_walking_params
    P = load_walking_params()
    P.setdefault('commands', {})['timeout_s'] = 0.0
    emu = Emulator(terrain={'type': 'flat'})
    try:
        wc = WalkingController(params=P)
        s = emu.reset()
        wc.reset(s)
        wc.set_command(0.03, 0.0, 0.0)
        t_fault, t_found = 2.0, None
        for k in range(int(5.0 / DT)):
            if abs(s.stamp_s - t_fault) < 0.5 * DT:
                emu.inject_fault('limp', 'L3')
            cmd = wc.step(s)
            s = emu.step(cmd)
            if t_found is None and wc.detected_lost:
                t_found = s.stamp_s
        assert wc.detected_lost == ('L3',), f'expected L3 detected, got {wc.detected_lost} ({wc.detector.reason})'
        assert t_found - t_fault < 2.0, f'detection took {t_found - t_fault:.2f} s'
        assert wc.out.phase[LEGS.index('L3')] == 2
        assert all(e['leg'] == 'L3' for e in wc.events if e['kind'] == 'leg_loss_detected'), 'no false alarm'
    finally:
        emu.close()
