"""Figures of the gait simulator (matplotlib, Agg): gait diagrams (Fig. 4.4/4.5/5.3), stability margin over
time (Fig. 4.7), stability maps (Fig. 4.6/5.4/5.5), margin minima against speed (Fig. 4.9/5.8)."""
import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crawler_msgs_py.layout import LEGS, LOST, SWING  # noqa: E402

ROW_ORDER = ('R1', 'R2', 'R3', 'L1', 'L2', 'L3')     # bottom to top as in the thesis' gait diagrams
DPI = 100


def _runs(mask):
    """Start/end indices of True runs."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


REFLEX_MARKS = (('tab:red', 'stretch'), ('tab:green', 'search'), ('tab:brown', 'elevator'))


def draw_gait(ax, t, phase, title=None, t_range=None, edge=None, stop=None, reflex=None, marks=()):
    """The gait diagram of the project (thesis style): white stance, dark grey swing (left legs), light grey
    swing (right legs), red hatch lost. Optional: ``edge`` (T, 2) support-polygon edge legs (red bars, Fig. 4.7),
    ``stop`` (T,) central stop (orange), ``reflex`` (T, 6, 3) stretch/search/elevator activity (dots),
    ``marks`` [(t, label)] vertical markers (scenario segments)."""
    t = np.asarray(t, float)
    phase = np.asarray(phase)
    dt = t[1] - t[0] if len(t) > 1 else 0.01
    for row, leg in enumerate(ROW_ORDER):
        k = LEGS.index(leg)
        colour = '0.35' if leg[0] == 'L' else '0.7'
        for state, kw in ((SWING, dict(color=colour)), (LOST, dict(facecolor='none', edgecolor='tab:red',
                                                                    hatch='///', linewidth=0))):
            a, b = _runs(phase[:, k] == state)
            if len(a):
                ax.broken_barh([(t[i] - dt, (j - i) * dt) for i, j in zip(a, b)], (row - 0.4, 0.8), **kw)
        if edge is not None:
            # red bars: stance legs spanning the support-polygon edge closest to the COM (Fig. 4.7)
            on = np.any(edge == k, axis=1)
            a, b = _runs(on)
            if len(a):
                ax.broken_barh([(t[i] - dt, (j - i) * dt) for i, j in zip(a, b)], (row - 0.12, 0.24),
                               color='tab:red', alpha=0.6)
        if reflex is not None:
            for j, (c, _) in enumerate(REFLEX_MARKS):
                on = np.asarray(reflex)[:, k, j] > 0
                if on.any():
                    ax.plot(t[on], np.full(on.sum(), row - 0.45 + 0.12 * j), '.', ms=1, color=c)
    if stop is not None and np.any(stop):
        a, b = _runs(stop)
        for i, j in zip(a, b):
            ax.axvspan(t[i] - dt, t[j - 1], color='tab:orange', alpha=0.3, lw=0)
    for t_mark, label in marks:
        ax.axvline(t_mark, color='tab:blue', lw=0.6, ls=':')
        ax.text(t_mark, 5.65, label, fontsize=7, color='tab:blue')
    ax.set_yticks(range(6))
    ax.set_yticklabels(ROW_ORDER)
    ax.set_ylim(-0.6, 5.6)
    if t_range is not None:
        ax.set_xlim(*t_range)
    if title:
        ax.set_title(title, fontsize=9)


def gait_figure(path, panels, t_window=20.0):
    """panels: list of (title, t, phase, stop); one gait diagram per panel (the last t_window seconds)."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.6 * len(panels) + 0.6), squeeze=False)
    for ax, (title, t, phase, stop) in zip(axes[:, 0], panels):
        t1 = t[-1]
        draw_gait(ax, t, phase, title, (max(t[0], t1 - t_window), t1), stop=stop)
    axes[-1, 0].set_xlabel('t in s')
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def margin_figure(path, t, phase, margin, edge, title='', t_window=20.0):
    """Fig. 4.7: gait diagram with the closest-edge legs in red, and the stability margin over time."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 4.2), sharex=True)
    t1 = t[-1]
    rng = (max(t[0], t1 - t_window), t1)
    draw_gait(a1, t, phase, title, rng, edge=edge)
    a2.plot(t, margin * 1e3, lw=1)
    a2.axhline(0, color='k', lw=0.5)
    a2.set_ylabel('stability margin in mm')
    a2.set_xlabel('t in s')
    a2.set_xlim(*rng)
    sel = (t >= rng[0]) & np.isfinite(margin)
    if sel.any():
        lo = min(0.0, np.nanmin(margin[sel]) * 1e3)
        a2.set_ylim(lo - 5, np.nanmax(margin[sel]) * 1e3 + 5)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def stability_map(ax, a_vals, b_vals, stable, polygon=None, a_scale=1e3, b_scale=1e3, title='',
                  a_label='vx in mm/s', b_label='vy in mm/s', radii=None):
    """Fig. 4.6 style: green dots stable, red squares unstable; grid stable[ia, ib]; optional envelope."""
    A, B = np.meshgrid(np.asarray(a_vals) * a_scale, np.asarray(b_vals) * b_scale, indexing='ij')
    s = np.asarray(stable, bool)
    ax.scatter(A[s], B[s], s=7, c='tab:green', marker='o', lw=0)
    ax.scatter(A[~s], B[~s], s=7, c='tab:red', marker='s', lw=0)
    if polygon is not None:
        outline = np.vstack([polygon, polygon[:1]])
        ax.plot(outline[:, 0] * a_scale, outline[:, 1] * b_scale, 'k-', lw=0.8)
    if radii:
        # curves of equal radius r = v / w (Fig. 4.6 b)
        a = np.linspace(0, A.max(), 50)
        for r in radii:
            for sign in (1, -1):
                ax.plot(a, sign * np.rad2deg(a / a_scale / r) if b_scale != 1e3 else sign * a / r,
                        color='darkgreen', lw=0.6)
    ax.set_xlim(A.min() - 3, A.max() + 3)
    ax.set_ylim(B.min() - 1.5 * abs(B[0, 1] - B[0, 0]), B.max() + 1.5 * abs(B[0, 1] - B[0, 0]))
    ax.set_xlabel(a_label, fontsize=8)
    ax.set_ylabel(b_label, fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.tick_params(labelsize=7)
    ax.set_aspect('auto')


def margin_vs_speed(path, curves, title='Minimum stability margin', ylabel='min. stability margin in mm'):
    """curves: list of (label, speeds m/s, minima m, marker). Fig. 4.9 / 5.8."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for label, v, m, marker in curves:
        ax.plot(np.asarray(v) * 1e3, np.asarray(m) * 1e3, marker=marker, ls='-', lw=0.8, ms=4, label=label)
    ax.axhline(0, color='k', lw=0.5)
    ax.set_xlabel('vx in mm/s')
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
