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

from crawler_description.model import GRAVITY_M_S2
from crawler_msgs_py.layout import COMMAND_FIELDS, LEGS, STANCE, GaitState, JointCommand, JointSample

from . import step_kernel as SK
from .contact import ContactDetector, ContactParams, ContactState
from .failure_detection import (MIN_FUNCTIONAL_LEGS, FailureDetectionParams, FailureDetector, float_rows,
                                leg_set_with_minimum)
from .gait_kernel import NEIGHBOUR_PAIR_INDICES
from .reflexes import ReflexParams, Reflexes
from .stability import stability_margin
from .params_section import from_section
from .posture import PostureControl, PostureParams

ENVELOPE_MODES = ('scale', 'reject', 'pass')
JOINT_SPEED_LIMIT_RAD_S = SK.JOINT_SPEED_LIMIT_RAD_S   # feed-forward joint velocity of the command, clipped


@dataclass
class CommandParams:
    envelope_mode: str = 'scale'       # scale | reject | pass (a command outside the feasible envelope)
    timeout_s: float = 0.5             # sim time without a new command -> stop in place (0 = never)
    max_vx_mps: float = 0.1            # hard limits applied before the envelope
    max_vy_mps: float = 0.1
    max_wz_dps: float = 25.0
    joint_damping_scale: float = 1.0   # joint damping sent = this x Appendix A damping
    # beyond the thesis (0 = the thesis' pure impedance): share of the static body weight fed forward as joint
    # torque on the stance legs (step_kernel.stance_load_torques), and the time a touched-down leg takes up its share
    stance_load_feedforward: float = 0.0
    stance_load_ramp_s: float = 0.1
    PARAM_RANGES = {'stance_load_feedforward': (0.0, 1.0), 'stance_load_ramp_s': (0.0, 2.0)}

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


class LegHistory:
    """The walking layer's per-leg memory between steps (``step_kernel.leg_history_step``): the reflexes read the
    lift-off points and the last footholds, the gait state the stance distances; counts neighbour overlaps."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.liftoff = np.zeros((6, 3))
        self.foothold_drift = np.zeros((6, 3))
        self.stance_distance = np.zeros(6)
        self.recovering = np.zeros(6, bool)
        self.phase = np.zeros(6, np.int64)
        self.feet = np.zeros((6, 3))
        self._has_feet = np.zeros(1, bool)
        self._overlap_steps = np.zeros(1, np.int64)

    @property
    def has_feet(self) -> bool:
        return bool(self._has_feet[0])

    @property
    def overlap_steps(self) -> int:
        return int(self._overlap_steps[0])

    def kernel_arrays(self) -> tuple:
        """(liftoff, foothold_drift, stance_distance, recovering, phase, feet, has_feet (1,), overlap_steps (1,),
        neighbour pairs): the history's arguments of ``walking_step``, updated in place."""
        return (self.liftoff, self.foothold_drift, self.stance_distance, self.recovering, self.phase, self.feet,
                self._has_feet, self._overlap_steps, NEIGHBOUR_PAIR_INDICES)


class LegLossResponse:
    """The joint-level responses to leg loss (sec. 5.3): stiffer joints (x ``stiffness_factor``) on the
    remaining legs while a leg is lost, and optionally no reflexes. Rewiring, rest pose and COG shift are
    the coordinator's (sec. 5.2)."""

    def __init__(self, model, stiffness_factor: float, disable_reflexes: bool, damping_scale: float):
        self.model = model
        self.factor_when_lost = float(stiffness_factor)
        self.disable_reflexes = bool(disable_reflexes)
        self.damping_scale = float(damping_scale)
        self.lost = ()
        self._gain_key = None

    def stiffness_factor(self) -> float:
        """Factor applied to the joint stiffness now (x2 while a leg is lost, sec. 5.3)."""
        return self.factor_when_lost if self.lost else 1.0

    def reflexes_enabled(self, configured):
        """(stretch, search, elevator) enabled now, from the configured flags."""
        return (False, False, False) if (self.lost and self.disable_reflexes) else tuple(configured)

    def gains(self, lost_mask):
        """(2, 6, 3): stiffness and damping of the joint command; lost_mask (6,): the lost legs."""
        key = (self.lost, lost_mask.tobytes())
        if key != self._gain_key:
            stiff = np.tile(self.model.stiffness_low, (6, 1))
            if self.lost:
                stiff[~lost_mask] *= self.stiffness_factor()
            damp = np.tile(self.model.damping * self.damping_scale, (6, 1))
            self._gains = np.stack([stiff, damp])
            self._gain_key = key
        return self._gains


