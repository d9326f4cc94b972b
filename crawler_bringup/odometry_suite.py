"""Odometry course suite: courses generated from a seed, a tuning half and a held-out half, one table.

Each course *family* (``FAMILIES``, data) fixes what a course tests (terrain kind, gait command kind, stiffness,
safety value, fault) and gives ranges for the rest (speed, slope angle, step height, gravel seed and amplitude,
lost leg, ...). ``courses(seed)`` draws two instances of every family with ``numpy.random.default_rng``: the
first belongs to the **tuning** half, the second to the **held-out** half. Odometry parameters may only be tuned on
the tuning half; the report always shows both halves side by side.

Every course runs through the project's closed loop (``crawler_bringup.batch.run_scenario``: emulator + walking
layer, 1 ms lockstep; odometry not in the loop) and stores its ``log.npz``; the leg odometry then runs offline over
the log exactly as in the node (``crawler_odometry.evaluation.run_estimator``: joint states plus the walking
layer's gait state, never the course name or ground truth) and ``crawler_odometry.metrics`` measures it.

    python -m crawler_bringup.odometry_suite --jobs 2 --out odometry_suite_output --docs docs
    (make odometry-suite; --reuse re-evaluates existing logs, --only NAME[,NAME] runs a subset)
"""
import argparse
import json
import math
import os
import sys
import time
import zlib
from pathlib import Path

import numpy as np

SUITE_SEED = 20261217
HALVES = ('tuning', 'held-out')

# name: {'kind': ..., fixed settings, ranges (lo, hi) drawn uniformly, choices [..] drawn from}
# Durations: long enough for about 0.5 m of path or more where the family has a relative-error target (flat_slow,
# omni, curve and limp_leg walk 10-25 mm/s of net motion), so the 0.5 m relative error is measured.
FAMILIES = {
    'flat_slow': {'kind': 'forward', 'terrain': {'type': 'flat'}, 'speed_mps': (0.010, 0.025), 'duration_s': 40.0},
    'flat_fast': {'kind': 'forward', 'terrain': {'type': 'flat'}, 'speed_mps': (0.060, 0.080), 'duration_s': 16.0},
    'flat_stiff': {'kind': 'forward', 'terrain': {'type': 'flat'}, 'speed_mps': (0.030, 0.060),
                   'joint_stiffness_factor': 2.0, 'duration_s': 16.0},
    'sideways': {'kind': 'sideways', 'terrain': {'type': 'flat'}, 'speed_mps': (0.020, 0.040), 'sign': [-1, 1],
                 'duration_s': 16.0},
    'omni': {'kind': 'omni', 'terrain': {'type': 'flat'}, 'speed_mps': (0.020, 0.040), 'lateral_mps': (0.010, 0.025),
             'yaw_rate_dps': (3.0, 6.0), 'sign': [-1, 1], 'duration_s': 40.0},
    'turn_spot': {'kind': 'turn', 'terrain': {'type': 'flat'}, 'yaw_rate_dps': (8.0, 14.0), 'sign': [-1, 1],
                  'duration_s': 10.0},
    'curve': {'kind': 'curve', 'terrain': {'type': 'flat'}, 'speed_mps': (0.030, 0.050), 'yaw_rate_dps': (4.0, 8.0),
              'sign': [-1, 1], 'duration_s': 50.0},
    'gravel': {'kind': 'forward', 'terrain': {'type': 'gravel'}, 'speed_mps': (0.030, 0.050),
               'amplitude_m': (0.005, 0.020), 'cell_size_m': (0.02, 0.04), 'gravel_seed': (1, 10 ** 6),
               'duration_s': 16.0},
    'slope_up': {'kind': 'forward', 'terrain': {'type': 'slope', 'distance_m': 0.15}, 'speed_mps': (0.030, 0.040),
                 'angle_deg': (5.0, 20.0), 'duration_s': 20.0},
    'slope_down': {'kind': 'forward', 'terrain': {'type': 'slope', 'distance_m': 0.15},
                   'speed_mps': (0.030, 0.040), 'angle_deg': (-20.0, -5.0), 'duration_s': 20.0},
    'step_up': {'kind': 'forward', 'terrain': {'type': 'step', 'distance_m': 0.25}, 'speed_mps': (0.030, 0.040),
                'height_m': (0.03, 0.06), 'face_angle_deg': [90.0, 45.0, 60.0], 'safety_value': 1,
                'duration_s': 20.0},
    'step_down': {'kind': 'forward', 'terrain': {'type': 'step', 'distance_m': 0.25}, 'speed_mps': (0.030, 0.040),
                  'height_m': (-0.06, -0.03), 'face_angle_deg': [90.0, 30.0, 45.0], 'safety_value': 0,
                  'duration_s': 20.0},
    'leg_loss': {'kind': 'forward', 'terrain': {'type': 'flat'}, 'speed_mps': (0.020, 0.035),
                 'lost_leg': ['L1', 'L2', 'L3', 'R1', 'R2', 'R3'], 'loss_s': 6.0, 'recovery_s': 22.0,
                 'duration_s': 32.0},
    'limp_leg': {'kind': 'forward', 'terrain': {'type': 'flat'}, 'speed_mps': (0.020, 0.035),
                 'limp_leg': ['L1', 'L2', 'L3', 'R1', 'R2', 'R3'], 'fault_s': 5.0, 'duration_s': 32.0},
    # duration: the scenario fig6_12_course's timeline stretched to the drawn speed (_fig_6_12_course)
    'fig_6_12': {'kind': 'fig_6_12', 'speed_mps': (0.030, 0.040), 'duration_s': None},
}


