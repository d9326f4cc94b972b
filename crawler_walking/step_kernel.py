"""One control step of the walking layer as one compiled call: the thesis pipeline of ``WalkingController.step``.

sense (failure detection, torque-based contacts, sec. 4.4) -> reflexes (stretch, search, elevator, sec. 4.4) ->
coordination (Cruse rules + mechanism 0, sec. 4.2/4.3/5.2) -> leg history -> foot targets + reflex offsets ->
one IK (sec. 3.3) -> joint command.

Each stage is the stage's own kernel (``failure_step``, ``contact_step``, ``reflex_step``, ``gait_step``,
``leg_history_step``, ``ik_body``), called here on the state arrays its Python object owns; this module adds only
the wiring between them. Entering a numba function costs a few microseconds of argument unboxing, about as much as
a stage's work, so the six stages are entered once per step instead of once each.

The step returns to Python where Python must act before the next stage (``STOPPED_*``): legs newly declared
failed (the leg-loss switch rewires the coordinator), reflex requests the coordinator must see first (a body
raise). Python then resumes the step at the next stage
(``from_stage``). ``NUMBA_DISABLE_JIT=1`` runs the same functions as Python.
"""
import math

import numpy as np

from crawler_description.fast import foot_and_planar_at, ik_body, jacobian_frame0
from crawler_description.jit import njit
from crawler_msgs_py.layout import MAX_ABS_TORQUE_FF_NM, STANCE, SWING

from . import gait_kernel as K
from .contact import contact_step
from .failure_detection import failure_step
from .posture import S_UP, posture_step
from .reflexes import SEARCH_FAILED, reflex_step
from .trajectory import stance_velocity_at, swing_progress_xy_at

# stages (where a step starts) and the codes of where it stopped
SENSE, REFLEXES, COORDINATION, COMMAND = range(4)
DONE, STOPPED_DETECTED, STOPPED_REFLEX_REQUEST = range(3)
# inputs (float): time, dt, the applied command, external central stop, body raise applied, posture on,
# failure detection on, stop after the detector (Python acts on the command timeout before the contacts),
# a command answered the previous sample
(IN_T, IN_DT, IN_VX, IN_VY, IN_WZ, IN_EXTERNAL_STOP, IN_BODY_RAISE_APPLIED, IN_POSTURE, IN_DETECTION,
 IN_STOP_AFTER_SENSE, IN_HAVE_COMMAND) = range(11)
INPUT_COUNT = 11
# the controller's rows (6, 3) and flags (6,) between steps
ROW_MEASURED_Q, ROW_LAST_FEET, ROW_Q_PREVIOUS, ROW_TARGETS = range(4)
CONTROLLER_ROWS = 4
ROW_SUPPORT, ROW_REACHABLE = range(2)
# step record (int): what the step found, and the state between steps
(REC_DETECTED, REC_REFLEX_EVENTS, REC_REFLEX_CENTRAL_STOP, REC_CENTRAL_STOP, REC_HAVE_PREVIOUS,
 REC_HAVE_Q_PREVIOUS, REC_HAVE_LAST_FEET) = range(7)
RECORD_COUNT = 7
# previous step's gait as the reflexes read it: foot targets, AEP targets (base_link), swing progress, waiting;
# and each leg's weight in the stance-load distribution, whether it has taken up its share since touch-down, and
# how long it has waited for support at the end of its swing (``stance_load_torques``)
PREV_TARGET, PREV_AEP, PREV_PROGRESS, PREV_WAITING, PREV_LOAD_WEIGHT, PREV_LOAD_TAKEN, PREV_LOAD_WAITED_S = (
    0, 3, 6, 7, 8, 9, 10)
