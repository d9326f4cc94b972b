"""The leg odometry core (thesis ch. 6): joint angles + joint torques + robot model -> 6-DOF pose in ``odom``.

Pure Python/numpy, no rclpy: the node, the tests, the evaluation harness and the scenario runner all call
``LegOdometry.update`` once per joint_states sample. It never sees ground truth.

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
import operator
from typing import Optional

import numpy as np

from crawler_description.model import LEGS, default_model
from crawler_msgs_py.layout import GAIT_LEG_FIELDS, GAIT_STATE_LENGTH, JointSample

from . import config as cfgmod
from .contact import ContactDetector
from .kernel import LegKernel
from .stage1 import STATUS_DISCARDED, STATUS_INIT, STATUS_INSUFFICIENT, Stage1, Stage1Step
from .stage2 import LegGravity, Stage2, tilt_from_force
from .kernel import finite_joints
from .stage3 import (ESTIMATE_MATRICES, ESTIMATE_SIZE, STATE_LAYOUT, STATE_SIZE, TiltESKF, estimate_fill, euler_zyx, fuse_increment, fusion_coeffs, orthonormalize,
                     rot_tilt, rot_z)

GRAVITY = 9.81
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
    the twist, tilt_measured, the three 6x6 covariances) are views of the estimate's own buffer, made when read
    (at 1 kHz most estimates are never read field by field); the stage-1 fields come from that step's result.
    Scalars: stamp_s, valid, discarded_increments (total since the start or reset), reinitialised (this sample
    re-initialised the estimator: clock jump back), discards_in_window, status ('ok' | 'initialising' |
    'invalid: ...'), mode (the parameter set in use: 'level' | 'rough'); contact (6,) bool in LEGS order,
    n_contact; stage1_status, fit_rms_m, dropped_leg (leg dropped by the slip handling in this step or None)."""

    __slots__ = ('stamp_s', 'valid', 'discarded_increments', 'reinitialised', 'discards_in_window', 'status',
                 'mode', '_buf', '_s1', '_contact_in', '_contact')

    def __init__(self, stamp_s, buf, contact, s1, valid, discarded_increments, reinitialised, discards_in_window,
                 status, mode):
        self.stamp_s, self._buf, self._contact_in, self._contact, self._s1 = stamp_s, buf, contact, None, s1
        self.valid, self.discarded_increments, self.reinitialised = valid, discarded_increments, reinitialised
        self.discards_in_window, self.status, self.mode = discards_in_window, status, mode

    @property
    def contact(self) -> np.ndarray:
        if self._contact is None:
            self._contact = np.array(self._contact_in, bool)
        return self._contact

    @property
    def n_contact(self) -> int:
        return int(np.count_nonzero(self.contact))

    @property
    def stage1_status(self) -> str:
        return self._s1.status if self._s1 is not None else STATUS_INIT

    @property
    def fit_rms_m(self) -> float:
        return self._s1.rms_m if self._s1 is not None else 0.0

    @property
    def dropped_leg(self) -> Optional[str]:
        return LEGS[self._s1.dropped_leg] if self._s1 is not None and self._s1.dropped_leg is not None else None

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
        self.model = model if model is not None else default_model()
        self.cfg = cfgmod.resolve(params)
        self.mode = 'level'
        self.weight_n = float(self.model.total_mass) * GRAVITY
        self._M_body_0 = np.einsum('lij,jk->lik', self.model.R_body_B, self.model.R_B0)   # frame 0 -> base_link
        c = self.cfg['contact']
        self.contact = ContactDetector(c['enter_force_n'], c['stay_force_n'], len(LEGS))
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
        self.contact.set_thresholds(c['enter_force_n'], c['stay_force_n'])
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
        self._kernel = LegKernel(self.model, self.leg_gravity.A if self.leg_gravity is not None else None)
        # Load-dependent fit weights (0 = the thesis' binary weights): a foot carrying less than this support
        # force (at either step) weighs f_z / this. Lightly loaded feet, just touched down or about to lift
        # off, are the ones that slide and roll, so they pull the fit less.
        self.full_weight_force_n = float(s1c.get('full_weight_force_n', 0.0))
        self.fallback_force_n = float(s1c['fallback_force_n'])
        self.normal_from_feet = bool(s1c['contact_normal_from_feet'])
        if not self.normal_from_feet:
            self._ground_normal = None
        self.min_contacts = int(s1c['min_contacts'])
        self.bridged_statuses = tuple(st for st, on in ((STATUS_INSUFFICIENT, s1c['bridge_insufficient']),
                                                        (STATUS_DISCARDED, s1c['bridge_discarded'])) if on)
        self.bridge_lost_leg = bool(s1c['bridge_discarded_with_lost_leg'])
        self.bridge_needs_lost_leg = bool(s1c['bridge_insufficient_needs_lost_leg'])
        self.bridge_max_s = float(s1c['bridge_max_s'])
        self.bridge_tau_s = float(s1c['bridge_time_constant_s'])
        self.init_from_torques = bool(s2['init_tilt_from_torques'])
        self.init_samples = max(1, int(s2['init_samples']))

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
        self.lost = [row[_PHASE] == 2.0 for row in legs]
        self.swing = [row[_PHASE] == 1.0 for row in legs]
        self.in_reflex = [row[_SEARCH] > 0.5 or row[_ELEVATOR] > 0.5 for row in legs]
        t = float(a[6 * _NF])                   # stamp_s
        active = [[row[f] > 0.5 for f in _REFLEX_FIELDS] for row in legs]
        if self._reflex_prev is not None:
            n = sum(1 for now, before in zip(active, self._reflex_prev) for x, y in zip(now, before) if x and not y)
            if n:
                self._reflex_times.append((t, n))
        self._reflex_prev = active
        self._gait_seen = True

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
        self.initialised = not self.init_from_torques
        self._n_updates = 0
        self.last = None
        self._q_prev = None
        self._fz_prev = None
        self._up_guess = None
        self.lost = [False] * 6
        self.swing = [False] * 6
        self.in_reflex = [False] * 6
        self._gait_seen = False
        self._reflex_prev = None
        self._reflex_times = deque()
        self._heights = deque()
        self._heights_sorted = []
        self._last_rough_trigger = -math.inf
        self._ground_normal = None
        self._v_bridge = np.zeros(3)
        self._last_applied_s = -math.inf
        self.bridged_increments = 0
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
                    g = self._ground_normal
                    g = normal if g is None else g + 0.2 * (normal - g)
                    self._ground_normal = g / np.linalg.norm(g)
        w0 = t - self.rough_window
        while self._heights and self._heights[0][0] < w0:
            gone = self._heights.popleft()[1]
            del self._heights_sorted[bisect.bisect_left(self._heights_sorted, gone)]
        while self._reflex_times and self._reflex_times[0][0] < w0:
            self._reflex_times.popleft()
        trig = False
        if self.rough_dev > 0.0 and self._heights:
            # the median over the window: one foot touching a stone edge for a moment is not rough ground
            # (the window's values kept sorted as they come and go: finite floats, so the same median as sorting)
            devs = self._heights_sorted
            trig = devs[len(devs) // 2] > self.rough_dev
        if not trig and self.rough_rate > 0.0 and self._reflex_times:
            trig = sum(n for _, n in self._reflex_times) / self.rough_window > self.rough_rate
        if trig:
            self._last_rough_trigger = t
        self._set_mode('rough' if t - self._last_rough_trigger <= self.rough_hold else 'level')

    def _bridge(self, t, dt, s1):
        """Bridge a lost increment with the body's recent mean velocity (``bridged_statuses``).

        The robot keeps walking while it has fewer than three stance feet for a moment (a lost leg leaves two feet
        carrying the body around its loss, a limp leg sags) or while a residual is discarded: neglecting those
        increments loses the motion (measured on the tuning half: nearly all of the leg-loss error). The velocity
        is a low-pass of the applied increments over about one gait cycle; bridging stops after ``bridge_max_s``
        without an applied increment (the robot may have stopped). Translation only; the increment still counts
        as neglected (status, discard window)."""
        if s1.applied:
            if dt is not None and dt > 0.0:
                a = dt / (self.bridge_tau_s + dt)
                self._v_bridge = self._v_bridge + a * (-s1.t_f / dt - self._v_bridge)
            self._last_applied_s = t
            return s1
        bridged = (s1.status in self.bridged_statuses and not (
            self.bridge_needs_lost_leg and s1.status == STATUS_INSUFFICIENT and not any(self.lost))) or (
            self.bridge_lost_leg and s1.status == STATUS_DISCARDED and any(self.lost))
        if not bridged or dt is None or dt <= 0.0 or t - self._last_applied_s > self.bridge_max_s:
            return s1
        self.bridged_increments += 1
        return Stage1Step(s1.R_f, -self._v_bridge * dt, s1.status, s1.rms_m, s1.n_used, s1.weights, s1.dropped_leg)

    def _reinitialise(self):
        """Emulator restart (clock jumped back): new contact history, same pose (odom stays continuous)."""
        self.stage1.reset()
        self.contact.reset()
        self.last_stamp = None
        self._q_prev = None
        self._fz_prev = None
        self.v_body[:] = 0.0
        self.w_body[:] = 0.0
        self.reinit_count += 1

    # ------------------------------------------------------------------ the update
    def update(self, sample) -> OdometryEstimate:
        t = float(sample.stamp_s)
        q = np.array(sample.position, float).reshape(6, 3)      # a copy: kept as the previous sample's angles
        tau = np.ascontiguousarray(sample.effort, float).reshape(6, 3)    # the layout the kernels compiled for
        if not (math.isfinite(t) and finite_joints(q, tau)):
            self.rejected_samples += 1         # keep the last safe state
            return self.last if self.last is not None else self._estimate(t, None, np.zeros(6, bool), False)
        reinit = False
        if self.last_stamp is not None:
            if t < self.last_stamp - self.jump_back_s:
                self._reinitialise()
                reinit = True
            elif t <= self.last_stamp:         # duplicate or slightly out of order: nothing new
                return self.last
        dt = None if self.last_stamp is None else t - self.last_stamp
        self.last_stamp = t

        # One compiled pass over the legs (kernel.py): FK, rolling shift, link-gravity-compensated foot forces,
        # into the kernel's own (6, 3) arrays (stage 1 copies the feet it keeps).
        up_R = self.R[2]
        # the contact point of a rolling spherical foot lies along the ground's normal (a slope tilts it)
        roll_up = self._ground_normal if self._ground_normal is not None else up_R
        up = None
        if self.leg_gravity is not None:
            # World up in base_link: the estimate once initialised; before, the direction of the last total
            # support force (a fixed-point iteration over the init samples; first sample: no compensation).
            up = up_R if self.initialised else self._up_guess
        roll = self.rolling_radius > 0.0 and self._q_prev is not None
        feet, forces, shifted = self._kernel.compute_arrays(q, tau, up, self._q_prev if roll else None,
                                                            roll_up if roll else None, self.rolling_radius)
        shift = self._kernel.shift if shifted else None
        self._q_prev = q
        fz = forces[:, 2].tolist()
        contact = self.contact.update_fz(fz)
        lost = self.lost if self.exclude_lost else None
        if self._gait_seen:
            # legs the walking layer knows are not standing still on the ground leave the fit
            fit_contact = [c and not ((lost is not None and lo) or (self.exclude_reflex and rx)
                                      or (self.exclude_swing and sw))
                           for c, lo, rx, sw in zip(contact, self.lost, self.in_reflex, self.swing)]
        else:
            fit_contact = contact
        prev_fz = self._fz_prev
        if self.fallback_force_n > 0.0 and prev_fz is not None:
            prev_c = self.stage1.prev_contact
            if prev_c is None or sum(map(operator.and_, fit_contact, prev_c)) < self.min_contacts:   # both steps
                # Too few stance feet at both steps (a foot loading or unloading below the thresholds): the
                # feet carrying more than the fallback force at both steps make the fit, load-weighted, rather
                # than losing the increment.
                lim = self.fallback_force_n
                keep = [c or (a > lim and b > lim) for c, a, b in zip(fit_contact, fz, prev_fz)]
                if self._gait_seen:
                    keep = [k and not ((lost is not None and lo) or (self.exclude_reflex and rx))
                            for k, lo, rx in zip(keep, self.lost, self.in_reflex)]
                fit_contact = keep
                if prev_c is not None:
                    self.stage1.prev_contact = [pc or (b > lim and k) for pc, b, k in zip(prev_c, prev_fz, keep)]
        self._adapt(t, feet, fit_contact)
        load = None
        if self.full_weight_force_n > 0.0:
            inv = 1.0 / self.full_weight_force_n
            prev = self._fz_prev if self._fz_prev is not None else fz
            # NaN (singular leg) never has contact, so its weight is never used; min(1, min(a, b) * inv) with
            # conditionals, the same values as the builtin (NaN included) at a third of its cost
            low = [b if b < a else a for a, b in zip(fz, prev)]
            load = [x * inv if x * inv < 1.0 else 1.0 for x in low]
        self._fz_prev = fz
        s1 = self.stage1.step(t, feet, fit_contact, shift, load)
        if self.bridged_statuses or self.bridge_lost_leg:
            s1 = self._bridge(t, dt, s1)
        meas = self.stage2.measure(forces, self.contact.state, lost)    # state: ``contact`` as an array
        if meas is not None and self.exclude_reflex and self._gait_seen and any(
                rx and f > self.stage2.support_force_n for rx, f in zip(self.in_reflex, fz)):
            meas = None                          # a reflex leg pushing on an obstacle: not gravity

        if not self.initialised and meas is not None:
            # Start frame = gravity-aligned body frame at the start: average the first torque tilts.
            first = self._up_guess is None and self.leg_gravity is not None
            self._up_guess = meas[2] / np.linalg.norm(meas[2])
            if not first:    # the first (uncompensated) one only starts the fixed-point iteration
                self._init_force += meas[2]
                self._init_n += 1
            if self._init_n >= self.init_samples:
                beta, gamma = tilt_from_force(self._init_force / self._init_n)
                for attr in ('R', 'R1'):
                    yaw = euler_zyx(getattr(self, attr))[0]
                    setattr(self, attr, rot_z(yaw) @ rot_tilt(beta, gamma))
                self.initialised = True

        # Stage 1 alone, the fused pose (eq. 6.22-6.27) with the filter, the covariances, the twist and the
        # arrays of the estimate: one compiled call (stage3.fuse_increment), the state updated in place.
        arrays = np.empty(ESTIMATE_SIZE)
        has_meas = meas is not None
        fuse_increment(self._state, self.filter.P, self._fusion_coeffs, s1.R_f, s1.t_f, has_meas, self.initialised,
                       meas[0] if has_meas else 0.0, meas[1] if has_meas else 0.0, s1.applied, s1.n_used, s1.rms_m,
                       dt if dt is not None else 0.0, arrays)
        self._n_updates += 1
        if self._n_updates % _ORTHONORMALIZE_EVERY == 0:
            self.R, self.R1 = orthonormalize(self.R), orthonormalize(self.R1)
        return self._estimate(t, s1, fit_contact, reinit, meas, arrays)

    def _rolling_correction(self, q, dq):
        """Per-foot shift that pairs the material contact point of each spherical foot over one step.

        The FK point is the centre of the foot sphere (radius r). A foot that rolls without slipping moves its
        centre although its contact point stays put ("rolling ground contacts", sec. 6.2.1): with the distal
        link turning by dtheta (base_link) the contact point at t-1 (centre - r up) is at centre_t - r up -
        r dtheta x up at t. The common -r up cancels in the fit; the rest is returned (6, 3).
        Distal link rotation in frame 0 of each leg: about z0 by dth1 and about the leg-plane normal
        (sin th1, -cos th1, 0) by d(th2 + 2 th3) (medial and distal joints coupled 1:1).
        The update computes the same inside ``LegKernel.compute``; this is the stand-alone form.
        """
        q = np.asarray(q, float)
        q_prev = q - np.asarray(dq, float)
        zeros = [(0.0, 0.0, 0.0)] * 6
        _, _, shift = self._kernel.compute(q.tolist(), zeros, None, q_prev.tolist(), self.R[2, :].tolist(),
                                           self.rolling_radius)
        return np.array(shift) if shift is not None else np.zeros((6, 3))   # radius 0: point feet

    def _estimate(self, t, s1, contact, reinit, meas=None, buf=None) -> OdometryEstimate:
        # Every array of the estimate is a view into its own buffer (ESTIMATE_SIZE,) that one compiled call fills
        # (stage3.estimate_fill, layout beside it; in the update, fuse_increment has done it), made when read.
        if buf is None:
            buf = np.empty(ESTIMATE_SIZE)
            estimate_fill(self._state, self.filter.P, meas is not None, meas[0] if meas is not None else 0.0,
                          meas[1] if meas is not None else 0.0, buf)
        now = t if math.isfinite(t) else (self.last_stamp or 0.0)
        in_window = self.stage1.discards_in_window(now)
        too_many = in_window > self.stage1.invalid_after_discards
        if too_many:
            status = (f'invalid: {in_window} increments discarded in the last '
                      f'{self.stage1.invalid_window_s:g} s (slip or < 3 feet in contact)')
        elif not self.initialised:
            status = 'initialising'
        else:
            status = 'ok'
        # ``contact`` is this update's own list (or array), never changed afterwards
        est = OdometryEstimate(t, buf, contact, s1, status == 'ok', self.stage1.discarded_total, reinit, in_window,
                               status, self.mode)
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
    odo._estimate(0.0, None, [False] * 6, False)      # the path without an update (rejected first sample)