RUN_ORDER = ('leg_loss', 'fig_6_12', 'slope_up', 'flat_fast', 'step_down', 'gravel', 'turn_spot', 'limp_leg',
             'curve', 'flat_slow', 'step_up', 'sideways', 'slope_down', 'omni', 'flat_stiff')


def _draw(rng, spec):
    if isinstance(spec, tuple):
        lo, hi = spec
        if isinstance(lo, int) and isinstance(hi, int):
            return int(rng.integers(lo, hi))
        return float(rng.uniform(lo, hi))
    if isinstance(spec, list):
        return spec[int(rng.integers(len(spec)))]
    return spec


def _fig_6_12_course(v):
    """The uphill course of Fig. 6.12 (sec. 6.3.5): the terrain and timeline of the scenario ``fig6_12_course``
    (15 deg slope up, sideways and a 90 deg left turn on the plateau, the 5 cm edge down, the second 15 deg slope),
    walked at the drawn forward speed ``v``: the translation phases scaled to ``v`` (sideways in the scenario's
    proportion) and stretched so the robot covers the same ground, the turn on the spot unchanged.
    -> (terrain, commands, duration_s)."""
    from crawler_bringup.closed_loop import timeline
    from crawler_bringup.scenario_file import load_scenario
    sc = load_scenario('fig6_12_course')
    cmds = timeline(sc['commands'])
    v_file = max(math.hypot(c.get('vx_mps', 0.0), c.get('vy_mps', 0.0)) for c in cmds)
    stretch = v_file / v
    out, t_s = [], 0.0
    for c, c_next in zip(cmds, cmds[1:] + [None]):
        t_end = float(c_next['t_s']) if c_next else float(sc['duration_s'])
        translating = bool(c.get('vx_mps') or c.get('vy_mps'))
        new = {'t_s': round(t_s, 2)}
        for k in ('vx_mps', 'vy_mps', 'wz_dps'):
            if c.get(k):
                new[k] = c[k] / stretch if k.endswith('mps') else c[k]
        out.append(new)
        t_s += (t_end - float(c['t_s'])) * (stretch if translating else 1.0)
    return dict(sc['terrain']), out, round(t_s, 1)


