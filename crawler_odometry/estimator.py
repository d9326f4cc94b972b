"""The leg odometry core (thesis ch. 6): joint angles + joint torques + robot model -> 6-DOF pose in ``odom``.

Python/numpy with numba kernels, no rclpy: the node, the tests, the evaluation harness and the scenario runner all
call ``LegOdometry.update`` once per joint_states sample. It never sees ground truth. One update is one compiled
call (``kernel.odometry_step``: leg terms -> stage 1 -> stage 2 -> stage 3) on arrays this estimator and its stages
own; Python runs only the parameter-set switch (every 20th sample, or when the set changes) and the start frame.
Measured (bench/odometry_step.py, synthetic tripod walk, loaded 2-core machine): update median 15-18 us wall,
15 us thread CPU, against 60-77 us (44-68 us CPU) for the previous glue in Python, raw PyBullet step 300 us.

Frames: ``odom`` is the gravity-aligned body frame at the start (sec. 6.2.1; REP-105: continuous, never jumps),
``base_link`` x forward, y left, z up. Orientation ``R`` maps base_link into odom, R = Rz(yaw) Ry(pitch) Rx(roll).

Adaptation (sec. 6.3.2): besides the joint states, ``set_gait_state`` takes the walking layer's ``gait_state``
(the node subscribes to it; the batch evaluation replays the logged one at the same rate). Lost legs and legs in a
search or elevator reflex never enter the point-cloud fit, lost legs never the gravity vector, and a gravity
measurement is skipped while a reflex leg carries load. The estimator selects its parameter set itself: the
``rough`` set while reflexes fire often or its stance feet do not lie in one plane (gravel, steps), the level set
otherwise ("initiated automatically by stronger reflex activations and height differences within the legs").
"""
import bisect
from collections import deque
import math
from typing import Optional

import numpy as np

from crawler_description.model import GRAVITY_M_S2, LEGS, default_model
from crawler_msgs_py.layout import GAIT_LEG_FIELDS, GAIT_STATE_LENGTH, JointSample

from . import config as cfgmod
from . import kernel as K
from .contact import ContactDetector
from .kernel import LegKernel, finite_joints
from .stage1 import _DISCARDED, _INIT, _INSUFFICIENT, Stage1, status_name
from .stage2 import LegGravity, Stage2, tilt_from_force
from .stage3 import (ESTIMATE_MATRICES, ESTIMATE_SIZE, STATE_LAYOUT, STATE_SIZE, TiltESKF, estimate_fill, euler_zyx,
                     fusion_coeffs, orthonormalize, rot_tilt, rot_z)

GRAVITY = GRAVITY_M_S2
_ORTHONORMALIZE_EVERY = 1000
_HEIGHT_EVERY = 20                 # samples between two checks of the stance-foot heights (50 Hz)
_NF = len(GAIT_LEG_FIELDS)
_PHASE, _SEARCH, _ELEVATOR = (GAIT_LEG_FIELDS.index(f) for f in ('phase', 'search', 'elevator'))
_REFLEX_FIELDS = tuple(GAIT_LEG_FIELDS.index(f) for f in ('stretch', 'search', 'elevator'))


# The arrays of an estimate: (name, start in the buffer of stage3.estimate_fill, shape).
_ESTIMATE_ARRAYS = (
    ('position', 0, (3,)),                   # fused, odom frame
    ('quaternion_xyzw', 3, (4,)),            # fused
    ('rpy', 7, (3,)),                        # roll, pitch, yaw [rad] (R = Rz Ry Rx)
    ('stage1_position', 10, (3,)),           # joint-angles-only estimate (stage 1 alone)
    ('stage1_quaternion_xyzw', 13, (4,)),
    ('stage1_rpy', 17, (3,)),
    ('linear_velocity_body', 20, (3,)),      # base_link, low-passed
    ('angular_velocity_body', 23, (3,)),
    ('tilt_measured', 26, (2,)),             # stage 2 (pitch, roll), NaN without a measurement
    ('pose_covariance', ESTIMATE_MATRICES, (6, 6)),        # x y z, rot x y z (ROS order)
    ('stage1_pose_covariance', ESTIMATE_MATRICES + 36, (6, 6)),
    ('twist_covariance', ESTIMATE_MATRICES + 72, (6, 6)),
)


