"""Cruse-rule gait coordination of the DLR Crawler (thesis sec. 4.2, 4.3, 5.2). No ROS imports.

Each leg is a hybrid oscillator (stance / swing). Its foot, projected onto the common plane, moves inside the
AEP/PEP circles centred at the leg workspace centre. Mechanisms 1-3 of the neighbours modulate its PEP radius
(eq. 4.1-4.3); mechanism 0 lets a leg start its return stroke only when all neighbours stand. A leg held by
mechanism 0 keeps stancing radially out of its PEP circle; at r_pep_max it stops and raises a central stop
(all stance feet stop) until the blocking neighbour has finished its swing.

``GaitBatch`` is the vectorised state machine for a batch of robots (arrays (n, 6, ...)): the kinematic gait
simulator runs hundreds of commands at once with it. ``Coordinator`` is one robot (n = 1) with the walking
layer's hooks (safety value, external central stops, paused swings) and the IK of the foot targets.
"""
from dataclasses import dataclass, field
import math
from typing import Dict, Iterable, Optional, Sequence

import numpy as np

from crawler_msgs_py.params import ParameterError

from . import network as net
from .kinematics import LegKinematics
from .params_section import check_section, section_specs
from .trajectory import aep_targets, swing_height

STANCE, SWING, LOST = 0, 1, 2
LEGS = net.LEGS

# Which fields belong to which walking.yaml section (names in the file = field names, except _FILE_NAME).
_SECTIONS = {
    'coordination': ('r_pep_nom_m', 'r_pep_max_m', 'r_aep_nom_m', 'v_swing_m_s', 't_m1_s', 'min_swing_time_s',
                     'mechanisms_enabled', 'waves'),
    'weights': ('k1_mm', 'k2_mm', 'k3_mm', 'rearward_k2_mm'),
    'leg_loss': ('loss_k1_mm', 'loss_k2_mm', 'apply_cog_shift', 'cog_shift_lateral_m',
                 'cog_shift_longitudinal_m', 'stiffness_factor', 'disable_reflexes', 'rest_lift_m',
                 'rest_transition_s'),
    'trajectory': ('step_height_m',),
    'body': ('height_m', 'reach_m', 'adjust_rate_m_s'),
}
_FILE_NAME = {'loss_k1_mm': 'k1_mm', 'loss_k2_mm': 'k2_mm'}   # leg_loss.k1_mm in the file


