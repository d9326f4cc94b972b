"""Body posture control from the torque-based gravity vector (beyond the thesis): level the body's pitch.

Why: the walking layer holds every stance foot at the body height below the hip plane, so with the front feet on
an upper level and the hind feet below it the body pitches with the feet (17 deg on the 8 cm step). The legs then
push along the tilted body axis and the ground reaction on the robot leans back by that angle: the stance legs must
add a propulsive force of about m g sin(pitch) to move the body along its own tilted x axis, and the feet on the
step face (30 deg) are loaded beyond the friction cone (mu = 0.8 holds 38.7 deg) - the climb stalls (README).
Levelling the body turns the reaction back towards the vertical.

How: the sum of the ground reaction forces of the supporting legs, f = -(J^T)^-1 tau per leg (sec. 4.4, eq. 6.12 /
6.13; ``ContactState.force``), is quasi-statically the robot's weight, so its direction in base_link is the world's
up direction (the odometry's stage-2 gravity vector, sec. 6.2, from the same forces). Low-pass filtered, it gives
the body pitch; outside a dead band an integral law rotates every foot target about the body's y axis through the
body origin (the stance feet stay put in the world, so the body turns the other way), rate- and angle-limited:

    d(delta)/dt = clip(gain * e, -rate, rate),  e = pitch - clip(pitch, -dead_band, dead_band),  |delta| <= max

Parameters: section ``posture`` of params/walking.yaml (on by default, with the swing's lift-first profile of
trajectory.py: the step-climbing profile below). Measured on step_up_8cm (full contact model, 40 s): levelling
alone keeps the pitch below 9.6 deg (16-19 deg without) but the climb stalls at 0.31 m; with the landing hold and
step mode below and the lift-first swing the step is crossed, 1.38 m in 40 s (docs/fidelity.md sec. 4).

Landing hold and step mode (independent of ``enabled``): a foot landing above the stance plane is
held near its landing point rather than pressed down to the plane, and after a landing on a step the swings lift
higher for a while.
"""
import math
from dataclasses import dataclass

import numpy as np

from crawler_description.jit import njit

from .params_section import from_section


@dataclass
class PostureParams:
    enabled: bool = False               # the parameter classes default to the thesis; walking.yaml turns it on
    dead_band_deg: float = 4.0          # body pitch left alone (walking on the flat rocks by 1-3 deg)
    gain_per_s: float = 1.0             # integral gain: rad/s of target rotation per rad of pitch error
    max_rate_dps: float = 4.0           # rate limit of the target rotation (slow: stance feet must not slide)
    max_angle_deg: float = 10.0         # largest target rotation (leg workspace: front legs shorten, hind extend)
    filter_time_s: float = 0.5          # low-pass of the gravity direction (averages the gait's load shifts)
    min_support_force_n: float = 10.0   # summed support force below which the estimate is not updated
    # landing hold (independent of ``enabled``)
    landing_hold_enabled: bool = False
    landing_press_m: float = 0.01               # a foot that lands high is pressed this far below its landing point
    landing_release_mps: float = 0.1            # the hold is taken back at this speed once support is lost
    step_mode_rise_m: float = 0.025             # a landing this far above the stance plane starts the step mode
    step_mode_time_s: float = 3.0               # a high landing keeps the step mode on this long
    step_height_gain: float = 1.5               # swing elevation above the stance plane x this in step mode

    @classmethod
    def from_dict(cls, d):
        p = from_section(cls, d, 'posture')
        p.enabled = bool(p.enabled)
        p.landing_hold_enabled = bool(p.landing_hold_enabled)
        for n in ('dead_band_deg', 'gain_per_s', 'max_rate_dps', 'max_angle_deg', 'filter_time_s',
                  'min_support_force_n', 'landing_press_m', 'landing_release_mps', 'step_mode_rise_m', 'step_mode_time_s',
                  'step_height_gain'):
            v = getattr(p, n)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f'posture.{n} = {v!r}: must be finite and >= 0')
        return p


# The step-climbing profile (beyond the thesis, the default of params/walking.yaml): landing hold, step mode and body
# levelling with the lift-first swing (lifted and lowered over the foot's ground point). With it the default emulator crosses the 8 cm step up (1.38 m in 40 s), the
# stance feet slide less, and a turn on the spot follows its command more closely (0.91 of 80 deg against 0.87;
# 0.95 of 105 deg against 0.89 on the Fig. 6.12 course); without it the walking layer stalls at 0.31 m on the step.
# THESIS_PROFILE switches it off (the thesis' walking layer, sec. 4.3-4.4), e.g. ``--set
# walking.posture.enabled=false ...`` for each of its keys (docs/fidelity.md).
STEP_CLIMBING_PROFILE = {'posture': {'enabled': True, 'landing_hold_enabled': True},
                         'trajectory': {'lift_fraction': 0.12, 'lower_fraction': 0.12,
                                        'ground_fixed_lift_lower': True}}
