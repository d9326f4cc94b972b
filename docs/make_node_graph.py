"""Draws docs/img/node_graph.png: the three nodes and the contract topics (run: python docs/make_node_graph.py)."""
from pathlib import Path

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

NODES = {'hw_sim\n(crawler_hw_sim)\nPyBullet, 1 kHz': (0.12, 0.5), 'walking_layer\n(crawler_walking)': (0.55, 0.78),
         'leg_odometry\n(crawler_odometry)': (0.55, 0.22), 'teleop_keyboard /\ncommand_script /\nnavigation': (0.92, 0.78),
         'bag_record /\nevaluation': (0.9, 0.08)}
EDGES = [('hw_sim\n(crawler_hw_sim)\nPyBullet, 1 kHz', 'walking_layer\n(crawler_walking)', 'joint_states, /clock', 0.08),
         ('walking_layer\n(crawler_walking)', 'hw_sim\n(crawler_hw_sim)\nPyBullet, 1 kHz', 'joint_commands', 0.08),
         ('hw_sim\n(crawler_hw_sim)\nPyBullet, 1 kHz', 'leg_odometry\n(crawler_odometry)', 'joint_states, /clock', 0.0),
         ('teleop_keyboard /\ncommand_script /\nnavigation', 'walking_layer\n(crawler_walking)',
          'cmd_vel, safety_value,\nleg_loss', 0.35),
         ('walking_layer\n(crawler_walking)', 'teleop_keyboard /\ncommand_script /\nnavigation',
          'velocity_envelope/*,\ngait_state', 0.35),
         ('leg_odometry\n(crawler_odometry)', 'bag_record /\nevaluation', 'odom, odom/stage1', 0.0),
         ('hw_sim\n(crawler_hw_sim)\nPyBullet, 1 kHz', 'bag_record /\nevaluation', 'ground_truth/odom', -0.25)]


def main():
    fig, ax = plt.subplots(figsize=(9, 5.2), dpi=100)
    ax.set_axis_off()
    for name, (x, y) in NODES.items():
        main_node = '(' in name
        ax.add_patch(FancyBboxPatch((x - 0.1, y - 0.07), 0.2, 0.14, boxstyle='round,pad=0.01',
                                    fc='#dbe9f6' if main_node else '#eeeeee', ec='#1f4e79' if main_node else '#777'))
        ax.text(x, y, name, ha='center', va='center', fontsize=8.5)
    for a, b, label, rad in EDGES:
        (x0, y0), (x1, y1) = NODES[a], NODES[b]
        ax.annotate('', xy=(x1, y1), xytext=(x0, y0),
                    arrowprops=dict(arrowstyle='->', lw=1.3, color='#333', shrinkA=38, shrinkB=38,
                                    connectionstyle=f'arc3,rad={rad}'))
        mx, my = (x0 + x1) / 2, (y0 + y1) / 2
        ax.text(mx + rad * (y1 - y0) * 0.6, my - rad * (x1 - x0) * 0.6, label, fontsize=7.5, ha='center',
                va='center', color='#8b0000', bbox=dict(fc='white', ec='none', alpha=0.8, pad=0.5))
    ax.text(0.12, 0.32, 'all nodes: diagnostics\nsim time from /clock', ha='center', fontsize=7.5, color='#555')
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1)
    out = Path(__file__).resolve().parent / 'img' / 'node_graph.png'
    fig.savefig(out, bbox_inches='tight')
    print(out)


if __name__ == '__main__':
    main()