PREVIOUS_COLUMNS = 11
# the parameter vector of ``stance_load_torques``: share of the body weight fed forward (0 = off), the body weight
# (N), the time a leg's weight in the distribution takes to rise from 0 to 1 after touch-down (s)
LOAD_SHARE, LOAD_WEIGHT_N, LOAD_RAMP_S = range(3)
LOAD_PARAMETER_COUNT = 3
MIN_LOADED_WEIGHT = 3.0   # the full body weight is fed forward once the legs' weights add up to this (3 feet)
JOINT_SPEED_LIMIT_RAD_S = 6.0          # feed-forward joint velocity of the command, clipped


@njit
def command_step(frame0_to_body, hips, lengths, limits, feet, offset, dt, rows, flags, record, gains, command):
    """One IK of the foot targets plus their offsets (6, 3) -> the joint command ``command`` (5, 6, 3) in the
    order of COMMAND_FIELDS: joint targets, their rate as feed-forward velocity (clipped to the joint speed limit;
    0 in the first step), the joint ``gains`` (2, 6, 3) (stiffness, damping); the feed-forward torque
    ``command[4]`` is ``stance_load_torques``'s; whether the IK reached each target into
    ``flags[ROW_REACHABLE]``. ``rows``, ``flags``: the controller's arrays (``walking_step``)."""
    q = command[0:1]
    qd = command[1]
    targets = rows[ROW_TARGETS:ROW_TARGETS + 1]
    q_previous = rows[ROW_Q_PREVIOUS]
    reachable = flags[ROW_REACHABLE:ROW_REACHABLE + 1]
    for i in range(6):
        for k in range(3):
            targets[0, i, k] = feet[i, k] + offset[i, k]
    ik_body(frame0_to_body, hips, lengths, limits, targets, q, reachable)
    have_previous = record[REC_HAVE_Q_PREVIOUS] != 0
    for i in range(6):
        for k in range(3):
            v = 0.0
            if have_previous:
                v = (q[0, i, k] - q_previous[i, k]) / dt
                if v < -JOINT_SPEED_LIMIT_RAD_S:
                    v = -JOINT_SPEED_LIMIT_RAD_S
                elif v > JOINT_SPEED_LIMIT_RAD_S:
                    v = JOINT_SPEED_LIMIT_RAD_S
            qd[i, k] = v
            q_previous[i, k] = q[0, i, k]
            command[2, i, k] = gains[0, i, k]
            command[3, i, k] = gains[1, i, k]
    record[REC_HAVE_Q_PREVIOUS] = 1


@njit
def balanced_forces(feet, weights, weight, forces):
    """The foot forces ``forces`` (6,) along the up direction of least weighted norm, sum F_i^2 / w_i, that carry
    ``weight`` and balance it about the body's centre of mass (the origin) over the feet ``feet`` (6, >= 2), their
    coordinates in a plane across the up direction:
    F = W A^T (A W A^T)^-1 b with rows (1, x_i, y_i) of A, over the legs of ``weights`` (6,) > 0. No foot can
    pull, so a leg the balance would give a pulling force is left out and the rest solved again (the least-norm
    forces over the remaining feet); clipping it to 0 instead left the others' forces, up to 1.4 x the weight in
    total on the 8 cm step up, which lifted the body and pitched it up (15.8 deg against 12.7 without the
    feed-forward). With fewer than three feet well off one line left, or the centre of mass outside the remaining
    feet, the weight is shared in proportion to the weights: it sums to the weight but cannot balance it."""
    active = np.empty(6)
    total = 0.0
    for i in range(6):
        active[i] = weights[i]
        total += weights[i]
    A = np.zeros((3, 3))
    for _ in range(6):
        A[:, :] = 0.0
        for i in range(6):
            w, x, y = active[i], feet[i, 0], feet[i, 1]
            A[0, 0] += w
            A[0, 1] += w * x
            A[0, 2] += w * y
            A[1, 1] += w * x * x
            A[1, 2] += w * x * y
            A[2, 2] += w * y * y
        A[1, 0], A[2, 0], A[2, 1] = A[0, 1], A[0, 2], A[1, 2]
        # A lam = (weight, 0, 0)
        det = (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
               + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
        if not (A[0, 0] > 0.0 and abs(det) > 1e-6 * A[0, 0] * A[1, 1] * A[2, 2]):
            break
        lam0 = weight * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) / det
        lam1 = weight * (A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]) / det
        lam2 = weight * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]) / det
        pulling = False
        for i in range(6):
            forces[i] = active[i] * (lam0 + lam1 * feet[i, 0] + lam2 * feet[i, 1])
            if active[i] > 0.0 and forces[i] < 0.0:
                pulling = True
        if not pulling:
            return
        for i in range(6):
            if forces[i] < 0.0:
                active[i] = 0.0
    for i in range(6):
        forces[i] = weight * weights[i] / total


