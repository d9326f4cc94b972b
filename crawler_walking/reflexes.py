"""Leg reflexes of the walking layer (thesis sec. 4.4, Fig. 4.11): stretch, search and elevator.

Each reflex works on top of the coordinated foot targets as an offset in base_link; the gait coordinator keeps
the timing (it is told to pause a swing while the elevator reflex retracts and raises a leg).

* Stretch: a leg without ground support at the end of its swing (safe mode: waiting at the swing end; risky
  mode: already in stance) or one that loses support in stance extends along -z of the body at
  ``stretch_speed_mps`` until support is detected or ``stretch_max_m`` is reached. The extension is kept for the
  rest of the stance, reduced while the leg is overloaded (``high_load``), and taken back quickly with the next
  swing (``stretch_release_speed_mps``).
* Search (needs the safe mode, i.e. a leg waiting at its swing end): when stretching found nothing, short steps
  of ``search_step_m`` in the walking direction, then to both orthogonal sides, each lowered again with the
  stretch; if all fail, a central stop is requested, the foot returns to its last foothold and the leg reports
  that it needs the higher level (``needs_higher_level``) until :meth:`clear_higher_level`.
* Elevator: a collision early in the swing (progress < ``elevator_window``) pauses the swing, retracts the foot
  ``elevator_retract_m`` against the swing direction and raises it by ``elevator_raise_m`` (over
  ``elevator_time_s``), then resumes; repeated up to ``elevator_max_height_m`` in total. A collision beyond that
  asks the higher level to raise the body (``body_raise_request_m``), as the thesis does before replanning.

All three have an enable flag. Activation counts (rising edges) are kept for the summaries.
"""
import math
from dataclasses import dataclass, fields
from typing import List, Optional

import numpy as np

from crawler_description.jit import njit

from .columns import Column
from .params_section import from_section

from crawler_msgs_py.layout import LOST, STANCE, SWING

# search sub-states
_S_IDLE, _S_MOVE, _S_LOWER, _S_RETURN, _S_FAILED = 0, 1, 2, 3, 4


@dataclass
class ReflexParams:
    stretch_enabled: bool = True
    search_enabled: bool = True
    elevator_enabled: bool = True
    stretch_speed_mps: float = 0.06          # extension speed along -z (body)
    stretch_max_m: float = 0.05              # preset maximum extension (the leg's reach below nominal)
    stretch_release_speed_mps: float = 0.25  # quick reduction at the next swing
    stretch_reduce_speed_mps: float = 0.02   # reduction while overloaded (high torque threshold)
    stretch_delay_s: float = 0.02            # support must be missing this long (debounces touch-down bounce)
    search_step_m: float = 0.02              # length of one exploratory step
    search_lift_m: float = 0.015             # foot lift between search steps
    search_speed_mps: float = 0.08           # speed of the exploratory moves
    elevator_window: float = 0.6             # swing progress below which a contact is a collision
    elevator_raise_m: float = 0.015          # raise per activation
    elevator_retract_m: float = 0.01         # retraction against the swing direction per activation
    elevator_time_s: float = 0.12            # duration of one retract-and-raise
    elevator_max_height_m: float = 0.045     # total raise limit (max step height above the nominal swing)
    elevator_refractory_s: float = 0.05      # ignore collisions this long after a raise completed
    body_raise_step_m: float = 0.01          # higher-level response when the elevator reflex is exhausted
    body_raise_max_m: float = 0.02

    @classmethod
    def from_dict(cls, d: Optional[dict]) -> 'ReflexParams':
        p = from_section(cls, d, 'reflexes')
        for f in fields(cls):
            v = getattr(p, f.name)
            if f.type is float and (not np.isfinite(v) or v < 0):
                raise ValueError(f'reflexes.{f.name} = {v!r}: must be finite and >= 0')
        if not 0.0 < p.elevator_window <= 1.0:
            raise ValueError('reflexes.elevator_window: expected 0 < value <= 1')
        return p


@dataclass
class ReflexOutput:
    offset: np.ndarray              # (6, 3) foot target offsets in base_link
    pause: np.ndarray               # (6,) bool: hold the swing progress (elevator)
    stretch_active: np.ndarray      # (6,) bool
    search_active: np.ndarray
    elevator_active: np.ndarray
    central_stop: bool              # a search failed: stop all legs
    needs_higher_level: bool
    body_raise_m: float             # requested extra body height (higher-level elevator response)


