"""The leg-loss settings study (crawler_bringup.leg_loss_study): run list, scenario shifting, aggregation."""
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
