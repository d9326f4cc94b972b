"""Cruse-rule gait coordination of the DLR Crawler (thesis sec. 4.2, 4.3, 5.2). No ROS imports.

Each leg is a hybrid oscillator (stance / swing). Its foot, projected onto the common plane, moves inside the
AEP/PEP circles centred at the leg workspace centre. Mechanisms 1-3 of the neighbours modulate its PEP radius
(eq. 4.1-4.3); mechanism 0 lets a leg start its return stroke only when all neighbours stand. A leg held by
mechanism 0 keeps stancing radially out of its PEP circle; at r_pep_max it stops and raises a central stop
(all stance feet stop) until the blocking neighbour has finished its swing.

The rules are implemented once, in the compiled kernel ``gait_kernel.py``. ``GaitBatch`` holds the state of n
robots (arrays (n, 6, ...)) and steps them with it: the kinematic gait simulator and the envelope sweep run
hundreds of commands at once. ``Coordinator`` is one robot (n = 1) with the walking layer's hooks (safety
value, external central stops, paused swings).
"""
from dataclasses import dataclass, field
from typing import Dict, Iterable, Optional, Sequence

import numpy as np

from crawler_msgs_py.layout import LEGS, LOST, STANCE, SWING  # noqa: F401  (STANCE re-exported)
from crawler_msgs_py.params import ParameterError

from . import gait_kernel as K
from . import network as net
from .columns import Column
from .params_section import check_section, section_specs

