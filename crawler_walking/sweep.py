"""Coordination-stability sweeps (thesis Fig. 4.6, 5.4, 5.5), margin-vs-speed studies (Fig. 4.9, 5.8) and the
envelope files of params/envelopes/.

Each leg configuration (intact; L1, L2, L3 lost, with and without COG shift) simulates all commands of the
three planes as one batch, split over ``processes`` worker processes. The right-side losses are the mirror
images of the left-side ones (the network and the robot are left/right symmetric).
"""
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .coordination import CoordinationParams
from .envelope import PLANES, VelocityEnvelope, config_name, make_metadata, region_polygon
from .gait_sim import simulate, simulate_parallel

WZ_UNIT = np.deg2rad(1.0)


# leg configurations of the sweep: (lost legs, COG shift)
CONFIGS = (((), False), (('L1',), False), (('L2',), False), (('L3',), False),
           (('L1',), True), (('L2',), True), (('L3',), True))


def sweep_commands(axes):
    """All commands of one configuration, plane after plane: (commands (n, 3), {plane: (start, end)})."""
    cmds, slices = [], {}
    k = 0
    for plane in PLANES:
        c = plane_commands(plane, *axes[plane])
        slices[plane] = (k, k + len(c))
        k += len(c)
        cmds.append(c)
    return np.vstack(cmds), slices


def grid(quick: bool = False, v_max: float = 0.1, wz_max_deg: float = 30.0):
    """Axis values per plane: (a_vals, b_vals). Full planes (the thesis' vx >= 0 half has 861 points)."""
    dv = 0.01 if quick else 0.005
    dw = 2.5 if quick else 1.25     # fine in wz: curves of 2 m radius at 90 mm/s need 2.6 deg/s
    v = np.round(np.arange(-v_max, v_max + 1e-9, dv), 6)
    w = np.deg2rad(np.round(np.arange(-wz_max_deg, wz_max_deg + 1e-9, dw), 6))
    return {'vx_vy': (v, v), 'vx_wz': (v, w), 'vy_wz': (v, w)}


def plane_commands(plane, a_vals, b_vals):
    A, B = np.meshgrid(a_vals, b_vals, indexing='ij')
    c = np.zeros((A.size, 3))
    i, j = {'vx_vy': (0, 1), 'vx_wz': (0, 2), 'vy_wz': (1, 2)}[plane]
    c[:, i] = A.ravel()
    c[:, j] = B.ravel()
    return c


def axis_max(a_vals, b_vals, stable, direction):
    """Largest |value| along an axis ray from the origin that is stable without a gap (grid points)."""
    ia0 = int(np.argmin(np.abs(a_vals)))
    ib0 = int(np.argmin(np.abs(b_vals)))
    axis, sign = direction
    best = 0.0
    if axis == 0:
        idx = range(ia0, len(a_vals)) if sign > 0 else range(ia0, -1, -1)
        for i in idx:
            if not stable[i, ib0]:
                break
            best = abs(a_vals[i])
    else:
        idx = range(ib0, len(b_vals)) if sign > 0 else range(ib0, -1, -1)
        for j in idx:
            if not stable[ia0, j]:
                break
            best = abs(b_vals[j])
    return float(best)


def run_config(lost, cog_shift, axes, params, duration_s, dt_s, processes, label):
    cmds, slices = sweep_commands(axes)
    res = simulate_parallel(cmds, processes=processes, label=label, params=params, lost=lost,
                            cog_shift=cog_shift, duration_s=duration_s, dt_s=dt_s, drop_unstable=True)
    out = {}
    for plane in PLANES:
        a, b = axes[plane]
        s0, s1 = slices[plane]
        out[plane] = res.stable[s0:s1].reshape(len(a), len(b))
    return out, res.wall_s


def margin_study(params, speeds, duration_s, dt_s, lost=(), cog_shift=False, waves='forward'):
    cmds = np.stack([speeds, 0 * speeds, 0 * speeds], 1)
    r = simulate(cmds, params=params, lost=lost, cog_shift=cog_shift, waves=waves, duration_s=duration_s,
                 dt_s=dt_s, margin=True, margin_every=1)
    return r


