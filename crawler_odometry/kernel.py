"""Per-update leg kinematics of the odometry: one compiled pass over the six legs (numba, ``NUMBA_DISABLE_JIT=1``
runs the same code as Python).

The estimator needs, every 1 kHz sample, the foot positions (FK, eq. 3.6), the foot forces f = -(J^T)^-1 tau
(eq. 6.12/6.13, after subtracting the torques carrying the leg links, ``stage2.LegGravity``) and the rolling
shift of the spherical feet. All of it shares the same sines/cosines per leg and uses closed forms:

- FK of one leg and the force solve J^T f = -tau in its frame 0 are the shared ``crawler_description.fast``
  device functions (``foot_and_planar_at``, ``foot_force_planar``: one FK, one Jacobian in the stack); a singular
  leg (fully extended/folded) gives a NaN row like ``RobotModel.foot_forces``;
- this module adds the link-gravity torques (world up mapped into frame 0 with M = R_body_B R_B0) and the
  rolling-foot shift.

``odometry_step`` below is one whole ``LegOdometry.update`` as one compiled call: leg terms -> contacts and the
fit's stance feet -> stage 1 (sec. 6.2.1) -> stage 2 (sec. 6.2.2) -> stage 3 (sec. 6.2.3), each the stage's own
kernel on the arrays that stage owns. Entering a numba function costs about a microsecond of argument unboxing,
as much as a stage's work, so the update enters once; it returns to Python only where Python acts (the
parameter-set switch, the start frame).

Results equal the numpy implementation up to rounding (checked by tests/test_odometry_equivalence.py).
"""
import math

import numpy as np

from crawler_description.fast import foot_and_planar_at, foot_force_planar, foot_force_planar_at_point
from crawler_description.jit import njit

from .contact import contact_hysteresis, flat_distal_links
from .stage1 import (_ACCEPTED_SLIP, _DISCARDED, _INSUFFICIENT, S1_HAVE_PREVIOUS, S1_PREVIOUS_BUFFER,
                     agreeing_feet_translation_into, agreeing_subset_fit_into, stage1_step, two_foot_fit_into)
from .stage2 import SUPPORT_FORCE_N, WEIGHT_N, force_ratio, support_tilt
from .stage3 import ESTIMATE_SIZE, fuse_increment


# The constants of ``leg_terms`` as one array (one argument): frame0_to_body (6, 3, 3), hips (6, 3), lengths (3,),
# the link-gravity lever arms (3,), the foot radius.
_GEOMETRY_SIZE = 54 + 18 + 3 + 3 + 1