@njit
def stance_load_torques(frame0_to_body, lengths, q, feet, up, phase, waiting, support, prm, weights, taken,
                        waited, dt, out):
    """Feed-forward joint torques (6, 3) into ``out`` that carry the static body weight on the stance feet
    (beyond the thesis): tau_ff = -J^T (F_i u) per leg, J the leg Jacobian (eq. 3.7) at the measured angles
    ``q`` in base_link, u the up direction ``up`` (3,) in base_link (posture control's filtered estimate from the
    summed support forces; base_link z when it is not a direction), F_i its share of ``prm[LOAD_SHARE]`` x the
    body weight. Without it the joint impedance
    carries the load by deflecting, deflection = K^-1 J^T F, and as J changes over the stance sweep so does the
    deflection: the stance feet move backwards relative to the body slower than commanded, more on the more loaded
    side (L3 lost, COG shift + stiffness x2, 30 mm/s: -28.1..-29.4 mm/s on the right against -29.2..-30.2 on the
    left, command -30, i.e. the whole -0.3 deg/s yaw drift, docs/leg_loss_study.md).

    Distribution: ``balanced_forces`` over the foot targets ``feet`` (6, 3) in the plane across u, the weight
    acting along u through the centre of mass (balanced over base_link x/y instead, the front legs of a body
    pitched nose-up on the 8 cm step got too much: max pitch 14.1 against 13.1 deg, docs/leg_loss_study.md).
    A leg's weight w_i (``weights`` (6,), state) is 0 in swing (a lifting foot is not pressed down) and rises to 1 over ``prm[LOAD_RAMP_S]`` from the start of its stance, or from the end of
    a swing that waits for support (``waiting`` (6,), safety value 1), so the load moves over smoothly at
    touch-down. The loaded legs no longer sag, so a swing ending on the stance plane meets the ground without
    the press that made its support detectable: the waiting leg's share presses it down (measured, L3 lost:
    without it the gait stalled with legs waiting, and in intact walking the stretch reflex fired 144 times in
    35 s instead of 8). Once taken up (``taken`` (6,), state) a weight falls at the same rate while its stance
    leg has no detected ``support`` (a foot in the air, e.g. a lifted robot) and rises again with it. The whole
    weight is fed forward only once the weights add up to ``MIN_LOADED_WEIGHT``. While a leg waits for support
    (``waited`` (6,), state: how long), the whole feed-forward fades out over the ramp time, so the body sags back as with the thesis'
    impedance until the foot finds the ground (L1 lost 3 s after the start, reflexes disabled: R3 waited in the
    air and mechanism 0 held its neighbours in a central stop until the recovery)."""
    share = prm[LOAD_SHARE]
    if share <= 0.0:
        for i in range(6):
            weights[i] = 0.0
            for k in range(3):
                out[i, k] = 0.0
        return
    ramp = prm[LOAD_RAMP_S]
    rate = 1.0 if ramp <= dt else dt / ramp
    total = 0.0
    for i in range(6):
        if phase[i] != STANCE and not (phase[i] == SWING and waiting[i] != 0.0):
            weights[i] = taken[i] = 0.0
        elif taken[i] == 0.0 or support[i]:
            weights[i] = min(1.0, weights[i] + rate)
            if weights[i] >= 1.0:
                taken[i] = 1.0
        else:
            weights[i] = max(0.0, weights[i] - rate)
        total += weights[i]
    longest_wait = 0.0
    for i in range(6):
        waited[i] = waited[i] + dt if phase[i] == SWING and waiting[i] != 0.0 else 0.0
        longest_wait = max(longest_wait, waited[i])
    fade = 1.0 - min(1.0, longest_wait / ramp) if ramp > dt else (0.0 if longest_wait > 0.0 else 1.0)
    weight = share * prm[LOAD_WEIGHT_N] * min(1.0, total / MIN_LOADED_WEIGHT) * fade
    # the up direction in base_link (posture control's filtered estimate from the support forces; base_link z
    # without one) and the feet in the plane across it: the weight acts along it through the centre of mass
    ux, uy, uz = up[0], up[1], up[2]
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    if not norm > 0.5:
        ux, uy, uz, norm = 0.0, 0.0, 1.0, 1.0
    ux, uy, uz = ux / norm, uy / norm, uz / norm
    ax, ay, az = 1.0 - ux * ux, -ux * uy, -ux * uz      # base_link x across up
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / norm, ay / norm, az / norm
    bx, by, bz = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
    across = np.empty((6, 2))
    for i in range(6):
        across[i, 0] = ax * feet[i, 0] + ay * feet[i, 1] + az * feet[i, 2]
        across[i, 1] = bx * feet[i, 0] + by * feet[i, 1] + bz * feet[i, 2]
    forces = np.zeros(6)
    if total > 0.0:
        balanced_forces(across, weights, weight, forces)
    J0 = np.empty((3, 3))
    for i in range(6):
        force = forces[i]
        if force == 0.0 or not (np.isfinite(q[i, 0]) and np.isfinite(q[i, 1]) and np.isfinite(q[i, 2])):
            for k in range(3):
                out[i, k] = 0.0
            continue
        jacobian_frame0(lengths, q[i, 0], q[i, 1], q[i, 2], J0)
        M = frame0_to_body[i]
        for k in range(3):
            # up times the base_link Jacobian M J0
            ju = 0.0
            for r in range(3):
                ju += (ux * M[0, r] + uy * M[1, r] + uz * M[2, r]) * J0[r, k]
            out[i, k] = min(max(-force * ju, -MAX_ABS_TORQUE_FF_NM), MAX_ABS_TORQUE_FF_NM)


