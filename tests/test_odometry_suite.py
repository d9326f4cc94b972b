"""The odometry measures (crawler_odometry.metrics) on synthetic trajectories, the course suite's generation, and a
small fast subset of the suite through the closed loop with asserted bounds."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crawler_odometry import metrics


def _line(duration_s=20.0, v=0.03, sway_m=0.005, dt=0.001):
    t = np.arange(0.0, duration_s, dt)
    p = np.stack([v * t + sway_m * np.sin(2 * np.pi * 0.8 * t), 0.8 * sway_m * np.sin(2 * np.pi * 0.4 * t),
                  0.4 * sway_m * np.sin(2 * np.pi * 1.6 * t)], axis=1)
    return t, p


def test_body_sway_does_not_count_as_path():
    t, p = _line()
    raw = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    s = metrics.smoothed_path(t, p)
    assert raw > 1.1 * 0.6, f'the synthetic sway should inflate the 1 kHz path (raw {raw:.3f} m)'
    assert s[-1] == pytest.approx(0.6, rel=0.01), f'smoothed path {s[-1]:.4f} m, expected the 0.6 m travelled'
    # walking on the spot: sway only
    t2, p2 = _line(v=0.0)
    assert metrics.smoothed_path(t2, p2)[-1] < 0.02, 'sway on the spot must not become path'


def _yaw_rot(yaw):
    return Rotation.from_euler('z', np.asarray(yaw)[:, None])


def test_scale_error_gives_endpoint_and_relative_error_in_percent():
    t, p = _line(duration_s=40.0, sway_m=0.0)
    R = _yaw_rot(np.zeros(len(t)))
    e = metrics.segment_errors(t, 1.02 * p, R, p, R)
    assert e['endpoint_pct'] == pytest.approx(2.0, abs=0.05), e
    assert e['rpe_median_pct'] == pytest.approx(2.0, abs=0.05) and e['rpe_pieces'] > 5, e
    assert math.isnan(e['yaw_per_90_deg']), 'no turning: no yaw-per-90-deg figure'


def test_cancelling_segment_errors_show_up_per_segment():
    """The heading is +3 deg off in the first half and -3 deg in the second: the sideways drifts cancel at the end
    of the run, the segments show them."""
    t, p = _line(sway_m=0.0)
    yaw_err = np.radians(3.0 * np.clip(t / 0.5, 0.0, 1.0) - 6.0 * np.clip((t - 10.0) / 0.5, 0.0, 1.0))
    R_gt = _yaw_rot(np.zeros(len(t)))
    R_est = _yaw_rot(yaw_err)
    # the position estimate follows its own (wrong) heading
    v = np.gradient(p, t, axis=0)
    p_est = np.concatenate([[p[0]], p[0] + np.cumsum(R_est.apply(v)[1:] * np.diff(t)[:, None], axis=0)])
    res = metrics.trajectory_errors(t, {'fused': (p_est, R_est)}, p, R_gt,
                                    segments=[('first', 0.0, 10.0), ('second', 10.0, t[-1])])
    whole = res['whole']['fused']
    first, second = (s['fused'] for s in res['segments'])
    assert whole['endpoint_pct'] < 0.5, f'whole run: the drifts cancel ({whole["endpoint_pct"]:.2f} %)'
    assert first['endpoint_pct'] == pytest.approx(100 * math.radians(3.0), rel=0.1), first
    assert second['endpoint_pct'] > 4.0, f'second segment: {second["endpoint_pct"]:.2f} %'
    assert first['yaw_error_deg'] == pytest.approx(3.0, abs=0.05)
    assert second['yaw_error_deg'] == pytest.approx(-6.0, abs=0.05)


def test_yaw_error_per_90_deg_turned():
    t = np.arange(0.0, 12.0, 0.001)
    yaw = np.radians(9.0) * t                    # 108 deg
    p = np.zeros((len(t), 3))
    e = metrics.segment_errors(t, p, _yaw_rot(1.04 * yaw), p, _yaw_rot(yaw))
    assert e['turned_deg'] == pytest.approx(108.0, abs=1.0)
    assert e['yaw_per_90_deg'] == pytest.approx(3.6, abs=0.1), e
    assert math.isnan(e['endpoint_pct']), 'turning on the spot: no % of path'


def test_ground_truth_slip_is_the_slipping_foot_only():
    from crawler_odometry.synthetic import synth_walk
    clean = synth_walk(duration_s=4.0)
    clean['contact_gt'] = clean['gt_contact']
    s = metrics.foot_slip(clean, drive_stiffness_nm_per_rad=0.0, radius_m=0.0)
    assert np.linalg.norm(s['cum'][-1]) < 1e-6, f'feet fixed in the world: no slip, got {s["cum"][-1]}'
    slipping = synth_walk(duration_s=4.0, slip_leg='L2', slip_velocity_m_s=0.01, slip_window=(1.0, 3.0))
    slipping['contact_gt'] = slipping['gt_contact']
    s = metrics.foot_slip(slipping, drive_stiffness_nm_per_rad=0.0, radius_m=0.0)
    assert s['per_leg_m'][1] > 10 * max(np.delete(s['per_leg_m'], 1)), f'L2 slips, the others do not: {s["per_leg_m"]}'
    assert np.linalg.norm(s['cum'][-1]) > 1e-3, 'the slipping foot moves the load-weighted mean of the stance feet'


def test_evo_agrees_with_the_own_figures():
    pytest.importorskip('evo')
    from crawler_odometry.evo_check import evo_figures
    t, p = _line(duration_s=40.0)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    p_est = p * np.array([1.03, 1.0, 1.0])          # 3 % long
    ev = evo_figures(t, p_est, q, p, q)
    own = metrics.segment_errors(t, p_est, Rotation.from_quat(q), p, Rotation.from_quat(q))
    assert ev['ape_final_m'] == pytest.approx(own['endpoint_error_m'], rel=1e-6), (ev, own['endpoint_error_m'])
    assert ev['ape_rmse_m'] == pytest.approx(ev['own_ape_rmse_m'], rel=1e-6)
    assert ev['rpe_median_pct'] == pytest.approx(own['rpe_median_pct'], abs=0.5), (ev, own['rpe_median_pct'])


def test_the_suite_has_both_halves_of_every_family_and_covers_the_issue():
    from crawler_bringup import odometry_suite as su
    cs = su.courses()
    assert len(cs) >= 24, f'{len(cs)} courses'
    for fam in su.FAMILIES:
        halves = sorted(c['course']['half'] for c in cs if c['course']['family'] == fam)
        assert halves == ['held-out', 'tuning'], f'{fam}: {halves}'
    assert su.courses() == cs, 'the courses must be reproducible from the seed'
    speeds = [c['commands'][-1].get('vx_mps', 0) for c in cs if c['course']['family'].startswith('flat')]
    assert min(speeds) < 0.025 and max(speeds) > 0.06, speeds
    assert {c.get('safety_value') for c in cs if c['terrain']['type'] == 'step'} == {0, 1}
    assert any(c.get('joint_stiffness_factor', 1.0) == 2.0 for c in cs)
    assert {c['course']['drawn'].get('lost_leg') for c in cs} - {None}, 'leg-loss courses'


def test_every_course_is_a_valid_scenario():
    from crawler_bringup import odometry_suite as su
    from crawler_bringup.scenario_file import check_scenario
    for c in su.courses():
        check_scenario({k: v for k, v in c.items() if k != 'course'}, c['name'])     # raises naming the key


def test_the_fig_6_12_courses_walk_the_real_course_at_their_drawn_speed():
    """Both halves on the scenario's Fig. 6.12 terrain (slope, plateau, 5 cm edge, second slope), at different
    drawn speeds, each covering the ground of the scenario's timeline (the same turn, the same distances)."""
    from crawler_bringup import odometry_suite as su
    from crawler_bringup.scenario_file import load_scenario

    def ground(cmds, duration_s):
        ends = [c['t_s'] for c in cmds[1:]] + [duration_s]
        return [(math.hypot(c.get('vx_mps', 0.0), c.get('vy_mps', 0.0)) * (b - c['t_s']),
                 c.get('wz_dps', 0.0) * (b - c['t_s'])) for c, b in zip(cmds, ends)]
    ref = load_scenario('fig6_12_course')
    expected = ground(ref['commands'], ref['duration_s'])
    fig = [c for c in su.courses() if c['course']['family'] == 'fig_6_12']
    assert [c['terrain'] for c in fig] == [ref['terrain']] * 2, 'the Fig. 6.12 courses need the real terrain'
    assert fig[0]['course']['drawn']['speed_mps'] != fig[1]['course']['drawn']['speed_mps'], 'drawn per half'
    for c in fig:
        got = ground(c['commands'], c['duration_s'])
        assert np.allclose(np.array(got)[:, 0], np.array(expected)[:, 0], atol=5e-3), f'{c["name"]}: {got} (m)'
        assert np.allclose(np.array(got)[:, 1], np.array(expected)[:, 1], atol=0.5), f'{c["name"]}: {got} (deg)'


