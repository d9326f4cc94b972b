"""Emulator core (no ROS): standing, commands, hold, coupling, torque sign, terrains, faults, parameters."""
import numpy as np
import pytest

from crawler_description import default_model
from crawler_hw_sim import config
from crawler_hw_sim.emulator import Emulator, make_command, parse_command
from crawler_hw_sim.faults import FaultError, parse_fault_command
from crawler_msgs_py.layout import COMMAND_LENGTH, MessageError

MODEL = default_model()


@pytest.fixture
def emu():
    e = Emulator()
    e.reset()
    yield e
    e.close()


def nominal_cmd(**kw):
    return make_command(MODEL, MODEL.nominal_joint_angles(), **kw)


def run(e, n, cmd=None):
    s = None
    for _ in range(n):
        s = e.step(cmd)
    return s


def assert_standing(e, label):
    gt = e.ground_truth()
    z = gt['position'][2]
    assert 0.060 <= z <= 0.110, f'{label}: hip height {z * 1000:.1f} mm outside 60-110 mm'
    tilt = np.rad2deg(np.abs(gt['rpy'][:2])).max()
    assert tilt < 5.0, f'{label}: body tilted {tilt:.1f} deg (tipping)'
    assert e.foot_contacts().all(), f'{label}: not all six feet on the ground: {e.foot_contacts()}'


def test_reset_gives_finite_18_joint_sample_at_time_zero(emu):
    s = emu.reset()
    for name in ('position', 'velocity', 'effort'):
        a = getattr(s, name)
        assert a.shape == (6, 3), f'{name} shape {a.shape}, expected (6, 3) = 18 joints'
        assert np.isfinite(a).all(), f'{name} has non-finite values: {a}'
    assert s.stamp_s == 0.0 and emu.time_s == 0.0, 'time must restart at 0 after the settle phase'
    assert emu.dt_s == pytest.approx(0.001)
    assert emu.command_state() == 'waiting'
    s1 = emu.step()
    assert s1.stamp_s == pytest.approx(0.001), f'one step must advance 1 ms, got {s1.stamp_s}'


@pytest.mark.parametrize('with_command', [False, True], ids=['no_command', 'nominal_command'])
def test_stands_5_s_without_tipping(emu, with_command):
    cmd = nominal_cmd() if with_command else None
    z = []
    for _ in range(10):
        run(emu, 500, cmd)
        z.append(emu.ground_truth()['position'][2])
        assert_standing(emu, f'after {emu.time_s:.1f} s')
    assert emu.time_s == pytest.approx(5.0)
    assert np.ptp(z) < 0.005, f'body height drifts while standing: {np.round(np.array(z) * 1000, 1)} mm'
    assert emu.command_state() == ('ok' if with_command else 'waiting')


def test_coupling_distal_follows_medial(emu):
    # Load the coupling: the body bobs on five stance legs (one lifted) through the whole joint motion; with
    # too little drive inertia or solver effort the gear slipped by up to 0.5 rad here.
    emu.inject_fault('lift', 'L1')
    amp = np.array([0.15, 0.1, 0.2])
    for i in range(1200):
        q = MODEL.nominal_joint_angles() + amp * np.sin(2 * np.pi * i * emu.dt_s)
        emu.step(make_command(MODEL, q))
    assert emu.stats['max_coupling_error_rad'] < 1e-3, \
        f'distal - medial angle reached {emu.stats["max_coupling_error_rad"]:.2e} rad, expected < 1e-3 (1:1)'
    assert np.abs(emu.coupling_error()).max() < 1e-3


