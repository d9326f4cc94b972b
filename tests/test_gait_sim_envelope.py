"""Velocity envelopes: construction from a stability grid, file round trip, contains / scale_into, fallback,
and the delivered params/envelopes files."""

import numpy as np
import pytest

from crawler_walking.envelope import PLANES, VelocityEnvelope, envelope_dir, points_in_polygon, region_polygon
from crawler_walking.sweep import axis_max


def box_env(vx=0.08, vy=0.06, wz=0.3, lost=()):
    sq = lambda a, b: np.array([[-a, -b], [a, -b], [a, b], [-a, b]])
    return VelocityEnvelope({'vx_vy': sq(vx, vy), 'vx_wz': sq(vx, wz), 'vy_wz': sq(vy, wz)}, lost)


def test_contains_and_scale_into_keep_the_direction():
    e = box_env()
    assert e.contains(0.05, 0.02, 0.1)
    assert not e.contains(0.10, 0.0, 0.0)
    assert not e.contains(0.0, 0.0, 0.5)
    assert not e.contains(float('nan'), 0.0, 0.0)
    vx, vy, wz = e.scale_into(0.16, 0.06, 0.0)     # vx limits: factor 0.5
    assert (vx, vy, wz) == pytest.approx((0.08, 0.03, 0.0), abs=1e-4)
    assert e.contains(vx * 0.999, vy * 0.999, wz)
    assert e.scale_into(0.01, 0.01, 0.01) == (0.01, 0.01, 0.01), 'commands inside are unchanged'


def test_save_load_round_trip_and_fallback(tmp_path):
    e = box_env(lost=('L1',))
    e.metadata = {'grid': 'test'}
    e.save(tmp_path / 'L1.yaml')
    box_env().save(tmp_path / 'none.yaml')
    l1 = VelocityEnvelope.load(lost=('L1',), directory=tmp_path)
    np.testing.assert_allclose(l1.polygon('vx_vy'), e.polygon('vx_vy'))
    assert l1.lost == ('L1',) and l1.metadata['grid'] == 'test'
    with pytest.warns(RuntimeWarning, match='L2'):
        fb = VelocityEnvelope.load(lost=('L2',), directory=tmp_path)
    # no file: half of what the parts allow (here the intact box), never the intact envelope itself
    assert fb.lost == ('L2',) and fb.extremes()['vx_forward_m_s'] == pytest.approx(0.04, abs=1e-4), fb.extremes()
    with pytest.raises(ValueError):
        e.polygon('vx_vz')


def test_mirror_for_right_side_legs():
    e = VelocityEnvelope({'vx_vy': [[0, 0], [0.1, 0.0], [0.1, 0.05]], 'vx_wz': [[0, 0], [0.1, 0], [0.1, 0.2]],
                          'vy_wz': [[0, 0], [0.1, 0], [0.1, 0.2]]}, ('L1',))
    m = e.mirrored()
    assert m.lost == ('R1',)
    np.testing.assert_allclose(m.polygon('vx_vy')[:, 1], -e.polygon('vx_vy')[:, 1])
    np.testing.assert_allclose(m.polygon('vy_wz'), -e.polygon('vy_wz'))


def test_region_polygon_follows_the_stable_grid_points():
    a = np.round(np.arange(-0.1, 0.1001, 0.005), 6)
    b = np.deg2rad(np.arange(-30, 30.01, 2.5))
    A, B = np.meshgrid(a, b, indexing='ij')
    stable = (A / 0.06) ** 2 + (B / np.deg2rad(20)) ** 2 <= 1.0      # an ellipse
    stable |= (np.abs(B) < 1e-9) & (np.abs(A) <= 0.09)                # plus a thin tongue along wz = 0
    poly = region_polygon(a, b, stable)
    inside = points_in_polygon(np.stack([A.ravel(), B.ravel()], 1), poly).reshape(A.shape)
    np.testing.assert_array_equal(inside, stable, err_msg='the polygon must hold exactly the stable grid points')
    assert axis_max(a, b, stable, (0, 1)) == pytest.approx(0.09)


def test_delivered_envelope_files():
    d = envelope_dir()
    names = ('none', 'L1', 'L2', 'L3', 'R1', 'R2', 'R3')
    missing = [n for n in names if not (d / f'{n}.yaml').is_file()]
    if missing == list(names):
        pytest.skip(f'no envelopes in {d} yet (crawler-gait-sim sweep writes them)')
    assert not missing, f'envelope files missing in {d}: {missing}'
    env = {n: VelocityEnvelope.load(lost=() if n == 'none' else (n,)) for n in names}
    assert env['none'].contains(0.04, 0.0, 0.0) and env['none'].contains(0.0, 0.04, 0.0)
    assert env['none'].contains(0.0, 0.0, np.deg2rad(10.0)), 'turning on the spot at 10 deg/s is feasible'
    assert not env['none'].contains(0.15, 0.0, 0.0)
    for n in names[1:]:
        assert env[n].extremes()['vx_forward_m_s'] < env['none'].extremes()['vx_forward_m_s'], \
            f'losing {n} must reduce the feasible forward speed'
    np.testing.assert_allclose(env['R1'].polygon('vx_vy')[:, 1], -env['L1'].polygon('vx_vy')[:, 1],
                               err_msg='R1 is the mirror image of L1')
    for n, e in env.items():
        for p in PLANES:
            assert len(e.polygon(p)) < 400, f'{n}/{p}: envelope polygons must stay small'
