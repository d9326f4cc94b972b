"""Fault injection state of the emulator and the text commands of the ``hw_sim/fault`` topic (no rclpy).

Kinds (per joint, or the whole leg when ``joint`` is None):
- ``limp``: the joint drive is off, it applies no torque (the leg collapses under load).
- ``lock``: the joint is blocked at its current angle (a brake: stiff, not torque-limited).
- ``lift``: the leg is pulled up into a raised posture and held there whatever is commanded (no ground contact).
- ``sensor_dropout`` with ``mode='nan'`` (readings become NaN) or ``mode='stale'`` (readings freeze at the value
  of the moment of the dropout); the joint controller keeps using the true values, like joint firmware.
- ``torque_bias`` with ``value_nm``: constant offset on the measured torque.

Topic text (std_msgs/String), case-insensitive, one command per message:
``limp L1`` | ``limp L1_j2`` | ``lock R2`` | ``lift L3`` | ``dropout L2 nan`` | ``dropout L2_j1 stale`` |
``bias R1_j2 0.3`` (Nm) | ``clear`` (all faults) | ``clear L1`` (faults of one leg).
"""
import numpy as np

from crawler_msgs_py.layout import LEGS

FAULT_KINDS = ('limp', 'lock', 'lift', 'sensor_dropout', 'torque_bias')
DROPOUT_MODES = ('nan', 'stale')
_TOPIC_VERBS = {'limp': 'limp', 'lock': 'lock', 'lift': 'lift', 'dropout': 'sensor_dropout',
                'bias': 'torque_bias', 'clear': 'clear'}


class FaultError(ValueError):
    """An invalid fault request; the text says what is wrong."""


def joint_indices(leg: str, joint=None) -> np.ndarray:
    """Flat indices (into the 18 joints of JOINT_NAMES) of a leg or one of its joints (1, 2, 3 or 'j2')."""
    if leg not in LEGS:
        raise FaultError(f'unknown leg {leg!r}, expected one of {", ".join(LEGS)}')
    i = LEGS.index(leg)
    if joint is None:
        return np.arange(3 * i, 3 * i + 3)
    j = joint
    if isinstance(j, str):
        j = j.lower().lstrip('j')
        if not j.isdigit():
            raise FaultError(f'joint {joint!r}: expected 1, 2 or 3 (or "j1".."j3")')
        j = int(j)
    if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 1 <= int(j) <= 3:
        raise FaultError(f'joint {joint!r}: expected 1, 2 or 3 (or "j1".."j3")')
    return np.array([3 * i + int(j) - 1])


def parse_target(token: str):
    """'L1' -> ('L1', None); 'r2_j3' -> ('R2', 3)."""
    t = token.strip().upper()
    if '_' in t:
        leg, j = t.split('_', 1)
        joint_indices(leg, j)   # validates
        return leg, int(j.lstrip('J'))
    joint_indices(t)
    return t, None


def parse_fault_command(text: str) -> dict:
    """Topic text -> {'kind': ..., 'leg': ..., 'joint': ..., kwargs}; FaultError on anything malformed.

    ``kind`` 'clear' means clear_faults(leg) (leg None = all).
    """
    if not isinstance(text, str) or not text.strip():
        raise FaultError('empty fault command; expected e.g. "limp L1", "dropout L2_j1 stale", "clear"')
    words = text.split()
    verb = words[0].lower()
    if verb not in _TOPIC_VERBS:
        raise FaultError(f'unknown fault command {words[0]!r}; expected one of {", ".join(_TOPIC_VERBS)}')
    kind = _TOPIC_VERBS[verb]
    if kind == 'clear':
        if len(words) > 2:
            raise FaultError(f'"clear" takes at most one leg, got {text!r}')
        leg = parse_target(words[1])[0] if len(words) == 2 else None
        return {'kind': 'clear', 'leg': leg, 'joint': None}
    if len(words) < 2:
        raise FaultError(f'{verb!r} needs a target leg or joint, e.g. "{verb} L1"')
    leg, joint = parse_target(words[1])
    out = {'kind': kind, 'leg': leg, 'joint': joint}
    rest = words[2:]
    if kind == 'sensor_dropout':
        mode = rest[0].lower() if rest else 'nan'
        if mode not in DROPOUT_MODES or len(rest) > 1:
            raise FaultError(f'dropout mode {" ".join(rest)!r}: expected "nan" or "stale"')
        out['mode'] = mode
    elif kind == 'torque_bias':
        if len(rest) != 1:
            raise FaultError(f'bias needs one value in Nm, e.g. "bias R1_j2 0.3", got {text!r}')
        try:
            v = float(rest[0])
        except ValueError:
            raise FaultError(f'bias value {rest[0]!r} is not a number') from None
        if not np.isfinite(v) or abs(v) > 5.0:
            raise FaultError(f'bias value {v!r} Nm: must be finite and within +-5 Nm')
        out['value_nm'] = v
    elif rest:
        raise FaultError(f'{verb!r} takes only a target, got {text!r}')
    return out


class FaultState:
    """Per-joint masks and values, flat over the 18 joints of JOINT_NAMES (vectorised use in the step)."""

    def __init__(self):
        self.limp = np.zeros(18, bool)
        self.lock = np.zeros(18, bool)
        self.lock_angle = np.zeros(18)
        self.lift = np.zeros(18, bool)
        self.drop_nan = np.zeros(18, bool)
        self.drop_stale = np.zeros(18, bool)
        self.stale_pos = np.zeros(18)
        self.stale_vel = np.zeros(18)
        self.stale_eff = np.zeros(18)
        self.bias = np.zeros(18)
        self.any = False
        self.any_sensor = False

    def _update_flags(self):
        self.any_sensor = bool(self.drop_nan.any() or self.drop_stale.any() or np.any(self.bias != 0.0))
        self.any = bool(self.any_sensor or self.limp.any() or self.lock.any() or self.lift.any())

    def clear(self, idx=None):
        sl = slice(None) if idx is None else idx
        for a in (self.limp, self.lock, self.lift, self.drop_nan, self.drop_stale):
            a[sl] = False
        self.bias[sl] = 0.0
        self._update_flags()

    def active(self) -> list:
        """Human-readable list, e.g. ['limp L1_j1', 'bias R1_j2 0.3']."""
        from crawler_msgs_py.layout import JOINT_NAMES
        out = []
        for label, mask in (('limp', self.limp), ('lock', self.lock), ('lift', self.lift),
                            ('dropout_nan', self.drop_nan), ('dropout_stale', self.drop_stale),
                            ('bias', self.bias != 0.0)):
            for i in np.flatnonzero(mask):
                out.append(f'{label} {JOINT_NAMES[i]}' + (f' {self.bias[i]:.3g}' if label == 'bias' else ''))
        return out
