"""Walking fidelity: the Fig. 6.12 course terrain and scenario, foot slip and the real stability margin."""
import math

import numpy as np
import pytest

from crawler_bringup.batch import load_scenario, run_scenario
from crawler_bringup.foot_slip import summarize_slip
from crawler_hw_sim.terrain import course_completed, course_layout, resolve_terrain
from crawler_msgs_py.params import flatten
from crawler_walking.posture import STEP_CLIMBING_PROFILE, THESIS_PROFILE

COURSE = {'type': 'fig6_12_course', 'distance_m': 0.25, 'angle_deg': 15.0, 'height_m': -0.05}


def test_course_terrain_matches_its_height_function_and_the_thesis_description():
    """Ray casts onto the built course agree with Terrain.height_at; the levels are the thesis' sequence:
    15 deg slope up, plateau, 5 cm drop, 15 deg slope up, second plateau."""
    import pybullet as p

    from crawler_hw_sim.emulator import Emulator
    with Emulator(terrain=COURSE) as emu:
        emu.reset()
        c = course_layout(emu.terrain_spec)
        assert math.isclose(c['h1'] - c['h_lower'], 0.05) and c['h2'] > c['h1'], c
        worst = 0.0
        for x in np.arange(-0.2, c['x_end'] - 0.05, 0.07):
            for y in np.arange(-1.0, c['y_max'] - 0.05, 0.07):
                if abs(x - c['x_top1']) < 0.03 or abs(y - c['y_edge']) < 0.01:
                    continue       # the slope's end face and the edge itself
                hit = p.rayTest((x, y, 1.0), (x, y, -1.0), physicsClientId=emu.client_id)[0]
                if hit[0] == emu.body:
                    continue
                worst = max(worst, abs(hit[3][2] - emu.terrain.height_at(x, y)))
        assert worst < 2e-3, f'built course and height_at differ by {worst * 1e3:.1f} mm'
        assert emu.terrain.height_at(c['x_top1'] + 0.3, 0.0) == pytest.approx(0.08)
        assert emu.terrain.height_at(c['x_top1'] + 0.3, c['y_edge'] + 0.1) == pytest.approx(0.03)
        assert emu.terrain.height_at(c['x_top1'] + 0.3, c['y_top2'] + 0.1) == pytest.approx(0.11)
    spec = resolve_terrain(COURSE)
    assert course_completed(spec, (c['x_top1'] + 0.3, c['y_top2'] + 0.3, 0.2))
    assert not course_completed(spec, (c['x_top1'] + 0.3, c['y_edge'], 0.2))


def _hexagon_log(n=400, slide_leg=None, slide_mps=0.1):
    ang = np.radians([30, 90, 150, -30, -90, -150])
    feet = np.stack([0.2 * np.cos(ang), 0.2 * np.sin(ang), np.full(6, 0.008)], -1)
    t = np.arange(n) * 1e-3
    log = {'t': t, 'foot_position': np.tile(feet, (n, 1, 1)), 'foot_velocity': np.zeros((n, 6, 3)),
           'contact_gt': np.ones((n, 6)), 'phase': np.zeros((n, 6)), 'gt_position': np.zeros((n, 3))}
    log['phase'][:50] = 1      # every leg: one stance phase from 50 to 350 ms
    log['phase'][350:] = 1
    if slide_leg is not None:
        log['foot_velocity'][100:300, slide_leg, 0] = slide_mps
    return log


def test_slip_metric_zero_for_standing_feet_and_measures_a_sliding_stance_foot():
    s = summarize_slip(_hexagon_log())
    assert s['max_stance_slip_mm_s'] == 0.0 and s['real_margin_min_m'] > 0.15, s
    s = summarize_slip(_hexagon_log(slide_leg=1))
    leg = s['legs']['L2']
    assert leg['stance']['max_mm_s'] == pytest.approx(100.0) and leg['stance']['slid_mm'] == pytest.approx(20.0)
    assert leg['touch_down']['max_mm_s'] == 0.0 and leg['lift_off']['max_mm_s'] == 0.0
    # five feet that really stand still enclose the origin; the sliding one is not counted
    assert s['real_margin_min_m'] > 0.0 and s['real_margin_negative_s'] == 0.0
    log = _hexagon_log()
    log['foot_velocity'][350:380, 0, 0] = 0.15      # swing begun, the foot still on the ground: dragged
    s = summarize_slip(log)
    assert s['legs']['L1']['lift_off']['max_mm_s'] == pytest.approx(150.0), s['legs']['L1']
    assert s['legs']['L1']['stance']['max_mm_s'] == 0.0


