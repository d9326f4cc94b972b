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


def _controller(posture=None):
    from crawler_walking.controller import WalkingController, load_walking_params
    params = copy.deepcopy(load_walking_params())
    params.setdefault('commands', {})['timeout_s'] = 0.0
    if posture:
        params['posture'] = posture
    return WalkingController(params=params)


def test_posture_control_rotates_the_targets_only_once_it_acts(samples):
    """With the posture control on, the step leaves the compiled call before the IK; while the control has not
    turned the targets the commands equal those of the default step bit for bit, afterwards they differ."""
    plain = _controller()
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
