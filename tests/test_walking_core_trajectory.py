"""Gait coordination core: return-stroke geometry (sec. 4.2/4.3), command reversal, leg loss rest pose,
workspace of the AEP/PEP circles, stance grounding, hooks (safety value, paused swing), stability margin."""
import numpy as np
import pytest

from crawler_description import default_model
from crawler_msgs_py.layout import LOST, STANCE, SWING
from crawler_walking.coordination import Coordinator, CoordinationParams
from crawler_walking.network import IDX, LEGS, NEIGHBOURS
from crawler_walking.stability import stability_margin
from crawler_walking.trajectory import swing_height

L1, L2, L3, R1, R2, R3 = (IDX[l] for l in LEGS)
PAIRS = [(IDX[a], IDX[n]) for a, ns in NEIGHBOURS.items() for n in ns]


def walk(c, seconds, dt=0.001, until=None):
    out = None
    for _ in range(int(round(seconds / dt))):
        out = c.step(dt)
        if until is not None and until(out):
            break
    return out


def test_circles_with_r_pep_max_and_the_swing_apex_are_reachable_at_nominal_height():
    m = default_model()
    p = CoordinationParams()
    centres = m.nominal_foot_positions(p.height_m, p.reach_m)
    for a in np.linspace(0, 2 * np.pi, 36, endpoint=False):
        for r in (p.r_pep_max_m, p.r_aep_nom_m):
            feet = centres.copy()
            feet[:, 0] += r * np.cos(a)
            feet[:, 1] += r * np.sin(a)
            assert m.ik(feet).reachable.all(), f'foot on the {r * 1e3:.0f} mm circle at {np.rad2deg(a):.0f} deg ' \
                                               'must be inside the joint ranges'
            feet[:, 2] += p.step_height_m
            assert m.ik(feet).reachable.all(), 'swing apex above the circle must be reachable'


def test_swing_target_geometry_straight_line_constant_speed_and_height_profile():
    m = default_model()
    p = CoordinationParams()
    c = Coordinator(m, p)
    cmd = (0.03, -0.02, 0.2)
    c.set_command(*cmd)
    dt = 0.001
    out = walk(c, 20.0, dt, until=lambda o: o.swing_started.any())
    assert out.swing_started.any()
    k = int(np.flatnonzero(out.swing_started)[0])
    centre = out.pep_centres[k]
    target = c.core.target[0, k] + centre[:2]
    start = out.foot_targets_body[k].copy()
    # target on the AEP circle, along the walking direction at the circle centre: v + w x c
    walk_dir = np.array([cmd[0] - cmd[2] * centre[1], cmd[1] + cmd[2] * centre[0]])
    walk_dir /= np.linalg.norm(walk_dir)
    assert np.linalg.norm(target - centre[:2]) == pytest.approx(p.r_aep_nom_m, abs=1e-9)
    np.testing.assert_allclose((target - centre[:2]) / p.r_aep_nom_m, walk_dir, atol=1e-9,
                               err_msg='AEP target must lie opposite to the stance velocity at the centre')
    np.testing.assert_allclose(out.aep_targets[k, :2], target, atol=1e-9)
    L = np.linalg.norm(target - start[:2])
    T = max(L / p.v_swing_m_s, p.min_swing_time_s)
    pts = [start]
    while c.phase[k] == SWING:
        o = c.step(dt)
        pts.append(o.foot_targets_body[k].copy())
    pts = np.array(pts)
    steps = len(pts) - 1
    assert steps * dt == pytest.approx(T, abs=2 * dt), 'return stroke at constant v_swing'
    # straight line in the common plane: distance of every xy point from the line start->target
    d = target - start[:2]
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    assert np.max(np.abs((pts[:, :2] - start[:2]) @ n)) < 1e-9, 'return stroke must be a straight line'
    np.testing.assert_allclose(pts[-1, :2], target, atol=1e-9, err_msg='swing must end on its AEP target')
    speeds = np.linalg.norm(np.diff(pts[:-1, :2], axis=0), axis=1) / dt
    assert np.allclose(speeds[1:-1], L / T, rtol=1e-6), 'constant horizontal speed'
    z_stance = -p.height_m
    assert pts[:, 2].max() == pytest.approx(z_stance + p.step_height_m, abs=1e-4), 'apex = step height'
    assert pts[-1, 2] == pytest.approx(z_stance, abs=1e-9)


