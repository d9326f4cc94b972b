"""The fused walking step (crawler_walking/step_kernel.py) on its less common paths: the posture control between the
coordination and the IK, and the results of a step read after a change made between steps."""
import copy
from pathlib import Path

import numpy as np
import pytest

from crawler_msgs_py.layout import LEGS, LOST, JointSample

FIXTURE = Path(__file__).resolve().parent / 'data' / 'walking_reference.npz'


@pytest.fixture(scope='module')
def samples():
    if not FIXTURE.exists():
        pytest.fail(f'missing fixture {FIXTURE} (tests/test_walking_equivalence.py records it)')
    d = np.load(FIXTURE)
    return [JointSample(float(t), a[0].astype(float), a[1].astype(float), a[2].astype(float))
            for t, a in zip(d['stamps'][:1200], d['samples'][:1200])]


def _controller(posture=None, detection=True):
    from crawler_walking.controller import WalkingController, load_walking_params
    params = copy.deepcopy(load_walking_params())
    params.setdefault('commands', {})['timeout_s'] = 0.0
    if posture:
        params['posture'] = posture
    # the samples come from a run with other commands: a controller that stops finds its legs not tracking
    params.setdefault('failure_detection', {})['enabled'] = detection
    return WalkingController(params=params)


def test_posture_control_rotates_the_targets_only_once_it_acts(samples):
    """With the posture control on, the step leaves the compiled call before the IK; while the control has not
    turned the targets the commands equal those of the default step bit for bit, afterwards they differ."""
    plain = _controller({'enabled': False})
    levelled = _controller({'enabled': True, 'dead_band_deg': 0.0, 'gain_per_s': 20.0, 'max_rate_dps': 30.0})
    for wc in (plain, levelled):
        wc.reset(samples[0])
        wc.set_command(0.05, 0.0, 0.0)
    acted = 0
    for k, s in enumerate(samples):
        a, b = plain.step(s), levelled.step(s)
        assert np.all(np.isfinite(b.position)), f'step {k}: non-finite joint targets with the posture control on'
        if levelled.posture.delta == 0.0:
            assert np.array_equal(a.position, b.position) and np.array_equal(a.velocity, b.velocity), \
                f'step {k}: posture control not acting, yet the command differs from the default step'
        else:
            acted += 1
    assert acted > 100, f'the posture control turned the targets in only {acted} of {len(samples)} steps'
    assert not np.array_equal(plain.step(samples[-1]).position, levelled.step(samples[-1]).position), \
        'the posture rotation must reach the joint targets'


def test_results_of_a_step_describe_the_step_not_a_later_change(samples):
    """wc.out / reflex_output / contact_state are built when first read; a leg loss reported after the step
    but before the read must not show in the results of that step (it shows from the next step on)."""
    wc = _controller()
    wc.reset(samples[0])
    wc.set_command(0.05, 0.0, 0.0)
    for s in samples[:300]:
        wc.step(s)
    i = LEGS.index('L2')
    wc.set_leg_loss(('L2',))
    assert wc.out.phase[i] != LOST, 'the result of the step before the leg-loss report shows the loss'
    wc.step(samples[300])
    assert wc.out.phase[i] == LOST, 'the lost leg is out of the gait in the step after the report'
    wc.step(samples[301])           # the contacts of a step are sensed on the phases of the step before
    assert not wc.contact_state.support[i], 'a lost leg reports no support'


def test_command_timeout_stops_in_place_within_the_step_it_fires(samples):
    """No new command for longer than commands.timeout_s: the step that notices it applies zero before its
    coordination (the compiled step stops after the failure detector for it); the legs then stand."""
    wc = _controller(detection=False)
    wc.command_params.timeout_s = 0.2
    wc.reset(samples[0])
    wc.set_command(0.05, 0.0, 0.0)
    fired = None
    for k, s in enumerate(samples):
        wc.step(s)
        if fired is None and any(e['kind'] == 'command_timeout' for e in wc.drain_events()):
            fired = k
            assert wc.applied == (0.0, 0.0, 0.0), 'the timeout must zero the applied command'
            assert np.allclose(wc.coord.command, 0.0), 'the coordinator of that step must walk with zero'
    assert fired is not None and 195 <= fired <= 205, f'timeout after 0.2 s of samples expected, fired at {fired}'
    assert np.all(wc.out.phase == 0), f'after the timeout the legs finish their swings and stand: {wc.out.phase}'


def test_body_raise_request_reaches_the_coordination_of_the_same_step(samples):
    """A higher-level body raise from the reflexes (elevator exhausted) sets the body height target before the
    coordination steps (the compiled step returns to Python for it), is held for safety.body_raise_hold_s and
    then released."""
    wc = _controller()
    wc.safety_params.body_raise_hold_s = 0.1
    wc.reset(samples[0])
    wc.set_command(0.05, 0.0, 0.0)
    for s in samples[:50]:
        wc.step(s)
    h0 = wc.out.body_height_m
    wc.reflexes.body_raise_m = 0.01
    wc.step(samples[50])
    assert [e['kind'] for e in wc.drain_events()].count('body_raise') == 1, 'one body_raise event expected'
    assert wc.out.body_height_m > h0, 'the raise must act in the coordination of the step that requested it'
    for s in samples[51:200]:
        wc.step(s)
    assert wc.reflexes.body_raise_m == 0.0, 'the raise is released after body_raise_hold_s'
    assert wc.gait_state().globals['body_height_m'] == pytest.approx(wc.coord_params.height_m), \
        'after the release the body height target is the nominal one again'