class OdometryEstimate:
    """One update's result. The arrays (``_ESTIMATE_ARRAYS``: position, quaternion_xyzw, rpy, the stage-1 pose,
    the twist, tilt_measured, the three 6x6 covariances), the contacts and the stage-1 fields are read from the
    estimate's own buffer (``kernel.ESTIMATE_BUFFER_SIZE``) when read (at 1 kHz most estimates are never read
    field by field).
    Scalars: stamp_s, valid, discarded_increments (total since the start or reset), reinitialised (this sample
    re-initialised the estimator: clock jump back), discards_in_window, status ('ok' | 'initialising' |
    'invalid: ...'), mode (the parameter set in use: 'level' | 'rough'); contact (6,) bool in LEGS order,
    n_contact; stage1_status, fit_rms_m, dropped_leg (leg dropped by the slip handling in this step or None)."""

    __slots__ = ('stamp_s', 'valid', 'discarded_increments', 'reinitialised', 'discards_in_window', 'status',
                 'mode', '_buf', '_contact')

    def __init__(self, stamp_s, buf, valid, discarded_increments, reinitialised, discards_in_window, status, mode):
        self.stamp_s, self._buf, self._contact = stamp_s, buf, None
        self.valid, self.discarded_increments, self.reinitialised = valid, discarded_increments, reinitialised
        self.discards_in_window, self.status, self.mode = discards_in_window, status, mode

    @property
    def contact(self) -> np.ndarray:
        if self._contact is None:
            self._contact = self._buf[K.ESTIMATE_CONTACT:K.ESTIMATE_CONTACT + 6] > 0.5
        return self._contact

    @property
    def n_contact(self) -> int:
        return int(np.count_nonzero(self.contact))

    @property
    def stage1_status(self) -> str:
        return status_name(int(self._buf[K.ESTIMATE_STAGE1_CODE]))

    @property
    def fit_rms_m(self) -> float:
        return float(self._buf[K.ESTIMATE_STAGE1_RMS])

    @property
    def dropped_leg(self) -> Optional[str]:
        leg = int(self._buf[K.ESTIMATE_STAGE1_DROPPED])
        return LEGS[leg] if leg >= 0 else None

    def __repr__(self):
        return (f'OdometryEstimate(stamp_s={self.stamp_s}, position={self.position}, rpy={self.rpy}, '
                f'status={self.status!r}, mode={self.mode!r}, n_contact={self.n_contact})')


def _array_field(start, shape):
    stop = start + int(np.prod(shape))
    if len(shape) == 1:
        return property(lambda self: self._buf[start:stop])
    return property(lambda self: self._buf[start:stop].reshape(shape))


for _name, _start, _shape in _ESTIMATE_ARRAYS:
    setattr(OdometryEstimate, _name, _array_field(_start, _shape))


