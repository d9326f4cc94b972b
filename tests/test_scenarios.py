"""Physics scenarios (emulator + walking layer, ROS-free batch runner), shortened for CI. The full-length runs
are `make scenarios` (crawler-scenario --all); their table is docs/scenario_table.md."""
import json

import numpy as np
import pytest

from crawler_bringup.batch import load_scenario, run_scenario
from crawler_bringup.scenario import main as scenario_main


def test_flat_forward_walks_straight_with_a_stable_gait_and_writes_its_outputs(tmp_path):
    s = run_scenario(load_scenario('flat_forward'), tmp_path, overrides={'duration_s': 10.0}, progress=False)
    # 40 mm/s for 10 s: the gait needs ~0.5 s to start (the first swings)
    assert 0.30 <= s['distance_m'] <= 0.45, f'distance {s["distance_m"]:.3f} m in 10 s at 40 mm/s'
    assert abs(s['lateral_m']) < 0.05 and abs(s['yaw_change_deg']) < 5.0
    assert s['neighbour_overlap_steps'] == 0, 'neighbouring legs swung together'
    assert not s['fell'] and s['max_abs_pitch_deg'] < 8.0 and s['max_abs_roll_deg'] < 8.0
    assert s['detected_lost'] == [], f'failure detector false alarm on flat walking: {s["leg_loss_detections"]}'
    assert s['contact_agreement'] > 0.95, f'torque-based contact vs ground truth: {s["contact_agreement"]:.3f}'
    on_disk = json.loads((tmp_path / 'summary.json').read_text())
    for key in ('distance_m', 'final_pose', 'max_abs_roll_deg', 'max_abs_pitch_deg', 'fell', 'central_stops',
                'neighbour_overlap_steps', 'reflex_activations', 'mean_speed_mps'):
        assert key in on_disk, f'summary.json lacks {key}'
    assert set(on_disk['reflex_activations']) == {'stretch', 'search', 'elevator'}
    assert set(on_disk['final_pose']) == {'x', 'y', 'z', 'roll', 'pitch', 'yaw'}
    log = np.load(tmp_path / 'log.npz')
    n = len(log['t'])
    assert n == 10000
    shapes = {'position': (n, 18), 'velocity': (n, 18), 'effort': (n, 18), 'gt_position': (n, 3),
              'gt_quaternion_xyzw': (n, 4), 'phase': (n, 6), 'cmd': (n, 3), 'contact_gt': (n, 6)}
    for k, shp in shapes.items():
        assert log[k].shape == shp, f'log.npz {k}: {log[k].shape} != {shp}'
    assert (tmp_path / 'gait.png').stat().st_size > 1000 and (tmp_path / 'trajectory.png').stat().st_size > 1000
    import importlib.util
    if importlib.util.find_spec('crawler_odometry.evaluation') is not None:
        assert 'stage1' in on_disk['odometry'] and 'fused' in on_disk['odometry'], \
            f'odometry evaluation must be wired into the summary: {on_disk.get("odometry")}'


@pytest.mark.parametrize('reflexes', [True, False])
def test_step_down_8cm_crossed_only_with_reflexes(tmp_path, reflexes):
    """Thesis Fig. 4.12-4.14: safety value 0, 40 mm/s: crossed with all reflexes, stuck at the edge without."""
    s = run_scenario(load_scenario('step_down_8cm'), tmp_path, overrides={'duration_s': 14.0, 'reflexes': reflexes},
                     progress=False, plots=False, save_log=False,
                     odometry=False)
    assert not s['fell']
    if reflexes:
        # 14 s is the short version: the body is then well past the upper edge (x = 0.25 m; front and middle legs
        # on the lower plane); the full 30 s run crosses completely ('crossed' in the scenario table)
        assert s['final_pose']['x'] > 0.40, f'with reflexes the robot must get over the edge: x {s["final_pose"]["x"]:.3f} m'
        assert s['reflex_activations']['stretch'] > 0
    else:
        assert not s['crossed'] and s['final_pose']['x'] < 0.35, \
            f'without reflexes the robot gets stuck at the edge (x {s["final_pose"]["x"]:.3f} m)'
        assert s['reflex_activations'] == {'stretch': 0, 'search': 0, 'elevator': 0}