def test_summed_foot_forces_from_measured_torques_carry_the_weight(emu):
    s = run(emu, 500, nominal_cmd())
    f = MODEL.foot_forces(s.position, s.effort)
    total = f.sum(axis=0)
    mg = MODEL.total_mass * 9.81
    # The torques carry the body and part of the legs (leg links weigh on their own joints).
    assert total[2] > 0, f'summed foot force {total} must point up (sign of joint_states.effort)'
    assert 0.8 * mg < total[2] < 1.05 * mg, f'summed f_z {total[2]:.1f} N, weight {mg:.1f} N'
    assert np.hypot(total[0], total[1]) < 0.05 * mg, f'horizontal force {total[:2]} standing still'
    assert (f[:, 2] > 0).all(), f'every foot must carry load: {f[:, 2]}'


def test_invalid_commands_are_rejected_counted_and_last_valid_kept(emu):
    good = nominal_cmd()
    run(emu, 50, good)
    bad_payloads = {
        'short': np.zeros(10),
        'nan': np.where(np.arange(COMMAND_LENGTH) == 3, np.nan, good.to_array()),
        'negative_gain': good.to_array() * np.where(np.arange(COMMAND_LENGTH) == 2, -1.0, 1.0),
        'huge_stiffness': np.where(np.arange(COMMAND_LENGTH) == 7, 1e4, good.to_array()),
        'strings': ['a'] * COMMAND_LENGTH,
    }
    for i, (label, bad) in enumerate(bad_payloads.items()):
        s = emu.step(bad)
        assert emu.stats['rejected_commands'] == i + 1, f'{label}: not counted: {emu.stats}'
        assert emu.last_rejection, f'{label}: no rejection reason recorded'
        assert np.isfinite(s.position).all(), f'{label}: emulator produced non-finite state'
    with pytest.raises(MessageError, match='values, expected 91'):
        parse_command(np.zeros(3))
    # The last valid command stays in force: 'ok', not 'hold' or 'waiting'.
    run(emu, 20)
    assert emu.command_state() == 'ok'
    assert_standing(emu, 'after rejected commands')


def test_stale_stream_triggers_hold_then_resumes(emu):
    timeout = emu.params['command_timeout_s']
    run(emu, 100, nominal_cmd())
    assert emu.command_state() == 'ok'
    n_stale = int(round(timeout / emu.dt_s))
    run(emu, n_stale)
    assert emu.command_state() == 'ok', f'hold must not start before the {timeout} s timeout'
    run(emu, 5)
    assert emu.command_state() == 'hold', 'stale command stream did not trigger the hold'
    assert emu.stats['hold_events'] == 1
    run(emu, 500)
    assert emu.stats['hold_events'] == 1, 'a continued hold must count as one event'
    assert_standing(emu, 'during hold')
    emu.step(nominal_cmd())
    assert emu.command_state() == 'ok', 'valid commands must end the hold'
    assert emu.stats['resumes'] == 1


def test_hold_keeps_posture_stiff(emu):
    # Command a crouched posture, let the stream go stale: the hold keeps that posture, not the nominal one.
    q = MODEL.nominal_joint_angles() + np.array([0.0, 0.1, 0.0])
    run(emu, 500, make_command(MODEL, q))
    q_before = emu.true_joint_state()[0]
    run(emu, 500)
    assert emu.command_state() == 'hold'
    drift = np.abs(emu.true_joint_state()[0] - q_before).max()
    assert drift < np.deg2rad(2.0), f'hold posture drifted {np.rad2deg(drift):.2f} deg'


def test_torque_saturated_and_desired_angles_saturated(emu):
    q = np.tile(MODEL.q_max + 0.5, (6, 1))          # beyond the joint ranges
    cmd = make_command(MODEL, np.clip(q, -3, 3), stiffness=150.0, damping=0.1)
    run(emu, 5, cmd)
    tau = emu.true_joint_state()[2]
    lim = np.tile(MODEL.max_joint_torque, (6, 1))
    assert (np.abs(tau) <= lim + 1e-9).all(), f'|tau| exceeds the joint torque limits: {tau}'
    run(emu, 300, cmd)
    q_now = emu.true_joint_state()[0]
    assert (q_now <= MODEL.q_max + np.deg2rad(3)).all(), 'joints driven beyond their ranges'


