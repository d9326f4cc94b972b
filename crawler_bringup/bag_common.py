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
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray', 'robot_description': 'std_msgs/msg/String',
}
CONTRACT_LATCHED = frozenset({'safety_value', 'leg_loss', 'leg_loss/detected', 'velocity_envelope/vx_vy',
                              'velocity_envelope/vx_wz', 'velocity_envelope/vy_wz',
                              'robot_description'})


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


# --------------------------------------------------------------------------- what a SIGKILL can lose
# The recorder closes the MCAP chunk it is filling and flushes the file (commits, for sqlite3) at least every
# FLUSH_PERIOD_S of wall time: a SIGKILL loses at most the messages received in that last period (plus the ones
# still queued for the writer thread, reported as backlog), whatever the message rate. Before, a chunk was only
# written when it held 1 MiB, which a slowed-down graph needs seconds to fill.
FLUSH_PERIOD_S = 0.1


def make_durable(writer) -> None:
    """Write everything the rosbags ``writer`` holds to the operating system, so a reader gets it after a SIGKILL
    of this process: MCAP closes the chunk being filled (rosbags writes a chunk only at 1 MiB or on close)
    and flushes the file; sqlite3 commits. rosbags has no public call for this: the storage object's
    ``close_chunk``/``bio``/``conn`` are used here and only here (tests/test_bag_durability.py fails loudly if
    rosbags changes them)."""
    storage = writer.storage
    if storage is None:
        return
    if hasattr(storage, 'close_chunk'):
        if storage.chunk.msgs:        # a chunk with only schemas/channels waits for its first message
            storage.close_chunk()
        storage.bio.flush()
    else:
        storage.conn.commit()


def prepare_for_recording(writer) -> None:
    """Right after ``writer.open()``: sqlite3 commits without fsync (``PRAGMA synchronous=OFF``, rosbag2's own
    default for its sqlite3 writer). A commit then costs no disk wait: with fsync it took 13-35 ms on a quiet
    disk and up to hundreds of ms on a busy one, with the writer thread blocked and the messages of that time
    queued in memory. A SIGKILL still loses nothing committed (the data is in the operating system); only a
    power loss may. Uses the storage object's ``conn`` like make_durable."""
    storage = writer.storage
    if storage is not None and not hasattr(storage, 'close_chunk'):
        storage.conn.execute('PRAGMA synchronous=OFF')


# --------------------------------------------------------------------------- recovery after SIGKILL
RECOVERED_FROM_KEY = 'crawler.recovered_from'


@dataclass
class RecoveredChannel:
    topic: str
    msgtype: str
    encoding: str
    qos: list
    messages: List[Tuple[int, bytes]] = field(default_factory=list)


def _mcap_complete_records(storage: Path) -> Tuple[int, int, int, int]:
    """(data_start, data_end, chunks, truncated_bytes) of an MCAP file that may end in the middle of a record:
    data_end is the end of the last complete record of the data section (the summary, if any, is not needed)."""
    size = storage.stat().st_size
    data_start, chunks = None, 0
    with storage.open('rb') as f:
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f'{storage}: not an MCAP file (bad magic)')
        pos = 8
        while pos + 9 <= size:
            f.seek(pos)
            op, length = struct.unpack('<BQ', f.read(9))
            end = pos + 9 + length
            if end > size:
                break               # the record the kill cut off
            if op in (0x02, 0x0F):  # footer / data end: the file was in fact closed
                return data_start or end, pos, chunks, 0
            if op == 0x01:
                data_start = end
            elif op == 0x06:
                chunks += 1
            pos = end
    if data_start is None:
        raise BagError(f'{storage}: the MCAP header is incomplete: the recorder wrote nothing recoverable')
    return data_start, pos, chunks, size - pos


def _scan_mcap(storage: Path, stats: dict) -> Dict[int, RecoveredChannel]:
    """Every message of every complete chunk, read with rosbags' own MCAP scanner (the one it uses for files
    without an index) restricted to the complete records. rosbags opens only files with a footer, so its reader's
    file, data_start and data_end are set here (tests/test_bag_durability.py covers a rosbags change)."""
    from rosbags.rosbag2.storage_mcap import McapReader
    data_start, data_end, stats['chunks'], stats['truncated_bytes'] = _mcap_complete_records(storage)
    reader = McapReader(storage)
    reader.bio = storage.open('rb')
    try:
        reader.data_start, reader.data_end = data_start, data_end
        reader.meta_scan()
        channels = {c.id: RecoveredChannel(c.topic, c.msgtype, c.ext.serialization_format,
                                           list(c.ext.offered_qos_profiles)) for c in reader.connections}
        for conn, t, data in reader.messages_scan(reader.connections):
            channels[conn.id].messages.append((t, bytes(data)))
            stats['messages'] += 1
        return channels
    except Exception as e:
        raise BagError(f'{storage}: damaged MCAP data before the cut ({type(e).__name__}: {e})') from None
    finally:
        reader.close()