THESIS_PROFILE = {'posture': {'enabled': False, 'landing_hold_enabled': False},
                  'trajectory': {'lift_fraction': 0.0, 'lower_fraction': 0.0, 'ground_fixed_lift_lower': False}}
# Opt-in beyond the thesis (off by default; docs/leg_loss_study.md): the stance-load feed-forward
# (commands.stance_load_feedforward, step_kernel.stance_load_torques), with which the measures of sec. 5.3 reduce
# the yaw drift for L3, R3 and R1 but not L1; measured cost with a hind leg lost without COG shift (rocking).
STANCE_LOAD_PROFILE = {'commands': {'stance_load_feedforward': 1.0}}


# the parameter vector of ``posture_step`` (flags as 0/1)
(P_ENABLED, P_HOLD_ENABLED, P_HOLD_ALLOWED, P_STEP_MODE_ALLOWED, P_DEAD_BAND_DEG, P_GAIN_PER_S, P_MAX_RATE_DPS,
 P_MAX_ANGLE_DEG, P_FILTER_TIME_S, P_MIN_SUPPORT_FORCE_N, P_LANDING_PRESS_M, P_LANDING_RELEASE_MPS,
 P_STEP_MODE_RISE_M, P_STEP_MODE_TIME_S, P_STEP_HEIGHT_GAIN) = range(15)
PARAMETER_COUNT = 15
# its scalar state: the filtered up direction in base_link (3), the target rotation (rad), step mode time left (s)
S_UP, S_DELTA, S_STEP_MODE_S = 0, 3, 4
SCALAR_COUNT = 5
# its per-leg state rows: landing height, hold height, support in the previous step (0/1)
L_LANDING_Z, L_HOLD_Z, L_PREVIOUS_SUPPORT = range(3)


@njit
def posture_step(prm, scalars, legs, offset, feet, support, force, dt, out):
    """One step of the posture control on the foot targets ``feet`` (6, 3) and the reflex offsets ``offset``
    (6, 3), with the support and foot forces (6, 3) of this step: the landing hold and step mode, then the
    levelling (see the module docstring). Writes the new offsets into ``out`` and returns True, or returns False
    when they equal ``offset``. State ``scalars`` (SCALAR_COUNT,) and ``legs`` (3, 6) updated in place."""
    changed = False
    if prm[P_HOLD_ENABLED] != 0.0:
        landing_z, hold_z, previous = legs[L_LANDING_Z], legs[L_HOLD_Z], legs[L_PREVIOUS_SUPPORT]
        plane = feet[0, 2]                             # the stance plane (stance targets sit on it)
        for i in range(1, 6):
            plane = min(plane, feet[i, 2])
        in_step_mode = scalars[S_STEP_MODE_S] > 0.0
        lift = np.zeros(6)
        z = np.empty(6)
        high_landing = False
        for i in range(6):
            if in_step_mode:
                lift[i] = (prm[P_STEP_HEIGHT_GAIN] - 1.0) * (feet[i, 2] - plane)
            z[i] = feet[i, 2] + offset[i, 2] + lift[i]   # where the foot is sent before the hold
            if support[i] and previous[i] == 0.0:       # landed in this step
                landing_z[i] = z[i]
                high_landing = high_landing or z[i] - plane > prm[P_STEP_MODE_RISE_M]
            previous[i] = 1.0 if support[i] else 0.0
        if prm[P_STEP_MODE_ALLOWED] != 0.0 and high_landing:
            scalars[S_STEP_MODE_S] = prm[P_STEP_MODE_TIME_S]
        else:
            scalars[S_STEP_MODE_S] = max(0.0, scalars[S_STEP_MODE_S] - dt)
        release = prm[P_LANDING_RELEASE_MPS] * dt
        any_hold = False
        for i in range(6):
            if support[i] and prm[P_HOLD_ALLOWED] != 0.0:
                hold_z[i] = max(0.0, landing_z[i] - prm[P_LANDING_PRESS_M] - z[i])
            else:
                hold_z[i] = max(0.0, hold_z[i] - release)
            any_hold = any_hold or hold_z[i] != 0.0
        if any_hold or scalars[S_STEP_MODE_S] != 0.0:
            for i in range(6):
                out[i, 0], out[i, 1] = offset[i, 0], offset[i, 1]
                out[i, 2] = offset[i, 2] + (hold_z[i] + lift[i])
            changed = True
    if prm[P_ENABLED] == 0.0:
        return changed
    fx = fy = fz = 0.0
    n_support = 0
    for i in range(6):
        if support[i]:
            fx, fy, fz = fx + force[i, 0], fy + force[i, 1], fz + force[i, 2]
            n_support += 1
    if n_support > 0:
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if norm > prm[P_MIN_SUPPORT_FORCE_N] and fz > 0.0:
            a = min(1.0, dt / max(prm[P_FILTER_TIME_S], dt))
            scalars[S_UP] += a * (fx / norm - scalars[S_UP])
            scalars[S_UP + 1] += a * (fy / norm - scalars[S_UP + 1])
            scalars[S_UP + 2] += a * (fz / norm - scalars[S_UP + 2])
    pitch = math.atan2(-scalars[S_UP], scalars[S_UP + 2])     # rotation about y: > 0 nose down
    dead_band = math.radians(prm[P_DEAD_BAND_DEG])
    error = pitch - min(max(pitch, -dead_band), dead_band)
    rate = math.radians(prm[P_MAX_RATE_DPS])
    limit = math.radians(prm[P_MAX_ANGLE_DEG])
    # feet fixed in the world: rotating the targets by delta turns the body by -delta
    delta = min(max(scalars[S_DELTA] + min(max(prm[P_GAIN_PER_S] * error, -rate), rate) * dt, -limit), limit)
    scalars[S_DELTA] = delta
    if delta == 0.0:
        return changed
    if not changed:
        for i in range(6):
            for k in range(3):
                out[i, k] = offset[i, k]
    c, s = math.cos(delta), math.sin(delta)
    for i in range(6):
        x, z = feet[i, 0], feet[i, 2]
        out[i, 0] += c * x + s * z - x
        out[i, 2] += -s * x + c * z - z
    return True


