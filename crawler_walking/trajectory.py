"""Leg reference trajectories (thesis sec. 4.2 return stroke, sec. 4.3 swing height profile). Vectorised.

Stance: a stance foot moves opposite to the body twist, -(v + w x p), so that it stays fixed in the world.
Swing (return stroke): the projection of the foot onto the common plane moves along a straight line from its
position at lift-off (on or beyond the PEP circle) to a target on the AEP circle at the constant v_swing. The
target is fixed at lift-off: the intersection of the AEP circle with the ray from its centre opposite to the
stance velocity a foot at the centre would have (i.e. along the walking direction at that leg).
Height: two second-order polynomials in the horizontal progress s (0..1), lift-off height -> apex at s = 0.5
with zero slope -> touch-down height; apex = the higher end + step height.
"""
import numpy as np


def stance_velocity(p_xy: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """Foot velocity in the body frame for a body twist cmd (..., 3) = (vx, vy, wz); p_xy (..., 6, 2)."""
    vx, vy, wz = cmd[..., 0, None], cmd[..., 1, None], cmd[..., 2, None]
    out = np.empty(np.broadcast_shapes(p_xy.shape, np.shape(vx)[:-1] + (1, 2)))
    out[..., 0] = -(vx - wz * p_xy[..., 1])
    out[..., 1] = -(vy + wz * p_xy[..., 0])
    return out


def aep_targets(centres_xy: np.ndarray, cmd: np.ndarray, r_aep: float, eps: float = 1e-9) -> np.ndarray:
    """AEP targets (..., 6, 2) relative to the circle centres (the centres given in base_link for the twist).

    Zero stance velocity at a centre (no command there) gives the centre itself.
    """
    v = -stance_velocity(centres_xy, cmd)           # walking direction at the centre
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > eps, r_aep * v / np.maximum(n, eps), 0.0)


def swing_height(s: np.ndarray, z0: np.ndarray, z1: np.ndarray, step_height: float) -> np.ndarray:
    """Foot z along a swing: two parabolas joined at the apex (s = 0.5, zero slope)."""
    s = np.minimum(np.maximum(s, 0.0), 1.0)
    top = np.maximum(z0, z1) + step_height
    first = s <= 0.5
    # rise: z0 + (top - z0) (1 - (1 - 2s)^2); fall: z1 + (top - z1) (1 - (2s - 1)^2); same shape factor
    u = 2.0 * s - 1.0
    shape = 1.0 - u * u
    return np.where(first, z0, z1) + (top - np.where(first, z0, z1)) * shape


def swing_duration(length_m: np.ndarray, v_swing: float, min_time_s: float) -> np.ndarray:
    """Time of a return stroke of this length at v_swing (at least min_time_s, so short strokes still lift)."""
    return np.maximum(np.asarray(length_m) / v_swing, min_time_s)


def ray_circle_distance(f: np.ndarray, u: np.ndarray, r: float) -> np.ndarray:
    """Distance from points f (..., 2) along unit directions u to the circle |x| = r around the origin.

    Positive while the circle is ahead, negative once the foot has crossed it (eq. 4.1's d_pep). Without a
    forward crossing (outside and moving away/tangent) the signed radial distance r - |f| is used.
    """
    b = np.sum(f * u, axis=-1)
    ff = np.sum(f * f, axis=-1)
    disc = b * b - ff + r * r
    d = -b + np.sqrt(np.maximum(disc, 0.0))
    radial = r - np.sqrt(ff)
    return np.where(disc >= 0.0, d, radial)
