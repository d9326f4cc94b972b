"""WalkingController: the walking layer as one ROS-free object (the core of the ``walking_layer`` node).

Per joint_states sample (1 kHz, event-driven): failure detection -> torque-based contact detection ->
reflexes (stretch, search, elevator) -> gait coordination (Cruse rules + mechanism 0, ``Coordinator``) ->
foot targets + reflex offsets -> inverse kinematics -> impedance command (JointCommand).

Command handling: velocity commands are checked (NaN/inf rejected) and mapped into the feasible velocity
envelope of the current leg set (``commands.envelope_mode``: scale | reject | pass); a command older than
``commands.timeout_s`` (sim time) is replaced by zero, i.e. stop in place: the legs finish their swings, then
stand. Safety value (sec. 4.4): 1 = a leg enters stance only with detected support (otherwise it waits at its
swing end, stretches, searches and finally stops the robot); 0 = stance at the end of the nominal swing, then
stretch. Leg loss (ch. 5): rewiring, lost leg lifted to rest, COG shift, stiffness x factor, reflexes optionally
disabled, all in the step that receives the message; recovery restores the six-legged gait.
"""
import collections
import copy
import math
import os
from dataclasses import dataclass
from typing import Optional

import numpy as np

from crawler_msgs_py.layout import LEGS, NEIGHBOUR_PAIRS, GaitState, JointCommand, JointSample

from .contact import ContactDetector, ContactParams
from .failure_detection import FailureDetectionParams, FailureDetector
from .reflexes import ReflexParams, Reflexes
from .stability import stability_margin
from .trajectory import stance_velocity
from .params_section import from_section

STANCE, SWING, LOST = 0, 1, 2
ENVELOPE_MODES = ('scale', 'reject', 'pass')
_PAIR_IDX = np.array([(LEGS.index(a), LEGS.index(b)) for a, b in NEIGHBOUR_PAIRS])
_PAIR_LIST = [tuple(int(v) for v in r) for r in _PAIR_IDX]


# fewest functional legs a leg-loss report may leave (issue 7: "all legs lost" is refused, the robot stands)
MIN_FUNCTIONAL_LEGS = 4

@dataclass
class CommandParams:
    envelope_mode: str = 'scale'       # scale | reject | pass (a command outside the feasible envelope)
    timeout_s: float = 0.5             # sim time without a new command -> stop in place (0 = never)
    max_vx_mps: float = 0.1            # hard limits applied before the envelope
    max_vy_mps: float = 0.1
    max_wz_dps: float = 25.0
    joint_damping_scale: float = 1.0   # joint damping sent = this x Appendix A damping

    @classmethod
    def from_dict(cls, d):
        p = from_section(cls, d, 'commands')
        if p.envelope_mode not in ENVELOPE_MODES:
            raise ValueError(f'commands.envelope_mode = {p.envelope_mode!r}: expected one of {ENVELOPE_MODES}')
        if not (math.isfinite(p.joint_damping_scale) and 0.05 <= p.joint_damping_scale <= 2.0):
            raise ValueError(f'commands.joint_damping_scale = {p.joint_damping_scale!r}: expected 0.05..2')
        for n in ('timeout_s', 'max_vx_mps', 'max_vy_mps', 'max_wz_dps'):
            v = getattr(p, n)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f'commands.{n} = {v!r}: must be finite and >= 0')
        return p


@dataclass
class SafetyParams:
    """Safety value and the higher-level responses. The leg-loss responses (COG shift, stiffness factor,
    disabling reflexes, rest pose) are the ``leg_loss`` section of the coordination parameters."""
    safety_value: bool = True             # start value (DESIGN: default true, careful mode)
    body_raise_hold_s: float = 3.0        # how long a higher-level body raise (elevator exhausted) is held

    @classmethod
    def from_dict(cls, d):
        p = from_section(cls, d, 'safety')
        p.safety_value = bool(p.safety_value)
        if not (math.isfinite(p.body_raise_hold_s) and p.body_raise_hold_s >= 0):
            raise ValueError(f'safety.body_raise_hold_s = {p.body_raise_hold_s!r}: must be >= 0')
        return p


def load_walking_params(path=None) -> dict:
    """Nested walking-layer parameters from params/walking.yaml (node ``walking_layer``), checked; {} when the
    package file is missing (every core then uses its code defaults = the thesis values)."""
    from crawler_description.paths import param_file
    from .params_section import load_walking_file
    if path is None:
        path = param_file('walking.yaml')
        if not os.path.isfile(path):
            return {}
    return load_walking_file(path)


