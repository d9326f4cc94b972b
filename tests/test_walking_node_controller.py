"""WalkingController (the core of the walking_layer node) on a synthetic robot: perfect joint tracking and
joint torques from chosen ground forces, so command handling, safety value, reflex hand-over, leg loss and
failure detection are checked deterministically and fast (the physics runs are in test_scenarios*)."""
import numpy as np
import pytest

from crawler_description.model import default_model
from crawler_msgs_py.layout import LEGS, JointSample
from crawler_msgs_py.params import deep_update
from crawler_walking.controller import WalkingController, load_walking_params

DT = 0.001


@pytest.fixture(scope='module')
def model():
    return default_model()


def make_wc(overrides=None):
    P = load_walking_params()
    P.setdefault('commands', {})['timeout_s'] = 0.0
    deep_update(P, overrides or {})
    return WalkingController(params=P)


class SyntheticRobot:
    """Feeds back the commanded angles; a foot carries 5 N when it is at or below the ground (the nominal
    stance height) and is not over a hole. NaN legs and frozen legs can be injected."""

    def __init__(self, model, holes=()):
        self.m = model
        self.holes = set(holes)
        self.q = model.nominal_joint_angles()
        self.t = 0.0
        self.nan_legs = set()

    def sample(self, cmd=None):
        if cmd is not None:
            self.q = np.array(cmd.position)
        feet = self.m.fk(self.q)
        f = np.zeros((6, 3))
        ground = feet[:, 2] <= -self.m.nominal_body_height + 1e-4
        for i, leg in enumerate(LEGS):
            if ground[i] and leg not in self.holes:
                f[i, 2] = 5.0
        tau = -np.einsum('lji,lj->li', self.m.jacobians(self.q), f)
        pos, eff = self.q.copy(), tau
        for leg in self.nan_legs:
            i = LEGS.index(leg)
            pos[i] = eff[i] = np.nan
        s = JointSample(self.t, pos, np.zeros((6, 3)), eff)
        self.t += DT
        return s


def walk(wc, robot, seconds, cmd=None, until=None):
    s = robot.sample(cmd)
    for _ in range(int(round(seconds / DT))):
        cmd = wc.step(s)
        s = robot.sample(cmd)
        if until is not None and until(wc):
            return cmd, True
    return cmd, False


def test_each_sample_is_answered_with_its_stamp_and_legs_step(model):
    wc = make_wc()
    robot = SyntheticRobot(model)
    wc.reset(robot.sample())
    assert wc.set_command(0.04, 0.0, 0.0) == pytest.approx((0.04, 0.0, 0.0), abs=1e-9)
    s = robot.sample()
    cmd = wc.step(s)
    assert cmd.answers_stamp_s == s.stamp_s
    cmd.validate()
    swung = np.zeros(6, bool)
    for _ in range(3000):
        s = robot.sample(cmd)
        cmd = wc.step(s)
        swung |= wc.out.phase == 1
    assert swung.all(), f'every leg must have stepped within 3 s at 40 mm/s: {swung}'
    assert wc.overlap_steps == 0, 'neighbouring legs must never swing together (mechanism 0)'
    assert np.allclose(cmd.stiffness, np.tile(model.stiffness_low, (6, 1))), 'six legs: low stiffness'
    gs = wc.gait_state()
    assert gs.globals['cmd_vx'] == pytest.approx(0.04) and gs.globals['safety_value'] == 1.0


def test_non_finite_commands_are_rejected_and_the_last_one_kept(model):
    wc = make_wc()
    wc.reset(SyntheticRobot(model).sample())
    wc.set_command(0.02, 0.0, 0.0)
    assert wc.set_command(float('nan'), 0.0, 0.0) == pytest.approx((0.02, 0.0, 0.0))
    assert wc.set_command(0.0, float('inf'), 0.0) == pytest.approx((0.02, 0.0, 0.0))
    assert wc.counters['rejected_commands'] == 2
    diag = {d[0]: d for d in wc.diagnostics()}
    assert diag['walking_layer/command'][3]['rejected'] == 2
    # hard limits of the commands section clip
    vx, vy, wz = wc.set_command(5.0, 0.0, 0.0)
    assert vx <= wc.command_params.max_vx_mps + 1e-12