def test_slip_metric_in_a_scenario_summary(tmp_path):
    s = run_scenario(load_scenario('flat_forward'), tmp_path, overrides={'duration_s': 4.0}, progress=False,
                     plots=False, save_log=False, odometry=False)
    fs = s['foot_slip']
    assert set(fs['legs']) == {'L1', 'L2', 'L3', 'R1', 'R2', 'R3'}
    assert set(fs['legs']['L1']) == {'touch_down', 'stance', 'lift_off'}
    assert fs['phase_margin_min_m'] > 0.0, 'the walking layer keeps its stance feet around the body'
    assert fs['real_margin_min_m'] is not None


@pytest.mark.slow
def test_fig6_12_course_completed_without_a_fall(tmp_path):
    """Thesis Fig. 6.12: slope up, sideways, 90 deg left turn on the plateau, the 5 cm edge, slope up onto the
    second plateau (the full 86 s timeline, about 1.5 min wall time)."""
    s = run_scenario(load_scenario('fig6_12_course'), tmp_path, progress=False, plots=False, save_log=False,
                     odometry=False)
    assert not s['fell'], f'fell at {s["fell_at_s"]} s'
    assert s['crossed'], f'not on the second plateau: final pose {s["final_pose"]}'
    assert 75.0 <= s['yaw_change_deg'] <= 105.0, s['yaw_change_deg']


def _settled(contact_model, steps=300):
    from crawler_hw_sim.emulator import Emulator
    emu = Emulator(params={'contact_model': contact_model})
    emu.reset()
    for _ in range(steps):
        emu.step()
    return emu


def test_contact_model_thesis_feet_only_collision_and_stored_contact_points():
    """Sec. 3.5: only the feet touch the ground; each stance foot is held at its stored contact point."""
    import pybullet as p
    full, thesis = _settled('full'), _settled('thesis')
    try:
        assert thesis.thesis_contact.anchored.all(), 'all six standing feet must hold a stored contact point'
        z_full, z_thesis = full.ground_truth()['position'][2], thesis.ground_truth()['position'][2]
        assert abs(z_full - z_thesis) < 0.005, f'standing height full {z_full:.4f} vs thesis {z_thesis:.4f} m'
        # sink the body into the ground: with the full model the body touches it, with the thesis' model only feet
        for emu in (full, thesis):
            pos, orn = p.getBasePositionAndOrientation(emu.body, physicsClientId=emu.client_id)
            p.resetBasePositionAndOrientation(emu.body, (pos[0], pos[1], 0.01), orn, physicsClientId=emu.client_id)
            p.performCollisionDetection(physicsClientId=emu.client_id)
        assert 'base_link' in full.link_contacts()
        touching = set(thesis.link_contacts())
        assert touching <= {f'{leg}_foot' for leg in ('L1', 'L2', 'L3', 'R1', 'R2', 'R3')}, touching
    finally:
        full.close()
        thesis.close()


def test_contact_model_thesis_slides_only_outside_the_friction_cone():
    """Eq. 3.23: a horizontal push inside the friction cone (0.4 mu m g) moves no contact point; one outside it
    (1.5 mu m g) makes the feet slide, at a speed bounded by v_slip_nom."""
    import pybullet as p
    for factor, slides in ((0.4, False), (1.5, True)):
        emu = _settled('thesis')
        try:
            tc = emu.thesis_contact
            m_g = 3.5 * 9.81
            start = tc.anchor.copy()
            speeds = []
            for _ in range(200):
                p.applyExternalForce(emu.body, -1, (factor * 0.8 * m_g, 0, 0), (0, 0, 0), p.LINK_FRAME,
                                     physicsClientId=emu.client_id)
                emu.step()
                speeds.append(tc.slip_speed_mps.max())
            moved = float(np.abs(tc.anchor - start)[:, 0].max())
            if slides:
                assert moved > 0.005, f'push of {factor} mu m g: contact points moved only {moved * 1e3:.1f} mm'
                assert max(speeds) <= 1.0 + 1e-9, 'eq. 3.23 slip speed is below v_slip_nom = 1 m/s'
            else:
                assert moved < 1e-4 and tc.slip_events == 0, f'push inside the cone slid {moved * 1e3:.2f} mm'
        finally:
            emu.close()