@dataclass
class CoordinationParams:
    """Parameters of sections coordination, weights, leg_loss, trajectory, body (defaults = thesis)."""
    # coordination (Table 4.1)
    r_pep_nom_m: float = 0.040
    r_pep_max_m: float = 0.050
    r_aep_nom_m: float = 0.040
    v_swing_m_s: float = 0.100
    t_m1_s: float = 0.1
    min_swing_time_s: float = 0.2      # floor for very short return strokes (e.g. after a command reversal)
    mechanisms_enabled: Sequence[bool] = (True, True, True, True)
    waves: str = 'forward'             # 'rearward': the four k2 changes of Fig. 4.8
    # weights (mm, sender+receiver keys)
    k1_mm: Dict[str, float] = field(default_factory=lambda: dict(net.DEFAULT_K1_MM))
    k2_mm: Dict[str, float] = field(default_factory=lambda: dict(net.DEFAULT_K2_MM))
    k3_mm: Dict[str, float] = field(default_factory=lambda: dict(net.DEFAULT_K3_MM))
    rearward_k2_mm: Dict[str, float] = field(default_factory=lambda: dict(net.REARWARD_K2_MM))
    # leg_loss (Table 5.1, sec. 5.3)
    loss_k1_mm: Dict[str, float] = field(default_factory=lambda: dict(net.LOSS_K1_MM))
    loss_k2_mm: Dict[str, float] = field(default_factory=lambda: dict(net.LOSS_K2_MM))
    apply_cog_shift: bool = True
    cog_shift_lateral_m: float = 0.020
    cog_shift_longitudinal_m: float = 0.020
    stiffness_factor: float = 2.0      # applied by the walking node to the joint stiffness while a leg is lost
    disable_reflexes: bool = False     # idem, for the reflexes of the remaining legs
    rest_lift_m: float = 0.035         # resting pose of a lost leg: lifted this much above the stance height
    rest_transition_s: float = 0.5
    # trajectory (sec. 4.3)
    step_height_m: float = 0.030
    # body
    height_m: float = 0.085            # body (hip plane) height above the feet; robot.yaml nominal
    reach_m: float = 0.072             # workspace centre: foot reach along -y of B (robot.yaml nominal)
    adjust_rate_m_s: float = 0.02      # rate limit of body height / offset changes

    # ranges of the specs (crawler_walking.params_section; others: [0, inf))
    PARAM_RANGES = {'r_pep_nom_m': (1e-4, 0.5), 'r_pep_max_m': (1e-4, 0.5), 'r_aep_nom_m': (1e-4, 0.5),
                    'v_swing_m_s': (1e-4, 10.0), 't_m1_s': (0.0, 10.0), 'min_swing_time_s': (1e-3, 10.0),
                    'stiffness_factor': (0.1, 10.0), 'rest_transition_s': (1e-3, 10.0),
                    'height_m': (1e-3, 1.0), 'reach_m': (1e-3, 1.0), 'adjust_rate_m_s': (1e-4, 1.0),
                    'cog_shift_lateral_m': (0.0, 0.2), 'cog_shift_longitudinal_m': (0.0, 0.2),
                    'step_height_m': (0.0, 0.2), 'rest_lift_m': (0.0, 0.2), 'k1_mm': (0.0, 100.0),
                    'k2_mm': (0.0, 100.0), 'k3_mm': (0.0, 100.0), 'rearward_k2_mm': (0.0, 100.0),
                    'loss_k1_mm': (0.0, 100.0), 'loss_k2_mm': (0.0, 100.0)}
    PARAM_CHOICES = {'waves': ('forward', 'rearward')}

    # ------------------------------------------------------------------ io
    @classmethod
    def specs(cls, defaults: Optional[dict] = None) -> list:
        """[Param] of the five sections (``defaults``: nested walking.yaml values replacing the code's)."""
        out = []
        for section, names in _SECTIONS.items():
            out += section_specs(cls, section, _FILE_NAME, names, (defaults or {}).get(section))
        return out

    @classmethod
    def from_checked(cls, d: Optional[dict], source: Optional[str] = None) -> dict:
        """{field: typed value} of the owned sections of the nested dict ``d``, checked against the specs."""
        kw = {}
        for section, names in _SECTIONS.items():
            values = check_section(section_specs(cls, section, _FILE_NAME, names), (d or {}).get(section),
                                   section, source)
            field_of = {_FILE_NAME.get(n, n): n for n in names}
            kw.update({field_of[k]: v for k, v in values.items()})
        return kw

    @classmethod
    def from_dict(cls, d: Optional[dict] = None, source: Optional[str] = None) -> 'CoordinationParams':
        """From the nested walking.yaml dict (``ros__parameters`` content); missing keys keep the defaults,
        unknown keys and bad values in the owned sections raise ParameterError naming ``section.key``, other
        sections are ignored (contact, reflexes, ... belong to other parts of the walking layer)."""
        p = cls(**cls.from_checked(d, source))
        p.validate()
        return p

    def to_dict(self) -> dict:
        out = {}
        for section, names in _SECTIONS.items():
            sec = {}
            for n in names:
                v = getattr(self, n)
                if isinstance(v, dict):
                    v = {k: float(x) for k, x in v.items()}
                elif isinstance(v, (tuple, list)):
                    v = [bool(x) for x in v]
                sec[_FILE_NAME.get(n, n)] = v
            out[section] = sec
        return out

    def validate(self):
        """Every field against its spec (type, range, choices), then the rules between fields."""
        typed = CoordinationParams.from_checked(self.to_dict())
        for name, value in typed.items():
            setattr(self, name, tuple(value) if name == 'mechanisms_enabled' else value)
        if self.r_pep_max_m < self.r_pep_nom_m:
            raise ParameterError(f'must be >= coordination.r_pep_nom_m = {self.r_pep_nom_m}',
                                 'coordination.r_pep_max_m', self.r_pep_max_m)
        if len(self.mechanisms_enabled) != 4:
            raise ParameterError('expected 4 booleans (mechanisms 0..3)', 'coordination.mechanisms_enabled',
                                 list(self.mechanisms_enabled))
        for n in ('k1_mm', 'k2_mm', 'k3_mm', 'rearward_k2_mm', 'loss_k1_mm', 'loss_k2_mm'):
            net.table_to_matrix(getattr(self, n))   # raises on bad keys / values

    # ------------------------------------------------------------------ derived
    def k2_effective(self) -> dict:
        k2 = dict(self.k2_mm)
        if self.waves == 'rearward':
            k2.update(self.rearward_k2_mm)
        return k2

    def weights(self, lost: Sequence[str] = ()):
        """(W (4, 6, 6), A (6, 6)) for this set of lost legs (see network.build_weights)."""
        return net.build_weights(self.k1_mm, self.k2_effective(), self.k3_mm, lost,
                                 self.loss_k1_mm, self.loss_k2_mm, self.mechanisms_enabled)

    def cog_shift(self, lost: Iterable[str]) -> np.ndarray:
        """Body (COG) offset in base_link for a set of lost legs (sec. 5.3): away from each lost leg, laterally
        and, for front/hind legs, longitudinally. Zero when apply_cog_shift is off."""
        off = np.zeros(2)
        if not self.apply_cog_shift:
            return off
        for leg in lost:
            side = 1.0 if leg[0] == 'L' else -1.0
            off[1] -= side * self.cog_shift_lateral_m
            if leg[1] == '1':
                off[0] -= self.cog_shift_longitudinal_m
            elif leg[1] == '3':
                off[0] += self.cog_shift_longitudinal_m
        return off


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class GaitBatch:
    """Coordination state of n robots with the same parameters and lost legs, stepped together.

    Foot positions are kept relative to each leg's circle centre in the common plane (``f``, (n, 6, 2));
    in base_link a foot is at ``centre + f - offset`` (offset = body / COG shift), z = ``z`` (n, 6).
    """

    def __init__(self, centres_xy: np.ndarray, params: CoordinationParams, n: int = 1, lost: Sequence[str] = ()):
        self.p = params
        self.n = int(n)
        self.c = np.asarray(centres_xy, float)[:, :2].copy()       # (6, 2)
        self._c_list = self.c.tolist()
        self.lost = ()
        self.lost_mask = np.zeros(6, bool)
        self.W, self.A = params.weights(())
        self._Wm = np.ascontiguousarray(self.W[1:])
        self._A_f = self.A.astype(float)
        self.reset()
        if lost:
            self.set_lost(lost, immediate=True)

    # ------------------------------------------------------------------ state
    def reset(self, f_xy: np.ndarray = None):
        n = self.n
        self.phase = np.zeros((n, 6), np.int8)
        self.f = np.zeros((n, 6, 2)) if f_xy is None else np.broadcast_to(np.asarray(f_xy, float),
                                                                             (n, 6, 2)).copy()
        self.height = np.full(n, self.p.height_m)
        self.height_target = self.height.copy()
        self.offset = np.zeros((n, 2))
        self.offset_target = np.zeros((n, 2))
        self.z = np.broadcast_to(-self.height[:, None], (n, 6)).copy()
        self.s = np.zeros((n, 6))
        self.rate = np.zeros((n, 6))
        self.start = np.zeros((n, 6, 2))
        self.target = np.zeros((n, 6, 2))
        self.z0 = self.z.copy()
        self.t_td = np.full((n, 6), 1e9)          # time since touch-down (mechanism 1 timing)
        self.waiting = np.zeros((n, 6), bool)
        self.recovering = np.zeros((n, 6), bool)
        self.held = np.zeros((n, 6), bool)
        self.cmd = np.zeros((n, 3))
        self.r_pep = np.full((n, 6), self.p.r_pep_nom_m)
        self.contrib = np.zeros((n, 4, 6))
        self.central_stop = np.zeros(n, bool)
        self.internal_stop = np.zeros(n, bool)
        self.swing_started = np.zeros((n, 6), bool)
        self.touchdown = np.zeros((n, 6), bool)
        self.stance_vel = np.zeros((n, 6, 2))
        self.foot_vel = np.zeros((n, 6, 3))
        self.lost_from = np.zeros((n, 6, 3))
        self.lost_t = np.zeros((n, 6))
        self.any_recovering = False
        self._M = np.zeros((n, 3, 6))
        self._no_event = np.zeros((n, 6), bool)
        self._no_event.flags.writeable = False       # shared 'nothing happened' array, never written
        self._no_stop = np.zeros(n, bool)
        self._no_stop.flags.writeable = False
        for k in np.flatnonzero(self.lost_mask):
            self.phase[:, k] = LOST
            self.lost_t[:, k] = 1e9
            self.lost_from[:, k, :2] = 0.0
            self.lost_from[:, k, 2] = -self.height
        self._lost_pose_update(0.0)

    def set_lost(self, lost: Iterable[str], immediate: bool = False):
        """Rewire the network now (Table 5.1); newly lost legs go to rest, recovered legs step back in."""
        lost = tuple(sorted(set(lost), key=LEGS.index))
        for l in lost:
            if l not in LEGS:
                raise ValueError(f'unknown leg {l!r}, expected one of {LEGS}')
        new_mask = np.array([l in lost for l in LEGS])
        self.W, self.A = self.p.weights(lost)
        self._Wm = np.ascontiguousarray(self.W[1:])
        self._A_f = self.A.astype(float)
        newly = new_mask & ~self.lost_mask
        back = self.lost_mask & ~new_mask
        for k in np.flatnonzero(newly):
            self.lost_from[:, k, :2] = self.foot_xy_rel()[:, k]
            self.lost_from[:, k, 2] = self.z[:, k]
            self.phase[:, k] = LOST
            self.lost_t[:, k] = 1e9 if immediate else 0.0
            self.waiting = self.waiting.copy()
            self.held = self.held.copy()
            self.waiting[:, k] = self.recovering[:, k] = self.held[:, k] = False
        for k in np.flatnonzero(back):
            # Recovery: treated as a swing waiting for its neighbours to stand, then a return stroke to the AEP.
            self.phase[:, k] = SWING
            self.recovering[:, k] = True
            self.any_recovering = True
            self.s[:, k] = 0.0
        self.lost = lost
        self.lost_mask = new_mask
        if immediate:
            self._lost_pose_update(0.0)

    _BATCH_ARRAYS = ('phase', 'f', 'height', 'height_target', 'offset', 'offset_target', 'z', 's', 'rate',
                     'start', 'target', 'z0', 't_td', 'waiting', 'recovering', 'held', 'cmd', 'r_pep', 'contrib',
                     'central_stop', 'internal_stop', 'swing_started', 'touchdown', 'stance_vel', 'foot_vel',
                     'lost_from', 'lost_t', '_M')

    def take(self, idx):
        """Keep only the robots idx (the simulator drops commands already classified unstable)."""
        idx = np.asarray(idx)
        for name in self._BATCH_ARRAYS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
        self.n = len(idx)
        self._no_event = np.zeros((self.n, 6), bool)
        self._no_event.flags.writeable = False
        self._no_stop = np.zeros(self.n, bool)
        self._no_stop.flags.writeable = False
        self.any_recovering = bool(self.recovering.any())

    def foot_xy_rel(self) -> np.ndarray:
        """Current foot xy relative to the circle centres (swing: on its straight line)."""
        return self.f

    def feet_body(self) -> np.ndarray:
        """(n, 6, 3) foot positions in base_link."""
        out = np.empty((self.n, 6, 3))
        out[..., :2] = self.c + self.f - self.offset[:, None, :]
        out[..., 2] = self.z
        return out

    def set_command(self, cmd):
        self.cmd = np.broadcast_to(np.asarray(cmd, float), (self.n, 3)).copy()

    def _lost_pose_update(self, dt):
        if not self.lost_mask.any():
            return
        k = self.lost_mask
        self.lost_t[:, k] += dt
        tau = self.lost_t[:, k] / self.p.rest_transition_s
        # Lift first (z over the first half), then move to the workspace centre.
        sz = _smoothstep(2.0 * tau)
        sxy = _smoothstep(tau)
        z_rest = -self.height[:, None] + self.p.rest_lift_m
        self.f[:, k] = self.lost_from[:, k, :2] * (1.0 - sxy)[..., None]
        self.z[:, k] = self.lost_from[:, k, 2] + (z_rest - self.lost_from[:, k, 2]) * sz

    # ------------------------------------------------------------------ step
    def step(self, dt: float, contact: np.ndarray = None, require_support: np.ndarray = None,
             external_stop: np.ndarray = None, paused: np.ndarray = None):
        """Advance all robots by dt. contact (n, 6) bool or None (ideal touch-down), require_support (n, 6),
        external_stop (n,) bool, paused (n, 6) bool (swing progress frozen)."""
        if self.n == 1:
            return self._step_one(dt, contact, require_support, external_stop, paused)
        p = self.p
        phase = self.phase
        n = self.n
        mx, mn = np.maximum, np.minimum
        # Body height / offset, rate limited (the feet in stance stay put in the world while the body moves).
        lim = p.adjust_rate_m_s * dt
        if (self.height != self.height_target).any():
            self.height += mx(mn(self.height_target - self.height, lim), -lim)
        if (self.offset != self.offset_target).any():
            self.offset += mx(mn(self.offset_target - self.offset, lim), -lim)

        # 1. swings progress; at their end they enter stance (or wait for support)
        swing = phase == SWING
        self.swing_started = self._no_event
        self.touchdown = self._no_event
        self.t_td += dt
        if swing.any():
            active = swing & ~self.waiting & ~self.recovering
            if paused is not None:
                active &= ~paused
            s = np.where(active, mn(self.s + self.rate * dt, 1.0), self.s)
            self.s = s
            ended = (active & (s >= 1.0)) | self.waiting
            if ended.any():
                if contact is not None:
                    ok = np.asarray(contact, bool)
                    if require_support is not None:
                        ok = ok | ~np.asarray(require_support, bool)
                    td = ended & ok
                    self.waiting = ended & ~ok
                else:
                    td = ended
                    self.waiting = self._no_event
                if td.any():
                    phase[td] = STANCE
                    self.t_td[td] = 0.0
                    self.touchdown = td
            # swing foot positions (straight line + height polynomial); finished swings sit at their target
            mv = swing & ~self.recovering
            line = self.start + s[..., None] * (self.target - self.start)
            self.f = np.where(mv[..., None], line, self.f)
            zs = swing_height(s, self.z0, -self.height[:, None], p.step_height_m)
            self.z = np.where(mv & (phase == SWING), zs, self.z)

        stance = phase == STANCE
        self.z = np.where(stance, -self.height[:, None], self.z)

        # 2. mechanism outputs of every sender and the PEP radius of every receiver (eq. 4.1, 4.2)
        f = self.f
        fx, fy = f[..., 0], f[..., 1]
        cmd = self.cmd
        w = cmd[:, 2:3]
        # stance foot velocity -(v + w x p), p = foot in base_link
        vxs = -(cmd[:, 0:1] - w * (self.c[:, 1] + fy - self.offset[:, 1:2]))
        vys = -(cmd[:, 1:2] + w * (self.c[:, 0] + fx - self.offset[:, 0:1]))
        speed = np.sqrt(vxs * vxs + vys * vys)
        rad2 = fx * fx + fy * fy
        rad = np.sqrt(rad2)
        r_nom = p.r_pep_nom_m
        # d_pep: distance to the nominal PEP circle along the foot velocity (Fig. 4.3)
        inv = 1.0 / mx(speed, 1e-12)
        b = (fx * vxs + fy * vys) * inv
        disc = b * b - rad2 + r_nom * r_nom
        d_pep = np.where((disc >= 0.0) & (speed > 1e-12), -b + np.sqrt(mx(disc, 0.0)), r_nom - rad)
        M = self._M
        M[:, 0] = (phase == SWING) | (stance & (self.t_td < p.t_m1_s))
        M[:, 1] = stance
        M[:, 1] *= -1.0
        M[:, 2] = np.where(stance, mn(d_pep * (0.5 / r_nom) - 1.0, 0.0), 0.0)
        contrib = np.matmul(M.transpose(1, 0, 2), self._Wm)          # (3, n, 6): per mechanism, receiver
        r_pep = mn(mx(r_nom + contrib[0] + contrib[1] + contrib[2], 0.0), p.r_pep_max_m)
        self.r_pep = r_pep

        # 3. step requests: a stance foot on/outside its PEP circle, moving outwards; mechanism 0 arbitration
        req = stance & (rad >= r_pep - 1e-12) & (b > 0.0)
        if self.any_recovering:
            req |= self.recovering
        if req.any():
            granted = np.zeros((n, 6), bool)
            busy = phase != STANCE
            prio = np.where(self.recovering, 1.0, rad - r_pep)
            rows = np.arange(n)
            for _ in range(6):
                blocked = (busy @ self._A_f.T) > 0.0
                cand = req & ~granted & ~blocked
                any_c = cand.any(axis=1)
                if not any_c.any():
                    break
                k = np.argmax(np.where(cand, prio, -np.inf), axis=1)
                r = rows[any_c]
                granted[r, k[any_c]] = True
                busy[r, k[any_c]] = True
            held = req & ~granted & ~self.recovering
            self.held = held
            self.internal_stop = (held & (rad >= p.r_pep_max_m - 1e-9)).any(axis=1)
        else:
            granted = None
            self.held = held = self._no_event
            self.internal_stop = self._no_stop
        stop = self.internal_stop if external_stop is None else (self.internal_stop | external_stop)
        self.central_stop = stop

        # 4. return strokes start at the granted legs: straight line to the AEP target of the current command
        if granted is not None and granted.any():
            C = self.c - self.offset[:, None, :]
            tgt = aep_targets(C, self.cmd, p.r_aep_nom_m)
            L = np.sqrt(np.sum((tgt - f) ** 2, axis=-1))
            dur = mx(L / p.v_swing_m_s, p.min_swing_time_s)
            g = granted
            self.start = np.where(g[..., None], f, self.start)
            self.target = np.where(g[..., None], tgt, self.target)
            self.rate = np.where(g, 1.0 / dur, self.rate)
            self.s = np.where(g, 0.0, self.s)
            self.z0 = np.where(g, self.z, self.z0)
            phase[g] = SWING
            self.recovering = self.recovering & ~g
            self.any_recovering = bool(self.recovering.any())
            self.swing_started = g
            stance = phase == STANCE

        # 5. stance motion opposite to the body twist; no stance foot passes r_pep_max (clip the whole body step)
        moving = stance & ~stop[:, None]
        dvx, dvy = vxs * dt, vys * dt
        nx, ny = fx + dvx, fy + dvy
        rmax = p.r_pep_max_m
        over = moving & ((nx * nx + ny * ny) > rmax * rmax) & (rad < rmax)
        if over.any():
            a2 = mx(dvx * dvx + dvy * dvy, 1e-30)
            bb = fx * dvx + fy * dvy
            frac_leg = (-bb + np.sqrt(mx(bb * bb - a2 * (rad2 - rmax * rmax), 0.0))) / a2
            frac = np.where(over, mn(mx(frac_leg, 0.0), 1.0), 1.0).min(axis=1, keepdims=True)
            sx, sy = frac * vxs, frac * vys
        else:
            sx, sy = vxs, vys
        sv = self.stance_vel
        sv[..., 0] = np.where(moving, sx, 0.0)
        sv[..., 1] = np.where(moving, sy, 0.0)
        self.f = f + sv * dt
        if self.lost_mask.any():
            self._lost_pose_update(dt)

        c = self.contrib
        c[:, 0] = np.where(held, mx(rad - r_pep, 0.0), 0.0)   # radial stance beyond the PEP (mechanism 0)
        c[:, 1:] = contrib.transpose(1, 0, 2)
        return self


    # ------------------------------------------------------------------ one robot, scalar
    def _sparse_weights(self):
        """Per receiver j: [(mechanism 1..3 index 0..2, sender i, weight)] of the non-zero weights; per leg the
        mechanism-0 neighbours. Rebuilt whenever the network is rewired (new arrays)."""
        if getattr(self, '_sparse_src', None) is not self._Wm or self._sparse_A is not self._A_f:
            Wm = self._Wm
            self._sparse = [[(m, i, float(Wm[m, i, j])) for m in range(3) for i in range(6) if Wm[m, i, j] != 0.0]
                            for j in range(6)]
            self._nbrs = [[k for k in range(6) if self._A_f[j, k] != 0.0] for j in range(6)]
            self._sparse_src, self._sparse_A = self._Wm, self._A_f
        return self._sparse, self._nbrs

    def _step_one(self, dt, contact=None, require_support=None, external_stop=None, paused=None):
        """``step`` for n = 1 as one scalar pass over the six legs (issue 7: the vectorised step costs ~100
        numpy calls on (1, 6) arrays at 1 kHz). Same formulas, same order of operations; the state stays in
        the batch arrays (read at the start, written back at the end)."""
        p = self.p
        sparse, nbrs = self._sparse_weights()
        R6 = range(6)
        ph = self.phase[0].tolist()
        h = float(self.height[0])
        ht = float(self.height_target[0])
        lim = p.adjust_rate_m_s * dt
        if h != ht:
            d = ht - h
            h += max(min(d, lim), -lim)
            self.height[0] = h
        off = self.offset[0]
        ot = self.offset_target[0]
        o0, o1 = float(off[0]), float(off[1])
        t0, t1 = float(ot[0]), float(ot[1])
        if o0 != t0 or o1 != t1:
            o0 += max(min(t0 - o0, lim), -lim)
            o1 += max(min(t1 - o1, lim), -lim)
            off[0], off[1] = o0, o1
        f = self.f[0].tolist()
        z = self.z[0].tolist()
        s = self.s[0].tolist()
        waiting = self.waiting[0].tolist()
        recovering = self.recovering[0].tolist()
        t_td = self.t_td[0]
        t_td += dt
        ttd = t_td.tolist()
        self.swing_started = self._no_event
        self.touchdown = self._no_event
        # 1. swings progress; at their end they enter stance (or wait for support)
        swing = [x == SWING for x in ph]
        s_changed = False
        if True in swing:
            rate = self.rate[0].tolist()
            pz = paused[0].tolist() if paused is not None else None
            active = [swing[i] and not waiting[i] and not recovering[i] and not (pz is not None and pz[i])
                      for i in R6]
            for i in R6:
                if active[i]:
                    v = s[i] + rate[i] * dt
                    s[i] = v if v < 1.0 else 1.0
                    s_changed = True
            ended = [(active[i] and s[i] >= 1.0) or waiting[i] for i in R6]
            if True in ended:
                if contact is not None:
                    cl = np.asarray(contact, bool).reshape(6).tolist()
                    if require_support is not None:
                        rl = np.asarray(require_support, bool).reshape(6).tolist()
                        ok = [cl[i] or not rl[i] for i in R6]
                    else:
                        ok = cl
                    td = [ended[i] and ok[i] for i in R6]
                    waiting = [ended[i] and not ok[i] for i in R6]
                    self.waiting = np.array([waiting])
                else:
                    td = ended
                    waiting = [False] * 6
                    self.waiting = self._no_event
                if True in td:
                    for i in R6:
                        if td[i]:
                            ph[i] = STANCE
                            ttd[i] = 0.0
                            t_td[i] = 0.0
                    self.touchdown = np.array([td])
            # swing foot positions (straight line + height polynomial); finished swings sit at their target
            start = self.start[0].tolist()
            target = self.target[0].tolist()
            z0 = self.z0[0].tolist()
            z1 = -h
            sh = p.step_height_m
            for i in R6:
                if swing[i] and not recovering[i]:
                    si = s[i]
                    a, b = start[i], target[i]
                    f[i] = [a[0] + si * (b[0] - a[0]), a[1] + si * (b[1] - a[1])]
                    if ph[i] == SWING:
                        sc = 0.0 if si < 0.0 else (1.0 if si > 1.0 else si)
                        zi0 = z0[i]
                        top = (zi0 if zi0 > z1 else z1) + sh
                        u = 2.0 * sc - 1.0
                        zb = zi0 if sc <= 0.5 else z1
                        z[i] = zb + (top - zb) * (1.0 - u * u)
        stance = [x == STANCE for x in ph]
        for i in R6:
            if stance[i]:
                z[i] = -h
        # 2. mechanism outputs of every sender and the PEP radius of every receiver (eq. 4.1, 4.2)
        cmd0, cmd1, w = self.cmd[0].tolist()
        cc = self._c_list
        r_nom = p.r_pep_nom_m
        rn2 = r_nom * r_nom
        t_m1 = p.t_m1_s
        vxs, vys, rad, rad2, bl = [0.0] * 6, [0.0] * 6, [0.0] * 6, [0.0] * 6, [0.0] * 6
        M0, M1, M2 = [0.0] * 6, [0.0] * 6, [0.0] * 6
        half = 0.5 / r_nom
        for i in R6:
            fx, fy = f[i]
            cx, cy = cc[i]
            # stance foot velocity -(v + w x p), p = foot in base_link
            vx = -(cmd0 - w * (cy + fy - o1))
            vy = -(cmd1 + w * (cx + fx - o0))
            vxs[i], vys[i] = vx, vy
            speed = math.sqrt(vx * vx + vy * vy)
            r2 = fx * fx + fy * fy
            rad2[i] = r2
            rad[i] = math.sqrt(r2)
            b = (fx * vx + fy * vy) * (1.0 / (speed if speed > 1e-12 else 1e-12))
            bl[i] = b
            if stance[i]:
                # d_pep: distance to the nominal PEP circle along the foot velocity (Fig. 4.3)
                disc = b * b - r2 + rn2
                if disc >= 0.0 and speed > 1e-12:
                    d_pep = -b + math.sqrt(disc)
                else:
                    d_pep = r_nom - rad[i]
                M1[i] = -1.0
                m2 = d_pep * half - 1.0
                M2[i] = m2 if m2 < 0.0 else 0.0
                if ttd[i] < t_m1:
                    M0[i] = 1.0
            elif ph[i] == SWING:
                M0[i] = 1.0
        Ms = (M0, M1, M2)
        contrib = [[0.0] * 6 for _ in range(3)]
        r_max = p.r_pep_max_m
        r_pep = [0.0] * 6
        for j in R6:
            for m, i, wt in sparse[j]:
                contrib[m][j] += Ms[m][i] * wt
            v = r_nom + contrib[0][j] + contrib[1][j] + contrib[2][j]
            v = v if v > 0.0 else 0.0
            r_pep[j] = v if v < r_max else r_max
        self.r_pep[0] = r_pep

        # 3. step requests: a stance foot on/outside its PEP circle, moving outwards; mechanism 0 arbitration
        req = [stance[i] and rad[i] >= r_pep[i] - 1e-12 and bl[i] > 0.0 for i in R6]
        if self.any_recovering:
            req = [req[i] or recovering[i] for i in R6]
        granted = None
        held = None
        if True in req:
            granted = [False] * 6
            busy = [x != STANCE for x in ph]
            prio = [1.0 if recovering[i] else rad[i] - r_pep[i] for i in R6]
            for _ in R6:
                best, k = None, -1
                for j in R6:
                    if req[j] and not granted[j] and not any(busy[q] for q in nbrs[j]):
                        if best is None or prio[j] > best:
                            best, k = prio[j], j
                if k < 0:
                    break
                granted[k] = busy[k] = True
            held = [req[i] and not granted[i] and not recovering[i] for i in R6]
            self.held = np.array([held])
            istop = any(held[i] and rad[i] >= p.r_pep_max_m - 1e-9 for i in R6)
            self.internal_stop = _ONE_TRUE if istop else self._no_stop
        else:
            self.held = self._no_event
            self.internal_stop = self._no_stop
            istop = False
        stop = istop if external_stop is None else (istop or bool(np.asarray(external_stop).reshape(-1)[0]))
        self.central_stop = _ONE_TRUE if stop else self._no_stop     # shared read-only flags, never written

        # 4. return strokes start at the granted legs: straight line to the AEP target of the current command
        if granted is not None and True in granted:
            r_aep = p.r_aep_nom_m
            start = self.start[0].tolist()
            target = self.target[0].tolist()
            rate = self.rate[0].tolist()
            z0 = self.z0[0].tolist()
            for i in R6:
                if not granted[i]:
                    continue
                Cx, Cy = cc[i][0] - o0, cc[i][1] - o1
                # aep_targets(): walking direction at the centre, -stance_velocity
                vx = -(-(cmd0 - w * Cy))
                vy = -(-(cmd1 + w * Cx))
                nv = math.sqrt(vx * vx + vy * vy)
                if nv > 1e-9:
                    tx, ty = r_aep * vx / nv, r_aep * vy / nv
                else:
                    tx = ty = 0.0
                fx, fy = f[i]
                dx, dy = tx - fx, ty - fy
                L = math.sqrt(dx * dx + dy * dy)
                dur = max(L / p.v_swing_m_s, p.min_swing_time_s)
                start[i] = [fx, fy]
                target[i] = [tx, ty]
                rate[i] = 1.0 / dur
                s[i] = 0.0
                s_changed = True
                z0[i] = z[i]
                ph[i] = SWING
                recovering[i] = False
            self.start = np.array([start])
            self.target = np.array([target])
            self.rate = np.array([rate])
            self.z0 = np.array([z0])
            self.recovering = np.array([recovering])
            self.any_recovering = True in recovering
            self.swing_started = np.array([granted])
            stance = [x == STANCE for x in ph]

        # 5. stance motion opposite to the body twist; no stance foot passes r_pep_max (clip the whole body step)
        moving = [stance[i] and not stop for i in R6]
        rmax = p.r_pep_max_m
        rmax2 = rmax * rmax
        frac = 1.0
        any_over = False
        for i in R6:
            if not moving[i]:
                continue
            fx, fy = f[i]
            dvx, dvy = vxs[i] * dt, vys[i] * dt
            nx, ny = fx + dvx, fy + dvy
            if (nx * nx + ny * ny) > rmax2 and rad[i] < rmax:
                any_over = True
                a2 = dvx * dvx + dvy * dvy
                a2 = a2 if a2 > 1e-30 else 1e-30
                bb = fx * dvx + fy * dvy
                disc = bb * bb - a2 * (rad2[i] - rmax2)
                fl = (-bb + math.sqrt(disc if disc > 0.0 else 0.0)) / a2
                fl = 0.0 if fl < 0.0 else (1.0 if fl > 1.0 else fl)
                if fl < frac:
                    frac = fl
        sv = self.stance_vel[0]
        svl = []
        for i in R6:
            if moving[i]:
                sx, sy = (frac * vxs[i], frac * vys[i]) if any_over else (vxs[i], vys[i])
            else:
                sx = sy = 0.0
            svl.append((sx, sy))
            fi = f[i]
            f[i] = [fi[0] + sx * dt, fi[1] + sy * dt]
        sv[:] = svl
        self.phase[0] = ph
        # written in place (a fresh array from the nested lists costs twice as much); outputs copy them
        self.f[0] = f
        self.z[0] = z
        if s_changed:
            self.s[0] = s
        if self.lost:           # = lost_mask.any(): set_lost/reset keep both in step
            self._lost_pose_update(dt)
        c = self.contrib[0]
        c[0] = [max(rad[i] - r_pep[i], 0.0) if held[i] else 0.0 for i in R6] if held is not None else 0.0
        c[1:] = contrib
        return self

