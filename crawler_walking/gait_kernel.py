"""The gait-coordination kernel: Cruse rules of n robots x six legs in arrays, one step (thesis sec. 4.2, 4.3, 5.2).

One implementation for the 1 kHz walking layer (n = 1, ``Coordinator``), the kinematic gait simulator and the
envelope sweep (n = hundreds of commands, ``GaitBatch``). Compiled with numba (``njit(cache=True)``); with
``NUMBA_DISABLE_JIT=1`` the same functions run as Python.

State arrays (columns named below):
- ``legs`` (n, 6, LEG_COLUMNS) float: foot xy relative to the AEP/PEP circle centre, z, swing progress and rate,
  return-stroke start/target, lift-off z, time since touch-down, PEP radius, mechanism contributions 0..3,
  stance velocity, AEP target, lost-leg rest-pose start and time;
- ``flags`` (n, 6, FLAG_COLUMNS) int8: phase (STANCE/SWING/LOST), waiting for support, recovering from leg loss,
  held by mechanism 0, swing started / touched down in this step;
- ``body`` (n, BODY_COLUMNS) float: body height and offset (and their targets), command (vx, vy, wz);
- ``stops`` (n, 2) int8: central stop, internal (mechanism 0) stop.
A foot is at ``centre + f - offset`` in base_link.

Step order (``gait_step``): body pose -> swing progress and touch-down -> mechanisms 1-3 and the PEP radius
(eq. 4.1-4.3) -> step requests and mechanism 0 -> return strokes to the AEP -> stance motion (clipped at
r_pep_max) -> rest pose of lost legs.
"""
import math

import numpy as np

from crawler_description.jit import njit
from crawler_msgs_py.layout import LEGS, LOST, NEIGHBOUR_PAIRS, STANCE, SWING

from .trajectory import aep_target_at, stance_velocity_at, swing_height_at, swing_progress_xy_at

NEIGHBOUR_PAIR_INDICES = np.array([(LEGS.index(a), LEGS.index(b)) for a, b in NEIGHBOUR_PAIRS], np.int64)

# legs: float columns
FX, FY, Z, S, RATE, START_X, START_Y, TARGET_X, TARGET_Y, Z_LIFTOFF, T_TOUCHDOWN, R_PEP = range(12)
CONTRIB = 12                    # 12..15: mechanisms 0..3 as applied to the PEP radius (m)
STANCE_VX, STANCE_VY, AEP_X, AEP_Y, LOST_FROM_X, LOST_FROM_Y, LOST_FROM_Z, LOST_T = range(16, 24)
LEG_COLUMNS = 24
# flags: int8 columns
PHASE, WAITING, RECOVERING, HELD, SWING_STARTED, TOUCHDOWN = range(6)
FLAG_COLUMNS = 6
# body: float columns
HEIGHT, HEIGHT_TARGET, OFFSET_X, OFFSET_Y, OFFSET_TARGET_X, OFFSET_TARGET_Y, CMD_VX, CMD_VY, CMD_WZ = range(9)
BODY_COLUMNS = 9
# stops: int8 columns
CENTRAL_STOP, INTERNAL_STOP = range(2)
# parameter vector
(P_R_PEP_NOM, P_R_PEP_MAX, P_R_AEP_NOM, P_V_SWING, P_T_M1, P_MIN_SWING_TIME, P_STEP_HEIGHT, P_ADJUST_RATE,
 P_REST_TRANSITION, P_REST_LIFT, P_LIFT_FRACTION, P_LOWER_FRACTION, P_GROUND_FIXED_ENDS,
 P_LIFTOFF_RELEASE_RATE) = range(14)
PARAM_COUNT = 14


def param_vector(p) -> np.ndarray:
    """The kernel's parameter vector from CoordinationParams."""
    v = np.empty(PARAM_COUNT)
    v[P_R_PEP_NOM], v[P_R_PEP_MAX], v[P_R_AEP_NOM] = p.r_pep_nom_m, p.r_pep_max_m, p.r_aep_nom_m
    v[P_V_SWING], v[P_T_M1], v[P_MIN_SWING_TIME] = p.v_swing_m_s, p.t_m1_s, p.min_swing_time_s
    v[P_STEP_HEIGHT], v[P_ADJUST_RATE] = p.step_height_m, p.adjust_rate_m_s
    v[P_REST_TRANSITION], v[P_REST_LIFT] = p.rest_transition_s, p.rest_lift_m
    v[P_LIFT_FRACTION], v[P_LOWER_FRACTION] = p.lift_fraction, p.lower_fraction
    v[P_GROUND_FIXED_ENDS] = 1.0 if p.ground_fixed_lift_lower else 0.0
    v[P_LIFTOFF_RELEASE_RATE] = p.liftoff_release_rate_per_s
    return v


