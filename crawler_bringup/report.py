"""Report of a run: gait diagram, ground truth vs odometry trajectory, the odometry error table, and frames (plus an
animated GIF) of the robot rendered offscreen by PyBullet. No rclpy: it reads a bag (rosbags) or the batch
runner's ``log.npz``.

    python -m crawler_bringup.report BAG_OR_LOG_NPZ --out DIR [--terrain type=step,height_m=0.03,distance_m=0.55]
"""
import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from crawler_msgs_py.layout import GAIT_LEG_FIELDS, LEGS

_NLF = len(GAIT_LEG_FIELDS)


@dataclass
class RunData:
    """Everything the report needs, as arrays on sim time [s]."""
    t: np.ndarray                         # (N,) joint sample times
    q: np.ndarray                         # (N, 18) joint angles, contract order
    gt_t: np.ndarray                      # (G,)
    gt_position: np.ndarray               # (G, 3) world
    gt_quaternion_xyzw: np.ndarray        # (G, 4)
    odom_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    odom_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    odom_quaternion_xyzw: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    phase_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    phase: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))   # 0 stance, 1 swing, 2 lost
    stability_margin_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    counts: Dict[str, int] = field(default_factory=dict)
    source: str = ''


def _stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def load_bag(path) -> RunData:
    """A bag with joint_states, ground_truth/odom, odom (optional) and gait_state (optional)."""
    from .bag_common import read_messages, read_summary
    summary = read_summary(path)
    t, q, gt_t, gt_p, gt_q, od_t, od_p, od_q, ph_t, ph, sm = ([] for _ in range(11))
    for topic, _, m in read_messages(path):
        if topic.endswith('joint_states'):
            t.append(_stamp(m.header))
            q.append(np.asarray(m.position, float))
        elif topic.endswith('ground_truth/odom'):
            gt_t.append(_stamp(m.header))
            p = m.pose.pose
            gt_p.append((p.position.x, p.position.y, p.position.z))
            gt_q.append((p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))
        elif topic.endswith('/odom') and 'ground_truth' not in topic and 'stage1' not in topic:
            od_t.append(_stamp(m.header))
            p = m.pose.pose
            od_p.append((p.position.x, p.position.y, p.position.z))
            od_q.append((p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))
        elif topic.endswith('gait_state'):
            a = np.asarray(m.data, float)
            if a.size >= 6 * _NLF + 3:
                ph.append(a[0:6 * _NLF:_NLF])
                ph_t.append(a[6 * _NLF])     # GAIT_GLOBAL_FIELDS[0] = stamp_s
                sm.append(a[6 * _NLF + 2])   # stability_margin_m
    if not t or not gt_t:
        raise ValueError(f'{path}: a report needs joint_states and ground_truth/odom in the bag '
                         f'(has {sorted(summary.counts)})')
    return RunData(np.array(t), np.array(q), np.array(gt_t), np.array(gt_p), np.array(gt_q),
                   np.array(od_t), np.array(od_p).reshape(-1, 3), np.array(od_q).reshape(-1, 4),
                   np.array(ph_t), np.array(ph).reshape(-1, 6), np.array(sm), summary.counts, str(path))


def load_log_npz(path) -> RunData:
    """The batch runner's log: t, position (N,18), gt_position (N,3), gt_quaternion_xyzw (N,4), phase (N,6);
    optional odom_position (N,3) / odom_quaternion_xyzw (N,4) (with odom_t or on t)."""
    d = np.load(path)
    t = d['t']
    q = d['position'].reshape(len(t), -1)
    od_p = d['odom_position'] if 'odom_position' in d else np.zeros((0, 3))
    od_t = d['odom_t'] if 'odom_t' in d else (t if len(od_p) == len(t) else np.zeros(0))
    od_q = d['odom_quaternion_xyzw'] if 'odom_quaternion_xyzw' in d else np.tile([0, 0, 0, 1.0], (len(od_p), 1))
    ph = d['phase'] if 'phase' in d else np.zeros((0, 6))
    return RunData(t, q, t, d['gt_position'], d['gt_quaternion_xyzw'], od_t, od_p, od_q,
                   t if len(ph) == len(t) else np.zeros(0), ph, np.zeros(0), {'samples': len(t)}, str(path))


def load(path) -> RunData:
    p = Path(path)
    return load_log_npz(p) if p.suffix == '.npz' else load_bag(p)