# float state columns (per leg)
(EXT, NO_SUPPORT_T, ELEV_HEIGHT, ELEV_RETRACT, ELEV_Z, ELEV_T, ELEV_REFRACTORY, ELEV_DIR_X, ELEV_DIR_Y,
 ELEV_PROGRESS0, SEARCH_X, SEARCH_Y, SEARCH_GOAL_X, SEARCH_GOAL_Y, SEARCH_LIFT, SEARCH_RETURN_X,
 SEARCH_RETURN_Y) = range(17)
FLOAT_COLUMNS = 17
# int state columns (per leg)
STRETCH_ACTIVE, STRETCH_PREV, ELEVATOR_ACTIVE, SEARCH_STATE, SEARCH_IDX, SEARCH_FAILED, PREV_PHASE = range(7)
INT_COLUMNS = 7
# event codes of reflex_step (names in EVENT_NAMES)
EVENT_NAMES = ('stretch', 'search', 'elevator', 'body_raise', 'search_failed')
_EV_STRETCH, _EV_SEARCH, _EV_ELEVATOR, _EV_BODY_RAISE, _EV_SEARCH_FAILED = range(5)
_PARAM_NAMES = ('stretch_enabled', 'search_enabled', 'elevator_enabled', 'stretch_speed_mps', 'stretch_max_m',
                'stretch_release_speed_mps', 'stretch_reduce_speed_mps', 'stretch_delay_s', 'search_step_m',
                'search_lift_m', 'search_speed_mps', 'elevator_window', 'elevator_raise_m', 'elevator_retract_m',
                'elevator_time_s', 'elevator_max_height_m', 'elevator_refractory_s', 'body_raise_step_m',
                'body_raise_max_m')
(P_STRETCH_ON, P_SEARCH_ON, P_ELEVATOR_ON, P_STRETCH_SPEED, P_STRETCH_MAX, P_STRETCH_RELEASE, P_STRETCH_REDUCE,
 P_STRETCH_DELAY, P_SEARCH_STEP, P_SEARCH_LIFT, P_SEARCH_SPEED, P_ELEV_WINDOW, P_ELEV_RAISE, P_ELEV_RETRACT,
 P_ELEV_TIME, P_ELEV_MAX_HEIGHT, P_ELEV_REFRACTORY, P_BODY_RAISE_STEP, P_BODY_RAISE_MAX) = range(19)


@njit
def _event(events, n_events, kind, leg):
    events[n_events, 0], events[n_events, 1] = kind, leg
    return n_events + 1


@njit
def _start_search_step(x, k, i, walk_dir, prm):
    """Next exploratory step: along the walking direction, then to both orthogonal sides."""
    dx, dy = walk_dir[0], walk_dir[1]
    n = math.hypot(dx, dy)
    if n > 1e-9:
        dx, dy = dx / n, dy / n
    else:
        dx, dy = 1.0, 0.0
    which = k[i, SEARCH_IDX]
    gx, gy = (dx, dy) if which == 0 else ((-dy, dx) if which == 1 else (dy, -dx))
    x[i, SEARCH_GOAL_X], x[i, SEARCH_GOAL_Y] = gx * prm[P_SEARCH_STEP], gy * prm[P_SEARCH_STEP]
    k[i, SEARCH_STATE] = _S_MOVE


@njit
def _approach(x, i, gx, gy, dt, prm):
    """Move the search offset towards (gx, gy) at the search speed; True once there (within 1e-6 m)."""
    ddx, ddy = gx - x[i, SEARCH_X], gy - x[i, SEARCH_Y]
    n = math.hypot(ddx, ddy)
    step = prm[P_SEARCH_SPEED] * dt
    if n <= step:
        x[i, SEARCH_X], x[i, SEARCH_Y] = gx, gy
    else:
        x[i, SEARCH_X] += ddx * (step / n)
        x[i, SEARCH_Y] += ddy * (step / n)
    return (abs(x[i, SEARCH_X] - gx) <= 1e-6 + 1e-5 * abs(gx)) and (abs(x[i, SEARCH_Y] - gy) <= 1e-6 + 1e-5 * abs(gy))


@njit
def _reset_leg(x, k, i):
    for c in (EXT, ELEV_Z, ELEV_HEIGHT, ELEV_RETRACT, ELEV_T, SEARCH_X, SEARCH_Y, SEARCH_LIFT):
        x[i, c] = 0.0
    k[i, SEARCH_STATE] = _S_IDLE
    k[i, STRETCH_ACTIVE] = k[i, STRETCH_PREV] = k[i, ELEVATOR_ACTIVE] = k[i, SEARCH_FAILED] = 0
    k[i, PREV_PHASE] = LOST