@pytest.mark.parametrize('family,duration_s', [('flat_fast', 8.0), ('turn_spot', 7.0), ('sideways', 10.0)])
def test_a_short_course_of_the_suite_meets_its_bounds(tmp_path, family, duration_s):
    """Two short courses through the closed loop (emulator + walking layer), the odometry as in the node."""
    from crawler_bringup import odometry_suite as su
    sc = su.make_course(family, 1)                       # held-out instances
    sc['duration_s'] = duration_s
    sc['course']['half'] = 'held-out'
    r = su.evaluate_course(sc, su.simulate_course(sc, tmp_path))
    f, s1 = r['fused'], r['stage1']
    assert max(f['pitch_rms_deg'], f['roll_rms_deg']) <= 2.0, f
    if family == 'flat_fast':
        assert f['path_m'] > 0.3, f'the robot should have walked: {f["path_m"]:.2f} m'
        assert f['endpoint_pct'] <= 4.0, f'flat floor: {f["endpoint_pct"]:.2f} % of the path'
        assert f['endpoint_pct'] <= s1['endpoint_pct'] + 1.5, \
            f'fused {f["endpoint_pct"]:.2f} % vs stage 1 {s1["endpoint_pct"]:.2f} % of the path'
    elif family == 'sideways':
        # stretch reflexes select the rough set here; its rolling-foot pairing keeps the sideways lever right
        # (sphere-centre pairing made 6 % of the path on the suite's sideways courses)
        assert f['path_m'] > 0.2, f'the robot should have walked sideways: {f["path_m"]:.2f} m'
        assert f['endpoint_pct'] <= 3.0, f'sideways on the floor: {f["endpoint_pct"]:.2f} % of the path'
    else:
        assert f['turned_deg'] > 40.0, f
        assert f['yaw_per_90_deg'] <= 4.0, f'turning: {f["yaw_per_90_deg"]:.2f} deg per 90 deg'


