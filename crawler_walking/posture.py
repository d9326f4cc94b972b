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

Parameters: section ``posture`` of params/walking.yaml. Measured on step_up_8cm (full contact model, 40 s):
levelling alone keeps the pitch below 9.6 deg (16-19 deg without) but the climb stalls at 0.31 m; with the landing
hold and step mode below (and the swing's lift-first profile, trajectory.py) the step is crossed, 1.38 m in 40 s
(docs/fidelity.md).

Landing hold and step mode (``_landing_hold``, independent of ``enabled``): a foot landing above the stance plane is
held near its landing point rather than pressed down to the plane, and after a landing on a step the swings lift
higher for a while.
"""
import math
from dataclasses import dataclass

import numpy as np

from .params_section import from_section


@dataclass
class PostureParams:
    enabled: bool = False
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


class PostureControl:
    """``offsets(offset, feet_body, contact_state, dt)`` -> the reflex offsets plus the posture rotation of the
    foot targets (``offset`` itself while disabled or levelled). ``pitch_deg``: the filtered body pitch
    (positive nose down, the rotation about base_link y), ``angle_deg`` the applied target rotation."""

    def __init__(self, params: PostureParams):
        self.p = params
        self.hold_allowed = self.step_mode_allowed = True
        self.reset()

    @property
    def active(self) -> bool:
        """Whether ``offsets`` can change anything (levelling, or the landing hold / step mode, enabled)."""
        return bool(self.p.enabled or self.p.landing_hold_enabled)

    def set_reflexes_enabled(self, stretch: bool, elevator: bool):
        """The landing hold belongs with the stretch reflex (its mirror), the step mode with the elevator reflex
        (a higher swing over an edge): each acts only while that reflex is enabled, so that "reflexes off" keeps
        the thesis' contrast (Fig. 4.16-4.19)."""
        self.hold_allowed, self.step_mode_allowed = bool(stretch), bool(elevator)

    def reset(self):
        self.up = np.array([0.0, 0.0, 1.0])
        self.delta = 0.0
        self.landing_z = np.zeros(6)
        self.hold_z = np.zeros(6)
        self.prev_support = np.zeros(6, bool)
        self.step_mode_s = 0.0

    def _landing_hold(self, offset, feet_body, contact_state, dt):
        """Landing hold: a foot that finds support above the stance plane (on a step face or its top) keeps its
        target ``landing_press_m`` below the point where it landed instead of being driven down to the stance
        plane; the compliant leg would otherwise press it into the ground with a force along the body's -z,
        which on a pitched body and a slanted face points outside the friction cone. The stretch reflex is the
        mirror (support missing: extend); on the flat a foot lands within the press depth, so nothing changes.

        Step mode: for ``step_mode_time_s`` after a high landing (more than ``step_mode_rise_m`` above the
        stance plane: a step, not the compliance of the flat) every swing's elevation above the stance plane is scaled by ``step_height_gain``, so that the
        feet clear the upper edge of the face they stand on (30 -> 45 mm step height)."""
        p = self.p
        sup = np.asarray(contact_state.support, bool)
        z = feet_body[:, 2] + offset[:, 2]
        plane = float(feet_body[:, 2].min())          # the stance plane (stance targets sit on it)
        lift = (p.step_height_gain - 1.0) * (feet_body[:, 2] - plane) if self.step_mode_s > 0.0 else 0.0
        z = z + lift                                  # where the foot is sent before the hold
        landed = sup & ~self.prev_support
        self.landing_z[landed] = z[landed]
        self.prev_support = sup.copy()
        if self.step_mode_allowed and (landed & (z - plane > p.step_mode_rise_m)).any():
            self.step_mode_s = p.step_mode_time_s
        else:
            self.step_mode_s = max(0.0, self.step_mode_s - dt)
        keep = np.maximum(0.0, self.landing_z - p.landing_press_m - z)
        step = p.landing_release_mps * dt
        held = sup & self.hold_allowed
        self.hold_z = np.where(held, keep, np.maximum(0.0, self.hold_z - step))
        if not self.hold_z.any() and self.step_mode_s == 0.0:
            return offset
        out = offset.copy()
        out[:, 2] += self.hold_z + lift
        return out

    @property
    def pitch_deg(self) -> float:
        return math.degrees(math.atan2(-self.up[0], self.up[2]))

    @property
    def angle_deg(self) -> float:
        return math.degrees(self.delta)

    def offsets(self, offset: np.ndarray, feet_body: np.ndarray, contact_state, dt: float) -> np.ndarray:
        p = self.p
        if p.landing_hold_enabled:
            offset = self._landing_hold(offset, feet_body, contact_state, dt)
        if not p.enabled:
            return offset
        sup = contact_state.support
        if sup.any():
            f = contact_state.force[sup].sum(axis=0)
            n = float(np.linalg.norm(f))
            if n > p.min_support_force_n and f[2] > 0.0:
                a = min(1.0, dt / max(p.filter_time_s, dt))
                self.up += a * (f / n - self.up)
        pitch = math.atan2(-self.up[0], self.up[2])     # rotation about y: > 0 nose down
        db = math.radians(p.dead_band_deg)
        err = pitch - min(max(pitch, -db), db)
        rate = math.radians(p.max_rate_dps)
        lim = math.radians(p.max_angle_deg)
        # feet fixed in the world: rotating the targets by delta turns the body by -delta
        self.delta = min(max(self.delta + min(max(p.gain_per_s * err, -rate), rate) * dt, -lim), lim)
        if self.delta == 0.0:
            return offset
        c, s = math.cos(self.delta), math.sin(self.delta)
        x, z = feet_body[:, 0], feet_body[:, 2]
        rot = np.zeros_like(feet_body)
        rot[:, 0] = c * x + s * z - x
        rot[:, 2] = -s * x + c * z - z
        return offset + rot
