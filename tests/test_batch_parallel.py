"""The batch runner's odometry in a second process gives the same results as the in-process evaluation.

``run_scenario(..., odometry_mode='process')`` streams the joint samples in blocks to a child process that runs
the leg odometry while the emulator and the walking layer step; ``'inline'`` evaluates the finished log in the
runner's own process. Users must get the same summary, log and odometry files either way.
"""
import json

import numpy as np
import pytest

DURATION_S = 2.5

_SKIP_KEYS = {'wall_time_s', 'reset_wall_time_s', 'real_time_factor', 'update_time_us'}    # wall-clock figures differ by nature


def _differences(a, b, path=''):
    out = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in _SKIP_KEYS:
                continue
            if k not in a or k not in b:
                out.append(f'{path}/{k}: only in {"process" if k in a else "inline"} run')
            else:
                out += _differences(a[k], b[k], f'{path}/{k}')
    elif a != b:
        out.append(f'{path}: {str(a)[:80]} != {str(b)[:80]}')
    return out


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    from crawler_bringup.batch import load_scenario, run_scenario
    sc = load_scenario('flat_forward')
    out = {}
    for mode in ('process', 'inline'):
        d = tmp_path_factory.mktemp(mode)
        s = run_scenario(sc, d, overrides={'duration_s': DURATION_S}, progress=False, plots=False,
                         odometry_mode=mode)
        out[mode] = (d, s)
    return out


def test_odometry_in_a_second_process_equals_the_inline_evaluation(runs):
    (dp, sp), (di, si) = runs['process'], runs['inline']
    assert 'error' not in sp['odometry'], f'odometry process failed: {sp["odometry"]}'
    assert 'error' not in si['odometry'], f'inline odometry failed: {si["odometry"]}'
    assert sp['odometry']['n_samples'] == round(DURATION_S * 1000), 'every sample must reach the odometry'
    diff = _differences(sp, si)
    assert not diff, 'summaries differ between odometry_mode process and inline:\n' + '\n'.join(diff[:20])
    on_disk = json.loads((dp / 'summary.json').read_text())
    assert not _differences(on_disk, json.loads((di / 'summary.json').read_text())), 'summary.json differs'
    for name in ('fused.tum', 'stage1.tum', 'ground_truth.tum', 'odometry_table.md'):
        assert (dp / name).read_text() == (di / name).read_text(), f'{name} differs between the two modes'


def test_log_is_complete_in_both_modes(runs):
    (dp, _), (di, _) = runs['process'], runs['inline']
    a, b = np.load(dp / 'log.npz'), np.load(di / 'log.npz')
    assert sorted(a.files) == sorted(b.files)
    n = round(DURATION_S * 1000)
    for k in a.files:
        assert len(a[k]) == n, f'log.npz {k}: {len(a[k])} rows, expected one per step ({n})'
        assert np.array_equal(a[k], b[k]), f'log.npz {k} differs between the two modes'
    assert np.all(np.diff(a['t']) > 0), 'log times must increase step by step'
    assert np.all(np.linalg.norm(a['gt_quaternion_xyzw'], axis=1) > 0.99), 'ground truth read every step'


def test_estimator_fed_in_blocks_equals_one_pass(runs):
    """The block protocol itself: uneven blocks through one LegOdometry (and one gait-state replay schedule),
    joined, equal one run_estimator pass."""
    from crawler_bringup.odometry_process import STREAMED, concat_runs
    from crawler_odometry.estimator import LegOdometry
    from crawler_odometry.evaluation import GaitStateReplay, run_estimator
    d, _ = runs['inline']
    log = {k: v[:1200] for k, v in np.load(d / 'log.npz').items() if k in STREAMED}
    whole = run_estimator(log)
    assert {'phase', 'reflex'} <= set(log), 'the gait state columns must be streamed'
    odo, replay = LegOdometry(), GaitStateReplay()
    edges = [0, 1, 250, 251, 700, 1200]
    parts = [run_estimator({k: v[a:b] for k, v in log.items()}, odometry=odo, replay=replay)
             for a, b in zip(edges, edges[1:])]
    joined = concat_runs(parts)
    assert set(joined) == set(whole), f'keys differ: {set(joined) ^ set(whole)}'
    for k, v in whole.items():
        if k == 'update_time_us':
            continue
        if isinstance(v, np.ndarray):
            assert np.array_equal(joined[k], v, equal_nan=v.dtype.kind == 'f'), \
                f'{k} differs when the estimator is fed in blocks'
        else:
            assert joined[k] == v, f'{k}: {joined[k]!r} != {v!r}'