@njit
def walking_step(from_stage, inputs, position, velocity, effort, answered,
                 frame0_to_body, hips, lengths, limits,
                 fd_prm, fd_legs, fd_codes, fd_failed, fd_rows, fd_scalars, fd_counts,
                 c_thresholds, c_joint_thresholds, c_rows, c_first, c_flags, c_prev_phase, c_quiet_t, c_results,
                 r_x, r_k, r_body_raise, r_prm, r_offset, r_pause, r_search_active, r_events,
                 h_liftoff, h_drift, h_stance_distance, h_recovering, h_phase, h_feet, h_has_feet, h_overlap, pairs,
                 g_prm, g_weights, g_adjacency, g_lost_mask, g_centres, g_legs, g_flags, g_body, g_stops, g_feet,
                 g_require, g_paused, p_prm, p_scalars, p_legs, p_out,
                 rows, flags, previous, record, gains, load_prm, command):
    """One step from ``from_stage`` (SENSE .. COMMAND) to the end or to the first point where Python must act;
    returns DONE or the STOPPED_* code. Arrays are the stages' state (prefix: fd_ failure detector, c_ contact,
    r_ reflexes, h_ leg history, g_ gait coordination, p_ posture control) and the controller's: ``answered`` (5, 6, 3) the command
    that answered the previous sample (used when ``inputs[IN_HAVE_COMMAND]``), ``rows`` (CONTROLLER_ROWS, 6, 3)
    (the angles the step used, the previous foot targets, the previous joint targets, IK scratch), ``flags``
    (2, 6) bool (the support the step used, IK reachable), ``previous`` (6, PREVIOUS_COLUMNS), ``record``
    (RECORD_COUNT,). Result: ``command`` (5, 6, 3) with the joint ``gains`` (2, 6, 3) (``command_step``) and the
    stance-load feed-forward of ``load_prm`` (LOAD_PARAMETER_COUNT,) (``stance_load_torques``)."""
    measured_q, last_feet, q_previous = rows[ROW_MEASURED_Q], rows[ROW_LAST_FEET], rows[ROW_Q_PREVIOUS]
    support = flags[ROW_SUPPORT]
    t, dt = inputs[IN_T], inputs[IN_DT]
    vx, vy, wz = inputs[IN_VX], inputs[IN_VY], inputs[IN_WZ]
    if from_stage <= SENSE:
        # failure detection on the sample and the command that answered the previous one
        record[REC_DETECTED] = 0
        if inputs[IN_DETECTION] != 0.0:
            n_new = failure_step(fd_prm, dt, t, position, velocity, effort, inputs[IN_HAVE_COMMAND] != 0.0,
                                 answered[0], answered[1], answered[2], answered[3], answered[4], g_lost_mask,
                                 fd_legs, fd_codes, fd_failed, fd_rows, fd_scalars, fd_counts)
            record[REC_DETECTED] = n_new
        if record[REC_DETECTED] != 0 or inputs[IN_STOP_AFTER_SENSE] != 0.0:
            return STOPPED_DETECTED
    if from_stage <= REFLEXES:
        # joint angles and torques; a leg with a non-finite angle keeps its last target and no torque
        tau = np.empty((6, 3))
        readable = np.ones(6, np.bool_)
        for i in range(6):
            for k in range(3):
                if not np.isfinite(position[i, k]):
                    readable[i] = False
            for k in range(3):
                if readable[i]:
                    measured_q[i, k], tau[i, k] = position[i, k], effort[i, k]
                else:
                    measured_q[i, k] = q_previous[i, k] if record[REC_HAVE_Q_PREVIOUS] != 0 else 0.0
                    tau[i, k] = 0.0
        c_support, c_collision, c_high_load = c_results[0], c_results[1], c_results[2]
        contact_step(frame0_to_body, hips, lengths, measured_q, tau, h_phase, dt, c_thresholds, c_joint_thresholds,
                     c_rows[0], c_first[0], c_flags[0], c_prev_phase, c_quiet_t, c_flags[1], c_support, c_collision,
                     c_high_load, c_rows[1])
        c_first[0] = False
        for i in range(6):
            # a leg without readings: support as commanded (no reflex acting on a missing sensor)
            support[i] = c_support[i] if readable[i] else h_phase[i] == STANCE
        # reflexes on the previous step's gait
        progress = np.zeros(6)
        waiting = np.zeros(6, np.bool_)
        aep = np.empty((6, 3))
        foot_targets = np.empty((6, 3))
        if record[REC_HAVE_PREVIOUS] != 0:
            for i in range(6):
                progress[i] = previous[i, PREV_PROGRESS]
                waiting[i] = previous[i, PREV_WAITING] != 0.0
                for k in range(3):
                    foot_targets[i, k] = previous[i, PREV_TARGET + k]
                    aep[i, k] = previous[i, PREV_AEP + k]
        else:
            for i in range(6):
                f = foot_and_planar_at(frame0_to_body, hips, lengths, i, measured_q[i, 0], measured_q[i, 1],
                                       measured_q[i, 2])
                for k in range(3):
                    foot_targets[i, k] = aep[i, k] = f[k]
        swing_direction = np.empty((6, 2))
        foothold_offset = np.empty((6, 2))
        for i in range(6):
            for k in range(2):
                swing_direction[i, k] = aep[i, k] - h_liftoff[i, k]
                foothold_offset[i, k] = h_liftoff[i, k] + h_drift[i, k] - foot_targets[i, k]
        walk_direction = np.empty(2)
        if abs(vx) + abs(vy) > 1e-6:
            walk_direction[0], walk_direction[1] = vx, vy
        else:
            walk_direction[0], walk_direction[1] = 1.0, 0.0
        record[REC_REFLEX_EVENTS] = reflex_step(r_x, r_k, r_body_raise, r_prm, dt, h_phase, support, c_collision,
                                                c_high_load, progress, waiting, swing_direction, walk_direction,
                                                foothold_offset, r_offset, r_pause, r_search_active, r_events)
        failed_search = False
        for i in range(6):
            g_paused[0, i] = r_pause[i]          # the elevator holds its swing
            failed_search = failed_search or r_k[i, SEARCH_FAILED] != 0
        record[REC_REFLEX_CENTRAL_STOP] = 1 if failed_search else 0
        applied = inputs[IN_BODY_RAISE_APPLIED]
        if r_body_raise[0] > applied + 1e-9 or applied > 0.0:
            return STOPPED_REFLEX_REQUEST     # the higher-level body raise sets the coordinator's body height
    if from_stage <= COORDINATION:
        external_stop = np.empty(1, np.bool_)
        external_stop[0] = inputs[IN_EXTERNAL_STOP] != 0.0 or record[REC_REFLEX_CENTRAL_STOP] != 0
        K.gait_step(dt, g_prm, g_weights, g_adjacency, g_lost_mask, g_centres, g_legs, g_flags, g_body, g_stops,
                    g_feet, support.reshape((1, 6)), g_require.reshape((1, 6)), external_stop, g_paused, True, True)
        central_stop = g_stops[0, K.CENTRAL_STOP] != 0
        record[REC_CENTRAL_STOP] = 1 if central_stop else 0
        if g_prm[K.P_LIFTOFF_RELEASE_RATE] > 0.0 and record[REC_HAVE_Q_PREVIOUS] != 0:
            liftoff_release(frame0_to_body, hips, lengths, measured_q, rows[ROW_TARGETS], dt, g_prm, g_legs,
                            g_flags, g_feet)
        phase = np.empty(6, np.int64)
        for i in range(6):
            phase[i] = g_flags[0, i, K.PHASE]
        feet = g_feet[0]
        h_overlap[0] += leg_history_step(phase, h_phase, feet, h_feet, h_has_feet[0], h_liftoff, h_drift,
                                         h_stance_distance, h_recovering, vx, vy, wz, dt, central_stop, pairs)
        h_has_feet[0] = True
        record[REC_HAVE_LAST_FEET] = record[REC_HAVE_PREVIOUS]
        ox, oy, height = g_body[0, K.OFFSET_X], g_body[0, K.OFFSET_Y], g_body[0, K.HEIGHT]
        for i in range(6):
            h_phase[i] = phase[i]
            for k in range(3):
                h_feet[i, k] = feet[i, k]
                last_feet[i, k] = previous[i, PREV_TARGET + k]     # for the foot velocities
                previous[i, PREV_TARGET + k] = feet[i, k]
            previous[i, PREV_AEP] = g_centres[i, 0] - ox + g_legs[0, i, K.AEP_X]
            previous[i, PREV_AEP + 1] = g_centres[i, 1] - oy + g_legs[0, i, K.AEP_Y]
            previous[i, PREV_AEP + 2] = -height
            previous[i, PREV_PROGRESS] = g_legs[0, i, K.S] if phase[i] == SWING else 0.0
            previous[i, PREV_WAITING] = g_flags[0, i, K.WAITING]
        record[REC_HAVE_PREVIOUS] = 1
    stance_load_torques(frame0_to_body, lengths, measured_q, g_feet[0], p_scalars[S_UP:S_UP + 3], h_phase,
                        previous[:, PREV_WAITING],
                        support, load_prm,
                        previous[:, PREV_LOAD_WEIGHT], previous[:, PREV_LOAD_TAKEN], previous[:, PREV_LOAD_WAITED_S],
                        dt, command[4])
    # posture control (beyond the thesis, posture.py) on the foot targets and reflex offsets, then the one IK
    if inputs[IN_POSTURE] != 0.0 and posture_step(p_prm, p_scalars, p_legs, r_offset, g_feet[0], support,
                                                  c_rows[1], dt, p_out):
        command_step(frame0_to_body, hips, lengths, limits, g_feet[0], p_out, dt, rows, flags, record, gains, command)
    else:
        command_step(frame0_to_body, hips, lengths, limits, g_feet[0], r_offset, dt, rows, flags, record, gains,
                     command)
    return DONE


