"""Static stability: support polygon and stability margin (thesis sec. 4.2, Fig. 4.7). Vectorised over a batch.

The margin is the shortest distance of the projected COM to the edges of the support polygon (the convex hull of
the feet in stance), positive inside and negative outside. Fewer than three stance feet give a negative
margin (minus the distance to the segment or point). The COM is the body origin (massless legs, sec. 3.5).
"""
import itertools

import numpy as np

_PAIRS = np.array([(a, b) for a, b in itertools.permutations(range(6), 2)])   # (30, 2) ordered pairs


def _seg_dist(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def stability_margin(feet_xy: np.ndarray, support: np.ndarray, com_xy=None):
    """feet_xy (..., 6, 2), support (..., 6) bool -> (margin (...), edge (..., 2) leg indices or -1).

    ``edge`` names the two support legs spanning the closest edge (Fig. 4.7's red bars).
    """
    feet = np.asarray(feet_xy, float)
    sup = np.asarray(support, bool)
    batch = feet.shape[:-2]
    com = np.zeros(batch + (2,)) if com_xy is None else np.broadcast_to(np.asarray(com_xy, float), batch + (2,))
    p = feet - com[..., None, :]                          # COM at the origin
    a = p[..., _PAIRS[:, 0], :]
    b = p[..., _PAIRS[:, 1], :]                           # (..., 30, 2)
    e = b - a
    # Signed side of every foot w.r.t. edge a->b (left > 0).
    cross = e[..., :, None, 0] * (p[..., None, :, 1] - a[..., :, None, 1]) - \
        e[..., :, None, 1] * (p[..., None, :, 0] - a[..., :, None, 0])       # (..., 30, 6)
    length = np.maximum(np.linalg.norm(e, axis=-1), 1e-12)
    tol = 1e-9
    others_ok = np.all((cross >= -tol * length[..., None]) | ~sup[..., None, :], axis=-1)
    valid = sup[..., _PAIRS[:, 0]] & sup[..., _PAIRS[:, 1]] & others_ok & (length > 1e-9)
    # Signed distance of the COM (origin) to the line a->b, left positive.
    d_line = (e[..., 0] * (-a[..., 1]) - e[..., 1] * (-a[..., 0])) / length
    n_sup = sup.sum(-1)
    big = 1e9
    d_in = np.where(valid, d_line, big)
    k = np.argmin(d_in, axis=-1)
    margin = np.take_along_axis(d_in, k[..., None], -1)[..., 0]
    inside = (n_sup >= 3) & np.all(~valid | (d_line >= 0.0), axis=-1) & np.any(valid, axis=-1)
    # Outside (or degenerate): minus the distance to the nearest hull edge / support segment / point.
    seg = np.where(sup[..., _PAIRS[:, 0]] & sup[..., _PAIRS[:, 1]], _seg_dist(np.zeros_like(a), a, b), big)
    pt = np.where(sup, np.linalg.norm(p, axis=-1), big)
    seg_hull = np.where(valid, seg, big)
    outside_d = np.where(np.any(valid, -1), seg_hull.min(-1), np.minimum(seg.min(-1), pt.min(-1)))
    margin = np.where(inside, margin, -outside_d)
    margin = np.where(n_sup == 0, -np.inf, margin)
    edge = np.where(inside[..., None], _PAIRS[k], -1)
    return margin, edge