class PostureControl:
    """``offsets(offset, feet_body, contact_state, dt)`` -> the reflex offsets plus the posture rotation of the
    foot targets (``offset`` itself while disabled or levelled). ``pitch_deg``: the filtered body pitch
    (positive nose down, the rotation about base_link y), ``angle_deg`` the applied target rotation. The state
    lives in the arrays of ``kernel_arrays()``, which the walking layer's fused step (step_kernel.py) runs
    ``posture_step`` on; ``offsets`` runs the same kernel."""

    def __init__(self, params: PostureParams):
        self.p = p = params
        self.prm = np.zeros(PARAMETER_COUNT)
        for index, value in ((P_ENABLED, p.enabled), (P_HOLD_ENABLED, p.landing_hold_enabled),
                             (P_DEAD_BAND_DEG, p.dead_band_deg), (P_GAIN_PER_S, p.gain_per_s),
                             (P_MAX_RATE_DPS, p.max_rate_dps), (P_MAX_ANGLE_DEG, p.max_angle_deg),
                             (P_FILTER_TIME_S, p.filter_time_s), (P_MIN_SUPPORT_FORCE_N, p.min_support_force_n),
                             (P_LANDING_PRESS_M, p.landing_press_m), (P_LANDING_RELEASE_MPS, p.landing_release_mps),
                             (P_STEP_MODE_RISE_M, p.step_mode_rise_m), (P_STEP_MODE_TIME_S, p.step_mode_time_s),
                             (P_STEP_HEIGHT_GAIN, p.step_height_gain)):
            self.prm[index] = float(value)
        self.scalars = np.zeros(SCALAR_COUNT)
        self.legs = np.zeros((3, 6))
        self.out = np.zeros((6, 3))
        self.set_reflexes_enabled(True, True)
        self.reset()

    @property
    def active(self) -> bool:
        """Whether ``offsets`` can change anything (levelling, or the landing hold / step mode, enabled)."""
        return bool(self.p.enabled or self.p.landing_hold_enabled)

    def set_reflexes_enabled(self, stretch: bool, elevator: bool):
        """The landing hold belongs with the stretch reflex (its mirror), the step mode with the elevator reflex
        (a higher swing over an edge): each acts only while that reflex is enabled, so that "reflexes off" keeps
        the thesis' contrast (Fig. 4.16-4.19)."""
        self.prm[P_HOLD_ALLOWED], self.prm[P_STEP_MODE_ALLOWED] = float(bool(stretch)), float(bool(elevator))

    def reset(self):
        self.scalars[:] = 0.0
        self.scalars[S_UP + 2] = 1.0
        self.legs[:] = 0.0

    def kernel_arrays(self) -> tuple:
        """(parameters, scalar state, per-leg state, output offsets) in ``posture_step``'s order."""
        return self.prm, self.scalars, self.legs, self.out

    @property
    def up(self) -> np.ndarray:
        """The filtered up direction in base_link (from the summed support forces)."""
        return self.scalars[S_UP:S_UP + 3].copy()

    @property
    def delta(self) -> float:
        """The applied target rotation about base_link y (rad)."""
        return float(self.scalars[S_DELTA])

    @property
    def step_mode_s(self) -> float:
        return float(self.scalars[S_STEP_MODE_S])

    @property
    def pitch_deg(self) -> float:
        return math.degrees(math.atan2(-self.scalars[S_UP], self.scalars[S_UP + 2]))

    @property
    def angle_deg(self) -> float:
        return math.degrees(self.delta)

    def offsets(self, offset: np.ndarray, feet_body: np.ndarray, contact_state, dt: float) -> np.ndarray:
        support = np.ascontiguousarray(contact_state.support, dtype=np.bool_)
        force = np.ascontiguousarray(contact_state.force, dtype=float)
        if posture_step(self.prm, self.scalars, self.legs, np.ascontiguousarray(offset, float),
                        np.ascontiguousarray(feet_body, float), support, force, float(dt), self.out):
            return self.out.copy()
        return offset
