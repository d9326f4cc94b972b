"""The leg-loss settings study (crawler_bringup.leg_loss_study): run list, scenario shifting, aggregation."""
import pytest

from crawler_bringup import leg_loss_study as st


def test_runs_cover_every_setting_phase_and_leg():
    runs = st.study_runs(["L1", "L3"], [0.03], [0.0, 0.5])
    assert len(runs) == 2 * 1 * 4 * 2, f'expected 16 runs (2 legs x 4 settings x 2 phases), got {len(runs)}'
    assert {r[3] for r in runs} == set(st.SETTINGS), 'every setting of Fig. 5.11-5.13 must be in the study'


def test_shifted_scenario_moves_loss_and_recovery_and_sets_speed():
    base = st.shifted_scenario('L2', 0.03, 0.0)
    sc = st.shifted_scenario('L2', 0.05, 0.4)
    t_base = [e['t_s'] for e in base['leg_loss']]
    t_new = [e['t_s'] for e in sc['leg_loss']]
    assert [round(b - a, 9) for a, b in zip(t_base, t_new)] == [0.4] * len(t_base), \
        f'loss/recovery times must all move by the phase: {t_base} -> {t_new}'
    speeds = {c.get('vx_mps') for c in sc['commands'] if c.get('vx_mps')}
    assert speeds == {0.05}, f'walking commands must use the study speed, got {speeds}'


def _row(setting, drift, pamp, ramp, ph=0.0):
    return {'leg': 'L3', 'speed_mps': 0.03, 'phase_s': ph, 'setting': setting, 'fell': False,
            'distance_during_m': 1.0, 'yaw_drift_dps': drift, 'pitch_min_deg': -pamp / 2,
            'pitch_max_deg': pamp / 2, 'roll_min_deg': -ramp / 2, 'roll_max_deg': ramp / 2,
            'pitch_amplitude_deg': pamp, 'roll_amplitude_deg': ramp, 'wall_s': 1.0}


def test_aggregate_uses_absolute_yaw_drift_and_compares_both_against_neither(tmp_path):
    rows = [_row('cog+stiffness', -0.05, 3.0, 2.0), _row('cog+stiffness', 0.07, 4.0, 2.5, 0.35),
            _row('neither', 0.02, 6.0, 4.0), _row('neither', -0.6, 7.0, 5.0, 0.35)]
    agg = st.aggregate(rows)
    a = agg[('L3', 0.03, 'cog+stiffness')]
    assert abs(a['abs_yaw_drift_dps'][0] - 0.06) < 1e-12, 'mean |yaw drift| must average magnitudes, not signs'
    assert a['pitch_amplitude_deg'] == (3.5, 3.0, 4.0)
    comp = st.comparisons(agg)[('L3', 0.03)]
    assert comp['abs_yaw_drift_dps'][2] and comp['pitch_amplitude_deg'][2] and comp['roll_amplitude_deg'][2]
    md = st.format_markdown(agg, st.comparisons(agg), [0.0, 0.35])
    assert 'NOT smaller' not in md and 'cog+stiffness' in md
    st.plot_study(agg, tmp_path / 'p.png')
    assert (tmp_path / 'p.png').stat().st_size > 5000, 'the study figure was not written'


def test_short_study_scenario_loses_at_5_s_and_stops_at_the_recovery():
    sc = st.shifted_scenario('L3', 0.03, 0.0, short=True)
    assert [e['t_s'] for e in sc['leg_loss']] == [st.SHORT_LOSS_S, st.SHORT_RECOVERY_S]
    assert sc['duration_s'] == st.SHORT_RECOVERY_S and 'expect' not in sc


def test_lost_hind_leg_rests_clear_of_the_ground_while_the_body_tilts_towards_it():
    """The mechanism behind the L3 yaw drift (docs/fidelity.md sec. 6): with the lost leg resting 35 mm up, the
    body tilting towards the missing corner put its foot on the ground 12-21 % of the time (dragged at about
    55 mm/s: a yaw moment to the left, larger with the stiffer remaining legs: stiffness x2 alone drifted
    +0.55 deg/s). At the 60 mm rest it never touches. Stiffness x2 and no COG shift: the worst case."""
    from crawler_bringup.closed_loop import event_queues, apply_event
    from crawler_bringup.scenario_file import apply_overrides, check_scenario, scenario_walking_params
    from crawler_hw_sim.emulator import DT_S, Emulator
    from crawler_msgs_py.layout import LEGS
    from crawler_walking.controller import WalkingController
    sc = st.shifted_scenario('L3', 0.03, 0.0)
    sc['leg_loss'] = [{'t_s': 2.0, 'lost': ['L3']}]
    sc = check_scenario(apply_overrides(sc, ['cog_shift=off']))
    emu = Emulator(params=dict(sc.get('hw_sim') or {}), terrain={'type': 'flat'})
    try:
        params = scenario_walking_params(sc)
        wc = WalkingController(params=params)
        wc.set_safety_value(bool(params['safety']['safety_value']))
        sample = emu.reset()
        wc.reset(sample)
        queues = event_queues(sc)
        heads = [0] * len(queues)
        touching, steps = 0, 0
        for _ in range(int(12.0 / DT_S)):
            for qi, (kind, q) in enumerate(queues):
                while heads[qi] < len(q) and float(q[heads[qi]].get('t_s', 0.0)) <= sample.stamp_s + 1e-9:
                    apply_event(kind, q[heads[qi]], wc, emu)
                    heads[qi] += 1
            sample = emu.step(wc.step(sample))
            if sample.stamp_s > 3.0:          # after the rest transition (0.5 s)
                steps += 1
                touching += bool(emu.foot_contacts()[LEGS.index('L3')])
    finally:
        emu.close()
    assert wc.lost == ('L3',), wc.lost
    assert touching == 0, f'the lost L3 foot touched the ground in {touching} of {steps} steps (dragging turns the robot)'


