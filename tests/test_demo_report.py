"""Report parts on the batch runner's log.npz format (no ROS), and the demo end to end on a short course."""
import json
import math

import numpy as np
import pytest

from crawler_bringup.report import Segment, error_table, load_log_npz, write_report


def _log(tmp_path, odom_scale=1.0, n=2001):
    """Straight walk along x at 50 mm/s, 10 mm/s sideways drift, a constant yaw of 0.3 rad in the world."""
    t = np.linspace(0.0, 4.0, n)
    yaw = 0.3
    fwd = 0.05 * t
    gt = np.stack([1.0 + fwd * math.cos(yaw), 2.0 + fwd * math.sin(yaw), np.full(n, 0.085)], 1)
    q = np.tile([0, 0, math.sin(yaw / 2), math.cos(yaw / 2)], (n, 1))
    from crawler_description import default_model
    q18 = np.tile(np.asarray(default_model().nominal_joint_angles()).reshape(18), (n, 1))
    phase = np.zeros((n, 6))
    phase[(t % 1.0) < 0.3, ::2] = 1            # a tripod-like pattern
    phase[(t % 1.0) >= 0.5, 1::2] = 1
    phase[t > 3.0, 0] = 2                      # L1 lost at the end
    odom = np.stack([odom_scale * fwd, np.zeros(n), np.full(n, 0.085)], 1)   # odom frame: start pose = origin
    path = tmp_path / 'log.npz'
    np.savez(path, t=t, position=q18, velocity=np.zeros_like(q18), effort=np.zeros_like(q18), gt_position=gt,
             gt_quaternion_xyzw=q, phase=phase, odom_position=odom,
             odom_quaternion_xyzw=np.tile([0, 0, 0, 1.0], (n, 1)))
    return path


def test_error_table_is_zero_for_a_perfect_estimate_and_scales_with_drift(tmp_path):
    d = load_log_npz(_log(tmp_path))
    rows = error_table(d, [Segment('first half', 0.0, 2.0)])
    assert [r['segment'] for r in rows] == ['first half', '0-4 s', 'whole run'], 'named, 5 s and whole-run rows'
    for r in rows:
        assert r['final_error_m'] < 1e-9, f'perfect odometry (in its own start frame) must give 0 error: {r}'
    assert rows[-1]['distance_m'] == pytest.approx(0.2, rel=1e-3)
    d = load_log_npz(_log(tmp_path, odom_scale=0.9))
    whole = error_table(d)[-1]
    assert whole['error_pct'] == pytest.approx(10.0, rel=1e-3), 'a 10 % short estimate is 10 % of distance'


def test_report_on_batch_runner_log(tmp_path):
    d = load_log_npz(_log(tmp_path))
    out = tmp_path / 'report'
    report = write_report(d, out, [Segment('walk', 0.5, 3.5)], terrain={'type': 'flat'}, gif_frames=3)
    text = report.read_text()
    for name in ('gait_diagram.png', 'trajectory.png', 'robot.gif', 'frame_00_walk.png'):
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, f'{name} missing or empty'
        assert name in text, f'report.md does not show {name}'
    assert '| walk |' in text and '| whole run |' in text
    rows = json.loads((out / 'odometry_errors.json').read_text())
    assert rows[0]['segment'] == 'walk'
    from PIL import Image
    img = np.asarray(Image.open(out / 'frame_00_walk.png'))
    assert img.std() > 5, 'rendered frame is blank'


@pytest.mark.ros
def test_demo_end_to_end_short(tmp_path, monkeypatch, capsys):
    """crawler-demo on the first 2 s of the course: progress printed, bag, report with every part."""
    pytest.importorskip('crawler_walking.node')
    from conftest import unique_domain_id
    from crawler_bringup.bag_common import read_summary
    from crawler_bringup.demo import main
    monkeypatch.setenv('ROS_DOMAIN_ID', str(unique_domain_id()))
    out = tmp_path / 'demo_output'
    assert main(['--out', str(out), '--duration', '2.0', '--gif-frames', '3']) == 0
    text = capsys.readouterr().out
    assert '[demo] t =' in text, 'no progress printed while running'
    counts = read_summary(out / 'bag').counts
    # 1 kHz topics complete; the estimates at the demo's 100 Hz (DEMO_ESTIMATE_PERIOD_S), from the first sample on
    assert counts['/joint_states'] == 2001 and counts['/joint_commands'] == 2001, counts
    assert counts['/odom'] == counts['/odom/stage1'] == counts['/ground_truth/odom'] == 201, counts
    report = (out / 'report.md').read_text()
    for part in ('gait_diagram.png', 'trajectory.png', 'robot.gif', '| flat walk |', '| whole run |'):
        assert part in report, f'report.md lacks {part}'
    assert len(list(out.glob('frame_*.png'))) >= 1
    # a second run into the same folder replaces the previous output (the bag writer refuses to overwrite)
    assert main(['--out', str(out), '--duration', '0.3', '--gif-frames', '0']) == 0
    assert read_summary(out / 'bag').counts['/joint_states'] == 301