def make_course(family: str, seed: int) -> dict:
    """One course of ``family`` drawn with ``seed`` -> a scenario dict for run_scenario (plus 'course' facts)."""
    f = FAMILIES[family]
    rng = np.random.default_rng([SUITE_SEED, seed, zlib.crc32(family.encode())])
    d = {k: _draw(rng, v) for k, v in f.items() if k not in ('kind', 'terrain')}
    terrain = dict(f.get('terrain') or {})
    for k in ('angle_deg', 'height_m', 'face_angle_deg', 'amplitude_m', 'cell_size_m'):
        if k in d:
            terrain[k] = round(d[k], 4)
    if 'gravel_seed' in d:
        terrain['seed'] = d['gravel_seed']
    if terrain.get('type') == 'step' and terrain.get('face_angle_deg', 90.0) < 90.0:
        # the upper edge stays where distance_m says for a vertical face: the slanted face ends at distance_m
        run = abs(terrain['height_m']) / math.tan(math.radians(terrain['face_angle_deg']))
        terrain['distance_m'] = round(float(f['terrain']['distance_m']) + run, 4)
    v = d.get('speed_mps', 0.0)
    s = d.get('sign', 1)
    kind = f['kind']
    start = 1.0          # the gait starts from the standing posture
    if kind == 'forward':
        cmds = [{'t_s': 0.0}, {'t_s': start, 'vx_mps': v}]
    elif kind == 'sideways':
        cmds = [{'t_s': 0.0}, {'t_s': start, 'vy_mps': s * v}]
    elif kind == 'omni':
        cmds = [{'t_s': 0.0}, {'t_s': start, 'vx_mps': v, 'vy_mps': s * d['lateral_mps'],
                                'wz_dps': -s * d['yaw_rate_dps']}]
    elif kind == 'turn':
        cmds = [{'t_s': 0.0}, {'t_s': start, 'wz_dps': s * d['yaw_rate_dps']}]
    elif kind == 'curve':
        cmds = [{'t_s': 0.0}, {'t_s': start, 'vx_mps': v, 'wz_dps': s * d['yaw_rate_dps']}]
    elif kind == 'fig_6_12':
        terrain, cmds, d['duration_s'] = _fig_6_12_course(v)
    else:
        raise ValueError(f'course family {family!r}: unknown kind {kind!r}')
    for c in cmds:
        for k in ('vx_mps', 'vy_mps', 'wz_dps'):
            if k in c:
                c[k] = round(c[k], 4 if k.endswith('mps') else 2)
    sc = {'name': f'{family}_{seed}', 'duration_s': float(d['duration_s']), 'terrain': terrain, 'commands': cmds,
          'safety_value': int(d.get('safety_value', 1)), 'reflexes': True}
    if 'joint_stiffness_factor' in d:
        sc['joint_stiffness_factor'] = float(d['joint_stiffness_factor'])
    if 'lost_leg' in d:
        sc['leg_loss'] = [{'t_s': d['loss_s'], 'lost': [d['lost_leg']]}, {'t_s': d['recovery_s'], 'lost': []}]
        sc['walking'] = {'leg_loss': {'disable_reflexes': True}}
    if 'limp_leg' in d:
        sc['faults'] = [{'t_s': d['fault_s'], 'kind': 'limp', 'leg': d['limp_leg']}]
    sc['course'] = {'family': family, 'seed': int(seed), 'drawn': {k: v for k, v in d.items() if k != 'duration_s'}}
    return sc


DEMO_SEGMENT_S = 5.0      # the demo report's fixed-length segments (issue target: every one <= 5 % of path)


def demo_course(name='demo_course') -> dict:
    """The demo's course (``make demo``: the timeline params/commands/<name>.yaml on the demo's default terrain) as
    a scenario for the batch runner, which behaves like the node graph (tests/test_batch_parallel.py): its log is
    evaluated with the suite's measures per named segment and per ``DEMO_SEGMENT_S``. -> scenario dict with
    'course' facts ('segments': [(name, t0, t1)])."""
    from crawler_bringup.command_script import CommandTimeline
    from crawler_bringup.demo import DEFAULT_TERRAIN, parse_terrain
    tl = CommandTimeline.load(name)
    cmds, loss, safety = [], [], 1
    for e in tl.events:
        if e.kind == 'cmd_vel':
            vx, vy, wz = e.value
            cmds.append({'t_s': e.t_s, 'vx_mps': float(vx), 'vy_mps': float(vy), 'wz_dps': math.degrees(wz)})
        elif e.kind == 'leg_loss' and (e.value or loss):      # the timeline's initial 'none lost' is no event
            loss.append({'t_s': e.t_s, 'lost': list(e.value)})
        elif e.kind == 'safety_value' and e.t_s == 0.0:
            safety = int(bool(e.value))
    sc = {'name': 'demo', 'duration_s': float(tl.end_s), 'terrain': parse_terrain(DEFAULT_TERRAIN),
          'commands': cmds, 'safety_value': safety, 'reflexes': True}
    if loss:
        sc['leg_loss'] = loss
    sc['course'] = {'family': 'demo', 'seed': 0, 'half': 'demo', 'drawn': {},
                    'segments': [list(x) for x in tl.segments]}
    return sc


def courses(seed: int = 0) -> list:
    """All courses: for every family the tuning instance (seed 2 seed) and the held-out one (2 seed + 1)."""
    out = []
    for fam in FAMILIES:
        for h, half in enumerate(HALVES):
            sc = make_course(fam, 2 * seed + h)
            sc['course']['half'] = half
            out.append(sc)
    return out


