"""Feasible velocity envelopes (thesis Fig. 4.6, 5.4, 5.5): load, query, and build them from sweep results.

One YAML file per leg configuration in ``params/envelopes/`` (``none.yaml``, ``L1.yaml`` ... ``R3.yaml``),
written by ``crawler-gait-sim sweep``. Each holds a polygon per command plane -- ``vx_vy`` (m/s, m/s),
``vx_wz`` (m/s, rad/s), ``vy_wz`` (m/s, rad/s) -- as a list of [a, b] vertices. The polygons are star-shaped
around the origin: the boundary of the stable grid region that contains the origin (see region_polygon).

A command (vx, vy, wz) is inside the envelope when each of its three plane projections is inside the plane's
polygon (the sweeps map the three planes, not the full 3-D volume).
"""
import datetime
import warnings
from pathlib import Path
from typing import Dict, Iterable, Sequence

import numpy as np

PLANES = ('vx_vy', 'vx_wz', 'vy_wz')
PLANE_AXES = {'vx_vy': (0, 1), 'vx_wz': (0, 2), 'vy_wz': (1, 2)}
AXIS_NAMES = ('vx_m_s', 'vy_m_s', 'wz_rad_s')
LEGS = ('L1', 'L2', 'L3', 'R1', 'R2', 'R3')


def envelope_dir() -> Path:
    from crawler_description.paths import params_dir
    return params_dir() / 'envelopes'


def config_name(lost: Iterable[str]) -> str:
    lost = [l for l in LEGS if l in set(lost)]
    return '_'.join(lost) if lost else 'none'


