"""Failed-leg detection from joint states: the documented rule on synthetic data, and in the loop on the
emulator (a limp leg and a frozen sensor are found; normal walking gives no false alarm)."""
import numpy as np
import pytest

from crawler_description.model import default_model
from crawler_msgs_py.layout import LEGS, JointCommand, JointSample
from crawler_walking.failure_detection import FailureDetectionParams, FailureDetector

DT = 0.001


@pytest.fixture(scope='module')
def model():
    return default_model()


def command(model, q):
    return JointCommand(q.copy(), np.zeros((6, 3)), np.tile(model.stiffness_low, (6, 1)),
                        np.tile(model.damping, (6, 1)), np.zeros((6, 3)))


def consistent_sample(model, t, q_cmd, err=None):
    """A leg that follows the impedance law: torque = K (q_d - q)."""
    q = q_cmd - (0.0 if err is None else err)
    tau = np.tile(model.stiffness_low, (6, 1)) * (q_cmd - q)
    return JointSample(t, q, np.zeros((6, 3)), tau)


def test_consistent_legs_with_short_disturbances_are_never_flagged(model):
    det = FailureDetector(model)
    q0 = model.nominal_joint_angles()
    rng = np.random.default_rng(1)
    cmd = None
    for k in range(5000):
        q_cmd = q0 + 0.2 * np.sin(k * DT * 2.0 + np.arange(6)[:, None])
        err = np.zeros((6, 3))
        if 1000 <= k % 2000 < 1300:       # a 0.3 s collision-like tracking error, every 2 s
            err[2, 1] = 0.6
        s = consistent_sample(model, k * DT, q_cmd + rng.normal(0, 1e-4, (6, 3)), err)
        assert det.update(DT, s, cmd) == ()
        cmd = command(model, s.position + err)
    assert not det.failed.any(), f'false alarm: {det.reason}'


def test_nan_readings_are_a_dropout_at_once(model):
    det = FailureDetector(model)
    q = model.nominal_joint_angles()
    s = consistent_sample(model, 0.0, q)
    s.effort[3, 2] = np.nan
    assert det.update(DT, s, None) == ('R1',)
    assert 'NaN' in det.reason[3]


def test_frozen_readings_of_a_driven_leg_are_a_dropout(model):
    p = FailureDetectionParams(stale_time_s=0.05)
    det = FailureDetector(model, p)
    q0 = model.nominal_joint_angles()
    frozen = None
    found = None
    cmd = None
    k0 = 150        # after the start-up settle window (settle_time_s, 0.1 s: no evidence gathered)
    for k in range(300):
        q_cmd = q0 + 0.1 * np.sin(k * DT * 5.0)
        s = consistent_sample(model, k * DT, q_cmd)
        if k >= k0:
            if frozen is None:
                frozen = (s.position[4].copy(), s.effort[4].copy())
            s.position[4], s.effort[4] = frozen
        new = det.update(DT, s, cmd)
        cmd = command(model, q_cmd)
        if new:
            found = (k, new)
            break
    assert found is not None and found[1] == ('R2',), f'stale leg not detected: {found}'
    assert k0 + 50 <= found[0] <= k0 + 60, f'detected after {found[0] - k0} ms, expected ~stale_time_s'
    # a robot standing perfectly still (no command motion) is not blamed
    det2 = FailureDetector(model, p)
    s = consistent_sample(model, 0.0, q0)
    for k in range(500):
        assert det2.update(DT, JointSample(k * DT, s.position, s.velocity, s.effort), command(model, q0)) == ()


def test_limp_leg_is_detected_after_the_persistence_time(model):
    p = FailureDetectionParams(persist_time_s=0.6)
    det = FailureDetector(model, p)
    q0 = model.nominal_joint_angles()
    cmd = command(model, q0)
    t_found = None
    for k in range(2000):
        s = consistent_sample(model, k * DT, q0)
        if k >= 100:   # L2 limp: it sags 0.3 rad and produces no torque although the law asks for 1.8 Nm
            s.position[1] = q0[1] + np.array([0.0, 0.3, -0.3])
            s.effort[1] = 0.0
        new = det.update(DT, s, cmd)
        if new:
            t_found = k * DT
            assert new == ('L2',)
            break
    assert t_found is not None, 'limp leg not detected'
    assert 0.1 + 0.6 - 0.01 <= t_found <= 0.1 + 0.6 + 0.02, f'detected at {t_found:.3f} s'
    assert 'inconsistent' in det.reason[1]


