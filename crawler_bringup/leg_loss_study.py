"""``python -m crawler_bringup.leg_loss_study --out DIR``: the leg-loss settings study of thesis Fig. 5.11-5.13.

For each lost leg, each of the four settings (COG shift + stiffness x2, COG shift only, stiffness x2 only,
neither), each walking speed and each *loss phase*, the leg-loss scenario (``params/scenarios/leg_loss_<leg>``:
walk, lose the leg at 20 s, recover it at 60 s) runs in the batch runner, and the interval 5 s after the loss to
the recovery gives the yaw drift rate and the pitch/roll oscillation minima, maxima and amplitudes.

Loss phases (``--phases-s``) shift the loss and recovery times by a fraction of a step cycle, to see whether a
figure depends on the gait phase at which the leg is lost; the table reports the mean of |yaw drift| and of the
amplitudes over them, and their spread. Measured on L3 at 30 mm/s (phases 0, 0.35, 0.7 s; emulator of
2026-12-12 before the friction fix): the figures agree to 0.003 deg/s and 0.02 deg, i.e. the adapted gait settles
into the same cycle, so one phase per setting is the default and the comparison between settings is not a matter
of chance.

A right-side leg runs the scenario of its left mirror leg with the right leg lost. ``--baseline`` (default on)
adds one run per speed and phase with no leg lost (``INTACT``), over the same interval: the intact gait's own yaw
drift (about -0.09 deg/s at 30 mm/s), which the table subtracts to give the *leg-loss-induced* drift that
Fig. 5.11 plots; the comparison of the settings uses the induced drift when the baseline was run.

Writes DIR/study.json, DIR/study.md (a table per leg, measured and the thesis' statement) and DIR/leg_loss_study.png
(one column per leg: |yaw drift| rate, pitch and roll amplitude per setting, mean with min-max bars).
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

SETTINGS = {            # label: scenario overrides (the variants of the leg_loss_* files)
    'cog+stiffness': [],
    'cog only': ['stiffness_factor=1'],
    'stiffness only': ['cog_shift=off'],
    'neither': ['cog_shift=off', 'stiffness_factor=1'],
}
INTACT = 'intact'       # the baseline "leg": no leg lost, same interval
SHORT_LOSS_S, SHORT_RECOVERY_S = 5.0, 35.0     # --short: the loss and recovery times (s)
THESIS = ('disabling reflexes, increasing the joint stiffness and shifting the COG always reduces the pitch and roll '
          'oscillations as well as the associated yaw drift (sec. 5.3, Fig. 5.11-5.13)')


def study_runs(legs, speeds, phases, settings=None, baseline=False):
    """[(leg, speed m/s, phase s, setting label)] of the study, in run order (``settings``: labels of SETTINGS,
    default all; ``baseline``: first one intact run per speed and phase, setting 'neither')."""
    base = [(INTACT, v, ph, 'neither') for v in speeds for ph in phases] if baseline else []
    return base + [(leg, v, ph, s) for leg in legs for v in speeds for s in (settings or SETTINGS) for ph in phases]


def shifted_scenario(leg: str, speed_mps: float, phase_s: float, short: bool = False) -> dict:
    """The leg_loss_<leg> scenario with every command at ``speed_mps`` and the loss/recovery ``phase_s`` later.
    ``short``: the leg is lost at 5 s and recovered at 35 s, the run ends there (the interval of the figures is
    10-35 s instead of 25-60 s of an 80 s run: about 2.3x less CPU time)."""
    from .batch import load_scenario
    lost = [] if leg == INTACT else [leg]
    sc = load_scenario(f'leg_loss_L{leg[1] if leg != INTACT else 3}')   # right legs: the mirror leg's file
    sc['leg_loss'] = [{**e, 'lost': list(lost) if e.get('lost') else []} for e in sc.get('leg_loss') or []]
    if short:
        sc['leg_loss'] = [{'t_s': SHORT_LOSS_S, 'lost': lost}, {'t_s': SHORT_RECOVERY_S, 'lost': []}]
        sc['duration_s'] = SHORT_RECOVERY_S
        sc.pop('expect', None)
        sc.pop('variants', None)
    for c in sc.get('commands') or []:
        if float(c.get('vx_mps', 0.0)) != 0.0:
            c['vx_mps'] = float(speed_mps)
    for e in sc.get('leg_loss') or []:
        e['t_s'] = float(e['t_s']) + float(phase_s)
    if leg == INTACT:
        sc.pop('expect', None)
    sc['name'] = f'leg_loss_{leg}_v{speed_mps * 1000:.0f}_p{phase_s:.2f}'
    return sc


def run_one(job):
    """One run (a module-level function so a process pool can call it); returns the interval figures."""
    leg, v, ph, setting, out, extra, short = job
    from .batch import run_scenario
    sc = shifted_scenario(leg, v, ph, short)
    d = Path(out) / 'runs' / f'{leg}_v{v * 1000:.0f}_{setting.replace(" ", "_").replace("+", "_")}_p{ph:.2f}'
    t0 = time.time()
    s = run_scenario(sc, d, overrides=list(extra) + list(SETTINGS[setting]), progress=False, plots=False,
                     save_log=False, odometry=False)
    dur = (s.get('leg_loss') or {}).get('during') or {}
    return {'leg': leg, 'speed_mps': v, 'phase_s': ph, 'setting': setting, 'fell': bool(s['fell']),
            'distance_during_m': s.get('distance_during_loss_m'),
            'yaw_drift_dps': dur.get('yaw_drift_dps'),
            'pitch_min_deg': dur.get('pitch_min_deg'), 'pitch_max_deg': dur.get('pitch_max_deg'),
            'roll_min_deg': dur.get('roll_min_deg'), 'roll_max_deg': dur.get('roll_max_deg'),
            'pitch_amplitude_deg': dur.get('pitch_amplitude_deg'),
            'roll_amplitude_deg': dur.get('roll_amplitude_deg'), 'wall_s': time.time() - t0}


def aggregate(rows):
    """{(leg, speed, setting): {'n', 'abs_yaw_drift_dps': (mean, min, max), 'pitch_amplitude_deg': ..., ...}}.
    With intact rows (leg INTACT) of the same speed and phase: also 'induced_yaw_drift_dps' (the drift minus the
    intact gait's) and its magnitude 'abs_induced_yaw_drift_dps' (Fig. 5.11: leg-loss-induced drift rate)."""
    baseline = {(r['speed_mps'], r['phase_s']): r['yaw_drift_dps'] for r in rows
                if r['leg'] == INTACT and r['yaw_drift_dps'] is not None}
    groups = {}
    for r in rows:
        groups.setdefault((r['leg'], r['speed_mps'], r['setting']), []).append(r)
    out = {}
    for key, rs in groups.items():
        def stat(vals):
            a = np.array([x for x in vals if x is not None], float)
            return (float(a.mean()), float(a.min()), float(a.max())) if a.size else (float('nan'),) * 3
        out[key] = {'n': len(rs), 'fell': sum(r['fell'] for r in rs),
                    'abs_yaw_drift_dps': stat(abs(r['yaw_drift_dps']) if r['yaw_drift_dps'] is not None else None
                                              for r in rs),
                    'yaw_drift_dps': stat(r['yaw_drift_dps'] for r in rs),
                    'induced_yaw_drift_dps': stat(_induced(r, baseline) for r in rs),
                    'abs_induced_yaw_drift_dps': stat(None if _induced(r, baseline) is None
                                                      else abs(_induced(r, baseline)) for r in rs),
                    'pitch_amplitude_deg': stat(r['pitch_amplitude_deg'] for r in rs),
                    'roll_amplitude_deg': stat(r['roll_amplitude_deg'] for r in rs),
                    'pitch_min_deg': stat(r['pitch_min_deg'] for r in rs),
                    'pitch_max_deg': stat(r['pitch_max_deg'] for r in rs),
                    'roll_min_deg': stat(r['roll_min_deg'] for r in rs),
                    'roll_max_deg': stat(r['roll_max_deg'] for r in rs)}
    return out


def _induced(r, baseline):
    key = (r['speed_mps'], r['phase_s'])
    if r['leg'] == INTACT or r['yaw_drift_dps'] is None or key not in baseline:
        return None
    return r['yaw_drift_dps'] - baseline[key]


def comparisons(agg):
    """Per (leg, speed): is 'cog+stiffness' below 'neither' in mean |yaw drift|, in mean |leg-loss-induced yaw
    drift| (only when the intact baseline was run), in pitch and in roll amplitude?"""
    out = {}
    for (leg, v, s), a in agg.items():
        if s != 'cog+stiffness' or (leg, v, 'neither') not in agg:
            continue
        b = agg[(leg, v, 'neither')]
        keys = [k for k in COMPARED if k != 'abs_induced_yaw_drift_dps' or np.isfinite(a[k][0])]
        out[(leg, v)] = {k: (a[k][0], b[k][0], bool(a[k][0] < b[k][0])) for k in keys}
    return out


COMPARED = {'abs_yaw_drift_dps': 'abs yaw drift', 'abs_induced_yaw_drift_dps': 'abs leg-loss-induced yaw drift',
            'pitch_amplitude_deg': 'pitch amplitude', 'roll_amplitude_deg': 'roll amplitude'}


def format_markdown(agg, comp, phases) -> str:
    lines = [f'Leg-loss settings study: mean (min-max) over {len(phases)} loss phases '
             f'({", ".join(f"+{p:.2f} s" for p in phases)}), interval 5 s after the loss to the recovery.', '',
             f'Thesis: {THESIS}.', '',
             '| leg | speed mm/s | setting | runs | fell | abs yaw drift deg/s | yaw drift deg/s (signed) | '
             'leg-loss-induced yaw drift deg/s (minus intact) | '
             'pitch amplitude deg | roll amplitude deg | pitch min / max deg | roll min / max deg |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']

    def f3(t, d=3):
        return f'{t[0]:.{d}f} ({t[1]:.{d}f}-{t[2]:.{d}f})'
    for (leg, v, s), a in sorted(agg.items(), key=lambda kv: (kv[0][0], kv[0][1], list(SETTINGS).index(kv[0][2]))):
        lines.append(f'| {leg} | {v * 1000:.0f} | {s} | {a["n"]} | {a["fell"]} | {f3(a["abs_yaw_drift_dps"])} | '
                     f'{f3(a["yaw_drift_dps"])} | {f3(a["induced_yaw_drift_dps"])} | '
                     f'{f3(a["pitch_amplitude_deg"], 2)} | '
                     f'{f3(a["roll_amplitude_deg"], 2)} | {a["pitch_min_deg"][0]:.2f} / {a["pitch_max_deg"][0]:.2f} | '
                     f'{a["roll_min_deg"][0]:.2f} / {a["roll_max_deg"][0]:.2f} |')
    keys = next(iter(comp.values())).keys() if comp else ()
    lines += ['', '| leg | speed mm/s | ' + ' | '.join(f'{COMPARED[k]}: both vs neither' for k in keys) + ' |',
              '| --- | --- | ' + ' | '.join('---' for _ in keys) + ' |']
    for (leg, v), c in sorted(comp.items()):
        cells = [f'{x:.3g} vs {y:.3g} {"smaller" if ok else "NOT smaller"}' for x, y, ok in c.values()]
        lines.append(f'| {leg} | {v * 1000:.0f} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def plot_study(agg, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    legs = sorted({k[0] for k in agg if k[0] != INTACT})
    speeds = sorted({k[1] for k in agg})
    induced = any(np.isfinite(a['abs_induced_yaw_drift_dps'][0]) for a in agg.values())
    metrics = [('abs_induced_yaw_drift_dps', '|leg-loss-induced yaw drift| deg/s') if induced else
               ('abs_yaw_drift_dps', '|yaw drift| deg/s'), ('pitch_amplitude_deg', 'pitch amplitude deg'),
               ('roll_amplitude_deg', 'roll amplitude deg')]
    fig, axes = plt.subplots(len(metrics), len(legs), figsize=(4.2 * len(legs), 7.5), squeeze=False)
    colors = ['tab:green', 'tab:blue', 'tab:orange', 'tab:red']
    w = 0.8 / len(SETTINGS)
    for j, leg in enumerate(legs):
        for i, (key, label) in enumerate(metrics):
            ax = axes[i, j]
            for si, s in enumerate(SETTINGS):
                xs, ys, lo, hi = [], [], [], []
                for vi, v in enumerate(speeds):
                    a = agg.get((leg, v, s))
                    if a is None:
                        continue
                    m, mn, mx = a[key]
                    xs.append(vi + (si - 1.5) * w)
                    ys.append(m)
                    lo.append(m - mn)
                    hi.append(mx - m)
                ax.bar(xs, ys, w, yerr=[lo, hi], color=colors[si], capsize=2,
                       label=s if (i == 0 and j == 0) else None)
            ax.set_xticks(range(len(speeds)))
            ax.set_xticklabels([f'{v * 1000:.0f} mm/s' for v in speeds])
            ax.grid(axis='y', alpha=0.3)
            if j == 0:
                ax.set_ylabel(label)
            if i == 0:
                ax.set_title(f'{leg} lost')
    fig.suptitle('Leg loss: COG shift and stiffness settings (mean, min-max over loss phases)', y=0.995, fontsize=10)
    fig.legend(loc='upper center', bbox_to_anchor=(0.5, 0.965), ncol=len(SETTINGS), fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', default='leg_loss_study')
    ap.add_argument('--legs', default='L1,L2,L3,R1,R2,R3', help='comma-separated lost legs (default all six)')
    ap.add_argument('--no-baseline', dest='baseline', action='store_false',
                    help='skip the intact runs (the induced drift is then not reported)')
    ap.add_argument('--speeds-mps', default='0.03', help='comma-separated walking speeds (default 0.03, thesis)')
    ap.add_argument('--phases-s', default='0',
                    help='comma-separated shifts of the loss/recovery times in s (default 0)')
    ap.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                    help='extra scenario override for every run (as crawler-scenario --set), repeatable')
    ap.add_argument('--settings', default=None,
                    help=f'comma-separated settings (default all: {", ".join(SETTINGS)})')
    ap.add_argument('--short', action='store_true',
                    help=f'lose the leg at {SHORT_LOSS_S:.0f} s, recover and stop at {SHORT_RECOVERY_S:.0f} s '
                         f'(interval {SHORT_LOSS_S + 5:.0f}-{SHORT_RECOVERY_S:.0f} s; the default is the thesis\' 80 s run)')
    ap.add_argument('--jobs', type=int, default=1, help='runs in parallel (processes; one per core at most)')
    args = ap.parse_args(argv)
    settings = [x.strip() for x in args.settings.split(',')] if args.settings else None
    for s in settings or ():
        if s not in SETTINGS:
            ap.error(f'--settings: unknown setting {s!r} (known: {", ".join(SETTINGS)})')
    legs = [x.strip() for x in args.legs.split(',') if x.strip()]
    for leg in legs:
        if len(leg) != 2 or leg[0] not in 'LR' or leg[1] not in '123':
            ap.error(f'--legs: unknown leg {leg!r} (L1..L3, R1..R3)')
    speeds = [float(x) for x in args.speeds_mps.split(',')]
    phases = [float(x) for x in args.phases_s.split(',')]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(*r, str(out), tuple(args.overrides), args.short) for r in study_runs(legs, speeds, phases, settings,
                                                                               args.baseline)]
    rows = []
    t0 = time.time()
    print(f'{len(jobs)} runs of {SHORT_RECOVERY_S if args.short else 80:.0f} s sim each ({args.jobs} in parallel)',
          file=sys.stderr, flush=True)

    def report(r):
        rows.append(r)
        print(f'[{len(rows)}/{len(jobs)}] {r["leg"]} {r["speed_mps"] * 1000:.0f} mm/s {r["setting"]:>14} '
              f'phase +{r["phase_s"]:.2f} s: yaw drift {r["yaw_drift_dps"]:+.3f} deg/s, pitch amp '
              f'{r["pitch_amplitude_deg"]:.2f}, roll amp {r["roll_amplitude_deg"]:.2f} deg, fell {r["fell"]} '
              f'({time.time() - t0:.0f} s)', file=sys.stderr, flush=True)
    if args.jobs > 1:
        import multiprocessing as mp
        with mp.get_context('spawn').Pool(min(args.jobs, os.cpu_count() or 1)) as pool:
            for r in pool.imap_unordered(run_one, jobs):
                report(r)
    else:
        for j in jobs:
            report(run_one(j))
    agg = aggregate(rows)
    comp = comparisons(agg)
    (out / 'study.json').write_text(json.dumps({'runs': rows, 'thesis': THESIS}, indent=1))
    md = format_markdown(agg, comp, phases)
    (out / 'study.md').write_text(md)
    plot_study(agg, out / 'leg_loss_study.png')
    print(md)
    print(f'wrote {out / "study.md"}, {out / "leg_loss_study.png"} ({time.time() - t0:.0f} s)', file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
