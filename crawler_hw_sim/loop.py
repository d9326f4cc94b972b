"""The emulator's loop, apart from ROS: when to step (pacing, lockstep waiting) and what the loop measured.

The shape of ros2_control: the hardware (``HwSimNode`` around the ``Emulator``) offers a few operations through a
``LoopIO`` object, and ``Loop.run`` decides when to call them. No rclpy here; the tests drive it with a fake clock.

Modes (parameter ``mode`` of hw_sim):
  - ``paced`` (default): lockstep capped at the wall clock. Each step waits for the command answering the last
    joint_states sample (bounded by ``lockstep_timeout_s``) and for its slot on a 1 ms wall-clock schedule, by
    sleeping. Sim time never runs ahead of real time and never steps without the answer, so an overloaded machine
    slows the simulation down (``real_time_factor`` < 1 in diagnostics) instead of starving the walking layer.
  - ``realtime``: strict 1 kHz wall-clock schedule; a late answer is applied one step later (``late_commands``).
    Sleeps towards the deadline, then spins only as long as this thread's sleeps overshoot (``SpinMargin``, at most
    ``realtime_busy_wait_s``): for latency work.
  - ``lockstep``: waits for each answer, never for the wall clock (as fast as the graph answers; deterministic).
  - ``fast``: never waits (commands are applied whenever they arrive).
"""
import time
from typing import Callable, Optional

import numpy as np

MODES = ('paced', 'realtime', 'lockstep', 'fast')
WINDOW = 4096               # ring buffer of loop periods / step times / round trips per diagnostics window
RESYNC_LAG_S = 0.05         # paced / realtime: this far behind -> restart the schedule instead of catching up
GRAPH_CHECK_EVERY_N = 100   # steps between two looks at the graph (is a commander there?)
LOG_PERIOD_S = 1.0          # rate limit of repeated warnings (wall time)
RING = 16                   # published samples whose answers are matched (round trip, unanswered)
PACED_SLOW_RTF = 0.9        # paced: below this real-time factor the loop reports itself slowed down
SPIN_WINDOW = 500           # realtime: sleeps whose overshoot sets the final spin of the next window
SPIN_QUANTILE = 99.0        # ... this percentile of their overshoot ...
SPIN_EXTRA_S = 20e-6        # ... plus this much


class Throttle:
    """At most one log line per key and period; counts what it suppressed."""

    def __init__(self, log: Callable[[str], None], period_s: float = LOG_PERIOD_S, clock=time.monotonic):
        self._log, self._period_s, self._clock = log, period_s, clock
        self._last, self._suppressed = {}, {}

    def warn(self, key, text):
        now = self._clock()
        if now - self._last.get(key, -1e9) >= self._period_s:
            n = self._suppressed.pop(key, 0)
            self._log(text + (f' ({n} similar suppressed)' if n else ''))
            self._last[key] = now
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1


def _pct(a, q):
    return float(np.percentile(a, q)) if a.size else 0.0


class LoopStats:
    """Counters over the whole run and figures per diagnostics window (periods, step times, round trips)."""

    COUNTERS = ('overruns', 'resyncs', 'late_commands', 'rejected_faults', 'stale_answers', 'answered_steps',
                'roundtrips_over_1ms', 'roundtrips_over_2ms', 'answered_samples', 'unanswered_samples')

    def __init__(self, dt_s: float, clock=time.perf_counter):
        self.dt_s, self._clock = dt_s, clock
        self.counters = {k: 0 for k in self.COUNTERS}
        self._periods_s = np.zeros(WINDOW)
        self._step_us = np.zeros(WINDOW)     # emulator step: physics + state read + torque command
        self._work_us = np.zeros(WINDOW)     # step + publishing
        self._roundtrip_ms = np.zeros(WINDOW)
        self._n_periods = self._n_steps = self._n_roundtrips = 0
        self._last_publish = None
        self.spin_margin_us = 0.0            # realtime: the final spin before each deadline (SpinMargin)
        self.start_window(0)

    def start_window(self, steps: int):
        self._window_start = (self._clock(), steps)
        self._n_periods = self._n_steps = self._n_roundtrips = 0

    def published(self):
        """A sample went out: one loop period ends."""
        now = self._clock()
        if self._last_publish is not None and self._n_periods < WINDOW:
            self._periods_s[self._n_periods] = now - self._last_publish
            self._n_periods += 1
        self._last_publish = now

    def step_timed(self, step_s: float, work_s: float):
        i = self._n_steps % WINDOW
        self._step_us[i], self._work_us[i] = step_s * 1e6, work_s * 1e6
        self._n_steps += 1

    def roundtrip(self, ms: float):
        if self._n_roundtrips < WINDOW:
            self._roundtrip_ms[self._n_roundtrips] = ms
            self._n_roundtrips += 1
        self.counters['roundtrips_over_1ms'] += ms > 1.0
        self.counters['roundtrips_over_2ms'] += ms > 2.0

    def window(self, steps: int) -> dict:
        """The figures since the last call (and the run's counters); starts the next window.
        ``real_time_factor``: sim seconds per wall second over the window."""
        now = self._clock()
        w0, n0 = self._window_start
        wall = now - w0
        rate = (steps - n0) / wall if wall > 0 else 0.0
        per = self._periods_s[:self._n_periods] * 1e3
        rt = self._roundtrip_ms[:self._n_roundtrips]
        su = self._step_us[:min(self._n_steps, WINDOW)]
        wu = self._work_us[:min(self._n_steps, WINDOW)]
        d = {'rate_hz': rate, 'real_time_factor': rate * self.dt_s,
             'period_p50_ms': _pct(per, 50), 'period_p99_ms': _pct(per, 99),
             'period_max_ms': float(per.max()) if per.size else 0.0,
             'step_us_p50': _pct(su, 50), 'step_us_p99': _pct(su, 99),
             'work_us_p50': _pct(wu, 50), 'work_us_p99': _pct(wu, 99),
             'roundtrip_n': int(rt.size), 'roundtrip_ms_p50': _pct(rt, 50), 'roundtrip_ms_p99': _pct(rt, 99),
             'roundtrip_ms_max': float(rt.max()) if rt.size else 0.0, 'spin_margin_us': self.spin_margin_us,
             **self.counters}
        self.start_window(steps)
        return d


