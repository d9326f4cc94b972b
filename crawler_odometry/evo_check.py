"""Independent cross-check of the odometry measures with ``evo`` (optional extra ``eval``: pip install evo).

``evo_figures`` hands the same trajectories (both in the gravity-aligned start frame, decimated to
``RATE_HZ``) to evo's APE and RPE and returns evo's figures next to the project's own
(``crawler_odometry.metrics``): the final APE equals the whole-run endpoint error, the APE rmse the rms position
error, and evo's RPE over 0.5 m pieces is set beside the project's median relative error. evo measures the
pieces on the raw ground-truth path (sway included) and in the full pose frame of each piece's start; the project
on the low-passed path and in the gravity-aligned heading frame, so the RPE figures agree only approximately.
"""
import numpy as np

RATE_HZ = 10.0


def _trajectory(t, p, q_xyzw):
    from evo.core.trajectory import PoseTrajectory3D
    q = np.asarray(q_xyzw, float)
    return PoseTrajectory3D(positions_xyz=np.asarray(p, float), orientations_quat_wxyz=q[:, [3, 0, 1, 2]],
                            timestamps=np.asarray(t, float))


def evo_figures(t, p_est, q_est_xyzw, p_gt, q_gt_xyzw, piece_m=0.5, rate_hz=RATE_HZ) -> dict:
    """-> {'ape_final_m', 'ape_rmse_m', 'rpe_median_pct', 'rpe_pieces', 'own_ape_rmse_m'}; ImportError without evo."""
    from evo.core import metrics as em
    t = np.asarray(t, float)
    step = max(1, int(round(1.0 / (rate_hz * float(np.median(np.diff(t))))))) if len(t) > 1 else 1
    idx = np.arange(0, len(t), step)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    est = _trajectory(t[idx], np.asarray(p_est)[idx], np.asarray(q_est_xyzw)[idx])
    gt = _trajectory(t[idx], np.asarray(p_gt)[idx], np.asarray(q_gt_xyzw)[idx])
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((gt, est))
    out = {'ape_final_m': float(ape.error[-1]), 'ape_rmse_m': float(ape.get_statistic(em.StatisticsType.rmse)),
           'own_ape_rmse_m': float(np.sqrt(np.mean(np.sum((np.asarray(p_est)[idx] - np.asarray(p_gt)[idx]) ** 2,
                                                           axis=1))))}
    try:
        rpe = em.RPE(em.PoseRelation.translation_part, delta=piece_m, delta_unit=em.Unit.meters, all_pairs=True)
        rpe.process_data((gt, est))
        out['rpe_median_pct'] = 100.0 * float(np.median(rpe.error)) / piece_m
        out['rpe_pieces'] = int(len(rpe.error))
    except Exception:      # evo raises its own error types when the path is shorter than one piece
        out['rpe_median_pct'] = float('nan')
        out['rpe_pieces'] = 0
    return out