@njit
def _rate_limited(value, target, limit):
    return value + max(min(target - value, limit), -limit)


@njit
def _smoothstep(x):
    x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    return x * x * (3.0 - 2.0 * x)


@njit
def body_pose_step(body, r, dt, prm):
    """Body height and offset follow their targets at the adjust rate (stance feet stay put in the world)."""
    limit = prm[P_ADJUST_RATE] * dt
    if body[r, HEIGHT] != body[r, HEIGHT_TARGET]:
        body[r, HEIGHT] = _rate_limited(body[r, HEIGHT], body[r, HEIGHT_TARGET], limit)
    if body[r, OFFSET_X] != body[r, OFFSET_TARGET_X] or body[r, OFFSET_Y] != body[r, OFFSET_TARGET_Y]:
        body[r, OFFSET_X] = _rate_limited(body[r, OFFSET_X], body[r, OFFSET_TARGET_X], limit)
        body[r, OFFSET_Y] = _rate_limited(body[r, OFFSET_Y], body[r, OFFSET_TARGET_Y], limit)


@njit
def swing_step(legs, flags, r, dt, height, prm, contact, require_support, paused, use_contact, use_require, centres,
               body, stops):
    """Swings progress at their rate (unless paused, waiting or recovering); at their end they touch down,
    or wait for detected support when it is required (safety value 1, sec. 4.4). Swing feet follow the
    straight return stroke (lifted first, lowered last: ``swing_progress_xy_at``) and the height profile
    (sec. 4.3); stance feet are at the body height. With ``P_GROUND_FIXED_ENDS`` the stroke's start (while the
    foot lifts) and end (while it lowers) keep the stance motion: the foot moves vertically over the ground
    there instead of with the body (the previous step's central stop stands them, as it stands stance feet)."""
    any_ended = False
    for i in range(6):
        flags[r, i, SWING_STARTED] = 0
        flags[r, i, TOUCHDOWN] = 0
        legs[r, i, T_TOUCHDOWN] += dt
    ended = np.zeros(6, np.bool_)
    was_swing = np.zeros(6, np.bool_)
    moving = np.zeros(6, np.bool_)
    for i in range(6):
        if flags[r, i, PHASE] != SWING:
            continue
        was_swing[i] = True
        waiting = flags[r, i, WAITING] != 0
        active = not waiting and flags[r, i, RECOVERING] == 0 and not paused[r, i]
        moving[i] = active
        if active:
            v = legs[r, i, S] + legs[r, i, RATE] * dt
            legs[r, i, S] = v if v < 1.0 else 1.0
        ended[i] = (active and legs[r, i, S] >= 1.0) or waiting
        any_ended = any_ended or ended[i]
    if any_ended:
        for i in range(6):
            if use_contact:
                ok = contact[r, i] or (use_require and not require_support[r, i])
                touchdown = ended[i] and ok
                flags[r, i, WAITING] = 1 if (ended[i] and not ok) else 0
            else:
                touchdown = ended[i]
                flags[r, i, WAITING] = 0
            if touchdown:
                flags[r, i, PHASE] = STANCE
                legs[r, i, T_TOUCHDOWN] = 0.0
                flags[r, i, TOUCHDOWN] = 1
    z_stance = -height
    ground_fixed = prm[P_GROUND_FIXED_ENDS] != 0.0 and stops[r, CENTRAL_STOP] == 0
    for i in range(6):
        if was_swing[i] and flags[r, i, RECOVERING] == 0:
            s = legs[r, i, S]
            sh = swing_progress_xy_at(s, prm[P_LIFT_FRACTION], prm[P_LOWER_FRACTION])
            if ground_fixed and moving[i] and (sh <= 0.0 or (sh >= 1.0 and flags[r, i, PHASE] == SWING)):
                end = START_X if sh <= 0.0 else TARGET_X
                sx, sy = stance_velocity_at(centres[i, 0] + legs[r, i, end] - body[r, OFFSET_X],
                                            centres[i, 1] + legs[r, i, end + 1] - body[r, OFFSET_Y],
                                            body[r, CMD_VX], body[r, CMD_VY], body[r, CMD_WZ])
                legs[r, i, end] += sx * dt
                legs[r, i, end + 1] += sy * dt
            legs[r, i, FX] = legs[r, i, START_X] + sh * (legs[r, i, TARGET_X] - legs[r, i, START_X])
            legs[r, i, FY] = legs[r, i, START_Y] + sh * (legs[r, i, TARGET_Y] - legs[r, i, START_Y])
            if flags[r, i, PHASE] == SWING:
                legs[r, i, Z] = swing_height_at(s, legs[r, i, Z_LIFTOFF], z_stance, prm[P_STEP_HEIGHT])
        if flags[r, i, PHASE] == STANCE:
            legs[r, i, Z] = z_stance


