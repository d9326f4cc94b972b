"""Foot slip and the stability margin of the feet that really stand, from a scenario log (ground truth, no rclpy).

The walking layer judges support from its own phase (stance) and torque-based contact detection; in the emulator a
stance foot can still slide while it carries load (at touch-down, before lift-off, on a face steeper than the
friction cone). This module measures that from the PyBullet ground truth the batch runner logs per step:

* ``foot_position`` / ``foot_velocity`` (N, 6, 3): world position and velocity of each foot sphere centre;
* ``contact_gt`` (N, 6): the foot sphere touches the terrain (foot height 0 within PyBullet's contact margin);
* ``phase`` (N, 6): the walking layer's leg phase (0 stance, 1 swing, 2 lost).

Per leg and per part of each stance phase, while the foot touches the ground: touch-down = ``window_s`` either side
of the swing-to-stance switch (a foot that lands before its swing ends skids in), lift-off = ``window_s`` either
side of the stance-to-swing switch (a foot dragged before it lifts), stance = the rest of the stance phase; the
largest and mean horizontal foot speed (mm/s) and the slid distance (mm, summed over all stance phases). The
slid length per sample is ``crawler_odometry.metrics.stance_slip`` (the stance-foot slip the odometry suite also
reports) of the PyBullet foot velocity times the step.

A foot "really stands" when it touches the ground and its horizontal speed is below ``stand_speed_mps``. The real
margin is ``crawler_walking.stability.stability_margin`` (sec. 4.2, Fig. 4.7; COM = body origin, massless legs of
sec. 3.5) of the body origin in the support polygon of those feet, projected on the horizontal plane (gravity);
the phase margin is the same with the feet the walking layer holds in stance. Leg-loss switches (``exclude``
intervals, e.g. the 5 s after a leg-loss or recovery message) are left out of the real-margin figures.
"""
import numpy as np

from crawler_odometry.metrics import stance_slip

WINDOW_S = 0.05            # touch-down / lift-off part of a stance phase
STAND_SPEED_MPS = 0.02     # a touching foot slower than this stands (the body moves at 10-60 mm/s)
STANCE = 0


def _runs(mask):
    """[(start, end)) index pairs of the True runs of a 1-D bool array."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _stats(speed, dt):
    if speed.size == 0:
        return {'max_mm_s': 0.0, 'mean_mm_s': 0.0, 'slid_mm': 0.0}
    return {'max_mm_s': float(1e3 * speed.max()), 'mean_mm_s': float(1e3 * speed.mean()),
            'slid_mm': float(1e3 * speed.sum() * dt)}


def touching_speed(log):
    """(horizontal speed (N, 6) in m/s of the feet touching the ground (0 elsewhere), touching (N, 6) bool, dt)."""
    t = np.asarray(log['t'], float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    touching = np.asarray(log['contact_gt']) > 0.5
    s = stance_slip(np.asarray(log['foot_velocity'], float) * dt, touching, horizontal=True)
    return s['leg_step_m'] / dt, touching, dt


def real_margin(log, stand_speed_mps=STAND_SPEED_MPS):
    """(margin_real (N,), margin_phase (N,)) in m: body origin in the support polygon of the feet that really
    stand / of the feet in stance phase (horizontal projection)."""
    from crawler_walking.stability import stability_margin
    fp = np.asarray(log['foot_position'], float)
    hspeed, touching, _ = touching_speed(log)
    standing = touching & (hspeed < stand_speed_mps)
    com = np.asarray(log['gt_position'], float)[:, :2]
    m_real, _ = stability_margin(fp[..., :2], standing, com)
    m_phase, _ = stability_margin(fp[..., :2], np.asarray(log['phase']) == STANCE, com)
    return m_real, m_phase


def summarize_slip(log, exclude=(), window_s=WINDOW_S, stand_speed_mps=STAND_SPEED_MPS) -> dict:
    """Foot slip per leg and the real stability margin (see the module docstring); ``exclude``: [(t_from, t_to)]
    left out of the margin figures. Logs without foot ground truth give {}."""
    from crawler_msgs_py.layout import LEGS
    if 'foot_velocity' not in log or len(log['t']) < 2:
        return {}
    t = np.asarray(log['t'], float)
    hspeed, touching, dt = touching_speed(log)      # (N, 6)
    w = max(1, int(round(window_s / dt)))
    phase = np.asarray(log['phase'])
    legs = {}
    for i, leg in enumerate(LEGS):
        parts = {'touch_down': [], 'stance': [], 'lift_off': []}
        for a, b in _runs(phase[:, i] == STANCE):
            if a == 0 or b == len(t):      # cut off by the start or the end of the log
                continue
            mid_a, mid_b = min(a + w, b), max(b - w, a + w)
            td = np.arange(max(a - w, 0), mid_a)
            lo = np.arange(mid_b, min(b + w, len(t)))
            mid = np.arange(mid_a, mid_b)
            for key, sel in (('touch_down', td), ('stance', mid), ('lift_off', lo)):
                parts[key].append(hspeed[sel[touching[sel, i]], i])
        legs[leg] = {k: _stats(np.concatenate(v) if v else np.zeros(0), dt) for k, v in parts.items()}
    m_real, m_phase = real_margin(log, stand_speed_mps)
    keep = np.ones(len(t), bool)
    for t_a, t_b in exclude:
        keep &= ~((t >= t_a) & (t < t_b))
    keep &= t >= min(1.0, 0.1 * (t[-1] - t[0]))     # start-up of the gait
    finite = keep & np.isfinite(m_real)
    neg = keep & ~(m_real > 0.0)
    runs = _runs(neg)
    longest = max(((b - a) for a, b in runs), default=0) * dt
    return {
        'legs': legs,
        'max_stance_slip_mm_s': max(v['stance']['max_mm_s'] for v in legs.values()),
        'max_touch_down_slip_mm_s': max(v['touch_down']['max_mm_s'] for v in legs.values()),
        'max_lift_off_slip_mm_s': max(v['lift_off']['max_mm_s'] for v in legs.values()),
        'real_margin_min_m': float(m_real[finite].min()) if finite.any() else None,
        'phase_margin_min_m': float(m_phase[keep & np.isfinite(m_phase)].min()) if keep.any() else None,
        'real_margin_negative_s': float(neg.sum() * dt),
        'real_margin_longest_negative_s': float(longest),
        'real_margin_negative_episodes': len(runs),
        'stand_speed_mps': stand_speed_mps, 'window_s': window_s,
    }


LEG_LOSS_SWITCH_S = (0.5, 5.0)     # left out before / after each leg-loss or recovery message


def scenario_slip(sc: dict, log) -> dict:
    """``summarize_slip`` of a scenario run, the leg-loss switches of its timeline left out of the margin."""
    before, after = LEG_LOSS_SWITCH_S
    exclude = [(float(e.get('t_s', 0.0)) - before, float(e.get('t_s', 0.0)) + after) for e in sc.get('leg_loss') or ()]
    return summarize_slip(log, exclude=exclude)