def points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of many points (m, 2) against one polygon (N, 2); points on an edge count as inside."""
    pts = np.atleast_2d(np.asarray(pts, float))
    poly = np.asarray(poly, float)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    crosses = (y1 > y) != (y2 > y)
    with np.errstate(divide='ignore', invalid='ignore'):
        xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    inside = (np.sum(crosses & (x <= xc), axis=1) % 2) == 1
    # on-edge tolerance: distance to any edge below 1e-9
    ex, ey = x2 - x1, y2 - y1
    t = np.clip(((x - x1) * ex + (y - y1) * ey) / np.maximum(ex * ex + ey * ey, 1e-30), 0.0, 1.0)
    d2 = (x1 + t * ex - x) ** 2 + (y1 + t * ey - y) ** 2
    return inside | np.any(d2 < 1e-18, axis=1)


class VelocityEnvelope:
    """The feasible command set of one leg configuration."""

    def __init__(self, polygons: Dict[str, np.ndarray], lost: Sequence[str] = (), metadata: dict = None,
                 source: str = None):
        self.polygons = {p: np.asarray(polygons[p], float) for p in PLANES}
        for p, poly in self.polygons.items():
            if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
                raise ValueError(f'envelope plane {p}: need >= 3 finite [a, b] vertices, got shape {poly.shape}')
        self.lost = tuple(lost)
        self.metadata = dict(metadata or {})
        self.source = source
        # per plane: edge starts, edge vectors and their cross products, for the exact ray test (ray_limit)
        self._edges = {}
        for p, poly in self.polygons.items():
            x1, y1 = poly[:, 0], poly[:, 1]
            ex, ey = np.roll(x1, -1) - x1, np.roll(y1, -1) - y1
            self._edges[p] = (x1, y1, ex, ey, x1 * ey - y1 * ex)

    # ------------------------------------------------------------------ io
    @classmethod
    def load(cls, lost: Sequence[str] = (), directory=None) -> 'VelocityEnvelope':
        """Envelope for this set of lost legs. Without a file for the set: derived (with a warning) as the
        conservative_envelope of the single-loss envelopes of its legs (the intact one for a leg without a
        file), scaled by 0.5 -- never the intact robot's envelope itself, the most permissive one."""
        d = Path(directory) if directory else envelope_dir()
        name = config_name(lost)
        path = d / f'{name}.yaml'
        if path.is_file():
            return cls.from_file(path)
        fallback = d / 'none.yaml'
        legs = [l for l in LEGS if l in set(lost)]
        if not legs or not fallback.is_file():
            raise FileNotFoundError(f'no envelope file {path}' + ('' if legs else ' (intact robot)')
                                    + ': run `crawler-gait-sim sweep`')
        parts = [cls.from_file(d / f'{l}.yaml') if (d / f'{l}.yaml').is_file() else cls.from_file(fallback)
                 for l in legs]
        warnings.warn(f'no velocity envelope file for lost legs {name!r} in {d}; using half of the intersection '
                      f'of {", ".join(config_name(e.lost) for e in parts)}', RuntimeWarning, stacklevel=2)
        env = conservative_envelope(parts, legs, scale=0.5, metadata={'derived_at_load': True})
        env.source = f'derived from {", ".join(str(e.source) for e in parts)}'
        return env

    @classmethod
    def from_file(cls, path) -> 'VelocityEnvelope':
        import yaml
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
        planes = doc.get('planes') or {}
        missing = [p for p in PLANES if p not in planes]
        if missing:
            raise ValueError(f'{path}: envelope planes missing: {missing}')
        polys = {p: planes[p]['polygon'] if isinstance(planes[p], dict) else planes[p] for p in PLANES}
        return cls(polys, tuple(doc.get('lost') or ()), doc.get('metadata') or {}, source=str(path))

    def to_dict(self) -> dict:
        return {
            'config': config_name(self.lost),
            'lost': list(self.lost),
            'metadata': self.metadata,
            'planes': {p: {'axes': [AXIS_NAMES[i] for i in PLANE_AXES[p]],
                           'polygon': [[round(float(a), 5), round(float(b), 5)] for a, b in self.polygons[p]]}
                       for p in PLANES},
            'max': self.extremes(),
        }

    def save(self, path):
        import yaml
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        gen = self.metadata.get('generator', 'crawler-gait-sim sweep')
        header = ('# Feasible velocity envelope (stable gait coordination, thesis Fig. 4.6 / 5.4 / 5.5).\n'
                  f'# Generated by `{gen}`; do not edit by hand. Polygons: [a, b] vertices,\n'
                  '# vx/vy in m/s, wz in rad/s; see crawler_walking/envelope.py.\n')
        with open(path, 'w') as f:
            f.write(header)
            yaml.safe_dump(self.to_dict(), f, sort_keys=False, default_flow_style=None, width=120)

    # ------------------------------------------------------------------ queries
    def polygon(self, plane: str) -> np.ndarray:
        if plane not in self.polygons:
            raise ValueError(f'unknown envelope plane {plane!r}, expected one of {PLANES}')
        return self.polygons[plane].copy()

    def contains(self, vx: float, vy: float, wz: float) -> bool:
        c = (float(vx), float(vy), float(wz))
        if not all(np.isfinite(c)):
            return False
        for p, (i, j) in PLANE_AXES.items():
            if not points_in_polygon(np.array([[c[i], c[j]]]), self.polygons[p])[0]:
                return False
        return True

    def ray_limit(self, c, s_max: float = 1.0) -> float:
        """Largest s <= s_max such that the whole segment 0 -> s c is inside (every plane projection inside its
        polygon). Exact and cheap (a few numpy operations per plane, about one ``contains``): in each plane the
        ray from the origin crosses the edge p1 -> p1 + e at t = (p1 x e) / (u x e) where w = (p1 x u) / (u x e)
        is in [0, 1], and leaves at the first crossing (also where the polygon's grid-resolution zigzags let it
        cut a corner and come back in; a ray that only touches a vertex counts as leaving: conservative). A plane
        the command does not move in sets no limit."""
        s = float(s_max)
        for p, (i, j) in PLANE_AXES.items():
            ux, uy = float(c[i]), float(c[j])
            if ux == 0.0 and uy == 0.0:
                continue
            x1, y1, ex, ey, p1_x_e = self._edges[p]
            den = ux * ey - uy * ex
            with np.errstate(divide='ignore', invalid='ignore'):
                t = p1_x_e / den
                w = (x1 * uy - y1 * ux) / den
            hit = (den != 0.0) & (w >= -1e-12) & (w <= 1.0 + 1e-12) & (t > 0.0)
            if hit.any():
                s = min(s, float(t[hit].min()) * (1.0 - 1e-9))    # on the boundary, not beyond by rounding
        return max(s, 0.0)

    def scale_into(self, vx: float, vy: float, wz: float):
        """The command scaled towards zero (direction kept) by the least amount that puts it inside
        (along a segment from the origin that stays inside)."""
        c = np.array([vx, vy, wz], float)
        if not np.all(np.isfinite(c)):
            return 0.0, 0.0, 0.0
        if self.contains(*c):
            return float(c[0]), float(c[1]), float(c[2])
        s = self.ray_limit(c)
        return float(s * c[0]), float(s * c[1]), float(s * c[2])

    def extremes(self) -> dict:
        """Largest feasible speeds along the axes (from the polygons), for summaries and the README."""
        def ray(axis, sign):
            c = np.zeros(3)
            c[axis] = sign
            return round(self.ray_limit(c, s_max=2.0), 5)
        return {'vx_forward_m_s': ray(0, 1), 'vx_backward_m_s': ray(0, -1),
                'vy_left_m_s': ray(1, 1), 'vy_right_m_s': ray(1, -1),
                'wz_left_rad_s': ray(2, 1), 'wz_right_rad_s': ray(2, -1)}

    def mirrored(self) -> 'VelocityEnvelope':
        """Left/right mirror image (vy -> -vy, wz -> -wz): the envelope of the mirrored leg configuration."""
        flip = {'vx_vy': (1, -1), 'vx_wz': (1, -1), 'vy_wz': (-1, -1)}
        polys = {p: self.polygons[p] * np.array(flip[p]) for p in PLANES}
        lost = tuple(('R' if l[0] == 'L' else 'L') + l[1] for l in self.lost)
        md = dict(self.metadata)
        md['mirrored_from'] = config_name(self.lost)
        return VelocityEnvelope(polys, lost, md)


