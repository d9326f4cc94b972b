"""Gait coordination core: each mechanism's effect on the PEP radius (eq. 4.1-4.3, numbers by hand),
mechanism 0, central stop, rewiring on leg loss (Table 5.1)."""
import numpy as np
import pytest

from crawler_description import default_model
from crawler_msgs_py.layout import LOST, STANCE, SWING
from crawler_walking.coordination import Coordinator, CoordinationParams
from crawler_walking.network import IDX, LEGS, NEIGHBOURS

MM = 1e-3
L1, L2, L3, R1, R2, R3 = (IDX[l] for l in LEGS)


def params_only(**tables):
    """Params with all weights zero except the given tables (e.g. k1_mm={'L2L1': 10})."""
    d = {'weights': {'k1_mm': {}, 'k2_mm': {}, 'k3_mm': {}}}
    d['weights'].update(tables)
    return CoordinationParams.from_dict(d)


def coord(params=None):
    return Coordinator(default_model(), params or CoordinationParams())


def force_swing(c, leg, duration_s=10.0):
    """Put a leg into a long swing (state set directly, to isolate the receiving leg's PEP radius)."""
    core = c.core
    k = IDX[leg]
    core.phase[0, k] = SWING
    core.start[0, k] = core.f[0, k]
    core.target[0, k] = core.f[0, k]
    core.rate[0, k] = 1.0 / duration_s
    core.s[0, k] = 0.0


def test_mechanism1_adds_k1_during_swing_and_t_m1_after():
    c = coord(params_only(k1_mm={'L2L1': 10.0}))
    force_swing(c, 'L2', duration_s=0.05)
    out = c.step(0.001)
    assert out.pep_radius_m[L1] == pytest.approx(0.040 + 0.010), 'L2 swinging must inhibit L1 by k1 = 10 mm'
    assert out.mechanism_contributions[L1, 1] == pytest.approx(0.010)
    for _ in range(60):      # swing ends after 50 ms
        out = c.step(0.001)
    assert c.phase[L2] == STANCE
    assert out.pep_radius_m[L1] == pytest.approx(0.050), 'mechanism 1 must stay active t_m1 after touch-down'
    for _ in range(120):     # > t_m1 = 0.1 s later
        out = c.step(0.001)
    assert out.pep_radius_m[L1] == pytest.approx(0.040), 'mechanism 1 must end t_m1 = 0.1 s after touch-down'


def test_mechanism2_subtracts_k2_during_whole_stance():
    c = coord(params_only(k2_mm={'R1L1': 10.0}))
    out = c.step(0.001)
    assert out.pep_radius_m[L1] == pytest.approx(0.030), 'R1 in stance must excite L1 by k2 = 10 mm (m2 = -1)'
    for _ in range(500):
        out = c.step(0.001)
    assert out.pep_radius_m[L1] == pytest.approx(0.030), 'mechanism 2 has no timing: active in the whole stance'
    force_swing(c, 'R1')
    out = c.step(0.001)
    assert out.pep_radius_m[L1] == pytest.approx(0.040), 'no mechanism 2 output while the sender swings'


@pytest.mark.parametrize('x_mm, m3', [(-20.0, -0.75), (0.0, -0.5), (20.0, -0.25), (-45.0, -1.0625)])
def test_mechanism3_ramp_eq_4_1(x_mm, m3):
    # R1 foot at x (relative to its circle centre), walking forward: the foot moves along -x, so the distance to
    # the nominal PEP circle along the foot velocity is d = 40 mm + x; m3 = -(1 - d / (2 * 40 mm)).
    c = coord(params_only(k3_mm={'R1L1': 5.0}))
    c.core.f[0, R1] = [x_mm * MM, 0.0]
    c.set_command(1e-6, 0.0, 0.0)         # direction only; the feet do not move measurably
    out = c.step(1e-6)
    assert out.pep_radius_m[L1] == pytest.approx(0.040 + 0.005 * m3, abs=1e-9), \
        f'eq. 4.1: m3 should be {m3} for the sender foot at x = {x_mm} mm'


