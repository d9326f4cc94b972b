"""The walking layer (compiled kernels) reproduces the recorded outputs of the original implementation.

``tests/data/walking_reference.npz`` was recorded with the implementation before the speed-up: the joint
samples of a 3 s closed-loop emulator run (flat ground; forward, sideways, turning; an operator leg loss of
L2 and its recovery; safety value 0 and back to 1), stored as float32, then replayed open-loop through the
ORIGINAL WalkingController with the same command timeline; its joint commands (every 5th step, float64), the
phase of every step and the event list are the reference. The test replays the same float32 samples through
the current controller: joint command positions must agree to 1e-9 rad, phases and events exactly.

Re-record (only with the original code on the path, e.g. a frozen copy of crawler_walking/):
    PYTHONPATH=/tmp/orig_pkg .venv/bin/python tests/test_walking_equivalence.py --record
"""
import sys
from pathlib import Path

import numpy as np
import pytest

FIXTURE = Path(__file__).resolve().parent / 'data' / 'walking_reference.npz'
N_STEPS = 3500
DECIMATE = 5
def reference_controller():
    """The walking controller the reference was recorded with (the defaults of params/walking.yaml)."""
    from crawler_walking.controller import WalkingController
    return WalkingController()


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
    # long enough that every leg swings (the elevator at 1.07 s holds the gait for a while)
    cmd(2700, 3400, (0.04, 0.02, 0.0))
    # the last 100 ms without a new command and a stop: the legs finish their swings
    tl.append((3400, 'cmd', (0.0, 0.0, 0.0)))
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
    tl = timeline()
    by_step = {}
    for e in tl:
        by_step.setdefault(e[0], []).append(e)
    wc = reference_controller()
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
    import crawler_walking
    print('recording with', crawler_walking.__file__)
    tl = timeline()
    by_step = {}
    for e in tl:
        by_step.setdefault(e[0], []).append(e)
    emu = Emulator(terrain={'type': 'flat'})
    wc = reference_controller()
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
    # 1e-8: the original scaled the out-of-envelope command of steps 2000-2700 by a bisection (to ~3e-8 relative),
    # the envelope now by the exact ray/edge crossing (1.7e-9 rad difference in the joint commands)
    assert err.max() <= 1e-8, (f'joint commands differ from the reference by {err.max():.3g} rad '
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
    """The gait kernel gives robot 0 of a batch of two exactly what it gives a batch of one, state by state,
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


def test_kinematics_kernel_keeps_the_model_semantics_at_the_edges():
    """The one IK / foot-force kernel behind RobotModel: non-finite targets give NaN angles flagged unreachable,
    targets behind the protraction axis and out of reach are clamped and flagged, singular legs give NaN forces."""
    from crawler_description import default_model
    m = default_model()
    nom = m.nominal_foot_positions()
    bad = nom.copy()
    bad[1] = (np.nan, 0.0, 0.0)
    bad[4] = (np.inf, 0.0, 0.0)
    res = m.ik(bad)
    assert np.isnan(res.q[[1, 4]]).all() and not res.reachable[[1, 4]].any(), 'non-finite targets: NaN, unreachable'
    assert res.reachable[[0, 2, 3, 5]].all() and np.isfinite(res.q[[0, 2, 3, 5]]).all(), 'other legs unaffected'
    far = nom.copy()
    far[0, 2] -= 0.5
    res = m.ik(far)
    assert not res.reachable[0] and np.all((res.q[0] >= m.q_min - 1e-12) & (res.q[0] <= m.q_max + 1e-12)), \
        'an unreachable target is clamped into the joint ranges'
    f = m.foot_forces(np.zeros((6, 3)), np.full((6, 3), 0.1))
    assert np.isnan(f).all(), 'a fully extended leg is singular: NaN force rows'


class _ReferenceFailureDetector:
    """The numpy implementation of FailureDetector.update before its scalar fast path, verbatim."""

    def __init__(self, model, p):
        self.model, self.p = model, p
        self._last_pos = self._last_eff = self._last_cmd_pos = None
        self._stale_t, self._stale_cmd = np.zeros(6), np.zeros(6)
        self.score, self.max_score = np.zeros(6), np.zeros(6)
        self.failed = np.zeros(6, bool)
        self.reason = [''] * 6
        self._n, self._acc_dt = 0, 0.0

    def update(self, dt, sample, cmd, skip):
        from crawler_msgs_py.layout import LEGS
        pos, vel, eff = (np.asarray(a, float) for a in (sample.position, sample.velocity, sample.effort))
        new = []
        nonfinite = ~(np.all(np.isfinite(pos), 1) & np.all(np.isfinite(vel), 1) & np.all(np.isfinite(eff), 1))
        if self._last_pos is not None:
            same = ((pos == self._last_pos) & (eff == self._last_eff)).all(1)
            moved = np.zeros(6)
            if cmd is not None and self._last_cmd_pos is not None:
                moved = np.abs(np.asarray(cmd.position) - self._last_cmd_pos).sum(axis=1)
            self._stale_t = np.where(same, self._stale_t + dt, 0.0)
            self._stale_cmd = np.where(same, self._stale_cmd + moved, 0.0)
        self._last_pos, self._last_eff = pos.copy(), eff.copy()
        self._last_cmd_pos = None if cmd is None else np.array(cmd.position, float)
        stale = (self._stale_t >= self.p.stale_time_s) & (self._stale_cmd > self.p.stale_min_command_rad)
        for i in np.flatnonzero((nonfinite | stale) & ~skip & ~self.failed):
            self.failed[i] = True
            self.reason[i] = 'sensor dropout (NaN/inf)' if nonfinite[i] else 'sensor dropout (stale values)'
            new.append(LEGS[i])
        self._n += 1
        self._acc_dt += dt
        if cmd is not None and self._n % max(1, int(self.p.check_every_n)) == 0:
            dt, self._acc_dt = self._acc_dt, 0.0
            with np.errstate(invalid='ignore'):
                err = np.asarray(cmd.position) - pos
                tau_hat = (np.asarray(cmd.stiffness) * err + np.asarray(cmd.damping) * (np.asarray(cmd.velocity)
                           - vel) + np.asarray(cmd.torque_ff))
                lim = self.model.max_joint_torque
                tau_hat = np.clip(tau_hat, -lim, lim)
                bad = (np.abs(eff - tau_hat) > self.p.torque_residual_nm) | (np.abs(err) > self.p.tracking_error_rad)
            bad_leg = np.any(bad, axis=1) & ~nonfinite & ~skip
            self.score = np.where(bad_leg, self.score + dt, np.maximum(0.0, self.score - self.p.recovery_rate * dt))
            self.score[skip] = 0.0
            self.max_score = np.maximum(self.max_score, self.score)
            for i in np.flatnonzero((self.score > self.p.persist_time_s) & ~self.failed & ~skip):
                self.failed[i] = True
                j = int(np.argmax(np.abs(err[i])))
                self.reason[i] = (f'persistent tracking error / torque inconsistent with command '
                                  f'(joint {j + 1}: error {np.degrees(err[i, j]):.1f} deg)')
                new.append(LEGS[i])
        return tuple(new)


def test_failure_detector_fast_path_equals_the_numpy_reference():
    """FailureDetector.update (list rows, scalar persistence test) decides exactly like the numpy version:
    limp and locked joints, frozen (bit-identical) readings, NaN/inf rows, non-finite commands, skipped legs."""
    from crawler_description import default_model
    from crawler_msgs_py.layout import JointCommand, JointSample
    from crawler_walking.failure_detection import FailureDetectionParams, FailureDetector
    m = default_model()
    rng = np.random.default_rng(11)
    for run in range(6):
        # settle_time_s=0: the reference predates the timing rule (gaps/late samples); this stream is continuous
        p = FailureDetectionParams(persist_time_s=0.05 + 0.05 * run, check_every_n=1 + run % 3, settle_time_s=0.0)
        fast, ref = FailureDetector(m, p), _ReferenceFailureDetector(m, p)
        cmd = None
        q = m.nominal_joint_angles() if hasattr(m, 'nominal_joint_angles') else np.zeros((6, 3))
        q = np.broadcast_to(np.asarray(q, float), (6, 3)).copy()
        frozen = None
        for k in range(900):
            qd = q + rng.normal(0.0, 0.01, (6, 3))
            pos = q + rng.normal(0.0, 0.003, (6, 3))
            vel = rng.normal(0.0, 0.05, (6, 3))
            eff = rng.normal(0.0, 0.2, (6, 3))
            limp = (run + k // 150) % 6
            eff[limp] = 0.0                                   # a limp leg: no torque although asked
            if k % 300 > 200:
                pos[(limp + 1) % 6] += 0.6                   # a locked leg: large tracking error
            if k % 97 == 5:
                pos[k % 6, k % 3] = (np.nan, np.inf, -np.inf)[k % 3]
            if k % 200 < 80:                                  # a frozen sensor on one leg
                if frozen is None:
                    frozen = (pos[2].copy(), eff[2].copy())
                pos[2], eff[2] = frozen
            else:
                frozen = None
            if k % 211 == 7:
                pos[3] = -0.0 * pos[3]                       # signed zeros: equal as floats
            s = JointSample(0.001 * k, pos, vel, eff)
            skip = np.arange(6) == (k // 300) % 6 if run % 2 else np.zeros(6, bool)
            a = fast.update(0.001, s, cmd, skip=skip)
            b = ref.update(0.001, s, cmd, skip)
            assert a == b, f'run {run} step {k}: newly failed {a} vs reference {b}'
            assert np.array_equal(fast.score, ref.score), f'run {run} step {k}: score {fast.score} vs {ref.score}'
            assert np.array_equal(fast.max_score, ref.max_score), f'run {run} step {k}: max_score differs'
            assert np.array_equal(fast.failed, ref.failed) and fast.reason == ref.reason, \
                f'run {run} step {k}: failed/reason {fast.reason} vs {ref.reason}'
            stiff = np.full((6, 3), 2.0)
            qcmd = qd.copy()
            if k % 123 == 9:
                qcmd[1, 1] = np.nan                           # a non-finite command value
            cmd = JointCommand(position=qcmd, velocity=np.zeros((6, 3)), stiffness=stiff,
                               damping=np.full((6, 3), 0.05), torque_ff=np.zeros((6, 3)))
        assert fast.failed.any(), f'run {run}: the scenario should make the detector declare legs failed'


def test_one_call_foot_force_equals_the_two_step_kernel():
    """FastLegs.foot_force_at (the walking layer's contact detection) gives bit for bit what
    foot_and_planar + foot_force give (the odometry kernel's path), singular legs included."""
    from crawler_description import default_model
    from crawler_description.fast import FastLegs
    m = default_model()
    fast = FastLegs(m)
    rng = np.random.default_rng(5)
    for n in range(3000):
        i = n % 6
        t1, t2, t3 = rng.uniform(m.q_min, m.q_max).tolist() if n % 100 else (0.0, 0.0, 0.0)
        tx, ty, tz = rng.normal(0.0, 0.5, 3).tolist()
        _, c1, s1, _, _, cB, sB, cC, sC, X, Z = fast.foot_and_planar(i, t1, t2, t3)
        two = fast.foot_force(i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)
        one = fast.foot_force_at(i, t1, t2, t3, tx, ty, tz)
        assert one == two, f'leg {i} at q {(t1, t2, t3)}: {one} vs {two}'