@njit
def elevator_step(x, k, i, dt, prm, phase, collision, progress, waiting, swing_dir, pause, body_raise, events,
                  n_events):
    """Elevator reflex (early swing): a collision pauses the swing, retracts and raises the foot; repeated up to
    the height limit, then the higher level is asked to raise the body."""
    k[i, ELEVATOR_ACTIVE] = 0
    x[i, ELEV_REFRACTORY] = max(0.0, x[i, ELEV_REFRACTORY] - dt)
    if phase == SWING and not waiting:
        if x[i, ELEV_T] > 0.0:
            x[i, ELEV_T] = max(0.0, x[i, ELEV_T] - dt)
            rate = dt / max(prm[P_ELEV_TIME], 1e-6)
            x[i, ELEV_Z] = min(x[i, ELEV_HEIGHT], x[i, ELEV_Z] + prm[P_ELEV_RAISE] * rate)
            x[i, ELEV_RETRACT] = min(x[i, ELEV_RETRACT] + prm[P_ELEV_RETRACT] * rate, prm[P_ELEV_RETRACT])
            pause[i] = x[i, ELEV_T] > 0.0
            k[i, ELEVATOR_ACTIVE] = 1
            if x[i, ELEV_T] == 0.0:
                x[i, ELEV_REFRACTORY] = prm[P_ELEV_REFRACTORY]
        elif (prm[P_ELEVATOR_ON] != 0.0 and collision and progress < prm[P_ELEV_WINDOW]
              and x[i, ELEV_REFRACTORY] == 0.0):
            if x[i, ELEV_HEIGHT] + prm[P_ELEV_RAISE] <= prm[P_ELEV_MAX_HEIGHT] + 1e-9:
                x[i, ELEV_HEIGHT] += prm[P_ELEV_RAISE]
                x[i, ELEV_T] = prm[P_ELEV_TIME]
                x[i, ELEV_PROGRESS0] = progress
                n = math.hypot(swing_dir[i, 0], swing_dir[i, 1])
                if n > 1e-9:
                    x[i, ELEV_DIR_X], x[i, ELEV_DIR_Y] = swing_dir[i, 0] / n, swing_dir[i, 1] / n
                x[i, ELEV_RETRACT] = 0.0
                pause[i] = True
                k[i, ELEVATOR_ACTIVE] = 1
                n_events = _event(events, n_events, _EV_ELEVATOR, i)
            elif body_raise[0] + prm[P_BODY_RAISE_STEP] <= prm[P_BODY_RAISE_MAX] + 1e-9:
                # Elevator exhausted: the higher-level response raises the body (all stance legs).
                body_raise[0] += prm[P_BODY_RAISE_STEP]
                x[i, ELEV_REFRACTORY] = prm[P_ELEV_TIME]
                n_events = _event(events, n_events, _EV_BODY_RAISE, i)
        if not pause[i] and x[i, ELEV_T] == 0.0 and progress > x[i, ELEV_PROGRESS0]:
            # The raise is kept over the obstacle and blended out towards the swing end; the
            # retraction is taken back over the next part of the swing.
            s0 = max(x[i, ELEV_PROGRESS0], 0.5)
            fade = 1.0 if progress <= s0 else max(0.0, (1.0 - progress) / max(1.0 - s0, 1e-6))
            x[i, ELEV_Z] = min(x[i, ELEV_Z], x[i, ELEV_HEIGHT] * fade)
            x[i, ELEV_RETRACT] = max(0.0, x[i, ELEV_RETRACT] - prm[P_ELEV_RETRACT] * dt / 0.15)
    elif phase == STANCE:
        x[i, ELEV_Z] = max(0.0, x[i, ELEV_Z] - prm[P_STRETCH_RELEASE] * dt)
        x[i, ELEV_RETRACT] = 0.0
        x[i, ELEV_HEIGHT] = 0.0
    return n_events