def test_outside_the_envelope_scale_reject_or_pass(model):
    wc = make_wc({'commands': {'envelope_mode': 'scale'}})
    if wc.envelope is None:
        pytest.skip(f'no velocity envelope files yet ({wc.envelope_error})')
    wc.reset(SyntheticRobot(model).sample())
    far = (0.09, 0.09, 0.0)
    v = wc.set_command(*far)
    assert wc.envelope.contains(*v) and np.hypot(v[0], v[1]) < np.hypot(*far[:2])
    wr = make_wc({'commands': {'envelope_mode': 'reject'}})
    wr.reset(SyntheticRobot(model).sample())
    wr.set_command(0.01, 0.0, 0.0)
    assert wr.set_command(*far) == pytest.approx((0.01, 0.0, 0.0)), 'reject keeps the previous command'
    wp = make_wc({'commands': {'envelope_mode': 'pass'}})
    wp.reset(SyntheticRobot(model).sample())
    assert wp.set_command(*far) == pytest.approx(far)


def test_command_timeout_stops_in_place(model):
    wc = make_wc({'commands': {'timeout_s': 0.3}})
    robot = SyntheticRobot(model)
    wc.reset(robot.sample())
    wc.set_command(0.04, 0.0, 0.0)
    walk(wc, robot, 0.25)
    assert wc.applied == pytest.approx((0.04, 0.0, 0.0))
    cmd, _ = walk(wc, robot, 0.1)
    assert wc.applied == (0.0, 0.0, 0.0), 'no command for timeout_s -> stop'
    assert any(e['kind'] == 'command_timeout' for e in wc.events)
    # legs finish their swings, then all stand
    walk(wc, robot, 2.0, cmd)
    assert np.all(wc.out.phase == 0), f'after a stop all legs stand: {wc.out.phase}'
    diag = {d[0]: d for d in wc.diagnostics()}
    assert diag['walking_layer/command'][1] == 1 and 'timeout' in diag['walking_layer/command'][2]


def test_safety_value_1_waits_stretches_searches_then_stops_and_reports(model):
    """A hole under L1: in safe mode the leg may not enter stance; stretch, search, central stop, higher level."""
    wc = make_wc()
    robot = SyntheticRobot(model, holes=('L1',))
    wc.reset(robot.sample())
    wc.set_safety_value(True)
    wc.set_command(0.04, 0.0, 0.0)
    i = LEGS.index('L1')
    seen = {'waiting': False, 'stretch': False, 'search': False}

    def cond(w):
        seen['waiting'] |= bool(w.out.waiting_for_support[i])
        seen['stretch'] |= bool(w.reflexes.ext[i] > 0.01)
        seen['search'] |= bool(w.reflex_output.search_active[i])
        return bool(w.reflex_output.needs_higher_level)
    _, done = walk(wc, robot, 15.0, until=cond)
    assert seen['waiting'] and seen['stretch'] and seen['search'], f'reflex sequence incomplete: {seen}'
    assert done, 'the failed search must hand over to the higher level'
    walk(wc, robot, 1.0)
    assert wc.out.central_stop, 'a failed search keeps the robot in a central stop'
    gs = wc.gait_state()
    assert gs.globals['needs_higher_level'] == 1.0 and gs.globals['central_stop'] == 1.0
    assert any(e['kind'] == 'search_failed' for e in wc.events)
    # the higher level reacts: risky mode -> the leg enters stance where it is and the robot walks on
    wc.set_safety_value(False)
    walk(wc, robot, 0.5)
    assert not wc.out.central_stop and not wc.reflex_output.needs_higher_level
    assert any(e['kind'] == 'higher_level_cleared' for e in wc.events)