def test_right_leg_and_intact_baseline_scenarios():
    sc = st.shifted_scenario('R3', 0.03, 0.0, short=True)
    assert [e['lost'] for e in sc['leg_loss']] == [['R3'], []], f'R3 must be the lost leg: {sc["leg_loss"]}'
    base = st.shifted_scenario(st.INTACT, 0.03, 0.0, short=True)
    assert [e['lost'] for e in base['leg_loss']] == [[], []], 'the baseline loses no leg'
    assert [e['t_s'] for e in base['leg_loss']] == [e['t_s'] for e in sc['leg_loss']], \
        'the baseline must be measured over the same interval'
    runs = st.study_runs(['L1'], [0.03], [0.0], ['cog+stiffness', 'neither'], baseline=True)
    assert runs[0] == (st.INTACT, 0.03, 0.0, 'neither') and len(runs) == 3, runs


def test_induced_drift_subtracts_the_intact_gait_of_the_same_speed_and_phase():
    rows = [_row('cog+stiffness', -0.30, 3.0, 2.0), _row('neither', 0.05, 6.0, 4.0),
            {**_row('neither', -0.09, 2.0, 1.0), 'leg': st.INTACT}]
    agg = st.aggregate(rows)
    assert abs(agg[('L3', 0.03, 'neither')]['induced_yaw_drift_dps'][0] - 0.14) < 1e-12
    comp = st.comparisons(agg)[('L3', 0.03)]
    assert comp['abs_induced_yaw_drift_dps'][:2] == pytest.approx((0.21, 0.14))
    assert not comp['abs_yaw_drift_dps'][2] and not comp['abs_induced_yaw_drift_dps'][2]
    md = st.format_markdown(agg, st.comparisons(agg), [0.0])
    assert 'leg-loss-induced' in md and 'NOT smaller' in md


def _both_vs_neither(leg, tmp_path, extra=()):
    rows = [st.run_one((leg, 0.03, 0.0, s, str(tmp_path), extra, True)) for s in ('cog+stiffness', 'neither')]
    for r in rows:
        assert not r['fell'], f'{leg} lost, {r["setting"]}: the robot fell'
    return abs(rows[0]['yaw_drift_dps']), abs(rows[1]['yaw_drift_dps'])


@pytest.mark.slow
def test_front_leg_lost_the_measures_reduce_the_yaw_drift(tmp_path):
    """Fig. 5.11 for a front leg (the --short study, 30 mm/s; measured 0.042 vs 0.063 deg/s for L1 at the
    defaults; 0.163 vs 0.129 with the opt-in stance-load feed-forward, which fails it)."""
    both, neither = _both_vs_neither('L1', tmp_path)
    assert both < neither, f'L1 lost: |yaw drift| with COG shift + stiffness x2 {both:.3f} >= without {neither:.3f}'


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason='open at the defaults: with a hind leg lost the COG shift turns the robot '
                                       '(L3: 0.312 vs 0.027 deg/s); with the opt-in stance-load feed-forward it '
                                       'passes (test below; docs/leg_loss_study.md)')
def test_hind_leg_lost_the_measures_reduce_the_yaw_drift(tmp_path):
    """Fig. 5.11 for a hind leg (the --short study, 30 mm/s)."""
    both, neither = _both_vs_neither('L3', tmp_path)
    assert both < neither, f'L3 lost: |yaw drift| with COG shift + stiffness x2 {both:.3f} >= without {neither:.3f}'


@pytest.mark.slow
@pytest.mark.parametrize('leg', ['L3', 'R3'])
def test_with_the_stance_load_feedforward_the_measures_keep_a_lost_hind_leg_straight(tmp_path, leg):
    """With commands.stance_load_feedforward 1 (STANCE_LOAD_PROFILE) the loaded legs no longer deflect under the
    weight, the deflection that changed over the stance sweep and turned the robot: with COG shift + stiffness x2
    (the walking layer's leg-loss response) the yaw drift falls from L3 0.312 / R3 0.373 deg/s to 0.033 / 0.045
    (the --short study, 30 mm/s; docs/leg_loss_study.md). Compared with "neither" (the Fig. 5.11 statement) R3
    passes (0.045 vs 0.082), and L3 (0.033 vs 0.087)."""
    from crawler_msgs_py.params import flatten
    from crawler_walking.posture import STANCE_LOAD_PROFILE
    extra = tuple(f'{k}={v}' for k, v in flatten(STANCE_LOAD_PROFILE, 'walking.').items())
    r = st.run_one((leg, 0.03, 0.0, 'cog+stiffness', str(tmp_path), extra, True))
    assert not r['fell'], f'{leg} lost with the stance-load feed-forward: the robot fell'
    assert abs(r['yaw_drift_dps']) < 0.1, \
        f'{leg} lost, COG shift + stiffness x2, stance-load feed-forward: yaw drift {r["yaw_drift_dps"]:+.3f} deg/s'
