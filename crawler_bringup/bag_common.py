"""Shared helpers of bag_record and bag_play: message types, QoS conversion, opening bags with clear errors, and
recovering a bag whose recorder was killed (SIGKILL, power loss) before it could close it.

No rclpy import at module level: the bag readers, the recovery and the tests of this module run ROS-free.
"""
import importlib
import sqlite3
import struct
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Dict, List, Optional, Sequence, Tuple

if TYPE_CHECKING:       # annotations only: no rclpy import at module level
    from rclpy.qos import QoSProfile

MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(RuntimeError):
    """A bag cannot be read or written; the text says what is wrong and what to do."""


class UnknownTypeError(BagError):
    """A message type is not importable here or has no definition in the type store."""


# --------------------------------------------------------------------------- message types
@lru_cache(maxsize=None)
def typestore():
    """rosbags type store of ROS 2 Jazzy: message definitions and hashes written into the bag."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def import_msg_type(type_name: str):
    """'sensor_msgs/msg/JointState' -> the rclpy message class; UnknownTypeError if it is not installed."""
    parts = type_name.split('/')
    if len(parts) != 3 or not all(parts):
        raise UnknownTypeError(f'malformed message type {type_name!r} (expected pkg/msg/Type)')
    pkg, sub, name = parts
    try:
        return getattr(importlib.import_module(f'{pkg}.{sub}'), name)
    except (ImportError, AttributeError):
        raise UnknownTypeError(f'message type {type_name!r} is not installed here') from None


# Types the contract fixes (DESIGN.md). cmd_vel is not here: Twist or TwistStamped by parameter.
CONTRACT_TYPES = {
    '/clock': 'rosgraph_msgs/msg/Clock', 'joint_states': 'sensor_msgs/msg/JointState',
    'joint_commands': 'std_msgs/msg/Float64MultiArray', 'safety_value': 'std_msgs/msg/Bool',
    'leg_loss': 'std_msgs/msg/String', 'leg_loss/detected': 'std_msgs/msg/String',
    'gait_state': 'std_msgs/msg/Float64MultiArray', 'velocity_envelope/vx_vy': 'geometry_msgs/msg/PolygonStamped',
    'velocity_envelope/vx_wz': 'geometry_msgs/msg/PolygonStamped',
    'velocity_envelope/vy_wz': 'geometry_msgs/msg/PolygonStamped', 'odom': 'nav_msgs/msg/Odometry',
    'odom/stage1': 'nav_msgs/msg/Odometry', 'ground_truth/odom': 'nav_msgs/msg/Odometry',
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
CONTRACT_LATCHED = frozenset({'safety_value', 'leg_loss', 'leg_loss/detected', 'velocity_envelope/vx_vy',
                              'velocity_envelope/vx_wz', 'velocity_envelope/vy_wz'})


def has_definition(type_name: str) -> bool:
    return type_name in typestore().fielddefs


def make_executor(ctx=None, kind: str = 'events'):
    """The EventsExecutor where rclpy has it (a recorder takes ~6000 messages/s from the graph), else the
    SingleThreadedExecutor: crawler_msgs_py.node_utils.make_executor (imported here so the bag tools' pure parts
    need no rclpy)."""
    from crawler_msgs_py.node_utils import make_executor as _make
    return _make(ctx, kind)


# --------------------------------------------------------------------------- QoS
def qos_to_rosbags(profile):
    """rclpy QoSProfile -> rosbags Qos (the offered_qos_profiles metadata of a bag connection)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)

    def t(d):
        ns = int(getattr(d, 'nanoseconds', 0))
        # rclpy reports "infinite" as a huge duration; rosbag2 writes 0x7FFFFFFF / 0xFFFFFFFF in that case.
        if ns >= 0x7FFFFFFF * 10**9:
            return QosTime(0x7FFFFFFF, 0xFFFFFFFF)
        return QosTime(ns // 10**9, ns % 10**9)

    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)),
               durability=QosDurability(int(profile.durability)), deadline=t(profile.deadline),
               lifespan=t(profile.lifespan), liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=t(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def publisher_qos_for_replay(offered: Sequence) -> 'QoSProfile':
    """The QoS a player offers: the recorded publisher's reliability and durability (a latched topic stays
    latched), keep-last with a depth large enough for 1 kHz bursts."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliable, latched = True, False
    for q in offered:
        if q.reliability.name == 'BEST_EFFORT':
            reliable = False
        if q.durability.name == 'TRANSIENT_LOCAL':
            latched = True
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 100,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def subscription_qos_for(offered: Sequence) -> 'QoSProfile':
    """The QoS a recorder subscribes with, given the publishers' offered rclpy profiles: QOS_ESTIMATOR
    (reliable, depth 2000: every 1 kHz sample, DESIGN.md) unless a publisher is best-effort (a reliable reader
    would not match it); transient-local when every publisher is latched, so the recorder gets the last value."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from crawler_msgs_py.ros import QOS_ESTIMATOR
    offered = list(offered)
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_ESTIMATOR.depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


# --------------------------------------------------------------------------- CDR helpers
def clock_ns_from_cdr(data: bytes) -> int:
    """rosgraph_msgs/Clock CDR (4-byte encapsulation header, int32 sec, uint32 nanosec) -> ns, without a
    deserialisation round trip (the recorder does this 1000 times per second)."""
    if len(data) < 12:
        raise BagError(f'clock message of {len(data)} bytes, expected >= 12')
    little = data[1] == 1
    sec, nsec = struct.unpack('<iI' if little else '>iI', data[4:12])
    return sec * 1_000_000_000 + nsec


def clock_cdr_from_ns(ns: int) -> bytes:
    """ns -> rosgraph_msgs/Clock CDR (little endian), for raw publishing of /clock by the player."""
    return b'\x00\x01\x00\x00' + struct.pack('<iI', ns // 1_000_000_000, ns % 1_000_000_000)


# --------------------------------------------------------------------------- reading
@dataclass
class BagSummary:
    path: Path
    storage: str
    duration_s: float
    counts: Dict[str, int]                 # topic -> message count
    types: Dict[str, str]                  # topic -> message type


def find_storage_file(path: Path) -> Tuple[Optional[Path], str]:
    files = sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
    if not files:
        return None, ''
    return files[0], 'mcap' if files[0].suffix == '.mcap' else 'sqlite3'


def open_reader(path):
    """An opened rosbags Reader; BagError with the cause and the fix for a missing, truncated or unclosed bag."""
    from rosbags.rosbag2 import Reader
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    if path.is_file():   # the user passed the storage file: the bag is its directory
        path = path.parent
    storage, kind = find_storage_file(path)
    if storage is None:
        raise BagError(f'{path} is not a rosbag2 bag: no .mcap or .db3 file in it')
    hint = (f'the bag was not closed (recorder killed?) or is truncated; recover what it holds with '
            f'`crawler-bag-record --recover {path}`')
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'bag {path}: metadata.yaml is missing: {hint}')
    if kind == 'mcap':
        size = storage.stat().st_size
        with storage.open('rb') as f:
            head = f.read(8)
            f.seek(max(0, size - 8))
            tail = f.read(8)
        if head != MCAP_MAGIC:
            raise BagError(f'bag {path}: {storage.name} is not an MCAP file (bad magic)')
        if tail != MCAP_MAGIC:
            raise BagError(f'bag {path}: {storage.name} ends without the MCAP footer: {hint}')
    reader = Reader(path)
    try:
        reader.open()
    except Exception as e:
        raise BagError(f'bag {path} cannot be opened ({e}): {hint}') from None
    return reader


def read_summary(path) -> BagSummary:
    reader = open_reader(path)
    try:
        counts: Dict[str, int] = {}
        types: Dict[str, str] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            types[c.topic] = c.msgtype
        _, kind = find_storage_file(Path(reader.path))
        return BagSummary(Path(reader.path), kind, reader.duration * 1e-9, counts, types)
    finally:
        reader.close()


def read_messages(path, topics: Optional[Sequence[str]] = None, deserialize: bool = True):
    """Yield (topic, timestamp_ns, message) in time order; message is the rosbags object (or the raw CDR bytes
    with deserialize=False). Truncation met while reading raises BagError."""
    reader = open_reader(path)
    ts = typestore()
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        try:
            for conn, t, raw in reader.messages(connections=conns):
                yield conn.topic, t, (ts.deserialize_cdr(raw, conn.msgtype) if deserialize else raw)
        except (sqlite3.DatabaseError, EOFError, struct.error) as e:
            raise BagError(f'bag {path}: storage damaged while reading ({e})') from None
    finally:
        reader.close()


# --------------------------------------------------------------------------- recovery after SIGKILL
@dataclass
class RecoveredChannel:
    topic: str
    msgtype: str
    msgdef: str
    encoding: str
    qos: list
    messages: List[Tuple[int, bytes]] = field(default_factory=list)


def _u16(b, o): return struct.unpack_from('<H', b, o)[0]
def _u32(b, o): return struct.unpack_from('<I', b, o)[0]
def _u64(b, o): return struct.unpack_from('<Q', b, o)[0]


def _string(b, o):
    n = _u32(b, o)
    return b[o + 4:o + 4 + n].decode(), o + 4 + n


def _scan_mcap(data: bytes, schemas: dict, channels: Dict[int, RecoveredChannel], stats: dict, top: bool):
    """Walk MCAP records; stops silently at the first incomplete record (the part the kill cut off)."""
    from rosbags.rosbag2.storage_mcap import get_qos
    pos = 8 if top else 0
    while pos + 9 <= len(data):
        op = data[pos]
        length = _u64(data, pos + 1)
        body_start, body_end = pos + 9, pos + 9 + length
        if body_end > len(data):
            stats['truncated_bytes'] = len(data) - pos
            return
        body = data[body_start:body_end]
        if op == 0x02:      # footer: the bag was in fact closed
            return
        if op == 0x03:
            sid = _u16(body, 0)
            name, o = _string(body, 2)
            _enc, o = _string(body, o)
            sdata, o = _string(body, o)
            schemas[sid] = (name, sdata)
        elif op == 0x04:
            cid, sid = _u16(body, 0), _u16(body, 2)
            topic, o = _string(body, 4)
            enc, o = _string(body, o)
            mlen = _u32(body, o)
            try:
                qos = get_qos(body[o + 4:o + 4 + mlen])
            except Exception:       # metadata unreadable: the messages are still worth keeping
                qos = []
            name, sdata = schemas.get(sid, ('', ''))
            channels.setdefault(cid, RecoveredChannel(topic, name, sdata, enc, qos))
        elif op == 0x05:
            cid = _u16(body, 0)
            t = _u64(body, 6)
            if cid in channels:
                channels[cid].messages.append((t, bytes(body[22:])))
                stats['messages'] += 1
        elif op == 0x06 and top:
            usize = _u64(body, 16)
            comp, o = _string(body, 28)
            csize = _u64(body, o)
            payload = body[o + 8:o + 8 + csize]
            if comp:
                from rosbags.rosbag2.storage_mcap import decompress
                payload = decompress(payload, comp, usize, 0)
            _scan_mcap(payload, schemas, channels, stats, top=False)
            stats['chunks'] += 1
        pos = body_end


def _scan_sqlite(db: Path) -> Dict[int, RecoveredChannel]:
    from rosbags.rosbag2.metadata import parse_qos
    con = sqlite3.connect(f'file:{db}?mode=ro', uri=True)
    try:
        defs = {}
        try:
            defs = {r[0]: r[1] for r in con.execute(
                'SELECT topic_type, encoded_message_definition FROM message_definitions')}
        except sqlite3.DatabaseError:
            pass
        channels = {}
        for tid, name, typ, fmt, qos in con.execute(
                'SELECT id, name, type, serialization_format, offered_qos_profiles FROM topics'):
            try:
                q = parse_qos(qos) if qos else []
            except Exception:
                q = []
            channels[tid] = RecoveredChannel(name, typ, defs.get(typ, ''), fmt, q)
        for tid, t, data in con.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp'):
            if tid in channels:
                channels[tid].messages.append((t, bytes(data)))
        return channels
    finally:
        con.close()


@dataclass
class RecoveryResult:
    source: Path
    output: Path
    counts: Dict[str, int]
    skipped: Dict[str, str]      # topic -> why it could not be written
    truncated_bytes: int = 0


def recover_bag(path, out=None) -> RecoveryResult:
    """Rewrite what an unclosed bag holds into a complete bag (default ``<path>_recovered``).

    MCAP: every complete chunk is kept; the chunk being filled when the recorder died (< 1 MiB, the recorder
    flushes the file every 0.5 s) is lost. sqlite3: every committed transaction is kept (the recorder commits
    every 0.5 s).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    path = Path(path)
    storage, kind = find_storage_file(path)
    if storage is None:
        raise BagError(f'{path}: no .mcap or .db3 file to recover')
    stats = {'messages': 0, 'chunks': 0, 'truncated_bytes': 0}
    if kind == 'mcap':
        data = storage.read_bytes()
        if data[:8] != MCAP_MAGIC:
            raise BagError(f'{storage}: not an MCAP file (bad magic)')
        channels: Dict[int, RecoveredChannel] = {}
        _scan_mcap(data, {}, channels, stats, top=True)
    else:
        try:
            channels = _scan_sqlite(storage)
        except sqlite3.DatabaseError as e:
            raise BagError(f'{storage}: sqlite3 database unreadable ({e})') from None
    out = Path(out) if out else path.with_name(path.name + '_recovered')
    writer = Writer(out, version=8, storage_plugin=StoragePlugin.MCAP if kind == 'mcap' else StoragePlugin.SQLITE3)
    writer.open()
    counts, skipped = {}, {}
    try:
        merged = []
        for ch in channels.values():
            if has_definition(ch.msgtype):
                conn = writer.add_connection(ch.topic, ch.msgtype, typestore=typestore(),
                                             serialization_format=ch.encoding or 'cdr',
                                             offered_qos_profiles=ch.qos)
            else:
                skipped[ch.topic] = f'type {ch.msgtype!r} has no definition in the ROS 2 Jazzy type store'
                continue
            counts[ch.topic] = counts.get(ch.topic, 0) + len(ch.messages)
            merged.extend((t, conn, d) for t, d in ch.messages)
        merged.sort(key=lambda x: x[0])
        for t, conn, d in merged:
            writer.write(conn, t, d)
    finally:
        writer.close()
    return RecoveryResult(path, out, counts, skipped, stats['truncated_bytes'])