def test_error_parts_split_a_short_estimate_and_a_heading_error():
    """A 3 % short estimate is an error along the motion; a heading error turns the path: the part 'from yaw'."""
    t, p = _line(duration_s=20.0, sway_m=0.0)
    R = _yaw_rot(np.zeros(len(t)))
    e = metrics.segment_errors(t, 0.97 * p, R, p, R)
    assert e['parts']['along_m'] == pytest.approx(-0.03 * 0.6, abs=1e-4), e['parts']
    assert abs(e['parts']['across_m']) < 1e-6 and abs(e['parts']['yaw_part_m'][1]) < 1e-9, e['parts']
    yaw_err = np.radians(2.0) * np.clip(t / 0.5, 0.0, 1.0)
    R_est = _yaw_rot(yaw_err)
    v = np.gradient(p, t, axis=0)
    p_est = np.concatenate([[p[0]], p[0] + np.cumsum(R_est.apply(v)[1:] * np.diff(t)[:, None], axis=0)])
    neglected = np.zeros(len(t), bool)
    neglected[5000:6000] = True                    # 1 s at 30 mm/s
    e = metrics.segment_errors(t, p_est, R_est, p, R, yaw_est=yaw_err, neglected=neglected)
    assert e['parts']['yaw_part_m'][1] == pytest.approx(e['parts']['across_m'], rel=0.02), e['parts']
    assert e['parts']['lost_m'][0] == pytest.approx(0.03, rel=0.01), e['parts']


def _nominal_feet():
    from crawler_description.model import default_model
    return np.ascontiguousarray(default_model().nominal_foot_positions(), float)


MODEL_FEET = _nominal_feet()


def _over_a_gap(params, field, value, gap=(3.0, 3.3), **walk):
    """(x travelled, yaw turned) by the estimate over ``gap`` while four legs (L1, L2, R1, R2) carry gait_state
    ``field`` = ``value`` (out of the fit) on a synthetic walk (``synth_walk`` arguments ``walk``, default 30 mm/s)."""
    from crawler_msgs_py.layout import GaitState, JointSample
    from crawler_odometry.estimator import LegOdometry
    from crawler_odometry.synthetic import synth_walk
    log = synth_walk(duration_s=4.0, stand_s=0.2, **({'vx': 0.03} | walk))
    odo = LegOdometry(params=params)
    x, yaw = {}, {}
    for k in range(len(log['t'])):
        tk = float(log['t'][k])
        g = GaitState()
        if gap[0] <= tk < gap[1]:
            for leg in ('L1', 'L2', 'R1', 'R2'):
                g.legs[leg][field] = value
        odo.set_gait_state(g)
        e = odo.update(JointSample(tk, log['position'][k].reshape(6, 3), log['velocity'][k].reshape(6, 3),
                                   log['effort'][k].reshape(6, 3)))
        x[round(tk, 3)], yaw[round(tk, 3)] = e.position[0], e.rpy[2]
    return x[gap[1]] - x[gap[0]], yaw[gap[1]] - yaw[gap[0]]


def _moved_over_a_gap(params, field, value, gap=(3.0, 3.3)):
    return _over_a_gap(params, field, value, gap)[0]


