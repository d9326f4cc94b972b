"""The fast walking-layer step reproduces the recorded outputs of the original implementation (issue 7).

``tests/data/walking_reference.npz`` was recorded with the implementation before the speed-up: the joint
samples of a 3 s closed-loop emulator run (flat ground; forward, sideways, turning; an operator leg loss of
L2 and its recovery; safety value 0 and back to 1), stored as float32, then replayed open-loop through the
ORIGINAL WalkingController with the same command timeline; its joint commands (every 5th step, float64), the
phase of every step and the event list are the reference. The test replays the same float32 samples through
the current controller: positions must agree to 1e-9 rad, phases and events exactly.

Re-record (only with the original code on the path, e.g. a frozen copy of crawler_walking/):
    PYTHONPATH=/tmp/orig_pkg .venv/bin/python tests/test_walking_equivalence.py --record
"""
import sys
from pathlib import Path

import numpy as np
import pytest

FIXTURE = Path(__file__).resolve().parent / 'data' / 'walking_reference.npz'
N_STEPS = 3000
DECIMATE = 5


def timeline():
    """[(step, action, args)] applied before the step with that index."""
    tl = []
    def cmd(k0, k1, v):
        # re-sent every 100 ms like a teleop would (the command timeout stays at its default)
        for k in range(k0, k1, 100):
            tl.append((k, 'cmd', v))
    cmd(0, 600, (0.05, 0.0, 0.0))
    cmd(600, 1000, (0.0, 0.04, 0.0))
    cmd(1000, 1400, (0.0, 0.0, 0.26))
    tl.append((1400, 'loss', ('L2',)))
    cmd(1400, 2000, (0.03, 0.0, 0.0))
    tl.append((2000, 'loss', ()))
    tl.append((2300, 'safety', False))
    cmd(2000, 2700, (0.04, 0.0, 0.1))
    tl.append((2700, 'safety', True))
    cmd(2700, 2900, (0.04, 0.02, 0.0))
    # the last 100 ms without a new command and a stop: the legs finish their swings
    tl.append((2900, 'cmd', (0.0, 0.0, 0.0)))
    tl.sort(key=lambda e: e[0])
    return tl


def _apply(wc, actions):
    for _, kind, arg in actions:
        if kind == 'cmd':
            wc.set_command(*arg)
        elif kind == 'loss':
            wc.set_leg_loss(arg)
        else:
            wc.set_safety_value(arg)


def _event_key(ev):
    return f"{ev['t']:.6f} {ev['kind']} {ev.get('leg', '')}"


def replay(samples_arr, stamps):
    """Run the current WalkingController over the stored samples; -> (positions (N,6,3), phases, events)."""
    from crawler_msgs_py.layout import JointSample
    from crawler_walking.controller import WalkingController
    tl = timeline()
    by_step = {}
    for e in tl:
        by_step.setdefault(e[0], []).append(e)
    wc = WalkingController()
    pos = np.empty((len(stamps), 6, 3))
    phases = np.empty((len(stamps), 6), np.int8)
    events = []
    for k in range(len(stamps)):
        a = samples_arr[k].astype(float)
        s = JointSample(stamp_s=float(stamps[k]), position=a[0], velocity=a[1], effort=a[2])
        if k == 0:
            wc.reset(s)
        _apply(wc, by_step.get(k, ()))
        cmd = wc.step(s)
        pos[k] = cmd.position
        phases[k] = wc.out.phase
        events += [_event_key(e) for e in wc.drain_events()]
    return pos, phases, events


def record():
    """Closed-loop emulator run -> float32 samples -> open-loop replay -> reference (see module doc)."""
    from crawler_hw_sim.emulator import Emulator
    from crawler_walking.controller import WalkingController
    import crawler_walking
    print('recording with', crawler_walking.__file__)
    tl = timeline()
    by_step = {}
    for e in tl:
        by_step.setdefault(e[0], []).append(e)
    emu = Emulator(terrain={'type': 'flat'})
    wc = WalkingController()
    s = emu.reset()
    wc.reset(s)
    arr = np.empty((N_STEPS, 3, 6, 3), np.float32)
    stamps = np.empty(N_STEPS)
    for k in range(N_STEPS):
        _apply(wc, by_step.get(k, ()))
        cmd = wc.step(s)
        s = emu.step(cmd)
        arr[k] = np.stack([s.position, s.velocity, s.effort]).astype(np.float32)
        stamps[k] = s.stamp_s
    emu.close()
    pos, phases, events = replay(arr, stamps)
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(FIXTURE, samples=arr, stamps=stamps, positions=pos[::DECIMATE], phases=phases,
                        events=np.array(events), decimate=DECIMATE)
    print(f'{FIXTURE}: {FIXTURE.stat().st_size / 1024:.0f} kB, {len(events)} events, '
          f'phases seen {sorted(set(phases.ravel().tolist()))}')