# ---------------------------------------------------------------------- construction from a stability grid
def _simplify(poly: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Drop repeated and collinear vertices (marching squares gives many along straight edges)."""
    keep = []
    n = len(poly)
    for i in range(n):
        p0, p1, p2 = poly[i - 1], poly[i], poly[(i + 1) % n]
        if np.hypot(*(p1 - p0)) < tol:
            continue
        cross = (p1[0] - p0[0]) * (p2[1] - p1[1]) - (p1[1] - p0[1]) * (p2[0] - p1[0])
        if abs(cross) > tol * max(np.hypot(*(p2 - p0)), tol):
            keep.append(p1)
    return np.array(keep) if len(keep) >= 3 else poly


def _area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def region_polygon(a_vals: np.ndarray, b_vals: np.ndarray, stable: np.ndarray, level: float = 0.75) -> np.ndarray:
    """Boundary of the stable region around the origin from a grid stable[ia, ib] on axes a_vals x b_vals.

    The iso-line ``level`` of the 0/1 stability field (marching squares, contourpy) is taken: with 0.75 the
    boundary runs a quarter of the way from the outermost stable points towards their unstable neighbours
    (slightly optimistic against the sampling, not a full half cell). The closed line that encloses the origin
    and has the largest area is returned (holes are ignored). Commands in it are stable to grid resolution.
    """
    import contourpy
    a_vals, b_vals = np.asarray(a_vals, float), np.asarray(b_vals, float)
    da, db = a_vals[1] - a_vals[0], b_vals[1] - b_vals[0]
    ap = np.concatenate([[a_vals[0] - da], a_vals, [a_vals[-1] + da]])
    bp = np.concatenate([[b_vals[0] - db], b_vals, [b_vals[-1] + db]])
    z = np.zeros((len(ap), len(bp)))
    z[1:-1, 1:-1] = np.asarray(stable, float)
    gen = contourpy.contour_generator(ap, bp, z.T, line_type='Separate')
    best, best_area = None, -1.0
    for line in gen.lines(level):
        poly = np.asarray(line, float)
        if len(poly) > 1 and np.allclose(poly[0], poly[-1]):
            poly = poly[:-1]
        if len(poly) < 3 or not points_in_polygon(np.zeros((1, 2)), poly)[0]:
            continue
        ar = _area(poly)
        if ar > best_area:
            best, best_area = poly, ar
    if best is None:
        # origin not stable (should not happen: standing still is stable): a tiny box around it
        e = 0.25
        return np.array([[-e * da, -e * db], [e * da, -e * db], [e * da, e * db], [-e * da, e * db]])
    return _simplify(best)


def make_metadata(grid: dict, duration_s: float, dt_s: float, **extra) -> dict:
    md = {'generator': 'crawler-gait-sim sweep', 'date': datetime.date.today().isoformat(),
          'duration_s': float(duration_s), 'dt_s': float(dt_s), 'grid': grid}
    md.update(extra)
    return md


# ---------------------------------------------------------------------- leg sets without a sweep of their own
def ray_directions(plane: str, n_rays: int) -> np.ndarray:
    """(n_rays, 3) unit-scale command directions in one plane, evenly spaced in angle after scaling wz by
    0.1 m/s per 30 deg/s (the sweep grid's aspect), so linear and turning commands are sampled alike."""
    i, j = PLANE_AXES[plane]
    scale = np.array([0.1, 0.1, np.deg2rad(30.0)])
    ang = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    d = np.zeros((n_rays, 3))
    d[:, i] = np.cos(ang) * scale[i]
    d[:, j] = np.sin(ang) * scale[j]
    return d


def conservative_envelope(parts: Sequence['VelocityEnvelope'], lost: Sequence[str], scale: float = 0.5,
                          n_rays: int = 24, radii: dict | None = None,
                          metadata: dict | None = None) -> 'VelocityEnvelope':
    """A star polygon per plane inside every envelope of ``parts`` (e.g. the single-loss envelopes of the lost
    legs), shrunk by ``scale``: on each of ``n_rays`` rays the smallest feasible length of the parts times
    ``scale``. Losing more legs never enlarges the feasible set, so this is an upper bound made conservative
    by ``scale``; ``radii`` ({plane: (n_rays,) lengths, in units of ray_directions}) overrides it (e.g. after a
    gait-simulator check shortened some rays)."""
    polys = {}
    for p in PLANES:
        d = ray_directions(p, n_rays)
        if radii is not None and p in radii:
            r = np.asarray(radii[p], float)
        else:
            r = scale * np.array([min(e.ray_limit(di, s_max=2.0) for e in parts) for di in d])
        i, j = PLANE_AXES[p]
        polys[p] = np.stack([r * d[:, i], r * d[:, j]], 1)
    md = {'generator': 'conservative_envelope', 'date': datetime.date.today().isoformat(),
          'parts': [config_name(e.lost) for e in parts], 'scale': float(scale), 'rays_per_plane': int(n_rays)}
    md.update(metadata or {})
    return VelocityEnvelope(polys, tuple(l for l in LEGS if l in set(lost)), md)