# Which fields belong to which walking.yaml section (names in the file = field names, except _FILE_NAME).
_SECTIONS = {
    'coordination': ('r_pep_nom_m', 'r_pep_max_m', 'r_aep_nom_m', 'v_swing_m_s', 't_m1_s', 'min_swing_time_s',
                     'mechanisms_enabled', 'waves'),
    'weights': ('k1_mm', 'k2_mm', 'k3_mm', 'rearward_k2_mm'),
    'leg_loss': ('loss_k1_mm', 'loss_k2_mm', 'mechanism0_bridges', 'apply_cog_shift', 'cog_shift_lateral_m',
                 'cog_shift_longitudinal_m', 'stiffness_factor', 'disable_reflexes', 'rest_lift_m',
                 'rest_transition_s'),
    'trajectory': ('step_height_m', 'lift_fraction', 'lower_fraction', 'ground_fixed_lift_lower',
                   'liftoff_release_rate_per_s'),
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
    mechanism0_bridges: Dict[str, list] = field(    # per lost leg: the bridges that also inhibit swings
        default_factory=lambda: {k: list(v) for k, v in net.MECHANISM0_BRIDGES.items()})
    apply_cog_shift: bool = True
    cog_shift_lateral_m: float = 0.020
    cog_shift_longitudinal_m: float = 0.020
    stiffness_factor: float = 2.0      # applied by the walking node to the joint stiffness while a leg is lost
    disable_reflexes: bool = False     # idem, for the reflexes of the remaining legs
    rest_lift_m: float = 0.060         # resting pose of a lost leg: lifted this much above the stance height
    rest_transition_s: float = 0.5
    # trajectory (sec. 4.3)
    step_height_m: float = 0.030
    lift_fraction: float = 0.0         # share of the swing spent lifting before the foot moves (0: thesis)
    lower_fraction: float = 0.0        # share of the swing spent lowering after it arrived (0: thesis)
    ground_fixed_lift_lower: bool = False   # lift / lower over the ground point, not with the body (False: thesis)
    liftoff_release_rate_per_s: float = 0.0   # while the foot lifts, its horizontal target follows the measured
                                              # foot at this rate (1/s; walking layer only; 0: thesis)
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
                    'step_height_m': (0.0, 0.2), 'lift_fraction': (0.0, 0.45),
                    'lower_fraction': (0.0, 0.45),
                    'liftoff_release_rate_per_s': (0.0, 500.0), 'rest_lift_m': (0.0, 0.2), 'k1_mm': (0.0, 100.0),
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
                    v = {k: list(x) if isinstance(x, (list, tuple)) else float(x) for k, x in v.items()}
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
        try:
            net.check_mechanism0_bridges(self.mechanism0_bridges)
        except ValueError as e:
            raise ParameterError(str(e), 'leg_loss.mechanism0_bridges', self.mechanism0_bridges) from None

    # ------------------------------------------------------------------ derived
    def k2_effective(self) -> dict:
        k2 = dict(self.k2_mm)
        if self.waves == 'rearward':
            k2.update(self.rearward_k2_mm)
        return k2

    def weights(self, lost: Sequence[str] = ()):
        """(W (4, 6, 6), A (6, 6)) for this set of lost legs (see network.build_weights)."""
        return net.build_weights(self.k1_mm, self.k2_effective(), self.k3_mm, lost,
                                 self.loss_k1_mm, self.loss_k2_mm, self.mechanisms_enabled,
                                 mechanism0_bridges=self.mechanism0_bridges)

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


class GaitBatch:
    """Coordination state of n robots with the same parameters and lost legs, stepped together by the one
    gait kernel (``gait_kernel.gait_step``).

    Foot positions are kept relative to each leg's circle centre in the common plane (``f``, (n, 6, 2));
    in base_link a foot is at ``centre + f - offset`` (offset = body / COG shift), z = ``z`` (n, 6). The named
    attributes (``phase``, ``f``, ``z``, ``s``, ``r_pep``, ``waiting``, ...) are views of the state arrays.
    """
    phase = Column('flags', K.PHASE)
    waiting = Column('flags', K.WAITING, dtype=bool)
    recovering = Column('flags', K.RECOVERING, dtype=bool)
    held = Column('flags', K.HELD, dtype=bool)
    swing_started = Column('flags', K.SWING_STARTED, dtype=bool)
    touchdown = Column('flags', K.TOUCHDOWN, dtype=bool)
    f = Column('legs', K.FX, 2)
    z = Column('legs', K.Z)
    s = Column('legs', K.S)
    rate = Column('legs', K.RATE)
    start = Column('legs', K.START_X, 2)
    target = Column('legs', K.TARGET_X, 2)
    z0 = Column('legs', K.Z_LIFTOFF)
    t_td = Column('legs', K.T_TOUCHDOWN)
    r_pep = Column('legs', K.R_PEP)
    stance_vel = Column('legs', K.STANCE_VX, 2)
    aep = Column('legs', K.AEP_X, 2)
    lost_from = Column('legs', K.LOST_FROM_X, 3)
    lost_t = Column('legs', K.LOST_T)
    height = Column('body', K.HEIGHT)
    height_target = Column('body', K.HEIGHT_TARGET)
    offset = Column('body', K.OFFSET_X, 2)
    offset_target = Column('body', K.OFFSET_TARGET_X, 2)
    cmd = Column('body', K.CMD_VX, 3)
    central_stop = Column('stops', K.CENTRAL_STOP, dtype=bool)
    internal_stop = Column('stops', K.INTERNAL_STOP, dtype=bool)

    def __init__(self, centres_xy: np.ndarray, params: CoordinationParams, n: int = 1, lost: Sequence[str] = ()):
        self.p = params
        self.n = int(n)
        self.c = np.ascontiguousarray(np.asarray(centres_xy, float)[:, :2])     # (6, 2)
        self._prm = K.param_vector(params)
        self.lost = ()
        self.lost_mask = np.zeros(6, bool)
        self._set_network(())
        self.reset()
        if lost:
            self.set_lost(lost, immediate=True)

    @property
    def contrib(self) -> np.ndarray:
        """(n, 4, 6) mechanisms 0..3 as applied to each leg's PEP radius (m)."""
        return self.legs[..., K.CONTRIB:K.CONTRIB + 4].transpose(0, 2, 1)

    @property
    def any_recovering(self) -> bool:
        return bool(self.recovering.any())

    # ------------------------------------------------------------------ state
    def _set_network(self, lost):
        self.W, self.A = self.p.weights(lost)
        self._weights = np.ascontiguousarray(self.W[1:])
        self._adjacency = self.A.astype(float)

    def _allocate(self, n):
        self.legs = np.zeros((n, 6, K.LEG_COLUMNS))
        self.flags = np.zeros((n, 6, K.FLAG_COLUMNS), np.int8)
        self.body = np.zeros((n, K.BODY_COLUMNS))
        self.stops = np.zeros((n, 2), np.int8)
        self._inputs(n)

    def _inputs(self, n):
        self.feet = np.zeros((n, 6, 3))
        self._no_contact = np.zeros((n, 6), bool)
        self._no_stop = np.zeros(n, bool)

    def reset(self, f_xy: np.ndarray = None):
        self._allocate(self.n)
        if f_xy is not None:
            self.f = np.broadcast_to(np.asarray(f_xy, float), (self.n, 6, 2))
        self.height = self.p.height_m
        self.height_target = self.p.height_m
        self.z = -self.p.height_m
        self.t_td = 1e9                         # time since touch-down (mechanism 1 timing)
        self.r_pep = self.p.r_pep_nom_m
        for k in np.flatnonzero(self.lost_mask):
            self.phase[:, k] = LOST
            self.lost_t[:, k] = 1e9
            self.lost_from[:, k, 2] = -self.height
        self._lost_rest_now()
        self._update_feet()

    def _lost_rest_now(self):
        """Lost legs at their rest pose at once (a zero-length kernel step of the rest transition)."""
        if self.lost_mask.any():
            for r in range(self.n):
                K.lost_leg_rest_step(self.legs, r, 0.0, float(self.height[r]), self._prm, self.lost_mask)

    def _update_feet(self):
        for r in range(self.n):
            K.feet_in_body(self.legs, self.body, r, self.c, self.feet)

    def set_lost(self, lost: Iterable[str], immediate: bool = False):
        """Rewire the network now (Table 5.1); newly lost legs go to rest, recovered legs step back in."""
        lost = tuple(sorted(set(lost), key=LEGS.index))
        for leg in lost:
            if leg not in LEGS:
                raise ValueError(f'unknown leg {leg!r}, expected one of {LEGS}')
        new_mask = np.array([leg in lost for leg in LEGS])
        self._set_network(lost)
        newly = new_mask & ~self.lost_mask
        back = self.lost_mask & ~new_mask
        for k in np.flatnonzero(newly):
            self.lost_from[:, k, :2] = self.f[:, k]
            self.lost_from[:, k, 2] = self.z[:, k]
            self.phase[:, k] = LOST
            self.lost_t[:, k] = 1e9 if immediate else 0.0
            self.waiting[:, k] = self.recovering[:, k] = self.held[:, k] = False
        for k in np.flatnonzero(back):
            # Recovery: treated as a swing waiting for its neighbours to stand, then a return stroke to the AEP.
            self.phase[:, k] = SWING
            self.recovering[:, k] = True
            self.s[:, k] = 0.0
        self.lost = lost
        self.lost_mask = new_mask
        if immediate:
            self._lost_rest_now()
        self._update_feet()

    def take(self, idx):
        """Keep only the robots idx (the simulator drops commands already classified unstable)."""
        idx = np.asarray(idx)
        for name in ('legs', 'flags', 'body', 'stops'):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
        self.n = len(idx)
        self._inputs(self.n)
        self._update_feet()

    def foot_xy_rel(self) -> np.ndarray:
        """Current foot xy relative to the circle centres (swing: on its straight line)."""
        return self.f

    def feet_body(self) -> np.ndarray:
        """(n, 6, 3) foot positions in base_link (a copy)."""
        return self.feet.copy()

    def set_command(self, cmd):
        self.cmd = np.broadcast_to(np.asarray(cmd, float), (self.n, 3))

    # ------------------------------------------------------------------ step
    def kernel_arrays(self) -> tuple:
        """(parameters, weights, adjacency, lost_mask, centres, legs, flags, body, stops, feet): the arguments of
        ``gait_kernel.gait_step`` that this batch owns, for a caller that runs the kernel inside its own."""
        return (self._prm, self._weights, self._adjacency, self.lost_mask, self.c, self.legs, self.flags, self.body,
                self.stops, self.feet)

    def step(self, dt: float, contact: np.ndarray = None, require_support: np.ndarray = None,
             external_stop: np.ndarray = None, paused: np.ndarray = None):
        """Advance all robots by dt. contact (n, 6) bool or None (ideal touch-down), require_support (n, 6),
        external_stop (n,) bool, paused (n, 6) bool (swing progress frozen)."""
        none = self._no_contact
        K.gait_step(float(dt), self._prm, self._weights, self._adjacency, self.lost_mask, self.c, self.legs,
                    self.flags, self.body, self.stops, self.feet,
                    none if contact is None else _as_bool(contact, none.shape),
                    none if require_support is None else _as_bool(require_support, none.shape),
                    self._no_stop if external_stop is None else _as_bool(external_stop, self._no_stop.shape),
                    none if paused is None else _as_bool(paused, none.shape),
                    contact is not None, require_support is not None)
        return self


def _as_bool(a, shape):
    a = np.asarray(a)
    if a.dtype != np.bool_ or a.shape != shape:
        a = np.ascontiguousarray(np.broadcast_to(a.astype(bool), shape))
    return a


class CoordinatorOutput:
    """One coordination step. Fields (arrays are per leg, in LEGS order, base_link):

    phase: np.ndarray                 # (6,) int: 0 stance, 1 swing, 2 lost
    foot_targets_body: np.ndarray     # (6, 3) base_link
    joint_targets: np.ndarray         # (6, 3) IK of the foot targets, saturated to the joint ranges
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

    Built from a snapshot of the kernel state (``legs`` (6, LEG_COLUMNS), ``flags`` (6, FLAG_COLUMNS), ``body``
    (BODY_COLUMNS,)); the fields are derived on first access, so a step pays only for what its reader uses."""

    FIELDS = ('phase', 'foot_targets_body', 'joint_targets', 'reachable', 'swing_progress', 'pep_radius_m',
              'mechanism_contributions', 'waiting_for_support', 'central_stop', 'central_stop_sources',
              'stance_velocity_body', 'foot_velocity_body', 'aep_targets', 'pep_centres', 'swing_started',
              'touchdown', 'held', 'stance_distance_m', 'body_height_m', 'body_offset_xy_m')

    def __init__(self, legs, flags, body, feet, last_feet, dt, centres, central_stop, sources, model):
        self._legs, self._flags, self._body = legs, flags, body
        self.foot_targets_body = feet
        self._last, self._dt, self._centres, self._model = last_feet, dt, centres, model
        self.central_stop = central_stop
        self.central_stop_sources = sources
        self.phase = flags[:, K.PHASE].astype(int)

    def __getattr__(self, name):       # only called for fields not built yet
        d = self.__dict__
        if name not in CoordinatorOutput.FIELDS or '_legs' not in d:
            raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')
        legs, flags, body = d['_legs'], d['_flags'], d['_body']
        if name in ('joint_targets', 'reachable'):
            ik = d['_model'].ik(self.foot_targets_body)
            d['joint_targets'], d['reachable'] = ik.q, ik.reachable
            return d[name]
        if name == 'swing_progress':
            v = legs[:, K.S] * (flags[:, K.PHASE] == SWING)
        elif name == 'pep_radius_m':
            v = legs[:, K.R_PEP].copy()
        elif name == 'mechanism_contributions':
            v = legs[:, K.CONTRIB:K.CONTRIB + 4].copy()
        elif name in ('waiting_for_support', 'swing_started', 'touchdown', 'held'):
            col = {'waiting_for_support': K.WAITING, 'swing_started': K.SWING_STARTED, 'touchdown': K.TOUCHDOWN,
                   'held': K.HELD}[name]
            v = flags[:, col].astype(bool)
        elif name == 'stance_velocity_body':
            v = np.zeros((6, 3))
            v[:, :2] = legs[:, K.STANCE_VX:K.STANCE_VY + 1]
        elif name == 'foot_velocity_body':
            last, dt = d['_last'], d['_dt']
            v = np.zeros((6, 3)) if last is None or dt <= 0 else (self.foot_targets_body - last) / dt
        elif name == 'stance_distance_m':
            v = np.hypot(legs[:, K.FX], legs[:, K.FY])
        elif name == 'body_height_m':
            v = float(body[K.HEIGHT])
        elif name == 'body_offset_xy_m':
            v = body[K.OFFSET_X:K.OFFSET_Y + 1].copy()
        else:                           # aep_targets, pep_centres
            centres = np.empty((6, 3))
            centres[:, :2] = d['_centres'] - body[K.OFFSET_X:K.OFFSET_Y + 1]
            centres[:, 2] = -body[K.HEIGHT]
            aep = centres.copy()
            aep[:, :2] += legs[:, K.AEP_X:K.AEP_Y + 1]
            d['pep_centres'], d['aep_targets'] = centres, aep
            return d[name]
        d[name] = v
        return v

    def __repr__(self):
        return 'CoordinatorOutput(' + ', '.join(f'{k}={getattr(self, k)!r}' for k in self.FIELDS) + ')'


class Coordinator:
    """The gait coordination of one robot, stepped at the control rate by the walking layer (n = 1 of the gait
    kernel) with the walking layer's hooks: safety value, external central stops, paused swings."""

    def __init__(self, model, params: CoordinationParams = None):
        self.model = model
        self.params = params or CoordinationParams()
        p = self.params
        self.centres = model.nominal_foot_positions(p.height_m, p.reach_m)        # (6, 3)
        self.core = GaitBatch(self.centres, p, n=1)
        self.require_support = np.ones(6, bool)
        self._stop_sources = set()
        self._paused = np.zeros((1, 6), bool)
        self._external_stop = np.zeros(1, bool)
        self._user_offset = np.zeros(2)
        self._last_targets = None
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

    @property
    def lost_mask(self) -> np.ndarray:
        """(6,) bool: the lost legs (read only)."""
        return self.core.lost_mask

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
            self.core._update_feet()

    def request_central_stop(self, source: str):
        self._stop_sources.add(str(source))

    def release_central_stop(self, source: str):
        self._stop_sources.discard(str(source))

    def pause_swing(self, leg_index: int, paused: bool):
        self._paused[0, int(leg_index)] = bool(paused)

    # ------------------------------------------------------------------ step
    @property
    def paused_swings(self) -> np.ndarray:
        """(1, 6) bool: swings whose progress is held (``pause_swing``); a fused caller writes it in place."""
        return self._paused

    @property
    def central_stop_requested(self) -> bool:
        """Whether any external source requests a central stop now."""
        return bool(self._stop_sources)

    def step(self, dt_s: float, contact=None) -> CoordinatorOutput:
        core = self.core
        self._external_stop[0] = bool(self._stop_sources)
        core.step(float(dt_s), None if contact is None else np.asarray(contact, bool).reshape(1, 6),
                  self.require_support.reshape(1, 6), self._external_stop, self._paused)
        last = self._last_targets
        self._last_targets = core.feet[0].copy()
        return self.output(dt_s, last)

    def output(self, dt_s: float, last_feet=None) -> CoordinatorOutput:
        """The CoordinatorOutput of the current state (a snapshot), ``last_feet`` (6, 3) the foot targets one
        step of ``dt_s`` before (None: foot velocities 0)."""
        core = self.core
        sources = tuple(sorted(self._stop_sources))
        stops = core.stops[0]
        if stops[K.INTERNAL_STOP]:
            sources = ('mechanism0',) + sources
        return CoordinatorOutput(core.legs[0].copy(), core.flags[0].copy(), core.body[0].copy(), core.feet[0].copy(),
                                 last_feet, dt_s, core.c, bool(stops[K.CENTRAL_STOP]), sources, self.model)