def test_eq_4_3_all_mechanisms_on_L1():
    # r_pep,L1 = r_nom + k1,L2L1 m1,L2 + k2,L2L1 m2,L2 + k2,R1L1 m2,R1 + k3,R1L1 m3,R1
    #          = 40 + 10 * 1 + 5 * 0 + 10 * (-1) + 5 * (-0.75) = 36.25 mm  (L2 swinging, R1 stance at x = -20 mm)
    c = coord()
    force_swing(c, 'L2')
    c.core.f[0, R1] = [-0.020, 0.0]
    c.set_command(1e-6, 0.0, 0.0)
    out = c.step(1e-6)
    assert out.pep_radius_m[L1] == pytest.approx(0.03625, abs=1e-9)
    np.testing.assert_allclose(out.mechanism_contributions[L1], [0.0, 0.010, -0.010, -0.00375], atol=1e-9,
                               err_msg='per-mechanism contributions of eq. 4.3 for L1')


def test_mechanism0_never_lets_neighbours_swing_together_under_random_commands():
    from crawler_walking.coordination import GaitBatch
    rng = np.random.default_rng(3)
    p = CoordinationParams()
    m = default_model()
    b = GaitBatch(m.nominal_foot_positions(p.height_m, p.reach_m), p, n=40)
    pairs = [(IDX[a], IDX[n]) for a, ns in NEIGHBOURS.items() for n in ns]
    dt = 0.01
    for k in range(3000):     # 30 s, abrupt command changes (incl. reversals) every second
        if k % 100 == 0:
            cmd = rng.uniform([-0.12, -0.12, -0.6], [0.12, 0.12, 0.6], size=(40, 3))
            b.set_command(cmd)
        b.step(dt)
        sw = b.phase == SWING
        for i, j in pairs:
            assert not np.any(sw[:, i] & sw[:, j]), f'neighbours {LEGS[i]} and {LEGS[j]} swing together ' \
                                                    f'at t = {k * dt:.2f} s'


def test_central_stop_at_r_pep_max_and_release_when_the_neighbour_lands():
    c = coord()
    c.set_command(0.04, 0.0, 0.0)
    force_swing(c, 'L2', duration_s=1.5)          # a long swing of L1's neighbour
    c.core.f[0, L1] = [-0.035, 0.0]               # L1 close to its PEP, moving backwards
    stop_seen = None
    for k in range(1400):
        out = c.step(0.001)
        if out.central_stop and stop_seen is None:
            stop_seen = k
            f_stop = c.core.f[0].copy()
            assert 'mechanism0' in out.central_stop_sources
            assert np.hypot(*c.core.f[0, L1]) == pytest.approx(0.050, abs=1e-6), \
                'the held leg must stop exactly at r_pep_max'
            assert out.held[L1]
    assert stop_seen is not None, 'L1 held by mechanism 0 must raise a central stop at r_pep_max'
    stance = c.phase == STANCE
    np.testing.assert_allclose(c.core.f[0][stance], f_stop[stance], atol=1e-12,
                               err_msg='stance feet must not move during a central stop')
    assert c.phase[L1] == STANCE
    for _ in range(200):
        out = c.step(0.001)
        if c.phase[L2] == STANCE:
            break
    assert c.phase[L2] == STANCE
    out = c.step(0.001)
    assert c.phase[L1] == SWING, 'L1 must start its swing as soon as its neighbour L2 stands'
    assert not out.central_stop, 'the central stop must be released when the blocking leg has finished'


def test_external_central_stop_request_and_release():
    c = coord()
    c.set_command(0.03, 0.0, 0.0)
    for _ in range(300):
        c.step(0.001)
    c.request_central_stop('search')
    out = c.step(0.001)
    f0 = c.core.f[0].copy()
    for _ in range(100):
        out = c.step(0.001)
    assert out.central_stop and 'search' in out.central_stop_sources
    st = c.phase == STANCE
    np.testing.assert_allclose(c.core.f[0][st], f0[st], atol=1e-12, err_msg='stance frozen during the stop')
    c.release_central_stop('search')
    out = c.step(0.001)
    assert not out.central_stop
    assert not np.allclose(c.core.f[0][st], f0[st]), 'stance must resume after the release'


