"""Kinematic gait simulator: the thesis' gait results (sec. 4.2, 5.2, 5.3), dt independence, the CLI."""
import json

import numpy as np
import pytest

from crawler_walking.gait_sim import simulate
from crawler_walking import gait_sim_cli


def fwd(*v):
    v = np.asarray(v, float)
    return np.stack([v, 0 * v, 0 * v], 1)


@pytest.fixture(scope='module')
def forward_runs():
    # 10, 40, 85 mm/s (the gait types) plus 90 / 100 mm/s (the speed limit set by v_swing)
    return simulate(fwd(0.01, 0.04, 0.085, 0.09, 0.10), duration_s=90.0, dt_s=0.01, margin=True, margin_every=5)


def test_gait_types_pentapod_tetrapod_tripod(forward_runs):
    r = forward_runs
    types = [r.summary(i)['gait_type'] for i in range(3)]
    assert types == ['pentapod-like', 'tetrapod-like', 'tripod-like'], \
        f'gaits at 10 / 40 / 85 mm/s should be pentapod / tetrapod / tripod-like, got {types}'
    duty = np.nanmean(r.duty_factor[:3], axis=1)
    assert np.all(np.diff(duty) < 0), f'duty factor must fall with speed: {duty}'


def test_max_forward_speed_is_bounded_by_the_swing_velocity(forward_runs):
    r = forward_runs
    assert r.stable[:4].all(), f'10..90 mm/s must give stable gaits: {r.stable}'
    assert not r.stable[4], '100 mm/s (= v_swing) cannot be stable (thesis: max about 90 mm/s)'
    assert (r.neighbour_overlap_steps == 0).all(), 'mechanism 0: neighbours never swing together'


def test_forward_waves_of_protractions_on_both_sides():
    r = simulate(fwd(0.03), duration_s=60.0, dt_s=0.01, record=True)
    s = r.summary(0)
    assert s['wave_left'] == 'forward' and s['wave_right'] == 'forward', s['phase_lags']
    rr = simulate(fwd(0.03), duration_s=60.0, dt_s=0.01, record=True, waves='rearward')
    s = rr.summary(0)
    assert s['wave_left'] == 'rearward' and s['wave_right'] == 'rearward', \
        f'the four k2 changes of Fig. 4.8 must reverse the waves: {s["phase_lags"]}'


def test_forward_waves_have_the_larger_stability_margin_at_low_speed(forward_runs):
    rear = simulate(fwd(0.01), duration_s=90.0, dt_s=0.01, margin=True, margin_every=5, waves='rearward')
    f, b = forward_runs.min_margin_m[0], rear.min_margin_m[0]
    assert f > b > 0, f'forward waves must have the larger margin minimum at 10 mm/s: {f:.4f} vs {b:.4f}'


def test_leg_loss_halves_the_max_speed_and_cog_shift_raises_the_margin():
    r = simulate(fwd(0.02, 0.045, 0.065), lost=('L1',), duration_s=80.0, transient_s=30.0, dt_s=0.01,
                 margin=True, margin_every=5)
    assert r.stable[0] and r.stable[1], 'with L1 lost, 20 and 45 mm/s must stay stable'
    assert not r.stable[2], 'with L1 lost, 65 mm/s is beyond the reduced envelope (about half of 90 mm/s)'
    rc = simulate(fwd(0.02), lost=('L1',), cog_shift=True, duration_s=80.0, transient_s=30.0, dt_s=0.01,
                  margin=True, margin_every=5)
    assert rc.min_margin_m[0] > 0 > r.min_margin_m[0], \
        f'the COG shift must make the margin minimum positive at 20 mm/s: {rc.min_margin_m[0]:.4f} vs ' \
        f'{r.min_margin_m[0]:.4f} without'


def test_sweep_time_step_of_10ms_agrees_with_1ms():
    cmds = np.array([[0.04, 0.0, 0.0], [0.0, 0.0, np.deg2rad(15.0)]])
    a = simulate(cmds, duration_s=30.0, dt_s=0.01, transient_s=15.0)
    b = simulate(cmds, duration_s=30.0, dt_s=0.001, transient_s=15.0)
    np.testing.assert_array_equal(a.stable, b.stable)
    np.testing.assert_allclose(np.nanmean(a.duty_factor, 1), np.nanmean(b.duty_factor, 1), atol=0.01,
                               err_msg='duty factors at dt 10 ms and 1 ms must agree')


def test_cli_run_writes_gait_margin_and_summary(tmp_path):
    rc = gait_sim_cli.main(['run', '--vx', '0.04', '--duration', '30', '--out', str(tmp_path)])
    assert rc == 0
    for f in ('gait.png', 'margin.png', 'summary.json'):
        assert (tmp_path / f).stat().st_size > 1000, f'{f} missing or empty'
    s = json.loads((tmp_path / 'summary.json').read_text())
    assert s['stable'] is True and s['neighbour_overlap_steps'] == 0 and s['central_stops'] == 0
    assert set(s['duty_factor']) == {'L1', 'L2', 'L3', 'R1', 'R2', 'R3'}
    assert 0.6 < s['mean_duty_factor'] < 0.8
    assert s['min_stability_margin_m'] > 0.03


def test_cli_run_several_speeds_and_leg_loss(tmp_path):
    rc = gait_sim_cli.main(['run', '--vx', '0.01', '0.03', '--lost', 'L2', '--cog-shift', '--duration', '30',
                            '--out', str(tmp_path)])
    assert rc == 0
    s = json.loads((tmp_path / 'summary.json').read_text())
    assert len(s['runs']) == 2
    assert s['runs'][0]['duty_factor']['L2'] is None, 'the lost leg has no duty factor'
    assert s['runs'][0]['lost'] == ['L2'] and s['runs'][0]['cog_shift'] is True
    assert gait_sim_cli.main(['run', '--vx', '0.01', '--lost', 'X7', '--out', str(tmp_path)]) == 2, \
        'an unknown leg must be refused (exit 2)'
    assert gait_sim_cli.main(['run', '--vx', '0.01', '--lost', 'L1,L2,L3,R1', '--out', str(tmp_path)]) == 2, \
        'two functional legs are below the minimum the walking layer walks with: no "stable" verdict'
    assert gait_sim_cli.main(['run', '--vx', '0.01', '--duration', '5', '--out', str(tmp_path)]) == 2, \
        'a run shorter than the transient has no data to classify'