def test_posture_control_levels_a_nose_up_body_within_its_limits():
    """The summed support force leaning forward in base_link (body pitched nose up, as on the 8 cm step) makes the
    posture control rotate the foot targets: front feet up (legs shorter), hind feet down, at most max_angle_deg."""
    from crawler_walking.posture import PostureControl, PostureParams

    class Contact:
        support = np.ones(6, bool)
        pitch = math.radians(-17.0)        # nose up: the world's up leans towards the body's front
        force = np.tile([-math.sin(pitch) * 35.0 / 6, 0.0, math.cos(pitch) * 35.0 / 6], (6, 1))

    feet = np.array([[0.15, 0.15, -0.085], [0.0, 0.2, -0.085], [-0.15, 0.15, -0.085],
                     [0.15, -0.15, -0.085], [0.0, -0.2, -0.085], [-0.15, -0.15, -0.085]])
    off0 = np.zeros((6, 3))
    off = PostureParams(enabled=False, landing_hold_enabled=False)
    assert PostureControl(off).offsets(off0, feet, Contact(), 0.001) is off0, 'disabled: no change'
    pc = PostureControl(PostureParams(enabled=True, landing_hold_enabled=False))
    for _ in range(10000):
        off = pc.offsets(off0, feet, Contact(), 0.001)
    assert pc.pitch_deg == pytest.approx(-17.0, abs=0.1)
    assert pc.angle_deg == pytest.approx(-10.0), 'the rotation stops at max_angle_deg'
    assert off[0, 2] > 0.02 and off[2, 2] < -0.02 and abs(off[1, 2]) < 0.01, off[:, 2]
    flat = Contact()
    flat.force = np.tile([0.0, 0.0, 35.0 / 6], (6, 1))
    pc = PostureControl(PostureParams(enabled=True, landing_hold_enabled=False))
    assert pc.offsets(off0, feet, flat, 0.001) is off0 and pc.angle_deg == 0.0, 'level body: nothing to do'


@pytest.mark.slow
@pytest.mark.parametrize('reflexes', [True, False])
def test_step_up_8cm_on_the_thesis_contact_model_climbs_only_with_reflexes(tmp_path, reflexes):
    """Fig. 4.16-4.19 on contact_model thesis (short version, 20 s; the full 40 s run crosses with reflexes:
    x 1.19 m): with reflexes the body is well up the 30 deg face (the full contact model stalls at 0.30 m),
    without them the robot stays at the foot of the step."""
    s = run_scenario(load_scenario('step_up_8cm_thesis_model'), tmp_path,
                     overrides={'duration_s': 20.0, 'reflexes': reflexes}, progress=False, plots=False,
                     save_log=False, odometry=False)
    assert not s['fell']
    if reflexes:
        assert s['distance_m'] > 0.42, f'with reflexes the climb must go on: {s["distance_m"]:.3f} m in 20 s'
    else:
        assert s['distance_m'] < 0.2, f'without reflexes the robot stays at the step: {s["distance_m"]:.3f} m'


def test_swing_lifts_before_it_moves_and_lowers_vertically():
    """The return stroke with lift_fraction / lower_fraction (walking.yaml trajectory): the foot target stays over
    the lift-off point while it rises, then runs straight to the AEP target and comes down vertically; the swing
    duration (gait timing) is the same as without."""
    from crawler_description import default_model
    from crawler_walking.coordination import Coordinator, CoordinationParams

    def first_swing(params):
        c = Coordinator(default_model(), params)
        c.set_command(0.04, 0.0, 0.0)
        for _ in range(20000):
            out = c.step(0.001)
            if out.swing_started.any():
                break
        k = int(np.flatnonzero(out.swing_started)[0])
        track = [out.foot_targets_body[k].copy()]
        while True:
            out = c.step(0.001)
            if c.phase[k] != 1:
                return np.array(track)        # up to the last swing step
            track.append(out.foot_targets_body[k].copy())

    thesis = first_swing(CoordinationParams())
    lifted = first_swing(CoordinationParams(lift_fraction=0.15, lower_fraction=0.1))
    assert len(lifted) == len(thesis), 'the swing duration must not change'
    n = len(lifted)
    horizontal = np.linalg.norm(lifted[:, :2] - lifted[0, :2], axis=1)
    rise = lifted[:, 2] - lifted[0, 2]
    lift_end = int(0.15 * n) - 2
    assert horizontal[:lift_end].max() < 1e-9 and rise[lift_end] > 0.01, \
        f'foot must rise (by {rise[lift_end] * 1e3:.1f} mm) over its lift-off point first'
    assert np.linalg.norm(lifted[int(0.9 * n) + 2:, :2] - lifted[-1, :2], axis=1).max() < 1e-9, \
        'the last tenth of the swing comes down vertically'
    np.testing.assert_allclose(lifted[-1], thesis[-1], atol=1e-9, err_msg='same touch-down point')
    assert np.ptp(thesis[1:lift_end, 0]) > 1e-3, 'the thesis profile moves from the start (the contrast)'


