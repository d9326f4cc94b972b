"""Stretch, search and elevator reflexes (thesis sec. 4.4, Fig. 4.11) on the reflex core, step by step."""
import numpy as np
import pytest

from crawler_walking.reflexes import ReflexParams, Reflexes

from crawler_msgs_py.layout import LOST, STANCE, SWING  # noqa: E402
DT = 0.001


def run(rx, n, phase, support=None, collision=None, high=None, progress=None, waiting=None,
        swing_dir=None, walk_dir=(1.0, 0.0), foothold=None):
    z6 = np.zeros(6, bool)
    out = None
    for _ in range(n):
        out = rx.step(DT, np.asarray(phase), z6 if support is None else np.asarray(support),
                      z6 if collision is None else np.asarray(collision), z6 if high is None else np.asarray(high),
                      np.zeros(6) if progress is None else np.asarray(progress, float),
                      z6 if waiting is None else np.asarray(waiting),
                      np.tile([1.0, 0.0], (6, 1)) if swing_dir is None else swing_dir, np.asarray(walk_dir),
                      np.zeros((6, 2)) if foothold is None else foothold)
    return out


def test_stretch_extends_a_stance_leg_without_ground_until_max_and_keeps_it():
    p = ReflexParams(stretch_speed_mps=0.05, stretch_max_m=0.03, stretch_delay_s=0.02)
    rx = Reflexes(p)
    support = np.ones(6, bool)
    support[0] = False
    out = run(rx, 10, np.zeros(6, int), support)
    assert out.offset[0, 2] == 0.0, 'the stretch reflex waits stretch_delay_s (touch-down bounce)'
    out = run(rx, 700, np.zeros(6, int), support)
    assert out.offset[0, 2] == pytest.approx(-0.03), f'extension should stop at stretch_max_m: {out.offset[0]}'
    assert out.stretch_active[0] and not out.stretch_active[1:].any()
    assert np.all(out.offset[1:] == 0.0), 'supported legs are not stretched'
    # ground found: the extension is kept for the rest of the stance
    out = run(rx, 200, np.zeros(6, int), np.ones(6, bool))
    assert out.offset[0, 2] == pytest.approx(-0.03) and not out.stretch_active[0]
    # overloaded (high torque threshold): the extension is reduced
    high = np.zeros(6, bool)
    high[0] = True
    out = run(rx, 100, np.zeros(6, int), np.ones(6, bool), high=high)
    assert -0.03 < out.offset[0, 2] < -0.025, f'high load must reduce the extension: {out.offset[0, 2]}'
    # next swing: taken back quickly
    phase = np.zeros(6, int)
    phase[0] = SWING
    out = run(rx, 150, phase, support, progress=np.full(6, 0.3))
    assert out.offset[0, 2] == pytest.approx(0.0, abs=1e-9), 'the extension is reduced to zero in the next swing'
    assert rx.activations['stretch'] == 1


def test_stretch_disabled_does_nothing():
    rx = Reflexes(ReflexParams(stretch_enabled=False))
    out = run(rx, 500, np.zeros(6, int), np.zeros(6, bool))
    assert np.all(out.offset == 0.0) and rx.activations['stretch'] == 0


def test_elevator_retracts_raises_pauses_and_is_limited():
    p = ReflexParams(elevator_raise_m=0.015, elevator_retract_m=0.01, elevator_time_s=0.1,
                     elevator_max_height_m=0.03, elevator_refractory_s=0.02, body_raise_step_m=0.01,
                     body_raise_max_m=0.01)
    rx = Reflexes(p)
    phase = np.full(6, SWING)
    phase[1:] = STANCE
    col = np.zeros(6, bool)
    col[0] = True
    prog = np.full(6, 0.2)
    out = run(rx, 1, phase, progress=prog, collision=col)
    assert out.pause[0] and out.elevator_active[0], 'a collision early in the swing pauses it (elevator)'
    out = run(rx, 99, phase, progress=prog)
    assert out.offset[0, 2] == pytest.approx(0.015, abs=1e-3), f'raised by elevator_raise_m: {out.offset[0]}'
    assert out.offset[0, 0] == pytest.approx(-0.01, abs=1e-3), 'retracted against the swing direction (+x)'
    out = run(rx, 30, phase, progress=prog)
    assert not out.pause[0], 'the swing resumes after the retract-and-raise'
    run(rx, 1, phase, progress=prog, collision=col)
    run(rx, 130, phase, progress=prog)
    assert rx.activations['elevator'] == 2 and rx.elev_height[0] == pytest.approx(0.03)
    # max step height reached: the next collision asks the higher level to raise the body
    out = run(rx, 1, phase, progress=prog, collision=col)
    assert rx.activations['elevator'] == 2 and out.body_raise_m == pytest.approx(0.01)
    # a contact late in the swing is a touch-down, not a collision
    rx2 = Reflexes(p)
    out = run(rx2, 5, phase, progress=np.full(6, 0.9), collision=col)
    assert rx2.activations['elevator'] == 0 and not out.pause.any()


def test_search_steps_forward_then_sideways_then_stops_and_needs_higher_level():
    p = ReflexParams(stretch_speed_mps=0.2, stretch_max_m=0.02, search_step_m=0.02, search_lift_m=0.01,
                     search_speed_mps=0.2)
    rx = Reflexes(p)
    phase = np.full(6, STANCE)
    phase[0] = SWING
    waiting = np.zeros(6, bool)
    waiting[0] = True
    foothold = np.zeros((6, 2))
    foothold[0] = (-0.05, 0.0)
    goals = []
    for _ in range(3000):
        out = run(rx, 1, phase, waiting=waiting, progress=np.where(phase == SWING, 1.0, 0.0),
                  walk_dir=(1.0, 0.0), foothold=foothold)
        xy = tuple(np.round(out.offset[0, :2], 3))
        if out.search_active[0] and (not goals or goals[-1] != xy) and np.hypot(*xy) >= 0.0199:
            goals.append(xy)
        if out.central_stop:
            break
    assert rx.activations['search'] == 1
    targets = [g for g in goals if g in ((0.02, 0.0), (0.0, 0.02), (-0.0, 0.02), (0.0, -0.02), (-0.0, -0.02))]
    firsts = []
    for g in targets:
        if not firsts or firsts[-1] != g:
            firsts.append(g)
    assert [tuple(abs(v) for v in g) for g in firsts][:3] == [(0.02, 0.0), (0.0, 0.02), (0.0, 0.02)], \
        f'search steps must go forward, then to both sides: {firsts}'
    assert out.central_stop and out.needs_higher_level, 'a failed search stops the robot and reports'
    out = run(rx, 500, phase, waiting=waiting, progress=np.where(phase == SWING, 1.0, 0.0), foothold=foothold)
    assert out.offset[0, :2] == pytest.approx((-0.05, 0.0), abs=1e-6), 'the foot returns to its last foothold'
    rx.clear_higher_level()
    assert not rx._failed.any()


def test_lost_leg_gets_no_reflex_offsets():
    rx = Reflexes()
    phase = np.full(6, LOST)
    out = run(rx, 300, phase)
    assert np.all(out.offset == 0.0) and rx.activations == {'stretch': 0, 'search': 0, 'elevator': 0}


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match='unknown'):
        ReflexParams.from_dict({'stretch_speed': 1})
    with pytest.raises(ValueError, match='stretch_max_m'):
        ReflexParams.from_dict({'stretch_max_m': -0.1})