class CoordinatorOutput:
    """One coordination step. Fields (arrays are per leg, in LEGS order, base_link):

    phase: np.ndarray                 # (6,) int: 0 stance, 1 swing, 2 lost
    foot_targets_body: np.ndarray     # (6, 3) base_link
    joint_targets: np.ndarray         # (6, 3) IK, saturated to the joint ranges
    reachable: np.ndarray             # (6,) bool
    swing_progress: np.ndarray        # (6,) 0..1
    pep_radius_m: np.ndarray          # (6,)
    mechanism_contributions: np.ndarray   # (6, 4) m, mechanisms 0..3 as applied to the PEP radius
    waiting_for_support: np.ndarray   # (6,) bool
    central_stop: bool
    central_stop_sources: tuple
    stance_velocity_body: np.ndarray  # (6, 3) stance foot velocity (0 for other legs and during a stop)
    foot_velocity_body: np.ndarray    # (6, 3) velocity of every foot target (finite difference)
    aep_targets: np.ndarray           # (6, 3) current AEP targets (base_link, at stance height)
    pep_centres: np.ndarray           # (6, 3) AEP/PEP circle centres (base_link, at stance height)
    swing_started: np.ndarray         # (6,) bool, event of this step
    touchdown: np.ndarray             # (6,) bool, event of this step
    held: np.ndarray                  # (6,) bool: requesting to step but held by mechanism 0
    stance_distance_m: np.ndarray     # (6,) distance of the foot from its circle centre
    body_height_m: float
    body_offset_xy_m: np.ndarray      # (2,) COG shift applied (incl. the automatic leg-loss shift)

    ``stance_velocity_body``, ``foot_velocity_body``, ``stance_distance_m`` and ``body_offset_xy_m`` are built on
    first access from what the step captured (the walking layer's 1 kHz step reads none of them, issue 7)."""

    FIELDS = ('phase', 'foot_targets_body', 'joint_targets', 'reachable', 'swing_progress', 'pep_radius_m',
              'mechanism_contributions', 'waiting_for_support', 'central_stop', 'central_stop_sources',
              'stance_velocity_body', 'foot_velocity_body', 'aep_targets', 'pep_centres', 'swing_started',
              'touchdown', 'held', 'stance_distance_m', 'body_height_m', 'body_offset_xy_m')
    _LAZY = frozenset(('stance_velocity_body', 'foot_velocity_body', 'stance_distance_m', 'body_offset_xy_m'))

    def __init__(self, phase, foot_targets_body, joint_targets, reachable, swing_progress, pep_radius_m,
                 mechanism_contributions, waiting_for_support, central_stop, central_stop_sources,
                 stance_velocity_body, foot_velocity_body, aep_targets, pep_centres, swing_started, touchdown,
                 held, stance_distance_m, body_height_m, body_offset_xy_m):
        loc = locals()
        self.__dict__.update({k: loc[k] for k in self.FIELDS})

    @classmethod
    def _of_step(cls, src, **eager):
        """Eager fields given; the lazy ones from ``src`` = (feet, previous feet or None, dt, stance xy velocity
        (6, 2), foot xy relative to the circle centres (6, 2), offset x, offset y), copies owned by this output."""
        out = cls.__new__(cls)
        out.__dict__.update(eager)
        out._src = src
        return out

    def __getattr__(self, name):       # only called for attributes not set yet: the lazy fields
        if name in CoordinatorOutput._LAZY and '_src' in self.__dict__:
            feet, last, dt, sv_xy, f_xy, o0, o1 = self.__dict__['_src']
            if name == 'stance_velocity_body':
                v = np.zeros((6, 3))
                v[:, :2] = sv_xy
            elif name == 'foot_velocity_body':
                v = np.zeros((6, 3)) if last is None or dt <= 0 else (feet - last) / dt
            elif name == 'stance_distance_m':
                v = np.hypot(f_xy[:, 0], f_xy[:, 1])
            else:
                v = np.array((o0, o1))
            self.__dict__[name] = v
            return v
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    def __repr__(self):
        return 'CoordinatorOutput(' + ', '.join(f'{k}={getattr(self, k)!r}' for k in self.FIELDS) + ')'


