"""Loss of a SIGKILLed recorder: samples published before the kill that the recovered bag lacks.

    PYTHONPATH=. python bench/bag_kill_loss.py [--runs 3] [--hogs 2] [--domain 151]

Per storage (mcap, sqlite3) and run: ``crawler-bag-record joint_states /clock`` (after its ready line) gets a
1 kHz JointState + /clock stream, is SIGKILLed after ~1.5 s, then ``--recover``; the loss is the last published
sample index minus the last recovered one, in ms at 1 kHz. It includes the DDS delivery lag (messages in flight),
so it bounds from above what the recorder itself lost. ``--hogs N`` runs N busy-loop processes meanwhile.

Measured on the shared 2-core machine (load average ~12 from other work), loss in ms per run:
  --hogs 0: mcap [8, 1, 32, 209], sqlite3 [29, 8, 20, 6]; again: mcap [15, 630, 80], sqlite3 [0, 13, 3]
  --hogs 2: mcap [159, 0, 110],   sqlite3 [0, 29, 147]
With 0.1 s chunks but the type store still loaded by the first write and fsync per sqlite3 commit: mcap [235, 44, 1500], sqlite3
[1476, 360, 1389] with 2 hogs; mcap [60, 67, 596], sqlite3 [777, 728, 954] without.
"""
import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np


def one(storage, domain, root, ctx):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from crawler_bringup.bag_common import read_messages, recover_bag
    from crawler_bringup.bag_record import READY_TEXT
    from crawler_msgs_py.ros import QOS_CLOCK_PUB, QOS_SENSOR_PUB, make_joint_state, s_to_stamp
    import rclpy
    bag = Path(tempfile.mkdtemp(prefix='bag_kill_')) / 'bag'
    rec = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bag_record', '-o', str(bag), '-s', storage,
                            'joint_states', '/clock'], stdout=subprocess.PIPE, text=True, cwd=root,
                           env=dict(os.environ, PYTHONPATH=str(root), ROS_DOMAIN_ID=str(domain)))
    for line in rec.stdout:
        if line.startswith(READY_TEXT):
            break
    node = rclpy.create_node('kill_pub', context=ctx)
    pj = node.create_publisher(JointState, 'joint_states', QOS_SENSOR_PUB)
    pc = node.create_publisher(Clock, '/clock', QOS_CLOCK_PUB)
    t0 = time.monotonic()
    while (pj.get_subscription_count() == 0 or pc.get_subscription_count() == 0) and time.monotonic() - t0 < 10:
        time.sleep(0.001)
    published = [0]
    stop = threading.Event()

    def run():
        z = np.zeros((6, 3))
        msg = None
        t0 = time.monotonic()
        i = 0
        while not stop.is_set():
            i += 1
            pc.publish(Clock(clock=s_to_stamp(i * 1e-3)))
            msg = make_joint_state(i * 1e-3, z + i, z, z, msg)
            pj.publish(msg)
            published[0] = i
            d = t0 + i / 1000 - time.monotonic()
            if d > 0:
                time.sleep(d)
    th = threading.Thread(target=run)
    th.start()
    time.sleep(1.5)
    at_kill = published[0]
    rec.send_signal(signal.SIGKILL)
    rec.wait()
    stop.set()
    th.join()
    node.destroy_node()
    res = recover_bag(bag)
    pos = [m.position[0] for _, _, m in read_messages(res.output, ['/joint_states'])]
    return at_kill, int(pos[-1]) if pos else 0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--hogs', type=int, default=2)
    ap.add_argument('--domain', type=int, default=151)
    args = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    root = Path(__file__).resolve().parent.parent
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain)
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(args.hogs)]
    try:
        for storage in ('mcap', 'sqlite3'):
            losses = []
            for _ in range(args.runs):
                at_kill, last = one(storage, args.domain, root, ctx)
                losses.append(at_kill - last)
            print(f'{storage:8s} loss at SIGKILL (ms of a 1 kHz stream, incl. delivery lag): '
                  f'{losses}  max {max(losses)}  ({args.hogs} CPU hogs)')
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        rclpy.shutdown(context=ctx)


if __name__ == '__main__':
    main()