def test_increments_lost_for_want_of_three_stance_feet_are_bridged():
    """Four legs reported lost for 0.3 s while walking at 30 mm/s: the two that remain cannot make a fit. The
    increments are bridged by the recent mean velocity instead of being lost (leg-loss courses); off, the estimate
    stands still over the gap (the two-foot increment, which measures the moments with two stance feet, off)."""
    moved = {bridge: _moved_over_a_gap({'stage1': {'bridge_insufficient': bridge, 'two_foot_increment_lost_leg': False}},
                                       'phase', 2.0)
             for bridge in (True, False)}
    assert moved[True] == pytest.approx(0.03 * 0.3, rel=0.25), f'bridged: {1000 * moved[True]:.1f} mm over the gap'
    assert abs(moved[False]) < 1e-4, f'not bridged: the estimate should stand still ({1000 * moved[False]:.2f} mm)'


def test_without_a_lost_leg_the_gap_is_bridged_only_if_configured():
    """The same gap made by search reflexes (no leg lost): bridged unless ``bridge_insufficient_needs_lost_leg``,
    under which only a gait walking around a lost leg is bridged (six legs: a loading transient)."""
    for needs_lost, bridged in ((False, True), (True, False)):
        moved = _moved_over_a_gap({'stage1': {'bridge_insufficient': True,
                                              'bridge_insufficient_needs_lost_leg': needs_lost}}, 'search', 1.0)
        if bridged:
            assert moved == pytest.approx(0.03 * 0.3, rel=0.25), f'not bridged: {1000 * moved:.1f} mm over the gap'
        else:
            assert abs(moved) < 1e-4, f'bridged without a lost leg: {1000 * moved:.2f} mm over the gap'


def test_two_stance_feet_around_a_lost_leg_give_the_turn_the_bridge_misses():
    """Turning at 0.2 rad/s, four legs lost for 0.16 s while the two others (L3, R3) stand: the bridging velocity
    has no turn in it, the two feet's increment (``two_foot_increment_lost_leg``) has it, and their translation."""
    gap, wz, vx = (3.22, 3.38), 0.2, 0.02
    runs = {on: _over_a_gap({'stage1': {'two_foot_increment_lost_leg': on}}, 'phase', 2.0, gap, vx=vx, wz=wz)
            for on in (True, False)}
    turned = wz * (gap[1] - gap[0])
    (x_on, yaw_on), (_, yaw_off) = runs[True], runs[False]
    assert yaw_on == pytest.approx(turned, rel=0.1), \
        f'two feet: {math.degrees(yaw_on):.2f} deg over the gap, truth {math.degrees(turned):.2f}'
    assert abs(yaw_off) < 0.1 * turned, f'bridged: {math.degrees(yaw_off):.2f} deg (no turn expected)'
    assert x_on == pytest.approx(vx * (gap[1] - gap[0]), rel=0.15), f'two feet: {1000 * x_on:.2f} mm along'


def test_a_discarded_three_foot_fit_takes_the_translation_of_its_two_feet_that_agree():
    """Three stance feet, the body moves 0.1 mm and one foot slides 0.5 mm more: the translation of the feet that
    agree is the body's, where the plain mean of the three is off by a third of the slide."""
    from crawler_odometry.stage1 import agreeing_feet_translation_into
    prev = MODEL_FEET.copy()
    curr = prev + (1e-4, 0.0, 0.0)
    curr[3] += (5e-4, 2e-4, 0.0)                        # R1 slides
    w = np.array([1.0, 0.0, 1.0, 1.0, 0.0, 0.0])        # L1, L3, R1 in the fit
    t = np.zeros(3)
    assert agreeing_feet_translation_into(prev, curr, w, np.eye(3), t)
    assert np.allclose(t, (1e-4, 0.0, 0.0), atol=1e-12), f'translation {t} m, expected the agreeing feet\'s'
    assert not agreeing_feet_translation_into(prev, curr, np.array([1.0, 0, 0, 1.0, 0, 0]), np.eye(3), t), \
        'two feet are no three-foot fit'


def test_the_demo_course_is_a_valid_scenario_with_its_segments():
    from crawler_bringup import odometry_suite as su
    from crawler_bringup.scenario_file import check_scenario
    sc = su.demo_course()
    check_scenario({k: v for k, v in sc.items() if k != 'course'}, 'demo')
    assert [s[0] for s in sc['course']['segments']] == ['flat walk', 'turn', 'step', 'leg loss', 'recovery']
    assert sc['leg_loss'][0] == {'t_s': 20.0, 'lost': ['L1']}, sc['leg_loss']
    assert sc['terrain']['type'] == 'step' and sc['duration_s'] == 31.0