@njit
def leg_terms(geometry, q, tau, up_gravity, q_prev, up_roll, gravity, roll, out, qd, qd_prev, inertia_per_dt,
              force_radius):
    """Six legs at joint angles ``q`` and torques ``tau`` (6, 3) -> out[0] feet, out[1] forces, out[2] shift,
    out[3] the support forces of the gravity vector (stage 2), each (6, 3) in base_link. ``geometry``: see ``_GEOMETRY_SIZE``. ``gravity``: subtract the link-gravity
    torques for world up ``up_gravity`` (3,) with the mass-weighted lever arms (``LegGravity.A``); ``roll``: the rolling
    shift -r (w x up_roll) of each foot from the distal-link rotation w since ``q_prev``
    (``LegOdometry._rolling_correction``), else 0.
    ``inertia_per_dt`` > 0 (drive inertia / dt): the support forces without the torque accelerating the drives,
    inertia x (qd - qd_prev) / dt (joint velocities (6, 3); a non-finite one adds nothing); ``force_radius`` > 0:
    with the force at the contact point of the spherical foot, this radius from the centre against ``up_roll``
    (``foot_force_planar_at_point``), not at the centre. The contact detector and the fit weights keep the forces
    of out[1] (their thresholds were chosen on them); with neither correction out[3] = out[1]."""
    frame0_to_body, hips = geometry[0:54].reshape((6, 3, 3)), geometry[54:72].reshape((6, 3))
    lengths, radius = geometry[72:75], geometry[78]
    feet, forces, shift, support = out[0], out[1], out[2], out[3]
    A0, A1, A2 = geometry[75], geometry[76], geometry[77]
    A2c = A2 * 2.0
    ux, uy, uz = up_gravity[0], up_gravity[1], up_gravity[2]
    rx, ry, rz = up_roll[0], up_roll[1], up_roll[2]
    for i in range(6):
        t1, t2, t3 = q[i, 0], q[i, 1], q[i, 2]
        r = foot_and_planar_at(frame0_to_body, hips, lengths, i, t1, t2, t3)
        feet[i, 0], feet[i, 1], feet[i, 2] = r[0], r[1], r[2]
        c1, s1, cA, sA, cB, sB, cC, sC, X, Z = r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11], r[12]
        M = frame0_to_body[i]
        tx, ty, tz = tau[i, 0], tau[i, 1], tau[i, 2]
        if gravity:
            # Torques holding the links against gravity (stage2.LegGravity.torques), world up in frame 0.
            v0 = M[0, 0] * ux + M[1, 0] * uy + M[2, 0] * uz
            v1 = M[0, 1] * ux + M[1, 1] * uy + M[2, 1] * uz
            v2 = M[0, 2] * ux + M[1, 2] * uy + M[2, 2] * uz
            Xg = cA * A0 + cB * A1 + cC * A2
            dX2 = -(sA * A0 + sB * A1 + sC * A2)
            dX3g = -(sB * A1 + sC * A2c)
            dZ3g = cB * A1 + cC * A2c
            tx -= -s1 * Xg * v0 + c1 * Xg * v1
            ty -= c1 * dX2 * v0 + s1 * dX2 * v1 + Xg * v2
            tz -= c1 * dX3g * v0 + s1 * dX3g * v1 + dZ3g * v2
        f = foot_force_planar(frame0_to_body, lengths, i, c1, s1, cB, sB, cC, sC, X, Z, tx, ty, tz)
        forces[i, 0], forces[i, 1], forces[i, 2] = f[0], f[1], f[2]
        if inertia_per_dt > 0.0 or force_radius > 0.0:
            if inertia_per_dt > 0.0:
                # the measured torque also accelerates the drives' reflected inertia: not a foot force
                a0, a1, a2 = qd[i, 0] - qd_prev[i, 0], qd[i, 1] - qd_prev[i, 1], qd[i, 2] - qd_prev[i, 2]
                if math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2):
                    tx -= inertia_per_dt * a0
                    ty -= inertia_per_dt * a1
                    tz -= inertia_per_dt * a2
            dX = dT = dZ = 0.0
            if force_radius > 0.0:
                # contact point = centre - r n, n = the ground normal in frame 0 split radial / tangential / z0
                n0 = M[0, 0] * rx + M[1, 0] * ry + M[2, 0] * rz
                n1 = M[0, 1] * rx + M[1, 1] * ry + M[2, 1] * rz
                n2 = M[0, 2] * rx + M[1, 2] * ry + M[2, 2] * rz
                dX = -force_radius * (c1 * n0 + s1 * n1)
                dT = -force_radius * (c1 * n1 - s1 * n0)
                dZ = -force_radius * n2
            f = foot_force_planar_at_point(frame0_to_body, lengths, i, c1, s1, cB, sB, cC, sC, X, Z, dX, dT, dZ,
                                           tx, ty, tz)
        support[i, 0], support[i, 1], support[i, 2] = f[0], f[1], f[2]
        if roll:
            d23 = (t2 - q_prev[i, 1]) + 2.0 * (t3 - q_prev[i, 2])
            w0x, w0y, w0z = s1 * d23, -c1 * d23, t1 - q_prev[i, 0]
            wx = M[0, 0] * w0x + M[0, 1] * w0y + M[0, 2] * w0z
            wy = M[1, 0] * w0x + M[1, 1] * w0y + M[1, 2] * w0z
            wz = M[2, 0] * w0x + M[2, 1] * w0y + M[2, 2] * w0z
            # -r (w x up)
            shift[i, 0] = -radius * (wy * rz - wz * ry)
            shift[i, 1] = -radius * (wz * rx - wx * rz)
            shift[i, 2] = -radius * (wx * ry - wy * rx)
        else:
            shift[i, 0] = shift[i, 1] = shift[i, 2] = 0.0


