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
