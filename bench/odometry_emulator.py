"""Leg odometry on the emulator with the walking layer (ROS-free, crawler_bringup.batch.run_scenario).

Runs the evaluation cases of the thesis (sec. 6.3.3-6.3.5) with emulator + walking layer, records log.npz, then
evaluates the log (one estimator for every case: it selects its parameter set itself) and prints the Table 6.1/6.2
figures. The broader held-out evaluation is the course suite (crawler_bringup.odometry_suite).

    .venv/bin/python bench/odometry_emulator.py --out /tmp/odo_runs [--cases flat_30_low,turn_90] [--reuse]
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import walking_controller_without_timeout  # noqa: E402  (bench/ on sys.path)

# name: (commands, duration_s, terrain, stiffness_factor)
DIST_M = 1.6


def _forward(v):
    return [{'t_s': 0.0, 'vx_mps': 0.0}, {'t_s': 1.0, 'vx_mps': v}], 1.0 + DIST_M / v + 2.0


CASES = {
    'flat_30_low': (*_forward(0.03), {'type': 'flat'}, 1.0),
    'flat_30_high': (*_forward(0.03), {'type': 'flat'}, 2.0),
    'flat_60_low': (*_forward(0.06), {'type': 'flat'}, 1.0),
    'flat_60_high': (*_forward(0.06), {'type': 'flat'}, 2.0),
    'gravel_60_low': (*_forward(0.06), {'type': 'gravel'}, 1.0),
    'turn_90': ([{'t_s': 0.0}, {'t_s': 1.0, 'wz_dps': -10.0}], 1.0 + 9.0 + 1.5, {'type': 'flat'}, 1.0),
    'rectangle': ([{'t_s': 0.0}, {'t_s': 1.0, 'vx_mps': 0.06}, {'t_s': 11.0, 'wz_dps': 10.0},
                   {'t_s': 20.0, 'vx_mps': 0.06}, {'t_s': 27.0, 'wz_dps': 10.0}, {'t_s': 36.0, 'vx_mps': 0.06},
                   {'t_s': 46.0, 'wz_dps': 10.0}, {'t_s': 55.0, 'vx_mps': 0.06}, {'t_s': 62.0}],
                  64.0, {'type': 'flat'}, 1.0),
}


def simulate(name, cmds, duration, terrain, stiffness_factor, out: Path, progress=True, hw_params=None):
    """Emulator + walking layer in lockstep (like crawler_bringup.batch), the commanded joint stiffness scaled by
    ``stiffness_factor`` (thesis: medium and doubled stiffness); writes out/log.npz in the scenario layout.
    ``hw_params``: emulator parameter overrides (e.g. {'drive_stiffness_nm_per_rad': 0.0} = rigid drives)."""
    import math
    from crawler_hw_sim.emulator import Emulator
    emu = Emulator(terrain=dict(terrain), params=dict(hw_params or {}))
    wc = walking_controller_without_timeout()
    sample = emu.reset()
    wc.reset(sample)
    n = int(round(duration / emu.dt_s))
    log = {k: np.zeros(s) for k, s in (('t', (n,)), ('position', (n, 18)), ('velocity', (n, 18)),
                                       ('effort', (n, 18)), ('gt_position', (n, 3)),
                                       ('gt_quaternion_xyzw', (n, 4)), ('contact_gt', (n, 6)))}
    cmds = sorted(cmds, key=lambda c: c['t_s'])
    ci = 0
    t0 = time.time()
    for k in range(n):
        t = sample.stamp_s
        while ci < len(cmds) and cmds[ci]['t_s'] <= t + 1e-9:
            c = cmds[ci]
            wc.set_command(c.get('vx_mps', 0.0), c.get('vy_mps', 0.0), math.radians(c.get('wz_dps', 0.0)))
            ci += 1
        cmd = wc.step(sample)
        if stiffness_factor != 1.0:
            cmd.stiffness = np.asarray(cmd.stiffness) * stiffness_factor
        gt = emu.ground_truth()
        log['t'][k] = t
        log['position'][k] = sample.position.reshape(18)
        log['velocity'][k] = sample.velocity.reshape(18)
        log['effort'][k] = sample.effort.reshape(18)
        log['gt_position'][k] = gt['position']
        log['gt_quaternion_xyzw'][k] = gt['quaternion_xyzw']
        log['contact_gt'][k] = emu.foot_contacts()
        sample = emu.step(cmd)
        if progress and k % 5000 == 0:
            print(f'[{name}] t = {t:.1f}/{duration:.0f} s, x {gt["position"][0]:+.3f} m '
                  f'(wall {time.time() - t0:.0f} s)', file=sys.stderr, flush=True)
    emu.close()
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / 'log.npz', **log)


def run_case(name, out: Path, reuse=False, duration=None, hw_params=None):
    cmds, dur, terrain, kf = CASES[name]
    d = out / name
    if not (reuse and (d / 'log.npz').is_file()):
        simulate(name, cmds, float(duration or dur), terrain, kf, d, hw_params=hw_params)
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', default='/tmp/odo_runs')
    ap.add_argument('--cases', default=','.join(CASES))
    ap.add_argument('--reuse', action='store_true', help='re-evaluate existing log.npz files')
    ap.add_argument('--duration', type=float, default=None)
    ap.add_argument('--hw-set', action='append', default=[], metavar='KEY=VALUE',
                    help='emulator parameter override, e.g. drive_stiffness_nm_per_rad=0 (rigid drives)')
    args = ap.parse_args(argv)
    from crawler_hw_sim.config import SCHEMA
    from crawler_msgs_py.params import ParameterError, parse_assignments
    try:
        hw_params = SCHEMA.check_all(parse_assignments(args.hw_set, source='--hw-set'), '--hw-set')
    except ParameterError as e:
        ap.error(str(e))
    from crawler_odometry.evaluation import evaluate_log, format_table
    out = Path(args.out)
    rows = {}
    for name in args.cases.split(','):
        t0 = time.time()
        d = run_case(name, out, args.reuse, args.duration, hw_params)
        log = dict(np.load(d / 'log.npz'))
        r = evaluate_log(log, out_dir=d / 'odometry', label=name)
        rows[name] = r
        f, s = r['fused'], r['stage1']
        print(f'== {name} ({r["mode_switches"]} parameter-set switches, {time.time() - t0:.0f} s wall)')
        print(format_table(r))
        print(f'   fused {f["endpoint_pct"]:.2f} % (stage 1 {s["endpoint_pct"]:.2f} %), yaw err '
              f'{f["yaw_error_deg"]:.2f} deg, pitch/roll rms {f["pitch_rms_deg"]:.2f}/{f["roll_rms_deg"]:.2f}, '
              f'path {f["path_m"]:.2f} m, gt yaw {r["gt_yaw_deg_end"]:.1f} deg, valid '
              f'{r["valid_fraction"]:.2f}, contacts {r["mean_contacts"]:.2f}', flush=True)
    from crawler_odometry.metrics import json_safe
    (out / 'odometry_cases.json').write_text(json.dumps(json_safe(rows), indent=1))
    print(summary_table(rows))
    return 0


# Thesis (real robot, Table 6.1 at 150 cm, lab floor / gravel, medium stiffness; Table 6.2 at -90 deg).
THESIS = {'flat_30_low': '1.30 % (dyaw rms 0.83, pitch 1.95, roll 1.93)',
          'flat_30_high': '2.24 % (0.76 stiff; 1.34, 1.27, 0.76)',
          'flat_60_low': '1.63 % (0.50, 1.63, 2.31)', 'flat_60_high': '1.37 % (0.43, 1.71, 1.97)',
          'gravel_60_low': '2.54 % (2.51, 2.59, 2.30)', 'gravel_30_low': '3.71 % (3.13, 2.42, 1.88)',
          'turn_90': 'yaw error 3.75 deg at -90 (lab), 0.90 (gravel)', 'rectangle': 'Fig. 6.3 / 6.11'}


def summary_table(rows) -> str:
    lines = ['| case | thesis (fused) | fused: dp % | stage 1: dp % | fused yaw err deg | fused pitch/roll rms deg |'
             ' stage 1 pitch/roll rms deg | path m |', '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for name, r in rows.items():
        f, s = r['fused'], r['stage1']
        lines.append(f'| {name} | {THESIS.get(name, "")} | {f["endpoint_pct"]:.2f} | '
                     f'{s["endpoint_pct"]:.2f} | {f["yaw_error_deg"]:.2f} | {f["pitch_rms_deg"]:.2f} / '
                     f'{f["roll_rms_deg"]:.2f} | {s["pitch_rms_deg"]:.2f} / {s["roll_rms_deg"]:.2f} | '
                     f'{f["path_m"]:.2f} |')
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    raise SystemExit(main())