def test_swing_height_polynomials():
    s = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    z = swing_height(s, np.full(5, -0.08), np.full(5, -0.085), 0.03)
    top = -0.08 + 0.03
    np.testing.assert_allclose(z, [-0.08, -0.08 + 0.75 * (top + 0.08), top, -0.085 + 0.75 * (top + 0.085), -0.085])


def test_swing_completes_after_a_command_reversal_then_a_new_stroke_starts():
    c = Coordinator(default_model(), CoordinationParams())
    c.set_command(0.04, 0.0, 0.0)
    out = walk(c, 30.0, until=lambda o: o.swing_started.any())
    k = int(np.flatnonzero(out.swing_started)[0])
    target = c.core.target[0, k].copy()
    assert target[0] > 0, 'forward walking: the AEP target is at the front of the circle'
    for _ in range(50):
        c.step(0.001)
    c.set_command(-0.04, 0.0, 0.0)       # reversal mid-swing
    out = walk(c, 3.0, until=lambda o: o.touchdown[k])
    assert out.touchdown[k]
    np.testing.assert_allclose(out.foot_targets_body[k, :2] - out.pep_centres[k, :2], target, atol=1e-9,
                               err_msg='a started return stroke must be completed to its original target')
    if not out.swing_started[k]:     # the foot lands on what is now its PEP side: it steps again at once
        out = walk(c, 3.0, until=lambda o: o.swing_started[k])
    assert out.swing_started[k], 'the leg must start a new return stroke towards the new target'
    assert c.core.target[0, k, 0] < 0, 'the new target lies in the new walking direction (rear of the circle)'


def test_stance_feet_are_fixed_in_the_world():
    c = Coordinator(default_model(), CoordinationParams())
    c.set_command(0.03, 0.01, 0.15)
    walk(c, 5.0)
    dt = 0.001
    out0 = c.step(dt)
    out1 = c.step(dt)
    st = (out0.phase == STANCE) & (out1.phase == STANCE)
    v, w = np.array([0.03, 0.01]), 0.15
    p = out0.foot_targets_body[st, :2]
    expected = -(v + w * np.stack([-p[:, 1], p[:, 0]], 1))
    np.testing.assert_allclose((out1.foot_targets_body[st, :2] - p) / dt, expected, rtol=1e-3, atol=1e-6,
                               err_msg='stance foot velocity must be -(v + w x p)')
    np.testing.assert_allclose(out1.stance_velocity_body[st, :2], expected, rtol=1e-3, atol=1e-6)


def test_straight_walk_40mm_s_no_neighbour_overlap_and_all_reachable():
    c = Coordinator(default_model(), CoordinationParams())
    c.set_command(0.04, 0.0, 0.0)
    dt = 0.005
    stops_after = 0
    for k in range(int(30.0 / dt)):
        out = c.step(dt)
        sw = out.phase == SWING
        for i, j in PAIRS:
            assert not (sw[i] and sw[j]), f'{LEGS[i]} and {LEGS[j]} swing together at t = {k * dt:.2f} s'
        assert out.reachable.all(), f'IK not reachable at t = {k * dt:.2f} s: {out.reachable}'
        if k * dt > 15.0:
            stops_after += out.central_stop
    assert stops_after == 0, 'a straight walk at 40 mm/s must settle without central stops'


