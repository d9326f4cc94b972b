"""Lift-off and touch-down of the walking layer beyond the thesis (docs/fidelity.md sec. 2): the foot lifts and
lowers over its ground point (``trajectory.ground_fixed_lift_lower``) and a lifting leg drains its horizontal
pre-stress towards the measured foot (``trajectory.liftoff_release_rate_per_s``)."""
import copy

import numpy as np

from crawler_description import default_model
from crawler_msgs_py.layout import JointSample
from crawler_walking.controller import WalkingController, load_walking_params
from crawler_walking.coordination import CoordinationParams, Coordinator

VX = 0.04
DT = 0.001


def _first_swing_in_world(params):
    """(world x of the first swinging foot target per swing step, its swing progress): the body moves at VX."""
    c = Coordinator(default_model(), params)
    c.set_command(VX, 0.0, 0.0)
    k = 0
    while True:
        out = c.step(DT)
        k += 1
        if out.swing_started.any():
            break
    leg = int(np.flatnonzero(out.swing_started)[0])
    xs, ss = [], []
    while c.phase[leg] == 1:
        xs.append(VX * DT * k + out.foot_targets_body[leg, 0])
        ss.append(out.swing_progress[leg])
        out = c.step(DT)
        k += 1
    return np.array(xs), np.array(ss)


def test_ground_fixed_lift_and_lower_keep_the_foot_over_its_ground_point():
    """With the lift-first swing the target stays over the lift-off point in the body frame, so a foot still on
    the ground is dragged at the walking speed; ground_fixed_lift_lower keeps it fixed in the world while it
    lifts and while it lowers. The swing duration (gait timing) does not change."""
    lift, lower = 0.15, 0.1
    body, body_s = _first_swing_in_world(CoordinationParams(lift_fraction=lift, lower_fraction=lower))
    ground, ground_s = _first_swing_in_world(CoordinationParams(lift_fraction=lift, lower_fraction=lower,
                                                                ground_fixed_lift_lower=True))
    assert len(ground) == len(body), 'the swing duration must not change'
    lifting = (ground_s > 0.005) & (ground_s < lift - 0.005)
    lowering = (ground_s > 1.0 - lower + 0.005) & (ground_s < 0.995)
    for name, part in (('lift', lifting), ('lower', lowering)):
        v_ground = np.diff(ground)[part[1:]] / DT
        v_body = np.diff(body)[part[1:]] / DT
        assert np.abs(v_ground).max() < 1e-6, f'{name}: the foot target moves over the ground ({v_ground.max():.4f} m/s)'
        np.testing.assert_allclose(v_body, VX, atol=1e-6, err_msg=f'{name}: body-fixed profile moves at the walking '
                                                                   'speed (the contrast)')


def _lift_phase_targets(release_rate, offset_m):
    """Walk the WalkingController on joint angles that follow its command, except that the first leg to lift
    stands ``offset_m`` (x) away from its commanded foot from lift-off on (the loaded stance leg's horizontal
    deflection). Returns (commanded foot x at the swing start, at the end of the lift part, the measured x)."""
    params = copy.deepcopy(load_walking_params())
    params['trajectory'].update(ground_fixed_lift_lower=False, liftoff_release_rate_per_s=release_rate)
    params['failure_detection']['enabled'] = False     # the held leg's readings would look stale
    wc = WalkingController(params=params)
    model = wc.model
    q = model.nominal_joint_angles()
    zero = np.zeros_like(q)
    wc.reset(JointSample(0.0, q, zero, zero))
    leg, held, start_x = None, None, None
    for k in range(1, 4000):
        wc.set_command(VX, 0.0, 0.0)
        measured = q.copy()
        if held is not None:
            measured[leg] = model.ik(np.tile(held, (6, 1))).q[leg]     # only this leg's row is used
        cmd = wc.step(JointSample(DT * k, measured, zero, zero))
        q = np.asarray(cmd.position, float).copy()
        out = wc.out
        if leg is None and out.swing_started.any():
            leg = int(np.flatnonzero(out.swing_started)[0])
            start_x = model.fk(q)[leg, 0]
            held = model.fk(q)[leg] + np.array([offset_m, 0.0, 0.0])
        elif leg is not None and out.swing_progress[leg] >= 0.9 * wc.coord_params.lift_fraction:
            return start_x, model.fk(q)[leg, 0], held[0]
    raise AssertionError(f'no lift phase ended (first swinging leg {leg})')


def test_lifting_leg_drains_its_horizontal_pre_stress_towards_the_measured_foot():
    """liftoff_release_rate_per_s: while the foot lifts, the commanded foot moves towards where the foot really
    is (forward kinematics of the measured angles), so the deflection of the loaded leg does not spring free as
    it unloads; 0 (the thesis' walking layer) leaves the target where it was."""
    offset = 0.003
    start, end, measured = _lift_phase_targets(50.0, offset)
    assert end - start > 0.8 * offset, (f'the target must drain most of the {offset * 1e3:.0f} mm deflection in '
                                        f'the lift part: moved {(end - start) * 1e3:.2f} mm')
    assert end <= measured + 1e-4, 'the target must not overshoot the measured foot'
    start0, end0, _ = _lift_phase_targets(0.0, offset)
    assert abs(end0 - start0) < 1e-6, f'rate 0: the target stays ({(end0 - start0) * 1e3:.3f} mm)'


def test_turn_on_the_spot_keeps_the_real_stance_margin_positive(tmp_path):
    """turn_in_place, 5 s (two and a half step cycles): lifted and lowered over the ground point, the feet do not
    skid in at touch-down and the body stays inside the polygon of the feet that really stand (ground truth,
    foot_slip.py): measured 10 mm/s touch-down slip and a real margin of at least +75 mm. With the swing moving
    with the body, L1 skids in at 43-49 mm/s at 2.0 s while L2 lifts and the real margin touches -2 mm
    (docs/fidelity.md sec. 2)."""
    from crawler_bringup.batch import load_scenario, run_scenario

    def slip(ground_fixed):
        s = run_scenario(load_scenario('turn_in_place'), tmp_path / str(ground_fixed),
                         overrides={'duration_s': 5.0, 'walking.trajectory.ground_fixed_lift_lower': ground_fixed},
                         progress=False, plots=False, save_log=False, odometry=False)
        assert not s['fell']
        return s['foot_slip']

    now, before = slip(True), slip(False)
    assert now['real_margin_negative_s'] == 0.0, (f'real margin below 0 for {now["real_margin_negative_s"]:.3f} s '
                                                  f'(min {now["real_margin_min_m"] * 1e3:.0f} mm)')
    assert now['max_touch_down_slip_mm_s'] < 0.5 * before['max_touch_down_slip_mm_s'], \
        f'touch-down slip {now["max_touch_down_slip_mm_s"]:.0f} vs {before["max_touch_down_slip_mm_s"]:.0f} mm/s'
