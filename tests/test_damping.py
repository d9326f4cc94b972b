"""Joint damping at the Appendix A value (docs/fidelity.md, section 5).

The emulator's drive law is stable and well damped at the thesis' damping. A lifted leg's joint step response
overshoots by 0-7 % at 1.0 (measured); at the former default 0.1 by 40-55 %: the leg rings, which the real drive,
with its smaller link inertia, does not.

At the 8 cm step down the middle legs' swing drags the loaded foot over the upper plane. At 1.0 that foot sticks
and the robot stalls at the edge, unless collision detection is armed in a swing that never unloads
(``contact.loaded_swing_arm_s``). The default crossing is asserted in tests/test_scenarios.py; here the mechanism
without the arming is pinned.
"""
import numpy as np
import pytest

from crawler_bringup.batch import load_scenario, run_scenario
from crawler_description import default_model
from crawler_hw_sim.emulator import Emulator, make_command
from crawler_msgs_py.layout import SWING
from crawler_msgs_py.params import flatten
from crawler_walking.contact import ContactDetector, ContactParams
from crawler_walking.posture import THESIS_PROFILE

MODEL = default_model()
LIFTED_DEG = (-45.0, 90.0)      # th2, th3 of a leg held in the air (no ground contact)


def _step_overshoot(emu, scale, joint, step_rad=0.1, n_steps=300):
    """Overshoot (fraction of the step) of L1's joint ``joint`` after a step of its target, the leg lifted,
    the Appendix A low stiffness and damping x scale on every joint."""
    q = MODEL.nominal_joint_angles()
    q[0, 1:] = np.deg2rad(LIFTED_DEG)
    damping = MODEL.damping * scale
    for _ in range(600):
        emu.step(make_command(MODEL, q, damping=damping))
    start = emu.true_joint_state()[0][0, joint]
    target = q.copy()
    target[0, joint] += step_rad
    peak = -np.inf
    for _ in range(n_steps):
        emu.step(make_command(MODEL, target, damping=damping))
        peak = max(peak, emu.true_joint_state()[0][0, joint] - start)
    return (peak - step_rad) / step_rad


def test_lifted_leg_is_well_damped_at_appendix_a_damping_and_rings_at_a_tenth():
    emu = Emulator()
    try:
        emu.reset()
        full = [_step_overshoot(emu, 1.0, j) for j in range(3)]
        tenth = [_step_overshoot(emu, 0.1, j) for j in range(3)]
    finally:
        emu.close()
    assert max(full) < 0.12, f'Appendix A damping: joint step overshoot {np.round(full, 3)} (expected near-critical)'
    assert min(tenth) > 0.25, f'damping x 0.1: overshoot {np.round(tenth, 3)}; the tenth no longer rings?'


@pytest.mark.slow
def test_step_down_8cm_at_appendix_a_damping_stalls_without_the_loaded_swing_arming(tmp_path):
    """Short version (14 s). Without ``loaded_swing_arm_s`` the body stays at the edge at 1.0 (0.21 m; with it,
    0.48 m). The middle legs' swing feet stay on the upper plane and hardly move forward: they carry the body.
    Measured on the thesis' walking layer (THESIS_PROFILE; the step-climbing profile is the default)."""
    s = run_scenario(load_scenario('step_down_8cm'), tmp_path,
                     overrides={'duration_s': 14.0, 'walking.commands.joint_damping_scale': 1.0,
                                'walking.contact.loaded_swing_arm_s': 0.0, **flatten(THESIS_PROFILE, 'walking.')},
                     progress=False, plots=False, odometry=False)
    assert not s['fell']
    x = s['final_pose']['x']
    assert x < 0.30, (f'without the loaded-swing arming the 8 cm step down now gets to x {x:.3f} m at damping '
                      '1.0: the mechanism of docs/fidelity.md section 5 changed, re-measure')
    log = np.load(tmp_path / 'log.npz')
    window = log['t'] >= 5.0
    for i, leg in ((1, 'L2'), (4, 'R2')):
        swing = window & (log['phase'][:, i] == 1)
        touching = log['contact_gt'][swing, i].mean()
        forward = log['foot_velocity'][swing, i, 0].mean()
        assert touching > 0.9 and forward < 0.05, \
            f'{leg} swing: foot touching {touching:.2f} of the time, forward {forward * 1e3:.0f} mm/s (mechanism changed)'


def test_a_swing_leg_that_never_unloads_arms_collision_detection_after_loaded_swing_arm_s():
    """The dragging middle leg at the step edge: still loaded after loaded_swing_arm_s of swing, its load is
    a collision (the elevator then raises the foot); with 0 it is never armed."""
    q = MODEL.nominal_joint_angles()
    J = MODEL.jacobians(q)
    loaded = -np.einsum('lji,lj->li', J, np.tile([-4.0, 0.0, 10.0], (6, 1)))   # foot pushed along the ground
    phase = np.zeros(6, int)
    phase[1] = SWING
    for arm_s, expected in ((0.15, True), (0.0, False)):
        det = ContactDetector(MODEL, ContactParams(filter_time_s=0.0, loaded_swing_arm_s=arm_s))
        det.update(q, loaded, np.zeros(6, int), 0.001)
        hits = [bool(det.update(q, loaded, phase, 0.001).collision[1]) for _ in range(200)]
        assert any(hits) == expected, f'loaded_swing_arm_s {arm_s}: collision reported {any(hits)}'
        if expected:
            first = hits.index(True) + 1
            assert 140 <= first <= 160, f'armed after {first} ms of loaded swing, expected about 150'