def test_walking_controller_reproduces_the_recorded_reference():
    if not FIXTURE.exists():
        pytest.fail(f'missing fixture {FIXTURE} (see the module docstring to record it)')
    ref = np.load(FIXTURE)
    pos, phases, events = replay(ref['samples'], ref['stamps'])
    d = int(ref['decimate'])
    ref_ev = list(ref['events'])
    assert events == ref_ev, (f'event list differs from the reference: first difference at '
                              f'{next((i for i, (a, b) in enumerate(zip(events, ref_ev)) if a != b), min(len(events), len(ref_ev)))}'
                              f' ({len(events)} vs {len(ref_ev)} events)')
    bad = np.flatnonzero((phases != ref['phases']).any(axis=1))
    assert bad.size == 0, f'leg phases differ from the reference from step {bad[:1]} on ({bad.size} steps)'
    err = np.abs(pos[::d] - ref['positions'])
    k = int(np.argmax(err.max(axis=(1, 2))))
    assert err.max() <= 1e-9, (f'joint commands differ from the reference by {err.max():.3g} rad '
                               f'(at step {k * d})')


def test_reference_covers_the_scenario():
    """The fixture exercises what it claims: swings in every leg, a lost leg, its recovery, both safety values."""
    ref = np.load(FIXTURE)
    ph = ref['phases']
    assert (ph == 1).any(axis=0).all(), 'every leg should swing in the reference run'
    assert (ph == 2).any(), 'the reference run should contain a lost leg'
    kinds = ' '.join(ref['events'])
    for kind in ('leg_lost', 'leg_recovered', 'safety_value'):
        assert kind in kinds, f'the reference run should contain a {kind} event'


if __name__ == '__main__':
    if '--record' in sys.argv:
        record()
    else:
        sys.exit(pytest.main([__file__, '-q']))


def test_single_robot_gait_step_equals_the_batch_step():
    """GaitBatch.step for n = 1 (scalar pass) equals the vectorised step used for n > 1, state by state,
    through commands, contact loss, support waits, paused swings, external stops, leg loss and recovery."""
    from crawler_description import default_model
    from crawler_walking.coordination import CoordinationParams, GaitBatch
    m = default_model()
    p = CoordinationParams()
    centres = m.nominal_foot_positions(p.height_m, p.reach_m)
    one, two = GaitBatch(centres, p, n=1), GaitBatch(centres, p, n=2)
    rng = np.random.default_rng(7)
    cmds = [(0.05, 0.0, 0.0), (0.0, 0.04, 0.0), (0.0, 0.0, 0.3), (-0.03, 0.02, -0.2), (0.08, 0.0, 0.1)]
    names = ('phase', 'f', 'z', 's', 'r_pep', 'contrib', 'held', 'waiting', 'central_stop', 'internal_stop',
             'swing_started', 'touchdown', 'stance_vel', 't_td', 'height', 'offset', 'recovering')
    for k in range(4000):
        if k % 400 == 0:
            c = cmds[(k // 400) % len(cmds)]
            one.set_command(c)
            two.set_command(c)
        if k == 1500:
            for b in (one, two):
                b.set_lost(('L2',))
                b.offset_target[:] = (0.01, -0.02)
        if k == 2600:
            for b in (one, two):
                b.set_lost(())
                b.height_target[:] = p.height_m + 0.01
        contact = rng.random(6) > 0.1
        req = np.full(6, k % 1000 < 700)
        ext = np.array([k % 700 > 650])
        paused = rng.random(6) > 0.95
        one.step(0.001, contact[None], req[None], ext, paused[None])
        two.step(0.001, np.tile(contact, (2, 1)), np.tile(req, (2, 1)), np.tile(ext, 2), np.tile(paused, (2, 1)))
        for n in names:
            a, b = np.asarray(getattr(one, n))[0], np.asarray(getattr(two, n))[0]
            assert np.allclose(a, b, rtol=0, atol=1e-12), f'step {k}: GaitBatch.{n} differs (n=1 {a} vs batch {b})'
    assert one.any_recovering == two.any_recovering


def test_scalar_leg_kinematics_equal_the_robot_model():
    """The walking layer's scalar IK / foot forces equal RobotModel.ik / foot_forces: in reach, clamped onto
    the reachable shell, saturated, behind the protraction axis, and singular legs (the model's own rows)."""
    from crawler_description import default_model
    from crawler_walking.kinematics import LegKinematics
    m = default_model()
    k = LegKinematics(m)
    rng = np.random.default_rng(3)
    nom = m.nominal_foot_positions()
    for n in range(1500):
        p = nom + rng.normal(0.0, (0.004, 0.02, 0.06)[n % 3], (6, 3))
        ref = m.ik(p)
        q, reach = k.ik(p)
        assert np.allclose(q, ref.q, rtol=0, atol=1e-12), f'IK differs for targets {p.tolist()}'
        assert np.array_equal(reach, ref.reachable), f'reachable differs for targets {p.tolist()}'
        rows = k.ik_rows_where(p, np.arange(6) % 2 == n % 2)
        for i, qi, ri in rows:
            assert np.allclose(qi, ref.q[i], rtol=0, atol=1e-12) and ri == ref.reachable[i]
        qq = rng.uniform(m.q_min, m.q_max, (6, 3))
        if n % 50 == 0:
            qq[n % 6] = 0.0                     # fully extended: singular
        tau = rng.normal(0.0, 0.5, (6, 3))
        a, b = m.foot_forces(qq, tau), k.foot_forces(qq, tau)
        assert np.array_equal(np.isnan(a), np.isnan(b)), 'singular legs must give the rows of the model'
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9, equal_nan=True), f'foot forces differ for q {qq.tolist()}'
    q, reach = k.ik(np.full((6, 3), np.nan))
    ref = m.ik(np.full((6, 3), np.nan))
    assert np.array_equal(reach, ref.reachable), 'non-finite targets keep the model semantics'
