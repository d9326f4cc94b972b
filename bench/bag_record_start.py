"""What a recorder subscribed first still misses when a publisher starts publishing at once (DDS matching).

    PYTHONPATH=. python bench/bag_record_start.py [--wait-match] [--domain 133]

Starts ``crawler-bag-record joint_states`` and waits for its ready line, then creates a publisher and sends 500
JointState samples at 1 kHz, immediately or (``--wait-match``) once ``get_subscription_count() > 0``; prints how
many the bag holds and the first one. Measured (loaded 2-core machine): immediately 0/500 (cold) and 445/500
(first sample 56) in two runs; with --wait-match 500/500 from sample 1.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--wait-match', action='store_true')
    ap.add_argument('--domain', type=int, default=133)
    args = ap.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from sensor_msgs.msg import JointState
    from crawler_bringup.bag_common import read_messages
    from crawler_bringup.bag_record import READY_TEXT
    from crawler_msgs_py.ros import QOS_SENSOR_PUB, make_joint_state
    bag = Path(tempfile.mkdtemp(prefix='bag_start_')) / 'bag'
    root = Path(__file__).resolve().parent.parent
    rec = subprocess.Popen([sys.executable, '-m', 'crawler_bringup.bag_record', '-o', str(bag), 'joint_states',
                            '--time', 'wall'], stdout=subprocess.PIPE, text=True, cwd=root,
                           env=dict(os.environ, PYTHONPATH=str(root)))
    for line in rec.stdout:
        if line.startswith(READY_TEXT):
            break
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain)
    node = rclpy.create_node('start_pub', context=ctx)
    pub = node.create_publisher(JointState, 'joint_states', QOS_SENSOR_PUB)
    t0 = time.monotonic()
    while args.wait_match and pub.get_subscription_count() == 0 and time.monotonic() - t0 < 5:
        time.sleep(0.001)
    z = np.zeros((6, 3))
    msg = None
    for i in range(1, 501):
        msg = make_joint_state(i * 1e-3, z + i, z, z, msg)
        pub.publish(msg)
        time.sleep(0.001)
    time.sleep(1.0)
    rec.send_signal(2)
    rec.communicate(timeout=30)
    pos = [m.position[0] for _, _, m in read_messages(bag)]
    print(f'recorded {len(pos)} of 500, first sample {pos[0] if pos else None} '
          f'({"after matching" if args.wait_match else "published at once"})')
    node.destroy_node()
    rclpy.shutdown(context=ctx)


if __name__ == '__main__':
    main()
