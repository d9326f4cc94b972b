"""Joint damping at the Appendix A value vs the walking layer's 0.1 (docs/fidelity.md, section 5).

The emulator's drive law is stable and well damped at the thesis' damping: a lifted leg's joint step response
at 1.0 overshoots by 0-7 % (measured), at the walking layer's default 0.1 by 40-55 % (the leg rings, which the
real drive with its smaller link inertia does not). The 8 cm step down is crossed at 0.1-0.5 and stalls at 1.0:
the robot balances on its middle legs at the edge, their swing cannot lift the foot off the upper plane, and the
loaded dragging foot sticks while the lightly loaded outer feet slide. The last test pins that known outcome so
that a change which lets 1.0 cross (and the default move to it) is noticed.
"""
import numpy as np
import pytest

from crawler_bringup.batch import load_scenario, run_scenario
from crawler_description import default_model
from crawler_hw_sim.emulator import Emulator, make_command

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
def test_step_down_8cm_at_appendix_a_damping_stalls_on_the_dragging_middle_legs(tmp_path):
    """Short version (14 s) of the measured contrast: at 1.0 the body stays at the edge (0.21 m, the default 0.1
    is past 0.40 m, tests/test_scenarios.py) while the middle legs' swing feet stay on the upper plane and hardly
    move forward (they carry the body)."""
    s = run_scenario(load_scenario('step_down_8cm'), tmp_path,
                     overrides={'duration_s': 14.0, 'walking.commands.joint_damping_scale': 1.0},
                     progress=False, plots=False, odometry=False)
    assert not s['fell']
    x = s['final_pose']['x']
    assert x < 0.30, (f'at the Appendix A damping the 8 cm step down now gets to x {x:.3f} m: re-measure the '
                      'short scenario set at 1.0 and make it the default (docs/fidelity.md section 5)')
    log = np.load(tmp_path / 'log.npz')
    window = log['t'] >= 5.0
    for i, leg in ((1, 'L2'), (4, 'R2')):
        swing = window & (log['phase'][:, i] == 1)
        touching = log['contact_gt'][swing, i].mean()
        forward = log['foot_velocity'][swing, i, 0].mean()
        assert touching > 0.9 and forward < 0.05, \
            f'{leg} swing: foot touching {touching:.2f} of the time, forward {forward * 1e3:.0f} mm/s (mechanism changed)'
