"""crawler-gait-sim: the kinematic gait simulator on the command line (no physics, no ROS).

  crawler-gait-sim run --vx 0.01 0.04 0.08 --out out/          gait diagrams, margin plot, summary.json
  crawler-gait-sim run --vx 0.03 --lost L1 --cog-shift --out out/
  crawler-gait-sim sweep --out sweep/ [--quick]                 stability maps, envelopes, margins, summary
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np


def load_params(path=None):
    """CoordinationParams of walking.yaml (``path``, default params/walking.yaml), checked: ParameterError naming
    the key and the file."""
    from .controller import load_walking_params
    from .coordination import CoordinationParams
    return CoordinationParams.from_dict(load_walking_params(path), source=path)


def _number(lo, hi=None, lo_open=True, what='a number'):
    """argparse type: a finite float in (lo, hi] (or [lo, hi] with lo_open=False)."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        if not np.isfinite(v) or (v <= lo if lo_open else v < lo) or (hi is not None and v > hi):
            bounds = f'{"(" if lo_open else "["}{lo:g}, {"inf)" if hi is None else f"{hi:g}]"}'
            raise argparse.ArgumentTypeError(f'{text}: expected {what} in {bounds}')
        return v
    return parse


def _legs(values):
    from .controller import MIN_FUNCTIONAL_LEGS
    from .network import LEGS
    out = []
    for v in values or []:
        for item in str(v).split(','):
            item = item.strip().upper()
            if not item:
                continue
            if item not in LEGS:
                raise UsageError(f'--lost: unknown leg {item!r}, expected one of {", ".join(LEGS)}')
            if item not in out:
                out.append(item)
    if len(LEGS) - len(out) < MIN_FUNCTIONAL_LEGS:
        # the walking layer refuses such a leg set (it stands instead): there is no gait to simulate
        raise UsageError(f'--lost {",".join(out)}: leaves {len(LEGS) - len(out)} functional legs, below the '
                         f'minimum of {MIN_FUNCTIONAL_LEGS} the walking layer walks with')
    return tuple(out)


class UsageError(ValueError):
    """A combination of arguments that cannot give a meaningful result (exit 2)."""


def cmd_run(a):
    from .gait_sim import simulate
    from . import plots
    params = load_params(a.params)
    lost = _legs(a.lost)
    transient = a.transient if a.transient is not None else max(20.0, a.duration / 3.0)   # simulate()'s default
    if transient >= a.duration:
        raise UsageError(f'--duration {a.duration:g} s is not longer than the start-up transient {transient:g} s '
                         'excluded from the statistics: give a longer --duration or a shorter --transient')
    if a.lost_at >= a.duration:
        raise UsageError(f'--lost-at {a.lost_at:g} s is not inside --duration {a.duration:g} s')
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    wzs = [np.deg2rad(w) for w in a.wz_deg] if a.wz_deg is not None else [a.wz]
    if len(wzs) > 1 and len(a.vx) > 1:
        raise UsageError('give several --vx values or several --wz-deg values, not both')
    cmds = np.array([[vx, a.vy, wz] for vx in a.vx for wz in wzs], float)
    res = simulate(cmds, params=params, lost=lost, cog_shift=a.cog_shift, waves=a.waves,
                   duration_s=a.duration, dt_s=a.dt, transient_s=a.transient, margin=True, record=True,
                   lost_at_s=a.lost_at)
    tr = res.trace
    panels = []
    runs = []
    for i, c in enumerate(cmds):
        s = res.summary(i)
        runs.append(s)
        duty = '' if s['mean_duty_factor'] is None else f', duty {s["mean_duty_factor"]:.2f}'
        title = (f'vx {c[0] * 1e3:.0f} mm/s, vy {c[1] * 1e3:.0f} mm/s, wz {np.rad2deg(c[2]):.1f} deg/s'
                 + (f', lost {",".join(lost)}' if lost else '') + (', COG shift' if a.cog_shift else '')
                 + (', rearward waves' if res.waves == 'rearward' else '') + f': {s["gait_type"]}{duty}')
        panels.append((title, tr['t'], tr['phase'][:, i], tr['stop'][:, i]))
    plots.gait_figure(out / 'gait.png', panels, t_window=a.window)
    i0 = 0
    plots.margin_figure(out / 'margin.png', tr['t'], tr['phase'][:, i0], tr['margin'][:, i0], tr['edge'][:, i0],
                        title=panels[i0][0], t_window=a.window)
    if len(runs) == 1:
        summary = runs[0]
    else:
        summary = {'stable': all(r['stable'] for r in runs), 'runs': runs}
    summary['wall_time_s'] = round(res.wall_s, 2)
    with open(out / 'summary.json', 'w') as f:
        json.dump(summary, f, indent=1)
    for r in runs:
        c = r['command']
        print(f"vx {c['vx_m_s'] * 1e3:6.1f} mm/s vy {c['vy_m_s'] * 1e3:6.1f} mm/s wz {c['wz_deg_s']:6.1f} deg/s: "
              f"{'stable' if r['stable'] else 'UNSTABLE'}, {r['gait_type']}, "
              f"duty {r['mean_duty_factor'] if r['mean_duty_factor'] is None else round(r['mean_duty_factor'], 3)}, "
              f"central stops {r['central_stops']}, overlaps {r['neighbour_overlap_steps']}, "
              f"min margin {r['min_stability_margin_m']} m")
    print(f'wrote {out}/gait.png, margin.png, summary.json')
    return 0