class WalkingController:
    """The walking layer of one robot. ``step`` runs the pipeline per joint_states sample; the stages own their
    state: ``contact`` (ContactDetector), ``reflexes`` (Reflexes), ``coord`` (Coordinator), ``history``
    (LegHistory), ``leg_loss`` (LegLossResponse), ``detector`` (FailureDetector).

    Read-only results of the last step: ``out`` (CoordinatorOutput), ``contact_state`` (ContactState),
    ``reflex_output`` (ReflexOutput), ``reachable`` (6,) bool; ``reflexes_configured``: (stretch, search,
    elevator) as configured, before the leg-loss response."""

    def __init__(self, model=None, params: Optional[dict] = None):
        from crawler_description.model import default_model
        from .coordination import CoordinationParams, Coordinator
        self.model = model or default_model()
        self.params = load_walking_params() if params is None else copy.deepcopy(params)
        sections = self.params
        self.contact_params = ContactParams.from_dict(sections.get('contact'))
        self.reflex_params = ReflexParams.from_dict(sections.get('reflexes'))
        self.command_params = CommandParams.from_dict(sections.get('commands'))
        self.fd_params = FailureDetectionParams.from_dict(sections.get('failure_detection'))
        self.safety_params = SafetyParams.from_dict(sections.get('safety'))
        self.coord_params = CoordinationParams.from_dict(sections)    # reads only its own sections
        self.coord = Coordinator(self.model, self.coord_params)
        self.contact = ContactDetector(self.model, self.contact_params)
        self.reflexes_configured = (self.reflex_params.stretch_enabled, self.reflex_params.search_enabled,
                                    self.reflex_params.elevator_enabled)
        self.reflexes = Reflexes(self.reflex_params)
        self.history = LegHistory()
        self.leg_loss = LegLossResponse(self.model, self.coord_params.stiffness_factor,
                                        self.coord_params.disable_reflexes, self.command_params.joint_damping_scale)
        self.detector = FailureDetector(self.model, self.fd_params)
        self.posture = PostureControl(PostureParams.from_dict(sections.get('posture')))
        self.events = collections.deque(maxlen=500)
        self.detection_log = []        # every failure-detector decision (events is a bounded ring)
        self.safety_value = bool(self.safety_params.safety_value)
        self.operator_lost = ()
        self.detected_lost = ()
        self.below_minimum_legs = False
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
        self._reset_state()

    # ------------------------------------------------------------------ set-up
    def _reset_state(self):
        self._stepped = False          # a step ran since the reset (the results below exist)
        self._results = [None, None, None]   # out, contact_state, reflex_output: built when first read
        self._last_cmd = None
        self._body_raise_t = 0.0
        self._body_raise_applied = 0.0
        self._central_stop_sources = set()
        self.contact.reset()
        self.reflexes.reset()
        self.history.reset()
        self.posture.reset()
        self.margin = 0.0
        self._cstop_prev = False
        self._dt = 0.001
        # the controller's per-step arrays of the fused step (step_kernel.walking_step)
        self._inputs = np.zeros(SK.INPUT_COUNT)
        self._rows = np.zeros((SK.CONTROLLER_ROWS, 6, 3))
        self._flags = np.zeros((2, 6), bool)
        self._flags[SK.ROW_REACHABLE] = True
        self._previous = np.zeros((6, SK.PREVIOUS_COLUMNS))
        self._record = np.zeros(SK.RECORD_COUNT, np.int64)
        self._load_prm = np.zeros(SK.LOAD_PARAMETER_COUNT)
        self._load_prm[SK.LOAD_SHARE] = self.command_params.stance_load_feedforward
        # the body's weight: the legs' own link weights reach the ground through their joints only in part
        # (standing, the measured j2 torques are 0.92 of -J^T F for the total mass)
        self._load_prm[SK.LOAD_WEIGHT_N] = self.model.body_mass * GRAVITY_M_S2
        self._load_prm[SK.LOAD_RAMP_S] = self.command_params.stance_load_ramp_s
        self._answered = self._no_command = np.zeros((5, 6, 3))
        self._stage_arrays = None

    def _kernel_arrays(self) -> tuple:
        """The arrays of ``walking_step`` after the command answered (the stages' state in the kernel's order, the
        leg-loss gains and the stance-load parameters last); gathered again after every change that may replace one
        (reset, leg loss, safety value, reflex switches)."""
        if self._stage_arrays is None:
            g = self.model.geometry
            reflex_state, reflex_results = self.reflexes.kernel_arrays()
            prm, *detector_state = self.detector.kernel_arrays()
            self._stage_arrays = (
                (g.frame0_to_body, g.hips, g.lengths, g.limits, prm, *detector_state, *self.contact.kernel_arrays(),
                 *reflex_state, *reflex_results, *self.history.kernel_arrays(), *self.coord.core.kernel_arrays(),
                 self.coord.require_support, self.coord.paused_swings, *self.posture.kernel_arrays(), self._rows,
                 self._flags, self._previous,
                 self._record, self.leg_loss.gains(self.coord.lost_mask), self._load_prm))
            self._inputs[SK.IN_POSTURE] = float(self.posture.active)
            self._inputs[SK.IN_DETECTION] = float(self.detector.p.enabled)
        return self._stage_arrays

    # ------------------------------------------------------------------ accessors
    @property
    def lost(self) -> tuple:
        """Legs lost now (operator report and failure detection), in LEGS order."""
        return self.leg_loss.lost

    @property
    def out(self):
        """CoordinatorOutput of the last step (None before the first step after a reset)."""
        r = self._results
        if r[0] is None and self._stepped:
            last = self._rows[SK.ROW_LAST_FEET].copy() if self._record[SK.REC_HAVE_LAST_FEET] else None
            r[0] = self.coord.output(self._dt, last)
        return r[0]

    @property
    def contact_state(self) -> Optional[ContactState]:
        """ContactState of the last step, with the support the step used (legs without readings: as commanded)."""
        r = self._results
        if r[1] is None and self._stepped:
            c = self.contact
            r[1] = ContactState(self._flags[SK.ROW_SUPPORT].copy(), c.collision.copy(), c.high_load.copy(),
                                c.force.copy())
        return r[1]

    @property
    def reflex_output(self):
        """ReflexOutput of the last step."""
        r = self._results
        if r[2] is None and self._stepped:
            r[2] = self.reflexes.output()
        return r[2]

    @property
    def reachable(self) -> np.ndarray:
        """(6,) bool: the IK reached every foot target of the last step."""
        return self._flags[SK.ROW_REACHABLE].copy()

    def _keep_results(self):
        # the results are built when first read; before a change between steps, build them from the state the
        # step left (they describe the step, not the change)
        if self._stepped:
            self.out, self.contact_state, self.reflex_output

    @property
    def overlap_steps(self) -> int:
        """Steps in which two neighbouring legs swung together (mechanism 0 should make it 0)."""
        return self.history.overlap_steps

    @property
    def envelope_error(self) -> str:
        """Why no velocity envelope is loaded ('' when one is)."""
        return self._envelope_error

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
        self._keep_results()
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
        # scale_into returns an inside command unchanged (one envelope test for inside and outside alike)
        scaled = out if self._envelope is None or cp.envelope_mode == 'pass' else self._envelope.scale_into(*out)
        if scaled != out:
            if cp.envelope_mode == 'reject':
                self.counters['rejected_commands'] += 1
                self._event('command_rejected', reason='outside envelope', value=str(out))
                self._cmd_stamp = self.t
                return self.applied
            out = scaled
            self.counters['scaled_commands'] += 1
        self._requested = out
        self._cmd_stamp = self.t
        self._apply_command(out)
        return out

    def _apply_command(self, v):
        if tuple(v) != tuple(self.applied) and self.reflexes.needs_higher_level:
            self._clear_higher_level('new command')
        self.applied = tuple(v)
        self.coord.set_command(*((0.0, 0.0, 0.0) if self.below_minimum_legs else v))

    def set_safety_value(self, value: bool):
        self._keep_results()
        value = bool(value)
        if value != self.safety_value:
            self._event('safety_value', value=int(value))
            if not value:
                self._clear_higher_level('safety value 0')
        self.safety_value = value
        self._apply_support_requirement()

    def _apply_support_requirement(self):
        # The coordinator applies it at each leg's next swing-to-stance transition. A detected leg still walked
        # (too few legs to drop it) cannot sense support: it steps down at its swing end like safety value 0.
        req = np.full(6, self.safety_value, bool)
        if self.below_minimum_legs:
            req[[LEGS.index(l) for l in self.detected_lost]] = False
        self.coord.require_support = req
        self._stage_arrays = None

    def set_leg_loss(self, legs):
        """Operator/navigation report (the ``leg_loss`` topic): these legs are lost, the others functional."""
        self._keep_results()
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
        if recovered and (not legs or set(self.operator_lost) - set(legs)):
            # "" (all functional) or clearing a leg: trust the operator, also over the detector's findings
            self.detector.clear(recovered)
            self.detected_lost = tuple(l for l in self.detected_lost if l in legs)
        self.operator_lost = legs
        self._update_lost()

    def _update_lost(self):
        lost, below = leg_set_with_minimum(self.operator_lost, self.detected_lost, self.lost)
        if below != self.below_minimum_legs:    # too few legs left: stop and stand, never walk on
            self.below_minimum_legs = below
            (self.coord.request_central_stop if below else self.coord.release_central_stop)('too_few_legs')
            self._event('too_few_legs' if below else 'too_few_legs_cleared', detected=','.join(self.detected_lost))
            self._apply_command(self.applied)      # stand still while below the minimum
        self._apply_support_requirement()
        if lost == self.lost:
            return
        old = set(self.lost)
        self.leg_loss.lost = lost
        for l in set(lost) - old:
            self._event('leg_lost', leg=l)
        for l in old - set(lost):
            self._event('leg_recovered', leg=l)
        self.coord.set_lost(lost)      # rewiring, rest pose and COG shift (coordinator, sec. 5.2/5.3)
        self._stage_arrays = None
        self._apply_reflex_enable()
        self._load_envelope()
        if self.applied != (0.0, 0.0, 0.0):
            self.set_command(*self._requested)

    def _apply_reflex_enable(self):
        stretch, search, elevator = self.leg_loss.reflexes_enabled(self.reflexes_configured)
        self.reflexes.set_enabled(stretch, search, elevator)
        self.posture.set_reflexes_enabled(stretch, elevator)
        self._stage_arrays = None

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
        self.below_minimum_legs = False
        feet = None
        if sample is not None:
            q = np.asarray(sample.position, float)
            if np.all(np.isfinite(q)):
                feet = self.model.fk(q)
            self.t = float(sample.stamp_s)
        self.coord.reset(foot_positions_body=feet)
        self.coord.require_support = np.full(6, self.safety_value, bool)
        self.leg_loss.lost = tuple(leg for leg in LEGS if leg in self.operator_lost)
        self.coord.set_lost(self.lost, immediate=True)
        self._apply_reflex_enable()
        self._load_envelope()
        self.coord.set_command(*self.applied)
        self._initialised = True
        self._cmd_stamp = self.t
        self._stage_arrays = None

    def step(self, sample: JointSample) -> JointCommand:
        """One control step per joint_states sample: sense contacts -> reflexes -> coordination ->
        trajectories (foot targets + reflex offsets) -> one IK -> joint command with the leg-loss gains.

        The pipeline is ``step_kernel.walking_step``, one compiled call; it returns here only where Python acts
        before the next stage (rare: a leg declared failed or a command timing out, a body raise)."""
        dt = self._advance_clock(sample)
        stop_after_sense = self._timeout_fires()
        self._set_inputs(dt, stop_after_sense)
        sample_rows = (float_rows(sample.position), float_rows(sample.velocity), float_rows(sample.effort))
        answered = self._answered_command()
        command = np.empty((5, 6, 3))
        code = self._run(SK.SENSE, sample_rows, answered, command)
        if code == SK.STOPPED_DETECTED:
            self._failed_legs_detected()
            self._command_timeout()
            self._set_inputs(dt, False)
            code = self._run(SK.REFLEXES, sample_rows, answered, command)
        reflex_requests_done = code == SK.STOPPED_REFLEX_REQUEST
        if reflex_requests_done:
            self._reflex_requests(dt, body_raise=True)
            self._set_inputs(dt, False)
            code = self._run(SK.COORDINATION, sample_rows, answered, command)
        if not reflex_requests_done:
            self._reflex_requests(dt, body_raise=False)
        central_stop = self._record[SK.REC_CENTRAL_STOP] != 0
        if central_stop and not self._cstop_prev:
            self._event('central_stop', source='search' if 'search' in self._central_stop_sources
                        else 'coordination')
        self._cstop_prev = central_stop
        views = self._views = (command[0], command[1], command[2], command[3], command[4])
        cmd = JointCommand(*views, answers_stamp_s=self.t)
        self._last_cmd = cmd
        self._answered = command
        return cmd

    # ------------------------------------------------------------------ pipeline stages (Python's part)
    def _answered_command(self):
        """(5, 6, 3): the command that answered the previous sample, as the failure detector compares it; the
        caller may have changed its fields (e.g. the batch runner scales the stiffness)."""
        cmd, block = self._last_cmd, self._answered
        self._inputs[SK.IN_HAVE_COMMAND] = cmd is not None
        if cmd is None or (cmd.position is self._views[0] and cmd.velocity is self._views[1]
                           and cmd.stiffness is self._views[2] and cmd.damping is self._views[3]
                           and cmd.torque_ff is self._views[4]):
            return block
        return np.stack([float_rows(getattr(cmd, f)) for f in COMMAND_FIELDS])

    def _run(self, from_stage, sample_rows, answered, command):
        code = SK.walking_step(from_stage, self._inputs, *sample_rows, answered, *self._kernel_arrays(), command)
        self._results = [None, None, None]
        self._stepped = True
        return code

    def _set_inputs(self, dt, stop_after_sense):
        x = self._inputs
        x[SK.IN_T], x[SK.IN_DT] = self.t, dt
        x[SK.IN_VX], x[SK.IN_VY], x[SK.IN_WZ] = self.applied
        x[SK.IN_EXTERNAL_STOP] = self.coord.central_stop_requested
        x[SK.IN_BODY_RAISE_APPLIED] = self._body_raise_applied
        x[SK.IN_STOP_AFTER_SENSE] = stop_after_sense
        self._dt = dt

    def _advance_clock(self, sample) -> float:
        t = float(sample.stamp_s)
        if not self._initialised:
            self.reset(sample)
        elif self.t is not None and t < self.t - 1e-6:
            # clock jumped backwards: the emulator restarted; start over from the measured posture
            self._event('clock_jump', from_s=self.t, to_s=t)
            self.reset(sample)
        dt = 0.001 if self.t is None else t - self.t
        self.t = t
        return dt if 0.0 < dt < 0.1 else 0.001

    def _failed_legs_detected(self):
        n = int(self._record[SK.REC_DETECTED])
        if not n:
            return
        new_failed = self.detector.newly_failed(n)
        self.detected_lost = tuple(leg for leg in LEGS if leg in set(self.detected_lost) | set(new_failed))
        for leg in new_failed:
            self._event('leg_loss_detected', leg=leg, reason=self.detector.reason[LEGS.index(leg)])
            self.detection_log.append(dict(self.events[-1]))
        self._update_lost()

    def _timeout_due(self) -> bool:
        cp = self.command_params
        return cp.timeout_s > 0 and self._cmd_stamp is not None and self.t - self._cmd_stamp > cp.timeout_s

    def _timeout_fires(self) -> bool:
        """Whether the command timeout acts in this step: then the step stops after the failure detector, whose
        findings come first, and ``_command_timeout`` runs before the contacts."""
        if not self._timeout_due():
            self._timed_out = False
            return False
        return not self._timed_out and self.applied != (0.0, 0.0, 0.0)

    def _command_timeout(self):
        if self._timeout_due():
            if not self._timed_out and self.applied != (0.0, 0.0, 0.0):
                self._event('command_timeout')
                self._timed_out = True
                self.applied = (0.0, 0.0, 0.0)
                self.coord.set_command(0.0, 0.0, 0.0)
        else:
            self._timed_out = False

    def _reflex_requests(self, dt, body_raise):
        """The reflexes' events and their requests to the coordinator (sec. 4.4): a failed search stops all legs
        (central stop); an exhausted elevator asks for a higher body (``body_raise``: before coordinating)."""
        n = int(self._record[SK.REC_REFLEX_EVENTS])
        if n:
            self.reflexes.record_events(n)
            for name, i in self.reflexes.drain_events():
                self._event(name, leg=LEGS[i])
        if self._record[SK.REC_REFLEX_CENTRAL_STOP] and 'search' not in self._central_stop_sources:
            self.coord.request_central_stop('search')
            self._central_stop_sources.add('search')
        if body_raise:
            self._body_raise(self.reflexes.body_raise_m, dt)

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
    def gait_state(self) -> GaitState:
        gs = GaitState()
        out = self.out
        reflex = self.reflex_output
        contacts = self.contact_state
        for i, leg in enumerate(LEGS):
            d = gs.legs[leg]
            if out is not None:
                d['phase'] = float(int(out.phase[i]))
                d['pep_radius_m'] = float(out.pep_radius_m[i])
                d['swing_progress'] = float(out.swing_progress[i])
            d['contact'] = float(bool(contacts.support[i])) if contacts is not None else 0.0
            if reflex is not None:
                d['stretch'] = float(reflex.stretch_active[i] or self.reflexes.ext[i] > 1e-4)
                d['search'] = float(reflex.search_active[i])
                d['elevator'] = float(reflex.elevator_active[i] or self.reflexes.elev_z[i] > 1e-4)
            d['stance_distance_m'] = float(self.history.stance_distance[i])
        g = gs.globals
        g['stamp_s'] = float(self.t or 0.0)
        g['central_stop'] = float(bool(out.central_stop)) if out is not None else 0.0
        if out is not None:
            m, _ = stability_margin(np.asarray(out.foot_targets_body, float)[:, :2], np.asarray(out.phase) == STANCE)
            self.margin = float(m)
        g['stability_margin_m'] = self.margin
        g['safety_value'] = float(self.safety_value)
        g['needs_higher_level'] = float(bool(reflex.needs_higher_level)) if reflex is not None else 0.0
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
        reflex = self.reflex_output
        active = []
        if reflex is not None:
            for name, arr in (('stretch', reflex.stretch_active), ('search', reflex.search_active),
                              ('elevator', reflex.elevator_active)):
                active += [f'{name} {LEGS[i]}' for i in np.flatnonzero(arr)]
        needs = bool(reflex.needs_higher_level) if reflex is not None else False
        p = self.reflexes.p
        out.append(('walking_layer/reflexes', 1 if needs else 0,
                    'search failed: needs higher level' if needs else (', '.join(active) or 'idle'),
                    {'stretch_enabled': p.stretch_enabled, 'search_enabled': p.search_enabled,
                     'elevator_enabled': p.elevator_enabled, **{f'{k}_activations': v for k, v in
                                                               self.reflexes.activations.items()}}))
        lost_lvl = 2 if self.detected_lost else (1 if self.lost else 0)
        msg = ', '.join(self.lost) or 'all legs functional'
        if self.below_minimum_legs:
            msg = (f'central stop: detected {",".join(self.detected_lost)} failed, fewer than '
                   f'{MIN_FUNCTIONAL_LEGS} functional legs would be left (lost {msg})')
        out.append(('walking_layer/leg_loss', lost_lvl, msg,
                    {'operator': ','.join(self.operator_lost), 'detected': ','.join(self.detected_lost),
                     **{f'reason_{LEGS[i]}': self.detector.reason[i] for i in range(6) if self.detector.reason[i]}}))
        cstop = bool(self.out.central_stop) if self.out is not None else False
        out.append(('walking_layer/gait', 1 if cstop else 0, 'central stop' if cstop else 'walking',
                    {'safety_value': int(self.safety_value), 'stability_margin_m': float(self.margin),
                     'central_stops': c['central_stop'], 'neighbour_overlap_steps': self.overlap_steps,
                     'unreachable_legs': ','.join(LEGS[i] for i in range(6)
                                                  if not self.reachable[i])}))
        return out

    def drain_events(self):
        ev = list(self.events)
        self.events.clear()
        return ev


def compile_kernels(model=None, params: Optional[dict] = None, steps: int = 3):
    """Compile (or load from numba's cache) every kernel of the control step before the first real sample: a
    throwaway controller walks a few steps on a standing sample. The first start of a fresh install compiles for
    tens of seconds; a node that said "ready" and then spent that time on its first sample would hold the robot
    (paced emulator) or miss every sample (realtime)."""
    wc = WalkingController(model=model, params=params)
    q = wc.model.nominal_joint_angles()
    sample = JointSample(0.0, q, np.zeros_like(q), np.zeros_like(q))
    wc.reset(sample)
    wc.set_command(0.02, 0.0, 0.0)
    for k in range(steps):
        wc.step(JointSample(0.001 * (k + 1), q, np.zeros_like(q), np.zeros_like(q)))