@njit
def stretch_step(x, k, i, dt, prm, phase, support, high_load, waiting, events, n_events):
    """Stretch reflex: a leg without support at its swing end or in stance extends along -z until it finds
    ground or reaches its maximum; kept for the stance, reduced while overloaded, released with the swing."""
    wants = False
    if prm[P_STRETCH_ON] != 0.0 and not support and (phase == STANCE or (phase == SWING and waiting)):
        if k[i, SEARCH_STATE] == _S_IDLE or k[i, SEARCH_STATE] == _S_LOWER:
            x[i, NO_SUPPORT_T] += dt
            wants = x[i, NO_SUPPORT_T] >= prm[P_STRETCH_DELAY]
    else:
        x[i, NO_SUPPORT_T] = 0.0
    if wants and x[i, EXT] < prm[P_STRETCH_MAX]:
        x[i, EXT] = min(prm[P_STRETCH_MAX], x[i, EXT] + prm[P_STRETCH_SPEED] * dt)
    elif phase == SWING and not waiting:
        x[i, EXT] = max(0.0, x[i, EXT] - prm[P_STRETCH_RELEASE] * dt)
    elif phase == STANCE and high_load:
        x[i, EXT] = max(0.0, x[i, EXT] - prm[P_STRETCH_REDUCE] * dt)
    k[i, STRETCH_ACTIVE] = 1 if wants else 0
    if wants and k[i, STRETCH_PREV] == 0:
        n_events = _event(events, n_events, _EV_STRETCH, i)
    k[i, STRETCH_PREV] = 1 if wants else 0
    return n_events


@njit
def search_step(x, k, i, dt, prm, phase, support, waiting, walk_dir, foothold_offset, search_active, events,
                n_events):
    """Search reflex (safe mode only, a leg waiting at its swing end with the stretch exhausted): exploratory
    steps ahead and to both sides, each lowered again; when all fail the foot returns to its last foothold and
    the leg needs the higher level."""
    st = k[i, SEARCH_STATE]
    if phase == SWING and waiting and prm[P_SEARCH_ON] != 0.0:
        at_max = x[i, EXT] >= prm[P_STRETCH_MAX] - 1e-9
        if st == _S_IDLE and at_max and not support:
            n_events = _event(events, n_events, _EV_SEARCH, i)
            k[i, SEARCH_IDX] = 0
            _start_search_step(x, k, i, walk_dir, prm)
        elif st == _S_MOVE:
            x[i, SEARCH_LIFT] = min(prm[P_SEARCH_LIFT], x[i, SEARCH_LIFT] + prm[P_SEARCH_SPEED] * dt)
            x[i, EXT] = max(0.0, x[i, EXT] - prm[P_STRETCH_RELEASE] * dt)
            if x[i, SEARCH_LIFT] >= prm[P_SEARCH_LIFT] - 1e-9:
                if _approach(x, i, x[i, SEARCH_GOAL_X], x[i, SEARCH_GOAL_Y], dt, prm):
                    k[i, SEARCH_STATE] = _S_LOWER
        elif st == _S_LOWER:
            x[i, SEARCH_LIFT] = max(0.0, x[i, SEARCH_LIFT] - prm[P_SEARCH_SPEED] * dt)
            if support:
                pass        # found: the coordinator enters stance with the offset kept
            elif x[i, SEARCH_LIFT] == 0.0 and at_max:
                k[i, SEARCH_IDX] += 1
                if k[i, SEARCH_IDX] < 3:
                    _start_search_step(x, k, i, walk_dir, prm)
                else:
                    k[i, SEARCH_STATE] = _S_RETURN
                    x[i, SEARCH_RETURN_X], x[i, SEARCH_RETURN_Y] = foothold_offset[i, 0], foothold_offset[i, 1]
                    k[i, SEARCH_FAILED] = 1
                    n_events = _event(events, n_events, _EV_SEARCH_FAILED, i)
        elif st == _S_RETURN:
            x[i, EXT] = max(0.0, x[i, EXT] - prm[P_STRETCH_RELEASE] * dt)
            if _approach(x, i, x[i, SEARCH_RETURN_X], x[i, SEARCH_RETURN_Y], dt, prm):
                k[i, SEARCH_STATE] = _S_FAILED
        st = k[i, SEARCH_STATE]
        search_active[i] = st == _S_MOVE or st == _S_LOWER or st == _S_RETURN
    elif phase == STANCE and (st == _S_MOVE or st == _S_LOWER):
        k[i, SEARCH_STATE] = _S_IDLE   # support found: keep the offset for this stance
    elif phase == SWING and not waiting and st == _S_IDLE:
        decay = max(0.0, 1.0 - dt / 0.1)
        x[i, SEARCH_X] *= decay
        x[i, SEARCH_Y] *= decay
    return n_events