def run_sweep(out_dir, quick=False, duration_s=None, dt_s=None, processes=2, envelope_dir=None, docs_img=None,
              params: CoordinationParams = None, log=sys.stderr, legs=None, axes=None):
    """The sweep of every configuration, or with ``legs`` (e.g. ('L2',)) only the loss of those left-side legs
    (with and without the COG shift; their envelopes and mirror images are written, the intact robot is kept
    only as the reference of the speed ratios when it is in ``legs`` as 'none'). ``axes``: the grid (default
    ``grid(quick)``)."""
    from . import plots
    t_start = time.time()
    configs = CONFIGS if legs is None else tuple(c for c in CONFIGS if config_name(c[0]) in set(legs))
    lost_legs = tuple(dict.fromkeys(c[0][0] for c in configs if c[0]))
    params = params or CoordinationParams()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duration_s = duration_s or (60.0 if quick else 180.0)
    dt_s = dt_s or (0.02 if quick else 0.01)
    axes = axes or grid(quick)
    maps, walls = {}, {}
    for lost, cog in configs:
        name = config_name(lost) + ('_cog' if cog else '')
        log.write(f'[sweep] {name}: {sum(len(a) * len(b) for a, b in axes.values())} commands, '
                  f'{duration_s:.0f} s at dt {dt_s * 1e3:.0f} ms\n')
        maps[name], walls[name] = run_config(lost, cog, axes, params, duration_s, dt_s, processes, name)
    raw = {f'{name}__{p}': m for name, mp in maps.items() for p, m in mp.items()}
    raw.update({f'axis__{p}__{k}': v for p, ab in axes.items() for k, v in zip('ab', ab)})
    np.savez_compressed(out / 'maps.npz', **raw)
    # ---------------------------------------------------------------- envelopes (star polygons, same rays)
    grid_md = {p: {'a': [round(float(axes[p][0][0]), 6), round(float(axes[p][0][-1]), 6),
                         round(float(axes[p][0][1] - axes[p][0][0]), 6)],
                   'b': [round(float(axes[p][1][0]), 6), round(float(axes[p][1][-1]), 6),
                         round(float(axes[p][1][1] - axes[p][1][0]), 6)]}
               for p in PLANES}
    envs = {}
    for lost, cog in configs:
        if cog:
            continue
        name = config_name(lost)
        polys = {}
        for p in PLANES:
            st = maps[name][p]
            if lost:   # feasible with and without the COG shift
                st = st & maps[name + '_cog'][p]
            polys[p] = region_polygon(*axes[p], st)
        md = make_metadata(grid_md, duration_s, dt_s, quick=bool(quick),
                           cog_shift='intersection of with and without' if lost else 'n/a',
                           criterion='no neighbouring legs in swing together and no central stop after '
                                     f'{max(20.0, duration_s / 3):.0f} s of transient')
        envs[name] = VelocityEnvelope(polys, lost, md)
    for leg in lost_legs:
        m = envs[leg].mirrored()
        envs[m.lost[0]] = m
    env_dirs = [out / 'envelopes'] + ([Path(envelope_dir)] if envelope_dir else [])
    for d in env_dirs:
        for name, e in envs.items():
            e.save(Path(d) / f'{name}.yaml')
    # ---------------------------------------------------------------- maps
    deg = np.rad2deg(1.0)
    for lost, cog in configs:
        name = config_name(lost) + ('_cog' if cog else '')
        fig, axs = plots.plt.subplots(1, 3, figsize=(12, 3.8))
        env = envs[config_name(lost)]
        plots.stability_map(axs[0], *axes['vx_vy'], maps[name]['vx_vy'], env.polygon('vx_vy'),
                            title=f'{name}: vx, vy')
        plots.stability_map(axs[1], *axes['vx_wz'], maps[name]['vx_wz'], env.polygon('vx_wz'), b_scale=deg,
                            title=f'{name}: vx, wz', b_label='wz in deg/s', radii=(0.25, 0.5, 1.0, 2.0))
        plots.stability_map(axs[2], *axes['vy_wz'], maps[name]['vy_wz'], env.polygon('vy_wz'), b_scale=deg,
                            title=f'{name}: vy, wz', a_label='vy in mm/s', b_label='wz in deg/s')
        fig.tight_layout()
        fig.savefig(out / f'envelope_{name}.png', dpi=plots.DPI)
        plots.plt.close(fig)
    # ---------------------------------------------------------------- margins (Fig. 4.9, 5.8)
    speeds = np.round(np.arange(0.01 if quick else 0.005, 0.0951, 0.02 if quick else 0.005), 4)
    log.write(f'[sweep] stability margins: {len(speeds)} speeds x {2 + 2 * len(lost_legs)} configurations\n')
    t0 = time.time()
    studies = {'forward': margin_study(params, speeds, duration_s, dt_s),
               'rearward': margin_study(params, speeds, duration_s, dt_s, waves='rearward')}
    for leg in lost_legs:
        for cog in (False, True):
            studies[leg + ('_cog' if cog else '')] = margin_study(params, speeds, duration_s, dt_s, (leg,), cog)
    walls['margins'] = time.time() - t0

    def stable_minima(r):
        return np.where(r.stable, r.min_margin_m, np.nan)
    plots.margin_vs_speed(out / 'margin_waves.png',
                          [('back-to-front waves (Table 4.1)', speeds, stable_minima(studies['forward']), 'o'),
                           ('front-to-back waves (Fig. 4.8)', speeds, stable_minima(studies['rearward']), 's')],
                          title='Minimum stability margin, forward vs rearward waves (Fig. 4.9)')
    plots.margin_vs_speed(out / 'margin_leg_loss.png',
                          [(f'{leg}{" + COG shift" if cog else ""}', speeds,
                            stable_minima(studies[leg + ('_cog' if cog else '')]), 'o' if cog else 'x')
                           for leg in lost_legs for cog in (False, True)],
                          title='Minimum stability margin with a lost leg (Fig. 5.8)')
    # ---------------------------------------------------------------- summary
    summary = {'duration_s': duration_s, 'dt_s': dt_s, 'quick': bool(quick), 'processes': processes,
               'grid_points': {p: int(len(a) * len(b)) for p, (a, b) in axes.items()},
               'wall_time_s': {}, 'configurations': {}}
    for lost, cog in configs:
        name = config_name(lost) + ('_cog' if cog else '')
        m = maps[name]
        vv, vw = axes['vx_vy'], axes['vx_wz']
        summary['configurations'][name] = {
            'lost': list(lost), 'cog_shift': cog,
            'max_vx_forward_m_s': axis_max(*vv, m['vx_vy'], (0, 1)),
            'max_vx_backward_m_s': axis_max(*vv, m['vx_vy'], (0, -1)),
            'max_vy_left_m_s': axis_max(*vv, m['vx_vy'], (1, 1)),
            'max_vy_right_m_s': axis_max(*vv, m['vx_vy'], (1, -1)),
            'max_wz_left_deg_s': float(np.rad2deg(axis_max(*vw, m['vx_wz'], (1, 1)))),
            'max_wz_right_deg_s': float(np.rad2deg(axis_max(*vw, m['vx_wz'], (1, -1)))),
            'stable_fraction': {p: float(np.mean(m[p])) for p in PLANES},
            'stable_points_vx_ge_0_vx_vy': int(m['vx_vy'][vv[0] >= -1e-9].sum()),
        }
    base = (summary['configurations'].get('none') or {}).get('max_vx_forward_m_s')
    for name, c in summary['configurations'].items():
        c['max_vx_forward_ratio_to_intact'] = round(c['max_vx_forward_m_s'] / base, 3) if base else None
    summary['margins'] = {
        'speeds_m_s': speeds.tolist(),
        **{k: {'stable': r.stable.tolist(),
               'min_margin_m': [None if not np.isfinite(x) else round(float(x), 5) for x in r.min_margin_m],
               'mean_duty_factor': [round(float(np.nanmean(d)), 4) for d in r.duty_factor]}
           for k, r in studies.items()}}
    ratios = {}
    for v in (0.01, 0.05):
        i = int(np.argmin(np.abs(speeds - v)))
        f, r = studies['forward'].min_margin_m[i], studies['rearward'].min_margin_m[i]
        ratios[f'{v * 1e3:.0f}_mm_s'] = round(float(f / r - 1.0), 3) if r > 0 else None
    hi = int(np.flatnonzero(studies['forward'].stable & studies['rearward'].stable).max()) \
        if np.any(studies['forward'].stable & studies['rearward'].stable) else len(speeds) - 1
    ratios[f'{speeds[hi] * 1e3:.0f}_mm_s'] = round(float(studies['forward'].min_margin_m[hi] /
                                                         studies['rearward'].min_margin_m[hi] - 1.0), 3)
    summary['forward_vs_rearward_margin_gain'] = ratios
    summary['envelopes'] = {n: e.extremes() for n, e in envs.items()}
    summary['wall_time_s'] = {k: round(v, 1) for k, v in walls.items()}
    summary['wall_time_s']['total'] = round(time.time() - t_start, 1)
    with open(out / 'summary.json', 'w') as f:
        json.dump(summary, f, indent=1)
    if docs_img:
        d = Path(docs_img)
        d.mkdir(parents=True, exist_ok=True)
        for lost, cog in configs:
            name = config_name(lost) + ('_cog' if cog else '')
            shutil.copy(out / f'envelope_{name}.png', d / f'envelope_{name}.png')
        shutil.copy(out / 'margin_waves.png', d / 'margin_waves.png')
        shutil.copy(out / 'margin_leg_loss.png', d / 'margin_leg_loss.png')
    log.write(f'[sweep] done in {summary["wall_time_s"]["total"]:.0f} s -> {out}\n')
    return summary


