"""The pictures of a batch run: gait.png (gait diagram with reflex activity, attitude) and trajectory.png (xy path,
height over x)."""
from pathlib import Path


from crawler_walking.plots import draw_gait

from .closed_loop import rpy_deg


def plot_run(log, out, name, sc=None):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = log['t']
    rpy = rpy_deg(log['gt_quaternion_xyzw'])
    fig, ax = plt.subplots(2, 1, figsize=(11, 6), sharex=True, gridspec_kw={'height_ratios': [2, 1]})
    draw_gait(ax[0], t, log['phase'], reflex=log['reflex'],
              title=f'{name}: gait (grey = swing, red hatch = lost; dots: stretch red, search green, elevator brown)')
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