class LegOdometry:
    """Three-stage leg odometry. ``params``: None (params/odometry.yaml) or a (partial) nested dict on top."""

    def __init__(self, model=None, params=None):
        self._state = np.zeros(STATE_SIZE)     # R, R1, p, p1, covariances, twist: see _StateView
        for view in _STATE_VIEWS:
            view.attach(self)
        # the estimator's own arrays of the compiled update (kernel.odometry_step: the layouts beside it)
        self._inputs = np.zeros(K.INPUT_COUNT)
        self._settings = np.zeros(K.SETTING_COUNT)
        self._legs = np.zeros((4, 6, 3))       # feet, forces, rolling shift, stage 2's support forces (base_link)
        self._q_previous = np.zeros((6, 3))
        self._qd_previous = np.zeros((6, 3))
        self._values = np.zeros((K.VALUE_ROWS, 6))
        self._flags = np.zeros((K.FLAG_ROWS, 6), np.bool_)
        self._vectors = np.zeros((K.VECTOR_ROWS, 3))
        self._scalars = np.zeros(K.SCALAR_COUNT)
        self._record = np.zeros(K.RECORD_COUNT, np.int64)
        self.model = model if model is not None else default_model()
        self.cfg = cfgmod.resolve(params)
        self.mode = 'level'
        self.weight_n = float(self.model.total_mass) * GRAVITY
        self._M_body_0 = np.einsum('lij,jk->lik', self.model.R_body_B, self.model.R_B0)   # frame 0 -> base_link
        c = self.cfg['contact']
        self.contact = ContactDetector(c['enter_force_n'], c['stay_force_n'], len(LEGS),
                                       c['min_distal_inclination_deg'])
        self.stage1 = Stage1(self.cfg)
        self.stage2 = Stage2(self.cfg, self.weight_n)
        self.filter = TiltESKF(self.cfg)
        self.reinit_count = 0
        self.rejected_samples = 0
        self.reset()

    # ------------------------------------------------------------------ configuration
    def _apply_cfg(self):
        base = self.cfg
        ad = base['adaptation']
        self.exclude_lost = bool(ad['exclude_lost_legs'])
        self.exclude_reflex = bool(ad['exclude_reflex_legs'])
        self.exclude_swing = bool(ad['exclude_swing_legs'])
        self.rough_rate = float(ad['rough_reflex_rate_per_s'])
        self.rough_dev = float(ad['rough_height_deviation_m'])
        self.rough_window = float(ad['rough_window_s'])
        self.rough_hold = float(ad['rough_hold_s'])
        self.active_cfg = cfgmod.mode_config(base, self.mode)
        self._configure_stages(self.active_cfg)

    def _configure_stages(self, cfg):
        c = cfg['contact']
        self.contact.set_thresholds(c['enter_force_n'], c['stay_force_n'], c['min_distal_inclination_deg'])
        self.stage1.configure(cfg)
        self.stage2.configure(cfg)
        P = self.filter.P
        self.filter.configure(cfg)
        self.filter.P = P                      # keep the filter's current confidence across a switch
        cv = cfg['covariance']
        self.k_trans = float(cv['translation_noise_per_m'])
        self.min_std = float(cv['min_translation_std_m'])
        self.k_yaw = float(cv['yaw_noise_rad_per_rad'])
        self.twist_tau = float(cfg['twist_time_constant_s'])
        self._fusion_coeffs = fusion_coeffs(self.filter, self.k_trans, self.min_std, self.k_yaw, self.twist_tau)
        self.jump_back_s = float(cfg['clock_jump_back_s'])
        s1c = cfg['stage1']
        self.rolling_radius = (float(self.model.params.get('foot_radius_m', 0.0))
                               if s1c.get('foot_contact_point', True) else 0.0)
        s2 = cfg['stage2']
        self.leg_gravity = LegGravity(self.model, GRAVITY) if s2.get('compensate_leg_gravity', True) else None
        self._kernel = LegKernel(self.model, self.leg_gravity.A if self.leg_gravity is not None else None,
                                 self.rolling_radius)
        # Load-dependent fit weights (0 = the thesis' binary weights): a foot carrying less than this support
        # force (at either step) weighs f_z / this. Lightly loaded feet, just touched down or about to lift
        # off, are the ones that slide and roll, so they pull the fit less.
        self.full_weight_force_n = float(s1c.get('full_weight_force_n', 0.0))
        self.fallback_force_n = float(s1c['fallback_force_n'])
        self.normal_from_feet = bool(s1c['contact_normal_from_feet'])
        if not self.normal_from_feet:
            self._record[K.REC_HAVE_NORMAL] = 0
        self.min_contacts = int(s1c['min_contacts'])
        self.bridge_insufficient = bool(s1c['bridge_insufficient'])
        self.bridge_discarded = bool(s1c['bridge_discarded'])
        self.bridge_lost_leg = bool(s1c['bridge_discarded_with_lost_leg'])
        self.bridge_needs_lost_leg = bool(s1c['bridge_insufficient_needs_lost_leg'])
        self.two_foot_lost_leg = bool(s1c['two_foot_increment_lost_leg'])
        self.agreeing_feet_lost_leg = bool(s1c['discarded_from_agreeing_feet_lost_leg'])
        self.lost_leg_vertical_from_bridge = bool(s1c['lost_leg_vertical_from_bridge'])
        self.bridge_max_s = float(s1c['bridge_max_s'])
        self.bridge_tau_s = float(s1c['bridge_time_constant_s'])
        self.init_from_torques = bool(s2['init_tilt_from_torques'])
        self.init_samples = max(1, int(s2['init_samples']))
        settings = self._settings             # the same values for the compiled update
        settings[K.SET_EXCLUDE_LOST] = self.exclude_lost
        settings[K.SET_EXCLUDE_REFLEX] = self.exclude_reflex
        settings[K.SET_EXCLUDE_SWING] = self.exclude_swing
        settings[K.SET_LEG_GRAVITY] = self.leg_gravity is not None
        settings[K.SET_FALLBACK_FORCE_N] = self.fallback_force_n
        settings[K.SET_FULL_WEIGHT_FORCE_N] = self.full_weight_force_n
        settings[K.SET_BRIDGE_INSUFFICIENT] = self.bridge_insufficient
        settings[K.SET_BRIDGE_DISCARDED] = self.bridge_discarded
        settings[K.SET_BRIDGE_LOST_LEG] = self.bridge_lost_leg
        settings[K.SET_BRIDGE_MAX_S] = self.bridge_max_s
        settings[K.SET_BRIDGE_TIME_CONSTANT_S] = self.bridge_tau_s
        settings[K.SET_BRIDGE_NEEDS_LOST_LEG] = self.bridge_needs_lost_leg
        settings[K.SET_TWO_FOOT_LOST_LEG] = self.two_foot_lost_leg
        settings[K.SET_AGREEING_FEET_LOST_LEG] = self.agreeing_feet_lost_leg
        settings[K.SET_LOST_LEG_VERTICAL_FROM_BRIDGE] = self.lost_leg_vertical_from_bridge
        settings[K.SET_DISCARDED_AGREEMENT_M] = float(s1c['discarded_agreement_m'])
        # stage 2's foot forces: the drives' inertia out of the torques, the force at the feet's contact points
        settings[K.SET_DRIVE_INERTIA_KGM2] = float(s2['drive_inertia_kgm2'])
        settings[K.SET_FORCE_RADIUS_M] = (float(self.model.params.get('foot_radius_m', 0.0))
                                          if s2['force_at_contact_point'] else 0.0)
        settings[K.SET_QP_NEGLECTED_NEEDS_LOST_LEG] = bool(cfg['stage3']['qp_neglected_needs_lost_leg'])

    def set_config(self, cfg: dict):
        """Replace the configuration at run time (e.g. from node parameters), without touching the pose."""
        self.cfg = cfgmod.validate(cfgmod.deep_update(cfgmod.base_config(), cfg))
        self._apply_cfg()

    def _set_mode(self, mode: str):
        """Switch the parameter set (sec. 6.3.2) without touching the pose."""
        if mode != self.mode:
            self.mode = mode
            self.mode_switches += 1
            self.active_cfg = cfgmod.mode_config(self.cfg, mode)
            self._configure_stages(self.active_cfg)

    def set_gait_state(self, data):
        """The walking layer's ``gait_state`` (``crawler_msgs_py.layout``: GaitState or its flat array), as
        published: lost legs (phase 2), swing legs, legs in reflexes, and reflex activations (rising edges)."""
        a = data.to_array() if hasattr(data, 'to_array') else data
        a = a.tolist() if isinstance(a, np.ndarray) else list(a)
        if len(a) != GAIT_STATE_LENGTH:
            return                              # malformed: keep the last one
        legs = [a[i * _NF:(i + 1) * _NF] for i in range(6)]
        flags = self._flags
        flags[K.FLAG_LOST] = [row[_PHASE] == 2.0 for row in legs]
        flags[K.FLAG_SWING] = [row[_PHASE] == 1.0 for row in legs]
        flags[K.FLAG_REFLEX] = [row[_SEARCH] > 0.5 or row[_ELEVATOR] > 0.5 for row in legs]
        t = float(a[6 * _NF])                   # stamp_s
        active = [[row[f] > 0.5 for f in _REFLEX_FIELDS] for row in legs]
        if self._reflex_prev is not None:
            n = sum(1 for now, before in zip(active, self._reflex_prev) for x, y in zip(now, before) if x and not y)
            if n:
                self._reflex_times.append((t, n))
        self._reflex_prev = active
        self._record[K.REC_GAIT_SEEN] = 1

    @property
    def initialised(self) -> bool:
        """Whether the start frame is set (the gravity-aligned body frame at the start, sec. 6.2.1)."""
        return bool(self._record[K.REC_INITIALISED])

    @initialised.setter
    def initialised(self, value):
        self._record[K.REC_INITIALISED] = bool(value)

    @property
    def bridged_increments(self) -> int:
        """Increments bridged with the recent mean velocity since the start or reset (``kernel.bridge_increment``)."""
        return int(self._record[K.REC_BRIDGED])

    @property
    def lost(self) -> list:
        """The legs the walking layer reports lost (gait_state), in LEGS order."""
        return self._flags[K.FLAG_LOST].tolist()

    # ------------------------------------------------------------------ state
    def reset(self):
        """Back to the start: pose at the origin of a new odom frame."""
        self._apply_cfg()
        self.R = np.eye(3)
        self.p = np.zeros(3)
        self.R1 = np.eye(3)
        self.p1 = np.zeros(3)
        self.pos_cov = np.zeros((3, 3))
        self.pos_cov1 = np.zeros((3, 3))
        self.yaw_var = 0.0
        self.tilt_var1 = np.zeros(2)
        self.filter.reset()
        self.stage1.reset()
        self.stage1.discarded_total = 0
        self.contact.reset()
        self.last_stamp = None
        self.v_body = np.zeros(3)
        self.w_body = np.zeros(3)
        self.twist_var = np.zeros(6)
        self._init_force = np.zeros(3)
        self._init_n = 0
        self._record[:] = 0                    # no previous angles, forces, ground normal, up guess, gait_state
        self._flags[:] = False
        self._vectors[:] = 0.0
        self._scalars[K.SCALAR_LAST_APPLIED_S] = -math.inf
        self.initialised = not self.init_from_torques
        self._n_updates = 0
        self.last = None
        self._reflex_prev = None
        self._reflex_times = deque()
        self._heights = deque()
        self._heights_sorted = []
        self._last_rough_trigger = -math.inf
        self.mode_switches = 0
        if self.mode != 'level':
            self._set_mode('level')
            self.mode_switches = 0

    def _adapt(self, t, feet, contact):
        """The automatic parameter-set switch: reflex rate (gait_state) and foot-height deviation (own FK)."""
        if self._n_updates % _HEIGHT_EVERY == 0:
            plane = _plane_deviation(feet, contact)
            if plane is not None:
                dev, normal = plane
                self._heights.append((t, dev))
                bisect.insort(self._heights_sorted, dev)
                if self.normal_from_feet and dev <= max(self.rough_dev, 0.002):
                    # the ground's normal (base_link) where the stance feet lie in one plane, low-passed
                    up = self.R[2]
                    if float(normal @ up) < 0.0:
                        normal = -normal
                    have = self._record[K.REC_HAVE_NORMAL] != 0
                    g = self._vectors[K.VECTOR_NORMAL]
                    g = g + 0.2 * (normal - g) if have else normal
                    self._vectors[K.VECTOR_NORMAL] = g / np.linalg.norm(g)
                    self._record[K.REC_HAVE_NORMAL] = 1
        w0 = t - self.rough_window
        while self._heights and self._heights[0][0] < w0:
            gone = self._heights.popleft()[1]
            del self._heights_sorted[bisect.bisect_left(self._heights_sorted, gone)]
        while self._reflex_times and self._reflex_times[0][0] < w0:
            self._reflex_times.popleft()
        if self._rough_trigger():
            self._last_rough_trigger = t
        self._set_mode('rough' if t - self._last_rough_trigger <= self.rough_hold else 'level')

    def _rough_trigger(self) -> bool:
        """Whether the windows (foot-height deviation, reflex activations) call for the rough parameter set."""
        trig = False
        if self.rough_dev > 0.0 and self._heights:
            # the median over the window: one foot touching a stone edge for a moment is not rough ground
            # (the window's values kept sorted as they come and go: finite floats, so the same median as sorting)
            devs = self._heights_sorted
            trig = devs[len(devs) // 2] > self.rough_dev
        if not trig and self.rough_rate > 0.0 and self._reflex_times:
            trig = sum(n for _, n in self._reflex_times) / self.rough_window > self.rough_rate
        return trig

    def _adapt_before_legs(self, t):
        """``_adapt`` decided before the leg terms, where it does not need them -> whether the rough-set trigger
        fires (to note once the sample is accepted), or None: foot heights are due or a window entry expires
        (``_adapt`` runs after the leg terms) or the parameter set changes (the leg terms still use the old one)."""
        if self._n_updates % _HEIGHT_EVERY == 0:
            return None
        w0 = t - self.rough_window
        if (self._heights and self._heights[0][0] < w0) or (self._reflex_times and self._reflex_times[0][0] < w0):
            return None
        trig = self._rough_trigger()
        last = t if trig else self._last_rough_trigger
        if ('rough' if t - last <= self.rough_hold else 'level') != self.mode:
            return None
        return trig

    def _reinitialise(self):
        """Emulator restart (clock jumped back): new contact history, same pose (odom stays continuous)."""
        self.stage1.reset()
        self.contact.reset()
        self.last_stamp = None
        self._record[K.REC_HAVE_Q_PREVIOUS] = self._record[K.REC_HAVE_FZ_PREVIOUS] = 0
        self._record[K.REC_HAVE_QD_PREVIOUS] = 0
        self.v_body[:] = 0.0
        self.w_body[:] = 0.0
        self.reinit_count += 1

    # ------------------------------------------------------------------ the update
    def update(self, sample) -> OdometryEstimate:
        """One joint_states sample -> the estimate. The pipeline (leg terms -> contacts -> stage 1 -> stage 2 ->
        stage 3) is ``kernel.odometry_step``, one compiled call on the arrays of the estimator and its stages; it
        returns here only where Python acts: the parameter-set switch, the start frame."""
        t = float(sample.stamp_s)
        q = np.ascontiguousarray(sample.position, float).reshape(6, 3)   # the layout the kernels compiled for
        tau = np.ascontiguousarray(sample.effort, float).reshape(6, 3)
        qd = _velocity(sample.velocity)
        if not math.isfinite(t):
            return self._reject(t)
        reinit = False
        last_stamp = self.last_stamp
        if last_stamp is not None and (t <= last_stamp or t < last_stamp - self.jump_back_s):
            if not finite_joints(q, tau):
                return self._reject(t)
            if t >= last_stamp - self.jump_back_s:
                return self.last                   # duplicate or slightly out of order: nothing new
            self._reinitialise()                   # the clock jumped back
            reinit = True
        inputs = self._inputs
        inputs[K.IN_T] = t
        inputs[K.IN_DT] = 0.0 if self.last_stamp is None else t - self.last_stamp
        # The parameter-set switch (sec. 6.3.2) comes between the leg terms and stage 1: decided here when it
        # can be, else the compiled update stops after the leg terms for it.
        trig = self._adapt_before_legs(t)
        inputs[K.IN_STOP_AFTER_LEGS] = trig is None
        buf = np.empty(K.ESTIMATE_BUFFER_SIZE)
        # leg terms (FK, forces, rolling shift) -> contacts, the fit's stance feet, load weights -> stage 1 ->
        # stage 2 -> stage 3 (kernel.odometry_step)
        code = self._step(K.LEGS, q, tau, buf, qd)
        if code == K.REJECTED:
            return self._reject(t)
        self.last_stamp = t
        if code == K.STOPPED_ADAPT:
            self._adapt(t, self._legs[0], self._flags[K.FLAG_FIT])
            code = self._step(K.STAGE1, q, tau, buf, qd)
        elif trig:
            self._last_rough_trigger = t
        if code == K.STOPPED_INIT:
            self._start_frame()
            code = self._step(K.STAGE3, q, tau, buf, qd)
        s1_code = self._record[K.REC_STAGE1_CODE]
        if s1_code == _DISCARDED or s1_code == _INSUFFICIENT:
            self.stage1.count_discard(t)
        self._n_updates += 1
        if self._n_updates % _ORTHONORMALIZE_EVERY == 0:
            self.R, self.R1 = orthonormalize(self.R), orthonormalize(self.R1)
        return self._estimate(t, reinit, buf)

    def _step(self, from_stage, q, tau, buf, qd):
        """``kernel.odometry_step`` on this estimator's arrays (read now: a parameter-set switch replaces some)."""
        s1, contact = self.stage1, self.contact
        return K.odometry_step(from_stage, self._inputs, q, tau, self._kernel.geometry, self._legs, self._q_previous,
                               qd, self._qd_previous, self._values, self._flags, self._vectors, self._scalars,
                               self._record, self._settings,
                               contact.thresholds, contact.state, s1.limits, s1.feet_buffers, s1.record,
                               s1.prev_contact, s1.R_f, s1.t_f, s1.fit_feet, s1.weights, s1.rolling_evidence,
                               self.stage2.params,
                               self._state, self.filter.P, self._fusion_coeffs, buf)

    def _start_frame(self):
        """Start frame = gravity-aligned body frame at the start: average the first torque tilts (stage 2)."""
        force = self._vectors[K.VECTOR_FORCE].copy()
        first = self._record[K.REC_HAVE_UP_GUESS] == 0 and self.leg_gravity is not None
        self._vectors[K.VECTOR_UP_GUESS] = force / np.linalg.norm(force)
        self._record[K.REC_HAVE_UP_GUESS] = 1
        if not first:    # the first (uncompensated) one only starts the fixed-point iteration
            self._init_force += force
            self._init_n += 1
        if self._init_n >= self.init_samples:
            beta, gamma = tilt_from_force(self._init_force / self._init_n)
            for attr in ('R', 'R1'):
                yaw = euler_zyx(getattr(self, attr))[0]
                setattr(self, attr, rot_z(yaw) @ rot_tilt(beta, gamma))
            self.initialised = True

    def _reject(self, t):
        """A sample with a non-finite value: keep the last safe state."""
        self.rejected_samples += 1
        return self.last if self.last is not None else self._estimate(t, False)

    def _rolling_correction(self, q, dq):
        """Per-foot shift that pairs the material contact point of each spherical foot over one step.

        The FK point is the centre of the foot sphere (radius r). A foot that rolls without slipping moves its
        centre although its contact point stays put ("rolling ground contacts", sec. 6.2.1): with the distal
        link turning by dtheta (base_link) the contact point at t-1 (centre - r up) is at centre_t - r up -
        r dtheta x up at t. The common -r up cancels in the fit; the rest is returned (6, 3).
        Distal link rotation in frame 0 of each leg: about z0 by dth1 and about the leg-plane normal
        (sin th1, -cos th1, 0) by d(th2 + 2 th3) (medial and distal joints coupled 1:1).
        The update computes the same inside ``kernel.odometry_step`` (``leg_terms``); this is the stand-alone form.
        """
        q = np.asarray(q, float)
        q_prev = q - np.asarray(dq, float)
        zeros = [(0.0, 0.0, 0.0)] * 6
        _, _, shift = LegKernel(self.model).compute(q.tolist(), zeros, None, q_prev.tolist(), self.R[2, :].tolist(),
                                           self.rolling_radius)
        return np.array(shift) if shift is not None else np.zeros((6, 3))   # radius 0: point feet

    def _estimate(self, t, reinit, buf=None) -> OdometryEstimate:
        # Every array of the estimate is a view into its own buffer (kernel.ESTIMATE_BUFFER_SIZE,) that one
        # compiled call fills (in the update: odometry_step; else stage3.estimate_fill), made when read.
        if buf is None:
            buf = np.zeros(K.ESTIMATE_BUFFER_SIZE)
            estimate_fill(self._state, self.filter.P, False, 0.0, 0.0, buf[:ESTIMATE_SIZE])
            buf[K.ESTIMATE_STAGE1_CODE], buf[K.ESTIMATE_STAGE1_DROPPED] = _INIT, -1
        now = t if math.isfinite(t) else (self.last_stamp or 0.0)
        in_window = self.stage1.discards_in_window(now)
        too_many = in_window > self.stage1.invalid_after_discards
        if too_many:
            status = (f'invalid: {in_window} increments discarded in the last '
                      f'{self.stage1.invalid_window_s:g} s (slip or < 3 feet in contact)')
        elif not self._record[K.REC_INITIALISED]:
            status = 'initialising'
        else:
            status = 'ok'
        est = OdometryEstimate(t, buf, status == 'ok', self.stage1.discarded_total, reinit, in_window, status,
                               self.mode)
        self.last = est
        return est


class _StateView:
    """An attribute of ``LegOdometry`` (R, p, covariances, ...) that lives in its packed state vector
    (``stage3.STATE_LAYOUT``: one argument for the compiled update): reading gives the view, which each update
    changes in place (copy what you keep); assigning copies into it. ``yaw_var`` reads as a float."""

    def __init__(self, name, start, shape):
        self.name, self.key, self.start, self.shape = name, '_state_' + name, start, shape
        self.stop = start + int(np.prod(shape, dtype=int))

    def attach(self, obj):
        v = obj._state[self.start:self.stop]
        obj.__dict__[self.key] = v.reshape(self.shape) if self.shape else v

    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        v = obj.__dict__[self.key]
        return v if self.shape else float(v[0])

    def __set__(self, obj, value):
        obj.__dict__[self.key][...] = value


_STATE_VIEWS = tuple(_StateView(name, start, shape) for name, start, shape in STATE_LAYOUT)
for _view in _STATE_VIEWS:
    setattr(LegOdometry, _view.name, _view)


_NO_VELOCITY = np.full((6, 3), np.nan)


def _velocity(v):
    """The sample's joint velocities as a (6, 3) float array; NaN (no drive-inertia term) when a joint_states
    message carries none."""
    a = np.asarray(v, float) if v is not None else _NO_VELOCITY
    return np.ascontiguousarray(a).reshape(6, 3) if a.size == 18 else _NO_VELOCITY


def _plane_deviation(feet, contact):
    """-> (largest distance of a stance foot from the least-squares plane through the stance feet, the plane's unit
    normal) or None (< 4 feet). The distance is zero on any plane, level or sloped; gravel and steps put feet off
    the plane ("height differences within the legs", sec. 6.3.2)."""
    pts = [f for f, c in zip(feet, contact) if c]
    if len(pts) < 4:
        return None
    a = np.array(pts, float)
    if not np.isfinite(a).all():
        return None
    a -= a.mean(axis=0)
    normal = np.linalg.svd(a, full_matrices=False)[2][2]
    return float(np.abs(a @ normal).max()), normal


def compile_kernels(model=None, params=None, steps: int = 5):
    """Compile (or load from numba's cache) every kernel of the update before the first real sample: a throwaway
    estimator takes a few samples of a standing robot (kernel.py, stage1-3: the same argument types as in use).
    A fresh install compiles for seconds; ``python -m crawler_bringup.compile_kernels`` fills the cache then."""
    from .synthetic import static_torques
    odo = LegOdometry(model=model, params=params)
    q = odo.model.nominal_joint_angles()
    tau = static_torques(odo.model, q, np.eye(3))
    for k in range(steps):
        odo.update(JointSample(0.001 * (k + 1), q, np.zeros_like(q), tau))
    odo._estimate(0.0, False)      # the path without an update (rejected first sample)
    odo.update(JointSample(0.001 * (steps + 1), np.full_like(q, np.nan), np.zeros_like(q), tau))   # rejected
    odo.update(JointSample(0.001 * steps, q, np.zeros_like(q), tau))      # duplicate: the finite check alone
