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
from dataclasses import dataclass, fields
from typing import List, Optional

import numpy as np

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


class Reflexes:
    def __init__(self, params: ReflexParams = None):
        self.p = params or ReflexParams()
        self.activations = {'stretch': 0, 'search': 0, 'elevator': 0}
        self.events: List[tuple] = []      # (name, leg index) since the last drain
        self.reset()

    def reset(self):
        self.ext = np.zeros(6)                  # stretch extension (m, along -z)
        self._no_support_t = np.zeros(6)
        self.stretch_active = np.zeros(6, bool)
        self._stretch_prev = np.zeros(6, bool)
        self.elev_height = np.zeros(6)          # accumulated raise this swing
        self.elev_retract = np.zeros(6)
        self.elev_z = np.zeros(6)               # current raise offset (ramps to elev_height)
        self.elev_t = np.zeros(6)               # time left in the current retract-and-raise
        self.elev_refr = np.zeros(6)
        self._elev_dir = np.tile([1.0, 0.0], (6, 1))
        self.elev_progress0 = np.zeros(6)       # swing progress when the last raise began
        self.elevator_active = np.zeros(6, bool)
        self.search_state = np.zeros(6, int)
        self.search_idx = np.zeros(6, int)
        self.search_xy = np.zeros((6, 2))       # current search offset
        self.search_goal = np.zeros((6, 2))
        self.search_lift = np.zeros(6)
        self.search_return = np.zeros((6, 2))
        self.body_raise_m = 0.0
        self._failed = np.zeros(6, bool)
        self._prev_phase = np.zeros(6, int)

    def set_enabled(self, stretch: bool, search: bool, elevator: bool):
        """Switch the reflexes on or off (the leg-loss response may disable them, sec. 5.3)."""
        p = self.p
        p.stretch_enabled, p.search_enabled, p.elevator_enabled = bool(stretch), bool(search), bool(elevator)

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

    def _event(self, name, i):
        self.activations[name] += 1
        self.events.append((name, int(i)))

    def step(self, dt: float, phase, support, collision, high_load, swing_progress, waiting,
             swing_dir_xy, walk_dir_xy, foothold_offset_xy) -> ReflexOutput:
        """One control step. ``swing_dir_xy`` (6, 2) unit direction of each swing (for the retraction),
        ``walk_dir_xy`` (2,) unit walking direction of the body (search steps), ``foothold_offset_xy`` (6, 2)
        offset from the swing-end target to the last foothold (the search's return)."""
        p = self.p
        phase = np.asarray(phase)
        pause = np.zeros(6, bool)
        search_active = np.zeros(6, bool)
        # Fast path: a leg in steady, supported stance with no reflex state needs no work (the common case).
        # (scalar test per leg: numpy calls on (6,) arrays cost more than the logic, issue 7)
        ph_l = phase.tolist()
        pp_l = self._prev_phase.tolist()
        sup_l = np.asarray(support, bool).tolist()
        hl_l = np.asarray(high_load, bool).tolist()
        ez_l = self.elev_z.tolist()
        er_l = self.elev_refr.tolist()
        ss_l = self.search_state.tolist()
        sp_l = self._stretch_prev.tolist()
        work = []
        for i in range(6):
            if (ph_l[i] == STANCE and pp_l[i] == STANCE and sup_l[i] and not hl_l[i] and ez_l[i] == 0.0
                    and er_l[i] == 0.0 and ss_l[i] == _S_IDLE and not sp_l[i]):
                self._no_support_t[i] = 0.0
                self.elevator_active[i] = False
                self.elev_retract[i] = 0.0
                self.elev_height[i] = 0.0
            else:
                work.append(i)
        for i in work:
            ph = phase[i]
            if ph == LOST:
                self._reset_leg(i)
                continue
            new_swing = ph == SWING and self._prev_phase[i] != SWING
            if new_swing:
                self.elev_height[i] = self.elev_retract[i] = self.elev_z[i] = self.elev_t[i] = 0.0
                self.search_state[i] = _S_IDLE
                self.search_xy[i] = 0.0
                self.search_lift[i] = 0.0
            # ---------------------------------------------------------------- elevator (early swing)
            self.elevator_active[i] = False
            self.elev_refr[i] = max(0.0, self.elev_refr[i] - dt)
            if ph == SWING and not waiting[i]:
                if self.elev_t[i] > 0.0:
                    self.elev_t[i] = max(0.0, self.elev_t[i] - dt)
                    rate = dt / max(p.elevator_time_s, 1e-6)
                    self.elev_z[i] = min(self.elev_height[i], self.elev_z[i] + p.elevator_raise_m * rate)
                    self.elev_retract[i] = min(self.elev_retract[i] + p.elevator_retract_m * rate,
                                               p.elevator_retract_m)
                    pause[i] = self.elev_t[i] > 0.0
                    self.elevator_active[i] = True
                    if self.elev_t[i] == 0.0:
                        self.elev_refr[i] = p.elevator_refractory_s
                elif (p.elevator_enabled and collision[i] and swing_progress[i] < p.elevator_window
                      and self.elev_refr[i] == 0.0):
                    if self.elev_height[i] + p.elevator_raise_m <= p.elevator_max_height_m + 1e-9:
                        self.elev_height[i] += p.elevator_raise_m
                        self.elev_t[i] = p.elevator_time_s
                        self.elev_progress0[i] = swing_progress[i]
                        d = np.asarray(swing_dir_xy[i], float)
                        n = np.hypot(*d)
                        self._elev_dir[i] = d / n if n > 1e-9 else self._elev_dir[i]
                        self.elev_retract[i] = 0.0
                        pause[i] = True
                        self.elevator_active[i] = True
                        self._event('elevator', i)
                    elif self.body_raise_m + p.body_raise_step_m <= p.body_raise_max_m + 1e-9:
                        # Elevator exhausted: the higher-level response raises the body (all stance legs).
                        self.body_raise_m += p.body_raise_step_m
                        self.elev_refr[i] = p.elevator_time_s
                        self.events.append(('body_raise', int(i)))
                if not pause[i] and self.elev_t[i] == 0.0 and swing_progress[i] > self.elev_progress0[i]:
                    # The raise is kept over the obstacle and blended out towards the swing end; the
                    # retraction is taken back over the next part of the swing.
                    s0 = max(self.elev_progress0[i], 0.5)
                    s = swing_progress[i]
                    fade = 1.0 if s <= s0 else max(0.0, (1.0 - s) / max(1.0 - s0, 1e-6))
                    self.elev_z[i] = min(self.elev_z[i], self.elev_height[i] * fade)
                    self.elev_retract[i] = max(0.0, self.elev_retract[i] - p.elevator_retract_m * dt / 0.15)
            elif ph == STANCE:
                self.elev_z[i] = max(0.0, self.elev_z[i] - p.stretch_release_speed_mps * dt)
                self.elev_retract[i] = 0.0
                self.elev_height[i] = 0.0
            # ---------------------------------------------------------------- stretch
            wants = False
            if p.stretch_enabled and not support[i] and (ph == STANCE or (ph == SWING and waiting[i])):
                if self.search_state[i] in (_S_IDLE, _S_LOWER):
                    self._no_support_t[i] += dt
                    wants = self._no_support_t[i] >= p.stretch_delay_s
            else:
                self._no_support_t[i] = 0.0
            if wants and self.ext[i] < p.stretch_max_m:
                self.ext[i] = min(p.stretch_max_m, self.ext[i] + p.stretch_speed_mps * dt)
            elif ph == SWING and not waiting[i]:
                self.ext[i] = max(0.0, self.ext[i] - p.stretch_release_speed_mps * dt)
            elif ph == STANCE and high_load[i]:
                self.ext[i] = max(0.0, self.ext[i] - p.stretch_reduce_speed_mps * dt)
            self.stretch_active[i] = wants
            if wants and not self._stretch_prev[i]:
                self._event('stretch', i)
            self._stretch_prev[i] = wants
            # ---------------------------------------------------------------- search (safe mode only)
            st = self.search_state[i]
            if ph == SWING and waiting[i] and p.search_enabled:
                if st == _S_IDLE and self.ext[i] >= p.stretch_max_m - 1e-9 and not support[i]:
                    self._event('search', i)
                    self.search_idx[i] = 0
                    self._start_search_step(i, walk_dir_xy)
                elif st == _S_MOVE:
                    self.search_lift[i] = min(p.search_lift_m, self.search_lift[i] + p.search_speed_mps * dt)
                    self.ext[i] = max(0.0, self.ext[i] - p.stretch_release_speed_mps * dt)
                    if self.search_lift[i] >= p.search_lift_m - 1e-9:
                        self._approach(i, self.search_goal[i], dt)
                        if np.allclose(self.search_xy[i], self.search_goal[i], atol=1e-6):
                            self.search_state[i] = _S_LOWER
                elif st == _S_LOWER:
                    self.search_lift[i] = max(0.0, self.search_lift[i] - p.search_speed_mps * dt)
                    if support[i]:
                        pass        # found: the coordinator enters stance with the offset kept
                    elif self.search_lift[i] == 0.0 and self.ext[i] >= p.stretch_max_m - 1e-9:
                        self.search_idx[i] += 1
                        if self.search_idx[i] < 3:
                            self._start_search_step(i, walk_dir_xy)
                        else:
                            self.search_state[i] = _S_RETURN
                            self.search_return[i] = np.asarray(foothold_offset_xy[i], float)
                            self._failed[i] = True
                            self.events.append(('search_failed', int(i)))
                elif st == _S_RETURN:
                    self.ext[i] = max(0.0, self.ext[i] - p.stretch_release_speed_mps * dt)
                    self._approach(i, self.search_return[i], dt)
                    if np.allclose(self.search_xy[i], self.search_return[i], atol=1e-6):
                        self.search_state[i] = _S_FAILED
                search_active[i] = self.search_state[i] in (_S_MOVE, _S_LOWER, _S_RETURN)
            elif ph == STANCE and st in (_S_MOVE, _S_LOWER):
                self.search_state[i] = _S_IDLE   # support found: keep the offset for this stance
            elif ph == SWING and not waiting[i] and st == _S_IDLE:
                self.search_xy[i] *= max(0.0, 1.0 - dt / 0.1)
            self._prev_phase[i] = ph
        # offsets (one row per leg from the state lists; a lost leg has none)
        ext, ez, lift, rt = (self.ext.tolist(), self.elev_z.tolist(), self.search_lift.tolist(),
                             self.elev_retract.tolist())
        ed, sxy = self._elev_dir.tolist(), self.search_xy.tolist()
        rows = []
        for i in range(6):
            if ph_l[i] == LOST:
                rows.append((0.0, 0.0, 0.0))
            else:
                r, d, x = rt[i], ed[i], sxy[i]
                rows.append((-d[0] * r + x[0], -d[1] * r + x[1], -ext[i] + ez[i] + lift[i]))
        failed_any = bool(self._failed.any())
        return ReflexOutput(offset=np.array(rows), pause=pause, stretch_active=self.stretch_active.copy(),
                            search_active=search_active, elevator_active=self.elevator_active.copy(),
                            central_stop=failed_any,
                            needs_higher_level=bool(failed_any or _S_FAILED in self.search_state.tolist()),
                            body_raise_m=self.body_raise_m)

    def _start_search_step(self, i, walk_dir_xy):
        d = np.asarray(walk_dir_xy, float)
        n = np.hypot(*d)
        d = d / n if n > 1e-9 else np.array([1.0, 0.0])
        ortho = np.array([-d[1], d[0]])
        goals = (d, ortho, -ortho)
        self.search_goal[i] = goals[int(self.search_idx[i])] * self.p.search_step_m
        self.search_state[i] = _S_MOVE

    def _approach(self, i, goal, dt):
        delta = goal - self.search_xy[i]
        n = np.hypot(*delta)
        step = self.p.search_speed_mps * dt
        self.search_xy[i] = goal if n <= step else self.search_xy[i] + delta * (step / n)

    def _reset_leg(self, i):
        self.ext[i] = self.elev_z[i] = self.elev_height[i] = self.elev_retract[i] = self.elev_t[i] = 0.0
        self.search_state[i] = _S_IDLE
        self.search_xy[i] = 0.0
        self.search_lift[i] = 0.0
        self.stretch_active[i] = self._stretch_prev[i] = self.elevator_active[i] = False
        self._failed[i] = False
        self._prev_phase[i] = LOST