# external-stop flags handed to GaitBatch.step (read only there); shared instead of one new array per step
_ONE_TRUE = np.ones(1, bool)        # GaitBatch(n=1) central/internal stop set (read only, never written)
_ONE_TRUE.flags.writeable = False
_EXT_STOP = np.ones(1, bool)
_EXT_STOP.flags.writeable = False
_EXT_NONE = np.zeros(1, bool)
_EXT_NONE.flags.writeable = False


class Coordinator:
    """The gait coordination of one robot, stepped at the control rate by the walking layer."""

    def __init__(self, model, params: CoordinationParams = None):
        self.model = model
        self.params = params or CoordinationParams()
        p = self.params
        self.centres = model.nominal_foot_positions(p.height_m, p.reach_m)        # (6, 3)
        self.core = GaitBatch(self.centres, p, n=1)
        self._kin = LegKinematics(model)        # scalar IK, same results as model.ik (issue 7)
        self.require_support = np.ones(6, bool)
        self._stop_sources = set()
        self._paused = np.zeros((1, 6), bool)
        self._user_offset = np.zeros(2)
        self._last_targets = None
        self._aep_key = None
        self.reset()

    # ------------------------------------------------------------------ accessors
    @property
    def phase(self) -> np.ndarray:
        return self.core.phase[0].astype(int)

    @property
    def lost(self) -> tuple:
        return self.core.lost

    @property
    def command(self) -> np.ndarray:
        return self.core.cmd[0].copy()

    def stiffness_factor(self) -> float:
        """Factor the walking node applies to the joint stiffness now (x2 while a leg is lost, sec. 5.3)."""
        return self.params.stiffness_factor if self.core.lost else 1.0

    # ------------------------------------------------------------------ inputs
    def reset(self, foot_positions_body: np.ndarray = None):
        """All legs in stance; at the circle centres, or at the given foot positions (projected)."""
        f = None
        if foot_positions_body is not None:
            fp = np.asarray(foot_positions_body, float)
            if fp.shape != (6, 3) or not np.all(np.isfinite(fp)):
                raise ValueError('foot_positions_body: expected a finite (6, 3) array')
            f = (fp[:, :2] - self.centres[:, :2])[None]
        lost = self.core.lost
        self.core.lost_mask[:] = False
        self.core.lost = ()
        self.core.reset(f)
        self._stop_sources.clear()
        self._paused[:] = False
        self._last_targets = None
        if lost:
            self.set_lost(lost, immediate=True)
        self._apply_offset(immediate=True)

    def set_command(self, vx: float, vy: float, wz: float):
        v = np.array([vx, vy, wz], float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f'set_command: non-finite command {v}')
        self.core.cmd[0] = v

    def set_lost(self, legs: Iterable[str], immediate: bool = False):
        self.core.set_lost(legs, immediate=immediate)
        self._apply_offset(immediate=immediate)

    def set_body(self, height_m: float = None, offset_xy_m=None, immediate: bool = False):
        """Body height above the feet and body (COG) offset in base_link; changes are rate limited."""
        if height_m is not None:
            h = float(height_m)
            if not np.isfinite(h) or h <= 0:
                raise ValueError(f'set_body: height must be positive, got {height_m!r}')
            self.core.height_target[0] = h
            if immediate:
                self.core.height[0] = h
        if offset_xy_m is not None:
            o = np.asarray(offset_xy_m, float).reshape(2)
            if not np.all(np.isfinite(o)):
                raise ValueError('set_body: non-finite offset')
            self._user_offset = o
        self._apply_offset(immediate)

    def _apply_offset(self, immediate=False):
        self.core.offset_target[0] = self._user_offset + self.params.cog_shift(self.core.lost)
        if immediate:
            self.core.offset[0] = self.core.offset_target[0]

    def request_central_stop(self, source: str):
        self._stop_sources.add(str(source))

    def release_central_stop(self, source: str):
        self._stop_sources.discard(str(source))

    def pause_swing(self, leg_index: int, paused: bool):
        self._paused[0, int(leg_index)] = bool(paused)

    # ------------------------------------------------------------------ step
    def step(self, dt_s: float, contact=None) -> CoordinatorOutput:
        core = self.core
        c = None
        if contact is not None:
            c = np.asarray(contact, bool).reshape(1, 6)
        ext = _EXT_STOP if self._stop_sources else _EXT_NONE
        core.step(float(dt_s), c, self.require_support[None], ext, self._paused)
        # foot targets in base_link (GaitBatch.feet_body for n = 1) as rows: the IK takes them as they are
        off = core.offset[0]
        o0, o1 = off.tolist()
        rows = [(cx + fx - o0, cy + fy - o1, zi)
                for (cx, cy), (fx, fy), zi in zip(core._c_list, core.f[0].tolist(), core.z[0].tolist())]
        feet = np.array(rows)
        q_rows, reach_rows = self._kin._ik_rows(rows)
        if q_rows is None:          # non-finite target: the numpy IK and its semantics
            q_ik, reach_ik = self._kin.ik(feet)
        else:
            q_ik, reach_ik = np.array(q_rows), np.array(reach_rows)
        last = self._last_targets
        self._last_targets = feet
        if self._stop_sources:
            sources = tuple(sorted(self._stop_sources))
        else:
            sources = ()
        if core.internal_stop[0]:
            sources = ('mechanism0',) + sources
        h = float(core.height[0])
        key = (tuple(core.cmd[0].tolist()), o0, o1, h)
        if key != self._aep_key:       # AEP targets only change with the command / body pose
            centres = self.centres.copy()
            centres[:, :2] -= off
            centres[:, 2] = -core.height[0]
            aep = centres.copy()
            aep[:, :2] += aep_targets(centres[None, :, :2], core.cmd, self.params.r_aep_nom_m)[0]
            self._aep_cache = (centres, aep)
            self._aep_key = key
        centres, aep = self._aep_cache
        ph = core.phase[0]
        # stance velocity and foot positions are written in place by the next step: copies for the lazy fields
        src = (feet, last, dt_s, core.stance_vel[0].copy(), core.f[0].copy(), o0, o1)
        return CoordinatorOutput._of_step(
            src, phase=ph.astype(int), foot_targets_body=feet, joint_targets=q_ik,
            reachable=reach_ik, swing_progress=core.s[0] * (ph == SWING),   # s in [0, 1]: = np.where(swing, s, 0)
            pep_radius_m=core.r_pep[0].copy(), mechanism_contributions=core.contrib[0].T.copy(),
            waiting_for_support=core.waiting[0].copy(), central_stop=bool(core.central_stop[0]),
            central_stop_sources=sources, aep_targets=aep.copy(), pep_centres=centres.copy(),
            swing_started=core.swing_started[0].copy(), touchdown=core.touchdown[0].copy(),
            held=core.held[0].copy(), body_height_m=h)