def two_leg_envelopes(out_dir, scale: float = 0.7, n_rays: int = 24, duration_s: float = 40.0,
                      dt_s: float = 0.02, rounds: int = 3, shrink: float = 0.6, processes: int = 2,
                      envelope_dir=None, params: CoordinationParams = None, log=sys.stderr) -> dict:
    """Envelopes of every set of two lost legs (the most the walking layer accepts: four functional legs).

    No full sweep per set (15 sets): each starts as the conservative_envelope of its two single-loss
    envelopes scaled by ``scale``; the command at the end of every ray is then simulated (with and without
    the COG shift, like the single-loss sweeps) and the rays whose command is unstable are shortened by
    ``shrink``, for up to ``rounds`` rounds; a ray still unstable after that is set to zero length (a
    tiny polygon around the origin keeps the envelope valid). Returns {name: {'rays': n, 'shortened': k}}."""
    import itertools

    from .envelope import LEGS, PLANE_AXES, conservative_envelope, ray_directions
    params = params or CoordinationParams()
    d = Path(envelope_dir) if envelope_dir else None
    singles = {l: VelocityEnvelope.load((l,), directory=d) for l in LEGS}
    report = {}
    for pair in itertools.combinations(LEGS, 2):
        name = config_name(pair)
        first = conservative_envelope([singles[l] for l in pair], pair, scale=scale, n_rays=n_rays)
        dirs = {p: ray_directions(p, n_rays) for p in PLANES}
        radii = {}
        for p in PLANES:     # ray lengths back from the vertices (vertex k = r_k x the in-plane direction k)
            i, j = PLANE_AXES[p]
            d2 = dirs[p][:, [i, j]]
            radii[p] = np.sum(first.polygons[p] * d2, 1) / np.sum(d2 * d2, 1)
        shortened = np.zeros((len(PLANES), n_rays), bool)
        todo = np.ones((len(PLANES), n_rays), bool)
        t0 = time.time()
        for rnd in range(rounds):
            idx = np.argwhere(todo)
            if not len(idx):
                break
            cmds = np.array([radii[PLANES[a]][k] * dirs[PLANES[a]][k] for a, k in idx])
            stable = np.ones(len(cmds), bool)
            for cog in (False, True):
                res = simulate_parallel(cmds, processes=processes, label=f'{name} round {rnd}', quiet=True,
                                        params=params, lost=pair, cog_shift=cog, duration_s=duration_s,
                                        dt_s=dt_s, drop_unstable=True)
                stable &= res.stable
            todo[:] = False
            for (a, k), ok in zip(idx, stable):
                if not ok:
                    shortened[a, k] = True
                    last = rnd == rounds - 1
                    radii[PLANES[a]][k] = 0.0 if last else radii[PLANES[a]][k] * shrink
                    todo[a, k] = not last
        for p in PLANES:     # a zero ray would make a degenerate polygon: keep 1 % of the ray instead
            radii[p] = np.maximum(radii[p], 0.01)
        md = {'generator': 'crawler_walking.sweep.two_leg_envelopes', 'scale': scale, 'shrink': shrink,
              'rounds': rounds, 'duration_s': duration_s, 'dt_s': dt_s,
              'criterion': 'ray-end commands stable in the gait simulator with and without the COG shift',
              'rays_shortened': int(shortened.sum())}
        env = conservative_envelope([singles[l] for l in pair], pair, scale=scale, n_rays=n_rays, radii=radii,
                                    metadata=md)
        for target in [Path(out_dir)] + ([d] if d else []):
            env.save(target / f'{name}.yaml')
        report[name] = {'rays': 3 * n_rays, 'shortened': int(shortened.sum()), 'wall_s': round(time.time() - t0)}
        log.write(f'[two-leg envelopes] {name}: {int(shortened.sum())} of {3 * n_rays} rays shortened '
                  f'({time.time() - t0:.0f} s)\n')
    return report