@pytest.mark.parametrize('terrain', [
    {'type': 'flat'},
    {'type': 'step', 'height_m': -0.08, 'distance_m': 0.25},
    {'type': 'step', 'height_m': 0.05, 'distance_m': 0.3},
    {'type': 'slope', 'angle_deg': 15, 'distance_m': 0.2},
    {'type': 'slope', 'angle_deg': -10, 'distance_m': 0.3},
    {'type': 'gravel', 'amplitude_m': 0.01, 'seed': 3},
], ids=lambda t: '_'.join(str(v) for v in t.values()))
def test_each_terrain_loads_and_robot_stands(terrain):
    with Emulator(terrain=terrain) as e:
        e.reset()
        run(e, 300)
        gt = e.ground_truth()
        ground = e.terrain.height_at(0.0, 0.0)
        z = gt['position'][2] - ground
        assert 0.06 <= z <= 0.11, f'{terrain}: hip {z * 1000:.1f} mm above the ground'
        assert e.foot_contacts().sum() >= 5, f'{terrain}: feet on ground {e.foot_contacts()}'


def test_step_geometry_is_where_requested():
    import pybullet as p
    for h in (0.05, -0.08):
        with Emulator(terrain={'type': 'step', 'height_m': h, 'distance_m': 0.25}) as e:
            e.reset()
            for x, expect in ((0.20, 0.0), (0.30, h)):
                hit = p.rayTest((x, 0.5, 1.0), (x, 0.5, -1.0), physicsClientId=e._cid)[0]
                z = hit[3][2]
                assert z == pytest.approx(expect, abs=1e-4), f'step {h}: ground at x={x} is {z}, expected {expect}'


def test_slope_geometry():
    import pybullet as p
    with Emulator(terrain={'type': 'slope', 'angle_deg': 20, 'distance_m': 0.2}) as e:
        e.reset()
        hit = p.rayTest((0.7, 0.5, 2.0), (0.7, 0.5, -1.0), physicsClientId=e._cid)[0]
        assert hit[3][2] == pytest.approx(np.tan(np.deg2rad(20)) * 0.5, abs=2e-3)


def test_gravel_is_rough_and_seeded():
    import pybullet as p

    def heights(seed):
        with Emulator(terrain={'type': 'gravel', 'amplitude_m': 0.01, 'seed': seed}) as e:
            e.reset()
            xs = np.linspace(0.5, 1.0, 40)
            return np.array([p.rayTest((x, 0.6, 1), (x, 0.6, -1), physicsClientId=e._cid)[0][3][2] for x in xs])
    a, b, c = heights(1), heights(1), heights(2)
    assert np.ptp(a) > 0.005 and np.abs(a).max() <= 0.0101, f'gravel heights range {np.ptp(a)}'
    assert np.allclose(a, b), 'same seed must give the same gravel'
    assert not np.allclose(a, c), 'different seeds must give different gravel'
    with Emulator(terrain={'type': 'gravel', 'amplitude_m': 0.01, 'seed': 5}) as e:
        e.reset()
        for x, y in ((0.3, 0.1), (0.5, -0.4), (-0.7, 0.2), (0.02, 0.6)):   # heightfield vertices
            z = p.rayTest((x, y, 1), (x, y, -1), physicsClientId=e._cid)[0][3][2]
            assert e.terrain.height_at(x, y) == pytest.approx(z, abs=1e-5), f'height_at({x}, {y}) != ray {z}'


def test_unknown_params_and_terrain_keys_raise():
    with pytest.raises(ValueError, match='torque_noise_std'):
        Emulator(params={'torque_noise_std': 0.1})
    with pytest.raises(ValueError, match='heigth_m'):
        Emulator(terrain={'type': 'step', 'heigth_m': 0.1})
    with pytest.raises(ValueError, match='terrain.type'):
        Emulator(terrain={'type': 'lava'})
    with pytest.raises(ValueError, match='command_timeout_s'):
        Emulator(params={'command_timeout_s': -1.0})