def _load_controller(share):
    from crawler_walking.controller import WalkingController
    params = _controller().params
    params['commands']['stance_load_feedforward'] = share
    return WalkingController(params=params)


def test_stance_load_feedforward_carries_the_body_weight_on_the_stance_feet_only(samples):
    """commands.stance_load_feedforward 1: the feed-forward torques of the stance legs map (f = -(J^T)^-1 tau)
    to foot forces along the up direction (the posture control's estimate) that carry the whole body weight and
    balance it about the centre of mass (the base_link origin); swing legs (but for one waiting for support at
    the end of its swing) and lost legs get none; at 0 (the thesis' impedance) no leg gets any."""
    from crawler_msgs_py.layout import STANCE
    on, off = _load_controller(1.0), _load_controller(0.0)
    weight = on.model.body_mass * 9.81
    for wc in (on, off):
        wc.reset(samples[0])
        wc.set_command(0.05, 0.0, 0.0)
    settled = int(round(on.command_params.stance_load_ramp_s / 0.001)) + 1
    standing = np.zeros(6, int)       # steps each leg has stood with detected support
    checked = 0
    up_before = on.posture.up
    for k, s in enumerate(samples):
        a, b = on.step(s), off.step(s)
        assert not np.any(b.torque_ff), f'step {k}: feed-forward torque with stance_load_feedforward 0'
        phase = on.out.phase
        stance = phase == STANCE
        assert not np.any(a.torque_ff[~stance & ~on.out.waiting_for_support]), \
            f'step {k}: a leg out of stance (phase {phase}) gets feed-forward torque {a.torque_ff}'
        standing = np.where(stance & on.contact_state.support, standing + 1, 0)
        force = on.model.foot_forces(s.position, a.torque_ff)
        up = up_before / np.linalg.norm(up_before)
        up_before = on.posture.up          # the estimate the next step's feed-forward uses
        fz = force @ up
        assert np.all(fz >= -1e-9) and np.allclose(force - fz[:, None] * up, 0.0, atol=1e-9), \
            f'step {k}: the feed-forward must push the stance feet straight down, foot forces {force}, up {up}'
        assert fz.sum() <= weight * (1 + 1e-9), f'step {k}: feed-forward carries {fz.sum():.3f} N > body weight'
        if stance.sum() < 3 or np.any(standing[stance] < settled) or on.out.waiting_for_support.any():
            continue          # shares still ramping in, or faded out while a leg waits for support
        assert abs(fz.sum() - weight) < 1e-6 * weight, \
            f'step {k}: feed-forward carries {fz.sum():.3f} N of the {weight:.3f} N body weight'
        if np.all(fz[stance] > 0):
            moment = np.cross(on.out.foot_targets_body, fz[:, None] * up).sum(axis=0)
            assert np.allclose(moment, 0.0, atol=1e-6), f'step {k}: weight not balanced about the COG: {moment}'
        checked += 1
    assert checked > 200, f'only {checked} steps with settled stance legs checked'


def test_stance_load_feedforward_gives_a_lifted_robot_nothing(samples):
    """Without detected support (a lifted robot: no joint torque) the stance legs' shares, once taken up, fall to 0
    within another stance_load_ramp_s, so no leg is driven down into thin air."""
    wc = _load_controller(1.0)
    s0 = samples[0]
    wc.reset(s0)
    ramp = wc.command_params.stance_load_ramp_s
    for k in range(int(2.5 * ramp / 0.001) + 2):
        cmd = wc.step(JointSample(s0.stamp_s + 0.001 * (k + 1), s0.position, np.zeros((6, 3)), np.zeros((6, 3))))
    assert not np.any(cmd.torque_ff), f'a lifted robot still gets feed-forward torque {cmd.torque_ff}'


def test_stance_load_feedforward_never_pulls_a_foot_nor_lifts_more_than_the_weight():
    """With the centre of mass near the edge of the stance feet (here a forward-placed tripod plus a foot far
    ahead, as on a step face) the least-norm balance over all feet would pull the far foot (-2.3 N) and, that
    force cut to 0, feed 1.08 x the weight forward; the rule leaves that foot out and balances the weight over the
    rest: every force >= 0, their sum the weight, no moment about the centre of mass. With the centre of mass
    outside every three of the feet the weight is only shared (no balance exists), never exceeded."""
    from crawler_walking.step_kernel import balanced_forces
    feet = np.array([[0.30, 0.15], [0.60, 0.0], [-0.05, 0.15], [0.30, -0.15], [0.0, 0.0], [-0.05, -0.15]])
    weights = np.array([1.0, 1.0, 1.0, 1.0, 0.0, 1.0])
    forces = np.zeros(6)
    balanced_forces(feet, weights, 30.0, forces)
    assert np.all(forces >= 0.0) and forces[1] == 0.0 and forces[4] == 0.0, f'a foot pulled or is loaded: {forces}'
    assert forces.sum() == pytest.approx(30.0), f'fed forward {forces.sum():.3f} N of 30 N'
    assert np.allclose((forces[:, None] * feet).sum(axis=0), 0.0, atol=1e-9), \
        f'the weight is not balanced about the centre of mass: {forces}'
    ahead = feet + [0.5, 0.0]                           # the centre of mass behind all feet
    balanced_forces(ahead, weights, 30.0, forces)
    assert np.all(forces >= 0.0) and forces.sum() == pytest.approx(30.0), \
        f'outside the support the weight is shared, not exceeded: {forces}'
