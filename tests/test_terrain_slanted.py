"""Slanted step face of the emulator's `step` terrain (thesis sec. 4.4: the simulations climb and descend slanted
steps): the PyBullet bodies must have the surface height_at() reports, without gaps or lips at the two kinks."""
import math

import numpy as np
import pybullet as p
import pytest

from crawler_hw_sim.config import SPEC_BY_NAME
from crawler_hw_sim.terrain import Terrain, resolve_terrain


@pytest.fixture
def cid():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


def _ray_heights(cid, xs, y=0.0):
    """Height of the first surface hit by a vertical ray down at each x (NaN: nothing hit)."""
    rays = p.rayTestBatch([(x, y, 1.0) for x in xs], [(x, y, -1.0) for x in xs], physicsClientId=cid)
    return np.array([r[3][2] if r[0] >= 0 else np.nan for r in rays])


def _terrain(cid, **kw):
    return Terrain(cid, resolve_terrain(dict(type='step', **kw)), friction=0.8)


@pytest.mark.parametrize('height_m', [0.08, -0.08, 0.04])
@pytest.mark.parametrize('angle_deg', [45.0, 60.0, 30.0])
def test_slanted_step_surface_matches_height_at(cid, height_m, angle_deg):
    d = 0.33
    terr = _terrain(cid, height_m=height_m, distance_m=d, face_angle_deg=angle_deg)
    run = abs(height_m) / math.tan(math.radians(angle_deg))
    assert terr.face_run_m() == pytest.approx(run)
    # dense around both kinks (a lip or a gap shows there), coarse elsewhere, several lateral positions
    xs = np.concatenate([np.linspace(-0.5, 1.2, 35), np.linspace(d - run - 0.01, d + 0.01, 61)])
    # Bullet's ray test against a box reads up to ~1.3 mm off within ~1.5 mm of the slab's upper corner (its
    # convex-cast tolerance; contacts there are exact, see the next test): allow that only next to the kinks.
    near_kink = np.minimum(np.abs(xs - (d - run)), np.abs(xs - d)) < 2e-3
    tol = np.where(near_kink, 2e-3, 2e-4)
    for y in (0.0, 0.12, -0.3):
        hit = _ray_heights(cid, xs, y)
        want = np.array([terr.height_at(x, y) for x in xs])
        assert np.all(np.isfinite(hit)), f'ray found no ground at x = {xs[np.isnan(hit)]} (gap in the terrain)'
        err = np.abs(hit - want) - tol
        worst = int(np.argmax(err))
        assert err.max() < 0, (f'h {height_m} m, face {angle_deg} deg, y {y}: at x = {xs[worst]:.4f} the '
                               f'surface is at {hit[worst]:.4f} m, height_at says {want[worst]:.4f} m')
    # height_at: the two levels and the face in between, in the walking direction +x
    lo, hi = (0.0, height_m)
    assert terr.height_at(d - run - 0.01, 0.0) == pytest.approx(lo)
    assert terr.height_at(d - run / 2, 0.0) == pytest.approx(height_m / 2)
    assert terr.height_at(d + 0.01, 0.0) == pytest.approx(hi)


@pytest.mark.parametrize('height_m', [0.08, -0.08])
def test_vertical_face_is_the_default_and_unchanged(cid, height_m):
    assert SPEC_BY_NAME['terrain.face_angle_deg'].default == 90.0
    d = 0.25
    terr = _terrain(cid, height_m=height_m, distance_m=d)
    assert terr.face_run_m() == 0.0
    assert len(terr.bodies) == 2, 'a vertical step is the plane plus one box, as before'
    xs = np.array([0.0, d - 0.003, d + 0.003, 0.6])
    want = np.array([0.0, 0.0, height_m, height_m])
    assert np.allclose(_ray_heights(cid, xs), want, atol=1e-4)
    assert np.allclose([terr.height_at(x, 0.0) for x in xs], want)


def _polyline_distance(x, z, pts):
    best = np.inf
    for (ax, az), (bx, bz) in zip(pts[:-1], pts[1:]):
        dx, dz = bx - ax, bz - az
        s = min(1.0, max(0.0, ((x - ax) * dx + (z - az) * dz) / (dx * dx + dz * dz)))
        best = min(best, math.hypot(x - ax - s * dx, z - az - s * dz))
    return best


