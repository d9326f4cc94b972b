"""The interface contract in plain Python: names, array layouts and validation. No rclpy import.

Every topic payload that is not a self-describing ROS message (impedance commands, gait state, leg-loss list)
has its layout here; ``crawler_msgs_py.ros`` converts these to and from the ROS messages.
"""
import math
from dataclasses import dataclass, field
from typing import Dict, Sequence, Tuple

import numpy as np

LEGS: Tuple[str, ...] = ('L1', 'L2', 'L3', 'R1', 'R2', 'R3')
JOINTS_PER_LEG = 3
JOINT_NAMES: Tuple[str, ...] = tuple(f'{leg}_j{j}' for leg in LEGS for j in (1, 2, 3))
N_JOINTS = len(JOINT_NAMES)  # 18
# Leg phases of the walking layer (gait_state ``phase`` field, the coordination kernel's state).
STANCE, SWING, LOST = 0, 1, 2

# Neighbours in the coordination network (ipsilateral and contralateral, sec. 4.2): used by gait checks.
NEIGHBOURS: Dict[str, Tuple[str, ...]] = {
    'L1': ('L2', 'R1'), 'L2': ('L1', 'L3', 'R2'), 'L3': ('L2', 'R3'),
    'R1': ('R2', 'L1'), 'R2': ('R1', 'R3', 'L2'), 'R3': ('R2', 'L3'),
}
NEIGHBOUR_PAIRS: Tuple[Tuple[str, str], ...] = tuple(sorted({tuple(sorted((a, b)))
                                                            for a, ns in NEIGHBOURS.items() for b in ns}))


class MessageError(ValueError):
    """A received message does not follow the contract; the text says what is wrong."""


# --------------------------------------------------------------------------- topic names (relative)
class Topics:
    CLOCK = '/clock'                  # absolute: rclpy's time source listens on /clock
    JOINT_STATES = 'joint_states'
    JOINT_COMMANDS = 'joint_commands'
    CMD_VEL = 'cmd_vel'
    SAFETY_VALUE = 'safety_value'
    LEG_LOSS = 'leg_loss'
    LEG_LOSS_DETECTED = 'leg_loss/detected'  # what the walking layer's own failure detector decided
    GAIT_STATE = 'gait_state'
    VELOCITY_ENVELOPE_PREFIX = 'velocity_envelope'
    ENVELOPE_PLANES = ('vx_vy', 'vx_wz', 'vy_wz')
    ODOM = 'odom'
    ODOM_STAGE1 = 'odom/stage1'
    GROUND_TRUTH = 'ground_truth/odom'
    DIAGNOSTICS = 'diagnostics'
    MARKERS = 'walking/markers'
    FAULTS = 'hw_sim/fault'           # fault injection into the emulator (std_msgs/String, see crawler_hw_sim)
    TF = '/tf'
    ROBOT_DESCRIPTION = 'robot_description'   # the URDF (std_msgs/String, latched), published by hw_sim

    @classmethod
    def envelope(cls, plane: str) -> str:
        if plane not in cls.ENVELOPE_PLANES:
            raise MessageError(f'unknown envelope plane {plane!r}, expected one of {cls.ENVELOPE_PLANES}')
        return f'{cls.VELOCITY_ENVELOPE_PREFIX}/{plane}'

    @classmethod
    def contract(cls) -> Tuple[str, ...]:
        """Every topic of the contract (DESIGN.md), e.g. the default set a recorder records."""
        return (cls.CLOCK, cls.JOINT_STATES, cls.JOINT_COMMANDS, cls.CMD_VEL, cls.SAFETY_VALUE, cls.LEG_LOSS,
                cls.LEG_LOSS_DETECTED, cls.GAIT_STATE, *[cls.envelope(p) for p in cls.ENVELOPE_PLANES],
                cls.ODOM, cls.ODOM_STAGE1, cls.GROUND_TRUTH, cls.DIAGNOSTICS)


def _finite(name: str, a: np.ndarray):
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(np.ravel(a)))
        raise MessageError(f'{name}: non-finite value (NaN/inf) at index {int(bad[0])}')


# --------------------------------------------------------------------------- joint states
@dataclass
class JointSample:
    """One joint_states sample in contract order (JOINT_NAMES), each an array of shape (6, 3)."""
    stamp_s: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def joint_permutation(names: Sequence[str]) -> np.ndarray:
    """Index array mapping a received name order onto JOINT_NAMES; raises on unknown/missing/duplicate names."""
    names = list(names)
    if len(names) != N_JOINTS:
        raise MessageError(f'joint_states: {len(names)} names, expected {N_JOINTS} ({JOINT_NAMES[0]}..'
                           f'{JOINT_NAMES[-1]})')
    if tuple(names) == JOINT_NAMES:
        return np.arange(N_JOINTS)
    index = {n: i for i, n in enumerate(names)}
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown:
        raise MessageError(f'joint_states: unknown joint name {unknown[0]!r}')
    if len(index) != N_JOINTS:
        raise MessageError('joint_states: duplicate joint names')
    return np.array([index[n] for n in JOINT_NAMES])