class WalkingController:
    def __init__(self, model=None, params: Optional[dict] = None):
        from crawler_description.model import default_model
        from .coordination import CoordinationParams, Coordinator
        self.model = model or default_model()
        self.params = load_walking_params() if params is None else copy.deepcopy(params)
        P = self.params
        self.contact_params = ContactParams.from_dict(P.get('contact'))
        self.reflex_params = ReflexParams.from_dict(P.get('reflexes'))
        self.command_params = CommandParams.from_dict(P.get('commands'))
        self.fd_params = FailureDetectionParams.from_dict(P.get('failure_detection'))
        self.safety_params = SafetyParams.from_dict(P.get('safety'))
        self.coord_params = CoordinationParams.from_dict(P)    # reads only its own sections
        self.coord = Coordinator(self.model, self.coord_params)
        self.contact = ContactDetector(self.model, self.contact_params)
        self._reflex_cfg = (self.reflex_params.stretch_enabled, self.reflex_params.search_enabled,
                            self.reflex_params.elevator_enabled)
        self.reflexes = Reflexes(self.reflex_params)
        self.detector = FailureDetector(self.model, self.fd_params)
        self.events = collections.deque(maxlen=500)
        self.detection_log = []        # every failure-detector decision (events is a bounded ring)
        self.safety_value = bool(self.safety_params.safety_value)
        self.operator_lost = ()
        self.detected_lost = ()
        self.lost = ()
        self._envelope = None
        self._envelope_error = ''
        self._envelope_cache = {}
        self._load_envelope()
        self.counters = collections.Counter()
        self._requested = (0.0, 0.0, 0.0)
        self.applied = (0.0, 0.0, 0.0)
        self._cmd_stamp = None
        self._timed_out = False
        self.t = None
        self._initialised = False
        self._skip_key = None
        self._gain_key = None
        self._reset_state()

    # ------------------------------------------------------------------ set-up
    def _reset_state(self):
        self.out = None
        self._last_cmd = None
        self._q_prev_target = None
        self._prev_phase = np.zeros(6, int)
        self._recovering_l = [False] * 6     # per leg: back from leg loss, not yet stood (plain list: step())
        self._feet_prev_l = None
        self._paused = np.zeros(6, bool)
        self._any_paused = False
        self._liftoff = np.zeros((6, 3))
        self._foothold_drift = np.zeros((6, 3))
        self._stance_dist = np.zeros(6)
        self._body_raise_t = 0.0
        self._body_raise_applied = 0.0
        self._central_stop_sources = set()
        self.contact.reset()
        self.reflexes.reset()
        self.overlap_steps = 0
        self.margin = 0.0
        self._cstop_prev = False

    def _load_envelope(self):
        # Loaded once per set of lost legs: parsing the YAML takes tens of ms, too long for the 1 kHz step
        # that handles a leg loss (the envelope objects are never modified).
        key = tuple(self.lost)
        cached = self._envelope_cache.get(key)
        if cached is not None:
            self._envelope, self._envelope_error = cached
            return
        try:
            from .envelope import VelocityEnvelope
            self._envelope = VelocityEnvelope.load(lost=key)
            self._envelope_error = ''
        except Exception as e:     # missing file: commands pass through the hard limits only
            self._envelope = None
            self._envelope_error = f'{type(e).__name__}: {e}'
        self._envelope_cache[key] = (self._envelope, self._envelope_error)

    @property
    def envelope(self):
        return self._envelope

    def _event(self, kind, **info):
        ev = {'t': self.t if self.t is not None else 0.0, 'kind': kind, **info}
        self.events.append(ev)
        self.counters[kind] += 1

    # ------------------------------------------------------------------ inputs
    def set_command(self, vx, vy, wz):
        """Apply a velocity command; returns the (vx, vy, wz) actually applied (the previous one when the
        command is rejected)."""
        try:
            v = np.array([vx, vy, wz], float)
        except (TypeError, ValueError):
            v = np.array([np.nan] * 3)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            self.counters['rejected_commands'] += 1
            self._event('command_rejected', reason='non-finite', value=str((vx, vy, wz)))
            return self.applied
        cp = self.command_params
        lim = np.array([cp.max_vx_mps, cp.max_vy_mps, math.radians(cp.max_wz_dps)])
        v = np.clip(v, -lim, lim)
        out = tuple(float(x) for x in v)
        if self._envelope is not None and cp.envelope_mode != 'pass' and not self._envelope.contains(*out):
            if cp.envelope_mode == 'reject':
                self.counters['rejected_commands'] += 1
                self._event('command_rejected', reason='outside envelope', value=str(out))
                self._cmd_stamp = self.t
                return self.applied
            out = tuple(float(x) for x in self._envelope.scale_into(*out))
            self.counters['scaled_commands'] += 1
        self._requested = out
        self._cmd_stamp = self.t
        self._apply_command(out)
        return out

    def _apply_command(self, v):
        if tuple(v) != tuple(self.applied) and (self.reflexes._failed.any()
                                                 or np.any(self.reflexes.search_state == 4)):
            self._clear_higher_level('new command')
        self.applied = tuple(v)
        self.coord.set_command(*v)

    def set_safety_value(self, value: bool):
        value = bool(value)
        if value != self.safety_value:
            self._event('safety_value', value=int(value))
            if not value:
                self._clear_higher_level('safety value 0')
        self.safety_value = value
        # The coordinator applies it at each leg's next swing-to-stance transition.
        self.coord.require_support = np.full(6, value, bool)

    def set_leg_loss(self, legs):
        """Operator/navigation report (the ``leg_loss`` topic): these legs are lost, the others functional."""
        bad = set(legs) - set(LEGS)
        if bad:
            raise ValueError(f'unknown leg(s) {sorted(bad)}')
        legs = tuple(l for l in LEGS if l in set(legs))
        if len(LEGS) - len(legs) < MIN_FUNCTIONAL_LEGS:
            # refused, state unchanged: statically stable walking needs 3 legs in stance while one swings
            raise ValueError(f'leg loss {",".join(legs)} refused: {len(LEGS) - len(legs)} functional legs left, '
                             f'at least {MIN_FUNCTIONAL_LEGS} are needed to stand and walk; keeping lost legs '
                             f'{",".join(self.lost) or "none"}')
        recovered = [l for l in self.detected_lost if l not in legs]
        if recovered and set(self.operator_lost) - set(legs):
            # the operator clears a leg the detector had found: trust the operator
            self.detector.clear(recovered)
            self.detected_lost = tuple(l for l in self.detected_lost if l in legs)
        self.operator_lost = legs
        self._update_lost()

    def _update_lost(self):
        lost = tuple(l for l in LEGS if l in set(self.operator_lost) | set(self.detected_lost))
        if lost == self.lost:
            return
        old = set(self.lost)
        self.lost = lost
        for l in set(lost) - old:
            self._event('leg_lost', leg=l)
        for l in old - set(lost):
            self._event('leg_recovered', leg=l)
        self.coord.set_lost(lost)      # rewiring, rest pose and COG shift (coordinator, sec. 5.2/5.3)
        self._apply_reflex_enable()
        self._load_envelope()
        if self.applied != (0.0, 0.0, 0.0):
            self.set_command(*self._requested)

    def _apply_reflex_enable(self):
        st, se, el = self._reflex_cfg
        if self.lost and self.coord_params.disable_reflexes:
            st = se = el = False
        p = self.reflexes.p
        p.stretch_enabled, p.search_enabled, p.elevator_enabled = st, se, el

    def _clear_higher_level(self, why):
        self.reflexes.clear_higher_level()
        for src in [s for s in self._central_stop_sources if s.startswith('search')]:
            self.coord.release_central_stop(src)
            self._central_stop_sources.discard(src)
        self._event('higher_level_cleared', reason=why)

    # ------------------------------------------------------------------ loop
    def reset(self, sample: Optional[JointSample] = None):
        """Start (or restart) from the measured posture: all feet in stance where they are."""
        self._reset_state()
        self.detector.reset()
        self.detected_lost = ()
        feet = None
        if sample is not None:
            q = np.asarray(sample.position, float)
            if np.all(np.isfinite(q)):
                feet = self.model.fk(q)
            self.t = float(sample.stamp_s)
        self.coord.reset(foot_positions_body=feet)
        self.coord.require_support = np.full(6, self.safety_value, bool)
        self.lost = tuple(l for l in LEGS if l in self.operator_lost)
        self.coord.set_lost(self.lost, immediate=True)
        self._apply_reflex_enable()
        self._load_envelope()
        self.coord.set_command(*self.applied)
        self._initialised = True
        self._cmd_stamp = self.t

    def step(self, sample: JointSample) -> JointCommand:
        t = float(sample.stamp_s)
        if not self._initialised:
            self.reset(sample)
        elif self.t is not None and t < self.t - 1e-6:
            # clock jumped backwards: the emulator restarted; start over from the measured posture
            self._event('clock_jump', from_s=self.t, to_s=t)
            self.reset(sample)
        dt = 0.001 if self.t is None else t - self.t
        if not (0.0 < dt < 0.1):
            dt = 0.001
        self.t = t
        q = np.asarray(sample.position, float)
        # ---------------------------------------------------------------- failure detection
        lost = self.lost
        if self._skip_key != lost:          # cached per lost set (issue 7: no per-sample list comprehension)
            self._skip = np.array([l in lost for l in LEGS])
            self._skip_key = lost
        new_failed = self.detector.update(dt, sample, self._last_cmd, skip=self._skip)
        if new_failed:
            self.detected_lost = tuple(l for l in LEGS if l in set(self.detected_lost) | set(new_failed))
            for l in new_failed:
                self._event('leg_loss_detected', leg=l, reason=self.detector.reason[LEGS.index(l)])
                self.detection_log.append(dict(self.events[-1]))
            self._update_lost()
        # ---------------------------------------------------------------- command timeout
        cp = self.command_params
        if cp.timeout_s > 0 and self._cmd_stamp is not None and t - self._cmd_stamp > cp.timeout_s:
            if not self._timed_out and self.applied != (0.0, 0.0, 0.0):
                self._event('command_timeout')
                self._timed_out = True
                self.applied = (0.0, 0.0, 0.0)
                self.coord.set_command(0.0, 0.0, 0.0)
        else:
            self._timed_out = False
        # ---------------------------------------------------------------- contact + reflexes
        prev = self.out
        phase = self._prev_phase.copy()
        effort = np.asarray(sample.effort, float)
        if math.isfinite(float(q.sum())):
            q_meas, tau = q, effort
        else:
            good = np.all(np.isfinite(q), axis=1)
            q_meas = np.where(good[:, None], q, self._q_prev_target if self._q_prev_target is not None else 0.0)
            tau = np.where(good[:, None], effort, 0.0)
        cs = self.contact.update(q_meas, tau, phase, dt)
        if prev is not None:
            progress = prev.swing_progress
            waiting = prev.waiting_for_support
            aep = prev.aep_targets
            targets = prev.foot_targets_body
        else:
            progress = np.zeros(6)
            waiting = np.zeros(6, bool)
            targets = self.model.fk(q_meas)
            aep = targets
        liftoff = self._liftoff
        swing_dir = (aep - liftoff)[:, :2]
        vx, vy, wz = self.applied
        walk_dir = np.array([vx, vy]) if abs(vx) + abs(vy) > 1e-6 else np.array([1.0, 0.0])
        foothold_off = (liftoff + self._foothold_drift - targets)[:, :2]
        rx = self.reflexes.step(dt, phase, cs.support, cs.collision, cs.high_load, progress, waiting,
                                swing_dir, walk_dir, foothold_off)
        if self.reflexes.events:
            for name, i in self.reflexes.events:
                self._event(name, leg=LEGS[i])
            self.reflexes.events.clear()
        pause = rx.pause
        if self._any_paused or pause.any():
            for i in np.flatnonzero(pause != self._paused):
                self.coord.pause_swing(int(i), bool(pause[i]))
            self._paused = pause.copy()
            self._any_paused = bool(pause.any())
        if rx.central_stop and 'search' not in self._central_stop_sources:
            self.coord.request_central_stop('search')
            self._central_stop_sources.add('search')
        if rx.body_raise_m > self._body_raise_applied + 1e-9 or self._body_raise_applied > 0:
            self._body_raise(rx.body_raise_m, dt)
        # ---------------------------------------------------------------- coordination
        out = self.coord.step(dt, contact=cs.support.copy())
        cstop = out.central_stop
        if cstop and not self._cstop_prev:
            self._event('central_stop', source='coordination' if 'search' not in self._central_stop_sources
                        else 'search')
        self._cstop_prev = cstop
        self.out = out
        ph = out.phase
        # per-leg bookkeeping in scalar Python (six legs: cheaper than a dozen numpy calls, issue 7)
        ph_l = ph.tolist()
        prev_l = self._prev_phase.tolist()
        feet_now = out.foot_targets_body
        for i in range(6):
            if ph_l[i] == SWING and prev_l[i] != SWING:
                self._liftoff[i] = feet_now[i]
                self._foothold_drift[i] = 0.0
        # where the last foothold is now (body frame): it moves like a stance foot would
        if not cstop:
            drift = self._foothold_drift
            lo_l, dr_l = liftoff.tolist(), drift.tolist()
            new_xy = []
            for (lx, ly, _), (dx, dy, _) in zip(lo_l, dr_l):
                px, py = lx + dx, ly + dy
                # stance_velocity() of trajectory.py: -(vx - wz y), -(vy + wz x)
                new_xy.append((dx + -(vx - wz * py) * dt, dy + -(vy + wz * px) * dt))
            drift[:, :2] = new_xy
        sd = self._stance_dist
        feet_l = feet_now.tolist()
        prev_feet = self._feet_prev_l if prev is not None else None
        rec = self._recovering_l
        swing_l = [False] * 6
        for i in range(6):
            p_i = ph_l[i]
            if p_i == STANCE:
                if prev_l[i] == SWING:
                    sd[i] = 0.0
                if prev_feet is not None:
                    (ax, ay, az), (bx, by, bz) = feet_l[i], prev_feet[i]
                    dx, dy, dz = ax - bx, ay - by, az - bz
                    sd[i] += math.sqrt(dx * dx + dy * dy + dz * dz)
                rec[i] = False
            elif p_i == LOST:
                rec[i] = True
            # a leg coming back from leg loss swings (lifted) until its first touch-down: not an overlap
            swing_l[i] = p_i == SWING and not rec[i]
        self._feet_prev_l = feet_l
        self._prev_phase = ph
        if swing_l.count(True) > 1:      # an overlap needs two swinging legs
            self.overlap_steps += int(any(swing_l[a] and swing_l[b] for a, b in _PAIR_LIST))
        lost_mask = ph == LOST
        # ---------------------------------------------------------------- targets -> joints
        q_t = out.joint_targets.copy()
        reach = out.reachable.copy()
        off = rx.offset
        moved = np.any(off != 0.0, axis=1) if off.any() else None
        if moved is not None:     # IK again only where a reflex moves the foot target
            p_rx = feet_now + off
            rows = self.coord._kin.ik_rows_where(p_rx, moved)
            if rows is None:        # non-finite target: the numpy IK and its semantics
                ik = self.model.ik(p_rx)
                q_t[moved] = ik.q[moved]
                reach[moved] = ik.reachable[moved]
            else:
                for i, qi, ri in rows:
                    q_t[i] = qi
                    reach[i] = ri
        if self._q_prev_target is None:
            qd = np.zeros((6, 3))
        else:
            qd = np.minimum(np.maximum((q_t - self._q_prev_target) / dt, -6.0), 6.0)   # = np.clip, cheaper
        self._q_prev_target = q_t.copy()
        key = (lost, self.coord.stiffness_factor(), lost_mask.tobytes(), self.command_params.joint_damping_scale)
        if key != self._gain_key:       # gains change only with the lost legs (sec. 5.3)
            stiff = np.tile(self.model.stiffness_low, (6, 1))
            if lost:      # sec. 5.3: stiffer joints reduce the rocking of the impaired robot
                stiff[~lost_mask] *= self.coord.stiffness_factor()
            damp = np.tile(self.model.damping * self.command_params.joint_damping_scale, (6, 1))
            self._gains = (stiff, damp)
            self._gain_key = key
        stiff, damp = self._gains
        cmd = JointCommand(position=q_t, velocity=qd, stiffness=stiff.copy(), damping=damp.copy(),
                           torque_ff=np.zeros((6, 3)), answers_stamp_s=t)
        self._last_cmd = cmd
        self._reachable = reach
        self._contact_state = cs
        self._rx = rx
        return cmd

    def _body_raise(self, requested, dt):
        if requested > self._body_raise_applied + 1e-9:
            self._body_raise_applied = requested
            self._body_raise_t = self.safety_params.body_raise_hold_s
            self.coord.set_body(height_m=self.coord_params_body_height() + requested)
            self._event('body_raise', height_m=requested)
        elif self._body_raise_applied > 0:
            self._body_raise_t -= dt
            if self._body_raise_t <= 0:
                self._body_raise_applied = 0.0
                self.reflexes.body_raise_m = 0.0
                self.coord.set_body(height_m=self.coord_params_body_height())

    def coord_params_body_height(self) -> float:
        return float(self.coord_params.height_m)

    # ------------------------------------------------------------------ outputs
    def support_feet_xy(self) -> np.ndarray:
        if self.out is None:
            return np.zeros((0, 2))
        ph = np.asarray(self.out.phase)
        feet = np.asarray(self.out.foot_targets_body, float)
        return feet[ph == STANCE, :2]

    def com_xy(self) -> np.ndarray:
        """Projected COM in base_link (massless-leg approximation: the body's centre)."""
        return np.zeros(2)

    def gait_state(self) -> GaitState:
        gs = GaitState()
        out = self.out
        rx = getattr(self, '_rx', None)
        cs = getattr(self, '_contact_state', None)
        for i, leg in enumerate(LEGS):
            d = gs.legs[leg]
            if out is not None:
                d['phase'] = float(int(out.phase[i]))
                d['pep_radius_m'] = float(out.pep_radius_m[i])
                d['swing_progress'] = float(out.swing_progress[i])
            d['contact'] = float(bool(cs.support[i])) if cs is not None else 0.0
            if rx is not None:
                d['stretch'] = float(rx.stretch_active[i] or self.reflexes.ext[i] > 1e-4)
                d['search'] = float(rx.search_active[i])
                d['elevator'] = float(rx.elevator_active[i] or self.reflexes.elev_z[i] > 1e-4)
            d['stance_distance_m'] = float(self._stance_dist[i])
        g = gs.globals
        g['stamp_s'] = float(self.t or 0.0)
        g['central_stop'] = float(bool(out.central_stop)) if out is not None else 0.0
        if out is not None:
            m, _ = stability_margin(np.asarray(out.foot_targets_body, float)[:, :2], np.asarray(out.phase) == STANCE)
            self.margin = float(m)
        g['stability_margin_m'] = self.margin
        g['safety_value'] = float(self.safety_value)
        g['needs_higher_level'] = float(bool(rx.needs_higher_level)) if rx is not None else 0.0
        g['body_height_m'] = self.coord_params_body_height() + self._body_raise_applied
        g['cmd_vx'], g['cmd_vy'], g['cmd_wz'] = self.applied
        return gs

    def diagnostics(self):
        """[(name, level, message, {key: value})], level 0 OK, 1 WARN, 2 ERROR."""
        out = []
        c = self.counters
        lvl = 1 if self._timed_out else 0
        out.append(('walking_layer/command', lvl, 'command timeout: stopped in place' if self._timed_out
                    else 'ok', {'vx': self.applied[0], 'vy': self.applied[1], 'wz': self.applied[2],
                                'mode': self.command_params.envelope_mode,
                                'rejected': c['rejected_commands'], 'scaled': c['scaled_commands'],
                                'envelope': 'loaded' if self._envelope is not None else self._envelope_error}))
        rx = getattr(self, '_rx', None)
        active = []
        if rx is not None:
            for name, arr in (('stretch', rx.stretch_active), ('search', rx.search_active),
                              ('elevator', rx.elevator_active)):
                active += [f'{name} {LEGS[i]}' for i in np.flatnonzero(arr)]
        needs = bool(rx.needs_higher_level) if rx is not None else False
        p = self.reflexes.p
        out.append(('walking_layer/reflexes', 1 if needs else 0,
                    'search failed: needs higher level' if needs else (', '.join(active) or 'idle'),
                    {'stretch_enabled': p.stretch_enabled, 'search_enabled': p.search_enabled,
                     'elevator_enabled': p.elevator_enabled, **{f'{k}_activations': v for k, v in
                                                               self.reflexes.activations.items()}}))
        lost_lvl = 2 if self.detected_lost else (1 if self.lost else 0)
        out.append(('walking_layer/leg_loss', lost_lvl, ', '.join(self.lost) or 'all legs functional',
                    {'operator': ','.join(self.operator_lost), 'detected': ','.join(self.detected_lost),
                     **{f'reason_{LEGS[i]}': self.detector.reason[i] for i in range(6) if self.detector.reason[i]}}))
        cstop = bool(self.out.central_stop) if self.out is not None else False
        out.append(('walking_layer/gait', 1 if cstop else 0, 'central stop' if cstop else 'walking',
                    {'safety_value': int(self.safety_value), 'stability_margin_m': float(self.margin),
                     'central_stops': c['central_stop'], 'neighbour_overlap_steps': self.overlap_steps,
                     'unreachable_legs': ','.join(LEGS[i] for i in range(6)
                                                  if not getattr(self, '_reachable', np.ones(6, bool))[i])}))
        return out

    def drain_events(self):
        ev = list(self.events)
        self.events.clear()
        return ev