def test_yaml_defaults_equal_code_defaults():
    from crawler_description.paths import flatten, load_ros_params, param_file
    f = flatten(load_ros_params(param_file('hw_sim.yaml'), 'hw_sim'))
    missing = set(config.DEFAULTS) - set(f)
    assert not missing, f'params/hw_sim.yaml lacks {sorted(missing)}'
    unknown = set(f) - set(config.DEFAULTS) - {'use_sim_time'}
    assert not unknown, f'params/hw_sim.yaml has unknown keys {sorted(unknown)}'
    diff = {k: (f[k], v) for k, v in config.DEFAULTS.items() if f[k] != v}
    assert not diff, f'hw_sim.yaml and crawler_hw_sim.config disagree: {diff}'


def test_sensor_noise_bias_and_offset_effect():
    with Emulator(params={'torque_noise_std_nm': 0.05, 'torque_bias_nm': 0.1,
                          'joint_angle_noise_std_rad': 0.01, 'noise_seed': 4,
                          'drive_stiffness_nm_per_rad': 0.0}) as e:   # rigid: position - link q = noise only
        e.reset()
        effs, pos = [], []
        for _ in range(300):
            s = e.step()
            effs.append(s.effort - e.true_joint_state()[2])
            pos.append(s.position - e.true_joint_state()[0])
        d = np.array(effs)
        assert d.mean() == pytest.approx(0.1, abs=0.01), 'torque bias not applied'
        assert d.std() == pytest.approx(0.05, rel=0.1), 'torque noise std wrong'
        assert np.array(pos).std() == pytest.approx(0.01, rel=0.1), 'angle noise std wrong'
    with Emulator(params={'base_sensor_offset_effect': True}) as e:
        s = e.reset()
        s = e.step()
        ratio = s.effort / e.true_joint_state()[2]
        assert (ratio[:, :2] < 0.9).all() and (ratio[:, :2] > 0.3).all(), \
            f'base sensor offset must under-read j1/j2 by (r - 2.8 cm) / r: ratios {ratio[:, :2]}'
        assert np.allclose(ratio[:, 2], 1.0), 'the distal DOF has no offset'


# --------------------------------------------------------------------------- faults
def test_fault_limp_leg_applies_no_torque(emu):
    emu.inject_fault('limp', 'L1')
    s = run(emu, 500, nominal_cmd())
    assert np.allclose(s.effort[0], 0.0), f'limp leg L1 still applies torque {s.effort[0]}'
    assert not np.allclose(s.effort[1], 0.0)
    q = emu.true_joint_state()[0]
    assert q[0, 1] - MODEL.nominal_joint_angles()[0, 1] < -np.deg2rad(2), \
        'a limp leg under load must give way (th2 pushed up)'
    emu.clear_faults()
    s = run(emu, 10, nominal_cmd())
    assert not np.allclose(s.effort[0], 0.0), 'clear_faults must restore the drive'


def test_fault_lock_holds_angle_against_commands(emu):
    emu.inject_fault('lock', 'R2', joint=2)
    q0 = emu.true_joint_state()[0][4].copy()
    cmd = make_command(MODEL, MODEL.nominal_joint_angles() + np.array([0.2, -0.4, 0.3]))
    run(emu, 400, cmd)
    q1 = emu.true_joint_state()[0][4]
    assert abs(q1[1] - q0[1]) < np.deg2rad(0.5), f'locked R2_j2 moved {np.rad2deg(q1[1] - q0[1]):.2f} deg'
    assert abs(q1[0] - q0[0]) > np.deg2rad(3), 'the unlocked R2_j1 must still follow commands'
    emu.clear_faults('R2')
    run(emu, 400, cmd)
    assert abs(emu.true_joint_state()[0][4][1] - q0[1]) > np.deg2rad(3), 'clear must unlock the joint'