def validate_joint_arrays(names, position, velocity, effort, require_effort=True, stamp_s=0.0) -> JointSample:
    """Arrays of one joint_states sample in the received name order -> JointSample in contract order (fresh
    arrays); MessageError on any violation. The 1 kHz path: names in contract order are not permuted."""
    names = tuple(names)
    perm = None if names == JOINT_NAMES else joint_permutation(names)
    arrs = []
    for label, a, required in (('position', position, True), ('velocity', velocity, False),
                               ('effort', effort, require_effort)):
        a = np.array(a, float) if perm is None else np.asarray(a, float)
        if a.size == 0 and not required:
            a = np.zeros(N_JOINTS)
        if a.shape != (N_JOINTS,):
            raise MessageError(f'joint_states: {label} has {a.size} values, expected {N_JOINTS}')
        if not np.isfinite(a).all():
            _finite(f'joint_states.{label}', a)
        arrs.append((a if perm is None else a[perm]).reshape(6, 3))
    return JointSample(stamp_s, *arrs)


# --------------------------------------------------------------------------- impedance commands
COMMAND_FIELDS: Tuple[str, ...] = ('position', 'velocity', 'stiffness', 'damping', 'torque_ff')
N_COMMAND_FIELDS = len(COMMAND_FIELDS)
COMMAND_STAMP_INDEX = N_JOINTS * N_COMMAND_FIELDS   # 90: sim time [s] of the joint_states sample answered
COMMAND_LENGTH = COMMAND_STAMP_INDEX + 1            # 91
# Sanity bounds a receiver enforces (the emulator adds the joint ranges and torque limits of the model).
MAX_STIFFNESS_NM_PER_RAD = 200.0
MAX_DAMPING_NMS_PER_RAD = 10.0
MAX_ABS_POSITION_RAD = math.pi
MAX_ABS_VELOCITY_RAD_S = 50.0
MAX_ABS_TORQUE_FF_NM = 10.0


@dataclass
class JointCommand:
    """Impedance set-points per joint, arrays (6, 3) in contract order; ``answers_stamp_s`` is the stamp of
    the joint_states sample this command answers (the emulator's lockstep mode and latency figures use it).

    Wire layout (std_msgs/Float64MultiArray, 91 values): data[5*j + f] for joint j of JOINT_NAMES and field f
    of COMMAND_FIELDS (position rad, velocity rad/s, stiffness Nm/rad, damping Nms/rad, feed-forward torque Nm),
    then data[90] = answers_stamp_s. layout.dim = [joints 18 stride 90, fields 5 stride 5].
    """
    position: np.ndarray
    velocity: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    torque_ff: np.ndarray
    answers_stamp_s: float = 0.0

    def to_array(self) -> np.ndarray:
        out = np.empty(COMMAND_LENGTH)
        block = out[:COMMAND_STAMP_INDEX].reshape(N_JOINTS, N_COMMAND_FIELDS)
        for f, name in enumerate(COMMAND_FIELDS):
            block[:, f] = np.asarray(getattr(self, name), float).reshape(N_JOINTS)
        out[COMMAND_STAMP_INDEX] = self.answers_stamp_s
        return out

    @classmethod
    def from_array(cls, data) -> 'JointCommand':
        a = np.asarray(data, float)
        if a.shape != (COMMAND_LENGTH,):
            raise MessageError(f'joint_commands: {a.size} values, expected {COMMAND_LENGTH} '
                               f'({N_JOINTS} joints x {COMMAND_FIELDS} + answered stamp)')
        _finite('joint_commands', a)
        block = a[:COMMAND_STAMP_INDEX].reshape(N_JOINTS, N_COMMAND_FIELDS)
        cmd = cls(*(block[:, f].reshape(6, 3).copy() for f in range(N_COMMAND_FIELDS)),
                  answers_stamp_s=float(a[COMMAND_STAMP_INDEX]))
        cmd.validate()
        return cmd

    def validate(self):
        checks = (('position', MAX_ABS_POSITION_RAD, False), ('velocity', MAX_ABS_VELOCITY_RAD_S, False),
                  ('stiffness', MAX_STIFFNESS_NM_PER_RAD, True), ('damping', MAX_DAMPING_NMS_PER_RAD, True),
                  ('torque_ff', MAX_ABS_TORQUE_FF_NM, False))
        for name, bound, nonneg in checks:
            v = np.asarray(getattr(self, name), float)
            if v.shape != (6, 3):
                raise MessageError(f'joint_commands.{name}: shape {v.shape}, expected (6, 3)')
            _finite(f'joint_commands.{name}', v)
            if nonneg and np.any(v < 0):
                raise MessageError(f'joint_commands.{name}: negative gain {float(v.min()):.3g}')
            if np.any(np.abs(v) > bound):
                raise MessageError(f'joint_commands.{name}: |value| {float(np.abs(v).max()):.3g} exceeds {bound}')


