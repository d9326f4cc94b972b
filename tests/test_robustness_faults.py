"""Faults of the whole graph, the three nodes in one executor, lockstep (deterministic):
sensor dropout of one joint / one leg / all legs, all legs declared lost, the odometry killed and restarted, the
emulator restarted (the others see the clock jump back and reset). The walking layer killed and restarted is
tests/test_graph_lockstep.py::test_walking_layer_killed_and_restarted; the SIGKILLed bag recorder is
tests/test_bag_durability.py::test_sigkill_under_load_loses_nothing_the_recorder_made_durable.

Outcomes: held (the robot stays up and keeps its state), recovered (back to normal after the fault clears),
refused (the input is rejected with a clear message).
"""
import math

import numpy as np
import pytest

pytestmark = pytest.mark.ros

pytest.importorskip('crawler_walking.node', reason='walking layer node not built yet')

WALK = {'end_s': 100.0, 'commands': [{'t': 0.0, 'safety_value': True, 'leg_loss': [], 'cmd_vel': [0.04, 0.0, 0.0]}]}
# a short lockstep timeout: while no answer can come (all sensors out) the emulator must not wait long per step;
# long enough that a loaded CI machine never misses an answer that does come (walking steps p99 ~10 ms there)
HW = {'lockstep_timeout_s': 0.05}


def _graph(ctx, odometry=True):
    from crawler_bringup.command_script import CommandTimeline
    from crawler_bringup.demo import InProcessGraph
    g = InProcessGraph(ctx, {'type': 'flat'}, CommandTimeline.from_dict(WALK, 'walk'), None, odometry=odometry,
                       hw_overrides=HW, log=lambda *_: None)
    g.wait_ready()
    return g


def _upright(g, what):
    gt = g.hw.emu.ground_truth()
    roll, pitch = (math.degrees(a) for a in gt['rpy'][:2])
    z = gt['position'][2]
    assert abs(roll) < 20 and abs(pitch) < 20 and z > 0.045, \
        f'{what}: robot not upright (roll {roll:.1f} deg, pitch {pitch:.1f} deg, z {z * 1000:.0f} mm)'
    return gt


def _fault(g, text):
    from std_msgs.msg import String
    before = g.hw.loop_stats['rejected_faults']
    g.hw._on_fault(String(data=text))
    assert g.hw.loop_stats['rejected_faults'] == before, f'fault request {text!r} rejected'


class _OdomTap:
    """Every odom pose the odometry node publishes (wrapped publisher: no extra subscription, no DDS lag)."""

    def __init__(self, node):
        self.poses = []
        self._pub = node.pub_odom
        node.pub_odom = self

    def publish(self, m):
        p = m.pose.pose.position
        self.poses.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, p.x, p.y, p.z))
        self._pub.publish(m)

    def max_step(self, since=0):
        a = np.array(self.poses[since:])
        return float(np.linalg.norm(np.diff(a[:, 1:3], axis=0), axis=1).max()) if len(a) > 1 else 0.0


