"""The default mode under load (bench/graph_load.py, shortened): two Python busy loops on a 2-core machine while
the graph walks in paced mode. It keeps walking, slower, never steps without the answer, and the robot does not
fall; the real-time factor is reported. Legs the failure detector declares lost under load are printed."""
import os
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'bench')


def test_paced_graph_keeps_walking_under_cpu_hogs(ros_context, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_context.get_domain_id()))
    sys.path.insert(0, BENCH)
    try:
        from graph_load import measure_under_load
    finally:
        sys.path.remove(BENCH)
    r = measure_under_load('paced', hog_s=8.0, hogs=2, settle_s=2.0)
    print('graph under load:', r)
    h = r['before_to_hogs']
    assert all(r['processes_alive'].values()), f'a node died under load: {r["processes_alive"]}'
    assert h['sim_s'] >= 0.5, f'the simulation stalled under load: {h}'   # diagnostics every 0.5 s sim
    assert h['rtf'] <= 1.02, f'paced ran ahead of real time: {h}'
    assert h['late_commands'] == 0, f'paced stepped {h["late_commands"]} times without the answer under load'
    assert h['distance_m'] > 0.01 * h['sim_s'], f'the robot stopped walking under load: {h}'
    assert r['after_hogs']['sim_s'] > 0, f'the simulation did not go on after the load: {r}'
    assert r['base_height_min_m'] > 0.05 and r['tilt_max_deg'] < 15.0, \
        f'the robot fell: base height {r["base_height_min_m"]:.3f} m, tilt {r["tilt_max_deg"]:.1f} deg'
    assert not r['detected_lost'], f'false leg faults under load (intact legs declared lost): {r["detected_lost"]}'
