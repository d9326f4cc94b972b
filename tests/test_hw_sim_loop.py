"""crawler_hw_sim.loop with a fake clock: what each mode promises (paced never ahead of real time and never
without the answer, slowing down under a slow commander; realtime strict; lockstep unpaced), no busy-wait in paced
mode, loop statistics; and rcl_direct against the installed rclpy (the one place that uses rclpy internals)."""
import pytest

from crawler_hw_sim.loop import MODES, Loop, LoopIO, LoopStats, Throttle

DT = 1e-3


class FakeClock:
    """Wall clock that moves only when slept on, plus a tick per reading (so a busy-wait ends)."""

    def __init__(self, overshoot_s=0.0):
        self.t = 100.0
        self.reads = 0
        self.overshoot_s = overshoot_s     # every sleep ends this much late (the thread's wake-up latency)

    def __call__(self):
        self.reads += 1
        self.t += 1e-7
        return self.t

    def sleep(self, s):
        self.t += max(s, 0.0) + self.overshoot_s


class FakeGraph(LoopIO):
    """A commander answering each sample ``latency_s`` of wall time after it was published."""

    def __init__(self, clock, latency_s):
        self.clock, self.latency_s = clock, latency_s
        self.answer_at = clock.t + latency_s
        self.step_walls = []
        self.answered_at_step = []

    def step(self):
        self.answered_at_step.append(self.answered())
        self.step_walls.append(self.clock.t)
        self.answer_at = self.clock.t + self.latency_s

    def poll(self):
        return int(self.answered())

    def service(self):
        pass

    def wait(self, timeout_s):
        self.clock.t = min(max(self.answer_at, self.clock.t), self.clock.t + timeout_s)

    def answered(self):
        return self.clock.t >= self.answer_at

    def commander_present(self):
        return True


def _run(mode, latency_s, steps=2000, timeout_s=0.2):
    clock = FakeClock()
    stats = LoopStats(DT, clock=clock)
    loop = Loop(mode, DT, stats, lockstep_timeout_s=timeout_s, busy_wait_s=0.0003, clock=clock, sleep=clock.sleep)
    io = FakeGraph(clock, latency_s)
    t0 = clock.t
    loop.run(io, done=lambda: False, steps=steps)
    return loop, io, stats, clock, t0


def test_paced_follows_the_wall_clock_and_never_runs_ahead():
    loop, io, stats, clock, t0 = _run('paced', latency_s=0.0002)
    for k, wall in enumerate(io.step_walls):
        assert wall - t0 >= (k + 1) * DT - 1e-6, f'paced step {k} at {wall - t0:.6f} s: ahead of real time'
    assert all(io.answered_at_step), 'paced stepped without the answer'
    rtf = stats.window(loop.steps)['real_time_factor']
    assert 0.98 < rtf <= 1.0 + 1e-6, f'paced with a fast commander must hold real time, got {rtf:.3f}x'
    assert stats.counters['late_commands'] == 0


def test_paced_slows_down_with_a_slow_commander_instead_of_stepping_without_the_answer():
    loop, io, stats, clock, t0 = _run('paced', latency_s=0.003)
    assert all(io.answered_at_step), 'paced stepped without the answer'
    assert stats.counters['late_commands'] == 0
    rtf = stats.window(loop.steps)['real_time_factor']
    assert 0.3 < rtf < 0.36, f'3 ms answers: about 1/3 real time expected, got {rtf:.3f}x'


def test_paced_does_not_busy_wait():
    loop, io, stats, clock, t0 = _run('paced', latency_s=0.0002)
    per_step = clock.reads / loop.steps
    assert per_step < 12, f'{per_step:.0f} clock readings per step: paced mode must sleep, not spin'


def test_realtime_keeps_1khz_and_counts_late_answers():
    loop, io, stats, clock, t0 = _run('realtime', latency_s=0.003)
    span = io.step_walls[-1] - io.step_walls[0]
    assert abs(span - (loop.steps - 1) * DT) < 2e-3, f'realtime drifted: {span:.4f} s for {loop.steps} steps'
    assert stats.counters['late_commands'] >= loop.steps - 1, stats.counters


