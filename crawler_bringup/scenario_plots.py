"""The pictures of a batch run: gait.png (gait diagram with reflex activity, attitude) and trajectory.png (xy path,
height over x)."""
from pathlib import Path

import numpy as np

from crawler_msgs_py.layout import LEGS

from .closed_loop import rpy_deg


def plot_run(log, out, name, sc=None):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = log['t']
    rpy = rpy_deg(log['gt_quaternion_xyzw'])
    fig, ax = plt.subplots(2, 1, figsize=(11, 6), sharex=True, gridspec_kw={'height_ratios': [2, 1]})
    order = ('L1', 'L2', 'L3', 'R1', 'R2', 'R3')
    for row, leg in enumerate(order):
        i = LEGS.index(leg)
        ph = log['phase'][:, i]
        for val, color in ((1, 'k'), (2, 'r')):
            m = ph == val
            if m.any():
                edges = np.flatnonzero(np.diff(np.r_[0, m.astype(int), 0]))
                segs = [(t[a], t[min(b, len(t) - 1)] - t[a]) for a, b in zip(edges[::2], edges[1::2])]
                ax[0].broken_barh(segs, (row - 0.4, 0.8), facecolors=color)
        for j, (c, lab) in enumerate((('tab:red', 'stretch'), ('tab:green', 'search'), ('tab:brown', 'elevator'))):
            m = log['reflex'][:, i, j] > 0
            if m.any():
                ax[0].plot(t[m], np.full(m.sum(), row + 0.45 - 0.12 * j), '.', ms=1, color=c)
    ax[0].set_yticks(range(6))
    ax[0].set_yticklabels(order)
    ax[0].invert_yaxis()
    ax[0].set_title(f'{name}: gait (black = swing, red = lost; dots: stretch red, search green, elevator brown)')
    ax[1].plot(t, rpy[:, 0], label='roll')
    ax[1].plot(t, rpy[:, 1], label='pitch')
    ax[1].plot(t, rpy[:, 2] - rpy[0, 2], label='yaw - yaw0')
    ax[1].set_ylabel('deg')
    ax[1].set_xlabel('t [s]')
    ax[1].legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(out) / 'gait.png', dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    p = log['gt_position']
    ax[0].plot(p[:, 0], p[:, 1])
    ax[0].plot(p[0, 0], p[0, 1], 'go')
    ax[0].plot(p[-1, 0], p[-1, 1], 'rs')
    ax[0].set_aspect('equal', adjustable='datalim')
    ax[0].set_xlabel('x [m]')
    ax[0].set_ylabel('y [m]')
    ax[0].set_title(f'{name}: ground-truth path')
    ax[1].plot(p[:, 0], p[:, 2])
    ax[1].set_xlabel('x [m]')
    ax[1].set_ylabel('z [m]')
    terr = (sc or {}).get('terrain') or {}
    if terr.get('type') == 'step':
        ax[1].axvline(float(terr.get('distance_m', 0.3)), color='gray', ls='--', label='edge')
        ax[1].legend()
    ax[1].set_title('body height over x')
    fig.tight_layout()
    fig.savefig(Path(out) / 'trajectory.png', dpi=90)
    plt.close(fig)