class AnswerTracker:
    """Which published samples the commander answered: the newest (lockstep waits for it) and the last ``RING``
    ones (an answer arriving after the next step still gets its round trip measured; realtime applies it one step
    later). Times in ns of one clock (the rmw's received_timestamp is the system clock)."""

    def __init__(self, dt_s: float, stats: LoopStats):
        self.dt_s, self.stats = dt_s, stats
        self.newest_answered = False
        self._newest_stamp_s = None
        self._step = np.full(RING, -1, dtype=np.int64)
        self._ns = np.zeros(RING, dtype=np.int64)
        self._answered = np.zeros(RING, bool)

    def published(self, stamp_s: float, publish_ns: int, commander_present: bool):
        k = int(round(stamp_s / self.dt_s))
        i = k % RING
        if self._step[i] >= 0 and not self._answered[i] and commander_present:
            self.stats.counters['unanswered_samples'] += 1    # no answer within RING steps
        self._step[i], self._ns[i], self._answered[i] = k, publish_ns, False
        self._newest_stamp_s = stamp_s
        self.newest_answered = False

    def answer(self, answers_stamp_s: float, received_ns: int = 0):
        """An accepted command answering the sample stamped ``answers_stamp_s`` arrived at ``received_ns``
        (0: unknown, no round trip)."""
        if self._newest_stamp_s is None:
            return
        if abs(answers_stamp_s - self._newest_stamp_s) < 0.5 * self.dt_s:
            self.newest_answered = True
        elif self._newest_stamp_s - answers_stamp_s > 2.5 * self.dt_s:
            self.stats.counters['stale_answers'] += 1    # answers a sample older than the previous step
        k = int(round(answers_stamp_s / self.dt_s))
        i = k % RING
        if self._step[i] == k and not self._answered[i]:
            self._answered[i] = True
            self.stats.counters['answered_samples'] += 1
            if received_ns:
                self.stats.roundtrip((received_ns - int(self._ns[i])) * 1e-6)


class SpinMargin:
    """How long before a realtime deadline the loop stops sleeping and spins: the ``SPIN_QUANTILE`` percentile of
    the overshoot of its last ``SPIN_WINDOW`` sleeps plus ``SPIN_EXTRA_S``, never more than ``cap_s``
    (``realtime_busy_wait_s``; also the margin until the first window is measured).

    Why learned: a sleep overshoots by the thread's wake-up latency, which depends on its scheduling. Measured on
    the 2-core machine at load 6: SCHED_FIFO p50 16 us / p99 30 us (no timer slack), normal priority p50 70 us
    and p99 of several ms. A fixed 0.3 ms spin was a third of a core at SCHED_FIFO for nothing; under normal
    priority the cap keeps it as it was."""

    def __init__(self, cap_s: float):
        self.cap_s = max(0.0, float(cap_s))
        self.margin_s = self.cap_s
        self._overshoot = np.zeros(SPIN_WINDOW)
        self._n = 0

    def slept(self, overshoot_s: float) -> bool:
        """A sleep meant to end at t ended at t + ``overshoot_s``; True when the margin was updated."""
        self._overshoot[self._n] = overshoot_s
        self._n += 1
        if self._n < SPIN_WINDOW:
            return False
        self._n = 0
        q = float(np.percentile(self._overshoot, SPIN_QUANTILE))
        self.margin_s = min(self.cap_s, max(0.0, q) + SPIN_EXTRA_S)
        return True