def walking_on_emulator(vx):
    """An emulator (flat ground) and a WalkingController started on it, walking at ``vx`` with no command
    timeout; returns (emulator, controller, first sample)."""
    from crawler_hw_sim.emulator import Emulator
    from crawler_walking.controller import WalkingController, load_walking_params
    walking_params = load_walking_params()
    walking_params.setdefault('commands', {})['timeout_s'] = 0.0
    emu = Emulator(terrain={'type': 'flat'})
    wc = WalkingController(params=walking_params)
    s = emu.reset()
    wc.reset(s)
    wc.set_command(vx, 0.0, 0.0)
    return emu, wc, s


def test_in_the_loop_limp_leg_on_the_emulator_is_detected_and_walking_goes_on(model):
    emu, wc, s = walking_on_emulator(0.03)
    try:
        t_fault, t_found = 2.0, None
        for k in range(int(5.0 / DT)):
            if abs(s.stamp_s - t_fault) < 0.5 * DT:
                emu.inject_fault('limp', 'L3')
            cmd = wc.step(s)
            s = emu.step(cmd)
            if t_found is None and wc.detected_lost:
                t_found = s.stamp_s
        assert wc.detected_lost == ('L3',), f'expected L3 detected, got {wc.detected_lost} ({wc.detector.reason})'
        assert t_found - t_fault < 2.0, f'detection took {t_found - t_fault:.2f} s'
        assert wc.out.phase[LEGS.index('L3')] == 2
        assert all(e['leg'] == 'L3' for e in wc.events if e['kind'] == 'leg_loss_detected'), 'no false alarm'
    finally:
        emu.close()


# --------------------------------------------------------------------------- timing is not a fault
def _hold_stream(model, det, cycles, gap_samples, hold_samples, walk_samples, limp_leg=None):
    """A stream with the emulator's behaviour under load: the walking layer misses ``gap_samples`` samples,
    the emulator meanwhile holds its posture stiffly (torque K_high (q_hold - q), inconsistent with the walking
    layer's command) for ``hold_samples`` more samples, then follows the commands for ``walk_samples``.
    ``limp_leg``: a leg that gives no torque all the time (a real fault). Returns the legs found."""
    q0 = model.nominal_joint_angles()
    k_high = 10.0 * np.tile(model.stiffness_low, (6, 1))
    found, k, t_prev = [], 0, None
    cmd = None
    for _ in range(cycles):
        k += gap_samples
        for n in range(hold_samples + walk_samples):
            q_cmd = q0 + 0.3 * np.sin(k * DT * 6.0 + np.arange(6)[:, None])
            if n < hold_samples:     # stiff hold at the old posture: large torques, no tracking
                q = q0 + 0.3 * np.sin((k - gap_samples) * DT * 6.0 + np.arange(6)[:, None])
                s = JointSample(k * DT, q - 0.05, np.zeros((6, 3)), k_high * 0.05)
            else:
                s = consistent_sample(model, k * DT, q_cmd)
            if limp_leg is not None:
                s.effort[limp_leg] = 0.0
                s.position[limp_leg] = q_cmd[limp_leg] - 0.3 if cmd is None else cmd.position[limp_leg] - 0.3
            dt = DT if t_prev is None or not 0 < s.stamp_s - t_prev < 0.1 else s.stamp_s - t_prev   # as step()
            t_prev = s.stamp_s
            found += det.update(dt, s, cmd)
            cmd = command(model, q_cmd)
            k += 1
    return found


def test_missing_samples_and_emulator_holds_are_not_leg_failures(model):
    """Before: the old detector counted the stiff hold after each gap as evidence (and a gap of 60 ms as 60 ms
    of it) and declared all six legs failed; now samples after a gap are no evidence for settle_time_s."""
    det = FailureDetector(model)
    found = _hold_stream(model, det, cycles=30, gap_samples=60, hold_samples=60, walk_samples=40)
    assert found == [], f'timing declared healthy legs failed: {found} ({det.reason})'
    assert det.discontinuities == 29, f"expected 29 gaps noticed (the first sample is none), got {det.discontinuities}"


def test_a_real_fault_between_gaps_is_still_found(model):
    """The integrator is frozen, not reset, by a discontinuity: a limp leg seen between gaps is still found."""
    det = FailureDetector(model)
    found = _hold_stream(model, det, cycles=40, gap_samples=60, hold_samples=0, walk_samples=200, limp_leg=1)
    assert found == ['L2'], f'expected the limp L2 found despite the gaps, got {found}'


