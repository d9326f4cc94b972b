"""Velocity envelopes for every leg set the walking layer accepts (0, 1 or 2 lost legs), never the intact robot's
for an impaired one, and the exact ray test that scales a command into the envelope."""
import itertools
import shutil
import warnings

import numpy as np
import pytest

from crawler_walking.envelope import (
    LEGS,
    PLANES,
    VelocityEnvelope,
    config_name,
    envelope_dir,
)

ACCEPTED = [()] + [(l,) for l in LEGS] + list(itertools.combinations(LEGS, 2))


@pytest.mark.parametrize('lost', ACCEPTED, ids=[config_name(s) for s in ACCEPTED])
def test_every_accepted_leg_set_has_its_own_envelope_file(lost):
    """Before: with two legs lost there was no file and the walking layer used the intact envelope."""
    path = envelope_dir() / f'{config_name(lost)}.yaml'
    assert path.is_file(), f'no envelope file {path}: run crawler_walking.sweep.two_leg_envelopes'
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        env = VelocityEnvelope.load(lost)
    assert env.lost == tuple(lost), f'{path} is for {env.lost}'
    for leg in lost if len(lost) == 2 else ():
        single = VelocityEnvelope.load((leg,)).extremes()
        for k, v in env.extremes().items():
            assert v <= single[k] + 1e-6, f'{config_name(lost)} {k} = {v} exceeds the {leg}-lost envelope ({single[k]})'


def test_missing_file_is_derived_conservatively_never_the_intact_envelope(tmp_path):
    for name in ['none'] + list(LEGS):
        shutil.copy(envelope_dir() / f'{name}.yaml', tmp_path / f'{name}.yaml')
    with pytest.warns(RuntimeWarning, match='intersection'):
        env = VelocityEnvelope.load(('L1', 'R2'), directory=tmp_path)
    intact = VelocityEnvelope.load((), directory=tmp_path).extremes()
    l1, r2 = (VelocityEnvelope.load((leg,), directory=tmp_path).extremes() for leg in ('L1', 'R2'))
    for k, v in env.extremes().items():
        assert v <= 0.5 * min(l1[k], r2[k]) + 1e-4, f'{k} = {v}: not half of the smaller single-loss limit'
        assert v < intact[k] or intact[k] == 0, f'{k} = {v}: as permissive as the intact robot ({intact[k]})'


def test_scale_into_lands_on_the_boundary_along_the_command():
    env = VelocityEnvelope.load(('L3',))
    rng = np.random.default_rng(3)
    for c in rng.uniform(-1, 1, (200, 3)) * np.array([0.2, 0.2, 1.0]):
        s = np.asarray(env.scale_into(*c))
        if env.contains(*c):
            assert np.allclose(s, c), 'a command inside must pass unchanged'
            continue
        k = s @ c / (c @ c)
        assert 0 <= k < 1 and np.allclose(s, k * c, atol=1e-12), f'{c}: not scaled along its direction: {s}'
        assert env.contains(*s), f'{c} -> {s}: scaled command not inside'
        # scaled no more than needed: just beyond, the segment from zero leaves the envelope (the polygons have
        # grid-resolution zigzags, so beyond that the ray may come back in: the segment is what counts)
        assert not env.contains(*(s * (1 + 1e-5))), f'{c} -> {s}: scaled more than needed'
        # the whole segment from zero is inside (a fine sampling agrees with the exact ray test)
        assert all(env.contains(*(f * s)) for f in np.linspace(0, 1, 50)), f'{c}: segment leaves the envelope'


def test_polygons_are_finite_and_contain_standing_still():
    for lost in ACCEPTED:
        env = VelocityEnvelope.load(lost)
        assert env.contains(0.0, 0.0, 0.0), f'{config_name(lost)}: standing still must be feasible'
        assert all(np.all(np.isfinite(env.polygon(p))) for p in PLANES)


def test_lost_middle_leg_costs_a_third_of_the_speed_a_front_or_hind_leg_a_half():
    """Thesis sec. 5.2 (Fig. 5.4): a lost front or hind leg roughly halves the straight-line top speed, a lost
    middle leg costs about a third (intact 90 mm/s -> ~60 mm/s). Before: 50 mm/s for every single loss, because
    mechanism 0 on all Table 5.1 bridges made the other middle leg a neighbour of four legs."""
    intact = VelocityEnvelope.load(()).extremes()['vx_forward_m_s']
    for lost in (('L1',), ('L3',), ('R1',), ('R3',)):
        ratio = VelocityEnvelope.load(lost).extremes()['vx_forward_m_s'] / intact
        assert 0.45 <= ratio <= 0.62, f'{lost}: {ratio:.2f} of the intact top speed, thesis about one half'
    for lost in (('L2',), ('R2',)):
        v = VelocityEnvelope.load(lost).extremes()['vx_forward_m_s']
        assert 0.055 <= v <= 0.07 and 0.6 <= v / intact <= 0.75, \
            f'{lost}: top speed {v * 1e3:.0f} mm/s ({v / intact:.2f} of intact), thesis ~60 mm/s (two thirds)'


def test_lost_middle_leg_network_keeps_the_other_middle_leg_at_two_swing_inhibitors():
    from crawler_walking.coordination import CoordinationParams
    from crawler_walking.network import IDX
    p = CoordinationParams()
    for leg, other, ipsi in (('L2', 'R2', ('L1', 'L3')), ('R2', 'L2', ('R1', 'R3'))):
        W, A = p.weights((leg,))
        assert A[IDX[other]].sum() == 2, f'{leg} lost: {other} inhibited by {A[IDX[other]].sum()} legs, expected 2'
        assert A[IDX[ipsi[0]], IDX[ipsi[1]]], f'{leg} lost: the ipsilateral bridge {ipsi} must inhibit swings'
        assert W[2, IDX[other], IDX[ipsi[0]]] > 0, f'{leg} lost: the Table 5.1 k2 weights stay on the diagonals'
    W, A = p.weights(('L1', 'R2'))
    assert A[IDX['L2'], IDX['R1']] and A[IDX['R1'], IDX['R3']], 'two legs lost: every bridge inhibits swings'


def test_gait_of_a_lost_middle_leg_is_stable_at_60_mm_s_with_and_without_cog_shift():
    """Short version of the L2 sweep (docs/fidelity.md): 60 mm/s is coordination-stable; with mechanism 0 on
    every Table 5.1 bridge it is not."""
    from crawler_walking.coordination import CoordinationParams
    from crawler_walking.gait_sim import simulate
    cmd = [[0.06, 0.0, 0.0]]
    for cog in (False, True):
        r = simulate(cmd, lost=('L2',), cog_shift=cog, duration_s=90.0, dt_s=0.01)
        assert r.stable[0], f'L2 lost, 60 mm/s, COG shift {cog}: {r.neighbour_overlap_steps[0]} overlap steps, ' \
                            f'{r.central_stops[0]} central stops'
    from crawler_walking.network import bridge_pairs
    every = CoordinationParams(mechanism0_bridges={leg: [a + b for a, b in bridge_pairs([leg])] for leg in LEGS})
    r = simulate(cmd, params=every, lost=('L2',), duration_s=90.0, dt_s=0.01)
    assert not r.stable[0], 'with mechanism 0 on every bridge 60 mm/s should be unstable (the 50 mm/s cap)'
