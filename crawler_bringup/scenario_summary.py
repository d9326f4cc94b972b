"""The summary of a batch run (summary.json): distance, attitude, gait and reflex figures, leg-loss intervals,
failure-detector decisions, from the log of the closed loop and the walking controller's counters."""
import math

import numpy as np

from crawler_walking.gait_kernel import count_neighbour_overlaps  # noqa: F401  (re-exported)

from .closed_loop import rpy_deg, timeline


def interval_stats(t, rpy, yaw_unwrapped, t_a, t_b):
    m = (t >= t_a) & (t < t_b)
    if m.sum() < 10:
        return None
    tt = t[m]
    yaw = yaw_unwrapped[m]
    rate = float(np.polyfit(tt, yaw, 1)[0]) if tt[-1] > tt[0] else 0.0
    roll, pitch = rpy[m, 0], rpy[m, 1]
    return {'t_from_s': float(t_a), 't_to_s': float(t_b), 'yaw_drift_dps': rate,
            'pitch_min_deg': float(pitch.min()), 'pitch_max_deg': float(pitch.max()),
            'roll_min_deg': float(roll.min()), 'roll_max_deg': float(roll.max()),
            'pitch_amplitude_deg': float(np.percentile(pitch, 98) - np.percentile(pitch, 2)),
            'roll_amplitude_deg': float(np.percentile(roll, 98) - np.percentile(roll, 2))}


def summarize(sc, log, wc, yaw0, p0, fell_at, wall) -> dict:
    t = log['t']
    pos = log['gt_position']
    rpy = rpy_deg(log['gt_quaternion_xyzw'])
    yaw_u = np.degrees(np.unwrap(np.radians(rpy[:, 2])))
    heading = np.array([math.cos(yaw0), math.sin(yaw0)])
    disp = pos[-1, :2] - p0[:2]
    dist = float(np.dot(disp, heading))
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    skip = t >= min(1.0, 0.1 * duration)     # the first second: start-up transients of the gait
    phase = log['phase']
    counts = wc.counters
    stance_durations = []
    for i in range(6):
        s = (phase[:, i] == 0).astype(int)
        edges = np.flatnonzero(np.diff(s))
        for a, b in zip(edges[:-1], edges[1:]):
            if s[a + 1] == 1:
                stance_durations.append(t[b] - t[a])
    summary = {
        'scenario': sc.get('name'),
        'duration_s': duration,
        'distance_m': dist,
        'lateral_m': float(np.dot(disp, [-heading[1], heading[0]])),
        'final_pose': {'x': float(pos[-1, 0]), 'y': float(pos[-1, 1]), 'z': float(pos[-1, 2]),
                       'roll': float(rpy[-1, 0]), 'pitch': float(rpy[-1, 1]), 'yaw': float(rpy[-1, 2])},
        'yaw_change_deg': float(yaw_u[-1] - yaw_u[0]),
        'max_abs_roll_deg': float(np.abs(rpy[skip, 0]).max()),
        'max_abs_pitch_deg': float(np.abs(rpy[skip, 1]).max()),
        'fell': fell_at is not None,
        'fell_at_s': fell_at,
        'central_stops': int(counts['central_stop']),
        'neighbour_overlap_steps': count_neighbour_overlaps(phase),
        'reflex_activations': dict(wc.reflexes.activations),
        'mean_speed_mps': dist / duration if duration > 0 else 0.0,
        'needs_higher_level': bool(wc.reflex_output.needs_higher_level),
        'stance_duration_mean_s': float(np.mean(stance_durations)) if stance_durations else None,
        'stance_duration_cv': (float(np.std(stance_durations) / np.mean(stance_durations))
                               if len(stance_durations) > 2 else None),
        'swing_count': int(np.sum(np.diff((phase == 1).astype(int), axis=0) == 1)),
        'safety_value': bool(wc.safety_value),
        'reflexes': dict(zip(('stretch', 'search', 'elevator'), wc.reflexes_configured)),
        'detected_lost': list(wc.detected_lost),
        'leg_loss_detections': list(wc.detection_log),
        # largest persistence score of the failure detector (s; it declares a leg failed above persist_time_s)
        'failure_detection_max_score_s': float(wc.detector.max_score.max()),
        'events': {k: int(v) for k, v in counts.items()},
        'contact_agreement': float(np.mean(log['contact_est'][skip] == log['contact_gt'][skip])),
        'wall_time_s': wall,
        'real_time_factor': duration / max(wall, 1e-9),
    }
    from .foot_slip import scenario_slip
    summary['foot_slip'] = scenario_slip(sc, log)
    terr = sc.get('terrain') or {}
    if terr.get('type') in ('step', 'slope'):
        edge = float(terr.get('distance_m', 0.3))
        # Crossed: the whole robot (hind feet ~0.17 m behind the body centre) is past the edge.
        summary['edge_distance_m'] = edge
        summary['crossed'] = bool(pos[-1, 0] > edge + 0.2)
    elif terr.get('type') == 'fig6_12_course':
        from crawler_hw_sim.terrain import course_completed
        summary['crossed'] = course_completed(terr, pos[-1])
    ll = timeline(sc.get('leg_loss'))
    if ll:
        t_loss = float(ll[0]['t_s'])
        t_rec = float(ll[1]['t_s']) if len(ll) > 1 else float(t[-1])
        # leave the first 5 s after the loss out: the adapted gait emerges within 5-15 s (sec. 5.2)
        summary['leg_loss'] = {
            'lost': list(ll[0].get('lost') or ()),
            'before': interval_stats(t, rpy, yaw_u, 5.0, t_loss),
            'during': interval_stats(t, rpy, yaw_u, t_loss + 5.0, t_rec),
            'after': interval_stats(t, rpy, yaw_u, t_rec + 5.0, float(t[-1]) + 1e-3),
        }
        m = (t >= t_loss) & (t < t_rec)
        if m.any():
            i0, i1 = np.flatnonzero(m)[[0, -1]]
            summary['leg_loss']['distance_during_m'] = float(np.dot(pos[i1, :2] - pos[i0, :2], heading))
            summary['distance_during_loss_m'] = summary['leg_loss']['distance_during_m']
    return summary
