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

    # ------------------------------------------------------------------ io
    @classmethod
    def load(cls, lost: Sequence[str] = (), directory=None) -> 'VelocityEnvelope':
        """Envelope for this set of lost legs; falls back to 'none' (with a warning) when no file exists."""
        d = Path(directory) if directory else envelope_dir()
        name = config_name(lost)
        path = d / f'{name}.yaml'
        if not path.is_file():
            fallback = d / 'none.yaml'
            if not fallback.is_file():
                raise FileNotFoundError(f'no envelope file {path} and no fallback {fallback}: run '
                                        f'`crawler-gait-sim sweep`')
            warnings.warn(f'no velocity envelope for lost legs {name!r} in {d}; using the intact one (none)',
                          RuntimeWarning, stacklevel=2)
            env = cls.from_file(fallback)
            env.lost = tuple(lost)
            return env
        return cls.from_file(path)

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
        header = ('# Feasible velocity envelope (stable gait coordination, thesis Fig. 4.6 / 5.4 / 5.5).\n'
                  '# Generated by `crawler-gait-sim sweep`; do not edit by hand. Polygons: [a, b] vertices,\n'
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

    def _inside_along(self, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        pts = s[:, None] * c[None, :]
        inside = np.ones(len(s), bool)
        for p, (i, j) in PLANE_AXES.items():
            inside &= points_in_polygon(pts[:, [i, j]], self.polygons[p])
        return inside

    def _ray_limit(self, c: np.ndarray, s_max: float = 1.0, samples: int = 400) -> float:
        """Largest s <= s_max such that the whole segment 0 -> s c is inside (to 1e-4 relative)."""
        s = np.linspace(0.0, s_max, samples + 1)[1:]
        inside = self._inside_along(c, s)
        if inside.all():
            return s_max
        k = int(np.flatnonzero(~inside)[0])
        lo = s[k - 1] if k > 0 else 0.0
        hi = s[k]
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            if self._inside_along(c, np.array([mid]))[0]:
                lo = mid
            else:
                hi = mid
        return float(lo)

    def scale_into(self, vx: float, vy: float, wz: float):
        """The command scaled towards zero (direction kept) by the least amount that puts it inside
        (along a segment from the origin that stays inside)."""
        c = np.array([vx, vy, wz], float)
        if not np.all(np.isfinite(c)):
            return 0.0, 0.0, 0.0
        if self.contains(*c):
            return float(c[0]), float(c[1]), float(c[2])
        s = self._ray_limit(c)
        return float(s * c[0]), float(s * c[1]), float(s * c[2])

    def extremes(self) -> dict:
        """Largest feasible speeds along the axes (from the polygons), for summaries and the README."""
        def ray(axis, sign):
            c = np.zeros(3)
            c[axis] = sign
            return round(self._ray_limit(c, s_max=2.0, samples=2000), 5)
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
