"""``crawler-scenario NAME --out DIR [--set key=value ...]``: run a physics scenario ROS-free (see batch.py).

``--all`` runs every scenario of params/scenarios and its variants (the ``variants`` of each file: reflexes off,
safety value 0/1, COG shift off, stiffness x1) and prints the table measured vs expected vs thesis, also written
to DIR/table.md and DIR/table.json. Exit code 1 when an expected outcome is not met.
"""
import argparse
import json
import sys
from pathlib import Path

from crawler_msgs_py.params import ParameterError
from crawler_odometry.metrics import json_safe

from .batch import run_scenario
from .scenario_file import apply_overrides, list_scenarios, load_scenario, parse_overrides


def check_expect(summary: dict, expect: dict):
    """[(key, expected, measured, ok)] for the scenario's ``expect`` block."""
    rows = []
    for key, exp in (expect or {}).items():
        val = summary.get(key)
        if isinstance(exp, (list, tuple)) and len(exp) == 2 and val is not None:
            ok = float(exp[0]) <= float(val) <= float(exp[1])
        else:
            ok = val == exp
        rows.append((key, exp, val, bool(ok)))
    return rows


def runs_of(name: str, with_variants=True):
    """[(label, scenario dict, overrides list, expect)] for a scenario and its variants."""
    sc = load_scenario(name)
    out = [(name, sc, [], dict(sc.get('expect') or {}))]
    if with_variants:
        for vname, v in (sc.get('variants') or {}).items():
            exp = dict(sc.get('expect') or {})
            exp.update(v.get('expect') or {})
            # ranges of the base run (e.g. distance) do not apply to a variant unless it restates them
            exp = {k: e for k, e in exp.items()
                   if k in (v.get('expect') or {}) or k in ('fell', 'distance_during_loss_m')}
            out.append((f'{name}[{vname}]', sc, list(v.get('set') or []), exp))
    return out


def _fmt(v):
    if isinstance(v, float):
        return f'{v:.3g}'
    if isinstance(v, dict):
        return ' '.join(f'{k[:2]}{_fmt(x)}' for k, x in v.items())
    return str(v)


def table_row(label, s, checks, thesis):
    ll = s.get('leg_loss') or {}
    dur = ll.get('during') or {}
    return {
        'run': label, 'distance_m': s.get('distance_m'), 'lateral_m': s.get('lateral_m'),
        'yaw_change_deg': s.get('yaw_change_deg'), 'max_abs_roll_deg': s.get('max_abs_roll_deg'),
        'max_abs_pitch_deg': s.get('max_abs_pitch_deg'), 'fell': s.get('fell'), 'crossed': s.get('crossed'),
        'central_stops': s.get('central_stops'), 'overlaps': s.get('neighbour_overlap_steps'),
        'reflexes': s.get('reflex_activations'), 'stance_cv': s.get('stance_duration_cv'),
        'needs_higher_level': s.get('needs_higher_level'),
        'loss_pitch_amp_deg': dur.get('pitch_amplitude_deg'), 'loss_roll_amp_deg': dur.get('roll_amplitude_deg'),
        'loss_yaw_drift_dps': dur.get('yaw_drift_dps'),
        'checks': ', '.join(f'{k}={_fmt(m)} {"ok" if ok else "FAIL (want " + _fmt(e) + ")"}'
                            for k, e, m, ok in checks),
        'ok': all(c[3] for c in checks), 'thesis': thesis,
    }


