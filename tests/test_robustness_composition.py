"""crawler_bringup.composition: the three nodes in one process (hw_sim's own loop + a MultiThreadedExecutor for
walking_layer and leg_odometry) run, answer every sample in lockstep and stop cleanly."""
import pytest

pytestmark = pytest.mark.ros

pytest.importorskip('crawler_walking.node', reason='walking layer node not built yet')


def test_composed_graph_runs_lockstep_and_stops(ros_context):
    from crawler_bringup.composition import ComposedGraph, parse_hw
    hw = parse_hw(['duration_s=0.4', 'lockstep_timeout_s=0.1'])
    assert hw == {'duration_s': 0.4, 'lockstep_timeout_s': 0.1}
    g = ComposedGraph(context=ros_context, mode='lockstep', hw_overrides=hw)
    try:
        g.run()                       # returns at duration_s of sim time
        steps = g.hw.emu.stats['steps']
        assert abs(g.hw.emu.time_s - 0.4) < 2e-3, f'stopped at {g.hw.emu.time_s:.3f} s, expected 0.4 s'
        answered = g.walking.counters['commands']
        # the first samples may go out before the walking layer's reader matched hw_sim's writer
        assert answered >= steps - 100, f'walking layer answered {answered} of {steps} samples'
        assert g.hw.emu.command_state() == 'ok'
        assert g.odom.n_updates >= steps - 100, f'odometry took {g.odom.n_updates} of {steps} samples'
        assert g.error is None
    finally:
        g.close()


def test_bad_hw_option_is_a_clear_error():
    from crawler_bringup.composition import main
    assert main(['--hw', 'no_equals_sign']) == 2