@pytest.mark.parametrize('reflexes', [True, False])
def test_step_up_8cm_reflexes_get_the_front_legs_onto_the_upper_plane(tmp_path, reflexes):
    """Thesis Fig. 4.16-4.19 (slanted 8 cm step up, safety value 0, 40 mm/s), first 14 s: with the reflexes the
    front legs climb the face and stand on the upper plane and the body climbs past where the thesis' walking layer
    alone stalls (0.31 m), levelled by the default step-climbing profile (posture.py); without them the robot
    stays at the foot of the face. (The crossing itself, at about 20 s: tests/test_fidelity.py.)"""
    s = run_scenario(load_scenario('step_up_8cm'), tmp_path, overrides={'duration_s': 14.0, 'reflexes': reflexes},
                     progress=False, plots=False, save_log=False, odometry=False)
    x, z = s['final_pose']['x'], s['final_pose']['z']
    assert not s['fell'] and not s['crossed']
    if reflexes:
        # 14 s at the Appendix A damping: x 0.327 m (0.345 m at a tenth of it); the crossing itself is slower
        assert x > 0.32 and z > 0.120, \
            f'with reflexes the robot must get up the face beyond the 0.31 m stall: x {x:.3f} m, body z {z:.3f} m'
        assert s['max_abs_pitch_deg'] < 15.0, \
            f'the body is levelled on the face (16-19 deg without): {s["max_abs_pitch_deg"]:.1f} deg'
        assert s['reflex_activations']['stretch'] > 0
    else:
        # z: the levelled body stands up to ~2 mm higher at the foot of the face than the pitched one did
        assert x < 0.19 and z < 0.112, f'without reflexes the robot stays at the face: x {x:.3f} m, z {z:.3f} m'
        assert s['reflex_activations'] == {'stretch': 0, 'search': 0, 'elevator': 0}


def test_leg_loss_short_keeps_walking_and_recovers(tmp_path):
    sc = load_scenario('leg_loss_L1')
    sc['leg_loss'] = [{'t_s': 3.0, 'lost': ['L1']}, {'t_s': 9.0, 'lost': []}]
    s = run_scenario(sc, tmp_path, overrides={'duration_s': 12.0}, progress=False, plots=False, save_log=False,
                     odometry=False)
    assert not s['fell']
    assert s['leg_loss']['distance_during_m'] > 0.08, \
        f'five-legged walking must go on: {s["leg_loss"]["distance_during_m"]:.3f} m in 6 s at 30 mm/s'
    assert s['distance_m'] > 0.22
    assert s['events'].get('leg_lost') == 1 and s['events'].get('leg_recovered') == 1
    assert s['detected_lost'] == [], 'an operator-reported loss is not a detector decision'


def test_cli_runs_a_scenario_with_overrides(tmp_path, capsys):
    code = scenario_main(['turn_in_place', '--out', str(tmp_path), '--set', 'duration_s=3', '--quiet'])
    assert code == 0
    out = json.loads((tmp_path / 'summary.json').read_text())
    assert out['yaw_change_deg'] > 10.0, 'turning on the spot at 10 deg/s'
    assert abs(out['distance_m']) < 0.05
    assert scenario_main(['no_such_scenario', '--out', str(tmp_path)]) == 2
    assert 'not found' in capsys.readouterr().err


def test_gravel_short_walks_without_falling_or_false_leg_alarm(tmp_path):
    s = run_scenario(load_scenario('gravel'), tmp_path, overrides={'duration_s': 8.0}, progress=False,
                     plots=False, save_log=False, odometry=False)
    assert not s['fell'] and s['max_abs_roll_deg'] < 20.0 and s['max_abs_pitch_deg'] < 20.0
    assert s['distance_m'] > 0.12, f'gravel at 30 mm/s: {s["distance_m"]:.3f} m in 8 s'
    assert s['detected_lost'] == [], f'false leg-failure alarm on gravel: {s["leg_loss_detections"]}'