def leg_loss_comparisons(rows):
    """Sec. 5.3 claim per lost leg: COG shift + doubled stiffness (the base run) give smaller pitch/roll
    oscillation amplitudes and yaw drift than neither measure (variant ``neither``)."""
    by = {r['run']: r for r in rows}
    out = []
    for name, base in by.items():
        other = by.get(f'{name}[neither]')
        if other is None or base.get('loss_pitch_amp_deg') is None or other.get('loss_pitch_amp_deg') is None:
            continue
        checks = []
        for key in ('loss_pitch_amp_deg', 'loss_roll_amp_deg', 'loss_yaw_drift_dps'):
            a, b = abs(base[key]), abs(other[key])
            checks.append((key, f'< {b:.3g}', a, a < b))
        out.append({'run': f'{name}: cog+stiffness vs neither', 'checks': ', '.join(
            f'{k} {m:.3g} {"ok" if ok else "FAIL"} ({e})' for k, e, m, ok in checks),
            'ok': all(c[3] for c in checks), 'thesis': 'COG shift + stiffness x2 reduce rocking and yaw drift'})
    return out


def format_table(rows) -> str:
    cols = ('run', 'distance_m', 'yaw_change_deg', 'max_abs_roll_deg', 'max_abs_pitch_deg', 'fell', 'crossed',
            'central_stops', 'overlaps', 'reflexes', 'stance_cv', 'loss_pitch_amp_deg', 'loss_roll_amp_deg',
            'loss_yaw_drift_dps', 'checks', 'thesis')
    lines = ['| ' + ' | '.join(cols) + ' |', '|' + '---|' * len(cols)]
    for r in rows:
        lines.append('| ' + ' | '.join(_fmt(r.get(c)) if r.get(c) is not None else '-' for c in cols) + ' |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='crawler-scenario', description=__doc__.split('\n')[0])
    ap.add_argument('name', nargs='?', help=f'scenario name (params/scenarios): {", ".join(list_scenarios())}')
    ap.add_argument('--out', default='scenario_output', help='output directory')
    ap.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                    help='override: reflexes=off, safety_value=0|1, cog_shift=off, stiffness_factor=1, '
                         'duration_s=10, walking.reflexes.stretch_speed_mps=0.05, ...')
    ap.add_argument('--all', action='store_true', help='run every scenario and its variants, print the table')
    ap.add_argument('--no-variants', action='store_true', help='with --all: base scenarios only')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    args = ap.parse_args(argv)
    if not args.all and not args.name:
        ap.error('give a scenario NAME or --all')
    try:
        extra = parse_overrides(args.overrides)
        names = list_scenarios() if args.all else [args.name]
        # every scenario and its overrides checked before the first run starts
        plan = [(label, sc, sets, expect) for name in names
                for label, sc, sets, expect in runs_of(name, with_variants=args.all and not args.no_variants)]
        for label, sc, sets, _ in plan:
            apply_overrides(apply_overrides(sc, sets, f'{label} variant'), extra)
    except (ParameterError, FileNotFoundError) as e:
        print(f'crawler-scenario: {e}', file=sys.stderr)
        return 2
    out_root = Path(args.out)
    rows = []
    try:
        for label, sc, sets, expect in plan:
            ov = parse_overrides(sets)
            ov.update(extra)
            run_dir = out_root / label.replace('[', '__').replace(']', '') if args.all else out_root
            summary = run_scenario(sc, run_dir, overrides=ov, progress=not args.quiet)
            checks = check_expect(summary, expect) if (args.all or not args.overrides) else []
            rows.append(table_row(label, summary, checks, sc.get('thesis', '')))
            if not args.all:
                print(json.dumps({k: summary[k] for k in (
                    'distance_m', 'final_pose', 'max_abs_roll_deg', 'max_abs_pitch_deg', 'fell', 'central_stops',
                    'neighbour_overlap_steps', 'reflex_activations', 'mean_speed_mps')}, indent=2))
    except (ParameterError, OSError) as e:
        print(f'crawler-scenario: {e}', file=sys.stderr)
        return 2
    rows += leg_loss_comparisons(rows)
    table = format_table(rows)
    if args.all:
        out_root.mkdir(parents=True, exist_ok=True)
        (out_root / 'table.md').write_text(table + '\n')
        (out_root / 'table.json').write_text(json.dumps(json_safe(rows), indent=2))
    print(table)
    return 0 if all(r['ok'] for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