def test_fault_lift_takes_leg_off_the_ground(emu):
    emu.inject_fault('lift', 'L3')
    run(emu, 800, nominal_cmd())
    c = emu.foot_contacts()
    assert not c[2], 'lifted leg L3 still touches the ground'
    assert c[[0, 1, 3, 4, 5]].all(), f'the other legs must keep standing: {c}'
    assert emu.foot_positions_world()[2, 2] > 0.03, 'lifted foot should be well above the ground'
    assert_standing_tilt = np.rad2deg(np.abs(emu.ground_truth()['rpy'][:2])).max()
    assert assert_standing_tilt < 10


def test_fault_sensor_dropout_nan_and_stale(emu):
    run(emu, 10, nominal_cmd())
    emu.inject_fault('sensor_dropout', 'L2', mode='nan')
    s = emu.step()
    assert np.isnan(s.position[1]).all() and np.isnan(s.effort[1]).all(), 'nan dropout must give NaN readings'
    assert np.isfinite(np.delete(s.position, 1, axis=0)).all()
    emu.clear_faults()
    emu.inject_fault('sensor_dropout', 'R1', joint=1, mode='stale')
    frozen = emu.step(make_command(MODEL, MODEL.nominal_joint_angles() + 0.3)).position[3, 0]
    later = run(emu, 200, make_command(MODEL, MODEL.nominal_joint_angles() + 0.3))
    assert later.position[3, 0] == frozen, 'stale dropout must freeze the reading'
    assert abs(emu.true_joint_state()[0][3, 0] - frozen) > 0.05, 'the true joint kept moving'
    assert later.position[3, 1] != s.position[3, 1], 'other joints keep updating'


def test_fault_torque_bias(emu):
    s0 = emu.step()
    emu.inject_fault('torque_bias', 'R1', joint=2, value_nm=0.3)
    s1 = emu.step()
    d = s1.effort - emu.true_joint_state()[2]
    assert d[3, 1] == pytest.approx(0.3), f'bias not applied: {d[3]}'
    assert np.allclose(np.delete(d.ravel(), 10), 0.0), 'bias leaked to other joints'
    assert s0 is not None


def test_fault_bad_requests_raise_clearly(emu):
    with pytest.raises(FaultError, match='unknown leg'):
        emu.inject_fault('limp', 'L4')
    with pytest.raises(FaultError, match='unknown fault kind'):
        emu.inject_fault('explode', 'L1')
    with pytest.raises(FaultError, match='mode'):
        emu.inject_fault('sensor_dropout', 'L1', mode='garbage')
    with pytest.raises(FaultError, match='joint'):
        emu.inject_fault('limp', 'L1', joint=7)


def test_fault_topic_text_parsing_and_apply(emu):
    assert parse_fault_command('limp L1') == {'kind': 'limp', 'leg': 'L1', 'joint': None}
    assert parse_fault_command('dropout L2_j1 stale') == {'kind': 'sensor_dropout', 'leg': 'L2', 'joint': 1,
                                                          'mode': 'stale'}
    assert parse_fault_command('bias R1_j2 0.3')['value_nm'] == 0.3
    assert parse_fault_command('clear') == {'kind': 'clear', 'leg': None, 'joint': None}
    assert parse_fault_command('CLEAR l1')['leg'] == 'L1'
    for bad in ('', 'limp', 'limp X9', 'bias R1_j2', 'bias R1_j2 abc', 'dropout L1 sometimes', 'fly L1',
                'lock L1 now', 'limp L1_j9'):
        with pytest.raises(FaultError):
            parse_fault_command(bad)
    emu.apply_fault_command('lift L3')
    emu.apply_fault_command('lock R2')
    assert emu.faults.lift[6:9].all() and emu.faults.lock[12:15].all()
    assert len(emu.faults.active()) == 6
    emu.apply_fault_command('clear')
    assert emu.faults.active() == []


