"""Drive elasticity of the emulator: the reported joint angle is the motor-side (Hall sensor) angle.

position = q_link + tau / k_drive, the compliance law acts on that measured angle (series elasticity), and
k_drive = 0 (rigid) or a huge k reproduces the exact link angles.
"""
import numpy as np
import pytest

from crawler_description import default_model
from crawler_hw_sim import config
from crawler_hw_sim.emulator import Emulator, make_command

MODEL = default_model()
STAND_STEPS = 800     # 0.8 s: the stance settles well within it (damping / stiffness ~ 25 ms)


def stand(k_drive, steps=STAND_STEPS):
    """Stand on the nominal command -> (last sample, true link q, true tau, hip height m)."""
    e = Emulator(params={'drive_stiffness_nm_per_rad': k_drive})
    try:
        e.reset()
        cmd = make_command(MODEL, MODEL.nominal_joint_angles())
        s = None
        for _ in range(steps):
            s = e.step(cmd)
        q, _, tau = e.true_joint_state()
        return s, q, tau, float(e.ground_truth()['position'][2])
    finally:
        e.close()


@pytest.fixture(scope='module')
def elastic():
    return stand(40.0)


def test_default_drive_stiffness_is_on_and_documented():
    k = config.DEFAULTS['drive_stiffness_nm_per_rad']
    assert k > 0, 'the default emulator models the motor-side angle measurement (drive elasticity on)'
    assert config.file_defaults()['drive_stiffness_nm_per_rad'] == k, 'hw_sim.yaml and config.py disagree'
    with pytest.raises(ValueError, match='drive_stiffness_nm_per_rad'):
        config.resolve({'drive_stiffness_nm_per_rad': -1.0})


def test_measured_minus_true_angle_is_tau_over_k(elastic):
    s, q, tau, _ = elastic
    dev = s.position - q
    expected = s.effort / 40.0           # ideal torque sensor: effort = the torque the drive applies
    err = np.abs(dev - expected).max()
    assert err < 1e-9, f'measured - link angle must be tau / k, worst error {err:.2e} rad'
    # Sign: a positive drive torque winds the motor ahead of the link (tau = k (theta_motor - q_link)).
    loaded = np.abs(tau) > 0.05
    assert loaded.sum() >= 6, f'a standing robot loads its joints, only {loaded.sum()} above 0.05 Nm'
    assert (np.sign(dev[loaded]) == np.sign(tau[loaded])).all(), 'motor angle must lead the link by tau / k'
    # Magnitude of a Crawler stance: fractions of a degree under the 0.2-0.4 Nm stance torques.
    worst = np.degrees(np.abs(dev).max())
    assert 0.1 < worst < 1.5, f'largest stance deflection {worst:.2f} deg, expected a fraction of a degree'


def test_compliance_law_acts_on_the_measured_angle(elastic):
    """Static: tau = K (q_d - q_measured), so the link deflects by tau (1/K + 1/k) (stiffnesses in series)."""
    s, q, tau, _ = elastic
    K = np.tile(MODEL.stiffness_low, (6, 1))
    q_d = np.asarray(MODEL.nominal_joint_angles(), float).reshape(6, 3)
    law = K * (q_d - s.position)
    err = np.abs(law - s.effort).max()
    assert err < 0.02, f'static torque must follow K (q_d - measured angle), worst deviation {err:.3f} Nm'
    series = tau * (1.0 / K + 1.0 / 40.0)
    err_link = np.abs((q_d - q) - series).max()
    assert err_link < 2e-3, f'link deflection must be tau (1/K + 1/k), worst deviation {err_link:.2e} rad'


def test_rigid_drive_reports_the_exact_link_angles(elastic):
    for k in (0.0, 1e6):
        s, q, tau, z = stand(k, steps=300)
        err = np.abs(s.position - q).max()
        bound = 1e-12 if k == 0.0 else np.abs(tau).max() / k + 1e-12
        assert err <= bound, f'k = {k:g}: measured angles differ from the link angles by {err:.2e} rad'
    # The series elasticity makes the stance softer: the body sits lower than on rigid drives.
    z_rigid = stand(0.0)[3]
    z_elastic = elastic[3]
    assert z_elastic < z_rigid - 1e-4, (f'hip height with elastic drives {z_elastic * 1e3:.2f} mm should be below '
                                        f'the rigid {z_rigid * 1e3:.2f} mm (softer effective stiffness)')
