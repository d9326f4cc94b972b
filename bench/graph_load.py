#!/usr/bin/env python3
"""The graph under load: the three processes walking 40 mm/s while ``--hogs`` Python busy loops (default 2, one per
core of a 2-core machine) run for ``--hog-s`` seconds at normal priority. Does the default (paced) degrade instead of
breaking? Figures before / during / after the hogs: real-time factor (hw_sim's loop diagnostics), late commands
(steps taken without the answer), distance walked (ground truth), base height and tilt (fall?), legs the walking
layer's failure detector declared lost (leg_loss/detected: false faults, the legs are intact).

Usage: bench/graph_load.py [--mode paced|realtime] [--hog-s 20] [--hogs 2] [--json FILE]
"""
import argparse
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
for p in (ROOT, HERE):
    if p not in sys.path:
        sys.path.insert(0, p)
from graph_realtime import Graph  # noqa: E402  (bench/ is on sys.path)

HOG = 'import time\nt = time.monotonic() + {s}\nwhile time.monotonic() < t:\n    pass\n'


def _tilt_deg(q):
    x, y, z, w = q
    # angle between the base z axis and the world z axis
    zz = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, zz))))


def measure_under_load(mode='paced', hog_s=20.0, hogs=2, settle_s=3.0):
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String

    from crawler_msgs_py.layout import Topics
    from crawler_msgs_py.ros import QOS_CONTROLLER, QOS_LATCHED
    with Graph(mode, hw_params={'diagnostics_period_s': 0.5}) as g:
        gt = {'x': None, 'z_min': 1.0, 'tilt_max': 0.0, 'z': None}
        detected = []

        def on_gt(m):
            p, q = m.pose.pose.position, m.pose.pose.orientation
            gt['x'], gt['z'] = p.x, p.z
            if watching[0]:
                gt['z_min'] = min(gt['z_min'], p.z)
                gt['tilt_max'] = max(gt['tilt_max'], _tilt_deg((q.x, q.y, q.z, q.w)))
        watching = [False]
        g.node.create_subscription(Odometry, Topics.GROUND_TRUTH, on_gt, QOS_CONTROLLER)
        g.node.create_subscription(String, Topics.LEG_LOSS_DETECTED, lambda m: detected.append(m.data), QOS_LATCHED)
        g.wait_walking()
        g.spin(settle_s)

        def mark():
            loop = g.latest('hw_sim: loop')
            return {'wall': time.perf_counter(), 'sim': float(loop['sim_time_s']), 'x': gt['x'],
                    'late': float(loop['late_commands'])}
        phases = {'before': mark()}
        watching[0] = True
        procs = [subprocess.Popen([sys.executable, '-c', HOG.format(s=hog_s)]) for _ in range(hogs)]
        try:
            g.spin(hog_s)
        finally:
            for p in procs:
                p.wait()
        phases['during'] = mark()
        g.spin(settle_s)
        phases['after'] = mark()
        cpu_alive = {n: p.poll() is None for n, p in g.group.procs.items()}

    def seg(a, b):
        wall = b['wall'] - a['wall']
        return {'rtf': (b['sim'] - a['sim']) / wall if wall > 0 else 0.0,
                'distance_m': (b['x'] - a['x']) if a['x'] is not None and b['x'] is not None else float('nan'),
                'late_commands': int(b['late'] - a['late']), 'sim_s': b['sim'] - a['sim']}
    return {'mode': mode, 'hogs': hogs, 'hog_s': hog_s, 'cpu_count': os.cpu_count(),
            'before_to_hogs': seg(phases['before'], phases['during']),
            'after_hogs': seg(phases['during'], phases['after']),
            'base_height_min_m': gt['z_min'], 'tilt_max_deg': gt['tilt_max'],
            'detected_lost': [d for d in detected if d], 'processes_alive': cpu_alive}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--mode', default='paced', choices=('paced', 'realtime'))
    ap.add_argument('--hog-s', type=float, default=20.0)
    ap.add_argument('--hogs', type=int, default=2)
    ap.add_argument('--json')
    a = ap.parse_args(argv)
    r = measure_under_load(a.mode, a.hog_s, a.hogs)
    h, af = r['before_to_hogs'], r['after_hogs']
    print(f'graph under load ({r["mode"]}, {r["hogs"]} busy loops for {r["hog_s"]:.0f} s, {r["cpu_count"]} cores)')
    print(f'  with the hogs: {h["rtf"]:.2f}x real time, {h["distance_m"] * 1000:.0f} mm walked in {h["sim_s"]:.1f} s '
          f'sim, {h["late_commands"]} steps without the answer')
    print(f'  after:         {af["rtf"]:.2f}x real time, {af["distance_m"] * 1000:.0f} mm walked')
    print(f'  base height min {r["base_height_min_m"] * 1000:.0f} mm, tilt max {r["tilt_max_deg"]:.1f} deg, '
          f'legs declared lost: {r["detected_lost"] or "none"}')
    if a.json:
        import json
        with open(a.json, 'w') as f:
            json.dump(r, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