@njit
def pep_radius_step(legs, flags, r, centres, body, prm, weights, radius, radius2, outward):
    """Mechanisms 1-3 of every sender and the PEP radius of every receiver (eq. 4.1-4.3).

    Mechanism 1 (swing / fresh touch-down within t_m1) and 2 (stance) are constant outputs, mechanism 3 the
    distance to the nominal PEP circle along the foot velocity (d_pep, Fig. 4.3). Also returns per leg the
    radius, radius^2 and the outward speed component of the stance motion (step requests, stance clipping)."""
    vx, vy, wz = body[r, CMD_VX], body[r, CMD_VY], body[r, CMD_WZ]
    ox, oy = body[r, OFFSET_X], body[r, OFFSET_Y]
    r_nom = prm[P_R_PEP_NOM]
    half = 0.5 / r_nom
    outputs = np.zeros((3, 6))
    for i in range(6):
        fx, fy = legs[r, i, FX], legs[r, i, FY]
        svx, svy = stance_velocity_at(centres[i, 0] + fx - ox, centres[i, 1] + fy - oy, vx, vy, wz)
        legs[r, i, STANCE_VX], legs[r, i, STANCE_VY] = svx, svy
        speed = math.sqrt(svx * svx + svy * svy)
        r2 = fx * fx + fy * fy
        radius2[i] = r2
        radius[i] = math.sqrt(r2)
        b = (fx * svx + fy * svy) * (1.0 / (speed if speed > 1e-12 else 1e-12))
        outward[i] = b
        phase = flags[r, i, PHASE]
        if phase == STANCE:
            disc = b * b - r2 + r_nom * r_nom
            if disc >= 0.0 and speed > 1e-12:
                d_pep = -b + math.sqrt(disc)
            else:
                d_pep = r_nom - radius[i]
            outputs[1, i] = -1.0
            m3 = d_pep * half - 1.0
            outputs[2, i] = m3 if m3 < 0.0 else 0.0
            if legs[r, i, T_TOUCHDOWN] < prm[P_T_M1]:
                outputs[0, i] = 1.0
        elif phase == SWING:
            outputs[0, i] = 1.0
    r_max = prm[P_R_PEP_MAX]
    for j in range(6):
        for m in range(3):
            c = 0.0
            for i in range(6):
                w = weights[m, i, j]
                if w != 0.0:
                    c += outputs[m, i] * w
            legs[r, j, CONTRIB + 1 + m] = c
        total = r_nom + legs[r, j, CONTRIB + 1] + legs[r, j, CONTRIB + 2] + legs[r, j, CONTRIB + 3]
        total = total if total > 0.0 else 0.0
        legs[r, j, R_PEP] = total if total < r_max else r_max


@njit
def mechanism0_step(legs, flags, r, adjacency, prm, radius, outward, granted):
    """Step requests (a stance foot on/outside its PEP circle moving outwards, or a recovering leg) and
    mechanism 0: a leg starts its return stroke only when none of its neighbours is in the air; requests are
    granted in order of how far the foot is beyond its PEP. A held foot at r_pep_max raises the internal stop.
    Returns whether the internal stop is raised."""
    request = np.zeros(6, np.bool_)
    busy = np.zeros(6, np.bool_)
    prio = np.zeros(6)
    any_request = False
    for i in range(6):
        recovering = flags[r, i, RECOVERING] != 0
        request[i] = (flags[r, i, PHASE] == STANCE and radius[i] >= legs[r, i, R_PEP] - 1e-12
                      and outward[i] > 0.0) or recovering
        any_request = any_request or request[i]
        busy[i] = flags[r, i, PHASE] != STANCE
        prio[i] = 1.0 if recovering else radius[i] - legs[r, i, R_PEP]
        granted[i] = False
    stop = False
    if any_request:
        for _ in range(6):
            best = -np.inf
            k = -1
            for j in range(6):
                if request[j] and not granted[j]:
                    blocked = False
                    for q in range(6):
                        if adjacency[j, q] != 0.0 and busy[q]:
                            blocked = True
                    if not blocked and (k < 0 or prio[j] > best):
                        best, k = prio[j], j
            if k < 0:
                break
            granted[k] = True
            busy[k] = True
        for i in range(6):
            held = request[i] and not granted[i] and flags[r, i, RECOVERING] == 0
            flags[r, i, HELD] = 1 if held else 0
            if held and radius[i] >= prm[P_R_PEP_MAX] - 1e-9:
                stop = True
    else:
        for i in range(6):
            flags[r, i, HELD] = 0
    return stop