def test_rewiring_happens_in_the_same_step_as_the_loss():
    c = coord()
    c.set_command(0.03, 0.0, 0.0)
    for _ in range(2000):
        c.step(0.001)
    c.set_lost(['L1'])
    W, A = c.core.W, c.core.A
    assert A[L2, R1] and A[R1, L2], 'L2 and R1 become mechanism-0 neighbours when L1 is lost (Fig. 5.2a)'
    assert W[2, L2, R1] == pytest.approx(0.010) and W[2, R1, L2] == pytest.approx(0.005), 'Table 5.1 k2'
    assert W[3, L2, R1] == 0.0 and W[3, R1, L2] == 0.0, 'no mechanism 3 in the new couplings'
    assert not W[:, L1, :].any() and not W[:, :, L1].any(), 'the lost leg leaves the network'
    out = c.step(0.001)
    assert out.phase[L1] == LOST, 'the lost leg must be marked lost in the same step'
    # L2's mechanism-2 input now includes R1 (k2,R1L2 = 5 mm) when R1 stands
    st = out.phase == STANCE
    expected = -(0.005 * st[L3] + 0.005 * st[R2] + 0.005 * st[R1])
    assert out.mechanism_contributions[L2, 2] == pytest.approx(expected), 'R1 -> L2 coupling active'
    c.set_lost([])
    W0, A0 = CoordinationParams().weights(())
    np.testing.assert_array_equal(c.core.W, W0, err_msg='recovery must restore the normal network')
    np.testing.assert_array_equal(c.core.A, A0)


@pytest.mark.parametrize('lost, pairs', [('L2', [('L1', 'L3')]), ('L3', [('L2', 'R3')]), ('R1', [('R2', 'L1')])])
def test_bridging_couplings_per_lost_leg(lost, pairs):
    p = CoordinationParams()
    W, A = p.weights((lost,))
    for a, b in pairs:
        assert A[IDX[a], IDX[b]], f'{a}-{b} must become neighbours when {lost} is lost'
    if lost == 'L2':
        assert W[1, L3, L1] == pytest.approx(0.005) and W[2, L3, L1] == pytest.approx(0.005)
        # the diagonal bridges keep their Table 5.1 weights but no swing inhibition (leg_loss.mechanism0_bridges)
        assert W[2, R2, L1] == pytest.approx(0.010) and W[2, L1, R2] == pytest.approx(0.005)
        assert not A[IDX['L1'], IDX['R2']] and not A[IDX['L3'], IDX['R2']], 'R2 must keep two swing inhibitors'


def test_unknown_parameter_is_rejected_with_its_name():
    with pytest.raises(ValueError, match='coordination.r_pep_nominal'):
        CoordinationParams.from_dict({'coordination': {'r_pep_nominal': 0.04}})
    with pytest.raises(ValueError, match='L9'):
        CoordinationParams.from_dict({'weights': {'k1_mm': {'L9L2': 10.0}}})
    # sections owned by other parts of the walking layer are ignored
    CoordinationParams.from_dict({'contact': {'anything': 1}, 'reflexes': {}})


def test_walking_yaml_holds_the_thesis_defaults():
    """The dataclass defaults are the thesis' values; walking.yaml holds them too, except the swing of the
    step-climbing profile (posture.py, beyond the thesis, on by default)."""
    import dataclasses
    from crawler_description.paths import load_ros_params, param_file
    from crawler_walking.posture import STEP_CLIMBING_PROFILE
    d = load_ros_params(param_file('walking.yaml'), 'walking_layer')
    expected = dataclasses.replace(CoordinationParams(), **STEP_CLIMBING_PROFILE['trajectory'])
    assert CoordinationParams.from_dict(d) == expected, \
        'params/walking.yaml must hold the Table 4.1 / 5.1 values (the dataclass defaults) and the profile\'s swing'