@njit
def liftoff_release(frame0_to_body, hips, lengths, measured_q, sent_targets, dt, g_prm, g_legs, g_flags, g_feet):
    """While a foot lifts (the lift part of the swing, before its horizontal stroke), the start of its return
    stroke follows where the foot is, at the rate ``P_LIFTOFF_RELEASE_RATE`` (beyond the thesis): a loaded
    compliant stance leg stands a few mm off its target horizontally, and that pre-stress springs free as the
    foot unloads, sliding it (docs/fidelity.md sec. 2). The horizontal error (forward kinematics of the measured
    angles minus the target sent last) is drained gradually, not in one jump (a jump kicks the foot through the
    command's feed-forward velocity); once the foot is off the ground the error is the small tracking lag."""
    share = g_prm[K.P_LIFTOFF_RELEASE_RATE] * dt
    share = share if share < 1.0 else 1.0
    for i in range(6):
        if (g_flags[0, i, K.PHASE] != SWING or g_flags[0, i, K.RECOVERING] != 0
                or g_flags[0, i, K.SWING_STARTED] != 0
                or swing_progress_xy_at(g_legs[0, i, K.S], g_prm[K.P_LIFT_FRACTION], g_prm[K.P_LOWER_FRACTION]) > 0.0):
            continue
        f = foot_and_planar_at(frame0_to_body, hips, lengths, i, measured_q[i, 0], measured_q[i, 1],
                               measured_q[i, 2])
        ex, ey = share * (f[0] - sent_targets[i, 0]), share * (f[1] - sent_targets[i, 1])
        if not (math.isfinite(ex) and math.isfinite(ey)):
            continue
        g_legs[0, i, K.START_X] += ex
        g_legs[0, i, K.START_Y] += ey
        g_legs[0, i, K.FX] += ex
        g_legs[0, i, K.FY] += ey
        g_feet[0, i, 0] += ex
        g_feet[0, i, 1] += ey


