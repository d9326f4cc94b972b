"""``crawler-odometry-eval INPUT --out DIR``: run the leg odometry offline and compare it with ground truth.

INPUT is a scenario output folder (or file) with ``log.npz`` (t, position/velocity/effort (N, 18), gt_position,
gt_quaternion_xyzw), or a rosbag2 folder (sqlite3 or MCAP) holding ``joint_states`` (sensor_msgs/JointState) and
``ground_truth/odom`` (nav_msgs/Odometry), any namespace. The estimator sees only the joint states, through the
same ``LegOdometry.update`` as the node; the ground truth is interpolated at the joint-state stamps.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

from crawler_msgs_py.layout import MessageError, Topics, validate_joint_arrays


class InputError(RuntimeError):
    """The input cannot be evaluated; the text says why."""


def _stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def _match(topic: str, name: str) -> bool:
    topic = topic.lstrip('/')
    return topic == name or topic.endswith('/' + name)


def load_bag(path: Path, joint_topic: str = Topics.JOINT_STATES, gt_topic: str = Topics.GROUND_TRUTH) -> dict:
    """rosbag2 folder -> log dict (joint states in contract order, ground truth at their stamps)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from scipy.spatial.transform import Rotation, Slerp
    store = get_typestore(Stores.ROS2_JAZZY)
    t, q, v, e, gt_t, gt_p, gt_q = [], [], [], [], [], [], []
    rejected = 0
    with AnyReader([Path(path)], default_typestore=store) as reader:
        js = [c for c in reader.connections if _match(c.topic, joint_topic)]
        gt = [c for c in reader.connections if _match(c.topic, gt_topic)]
        if not js:
            raise InputError(f'{path}: no {joint_topic!r} topic (topics: '
                             f'{sorted({c.topic for c in reader.connections})})')
        if not gt:
            raise InputError(f'{path}: no {gt_topic!r} topic: ground truth is needed for the evaluation')
        for conn, _, raw in reader.messages(connections=js + gt):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn in gt:
                pp, o = msg.pose.pose.position, msg.pose.pose.orientation
                gt_t.append(_stamp(msg.header))
                gt_p.append((pp.x, pp.y, pp.z))
                gt_q.append((o.x, o.y, o.z, o.w))
                continue
            try:
                s = validate_joint_arrays(list(msg.name), msg.position, msg.velocity, msg.effort,
                                          stamp_s=_stamp(msg.header))
            except MessageError:
                rejected += 1
                continue
            t.append(s.stamp_s)
            q.append(s.position.reshape(18))
            v.append(s.velocity.reshape(18))
            e.append(s.effort.reshape(18))
    if len(t) < 2 or len(gt_t) < 2:
        raise InputError(f'{path}: too few messages ({len(t)} joint states, {len(gt_t)} ground truth)')
    t = np.asarray(t)
    order = np.argsort(t, kind='stable')
    t = t[order]
    gt_t = np.asarray(gt_t)
    go = np.argsort(gt_t, kind='stable')
    gt_t, gt_p, gt_q = gt_t[go], np.asarray(gt_p)[go], np.asarray(gt_q)[go]
    keep = np.concatenate([[True], np.diff(gt_t) > 0])
    gt_t, gt_p, gt_q = gt_t[keep], gt_p[keep], gt_q[keep]
    tc = np.clip(t, gt_t[0], gt_t[-1])
    p_i = np.stack([np.interp(tc, gt_t, gt_p[:, k]) for k in range(3)], axis=-1)
    q_i = Slerp(gt_t, Rotation.from_quat(gt_q))(tc).as_quat()
    return {'t': t, 'position': np.asarray(q)[order], 'velocity': np.asarray(v)[order],
            'effort': np.asarray(e)[order], 'gt_position': p_i, 'gt_quaternion_xyzw': q_i,
            'rejected_joint_states': rejected}


def load_input(path) -> dict:
    path = Path(path)
    if path.is_file() and path.suffix == '.npz':
        return dict(np.load(path))
    if path.is_dir() and (path / 'log.npz').is_file():
        return dict(np.load(path / 'log.npz'))
    if path.is_dir() and (path / 'metadata.yaml').is_file():
        return load_bag(path)
    if path.is_dir() and (any(path.glob('*.mcap')) or any(path.glob('*.db3'))):
        raise InputError(f'{path}: bag without metadata.yaml (not closed cleanly?): reindex or recover it first')
    raise InputError(f'{path}: neither a scenario output (log.npz) nor a rosbag2 folder (metadata.yaml)')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='crawler-odometry-eval', description=__doc__.split('\n\n')[0])
    ap.add_argument('input', help='scenario output folder / log.npz, or a rosbag2 folder')
    ap.add_argument('--out', required=True, help='output folder: table, metrics JSON, TUM files, plots')
    ap.add_argument('--params', default=None, help='an odometry.yaml in ROS 2 format (node leg_odometry)')
    ap.add_argument('--label', default=None, help='title of the plots and the table')
    args = ap.parse_args(argv)
    from . import config as cfgmod
    from .evaluation import evaluate_log, format_table
    try:
        log = load_input(args.input)
        missing = [k for k in ('t', 'position', 'effort', 'gt_position', 'gt_quaternion_xyzw') if k not in log]
        if missing:
            raise InputError(f'{args.input}: log lacks {missing}')
        params = None
        if args.params:
            params = cfgmod.load_file(args.params)
        result = evaluate_log(log, out_dir=args.out, params=params, label=args.label or Path(args.input).name)
    except (InputError, cfgmod.ParameterError, OSError) as e:
        print(f'crawler-odometry-eval: error: {e}', file=sys.stderr)
        return 2
    print(format_table(result))
    f, s1 = result['fused'], result['stage1']
    print(f'fused: {f["endpoint_pct"]:.2f} % of {f["path_m"]:.3f} m (0.5 m pieces: median {f["rpe_median_pct"]:.2f}'
          f' %, worst {f["rpe_worst_pct"]:.2f} %), yaw error {f["yaw_error_deg"]:+.2f} deg, pitch/roll rms '
          f'{f["pitch_rms_deg"]:.2f}/{f["roll_rms_deg"]:.2f} deg; stage 1 alone: {s1["endpoint_pct"]:.2f} %; '
          f'{result["update_time_us"]:.0f} us per update')
    print(f'written to {args.out}: {", ".join(result.get("files", []))}')
    summary = {k: result[k] for k in ('stage1', 'fused', 'checkpoints', 'mode_switches', 'valid_fraction')}
    with open(Path(args.out) / 'summary_odometry.json', 'w') as fh:
        from .metrics import json_safe
        json.dump(json_safe(summary), fh, indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