@njit
def reflex_step(x, k, body_raise, prm, dt, phase, support, collision, high_load, progress, waiting, swing_dir,
                walk_dir, foothold_offset, offset, pause, search_active, events):
    """One step of the three reflexes of the six legs; state ``x`` (6, FLOAT_COLUMNS), ``k`` (6, INT_COLUMNS),
    ``body_raise`` (1,). Writes the foot-target offsets (6, 3), paused swings and active searches (6,) and the
    events (code, leg) in their order; returns the number of events."""
    n_events = 0
    for i in range(6):
        pause[i] = False
        search_active[i] = False
        ph = phase[i]
        # a leg in steady, supported stance with no reflex state needs no work (the common case)
        if (ph == STANCE and k[i, PREV_PHASE] == STANCE and support[i] and not high_load[i] and x[i, ELEV_Z] == 0.0
                and x[i, ELEV_REFRACTORY] == 0.0 and k[i, SEARCH_STATE] == _S_IDLE and k[i, STRETCH_PREV] == 0):
            x[i, NO_SUPPORT_T] = 0.0
            k[i, ELEVATOR_ACTIVE] = 0
            x[i, ELEV_RETRACT] = 0.0
            x[i, ELEV_HEIGHT] = 0.0
        elif ph == LOST:
            _reset_leg(x, k, i)
        else:
            if ph == SWING and k[i, PREV_PHASE] != SWING:
                x[i, ELEV_HEIGHT] = x[i, ELEV_RETRACT] = x[i, ELEV_Z] = x[i, ELEV_T] = 0.0
                k[i, SEARCH_STATE] = _S_IDLE
                x[i, SEARCH_X] = x[i, SEARCH_Y] = 0.0
                x[i, SEARCH_LIFT] = 0.0
            n_events = elevator_step(x, k, i, dt, prm, ph, collision[i], progress[i], waiting[i], swing_dir, pause,
                                     body_raise, events, n_events)
            n_events = stretch_step(x, k, i, dt, prm, ph, support[i], high_load[i], waiting[i], events, n_events)
            n_events = search_step(x, k, i, dt, prm, ph, support[i], waiting[i], walk_dir, foothold_offset,
                                   search_active, events, n_events)
            k[i, PREV_PHASE] = ph
        if ph == LOST:
            offset[i, 0] = offset[i, 1] = offset[i, 2] = 0.0
        else:
            r = x[i, ELEV_RETRACT]
            offset[i, 0] = -x[i, ELEV_DIR_X] * r + x[i, SEARCH_X]
            offset[i, 1] = -x[i, ELEV_DIR_Y] * r + x[i, SEARCH_Y]
            offset[i, 2] = -x[i, EXT] + x[i, ELEV_Z] + x[i, SEARCH_LIFT]
    return n_events