@njit
def leg_history_step(phase, prev_phase, feet, prev_feet, have_prev_feet, liftoff, foothold_drift,
                     stance_distance, recovering, vx, vy, wz, dt, central_stop, pairs):
    """Per-leg history of the gait: lift-off point of each swing, where the last foothold is now in the body
    frame (it moves like a stance foot, except during a central stop), distance travelled in the current
    stance, and whether a leg is back from leg loss and has not stood yet. Returns 1 when two neighbouring
    legs swing together in this step (a leg swinging back from leg loss not counted), else 0."""
    for i in range(6):
        if phase[i] == SWING and prev_phase[i] != SWING:
            for k in range(3):
                liftoff[i, k] = feet[i, k]
                foothold_drift[i, k] = 0.0
    if not central_stop:
        for i in range(6):
            sx, sy = stance_velocity_at(liftoff[i, 0] + foothold_drift[i, 0], liftoff[i, 1] + foothold_drift[i, 1],
                                        vx, vy, wz)
            foothold_drift[i, 0] += sx * dt
            foothold_drift[i, 1] += sy * dt
    for i in range(6):
        if phase[i] == STANCE:
            if prev_phase[i] == SWING:
                stance_distance[i] = 0.0
            if have_prev_feet:
                dx, dy, dz = feet[i, 0] - prev_feet[i, 0], feet[i, 1] - prev_feet[i, 1], feet[i, 2] - prev_feet[i, 2]
                stance_distance[i] += math.sqrt(dx * dx + dy * dy + dz * dz)
    K.update_recovering(phase, recovering)
    return K.neighbour_overlap(phase, recovering, pairs)
