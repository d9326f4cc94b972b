"""Evaluation harness: evaluate_log on a synthetic log, the CLI on a log.npz and on a rosbag2 written here."""
import json
import math

import numpy as np
import pytest

from crawler_odometry.evaluate import main as eval_main
from crawler_odometry.evaluation import evaluate_log
from crawler_odometry.synthetic import synth_walk

POINT_FEET = {'stage1': {'foot_contact_point': False},   # the synthetic walk has point feet, massless drives
              'stage2': {'force_at_contact_point': False, 'drive_inertia_kgm2': 0.0}}


@pytest.fixture(scope='module')
def walk_log():
    # Forward then (same run) a compliance-like pitch drift: stage 1 drifts, the fusion must not.
    return synth_walk(duration_s=10.0, vx=0.06, pitch_drift_rad_s=math.radians(0.5), stand_s=0.2)


def test_evaluate_log_reports_table_6_1_figures_for_both_stages(walk_log, tmp_path):
    r = evaluate_log(walk_log, out_dir=tmp_path, label='synthetic', params=POINT_FEET)
    for stage in ('stage1', 'fused'):
        for key in ('endpoint_pct', 'rpe_median_pct', 'yaw_error_deg', 'pitch_rms_deg', 'roll_rms_deg', 'dx_m',
                    'dy_m', 'dz_m', 'z_error_m'):
            assert key in r[stage], f'{stage} lacks {key}'
    xs = [c['value'] for c in r['checkpoints'] if c['kind'] == 'x_m']
    assert xs == [0.5], f'checkpoints at 0.5/1.0/1.5 m travelled in x expected where reached, got {xs}'
    assert r['fused']['endpoint_pct'] < r['stage1']['endpoint_pct'], 'fusion must beat stage 1'
    assert r['fused']['pitch_rms_deg'] < 1.0 < r['stage1']['pitch_rms_deg']
    for f in ('ground_truth.tum', 'stage1.tum', 'fused.tum', 'odometry_table.md', 'odometry_metrics.json',
              'odometry_paths.png', 'odometry_euler.png'):
        assert (tmp_path / f).stat().st_size > 0, f'{f} missing'
    tum = np.loadtxt(tmp_path / 'fused.tum')
    assert tum.shape[1] == 8 and np.allclose(np.linalg.norm(tum[:, 4:], axis=1), 1.0), 'TUM: t x y z qx qy qz qw'
    assert '| 0.5 m in x | fused |' in (tmp_path / 'odometry_table.md').read_text()


def test_turning_checkpoints_report_the_absolute_yaw_error():
    log = synth_walk(duration_s=4.0, vx=0.0, wz=math.radians(-10.0), stand_s=0.2)
    r = evaluate_log(log, params=POINT_FEET)
    yaws = [c['value'] for c in r['checkpoints'] if c['kind'] == 'yaw_deg']
    assert yaws == [30.0], yaws
    assert abs(r['fused']['yaw_error_deg']) < 0.01


def test_cli_on_a_scenario_output_folder(walk_log, tmp_path, capsys):
    run = tmp_path / 'run'
    run.mkdir()
    np.savez(run / 'log.npz', **walk_log)
    out = tmp_path / 'eval'
    assert eval_main([str(run), '--out', str(out)]) == 0
    s = json.loads((out / 'summary_odometry.json').read_text())
    assert s['mode_switches'] >= 0 and s['fused']['endpoint_pct'] is not None
    assert 'fused:' in capsys.readouterr().out


def test_cli_rejects_an_unusable_input(tmp_path, capsys):
    assert eval_main([str(tmp_path), '--out', str(tmp_path / 'o')]) == 2
    assert 'neither a scenario output' in capsys.readouterr().err


def _write_bag(path, log, every=1):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    from crawler_msgs_py.layout import JOINT_NAMES
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Header, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
    JointState, Odometry = T['sensor_msgs/msg/JointState'], T['nav_msgs/msg/Odometry']
    G = {n: T[f'geometry_msgs/msg/{n}'] for n in ('Pose', 'PoseWithCovariance', 'Point', 'Quaternion', 'Twist',
                                                 'TwistWithCovariance', 'Vector3')}
    with Writer(path, version=9) as w:
        cj = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=ts)
        cg = w.add_connection('/ground_truth/odom', 'nav_msgs/msg/Odometry', typestore=ts)
        for k in range(0, len(log['t']), every):
            ns = int(round(log['t'][k] * 1e9))
            h = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id='')
            # reversed joint order: the reader must reorder by name
            js = JointState(header=h, name=list(JOINT_NAMES)[::-1], position=log['position'][k][::-1].copy(),
                            velocity=log['velocity'][k][::-1].copy(), effort=log['effort'][k][::-1].copy())
            w.write(cj, ns, ts.serialize_cdr(js, 'sensor_msgs/msg/JointState'))
            p, q = log['gt_position'][k], log['gt_quaternion_xyzw'][k]
            pose = G['PoseWithCovariance'](pose=G['Pose'](position=G['Point'](x=p[0], y=p[1], z=p[2]),
                                                          orientation=G['Quaternion'](x=q[0], y=q[1], z=q[2],
                                                                                      w=q[3])),
                                           covariance=np.zeros(36))
            tw = G['TwistWithCovariance'](twist=G['Twist'](linear=G['Vector3'](x=0.0, y=0.0, z=0.0),
                                                           angular=G['Vector3'](x=0.0, y=0.0, z=0.0)),
                                          covariance=np.zeros(36))
            od = Odometry(header=Header(stamp=h.stamp, frame_id='world'), child_frame_id='base_link', pose=pose,
                          twist=tw)
            w.write(cg, ns, ts.serialize_cdr(od, 'nav_msgs/msg/Odometry'))


def test_cli_on_a_rosbag2_with_joint_states_and_ground_truth(tmp_path):
    log = synth_walk(duration_s=3.0, vx=0.03, stand_s=0.2)
    bag = tmp_path / 'bag'
    _write_bag(bag, log)
    out = tmp_path / 'eval'
    params = tmp_path / 'odometry.yaml'
    params.write_text('leg_odometry:\n  ros__parameters:\n    odometry:\n      stage1:\n'
                      '        foot_contact_point: false\n')
    assert eval_main([str(bag), '--out', str(out), '--params', str(params)]) == 0
    m = json.loads((out / 'odometry_metrics.json').read_text())
    assert m['n_samples'] == len(log['t'])
    assert m['fused']['endpoint_error_m'] < 1e-4, 'bag path must give the same result as the direct path'