class LoopIO:
    """What the loop needs from the hardware side (the node implements it; the tests fake it)."""

    def step(self):
        """One physics step and its publication (a new sample that waits for its answer)."""
        raise NotImplementedError

    def poll(self) -> int:
        """Take the pending commands; returns how many."""
        raise NotImplementedError

    def service(self):
        """Serve everything else (fault topic, parameter services) without blocking."""
        raise NotImplementedError

    def wait(self, timeout_s: float):
        """Block until a command may have arrived, at most ``timeout_s``."""
        raise NotImplementedError

    def answered(self) -> bool:
        """Has the newest sample been answered?"""
        raise NotImplementedError

    def commander_present(self) -> bool:
        """Is anyone publishing commands (looked at every GRAPH_CHECK_EVERY_N steps)?"""
        raise NotImplementedError

    def check_graph(self, steps: int):
        """Called every GRAPH_CHECK_EVERY_N steps before commander_present (e.g. look for a second emulator)."""


class Loop:
    """Runs a ``LoopIO`` in one of ``MODES`` until ``done()``. ``clock``/``sleep`` are injectable for tests."""

    def __init__(self, mode: str, dt_s: float, stats: LoopStats, lockstep_timeout_s: float = 0.2,
                 busy_wait_s: float = 0.0, service_every_n: int = 10, resync_lag_s: float = RESYNC_LAG_S,
                 clock=time.perf_counter, sleep=time.sleep):
        if mode not in MODES:
            raise ValueError(f'mode {mode!r}: expected one of {list(MODES)}')
        self.mode, self.dt_s, self.stats = mode, dt_s, stats
        self.lockstep_timeout_s, self.busy_wait_s = lockstep_timeout_s, busy_wait_s
        self.spin = SpinMargin(busy_wait_s)
        if mode == 'realtime':
            stats.spin_margin_us = self.spin.margin_s * 1e6
        self.service_every_n, self.resync_lag_s = max(1, int(service_every_n)), resync_lag_s
        self._clock, self._sleep = clock, sleep
        self.steps = 0
        self._commander = False

    @property
    def waits_for_answers(self) -> bool:
        return self.mode in ('paced', 'lockstep')

    @property
    def wall_paced(self) -> bool:
        return self.mode in ('paced', 'realtime')

    def run(self, io: LoopIO, done: Callable[[], bool], steps: Optional[int] = None):
        """Step until ``done()`` (or ``steps`` steps). The first sample must already be published."""
        c = self.stats.counters
        next_t = self._clock()
        n0 = self.steps
        while not done() and (steps is None or self.steps - n0 < steps):
            n = self.steps
            if n % GRAPH_CHECK_EVERY_N == 0:
                io.check_graph(n)
                if done():
                    break
                self._commander = io.commander_present()
            if self.mode == 'realtime':
                next_t = self._realtime_wait(io, n, next_t)
                if self._commander:
                    # a sample whose answer has not arrived by the next step is a late command
                    c['answered_steps' if io.answered() else 'late_commands'] += 1
            else:
                io.poll()
                # waiting modes with nobody to wait for: serve every step (as fast as the fault topic needs)
                if n % self.service_every_n == 0 or (self.waits_for_answers and not self._commander):
                    io.service()
                if self.waits_for_answers and self._commander and not io.answered():
                    self._await_answer(io, done)
                if self.mode == 'paced':
                    next_t = self._sleep_until(next_t + self.dt_s)
            io.step()
            self.steps += 1

    def _await_answer(self, io, done):
        deadline = self._clock() + self.lockstep_timeout_s
        while not done():
            rem = deadline - self._clock()
            if rem <= 0:
                self.stats.counters['late_commands'] += 1
                return
            io.wait(min(rem, 0.01))
            if io.answered() or (io.poll() and io.answered()):
                return

    def _sleep_until(self, next_t: float) -> float:
        """Sleep to ``next_t`` (never busy-wait); far behind: restart the schedule at now (the simulation slows
        down instead of bursting to catch up). Returns the schedule's time of this step. Being behind is no
        overrun here: it is how paced mode slows down, and ``real_time_factor`` says by how much."""
        now = self._clock()
        if now < next_t:
            self._sleep(next_t - now)
            return next_t
        return now if now - next_t > self.resync_lag_s else next_t

    def _realtime_wait(self, io, n, next_t):
        """Slack of the period: other callbacks every few steps, sleep, then spin the last part (``SpinMargin``),
        then take the newest commands."""
        next_t += self.dt_s
        if n % self.service_every_n == 0:
            io.service()
        wake_t = next_t - self.spin.margin_s
        rem = wake_t - self._clock()
        if rem > 0:
            self._sleep(rem)
            if self.spin.slept(self._clock() - wake_t):
                self.stats.spin_margin_us = self.spin.margin_s * 1e6
        while self._clock() < next_t:
            pass
        lag = self._clock() - next_t
        if lag > self.dt_s:
            self.stats.counters['overruns'] += 1
            if lag > self.resync_lag_s:
                self.stats.counters['resyncs'] += 1
                next_t = self._clock()
        io.poll()
        return next_t