def test_landing_hold_keeps_a_high_foothold_and_leaves_the_flat_alone():
    """posture.landing_hold_enabled: a foot finding support 30 mm above the stance plane (a step face) is held
    landing_press_m below that point while the gait drives its target down to the stance plane; a foot landing
    within the press depth (the flat) is not changed; once support is lost the hold is released."""
    from crawler_walking.posture import PostureControl, PostureParams

    class Contact:
        support = np.zeros(6, bool)
        force = np.zeros((6, 3))

    pc = PostureControl(PostureParams(enabled=False, landing_hold_enabled=True, landing_press_m=0.01))
    feet = np.tile([0.1, 0.15, -0.085], (6, 1))
    zero = np.zeros((6, 3))
    c = Contact()
    feet[0, 2] = -0.055          # L1 lands on the face, 30 mm above the stance plane
    feet[1, 2] = -0.080          # L2 lands on the flat, 5 mm above it (compliance)
    c.support = np.array([True, True, False, False, False, False])
    pc.offsets(zero, feet, c, 0.001)
    feet[:2, 2] = -0.085         # the swings end on the stance plane
    off = pc.offsets(zero, feet, c, 0.001)
    assert off[0, 2] == pytest.approx(0.02), f'held 10 mm below the landing point: {off[0, 2] * 1e3:.1f} mm'
    assert off[1, 2] == 0.0 and not off[2:].any(), 'a foot landing within the press depth keeps its target'
    feet[3, 2] = -0.065          # R1 swings 20 mm above the stance plane: step mode lifts it 1.5x as high
    off = pc.offsets(zero, feet, c, 0.001)
    assert off[3, 2] == pytest.approx(0.01), f'step mode: swing elevation x 1.5, got {off[3, 2] * 1e3:.1f} mm'
    feet[3, 2] = -0.085
    c.support = np.zeros(6, bool)
    for _ in range(300):
        off = pc.offsets(zero, feet, c, 0.001)
    assert not off.any(), 'released after support is lost'
    off = PostureParams(enabled=False, landing_hold_enabled=False)
    assert PostureControl(off).offsets(zero, feet, c, 0.001) is zero, 'disabled: no change'
    flat = PostureControl(PostureParams(enabled=False, landing_hold_enabled=True))
    feet = np.tile([0.1, 0.15, -0.085], (6, 1))
    feet[0, 2] = -0.080
    c.support = np.array([True, False, False, False, False, False])
    flat.offsets(zero, feet, c, 0.001)
    feet[1, 2] = -0.065
    assert not flat.offsets(zero, feet, c, 0.001).any(), 'a landing 5 mm high starts no step mode'


def test_the_step_climbing_profile_is_the_walking_default():
    """The behaviour beyond the thesis that crosses the 8 cm step up (posture.py) is what walking.yaml gives the
    walking layer; THESIS_PROFILE switches exactly those keys back to the thesis (the parameter classes' defaults)."""
    from crawler_walking.controller import WalkingController, load_walking_params
    from crawler_walking.coordination import CoordinationParams
    from crawler_walking.posture import PostureParams
    params = load_walking_params()
    for key, value in flatten(STEP_CLIMBING_PROFILE).items():
        section, name = key.split('.')
        assert params[section][name] == value, f'walking.yaml {key} = {params[section][name]!r}, expected {value!r}'
    wc = WalkingController()
    assert wc.posture.active and wc.posture.p.enabled and wc.posture.p.landing_hold_enabled
    assert wc.coord_params.lift_fraction == 0.12 and wc.coord_params.lower_fraction == 0.12
    assert set(flatten(THESIS_PROFILE)) == set(flatten(STEP_CLIMBING_PROFILE))
    thesis_posture, thesis_swing = PostureParams(), CoordinationParams()
    for key, value in flatten(THESIS_PROFILE).items():
        section, name = key.split('.')
        default = getattr(thesis_posture if section == 'posture' else thesis_swing, name)
        assert default == value, f'THESIS_PROFILE {key} = {value!r}, the parameter class has {default!r}'


@pytest.mark.slow
def test_step_up_8cm_crossed_on_the_full_contact_model(tmp_path):
    """Fig. 4.16-4.19 on the default emulator with the default walking layer, which goes beyond the thesis (the
    step-climbing profile of posture.py: landing hold, step mode, body levelling, the lift-first swing): crossed
    at about 20 s (24 s here; the full 40 s run ends at x 1.38 m). With the thesis' walking layer alone
    (THESIS_PROFILE) it stalls at 0.31 m."""
    s = run_scenario(load_scenario('step_up_8cm'), tmp_path, overrides={'duration_s': 24.0},
                     progress=False, plots=False, save_log=False, odometry=False)
    assert not s['fell']
    assert s['crossed'], f'the whole robot must be on the upper plane: x {s["final_pose"]["x"]:.3f} m'