def describe(sc) -> str:
    """Short text of what a course is (terrain, command, settings)."""
    t = sc['terrain']
    parts = [t['type']]
    if t['type'] == 'slope':
        parts[0] = f'slope {t["angle_deg"]:+.1f} deg'
    elif t['type'] == 'step':
        parts[0] = f'step {100 * t["height_m"]:+.1f} cm, face {t.get("face_angle_deg", 90):g} deg'
    elif t['type'] == 'fig6_12_course':
        parts[0] = f'Fig. 6.12 course ({t["angle_deg"]:g} deg slopes, {100 * t["height_m"]:+.0f} cm edge)'
    elif t['type'] == 'gravel':
        parts[0] = f'gravel +-{1000 * t["amplitude_m"]:.0f} mm / {100 * t["cell_size_m"]:.1f} cm, seed {t["seed"]}'
    c = [x for x in sc['commands'] if len(x) > 1]
    cmd = '; '.join(', '.join(f'{k.split("_")[0]} {v:g}{" mm/s" if k.endswith("mps") else " deg/s"}'
                              .replace(f'{v:g} mm/s', f'{1000 * v:.0f} mm/s')
                              for k, v in x.items() if k != 't_s') for x in c)
    parts.append(cmd)
    if sc.get('joint_stiffness_factor', 1.0) != 1.0:
        parts.append(f'stiffness x{sc["joint_stiffness_factor"]:g}')
    parts.append(f'safety {sc.get("safety_value", 1)}')
    if sc.get('leg_loss'):
        ll = sc['leg_loss']
        parts.append(f'{ll[0]["lost"][0]} lost {ll[0]["t_s"]:g}-{ll[1]["t_s"]:g} s')
    for fl in sc.get('faults') or ():
        parts.append(f'{fl["leg"]} {fl["kind"]} at {fl["t_s"]:g} s')
    return ', '.join(parts)


# --------------------------------------------------------------------------- running
def _nice(level=10):
    """Workers run at niceness ``level`` (not on top of a nice the caller already has)."""
    try:
        os.nice(max(0, level - os.nice(0)))
    except OSError:
        pass


def simulate_course(sc, out: Path, reuse=False) -> Path:
    """Closed-loop run of one course (no odometry in the loop) -> its folder with log.npz and summary.json."""
    from crawler_bringup.batch import run_scenario
    d = out / sc['name']
    if reuse and (d / 'log.npz').is_file():
        return d
    run = {k: v for k, v in sc.items() if k != 'course'}
    summary = run_scenario(run, d, progress=False, plots=False, odometry=False)
    (d / 'course.json').write_text(json.dumps(sc, indent=1))
    (d / 'walking_summary.json').write_text(json.dumps({k: summary.get(k) for k in (
        'fell', 'distance_m', 'detected_lost', 'reflex_activations', 'central_stops')}, indent=1, default=str))
    return d


def cached_foot_slip(log, d: Path) -> dict:
    """The ground-truth foot slip of a course (``metrics.foot_slip``), cached in ``foot_slip.npz`` beside its log:
    it depends on the log only, so re-running the estimator with other parameters does not recompute it."""
    from crawler_odometry.metrics import foot_slip
    f = d / 'foot_slip.npz'
    log_mtime = (d / 'log.npz').stat().st_mtime if (d / 'log.npz').is_file() else 0.0
    if f.is_file() and f.stat().st_mtime >= log_mtime:
        return dict(np.load(f))
    sl = foot_slip(log)
    np.savez_compressed(f, **sl)
    return sl


def evaluate_course(sc, d: Path, params=None) -> dict:
    from crawler_odometry.metrics import evaluate_course_log
    log = dict(np.load(d / 'log.npz'))
    slip = cached_foot_slip(log, d) if 'contact_gt' in log else False
    res = evaluate_course_log(log, params=params, slip=slip)
    res['course'] = sc['name']
    res['family'] = sc['course']['family']
    res['half'] = sc['course']['half']
    res['description'] = describe(sc)
    ws = d / 'walking_summary.json'
    if ws.is_file():
        res['walking'] = json.loads(ws.read_text())
    return res


def _job(args):
    sc, out, reuse, params, simulate, evaluate = args
    _nice()
    t0 = time.time()
    try:
        if not simulate and not (Path(out) / sc['name'] / 'log.npz').is_file():
            return {'course': sc['name'], 'family': sc['course']['family'], 'half': sc['course']['half'],
                    'description': describe(sc), 'error': 'not run'}
        d = simulate_course(sc, Path(out), reuse=reuse or not simulate)
        if not evaluate:
            return {'course': sc['name'], 'family': sc['course']['family'], 'half': sc['course']['half'],
                    'description': describe(sc), 'simulated_only': True, 'wall_s': time.time() - t0}
        res = evaluate_course(sc, d, params)
        res['wall_s'] = time.time() - t0
        return res
    except Exception as e:    # one broken course must not lose the others
        return {'course': sc['name'], 'family': sc['course']['family'], 'half': sc['course']['half'],
                'description': describe(sc), 'error': f'{type(e).__name__}: {e}'}