# --------------------------------------------------------------------------- geometry
def yaw_of(qxyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(qxyzw, float).T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def align_ground_truth(d: RunData) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth expressed in the odom frame (REP-105: odom = the start pose, same first sample), sampled at
    the odometry times: returns (odom_t, gt_xy_in_odom (M,2), gt_yaw_in_odom (M,))."""
    if len(d.odom_t) == 0:
        return np.zeros(0), np.zeros((0, 2)), np.zeros(0)
    gx = np.interp(d.odom_t, d.gt_t, d.gt_position[:, 0])
    gy = np.interp(d.odom_t, d.gt_t, d.gt_position[:, 1])
    gyaw = np.unwrap(yaw_of(d.gt_quaternion_xyzw))
    gyaw = np.interp(d.odom_t, d.gt_t, gyaw)
    oyaw = np.unwrap(yaw_of(d.odom_quaternion_xyzw))
    # rigid 2-D transform putting the first ground-truth pose onto the first odometry pose
    dyaw = oyaw[0] - gyaw[0]
    c, s = math.cos(dyaw), math.sin(dyaw)
    rel = np.stack([gx - gx[0], gy - gy[0]], 1)
    xy = rel @ np.array([[c, s], [-s, c]]) + d.odom_position[0, :2]
    return d.odom_t, xy, gyaw + dyaw


@dataclass
class Segment:
    name: str
    t0: float
    t1: float


def error_table(d: RunData, segments: Sequence[Segment] = ()) -> List[dict]:
    """Per segment (and the whole run): distance travelled (ground truth), final position error of the odometry
    relative to the segment start [m and % of distance, the thesis' measure], max error, yaw drift."""
    t, gxy, gyaw = align_ground_truth(d)
    if len(t) < 2:
        return []
    oxy = d.odom_position[:, :2]
    oyaw = np.unwrap(yaw_of(d.odom_quaternion_xyzw))
    rows = []
    segs = list(segments) + [Segment('whole run', float(t[0]), float(t[-1]))]
    for seg in segs:
        m = (t >= seg.t0) & (t <= seg.t1)
        if m.sum() < 2:
            continue
        i = np.flatnonzero(m)
        g = gxy[i] - gxy[i[0]]
        o = oxy[i] - oxy[i[0]]
        # compare displacements in the frame of the segment start (drift accumulated before is removed)
        dy = oyaw[i[0]] - gyaw[i[0]]
        c, s = math.cos(dy), math.sin(dy)
        g = g @ np.array([[c, s], [-s, c]])
        err = np.linalg.norm(o - g, axis=1)
        dist = float(np.sum(np.linalg.norm(np.diff(gxy[i], axis=0), axis=1)))
        yaw_err = float(np.degrees((oyaw[i[-1]] - oyaw[i[0]]) - (gyaw[i[-1]] - gyaw[i[0]])))
        rows.append({'segment': seg.name, 't0_s': float(t[i[0]]), 't1_s': float(t[i[-1]]), 'distance_m': dist,
                     'final_error_m': float(err[-1]), 'max_error_m': float(err.max()),
                     'error_pct': float(100 * err[-1] / dist) if dist > 0.01 else float('nan'),
                     'yaw_error_deg': yaw_err})
    return rows


def table_markdown(rows: List[dict]) -> str:
    out = ['| segment | t [s] | distance [m] | final error [mm] | max error [mm] | error [% of distance] | '
           'yaw error [deg] |', '| --- | --- | --- | --- | --- | --- | --- |']
    for r in rows:
        pct = '-' if not np.isfinite(r['error_pct']) else f'{r["error_pct"]:.1f}'
        out.append(f'| {r["segment"]} | {r["t0_s"]:.1f}-{r["t1_s"]:.1f} | {r["distance_m"]:.3f} | '
                   f'{1000 * r["final_error_m"]:.1f} | {1000 * r["max_error_m"]:.1f} | {pct} | '
                   f'{r["yaw_error_deg"]:+.1f} |')
    return '\n'.join(out)


# --------------------------------------------------------------------------- plots
def plot_gait(d: RunData, path, segments: Sequence[Segment] = ()):
    """Thesis-style gait diagram (crawler_walking.plots.draw_gait) over the stability margin."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from crawler_walking.plots import draw_gait
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 4.2), sharex=True, gridspec_kw={'height_ratios': [3, 1]})
    if len(d.phase_t):
        draw_gait(ax, d.phase_t, d.phase, title='gait diagram (grey: swing / return stroke, red hatch: leg lost)',
                  marks=[(s.t0, s.name) for s in segments])
    if len(d.stability_margin_m):
        ax2.plot(d.phase_t, 1000 * d.stability_margin_m, lw=0.6)
        ax2.set_ylabel('stability\nmargin [mm]')
    ax2.set_xlabel('sim time [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectory(d: RunData, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t, gxy, gyaw = align_ground_truth(d)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    if len(t):
        ax.plot(gxy[:, 0], gxy[:, 1], 'k-', lw=1.5, label='ground truth (emulator)')
        ax.plot(d.odom_position[:, 0], d.odom_position[:, 1], 'tab:red', lw=1.0, label='leg odometry')
        ax2.plot(t, 1000 * np.linalg.norm(d.odom_position[:, :2] - gxy, axis=1), 'tab:red', lw=0.8)
    else:
        ax.plot(d.gt_position[:, 0], d.gt_position[:, 1], 'k-', label='ground truth (no odometry recorded)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x [m] (odom frame)')
    ax.set_ylabel('y [m]')
    ax.legend(fontsize=8)
    ax.set_title('trajectory')
    ax2.set_xlabel('sim time [s]')
    ax2.set_ylabel('position error [mm]')
    ax2.set_title('odometry position error (xy)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- rendering
class Renderer:
    """The robot posed from recorded data in an own PyBullet DIRECT client, drawn with ER_TINY_RENDERER."""

    def __init__(self, terrain: Optional[dict] = None, width: int = 480, height: int = 360):
        import os
        import tempfile
        import pybullet as p
        from crawler_description import default_model
        from crawler_description.urdf import write_urdf
        self.p = p
        self.w, self.h = width, height
        self.cid = p.connect(p.DIRECT)
        self._dir = tempfile.mkdtemp(prefix='crawler_render_')
        urdf = write_urdf(default_model(), os.path.join(self._dir, 'crawler.urdf'))
        self.body = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=self.cid)
        names = {p.getJointInfo(self.body, j, physicsClientId=self.cid)[1].decode(): j
                 for j in range(p.getNumJoints(self.body, physicsClientId=self.cid))}
        self.idx = [names[f'{leg}_j{k}'] for leg in LEGS for k in (1, 2, 3)]
        self.idx4 = [names[f'{leg}_j4'] for leg in LEGS]
        try:
            from crawler_hw_sim.terrain import Terrain, resolve_terrain
            Terrain(self.cid, resolve_terrain(terrain), 0.8)
        except Exception:   # the emulator package is optional for a report: fall back to a plain ground
            col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.cid)
            p.createMultiBody(0, col, -1, physicsClientId=self.cid)

    def frame(self, base_pos, base_quat, q18, yaw_deg=40.0, pitch_deg=-28.0, dist_m=0.75) -> np.ndarray:
        p = self.p
        p.resetBasePositionAndOrientation(self.body, base_pos, base_quat, physicsClientId=self.cid)
        q = np.asarray(q18, float).reshape(6, 3)
        for i, j in enumerate(self.idx):
            p.resetJointState(self.body, j, float(q.reshape(18)[i]), physicsClientId=self.cid)
        for leg, j in enumerate(self.idx4):    # distal joint coupled 1:1 to the medial one
            p.resetJointState(self.body, j, float(q[leg, 2]), physicsClientId=self.cid)
        view = p.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=base_pos, distance=dist_m, yaw=yaw_deg,
                                                   pitch=pitch_deg, roll=0, upAxisIndex=2)
        proj = p.computeProjectionMatrixFOV(fov=50, aspect=self.w / self.h, nearVal=0.02, farVal=10)
        img = p.getCameraImage(self.w, self.h, view, proj, renderer=p.ER_TINY_RENDERER,
                               physicsClientId=self.cid)
        return np.reshape(np.asarray(img[2], np.uint8), (self.h, self.w, 4))[:, :, :3]

    def close(self):
        import shutil
        self.p.disconnect(self.cid)
        shutil.rmtree(self._dir, ignore_errors=True)


def render(d: RunData, out_dir, times: Sequence[float], terrain=None, gif_frames: int = 48,
           labels: Sequence[str] = ()) -> Tuple[List[Path], Optional[Path]]:
    """PNG frames at ``times`` and an animated GIF over the whole run."""
    from PIL import Image
    out_dir = Path(out_dir)
    r = Renderer(terrain)
    pngs = []

    def pose_at(t):
        i = int(np.clip(np.searchsorted(d.t, t), 0, len(d.t) - 1))
        k = int(np.clip(np.searchsorted(d.gt_t, t), 0, len(d.gt_t) - 1))
        return d.gt_position[k], d.gt_quaternion_xyzw[k], d.q[i]
    try:
        for n, t in enumerate(times):
            img = r.frame(*pose_at(t))
            name = labels[n] if n < len(labels) else f'{t:05.1f}s'
            path = out_dir / f'frame_{n:02d}_{name}.png'
            Image.fromarray(img).save(path)
            pngs.append(path)
        gif = None
        if gif_frames > 1:
            ts = np.linspace(d.t[0], d.t[-1], gif_frames)
            r.w, r.h = 320, 240
            imgs = [Image.fromarray(r.frame(*pose_at(t))) for t in ts]
            gif = out_dir / 'robot.gif'
            span = float(d.t[-1] - d.t[0])
            imgs[0].save(gif, save_all=True, append_images=imgs[1:], loop=0,
                         duration=max(40, int(1000 * span / gif_frames / 2)))   # 2x real time
    finally:
        r.close()
    return pngs, gif


# --------------------------------------------------------------------------- the report
def write_report(d: RunData, out_dir, segments: Sequence[Segment] = (), terrain=None, title='Crawler run',
                 notes: Sequence[str] = (), frame_times: Optional[Sequence[float]] = None,
                 gif_frames: int = 48) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plot_gait(d, out_dir / 'gait_diagram.png', segments)
    plot_trajectory(d, out_dir / 'trajectory.png')
    rows = error_table(d, segments)
    if frame_times is None:
        frame_times = ([0.5 * (s.t0 + s.t1) for s in segments] if segments
                       else list(np.linspace(d.t[0], d.t[-1], 4)))
    labels = [s.name.replace(' ', '_') for s in segments] if segments else []
    pngs, gif = render(d, out_dir, frame_times, terrain, gif_frames, labels)
    import json
    (out_dir / 'odometry_errors.json').write_text(json.dumps(rows, indent=1))
    lines = [f'# {title}', '', *notes, '',
             f'Source: `{d.source}`; {len(d.t)} joint samples over {d.t[-1] - d.t[0]:.1f} s of sim time.', '']
    if d.counts:
        lines += ['| topic | messages |', '| --- | --- |'] + [f'| `{k}` | {v} |' for k, v in sorted(d.counts.items())]
        lines.append('')
    lines += ['## Gait', '', '![gait diagram](gait_diagram.png)', '',
              '## Trajectory: ground truth vs leg odometry', '', '![trajectory](trajectory.png)', '',
              '## Odometry error', '',
              'Errors of the odometry displacement against the emulator ground truth over each segment '
              '(segment start aligned), in % of the distance travelled (the thesis measure, ch. 6).', '',
              table_markdown(rows) if rows else '(no odometry in the data)', '',
              '## The robot (PyBullet offscreen renderer, ER_TINY_RENDERER)', '']
    for pth in pngs:
        lines.append(f'![{pth.stem}]({pth.name})')
    if gif:
        lines += ['', f'Animation over the whole run: ![robot]({gif.name})']
    report = out_dir / 'report.md'
    report.write_text('\n'.join(lines) + '\n')
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='python -m crawler_bringup.report', description=__doc__.split('\n')[0])
    p.add_argument('source', help='bag directory or log.npz')
    p.add_argument('--out', required=True)
    p.add_argument('--terrain', default='', help='terrain of the run for the rendering, e.g. type=step,height_m=0.03')
    p.add_argument('--gif-frames', type=int, default=48)
    args = p.parse_args(argv)
    terrain = None
    if args.terrain:
        from crawler_hw_sim.config import parse_terrain
        try:
            terrain = parse_terrain(args.terrain)
        except ValueError as e:
            p.error(str(e))
    try:
        d = load(args.source)
    except Exception as e:
        print(f'[report] ERROR: {e}', file=sys.stderr)
        return 1
    print(write_report(d, args.out, terrain=terrain, gif_frames=args.gif_frames))
    return 0


if __name__ == '__main__':
    sys.exit(main())
