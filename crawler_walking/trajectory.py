"""Leg reference trajectories (thesis sec. 4.2 return stroke, sec. 4.3 swing height profile).

Stance: a stance foot moves opposite to the body twist, -(v + w x p), so that it stays fixed in the world.
Swing (return stroke): the projection of the foot onto the common plane moves along a straight line from its
position at lift-off (on or beyond the PEP circle) to a target on the AEP circle at the constant v_swing. The
target is fixed at lift-off: the intersection of the AEP circle with the ray from its centre opposite to the
stance velocity a foot at the centre would have (i.e. along the walking direction at that leg).
Height: two second-order polynomials in the swing progress s (0..1), lift-off height -> apex at s = 0.5
with zero slope -> touch-down height; apex = the higher end + step height.
Lift first, lower last (beyond the thesis, which moves the foot along the line from s = 0): the horizontal
progress stays 0 for the first ``lift_fraction`` of the swing and is 1 for the last ``lower_fraction``, linear in
s between, so the foot leaves the ground before it moves forward and comes down vertically. Why: a compliant
stance leg carries its load with the foot target sagged below the ground by several mm, so the foot stays on the
ground until the target has risen that far; moving it forward meanwhile drags the loaded foot (measured on the
flat: 300-440 mm/s for the first 60 ms of each swing), and a foot that meets the ground before its swing ends
skids in at the swing speed (docs/fidelity.md). The swing duration is unchanged (the gait timing, mechanisms and
envelopes do not see it); the horizontal speed between is v_swing / (1 - lift - lower).

The per-leg functions (``*_at``) are the one implementation, compiled with numba and called by the gait kernel
(``gait_kernel.py``); the array functions below apply them elementwise for plots, tests and tools.
"""
import math

import numpy as np

from crawler_description.jit import njit


@njit
def stance_velocity_at(px, py, vx, vy, wz):
    """Stance foot velocity (x, y) in the body frame at foot position (px, py) for the body twist (vx, vy, wz)."""
    return -(vx - wz * py), -(vy + wz * px)


@njit
def aep_target_at(cx, cy, vx, vy, wz, r_aep):
    """AEP target relative to the circle centre (cx, cy) in base_link: r_aep along the walking direction at the
    centre (minus the stance velocity there); the centre itself when the command gives no motion there."""
    sx, sy = stance_velocity_at(cx, cy, vx, vy, wz)
    wx, wy = -sx, -sy
    norm = math.sqrt(wx * wx + wy * wy)
    if norm > 1e-9:
        return r_aep * wx / norm, r_aep * wy / norm
    return 0.0, 0.0


@njit
def swing_height_at(s, z0, z1, step_height):
    """Foot z along a swing at progress s: two parabolas joined at the apex (s = 0.5, zero slope)."""
    sc = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    top = (z0 if z0 > z1 else z1) + step_height
    u = 2.0 * sc - 1.0
    z_end = z0 if sc <= 0.5 else z1
    return z_end + (top - z_end) * (1.0 - u * u)


@njit
def swing_progress_xy_at(s, lift_fraction, lower_fraction):
    """Horizontal progress (0..1) of the return stroke at swing progress s: 0 while the foot lifts, 1 while it
    lowers, linear between."""
    span = 1.0 - lift_fraction - lower_fraction
    if span <= 1e-9:
        return 0.0 if s < 0.5 else 1.0
    u = (s - lift_fraction) / span
    return 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)


@njit
def _swing_height_flat(s, z0, z1, step_height, out):
    for k in range(s.size):
        out[k] = swing_height_at(s[k], z0[k], z1[k], step_height)


def stance_velocity(p_xy: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """Foot velocity in the body frame for a body twist cmd (..., 3) = (vx, vy, wz); p_xy (..., 6, 2)."""
    vx, vy, wz = cmd[..., 0, None], cmd[..., 1, None], cmd[..., 2, None]
    out = np.empty(np.broadcast_shapes(p_xy.shape, np.shape(vx)[:-1] + (1, 2)))
    out[..., 0] = -(vx - wz * p_xy[..., 1])
    out[..., 1] = -(vy + wz * p_xy[..., 0])
    return out


def aep_targets(centres_xy: np.ndarray, cmd: np.ndarray, r_aep: float) -> np.ndarray:
    """AEP targets (..., 6, 2) relative to the circle centres (..., 6, 2) (given in base_link) for the body
    twists cmd (..., 3): ``aep_target_at`` per leg."""
    c = np.asarray(centres_xy, float)
    v = np.asarray(cmd, float)[..., None, :]
    shape = np.broadcast_shapes(c.shape[:-1], v.shape[:-1])
    cb = np.broadcast_to(c, shape + (2,)).reshape(-1, 2).tolist()
    vb = np.broadcast_to(v, shape + (3,)).reshape(-1, 3).tolist()
    out = [aep_target_at(x, y, vx, vy, wz, float(r_aep)) for (x, y), (vx, vy, wz) in zip(cb, vb)]
    return np.array(out, float).reshape(shape + (2,))


def swing_height(s: np.ndarray, z0: np.ndarray, z1: np.ndarray, step_height: float) -> np.ndarray:
    """Foot z along a swing (``swing_height_at`` elementwise, arrays broadcast)."""
    s, z0, z1 = np.broadcast_arrays(*(np.asarray(a, float) for a in (s, z0, z1)))
    out = np.empty(s.shape)
    _swing_height_flat(np.ascontiguousarray(s).ravel(), np.ascontiguousarray(z0).ravel(),
                       np.ascontiguousarray(z1).ravel(), float(step_height), out.reshape(-1))
    return out