def run_suite(out, jobs=2, reuse=False, only=None, params=None, seed=0, simulate=True, progress=True,
              evaluate=True) -> list:
    from multiprocessing import get_context
    selected = [c for c in courses(seed) if not only or c['name'] in only or c['course']['family'] in only]
    # the families with targets first (a run cut short still covers them), longest first within a rank
    rank = {f: i for i, f in enumerate(RUN_ORDER)}
    selected.sort(key=lambda c: (rank.get(c['course']['family'], len(rank)), -c['duration_s']))
    args = [(c, str(out), reuse, params, simulate, evaluate) for c in selected]
    results = []
    if jobs <= 1:
        for a in args:
            results.append(_job(a))
            if progress:
                _progress(results[-1], len(results), len(args))
    else:
        with get_context('fork').Pool(jobs) as pool:
            for r in pool.imap_unordered(_job, args):
                results.append(r)
                if progress:
                    _progress(r, len(results), len(args))
    order = {c['name']: i for i, c in enumerate(courses(seed))}
    results.sort(key=lambda r: order.get(r['course'], 0))
    return results


def _progress(r, k, n):
    if 'error' in r:
        msg = r['error']
    elif r.get('simulated_only'):
        msg = f'simulated ({r["wall_s"]:.0f} s wall)'
    else:
        f = r['fused']
        msg = (f'endpoint {f["endpoint_pct"]:.2f} %, rpe0.5 median {f["rpe_median_pct"]:.2f} %, '
               f'yaw/90 {f["yaw_per_90_deg"]:.2f}')
    print(f'[odometry-suite] {k}/{n} {r["course"]}: {msg}', file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- report
FLAT_FAMILIES = ('flat_slow', 'flat_fast', 'flat_stiff', 'sideways', 'omni', 'curve', 'leg_loss', 'limp_leg')
ROUGH_FAMILIES = ('gravel', 'slope_up', 'slope_down', 'step_up', 'step_up_vertical', 'step_down', 'step_down_safe',
                  'fig_6_12')
TARGETS = {'flat_endpoint_pct': 3.0, 'flat_rpe_median_pct': 3.0, 'rough_endpoint_pct': 6.0, 'yaw_per_90_deg': 4.0,
           'tilt_rms_deg': 2.0}


def target_class(r) -> str:
    """'flat' | 'rough' | 'steep' (slopes above 15 deg: reported beside the slip) | 'turn' (no path target)."""
    fam = r['family']
    if fam in FLAT_FAMILIES:
        return 'flat'
    if fam == 'slope_steep':
        return 'steep'
    if fam in ROUGH_FAMILIES:
        return 'rough'
    return 'turn'


def check_targets(r) -> dict:
    """{target name: (value, bound, met)} for one course result."""
    f, s1 = r['fused'], r['stage1']
    cls = target_class(r)
    out = {}
    if cls == 'flat':
        out['endpoint'] = (f['endpoint_pct'], TARGETS['flat_endpoint_pct'])
        out['rpe_median'] = (f['rpe_median_pct'], TARGETS['flat_rpe_median_pct'])
    elif cls == 'rough':
        out['endpoint'] = (f['endpoint_pct'], TARGETS['rough_endpoint_pct'])
    if f['yaw_per_90_deg'] == f['yaw_per_90_deg']:        # not NaN: enough turning
        out['yaw_per_90'] = (f['yaw_per_90_deg'], TARGETS['yaw_per_90_deg'])
    out['tilt_rms'] = (max(f['pitch_rms_deg'], f['roll_rms_deg']), TARGETS['tilt_rms_deg'])
    if f['endpoint_pct'] == f['endpoint_pct'] and s1['endpoint_pct'] == s1['endpoint_pct']:
        out['fused_vs_stage1'] = (f['endpoint_pct'], s1['endpoint_pct'])
    return {k: (v, b, bool(v == v and v <= b)) for k, (v, b) in out.items()}


def _fmt(x, nd=1):
    return '-' if x is None or x != x else f'{x:.{nd}f}'


def _cell(r):
    if 'error' in r:
        return 'error'
    f = r['fused']
    return (f'{_fmt(f["endpoint_pct"])} / {_fmt(f["rpe_median_pct"])} / {_fmt(f["yaw_error_deg"], 1)}'
            f' / {_fmt(max(f["pitch_rms_deg"], f["roll_rms_deg"]), 2)}')


def summary_lines(results) -> list:
    lines = ['| target (issue 11) | tuning: met / courses | held-out: met / courses | held-out misses |',
             '| --- | --- | --- | --- |']
    names = {'endpoint': 'endpoint % of path (flat, leg loss <= 3; gravel, slopes <= 15 deg, steps <= 6)',
             'rpe_median': 'median 0.5 m relative error <= 3 % (flat, leg loss)',
             'yaw_per_90': 'yaw error <= 4 deg per 90 deg turned', 'tilt_rms': 'pitch / roll rms <= 2 deg',
             'fused_vs_stage1': 'fused endpoint error <= stage 1 alone'}
    for key, text in names.items():
        cells = []
        misses = []
        for half in HALVES:
            rs = [r for r in results if r['half'] == half and 'error' not in r]
            checks = [(r, check_targets(r).get(key)) for r in rs]
            checks = [(r, c) for r, c in checks if c is not None]
            cells.append(f'{sum(1 for _, c in checks if c[2])} / {len(checks)}')
            if half == 'held-out':
                misses = [f'{r["course"]} {c[0]:.1f}' for r, c in checks if not c[2]]
        lines.append(f'| {text} | {cells[0]} | {cells[1]} | {", ".join(misses) or "-"} |')
    return lines


def side_by_side_lines(results) -> list:
    by = {(r['family'], r['half']): r for r in results}
    lines = ['Cells: fused endpoint error % of path / median 0.5 m relative error % / yaw error deg / worst of pitch'
             ' and roll rms deg.', '',
             '| family | tuning course | tuning | held-out course | held-out |', '| --- | --- | --- | --- | --- |']
    for fam in FAMILIES:
        a, b = by.get((fam, 'tuning')), by.get((fam, 'held-out'))
        if a is None and b is None:
            continue
        lines.append(f'| {fam} | {a["description"] if a else "-"} | {_cell(a) if a else "-"} | '
                     f'{b["description"] if b else "-"} | {_cell(b) if b else "-"} |')
    return lines


def detail_lines(results, half) -> list:
    lines = [f'### {half} half', '',
             '| course | path m | fused endpoint % | stage 1 endpoint % | 0.5 m RPE median / worst % | yaw err deg '
             '(turned deg) | pitch / roll rms deg | z err cm | GT slip net % (total mm) | rough set % | contact '
             'agreement |', '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in results:
        if r['half'] != half:
            continue
        if 'error' in r:
            lines.append(f'| {r["course"]} | {r["error"]} |' + ' |' * 9)
            continue
        f, s1 = r['fused'], r['stage1']
        sl = f.get('slip') or {}
        rough = (r.get('mode_fractions') or {}).get('rough', 0.0)
        lines.append(
            f'| {r["course"]} | {f["path_m"]:.2f} | {_fmt(f["endpoint_pct"], 2)} | {_fmt(s1["endpoint_pct"], 2)} | '
            f'{_fmt(f["rpe_median_pct"])} / {_fmt(f["rpe_worst_pct"])} | {f["yaw_error_deg"]:+.1f} '
            f'({f["turned_deg"]:.0f}) | {f["pitch_rms_deg"]:.2f} / {f["roll_rms_deg"]:.2f} | '
            f'{100 * f["z_error_m"]:+.1f} | {_fmt(sl.get("net_pct"))} ({1000 * sl.get("total_m", float("nan")):.0f})'
            f' | {100 * rough:.0f} | {100 * r.get("contact_agreement", float("nan")):.0f} % |')
    return lines


def plot_suite(results, img: Path, prefix='odometry_suite') -> list:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []
    for half in HALVES:
        rs = [r for r in results if r['half'] == half and 'error' not in r]
        if not rs:
            continue
        ncol = 6
        nrow = int(math.ceil(len(rs) / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.8 * nrow), squeeze=False)
        for ax in axes.flat:
            ax.axis('off')
        for ax, r in zip(axes.flat, rs):
            ax.axis('on')
            tr = r['traces']
            g, f1, fu = (np.asarray(tr[k]) for k in ('gt', 'stage1', 'fused'))
            ax.plot(g[:, 0], g[:, 1], 'k-', lw=1.2, label='ground truth')
            ax.plot(f1[:, 0], f1[:, 1], '--', color='tab:orange', lw=0.8, label='stage 1')
            ax.plot(fu[:, 0], fu[:, 1], '-', color='tab:blue', lw=0.9, label='fused')
            ax.set_title(f'{r["course"]}: {_fmt(r["fused"]["endpoint_pct"])} %', fontsize=8)
            ax.set_aspect('equal', adjustable='datalim')
            ax.tick_params(labelsize=6)
            ax.grid(True, alpha=0.3)
        axes.flat[0].legend(fontsize=6)
        fig.suptitle(f'odometry suite, {half} half: xy paths in the start frame (m)')
        fig.tight_layout()
        name = f'{prefix}_trajectories_{half.replace("-", "")}.png'
        fig.savefig(img / name, dpi=80)
        plt.close(fig)
        files.append(name)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
    for ax, half in zip(axes, HALVES):
        for r in results:
            if r['half'] != half or 'error' in r:
                continue
            tr = r['traces']
            g, fu, sp = np.asarray(tr['gt']), np.asarray(tr['fused']), np.asarray(tr['s_path'])
            err = np.linalg.norm(fu - g, axis=1)
            ax.plot(sp, 100 * err, lw=0.8, label=r['course'])
        ax.plot([0, 1.5], [0, 4.5], 'k:', lw=1, label='3 % of path')
        ax.plot([0, 1.5], [0, 9.0], 'k--', lw=0.6, label='6 % of path')
        ax.set_xlabel('ground-truth path (smoothed) in m')
        ax.set_title(f'{half} half: fused position error')
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel('error in cm')
    axes[1].legend(fontsize=5, ncol=2, loc='upper left')
    fig.tight_layout()
    name = f'{prefix}_error_over_path.png'
    fig.savefig(img / name, dpi=90)
    plt.close(fig)
    files.append(name)
    return files


def demo_lines(res) -> list:
    """The demo course per named segment and per DEMO_SEGMENT_S (fused; each in the frame of its own start), with
    what each error is made of (``metrics.error_parts``) and the ground-truth slip beside it."""
    lines = [f'Course `{res["description"]}`; target: every {DEMO_SEGMENT_S:g} s segment <= 5 % of its path.', '',
             '| segment | path m | net m | fused error mm | % of path | along / across mm | from yaw error (along '
             '/ across) mm | lost increments mm | yaw err deg | GT slip net mm | <= 5 % |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for row in res['segments']:
        m = row['fused']
        pa = m['parts']
        lost = pa.get('lost_m', (float('nan'),) * 2)
        sl = (m.get('slip') or {}).get('net_m', float('nan'))
        ok = m['endpoint_pct'] <= 5.0 if m['endpoint_pct'] == m['endpoint_pct'] else None
        lines.append(f'| {row["name"]} | {m["path_m"]:.3f} | {m["net_motion_m"]:.3f} | {1000 * m["endpoint_error_m"]:.1f}'
                     f' | {_fmt(m["endpoint_pct"])} | {1000 * pa["along_m"]:+.1f} / {1000 * pa["across_m"]:+.1f} | '
                     f'{1000 * pa["yaw_part_m"][0]:+.1f} / {1000 * pa["yaw_part_m"][1]:+.1f} | '
                     f'{1000 * lost[0]:+.1f} | {m["yaw_error_deg"]:+.1f} | {1000 * sl:.1f} | '
                     f'{"-" if ok is None else ("yes" if ok else "**no**")} |')
    return lines


def evaluate_demo(out: Path, params=None, simulate=True) -> dict:
    """Simulate (or reuse) the demo course in ``out``/demo and measure it per segment (``demo_lines``)."""
    from crawler_odometry.metrics import evaluate_course_log
    sc = demo_course()
    d = Path(out) / sc['name']
    if simulate:
        simulate_course(sc, Path(out), reuse=True)
    log = dict(np.load(d / 'log.npz'))
    named = [tuple(x) for x in sc['course']['segments']]
    res = evaluate_course_log(log, params=params, segment_s=DEMO_SEGMENT_S, slip=cached_foot_slip(log, d),
                              named_segments=named)
    res['description'] = describe(sc)
    return res


def _evo_version():
    try:
        import evo
        return evo.__version__
    except ImportError:
        return '(absent)'


def write_suite_report(results, docs: Path, out: Path, command='', wall_s=None, demo=None) -> Path:
    docs = Path(docs)
    img = docs / 'img'
    img.mkdir(parents=True, exist_ok=True)
    pics = plot_suite(results, img)
    n = {h: sum(1 for r in results if r['half'] == h) for h in HALVES}
    lines = ['# Leg odometry course suite', '',
             f'{len(results)} courses ({n["tuning"]} tuning, {n["held-out"]} held-out) drawn from suite seed '
             f'{SUITE_SEED} (`crawler_bringup/odometry_suite.py`, families as data in `FAMILIES`). Each course runs '
             'the closed loop (emulator + walking layer, `crawler_bringup.batch.run_scenario`); the leg odometry '
             'runs over its log as in the node (joint states + the replayed `gait_state`, nothing else). Measures: '
             '`crawler_odometry/metrics.py` (path on the 10 Hz low-passed ground truth; errors per segment in the '
             'frame of the segment start). Odometry parameters were tuned on the tuning half only.', '',
             f'Command: `{command}`' + (f' ({wall_s / 60:.0f} min wall on 2 cores)' if wall_s else ''), '',
             '## Targets', ''] + summary_lines(results) + ['', '## Both halves side by side', ''] \
        + side_by_side_lines(results) + ['', '## Details', '']
    for half in HALVES:
        lines += detail_lines(results, half) + ['']
    lines += ['"GT slip net %": the load-weighted mean displacement of the stance feet in the world (ground truth, '
              'feet above 5 N), summed over the course, in % of the path: motion no proprioceptive estimator can '
              'see. "rough set %": share of the time the estimator ran its rough parameter set (its own choice).', '']
    ev = [r for r in results if 'evo' in r]
    if ev:
        worst_ape = max(abs(r['evo']['ape_final_m'] - r['fused']['endpoint_error_m']) for r in ev)
        lines += ['## Cross-check with evo', '',
                  f'evo {_evo_version()} APE / RPE (translation part) of the same fused trajectories, 10 Hz '
                  f'(`crawler_odometry/evo_check.py`). Final APE vs the own endpoint error: largest difference '
                  f'{1000 * worst_ape:.4f} mm over {len(ev)} courses. RPE: evo measures its 0.5 m pieces on the raw '
                  'ground-truth path and in the full pose frame of the piece start, the project on the smoothed path '
                  'in the heading frame.', '',
                  '| course | own endpoint mm | evo final APE mm | own rms mm | evo APE rmse mm | own 0.5 m median % '
                  '| evo RPE 0.5 m median % |', '| --- | --- | --- | --- | --- | --- | --- |']
        for r in ev:
            e, f = r['evo'], r['fused']
            lines.append(f'| {r["course"]} | {1000 * f["endpoint_error_m"]:.2f} | {1000 * e["ape_final_m"]:.2f} | '
                         f'{1000 * e["own_ape_rmse_m"]:.2f} | {1000 * e["ape_rmse_m"]:.2f} | '
                         f'{_fmt(f["rpe_median_pct"], 2)} | {_fmt(e["rpe_median_pct"], 2)} |')
        lines.append('')
    if demo is not None:
        lines += ['## The demo course per segment', ''] + demo_lines(demo) + [
            '', '"along / across": the error along / across the ground-truth motion of the segment (along < 0: the '
            'estimate is short); "from yaw error": the part the heading error inside the segment makes; "lost '
            'increments": ground-truth motion over the samples whose increment the estimator neglected (a part '
            'of "along" when not bridged); "GT slip": net ground-truth slip of the stance feet.', '']
    lines += ['## Pictures', ''] + [f'![{p}](img/{p})' for p in pics] + ['']
    md = docs / 'odometry_suite.md'
    md.write_text('\n'.join(lines))
    return md


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m crawler_bringup.odometry_suite', description=__doc__.split('\n')[0])
    ap.add_argument('--out', default='odometry_suite_output', help='course folders (log.npz, metrics)')
    ap.add_argument('--docs', default='', help='also write DIR/odometry_suite.md and DIR/img/odometry_suite_*.png')
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--seed', type=int, default=0, help='suite seed (the courses are drawn from it)')
    ap.add_argument('--reuse', action='store_true', help='re-evaluate existing logs, simulate only missing ones')
    ap.add_argument('--only', default='', help='comma-separated course or family names')
    ap.add_argument('--list', action='store_true', help='print the courses and exit')
    ap.add_argument('--simulate-only', action='store_true', help='run the missing courses, evaluate nothing')
    ap.add_argument('--evaluate-only', action='store_true', help='evaluate the existing logs, simulate nothing')
    ap.add_argument('--demo', action='store_true', help='also simulate (once) and measure the demo course per '
                    'segment (DIR/demo)')
    ap.add_argument('--half', choices=HALVES, default=None, help='only the courses of one half (tune on tuning)')
    ap.add_argument('--params', default='', help='odometry parameter overrides as JSON (nested, e.g. '
                    '\'{"stage1": {"bridge_insufficient": true}}\'), for tuning runs over the recorded logs')
    args = ap.parse_args(argv)
    if args.list:
        for c in courses(args.seed):
            print(f'{c["name"]:22s} {c["course"]["half"]:9s} {c["duration_s"]:4.0f} s  {describe(c)}')
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    only = set(filter(None, args.only.split(',')))
    if args.half:
        only = only or {c['course']['family'] for c in courses(args.seed)}
        only = {c['name'] for c in courses(args.seed)
                if c['course']['half'] == args.half and (c['name'] in only or c['course']['family'] in only)}
    results = run_suite(out, jobs=args.jobs, reuse=args.reuse, only=only, seed=args.seed,
                        params=json.loads(args.params) if args.params else None,
                        evaluate=not args.simulate_only, simulate=not args.evaluate_only)
    if args.simulate_only:
        return 0
    from crawler_odometry.metrics import json_safe
    (out / 'suite_results.json').write_text(json.dumps(json_safe(results), indent=1))
    demo = None
    if args.demo:
        demo = evaluate_demo(out, params=json.loads(args.params) if args.params else None,
                             simulate=not args.evaluate_only)
        (out / 'demo_results.json').write_text(json.dumps(json_safe(demo), indent=1))
    md = write_suite_report(results, Path(args.docs) if args.docs else out, out,
                            command=' '.join(['python -m crawler_bringup.odometry_suite'] + list(argv or sys.argv[1:])),
                            wall_s=time.time() - t0, demo=demo)
    print(md.read_text())
    return 0


if __name__ == '__main__':
    sys.exit(main())