def test_sensor_dropouts_and_all_legs_lost(ros_context):
    from std_msgs.msg import String
    g = _graph(ros_context)
    try:
        g.run_until(0.6)
        _upright(g, 'walking')
        wl = g.walking
        outcomes = {}

        def phase(label, fault, t_end, expect_answers=True):
            ans0, rej0 = wl.counters['commands'], wl.counters['rejected_joint_states']
            late0 = g.hw.loop_stats['late_commands']
            t0 = g.t
            for f in fault:
                _fault(g, f)
            g.run_until(t_end)
            n = int(round((g.t - t0) / 1e-3))
            answers, late = wl.counters['commands'] - ans0, g.hw.loop_stats['late_commands'] - late0
            _upright(g, label)
            if expect_answers:
                assert answers >= n - 1 and late == 0, \
                    f'{label}: the walking layer must answer every sample ({answers} of {n}, {late} late)'
            else:
                assert wl.counters['rejected_joint_states'] - rej0 >= n - 1, \
                    f'{label}: samples with no valid leg must be rejected and counted'
            _fault(g, 'clear')
            outcomes[label] = (answers, late)

        # held: the failure detector declares the leg lost (sensor dropout) and the robot walks on without it
        phase('dropout of one joint (L2_j2 NaN)', ['dropout L2_j2 nan'], 0.85)
        assert 'L2' in wl.wc.detected_lost, f'a dropout of L2_j2 must be detected, detected {wl.wc.detected_lost}'
        g.run_until(1.0)
        phase('dropout of one leg (R1 NaN)', ['dropout R1 nan'], 1.25)
        assert 'R1' in wl.wc.detected_lost, f'a dropout of R1 must be detected, detected {wl.wc.detected_lost}'
        g.run_until(1.4)
        x_before_all = _upright(g, 'before all-legs dropout')['position'].copy()
        phase('dropout of all legs', [f'dropout {leg} nan' for leg in ('L1', 'L2', 'L3', 'R1', 'R2', 'R3')], 1.5,
              expect_answers=False)
        assert g.hw.emu.command_state() == 'hold', \
            f'with every sensor out the emulator must hold the posture, state {g.hw.emu.command_state()}'
        held = g.hw.emu.ground_truth()['position']
        assert np.linalg.norm(held[:2] - x_before_all[:2]) < 0.02, 'robot moved while every sensor was out'
        resumes = g.hw.emu.stats['resumes']
        g.run_until(1.7)
        assert g.hw.emu.stats['resumes'] > resumes and g.hw.emu.command_state() == 'ok', \
            'commands did not resume after the sensors came back'
        # all legs declared lost: refused with a clear message, the robot stands and keeps its legs
        lost_before = wl.wc.lost
        rej = wl.counters['rejected_leg_loss']
        wl._on_leg_loss(String(data='L1,L2,L3,R1,R2,R3'))
        assert wl.counters['rejected_leg_loss'] == rej + 1, 'losing all legs must be refused'
        assert wl.wc.lost == lost_before, f'refused leg loss changed the lost legs to {wl.wc.lost}'
        g.run_until(1.9)
        _upright(g, 'after all legs declared lost')
        assert g.odom.n_updates > 0 and math.isfinite(g.odom.odo.last.position[0])
    finally:
        g.close()


def test_odometry_restart_and_emulator_restart(ros_context):
    from crawler_hw_sim.node import HwSimNode
    from crawler_odometry.node import LegOdometryNode
    g = _graph(ros_context)
    try:
        tap = _OdomTap(g.odom)
        g.run_until(0.5)
        # --- odometry killed and restarted: the new instance starts from its own origin, continuous from there
        g.ex.remove_node(g.odom)
        g.spin_for(0.02)
        g.odom.destroy_node()
        g.odom = None
        g.run_until(0.7)
        g.odom = g._add(LegOdometryNode(context=ros_context, parameter_overrides=g._sim_time()))
        tap = _OdomTap(g.odom)
        g.spin_for(0.3)            # discovery of the new subscription
        g.run_until(1.2)
        assert len(tap.poses) > 300, f'the restarted odometry published only {len(tap.poses)} poses'
        assert tap.max_step() < 0.002, f'the restarted odometry jumped by {tap.max_step() * 1000:.1f} mm'
        # --- emulator restarted: time starts again at 0, the robot stands at the start again
        n_before = len(tap.poses)
        odom_before = np.array(tap.poses[-1][1:3])
        reinit0 = g.odom.odo.reinit_count
        old = g.hw
        g.ex.remove_node(old)
        g.spin_for(0.02)
        old.close()
        old.destroy_node()
        g.hw = HwSimNode(context=ros_context, overrides={'mode': 'lockstep', **HW})
        g.ex.add_node(g.hw)
        g.spin_for(0.3)
        g.run_until(0.2)       # the first samples may go unanswered until the readers matched the new writer
        late0 = g.hw.loop_stats['late_commands']
        g.run_until(0.5)
        assert g.odom.odo.reinit_count == reinit0 + 1, 'the odometry must re-initialise once on the clock jump back'
        after = np.array(tap.poses[n_before:])
        assert len(after) > 300, 'no odometry after the emulator restart'
        jump = float(np.linalg.norm(after[0, 1:3] - odom_before))
        assert jump < 0.005, f'odom jumped by {jump * 1000:.1f} mm at the emulator restart'
        assert tap.max_step(n_before - 1) < 0.002, 'odom jumped after the emulator restart'
        late = g.hw.loop_stats['late_commands'] - late0
        assert late == 0, f'the walking layer did not answer after the emulator restart ({late} late)'
        _upright(g, 'after the emulator restart')
        assert g.hw.emu.command_state() == 'ok'
        assert g.walking._last_stamp < 1.0, 'the walking layer did not follow the new clock'
    finally:
        g.close()