@njit
def aep_step(legs, r, centres, body, prm):
    """AEP target of every leg for the current command and body offset (sec. 4.2)."""
    ox, oy = body[r, OFFSET_X], body[r, OFFSET_Y]
    for i in range(6):
        legs[r, i, AEP_X], legs[r, i, AEP_Y] = aep_target_at(centres[i, 0] - ox, centres[i, 1] - oy, body[r, CMD_VX],
                                                             body[r, CMD_VY], body[r, CMD_WZ], prm[P_R_AEP_NOM])


@njit
def return_stroke_start(legs, flags, r, prm, granted):
    """Granted legs lift off: a straight line from the foot to its AEP target at v_swing (at least the minimum
    swing time, so short strokes still lift)."""
    for i in range(6):
        if not granted[i]:
            continue
        fx, fy = legs[r, i, FX], legs[r, i, FY]
        tx, ty = legs[r, i, AEP_X], legs[r, i, AEP_Y]
        dx, dy = tx - fx, ty - fy
        length = math.sqrt(dx * dx + dy * dy)
        duration = max(length / prm[P_V_SWING], prm[P_MIN_SWING_TIME])
        legs[r, i, START_X], legs[r, i, START_Y] = fx, fy
        legs[r, i, TARGET_X], legs[r, i, TARGET_Y] = tx, ty
        legs[r, i, RATE] = 1.0 / duration
        legs[r, i, S] = 0.0
        legs[r, i, Z_LIFTOFF] = legs[r, i, Z]
        flags[r, i, PHASE] = SWING
        flags[r, i, RECOVERING] = 0
        flags[r, i, SWING_STARTED] = 1


@njit
def stance_step(legs, flags, r, dt, prm, stop, radius, radius2):
    """Stance feet move opposite to the body twist; no stance foot passes r_pep_max: the whole body step is
    shortened so that the first foot stops on that circle. During a central stop all stance feet stand."""
    r_max = prm[P_R_PEP_MAX]
    r_max2 = r_max * r_max
    frac = 1.0
    for i in range(6):
        if flags[r, i, PHASE] != STANCE or stop:
            continue
        fx, fy = legs[r, i, FX], legs[r, i, FY]
        dvx, dvy = legs[r, i, STANCE_VX] * dt, legs[r, i, STANCE_VY] * dt
        nx, ny = fx + dvx, fy + dvy
        if nx * nx + ny * ny > r_max2 and radius[i] < r_max:
            a2 = dvx * dvx + dvy * dvy
            a2 = a2 if a2 > 1e-30 else 1e-30
            bb = fx * dvx + fy * dvy
            disc = bb * bb - a2 * (radius2[i] - r_max2)
            leg_frac = (-bb + math.sqrt(disc if disc > 0.0 else 0.0)) / a2
            leg_frac = 0.0 if leg_frac < 0.0 else (1.0 if leg_frac > 1.0 else leg_frac)
            if leg_frac < frac:
                frac = leg_frac
    for i in range(6):
        if flags[r, i, PHASE] == STANCE and not stop:
            legs[r, i, STANCE_VX] *= frac
            legs[r, i, STANCE_VY] *= frac
        else:
            legs[r, i, STANCE_VX] = 0.0
            legs[r, i, STANCE_VY] = 0.0
        legs[r, i, FX] += legs[r, i, STANCE_VX] * dt
        legs[r, i, FY] += legs[r, i, STANCE_VY] * dt


@njit
def lost_leg_rest_step(legs, r, dt, height, prm, lost_mask):
    """A lost leg goes to its resting pose (sec. 5.3): lifted first (z over the first half of the transition),
    then moved to the workspace centre."""
    z_rest = -height + prm[P_REST_LIFT]
    for i in range(6):
        if not lost_mask[i]:
            continue
        legs[r, i, LOST_T] += dt
        tau = legs[r, i, LOST_T] / prm[P_REST_TRANSITION]
        lift = _smoothstep(2.0 * tau)
        move = _smoothstep(tau)
        legs[r, i, FX] = legs[r, i, LOST_FROM_X] * (1.0 - move)
        legs[r, i, FY] = legs[r, i, LOST_FROM_Y] * (1.0 - move)
        z0 = legs[r, i, LOST_FROM_Z]
        legs[r, i, Z] = z0 + (z_rest - z0) * lift