def _scan_sqlite(db: Path) -> Dict[int, RecoveredChannel]:
    """Every committed message. A killed writer leaves its open transaction in a hot journal that sqlite rolls
    back on opening, which needs write access: done on a copy, the source bag stays as the kill left it."""
    import shutil
    import tempfile
    with tempfile.TemporaryDirectory(prefix='crawler_recover_') as tmp:
        copy = Path(tmp) / db.name
        for f in db.parent.glob(db.name + '*'):     # the database and its -journal / -wal
            shutil.copy2(f, Path(tmp) / f.name)
        return _read_sqlite(copy)


def _read_sqlite(db: Path) -> Dict[int, RecoveredChannel]:
    from rosbags.rosbag2.metadata import parse_qos
    con = sqlite3.connect(str(db))
    try:
        channels = {}
        for tid, name, typ, fmt, qos in con.execute(
                'SELECT id, name, type, serialization_format, offered_qos_profiles FROM topics'):
            try:
                q = parse_qos(qos) if qos else []
            except Exception:
                q = []
            channels[tid] = RecoveredChannel(name, typ, fmt, q)
        for tid, t, data in con.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp'):
            if tid in channels:
                channels[tid].messages.append((t, bytes(data)))
        return channels
    finally:
        con.close()


@dataclass
class RecoveryResult:
    source: Path
    output: Optional[Path]          # None: the bag was complete, nothing written
    counts: Dict[str, int]
    skipped: Dict[str, str]      # topic -> why it could not be written
    truncated_bytes: int = 0
    replaced: bool = False          # an earlier recovery of the same bag was replaced


def _is_complete(path: Path) -> bool:
    try:
        open_reader(path).close()
        return True
    except BagError:
        return False


def _recovered_from(out: Path) -> Optional[str]:
    """The source recorded in an earlier recovery's metadata.yaml (None: not a recovery written here)."""
    import yaml
    try:
        info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        return (info.get('custom_data') or {}).get(RECOVERED_FROM_KEY)
    except Exception:
        return None


def recover_bag(path, out=None) -> RecoveryResult:
    """Rewrite what an unclosed bag holds into a complete bag (default ``<path>_recovered``).

    MCAP: every complete chunk is kept (the recorder writes one at least every FLUSH_PERIOD_S = 0.1 s);
    sqlite3: every committed transaction (committed as often). Idempotent: a bag that is complete is left alone,
    and an earlier recovery of the same bag is replaced (written next to it first, so a failure leaves it intact);
    any other existing output is refused.
    """
    import shutil
    from rosbags.rosbag2 import StoragePlugin, Writer
    path = Path(path)
    if path.is_file():
        path = path.parent
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    storage, kind = find_storage_file(path)
    if storage is None:
        raise BagError(f'{path}: no .mcap or .db3 file to recover')
    if _is_complete(path):
        return RecoveryResult(path, None, read_summary(path).counts, {})
    out = Path(out) if out else path.with_name(path.name + '_recovered')
    if out.resolve() == path.resolve():
        raise BagError(f'the recovered bag cannot replace its source {path}: choose another -o')
    replaced = out.exists()
    if replaced and _recovered_from(out) != str(path.resolve()):
        raise BagError(f'{out} exists and is not a recovery of {path}: remove it or choose another -o')
    stats = {'messages': 0, 'chunks': 0, 'truncated_bytes': 0}
    if kind == 'mcap':
        channels = _scan_mcap(storage, stats)
    else:
        try:
            channels = _scan_sqlite(storage)
        except sqlite3.DatabaseError as e:
            raise BagError(f'{storage}: sqlite3 database unreadable ({e})') from None
    # written in a hidden sibling directory under its final name (rosbags names the storage file after it),
    # then moved into place: a failed recovery never destroys an earlier one
    staging = out.with_name(f'.{out.name}.partial')
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    writer = Writer(staging / out.name, version=8,
                    storage_plugin=StoragePlugin.MCAP if kind == 'mcap' else StoragePlugin.SQLITE3)
    writer.set_custom_data(RECOVERED_FROM_KEY, str(path.resolve()))
    writer.open()
    counts, skipped = {}, {}
    try:
        merged = []
        for ch in channels.values():
            if not has_definition(ch.msgtype):
                skipped[ch.topic] = f'type {ch.msgtype!r} has no definition in the ROS 2 Jazzy type store'
                continue
            conn = writer.add_connection(ch.topic, ch.msgtype, typestore=typestore(),
                                         serialization_format=ch.encoding or 'cdr', offered_qos_profiles=ch.qos)
            counts[ch.topic] = counts.get(ch.topic, 0) + len(ch.messages)
            merged.extend((t, conn.id, conn, d) for t, d in ch.messages)
        merged.sort(key=lambda x: (x[0], x[1]))
        for t, _, conn, d in merged:
            writer.write(conn, t, d)
    finally:
        writer.close()
    if replaced:
        shutil.rmtree(out)
    (staging / out.name).rename(out)
    staging.rmdir()
    return RecoveryResult(path, out, counts, skipped, stats['truncated_bytes'], replaced)