@pytest.mark.parametrize('height_m', [0.08, -0.08])
def test_foot_contact_distance_follows_the_slanted_profile(cid, height_m):
    """What the foot contacts see (closest points of a foot-sized sphere, the contact-generation geometry):
    the distance to the terrain equals the distance to the ideal profile, with no lip or gap at the kinks."""
    d, angle = 0.33, 45.0
    terr = _terrain(cid, height_m=height_m, distance_m=d, face_angle_deg=angle)
    run = terr.face_run_m()
    lo_end = (d - run, 0.0)
    profile = [(-10.0, 0.0), lo_end, (d, height_m), (10.0, height_m)]
    r = 0.008
    ball = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=cid), -1,
                             basePosition=(0, 0, 1), physicsClientId=cid)
    for x in np.linspace(d - run - 0.03, d + 0.03, 49):
        for lift in (0.001, 0.004):
            z = terr.height_at(x, 0.0) + r + lift
            p.resetBasePositionAndOrientation(ball, (x, 0.0, z), (0, 0, 0, 1), physicsClientId=cid)
            got = min((c[8] for b in terr.bodies
                       for c in p.getClosestPoints(ball, b, 0.05, physicsClientId=cid)), default=np.inf)
            want = _polyline_distance(x, z, profile) - r
            assert abs(got - want) < 5e-4, (f'h {height_m}: foot sphere at x {x:.4f} m is {got * 1e3:.2f} mm from '
                                            f'the terrain, the ideal profile says {want * 1e3:.2f} mm')


def test_slanted_face_holds_a_resting_foot(cid):
    """A foot-sized sphere dropped on the face comes to rest on it (does not sink in or fall through a gap)."""
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    terr = _terrain(cid, height_m=0.08, distance_m=0.33, face_angle_deg=45.0)
    r = 0.008
    x0 = 0.33 - 0.04
    z0 = terr.height_at(x0, 0.0) + r * math.sqrt(2) + 1e-3   # a sphere touching a 45 deg face, 1 mm above it
    col = p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=cid)
    ball = p.createMultiBody(0.1, col, -1, basePosition=(x0, 0.0, z0), physicsClientId=cid)
    p.changeDynamics(ball, -1, lateralFriction=0.8, rollingFriction=0.05, physicsClientId=cid)
    for _ in range(500):
        p.stepSimulation(physicsClientId=cid)
    (x, _, z), _ = p.getBasePositionAndOrientation(ball, physicsClientId=cid)
    on_face = 0.25 < x < 0.33
    gap = z - terr.height_at(x, 0.0) - (r * math.sqrt(2) if on_face else r)
    assert z > 0.0, 'the foot fell through the terrain'
    assert abs(gap) < 2e-3, f'foot sphere at x {x:.3f} m is {gap * 1e3:.1f} mm off the surface'


@pytest.mark.parametrize('angle_deg, holds', [(35.0, True), (42.0, False)])
def test_contact_friction_is_the_robots_coefficient(cid, angle_deg, holds):
    """Bullet multiplies the friction coefficients of two touching bodies: the terrain must not scale down the
    robot's mu = 0.8 (thesis Appendix A). A block with mu = 0.8 stays on a 35 deg face (atan 0.8 = 38.7 deg) and
    slides down a 42 deg one."""
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    terr = Terrain(cid, resolve_terrain({'type': 'slope', 'angle_deg': angle_deg, 'distance_m': -1.0}), friction=0.8)
    a = math.radians(angle_deg)
    n = np.array([-math.sin(a), 0.0, math.cos(a)])
    c0 = np.array([0.5, 0.0, terr.height_at(0.5, 0.0)]) + n * 0.0101
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.01, 0.01, 0.01), physicsClientId=cid)
    block = p.createMultiBody(0.1, col, -1, basePosition=tuple(c0),
                              baseOrientation=p.getQuaternionFromEuler((0.0, -a, 0.0)), physicsClientId=cid)
    p.changeDynamics(block, -1, lateralFriction=0.8, physicsClientId=cid)
    for _ in range(500):
        p.stepSimulation(physicsClientId=cid)
    moved = float(np.linalg.norm(np.array(p.getBasePositionAndOrientation(block, physicsClientId=cid)[0]) - c0))
    if holds:
        assert moved < 0.005, f'mu = 0.8 must hold on a {angle_deg} deg face, the block slid {moved:.3f} m'
    else:
        assert moved > 0.05, f'mu = 0.8 cannot hold on a {angle_deg} deg face, the block moved only {moved:.3f} m'