def test_lost_leg_rests_lifted_and_the_rest_keeps_walking():
    p = CoordinationParams()
    c = Coordinator(default_model(), p)
    c.set_command(0.03, 0.0, 0.0)
    walk(c, 10.0)
    c.set_lost(['L1'])
    out = walk(c, 1.0)
    assert out.phase[L1] == LOST
    foot = out.foot_targets_body[L1]
    centre = out.pep_centres[L1]
    assert foot[2] == pytest.approx(-out.body_height_m + p.rest_lift_m, abs=1e-6), 'lost leg must rest lifted'
    np.testing.assert_allclose(foot[:2], centre[:2], atol=1e-6, err_msg='resting pose at the workspace centre')
    assert out.reachable[L1]
    # COG shift away from L1: 20 mm right and 20 mm back, reached at the body adjust rate
    walk(c, 2.0)
    np.testing.assert_allclose(c.core.offset[0], [-0.02, -0.02], atol=1e-9)
    pairs = PAIRS + [(L2, R1)]
    for k in range(int(12.0 / 0.005)):
        out = c.step(0.005)
        sw = out.phase == SWING
        for i, j in pairs:
            assert not (sw[i] and sw[j]), f'{LEGS[i]} and {LEGS[j]} swing together after the loss of L1'
    assert np.all(c.core.phase[0, [L2, L3, R1, R2, R3]] != LOST)
    c.set_lost([])
    out = walk(c, 5.0)
    assert out.phase[L1] != LOST, 'recovery returns the leg to the gait'
    assert np.any(c.core.phase[0] == STANCE)


def test_safety_value_hook_waits_for_support_and_paused_swing_freezes():
    c = Coordinator(default_model(), CoordinationParams())
    c.set_command(0.04, 0.0, 0.0)
    out = walk(c, 30.0, until=lambda o: o.swing_started.any())
    k = int(np.flatnonzero(out.swing_started)[0])
    c.pause_swing(k, True)
    s0 = c.core.s[0, k]
    for _ in range(100):
        out = c.step(0.001)
    assert c.core.s[0, k] == s0, 'a paused swing must not progress'
    c.pause_swing(k, False)
    contact = np.ones(6, bool)
    contact[k] = False
    for _ in range(3000):
        out = c.step(0.001, contact=contact)
        if out.waiting_for_support[k]:
            break
    assert out.waiting_for_support[k] and out.phase[k] == SWING, 'no support: wait at the swing end'
    out = c.step(0.001, contact=np.ones(6, bool))
    assert out.phase[k] == STANCE and out.touchdown[k], 'support found: enter stance'
    # safety value 0: stance at the end of the nominal swing regardless of contact
    c.require_support[:] = False
    out = walk(c, 30.0, until=lambda o: o.swing_started.any())
    j = int(np.flatnonzero(out.swing_started)[0])
    for _ in range(3000):
        out = c.step(0.001, contact=np.zeros(6, bool))
        if out.phase[j] == STANCE:
            break
    assert out.phase[j] == STANCE and not out.waiting_for_support[j]


def test_stability_margin_by_hand():
    # square of four feet at (+-1, +-1): COM at the centre is 1 from every edge
    feet = np.array([[1, 1], [0, 5], [-1, 1], [1, -1], [0, -5], [-1, -1]], float)
    sup = np.array([1, 0, 1, 1, 0, 1], bool)
    m, edge = stability_margin(feet, sup)
    assert m == pytest.approx(1.0)
    # tripod L1, L3, R2 with R2 at (0, -1): edge L1-L3 at y = 1 (distance 1), edges to R2: 1/sqrt(5)
    feet[4] = [0, -1]
    m, edge = stability_margin(feet, np.array([1, 0, 1, 0, 1, 0], bool))
    assert m == pytest.approx(1 / np.sqrt(5))
    assert set(edge.tolist()) in ({0, 4}, {2, 4})
    # COM outside: negative, distance to the polygon
    m, _ = stability_margin(feet + [0, 3], np.array([1, 0, 1, 0, 1, 0], bool))
    assert m == pytest.approx(-2.0)
    m, _ = stability_margin(feet, np.array([1, 0, 0, 1, 0, 0], bool))
    assert m == pytest.approx(-1.0), 'two feet: minus the distance to the support segment'