def test_simulated_feet_match_the_model_kinematics(emu):
    """The URDF in PyBullet and RobotModel.fk agree: the stack's kinematics describe the emulated robot."""
    from scipy.spatial.transform import Rotation
    q = MODEL.nominal_joint_angles() + np.array([0.15, -0.2, 0.3])
    run(emu, 400, make_command(MODEL, q))
    gt = emu.ground_truth()
    R = Rotation.from_quat(gt['quaternion_xyzw']).as_matrix()
    feet_body = (emu.foot_positions_world() - gt['position']) @ R
    q_true = emu.true_joint_state()[0]
    err = np.linalg.norm(feet_body - MODEL.fk(q_true), axis=1).max()
    assert err < 1e-3, f'PyBullet feet differ from RobotModel.fk by {err * 1000:.2f} mm'


def _swing_l1_velocity_flips(e, n_steps=700, damping_scale=1.0):
    """L1 (unloaded, lifted off the ground) tracks a fast swing-like trajectory (~9 rad/s peak on j3) with
    the Appendix A damping x damping_scale; the other five legs stand. Returns (step-to-step sign flips of
    |qd| > 2 rad/s on L1_j1..j3, max |qd| of L1, max coupling error)."""
    q0 = MODEL.nominal_joint_angles()
    w = 2 * np.pi / 0.35
    amp = np.deg2rad([25.0, 15.0, 30.0])
    mid = np.array([q0[0, 0], np.deg2rad(-30.0), np.deg2rad(60.0)])
    ph = np.array([0.0, 0.0, 1.0])
    qd_log = []
    for i in range(n_steps):
        t = i * e.dt_s
        q, v = q0.copy(), np.zeros((6, 3))
        q[0] = mid + amp * np.sin(w * t + ph)
        v[0] = amp * w * np.cos(w * t + ph)
        e.step(make_command(MODEL, q, velocity=v, damping=MODEL.damping * damping_scale))
        qd_log.append(e.true_joint_state()[1][0])
    qd = np.array(qd_log)[150:]          # after the lift-off transient
    big = np.abs(qd) > 2.0
    flips = int(((np.sign(qd[1:]) * np.sign(qd[:-1]) < 0) & big[1:] & big[:-1]).sum())
    return flips, float(np.abs(qd).max()), e.stats['max_coupling_error_rad']


def test_unloaded_swing_leg_with_appendix_a_damping_has_no_velocity_limit_cycle(emu):
    # Regression: with the bare link inertias (no drive armature) the explicit damping term and the gear
    # coupling of an unloaded leg chattered into a +-30..80 rad/s velocity sign flip every 1 ms step with the
    # torque saturated (the walking robot flipped over). The armature keeps the full thesis damping stable.
    flips, qd_max, coupling = _swing_l1_velocity_flips(emu)
    assert flips == 0, f'L1 velocity reversed sign {flips} times step-to-step at > 2 rad/s (limit cycle)'
    assert qd_max < 12.0, f'L1 reached {qd_max:.1f} rad/s tracking a ~9 rad/s swing: velocity chatter'
    assert coupling < 1e-3, f'gear coupling slipped {coupling:.2e} rad in the swing'


def test_swing_limit_cycle_check_detects_the_bare_link_instability():
    # The check above must be able to fail: without the armature the same swing chatters.
    # (rigid drives: the drive elasticity in series lowers the loop gain and hides the chatter)
    e = Emulator(params={'joint_armature_kgm2': 0.0, 'drive_stiffness_nm_per_rad': 0.0})
    try:
        e.reset()
        flips, qd_max, _ = _swing_l1_velocity_flips(e, n_steps=500)
    finally:
        e.close()
    assert flips > 20 and qd_max > 20.0, \
        f'expected the known chatter without armature (flips {flips}, max {qd_max:.1f} rad/s): test lost its teeth'