def test_repeated_samples_and_clock_jumps_are_not_dropouts(model):
    """The same sample delivered again (an emulator hold, a re-sent message) while the commands move is not a
    frozen sensor, neither are forward/backward clock jumps or samples marked late."""
    det = FailureDetector(model)
    q0 = model.nominal_joint_angles()
    cmd, found, t = None, [], 0.0
    s = consistent_sample(model, t, q0)
    for k in range(3000):
        q_cmd = q0 + 0.2 * np.sin(k * DT * 5.0)
        if k % 500 < 200 and k > 200:          # 200 ms of the same sample again and again
            s = JointSample(t, s.position, s.velocity, s.effort)
        else:
            t = t + (2.0 if k % 700 == 0 else (-1.0 if k % 1100 == 0 else DT))
            s = consistent_sample(model, t, q_cmd)
        found += det.update(DT, s, cmd)
        cmd = command(model, q_cmd)
    assert found == [], f'repeats / jumps declared legs failed: {found} ({det.reason})'
    assert det.update(DT, JointSample(t + DT, *(np.full((6, 3), np.nan) for _ in range(3))), cmd) == LEGS, \
        'NaN readings must stay a dropout at once'


def test_late_samples_are_no_evidence(model):
    """Samples the walking layer handles long after their stamp (a backlog: the emulator ran on older commands)
    are marked late by the node (note_sample_lag) and gather no evidence."""
    det = FailureDetector(model)
    q0 = model.nominal_joint_angles()
    cmd, found = None, []
    for k in range(3000):
        q_cmd = q0 + 0.2 * np.sin(k * DT * 5.0)
        late = k % 1000 > 300
        s = consistent_sample(model, k * DT, q_cmd + (0.3 if late else 0.0))   # far off while late
        if late:
            det.note_sample_lag(0.05)
        found += det.update(DT, s, cmd)
        cmd = command(model, q_cmd)
    assert found == [], f'late samples declared legs failed: {found} ({det.reason})'



def test_detection_below_the_minimum_stops_instead_of_walking_on(model):
    """Lose L1, R1 by operator, then a sensor dropout on L2 and R2: before, the walking layer walked on two legs
    (lost == L1, L2, R1, R2, the body on the ground); now it keeps four legs, stops centrally, reports, and the
    operator's "" clears the detected legs (the documented "all functional")."""
    emu, wc, s = walking_on_emulator(0.02)
    try:
        wc.set_leg_loss(('L1', 'R1'))
        z0 = None
        for k in range(int(3.0 / DT)):
            if k == 1500:
                z0 = emu.ground_truth()['position'][2]
                emu.inject_fault('sensor_dropout', 'L2', mode='nan')
                emu.inject_fault('sensor_dropout', 'R2', mode='stale')
            s = emu.step(wc.step(s))
        assert wc.detected_lost == ('L2', 'R2'), f'both dropouts must be detected: {wc.detected_lost}'
        assert wc.lost == ('L1', 'R1'), f'walked on with too few legs: lost {wc.lost}'
        assert wc.below_minimum_legs and wc.out.central_stop, 'fewer than 4 legs left must be a central stop'
        assert np.all(wc.out.phase[[1, 2, 4, 5]] == 0), f'all four legs must stand: phase {wc.out.phase}'
        diag = {d[0]: d for d in wc.diagnostics()}['walking_layer/leg_loss']
        assert diag[1] == 2 and 'central stop' in diag[2], f'diagnostics must report it: {diag}'
        z = emu.ground_truth()['position'][2]
        assert z > z0 - 0.01, f'body sank from {z0:.3f} to {z:.3f} m: not standing'
        # the operator's "" clears the detector's legs too (fault gone)
        emu.clear_faults()
        s = emu.step(wc.step(s))      # the last sample still had the NaN readings
        wc.set_leg_loss(())
        assert wc.detected_lost == () and wc.lost == (), f'"" must clear detected legs too: lost {wc.lost}'
        assert not wc.below_minimum_legs
        for _ in range(200):
            s = emu.step(wc.step(s))
        assert wc.detected_lost == () and 'too_few_legs' not in wc.out.central_stop_sources, \
            f'stop not released: {wc.out.central_stop_sources}'
    finally:
        emu.close()
