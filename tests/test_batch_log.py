"""The batch runner's log reads the walking layer's state from its arrays (no result objects built per step);
the flags it logs must stay those of the walking layer's own results."""
import numpy as np

from crawler_bringup.closed_loop import reflex_row
from crawler_msgs_py.layout import STANCE, SWING
from crawler_walking.reflexes import ReflexParams, Reflexes

DT = 0.001


def test_logged_reflex_flags_equal_the_reflex_output_while_stretch_search_and_elevator_act():
    """Leg 0 swings without finding ground (search, then the failed search), leg 1 stands without support
    (stretch), leg 2 collides early in its swing (elevator): every step the logged row equals ReflexOutput."""
    rx = Reflexes(ReflexParams(stretch_speed_mps=0.2, stretch_max_m=0.02, search_step_m=0.02, search_lift_m=0.01,
                               search_speed_mps=0.2))
    phase = np.full(6, STANCE)
    phase[[0, 2]] = SWING
    support = np.ones(6, bool)
    support[[0, 1, 2]] = False
    waiting = np.zeros(6, bool)
    waiting[0] = True
    progress = np.where(phase == SWING, 1.0, 0.0)
    progress[2] = 0.3
    collision = np.zeros(6, bool)
    foothold = np.zeros((6, 2))
    foothold[0] = (-0.05, 0.0)
    seen = np.zeros(3, bool)
    row = np.zeros((6, 3))
    for k in range(3000):
        collision[2] = k % 400 == 10
        out = rx.step(DT, phase, support, collision, np.zeros(6, bool), progress, waiting, np.tile([1.0, 0.0], (6, 1)),
                      np.array([1.0, 0.0]), foothold)
        reflex_row(rx, row)
        expected = np.column_stack([out.stretch_active | (rx.ext > 1e-4), out.search_active, out.elevator_active])
        assert np.array_equal(row, expected), f'step {k}: logged reflex flags {row.tolist()} != ReflexOutput ' \
                                              f'{expected.astype(int).tolist()}'
        seen |= row.any(axis=0).astype(bool)
    assert seen.all(), f'stretch / search / elevator must each act in this test, else it proves nothing: {seen}'


def test_logged_phase_equals_the_coordination_output_while_walking():
    """The log takes the leg phases from the coordinator's state (``coord.phase``); they must be the phases of the
    step's CoordinatorOutput (``wc.out.phase``) through swings and touch-downs."""
    from crawler_bringup.scenario_file import load_scenario, scenario_walking_params
    from crawler_hw_sim.emulator import Emulator
    from crawler_walking.controller import WalkingController
    with Emulator() as emu:
        sample = emu.reset()
        wc = WalkingController(params=scenario_walking_params(load_scenario('flat_forward')))   # as the runner
        wc.reset(sample)
        wc.set_safety_value(True)
        wc.set_command(0.04, 0.0, 0.0)
        swung = np.zeros(6, bool)
        for k in range(1500):
            cmd = wc.step(sample)
            logged = np.asarray(wc.coord.phase, float)
            assert np.array_equal(logged, wc.out.phase), f'step {k}: coord.phase {logged} != out.phase {wc.out.phase}'
            swung |= logged == SWING
            sample = emu.step(cmd)
    assert swung.sum() >= 3, f'the legs must swing in this test, else it proves nothing (swung: {swung})'