def _sweep_legs(text):
    """--legs of the sweep: comma-separated among none, L1, L2, L3 (the right side is the mirror image)."""
    legs = [x.strip() for x in str(text).split(',') if x.strip()]
    bad = [x for x in legs if x not in ('none', 'L1', 'L2', 'L3')]
    if not legs or bad:
        raise argparse.ArgumentTypeError(f'{text!r}: expected a comma-separated list of none, L1, L2, L3')
    return legs


def cmd_sweep(a):
    from .sweep import run_sweep
    from crawler_description.paths import params_dir
    params = load_params(a.params)
    env_dir = a.envelope_dir
    if env_dir is None and not a.quick:
        env_dir = str(params_dir() / 'envelopes')
    if env_dir in ('', 'none'):
        env_dir = None
    s = run_sweep(a.out, quick=a.quick, duration_s=a.duration, dt_s=a.dt, processes=a.processes,
                  envelope_dir=env_dir, docs_img=a.docs_img, params=params,
                  legs=a.legs)
    c = s['configurations']
    for name, v in c.items():
        print(f"{name:8s} max vx {v['max_vx_forward_m_s'] * 1e3:5.1f} mm/s "
              f"(x{v['max_vx_forward_ratio_to_intact']}), vy {v['max_vy_left_m_s'] * 1e3:5.1f}/"
              f"{v['max_vy_right_m_s'] * 1e3:5.1f} mm/s, wz {v['max_wz_left_deg_s']:5.1f}/"
              f"{v['max_wz_right_deg_s']:5.1f} deg/s")
    print(f"forward vs rearward wave margin gain: {s['forward_vs_rearward_margin_gain']}")
    print(f"wall time {s['wall_time_s']['total']} s; wrote {a.out}/summary.json"
          + (f', envelopes in {env_dir}' if env_dir else ''))
    return 0


def build_parser():
    ap = argparse.ArgumentParser(prog='crawler-gait-sim', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest='command', required=True)
    r = sub.add_parser('run', help='simulate one or more commands, write gait.png, margin.png, summary.json')
    r.add_argument('--vx', type=_number(-1.0, 1.0, False, 'a speed in m/s'), nargs='+', required=True, help='forward speed(s) in m/s')
    r.add_argument('--vy', type=_number(-1.0, 1.0, False, 'a speed in m/s'), default=0.0, help='lateral speed in m/s')
    r.add_argument('--wz', type=_number(-10.0, 10.0, False, 'a yaw rate in rad/s'), default=0.0, help='yaw rate in rad/s')
    r.add_argument('--wz-deg', type=_number(-500.0, 500.0, False, 'a yaw rate in deg/s'), nargs='+', default=None,
                   help='yaw rate(s) in deg/s (instead of --wz); several values give one panel each')
    r.add_argument('--lost', action='append', help='lost leg(s), e.g. --lost L1 (repeat or comma-separate)')
    r.add_argument('--lost-at', type=_number(0.0, None, False), default=0.0, help='time of the leg loss in s (0 = from the start)')
    r.add_argument('--cog-shift', action='store_true', help='apply the leg-loss COG shift (sec. 5.3)')
    r.add_argument('--waves', choices=('forward', 'rearward'), default=None,
                   help='forward: Table 4.1; rearward: the k2 changes of Fig. 4.8')
    r.add_argument('--duration', type=_number(0.0, 1e5), default=60.0, help='simulated time in s')
    r.add_argument('--dt', type=_number(0.0, 0.1), default=0.01, help='time step in s (0.001 = the 1 kHz control rate)')
    r.add_argument('--transient', type=_number(0.0, None, False), default=None, help='start-up transient excluded from the '
                   'statistics in s (default: a third of the duration, at least 20 s)')
    r.add_argument('--window', type=_number(0.0), default=20.0, help='time window shown in the plots in s')
    r.add_argument('--params', default=None, help='walking.yaml (default: params/walking.yaml)')
    r.add_argument('--out', required=True, help='output directory')
    r.set_defaults(func=cmd_run)
    s = sub.add_parser('sweep', help='stability maps (Fig. 4.6/5.4/5.5), margins (Fig. 4.9/5.8), envelopes')
    s.add_argument('--out', required=True, help='output directory')
    s.add_argument('--quick', action='store_true', help='coarse grid (10 mm/s, 5 deg/s), 60 s, dt 20 ms; '
                   'envelopes only into OUT/envelopes unless --envelope-dir is given')
    s.add_argument('--duration', type=_number(0.0, 1e5), default=None, help='simulated time per command in s (180)')
    s.add_argument('--dt', type=_number(0.0, 0.1), default=None, help='time step in s (0.01)')
    s.add_argument('--processes', type=_count, default=2, help='worker processes (default 2)')
    s.add_argument('--legs', default=None, type=_sweep_legs,
                   help="only these configurations, comma-separated among none,L1,L2,L3 (e.g. L2: the L2 and "
                        "R2 envelopes); default all")
    s.add_argument('--envelope-dir', default=None, help="where to write the envelope YAMLs (default "
                   "params/envelopes; 'none' = only OUT/envelopes)")
    s.add_argument('--docs-img', default=None, help='also copy the maps and margin plots here (docs/img)')
    s.add_argument('--params', default=None, help='walking.yaml (default: params/walking.yaml)')
    s.set_defaults(func=cmd_sweep)
    return ap


def _count(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if not 1 <= v <= 64:
        raise argparse.ArgumentTypeError(f'{text}: expected 1..64')
    return v


def main(argv=None):
    a = build_parser().parse_args(argv)
    try:
        return a.func(a)
    except (ValueError, OSError) as e:      # bad parameters (ParameterError), refused arguments, unwritable --out
        print(f'crawler-gait-sim: {e}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