@njit
def feet_in_body(legs, body, r, centres, feet):
    """Foot targets (6, 3) of robot r in base_link: centre + f - offset, z."""
    for i in range(6):
        feet[r, i, 0] = centres[i, 0] + legs[r, i, FX] - body[r, OFFSET_X]
        feet[r, i, 1] = centres[i, 1] + legs[r, i, FY] - body[r, OFFSET_Y]
        feet[r, i, 2] = legs[r, i, Z]


@njit
def gait_step(dt, prm, weights, adjacency, lost_mask, centres, legs, flags, body, stops, feet, contact,
              require_support, external_stop, paused, use_contact, use_require):
    """Advance every robot by dt (see the module docstring for the order). ``contact`` (n, 6): detected support
    (used when ``use_contact``; otherwise a swing touches down at its end), ``require_support`` (n, 6) (used
    when ``use_require``), ``external_stop`` (n,), ``paused`` (n, 6); ``feet`` (n, 6, 3) receives the foot
    targets in base_link. Returns whether any leg is recovering from leg loss."""
    radius = np.zeros(6)
    radius2 = np.zeros(6)
    outward = np.zeros(6)
    granted = np.zeros(6, np.bool_)
    any_lost = False
    for i in range(6):
        any_lost = any_lost or lost_mask[i]
    recovering = False
    for r in range(legs.shape[0]):
        body_pose_step(body, r, dt, prm)
        height = body[r, HEIGHT]
        swing_step(legs, flags, r, dt, height, prm, contact, require_support, paused, use_contact, use_require, centres,
                   body, stops)
        pep_radius_step(legs, flags, r, centres, body, prm, weights, radius, radius2, outward)
        internal = mechanism0_step(legs, flags, r, adjacency, prm, radius, outward, granted)
        stop = internal or external_stop[r]
        stops[r, INTERNAL_STOP] = 1 if internal else 0
        stops[r, CENTRAL_STOP] = 1 if stop else 0
        aep_step(legs, r, centres, body, prm)
        return_stroke_start(legs, flags, r, prm, granted)
        stance_step(legs, flags, r, dt, prm, stop, radius, radius2)
        if any_lost:
            lost_leg_rest_step(legs, r, dt, height, prm, lost_mask)
        for i in range(6):
            held = flags[r, i, HELD] != 0
            beyond = radius[i] - legs[r, i, R_PEP]
            legs[r, i, CONTRIB] = (beyond if beyond > 0.0 else 0.0) if held else 0.0
            recovering = recovering or flags[r, i, RECOVERING] != 0
        feet_in_body(legs, body, r, centres, feet)
    return recovering


@njit
def neighbour_overlap(phase, recovering, pairs):
    """1 if two neighbouring legs (``pairs`` (k, 2) leg indices) are in swing at the same time, a leg swinging
    back after leg loss (``recovering``) not counted; else 0. phase, recovering (6,)."""
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        if phase[a] == SWING and not recovering[a] and phase[b] == SWING and not recovering[b]:
            return 1
    return 0


@njit
def update_recovering(phase, recovering):
    """A leg is back from leg loss from its LOST phase until it first stands again (it swings lifted, carrying
    nothing: not a neighbour overlap)."""
    for i in range(6):
        if phase[i] == STANCE:
            recovering[i] = False
        elif phase[i] == LOST:
            recovering[i] = True


@njit
def _overlap_steps(phase, out):
    recovering = np.zeros(6, np.bool_)
    for k in range(phase.shape[0]):
        update_recovering(phase[k], recovering)
        out[k] = neighbour_overlap(phase[k], recovering, NEIGHBOUR_PAIR_INDICES)


def count_neighbour_overlaps(phase) -> int:
    """Steps of a phase log (T, 6) in which two neighbouring legs swing together (``neighbour_overlap``, legs
    back from leg loss not counted until they stood, ``update_recovering``). The one overlap counter of the
    walking layer, the gait simulator and the batch runner's summaries."""
    rows = np.ascontiguousarray(np.asarray(phase).reshape(-1, 6), dtype=np.int64)
    out = np.zeros(len(rows), np.int64)
    _overlap_steps(rows, out)
    return int(out.sum())


__all__ = ['gait_step', 'count_neighbour_overlaps', 'neighbour_overlap', 'param_vector', 'STANCE', 'SWING', 'LOST']