def test_realtime_spins_only_as_long_as_its_sleeps_overshoot():
    """realtime: the final spin before each deadline follows the measured sleep overshoot (a SCHED_FIFO thread
    wakes within tens of us), capped at realtime_busy_wait_s, and the 1 kHz schedule holds."""
    for overshoot_s, (lo, hi) in ((10e-6, (25e-6, 40e-6)), (2e-3, (3e-4, 3e-4))):
        clock = FakeClock(overshoot_s)
        stats = LoopStats(DT, clock=clock)
        loop = Loop('realtime', DT, stats, busy_wait_s=0.0003, clock=clock, sleep=clock.sleep)
        io = FakeGraph(clock, 0.0002)
        loop.run(io, done=lambda: False, steps=1000)
        reads0 = clock.reads
        loop.run(io, done=lambda: False, steps=500)
        assert lo <= loop.spin.margin_s <= hi, (
            f'sleeps {overshoot_s * 1e6:.0f} us late: final spin {loop.spin.margin_s * 1e6:.0f} us, expected '
            f'{lo * 1e6:.0f}-{hi * 1e6:.0f} us')
        if overshoot_s < 1e-4:
            span = io.step_walls[-1] - io.step_walls[0]
            assert abs(span - (loop.steps - 1) * DT) < 2e-3, f'realtime drifted: {span:.4f} s'
            reads = (clock.reads - reads0) / 500
            assert reads < 1000, f'{reads:.0f} clock readings per step: still spinning the whole cap'


def test_lockstep_is_not_paced_and_waits_for_answers():
    loop, io, stats, clock, t0 = _run('lockstep', latency_s=0.0002)
    assert all(io.answered_at_step)
    assert io.step_walls[-1] - t0 < 0.5 * loop.steps * DT, 'lockstep must not wait for the wall clock'


def test_answer_timeout_counts_a_late_command_and_steps_on():
    loop, io, stats, clock, t0 = _run('paced', latency_s=1.0, steps=5, timeout_s=0.01)
    assert stats.counters['late_commands'] == 5 and loop.steps == 5


def test_fast_never_waits():
    loop, io, stats, clock, t0 = _run('fast', latency_s=0.003, steps=100)
    assert io.step_walls[-1] - t0 < 1e-3, 'fast mode waited'


def test_unknown_mode_and_mode_list():
    assert MODES[0] == 'paced', 'paced is the default mode (first)'
    with pytest.raises(ValueError, match='mode'):
        Loop('turbo', DT, LoopStats(DT))


def test_throttle_suppresses_and_counts():
    lines, now = [], [0.0]
    th = Throttle(lines.append, period_s=1.0, clock=lambda: now[0])
    th.warn('k', 'a')
    th.warn('k', 'a')
    now[0] = 1.5
    th.warn('k', 'a')
    assert lines == ['a', 'a (1 similar suppressed)'], lines


@pytest.mark.ros
def test_rcl_direct_matches_the_installed_rclpy(ros_context):
    """crawler_hw_sim.rcl_direct uses rclpy internals (why: its docstring). If rclpy changes them, this fails
    and says which name is gone."""
    import time

    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as impl
    from std_msgs.msg import String

    from crawler_hw_sim import rcl_direct
    for name in ('WaitSet',):
        assert hasattr(impl, name), f'rclpy changed: rclpy_implementation.{name} is gone (crawler_hw_sim.rcl_direct)'
    node = rclpy.create_node('rcl_direct_probe', context=ros_context)
    try:
        sub = node.create_subscription(String, 'probe', lambda m: None, 10)
        for attr in ('handle', 'msg_type', 'raw'):
            assert hasattr(sub, attr), f'rclpy changed: Subscription.{attr} is gone (crawler_hw_sim.rcl_direct)'
        assert hasattr(sub.handle, 'take_message'), 'rclpy changed: subscription handle has no take_message'
        pub = node.create_publisher(String, 'probe', 10)
        waiter = rcl_direct.SubscriptionWaiter(ros_context, sub)
        got = []
        t_end = time.monotonic() + 20
        while not got and time.monotonic() < t_end:
            pub.publish(String(data='x'))
            waiter.wait(0.05)
            rcl_direct.take_messages(sub, lambda m, ns: got.append((m.data, ns)), 10)
        assert got and got[0][0] == 'x', 'take_messages got nothing through the waited-on subscription'
        assert got[0][1] > 0, 'no received_timestamp from the rmw (round trips would be unmeasured)'
    finally:
        node.destroy_node()


def test_paced_slowdown_is_no_overrun():
    loop, io, stats, clock, t0 = _run('paced', latency_s=0.003, steps=200)
    assert stats.counters['overruns'] == 0 and stats.counters['resyncs'] == 0, \
        f'paced slowing down is reported by real_time_factor, not as overruns: {stats.counters}'