# --------------------------------------------------------------------------- leg loss
def encode_leg_loss(lost: Sequence[str]) -> str:
    """Sorted comma-separated list in LEGS order, '' = all legs functional."""
    lost = set(lost)
    for leg in lost:
        if leg not in LEGS:
            raise MessageError(f'leg_loss: unknown leg {leg!r}, expected one of {", ".join(LEGS)}')
    return ','.join(leg for leg in LEGS if leg in lost)


def decode_leg_loss(text: str) -> Tuple[str, ...]:
    """'L1, r2' -> ('L1', 'R2'); whitespace and case tolerated, unknown legs raise MessageError."""
    if text is None:
        raise MessageError('leg_loss: empty message')
    items = [t.strip().upper() for t in text.split(',') if t.strip()]
    for t in items:
        if t not in LEGS:
            raise MessageError(f'leg_loss: unknown leg {t!r}, expected a comma-separated list of '
                               f'{", ".join(LEGS)} ("" = all functional)')
    return tuple(leg for leg in LEGS if leg in items)


# --------------------------------------------------------------------------- gait state
PHASES = ('stance', 'swing', 'lost')   # phase codes 0, 1, 2
GAIT_LEG_FIELDS: Tuple[str, ...] = ('phase', 'pep_radius_m', 'contact', 'stretch', 'search', 'elevator',
                                    'swing_progress', 'stance_distance_m')
GAIT_GLOBAL_FIELDS: Tuple[str, ...] = ('stamp_s', 'central_stop', 'stability_margin_m', 'safety_value',
                                       'needs_higher_level', 'body_height_m', 'cmd_vx', 'cmd_vy', 'cmd_wz')
GAIT_STATE_LENGTH = 6 * len(GAIT_LEG_FIELDS) + len(GAIT_GLOBAL_FIELDS)


@dataclass
class GaitState:
    """Walking-layer state (std_msgs/Float64MultiArray). Wire layout: for each leg of LEGS, the values of
    GAIT_LEG_FIELDS (phase 0 stance / 1 swing / 2 lost; PEP radius m; contact 0/1; stretch, search, elevator
    reflex active 0/1; swing progress 0..1; distance travelled in stance m), then GAIT_GLOBAL_FIELDS.
    layout.dim = [legs 6, leg_fields 8]; the global values follow at data_offset-free index 48.
    """
    legs: Dict[str, Dict[str, float]] = field(default_factory=lambda: {
        leg: {f: 0.0 for f in GAIT_LEG_FIELDS} for leg in LEGS})
    globals: Dict[str, float] = field(default_factory=lambda: {f: 0.0 for f in GAIT_GLOBAL_FIELDS})

    def to_array(self) -> np.ndarray:
        leg_part = [float(self.legs[leg][f]) for leg in LEGS for f in GAIT_LEG_FIELDS]
        return np.array(leg_part + [float(self.globals[f]) for f in GAIT_GLOBAL_FIELDS])

    @classmethod
    def from_array(cls, data) -> 'GaitState':
        a = np.asarray(data, float)
        if a.shape != (GAIT_STATE_LENGTH,):
            raise MessageError(f'gait_state: {a.size} values, expected {GAIT_STATE_LENGTH}')
        n = len(GAIT_LEG_FIELDS)
        legs = {leg: dict(zip(GAIT_LEG_FIELDS, map(float, a[i * n:(i + 1) * n]))) for i, leg in enumerate(LEGS)}
        glob = dict(zip(GAIT_GLOBAL_FIELDS, map(float, a[6 * n:])))
        for leg, vals in legs.items():
            if vals['phase'] not in (0.0, 1.0, 2.0):
                raise MessageError(f'gait_state: leg {leg} has phase code {vals["phase"]}, expected 0, 1 or 2')
        return cls(legs, glob)

    def phase(self, leg: str) -> str:
        return PHASES[int(self.legs[leg]['phase'])]


# --------------------------------------------------------------------------- velocity envelope
def validate_polygon(points, name='velocity_envelope') -> np.ndarray:
    """(N, 2) polygon vertices, N >= 3, finite."""
    a = np.asarray(points, float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 3:
        raise MessageError(f'{name}: polygon needs >= 3 (x, y) vertices, got shape {a.shape}')
    _finite(name, a)
    return a


def point_in_polygon(x: float, y: float, poly: np.ndarray) -> bool:
    """Even-odd rule; points on the boundary count as inside."""
    poly = np.asarray(poly, float)
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x <= xc:
                inside = not inside
    return inside


def validate_twist(vx: float, vy: float, wz: float) -> Tuple[float, float, float]:
    v = np.array([vx, vy, wz], float)
    _finite('cmd_vel', v)
    return float(v[0]), float(v[1]), float(v[2])