def test_in_loop_odometry_gets_the_gait_state_and_equals_the_offline_evaluation(tmp_path):
    """A leg lost early (the estimator adapts to it from the gait state): the estimate the odometry process computes
    while the loop runs equals the offline evaluation of the same log (what the suite and the node compute: joint
    states plus the gait state at the walking node's publishing rate), and differs from joint states alone."""
    from crawler_bringup.batch import load_scenario, run_scenario
    from crawler_odometry.evaluation import evaluate_log, run_estimator
    from crawler_odometry.metrics import json_safe
    sc = load_scenario('leg_loss_L2')
    sc['leg_loss'] = [{'t_s': 0.5, 'lost': ['R2']}]
    s = run_scenario(sc, tmp_path / 'run', overrides={'duration_s': 3.0}, progress=False, plots=False,
                     odometry_mode='process')
    assert 'error' not in s['odometry'], f'odometry process failed: {s["odometry"]}'
    log = dict(np.load(tmp_path / 'run' / 'log.npz'))
    offline = json_safe(evaluate_log(log, out_dir=str(tmp_path / 'offline'), plots=False))   # as the run: no plots
    diff = _differences(s['odometry'], offline)
    assert not diff, 'in-loop odometry differs from the offline evaluation:\n' + '\n'.join(diff[:20])
    with_gait = run_estimator(log)['fused_position']
    joints_only = run_estimator(log, gait_state=False)['fused_position']
    # the lost leg rests clear of the ground (60 mm), so its torques hardly look like support even without the gait
    # state; the difference is small (3.5e-5 m over 3 s) but must exist, else the test proves nothing
    assert np.abs(with_gait - joints_only).max() > 1e-5, 'the gait state must matter here, else the test proves nothing'


def test_unknown_odometry_mode_is_refused(tmp_path):
    from crawler_bringup.batch import load_scenario, run_scenario
    with pytest.raises(ValueError, match='odometry_mode'):
        run_scenario(load_scenario('flat_forward'), tmp_path, overrides={'duration_s': 0.01}, progress=False,
                     plots=False, odometry_mode='thread')


def test_odometry_process_also_works_when_spawned(tmp_path, monkeypatch):
    """From a multi-threaded caller the odometry process is spawned instead of forked; it must still answer."""
    import threading
    from crawler_bringup.batch import load_scenario, run_scenario
    monkeypatch.setattr(threading, 'active_count', lambda: 2)
    s = run_scenario(load_scenario('flat_forward'), tmp_path, overrides={'duration_s': 0.6}, progress=False,
                     plots=False, save_log=False, odometry_mode='process')
    assert 'error' not in s['odometry'], f'spawned odometry process failed: {s["odometry"]}'
    assert s['odometry']['n_samples'] == 600, 'every sample must reach the spawned odometry process'


def test_a_failing_odometry_evaluation_is_reported_not_raised(tmp_path):
    """An exception in the odometry process comes back as {'error': ...} (what run_scenario puts into
    summary['odometry'], as the inline evaluation does) and the process is ended; here the log lacks the
    ground truth the evaluation needs."""
    from crawler_bringup.batch import OdometryProcess
    from crawler_description import default_model
    n = 300
    q = np.broadcast_to(np.asarray(default_model().nominal_joint_angles(), float).reshape(1, 18), (n, 18))
    log = {'t': np.arange(n) * 1e-3, 'position': q.copy(), 'velocity': np.zeros((n, 18)),
           'effort': np.zeros((n, 18))}
    proc = OdometryProcess(log, block_steps=128)
    for k in range(1, n + 1):
        proc.feed(k)
    proc.finish(tmp_path)
    res = proc.result(timeout_s=120.0)
    assert 'error' in res and 'gt_' in res['error'], f'the missing ground truth must be reported: {res}'
    assert not proc._proc.is_alive(), 'the odometry process must have ended'