@njit
def finite_joints(q, tau):
    """True when every joint angle and torque ((6, 3) arrays) is finite."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not (math.isfinite(q[i, j]) and math.isfinite(tau[i, j])):
                return False
    return True


_NO_UP = np.zeros(3)


class LegKernel:
    """``leg_terms`` of one robot model: its ``geometry`` (with the foot radius) and output arrays ``out`` (feet,
    forces, shift), reused by every call (the estimator's compiled update runs ``leg_terms`` on the same)."""

    def __init__(self, model, gravity_coeffs=None, radius=0.0):
        """``gravity_coeffs``: ``LegGravity.A`` (mass-weighted lever arms times g) or None (no compensation);
        ``radius``: of the spherical feet for the rolling shift (0: point feet)."""
        g = model.geometry
        self.has_gravity = gravity_coeffs is not None
        self.A = np.array(gravity_coeffs if gravity_coeffs is not None else (0.0, 0.0, 0.0), float)
        self.geometry = np.concatenate([g.frame0_to_body.ravel(), g.hips.ravel(), g.lengths, self.A, [radius]])
        assert self.geometry.shape == (_GEOMETRY_SIZE,)
        self.out = np.zeros((4, 6, 3))
        self.feet, self.forces, self.shift, self.support = self.out

    def compute_arrays(self, q, tau, up_gravity=None, q_prev=None, up_roll=None, radius=0.0, force_radius=0.0,
                       qd=None, qd_prev=None, inertia_per_dt=0.0):
        """q, tau: (6, 3) float arrays; up_gravity, up_roll: (3,) arrays or None -> (feet, forces, shifted)
        as this kernel's own (6, 3) arrays, overwritten by the next call (copy what you keep); ``shifted``:
        whether ``self.shift`` holds a rolling shift (else it is zero). ``self.support``: stage 2's support
        forces (``leg_terms``), with the force at the contact point ``force_radius`` from the foot centre against
        ``up_roll`` and without inertia_per_dt x (qd - qd_prev) when those are given (else = forces)."""
        gravity = self.has_gravity and up_gravity is not None
        roll = q_prev is not None and up_roll is not None and radius > 0.0
        normal = up_roll is not None and (roll or force_radius > 0.0)
        inertia = qd is not None and qd_prev is not None and inertia_per_dt > 0.0
        geometry = self.geometry
        geometry[-1] = radius
        leg_terms(geometry, q, tau, up_gravity if gravity else _NO_UP, q_prev if roll else q,
                  up_roll if normal else _NO_UP, gravity, roll, self.out, qd if inertia else q,
                  qd_prev if inertia else q, inertia_per_dt if inertia else 0.0, force_radius if normal else 0.0)
        return self.feet, self.forces, roll

    def compute(self, q, tau, up_gravity=None, q_prev=None, up_roll=None, radius=0.0):
        """q, tau: 6 rows of 3 floats (lists or arrays). -> (feet, forces, shift) as lists of 6 (x, y, z) rows.

        feet, forces in base_link (forces from tau minus the link-gravity torques for world-up ``up_gravity`` in
        base_link, if given and the kernel has gravity coefficients).
        shift: None, or the rolling shift of each foot (``LegOdometry._rolling_correction``) when ``q_prev``,
        ``up_roll`` (world up used for the contact point) and ``radius`` > 0 are given.
        """
        def arr(x, shape):
            return None if x is None else np.ascontiguousarray(np.asarray(x, float).reshape(shape))
        feet, forces, roll = self.compute_arrays(arr(q, (6, 3)), arr(tau, (6, 3)), arr(up_gravity, 3),
                                                 arr(q_prev, (6, 3)), arr(up_roll, 3), radius)
        return ([tuple(r) for r in feet.tolist()], [tuple(r) for r in forces.tolist()],
                [tuple(r) for r in self.shift.tolist()] if roll else None)


# Where an update starts, and how it ended.
LEGS, STAGE1, STAGE3 = range(3)
DONE, REJECTED, STOPPED_ADAPT, STOPPED_INIT = range(4)
# inputs (float): the stamp, the time since the previous sample (0: none), stop after the leg terms
IN_T, IN_DT, IN_STOP_AFTER_LEGS = range(3)
INPUT_COUNT = 3
# settings (float, 0/1 for switches) of the parameter set in use
(SET_EXCLUDE_LOST, SET_EXCLUDE_REFLEX, SET_EXCLUDE_SWING, SET_LEG_GRAVITY, SET_FALLBACK_FORCE_N,
 SET_FULL_WEIGHT_FORCE_N, SET_BRIDGE_INSUFFICIENT, SET_BRIDGE_DISCARDED, SET_BRIDGE_LOST_LEG, SET_BRIDGE_MAX_S,
 SET_BRIDGE_TIME_CONSTANT_S, SET_BRIDGE_NEEDS_LOST_LEG, SET_TWO_FOOT_LOST_LEG, SET_AGREEING_FEET_LOST_LEG,
 SET_LOST_LEG_VERTICAL_FROM_BRIDGE, SET_DRIVE_INERTIA_KGM2, SET_FORCE_RADIUS_M,
 SET_QP_NEGLECTED_NEEDS_LOST_LEG, SET_DISCARDED_AGREEMENT_M) = range(19)
SETTING_COUNT = 19
# leg flags (rows of (FLAG_ROWS, 6) bool): the walking layer's gait_state, the fit's stance feet, and the legs
# whose distal link lies too flat for a point foot (``contact.flat_distal_links``)
FLAG_LOST, FLAG_SWING, FLAG_REFLEX, FLAG_FIT, FLAG_FLAT_DISTAL = range(5)
FLAG_ROWS = 5
# leg values (rows of (VALUE_ROWS, 6) float): the previous support forces f_z, the load weights
VALUE_FZ_PREVIOUS, VALUE_LOAD = range(2)
VALUE_ROWS = 2
# vectors (rows of (VECTOR_ROWS, 3) float): the ground normal, the up guess before the start frame, the bridging
# velocity, the measured total support force
VECTOR_NORMAL, VECTOR_UP_GUESS, VECTOR_BRIDGE, VECTOR_FORCE = range(4)
VECTOR_ROWS = 4
# scalars (float): stamp of the last applied increment, stage-1 rms, the measured pitch and roll
SCALAR_LAST_APPLIED_S, SCALAR_RMS, SCALAR_BETA, SCALAR_GAMMA = range(4)
SCALAR_COUNT = 4
# record (int): the state between updates, then what this update found
(REC_HAVE_Q_PREVIOUS, REC_HAVE_FZ_PREVIOUS, REC_HAVE_NORMAL, REC_HAVE_UP_GUESS, REC_INITIALISED, REC_GAIT_SEEN,
 REC_BRIDGED, REC_LOAD_WEIGHTS, REC_STAGE1_CODE, REC_STAGE1_N, REC_STAGE1_DROPPED, REC_HAS_MEASUREMENT,
 REC_HAVE_QD_PREVIOUS) = range(13)
RECORD_COUNT = 13
# The buffer of one estimate: stage3.estimate_fill's arrays, then the fit's stance feet (6, 1.0 = contact) and
# stage 1's status code, rms and dropped leg (-1: none).
ESTIMATE_CONTACT = ESTIMATE_SIZE
ESTIMATE_STAGE1_CODE, ESTIMATE_STAGE1_RMS, ESTIMATE_STAGE1_DROPPED = ESTIMATE_SIZE + 6, ESTIMATE_SIZE + 7, ESTIMATE_SIZE + 8
ESTIMATE_BUFFER_SIZE = ESTIMATE_SIZE + 9


@njit
def fit_stance_feet(contact, fz, fz_previous, have_previous_fz, flags, gait_seen, exclude_lost, exclude_reflex,
                    exclude_swing, fallback_force_n, min_contacts, prev_contact, have_prev_contact):
    """The stance feet of the stage-1 fit into ``flags[FLAG_FIT]`` (sec. 6.3.2): the contact state without the legs
    the walking layer reports lost, in a search/elevator reflex or swinging (as configured), and without the legs
    whose distal link lies too flat (``flags[FLAG_FLAT_DISTAL]``: the link's side may carry the load, the foot
    centre is no fixed point). With too few of them at both steps (a foot loading or unloading below the
    thresholds) the feet carrying more than the fallback force at both steps join (load-weighted later) rather
    than losing the increment, also in ``prev_contact``; never the flat ones."""
    fit, lost, swing, reflex = flags[FLAG_FIT], flags[FLAG_LOST], flags[FLAG_SWING], flags[FLAG_REFLEX]
    flat = flags[FLAG_FLAT_DISTAL]
    for i in range(6):
        fit[i] = contact[i] and not flat[i] and not (gait_seen and ((exclude_lost and lost[i])
                                                                    or (exclude_reflex and reflex[i])
                                                                    or (exclude_swing and swing[i])))
    if not (fallback_force_n > 0.0 and have_previous_fz):
        return
    both = 0
    for i in range(6):
        if fit[i] and prev_contact[i]:
            both += 1
    if have_prev_contact and both >= min_contacts:
        return
    lim = fallback_force_n
    for i in range(6):
        keep = fit[i] or (fz[i] > lim and fz_previous[i] > lim and not flat[i])
        if gait_seen:
            keep = keep and not ((exclude_lost and lost[i]) or (exclude_reflex and reflex[i]))
        fit[i] = keep
        if have_prev_contact:
            prev_contact[i] = prev_contact[i] or (fz_previous[i] > lim and keep)


@njit
def _any(flags):
    for i in range(flags.shape[0]):
        if flags[i]:
            return True
    return False


@njit
def bridge_increment(code, t, dt, t_f, lost, settings, vectors, scalars, record):
    """``LegOdometry._bridge``: an increment lost for want of stance feet (or discarded) is replaced by the body's
    recent mean velocity (a low-pass of the applied increments) times dt, for at most ``bridge_max_s`` after the
    last applied one; the status stays (the increment still counts as neglected). With
    ``bridge_insufficient_needs_lost_leg`` an increment lost for want of stance feet is bridged only while the
    walking layer reports a leg lost (with six legs such a moment is a loading transient in which the body may
    sway back). t_f (3,) in place."""
    v = vectors[VECTOR_BRIDGE]
    if code <= _ACCEPTED_SLIP:
        if dt > 0.0:
            a = dt / (settings[SET_BRIDGE_TIME_CONSTANT_S] + dt)
            for k in range(3):
                v[k] = v[k] + a * (-t_f[k] / dt - v[k])
        scalars[SCALAR_LAST_APPLIED_S] = t
        return
    any_lost = _any(lost)
    bridged = ((code == _INSUFFICIENT and settings[SET_BRIDGE_INSUFFICIENT] != 0.0
                and (any_lost or settings[SET_BRIDGE_NEEDS_LOST_LEG] == 0.0))
               or (code == _DISCARDED and (settings[SET_BRIDGE_DISCARDED] != 0.0
                                           or (settings[SET_BRIDGE_LOST_LEG] != 0.0 and any_lost))))
    if not bridged or dt <= 0.0 or t - scalars[SCALAR_LAST_APPLIED_S] > settings[SET_BRIDGE_MAX_S]:
        return
    record[REC_BRIDGED] += 1
    for k in range(3):
        t_f[k] = -v[k] * dt


@njit
def odometry_step(from_stage, inputs, q, tau, geometry, legs, q_previous, qd, qd_previous, values, flags, vectors,
                  scalars, record,
                  settings, contact_thresholds, contact_state,
                  s1_limits, s1_feet, s1_record, s1_prev_contact, R_f, t_f, s1_fit_feet, s1_weights, s1_rolling,
                  s2_params, state, P, fusion, out):
    """One update of the leg odometry from ``from_stage`` (LEGS, STAGE1, STAGE3) to the end (DONE) or to where
    Python acts: REJECTED (a non-finite joint value: nothing changed), STOPPED_ADAPT (after the leg terms, when
    ``inputs[IN_STOP_AFTER_LEGS]``: the parameter-set switch), STOPPED_INIT (a tilt measured before the start
    frame). ``q``, ``tau``, ``qd`` (6, 3) the sample (``qd_previous``: the velocities of the last one); the other
    arrays are the estimator's (``legs``: feet, forces, rolling shift, support forces (4, 6, 3); ``geometry``: its LegKernel's;
    the layouts above), the stages' (s1_: ``Stage1``, s2_: ``Stage2.params``, the contact detector's)
    and stage 3's (``state``, ``P``, ``fusion``: ``fuse_increment``); ``out`` (ESTIMATE_BUFFER_SIZE,) the
    estimate."""
    t, dt = inputs[IN_T], inputs[IN_DT]
    feet, forces, shift, support = legs[0], legs[1], legs[2], legs[3]
    fit, lost, reflex = flags[FLAG_FIT], flags[FLAG_LOST], flags[FLAG_REFLEX]
    gait_seen = record[REC_GAIT_SEEN] != 0
    exclude_lost, exclude_reflex = settings[SET_EXCLUDE_LOST] != 0.0, settings[SET_EXCLUDE_REFLEX] != 0.0
    if from_stage <= LEGS:
        if not finite_joints(q, tau):
            return REJECTED
        # Leg terms: FK, rolling shift, link-gravity-compensated foot forces (eq. 3.6, 6.12/6.13).
        up_R = state[6:9]                      # the last row of R: world up in base_link
        # the contact point of a rolling spherical foot lies along the ground's normal (a slope tilts it)
        up_roll = vectors[VECTOR_NORMAL] if record[REC_HAVE_NORMAL] != 0 else up_R
        # world up for the link gravity: the estimate once initialised; before, the direction of the last total
        # support force (a fixed-point iteration over the init samples; first sample: no compensation)
        initialised = record[REC_INITIALISED] != 0
        gravity = settings[SET_LEG_GRAVITY] != 0.0 and (initialised or record[REC_HAVE_UP_GUESS] != 0)
        up_gravity = up_R if initialised else vectors[VECTOR_UP_GUESS]
        roll = geometry[_GEOMETRY_SIZE - 1] > 0.0 and record[REC_HAVE_Q_PREVIOUS] != 0
        # drive inertia: the joint accelerations from the velocities of consecutive samples
        inertia_per_dt = (settings[SET_DRIVE_INERTIA_KGM2] / dt
                          if dt > 0.0 and record[REC_HAVE_QD_PREVIOUS] != 0 else 0.0)
        leg_terms(geometry, q, tau, up_gravity, q_previous if roll else q, up_roll, gravity, roll, legs, qd,
                  qd_previous, inertia_per_dt, settings[SET_FORCE_RADIUS_M])
        q_previous[:, :] = q
        qd_previous[:, :] = qd
        record[REC_HAVE_Q_PREVIOUS] = 1
        record[REC_HAVE_QD_PREVIOUS] = 1
        # Contacts (sec. 6.3.2) and the fit's stance feet.
        contact_hysteresis(forces, contact_thresholds, contact_state)
        flat_distal_links(geometry[0:54].reshape((6, 3, 3)), q, up_roll, contact_thresholds, flags[FLAG_FLAT_DISTAL])
        fz, fz_previous, load = forces[:, 2], values[VALUE_FZ_PREVIOUS], values[VALUE_LOAD]
        have_previous_fz = record[REC_HAVE_FZ_PREVIOUS] != 0
        fit_stance_feet(contact_state, fz, fz_previous, have_previous_fz, flags, gait_seen, exclude_lost,
                        exclude_reflex, settings[SET_EXCLUDE_SWING] != 0.0, settings[SET_FALLBACK_FORCE_N],
                        s1_limits[0], s1_prev_contact, s1_record[S1_HAVE_PREVIOUS] != 0)
        # Load weights: a foot carrying less than the full-weight force (at either step) weighs f_z / that force.
        # NaN (singular leg) never has contact, so its weight is never used.
        full = settings[SET_FULL_WEIGHT_FORCE_N]
        record[REC_LOAD_WEIGHTS] = 1 if full > 0.0 else 0     # this set's choice, also if the set switches now
        if full > 0.0:
            inv = 1.0 / full
            for i in range(6):
                a = fz[i]
                b = fz_previous[i] if have_previous_fz else a
                x = (b if b < a else a) * inv
                load[i] = x if x < 1.0 else 1.0
        fz_previous[:] = fz
        record[REC_HAVE_FZ_PREVIOUS] = 1
        if inputs[IN_STOP_AFTER_LEGS] != 0.0:
            return STOPPED_ADAPT
    if from_stage <= STAGE1:
        # Stage 1 (sec. 6.2.1): the slip-handled fit of the stance feet at t-1 and t, then bridging.
        code, rms, n, dropped = stage1_step(feet, shift, fit, values[VALUE_LOAD], record[REC_LOAD_WEIGHTS] != 0,
                                            s1_prev_contact, s1_feet, s1_record, s1_limits, R_f, t_f, s1_fit_feet,
                                            s1_weights, s1_rolling)
        # While a leg is lost the gait carries the body on two or three feet around the gap, and the increments
        # the fit cannot take are measured from the feet that remain, not bridged: two stance feet give their
        # increment (yaw and sway included), a discarded fit the translation of its feet that agree. The status
        # stays neglected.
        # With all legs walking, a discarded fit is redone from its feet that agree with each other (a foot sliding
        # on a step face or a stone changes its distances to all the others).
        measured = refit = False
        if code == _INSUFFICIENT or code == _DISCARDED:
            previous_feet = s1_feet[1 - s1_record[S1_PREVIOUS_BUFFER]]
            if code == _INSUFFICIENT and n == 2 and settings[SET_TWO_FOOT_LOST_LEG] != 0.0 and _any(lost):
                measured = two_foot_fit_into(previous_feet, s1_fit_feet, s1_weights, s1_limits[1], R_f, t_f)
            elif code == _DISCARDED and settings[SET_AGREEING_FEET_LOST_LEG] != 0.0 and _any(lost):
                measured = agreeing_feet_translation_into(previous_feet, s1_fit_feet, s1_weights, R_f, t_f)
            elif code == _DISCARDED and settings[SET_DISCARDED_AGREEMENT_M] > 0.0 and not _any(lost):
                refit = agreeing_subset_fit_into(previous_feet, s1_fit_feet, s1_weights,
                                                 settings[SET_DISCARDED_AGREEMENT_M], s1_limits[1], R_f, t_f) > 0
            if measured and settings[SET_LOST_LEG_VERTICAL_FROM_BRIDGE] != 0.0 and dt > 0.0:
                # the body tips over the remaining feet unseen (about the line through two of them; a limp leg
                # rocks it by ~6 deg), which moves it mostly up or down: the vertical part of a measured increment
                # (along world up, state[6:9] in base_link) is the bridge's
                up, v = state[6:9], vectors[VECTOR_BRIDGE]
                dz = 0.0
                for a in range(3):
                    dz += up[a] * (-v[a] * dt - t_f[a])
                for a in range(3):
                    t_f[a] += dz * up[a]
        if not (measured or refit) and (settings[SET_BRIDGE_INSUFFICIENT] != 0.0 or settings[SET_BRIDGE_DISCARDED] != 0.0
                             or settings[SET_BRIDGE_LOST_LEG] != 0.0):
            bridge_increment(code, t, dt, t_f, lost, settings, vectors, scalars, record)
        record[REC_STAGE1_CODE], record[REC_STAGE1_N], record[REC_STAGE1_DROPPED] = code, n, dropped
        scalars[SCALAR_RMS] = rms
        # Stage 2 (sec. 6.2.2): pitch and roll from the total support force; lost legs never enter it, and a
        # reflex leg pushing on an obstacle is not gravity.
        ok, beta, gamma, fx, fy, fz_total = support_tilt(support, contact_state, lost, exclude_lost, s2_params)
        if ok and exclude_reflex and gait_seen:
            for i in range(6):
                if reflex[i] and support[i, 2] > s2_params[SUPPORT_FORCE_N]:
                    ok = False
        record[REC_HAS_MEASUREMENT] = 1 if ok else 0
        scalars[SCALAR_BETA], scalars[SCALAR_GAMMA] = beta, gamma
        force = vectors[VECTOR_FORCE]
        force[0], force[1], force[2] = fx, fy, fz_total
        if ok and record[REC_INITIALISED] == 0:
            return STOPPED_INIT
    # Stage 3 (sec. 6.2.3, eq. 6.16-6.27): the filter, both poses, their covariances, the twist and the estimate.
    code = record[REC_STAGE1_CODE]
    has_meas = record[REC_HAS_MEASUREMENT] != 0
    applied = code <= _ACCEPTED_SLIP
    tilt_unseen = not applied
    if tilt_unseen and settings[SET_QP_NEGLECTED_NEEDS_LOST_LEG] != 0.0:
        # a neglected increment hides a tilt of the body where a lost leg leaves it unsupported on one side
        tilt_unseen = _any(lost)
    # the measurement's support force against the weight: it weighs the measurement (stage3.measurement_noise)
    force = vectors[VECTOR_FORCE]
    ratio = force_ratio(force[0], force[1], force[2], s2_params[WEIGHT_N])
    fuse_increment(state, P, fusion, R_f, t_f, has_meas, record[REC_INITIALISED] != 0, scalars[SCALAR_BETA],
                   scalars[SCALAR_GAMMA], applied, record[REC_STAGE1_N], scalars[SCALAR_RMS], dt,
                   out[:ESTIMATE_SIZE], tilt_unseen, ratio)
    for i in range(6):
        out[ESTIMATE_CONTACT + i] = 1.0 if fit[i] else 0.0
    out[ESTIMATE_STAGE1_CODE], out[ESTIMATE_STAGE1_RMS] = code, scalars[SCALAR_RMS]
    out[ESTIMATE_STAGE1_DROPPED] = record[REC_STAGE1_DROPPED]
    return DONE