def test_safety_value_0_enters_stance_without_support_and_stretches(model):
    wc = make_wc()
    robot = SyntheticRobot(model, holes=('L1',))
    wc.reset(robot.sample())
    wc.set_safety_value(False)
    wc.set_command(0.04, 0.0, 0.0)
    i = LEGS.index('L1')
    swung = [False]

    def cond(w):
        swung[0] |= bool(w.out.phase[i] == 1)
        return swung[0] and w.out.phase[i] == 0 and w.reflexes.ext[i] > 0.01
    _, done = walk(wc, robot, 6.0, until=cond)
    assert done, 'risky mode: stance at the end of the nominal swing, then the stretch reflex'
    assert not wc.out.waiting_for_support.any()
    walk(wc, robot, 4.0)
    assert not wc.reflex_output.needs_higher_level
    assert wc.reflexes.activations['search'] == 0, 'no search in risky mode'


def test_leg_loss_rewires_in_the_same_step_and_recovery_restores(model):
    wc = make_wc({'leg_loss': {'stiffness_factor': 2.0}})
    robot = SyntheticRobot(model)
    wc.reset(robot.sample())
    wc.set_command(0.03, 0.0, 0.0)
    cmd, _ = walk(wc, robot, 1.0)
    wc.set_leg_loss(['L2'])
    cmd = wc.step(robot.sample(cmd))
    i = LEGS.index('L2')
    assert wc.out.phase[i] == 2, 'the lost leg is out of the gait in the step that received the message'
    others = [k for k in range(6) if k != i]
    assert np.allclose(cmd.stiffness[others], 2.0 * model.stiffness_low), 'stiffness x factor on leg loss'
    cmd, _ = walk(wc, robot, 1.5, cmd)
    z_rest = -wc.coord_params.height_m + wc.coord_params.rest_lift_m
    assert model.fk(cmd.position)[i, 2] == pytest.approx(z_rest, abs=0.005), \
        'the lost leg is lifted to its rest pose (rest_lift_m above the stance height)'
    assert wc.gait_state().legs['L2']['phase'] == 2.0
    cmd, _ = walk(wc, robot, 5.0, cmd)
    assert wc.overlap_steps == 0
    wc.set_leg_loss([])
    cmd, _ = walk(wc, robot, 3.0, cmd)
    assert wc.out.phase[i] != 2 and wc.lost == ()
    assert np.allclose(cmd.stiffness, np.tile(model.stiffness_low, (6, 1)))
    kinds = [e['kind'] for e in wc.events]
    assert 'leg_lost' in kinds and 'leg_recovered' in kinds


def test_sensor_dropout_is_detected_and_handled_as_leg_loss(model):
    wc = make_wc()
    robot = SyntheticRobot(model)
    wc.reset(robot.sample())
    wc.set_command(0.03, 0.0, 0.0)
    cmd, _ = walk(wc, robot, 0.5)
    robot.nan_legs.add('R3')
    cmd = wc.step(robot.sample(cmd))
    assert wc.detected_lost == ('R3',) and wc.out.phase[LEGS.index('R3')] == 2
    assert 'dropout' in wc.detector.reason[LEGS.index('R3')]
    cmd.validate()     # no NaN leaks into the command
    diag = {d[0]: d for d in wc.diagnostics()}
    assert diag['walking_layer/leg_loss'][1] == 2 and diag['walking_layer/leg_loss'][3]['detected'] == 'R3'


def test_clock_jump_backwards_resets_cleanly(model):
    wc = make_wc()
    robot = SyntheticRobot(model)
    wc.reset(robot.sample())
    wc.set_command(0.04, 0.0, 0.0)
    cmd, _ = walk(wc, robot, 1.5)
    robot.t = 0.0
    robot.q = model.nominal_joint_angles()
    cmd = wc.step(robot.sample())
    assert any(e['kind'] == 'clock_jump' for e in wc.events)
    assert wc.t == 0.0 and np.all(wc.out.phase == 0), 'after the reset all legs stand'
    cmd.validate()