class Reflexes:
    """The reflexes of the six legs (``reflex_step``) with their state; the named attributes (``ext``,
    ``elev_z``, ``search_state``, ...) are views of the state arrays."""
    ext = Column('_x', EXT)                       # stretch extension (m, along -z)
    elev_height = Column('_x', ELEV_HEIGHT)       # accumulated raise this swing
    elev_retract = Column('_x', ELEV_RETRACT)
    elev_z = Column('_x', ELEV_Z)                 # current raise offset (ramps to elev_height)
    elev_t = Column('_x', ELEV_T)                 # time left in the current retract-and-raise
    elev_progress0 = Column('_x', ELEV_PROGRESS0)  # swing progress when the last raise began
    search_xy = Column('_x', SEARCH_X, 2)         # current search offset
    search_lift = Column('_x', SEARCH_LIFT)
    search_state = Column('_k', SEARCH_STATE)
    stretch_active = Column('_k', STRETCH_ACTIVE, dtype=bool)
    elevator_active = Column('_k', ELEVATOR_ACTIVE, dtype=bool)
    _failed = Column('_k', SEARCH_FAILED, dtype=bool)

    def __init__(self, params: ReflexParams = None):
        self.p = params or ReflexParams()
        self.activations = {'stretch': 0, 'search': 0, 'elevator': 0}
        self.events: List[tuple] = []      # (name, leg index) since the last drain
        self._events = np.zeros((18, 2), np.int64)
        self.reset()

    def _param_vector(self):
        self._prm = np.array([float(getattr(self.p, n)) for n in _PARAM_NAMES])

    def reset(self):
        self._x = np.zeros((6, FLOAT_COLUMNS))
        self._x[:, ELEV_DIR_X] = 1.0
        self._k = np.zeros((6, INT_COLUMNS), np.int8)
        self._body_raise = np.zeros(1)
        self._param_vector()
        # results of the last step, written in place by the kernel
        self._offset = np.zeros((6, 3))
        self._pause = np.zeros(6, bool)
        self._search_active = np.zeros(6, bool)

    def kernel_arrays(self) -> tuple:
        """(x, k, body_raise, parameters) and (offset, pause, search_active, events): this object's arguments of
        ``reflex_step`` before and after its inputs, for a caller that runs the kernel inside its own (it then
        passes the returned event count to ``record_events``)."""
        return (self._x, self._k, self._body_raise, self._prm), (self._offset, self._pause, self._search_active,
                                                                  self._events)

    @property
    def body_raise_m(self) -> float:
        """Extra body height requested from the higher level (elevator exhausted)."""
        return float(self._body_raise[0])

    @body_raise_m.setter
    def body_raise_m(self, value):
        self._body_raise[0] = value

    def set_enabled(self, stretch: bool, search: bool, elevator: bool):
        """Switch the reflexes on or off (the leg-loss response may disable them, sec. 5.3)."""
        p = self.p
        p.stretch_enabled, p.search_enabled, p.elevator_enabled = bool(stretch), bool(search), bool(elevator)
        self._param_vector()

    @property
    def needs_higher_level(self) -> bool:
        """A search failed (its foot returning or back at the last foothold): the higher level must react."""
        return bool(self._failed.any()) or bool(np.any(self.search_state == _S_FAILED))

    def drain_events(self) -> List[tuple]:
        """(name, leg index) of the activations since the last call."""
        events, self.events = self.events, []
        return events

    def clear_higher_level(self):
        """The higher level has reacted (new command, safety value change): leave the failed-search state."""
        for i in np.flatnonzero((self.search_state == _S_FAILED) | (self.search_state == _S_RETURN)):
            self.search_state[i] = _S_IDLE     # the foot stays at its last foothold until the next swing
        self._failed[:] = False

    def step(self, dt: float, phase, support, collision, high_load, swing_progress, waiting,
             swing_dir_xy, walk_dir_xy, foothold_offset_xy) -> ReflexOutput:
        """One control step. ``swing_dir_xy`` (6, 2) direction of each swing (for the retraction),
        ``walk_dir_xy`` (2,) walking direction of the body (search steps), ``foothold_offset_xy`` (6, 2)
        offset from the swing-end target to the last foothold (the search's return)."""
        n = reflex_step(self._x, self._k, self._body_raise, self._prm, float(dt), _ints(phase), _bools(support),
                        _bools(collision), _bools(high_load), _floats(swing_progress), _bools(waiting),
                        _floats(swing_dir_xy), _floats(walk_dir_xy), _floats(foothold_offset_xy), self._offset,
                        self._pause, self._search_active, self._events)
        self.record_events(n)
        return self.output()

    def record_events(self, n: int):
        """Count and queue the first ``n`` events the kernel wrote (the activations of the last step)."""
        if n:
            for code, leg in self._events[:n].tolist():
                name = EVENT_NAMES[code]
                if name in self.activations:
                    self.activations[name] += 1
                self.events.append((name, leg))

    @property
    def central_stop(self) -> bool:
        """A search failed in the last step: all legs must stop."""
        return bool(self._k[:, SEARCH_FAILED].any())

    def output(self) -> ReflexOutput:
        """The results of the last step (copies)."""
        k = self._k
        failed_any = bool(k[:, SEARCH_FAILED].any())
        return ReflexOutput(offset=self._offset.copy(), pause=self._pause.copy(),
                            stretch_active=k[:, STRETCH_ACTIVE] != 0, search_active=self._search_active.copy(),
                            elevator_active=k[:, ELEVATOR_ACTIVE] != 0, central_stop=failed_any,
                            needs_higher_level=failed_any or bool((k[:, SEARCH_STATE] == _S_FAILED).any()),
                            body_raise_m=float(self._body_raise[0]))


# inputs in the kernel's dtypes (no copy when they already are)
def _ints(a):
    return a if type(a) is np.ndarray and a.dtype == np.int64 else np.asarray(a, np.int64)


def _bools(a):
    return a if type(a) is np.ndarray and a.dtype == np.bool_ else np.asarray(a, bool)


def _floats(a):
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, float)
