"""Feasible velocity envelopes (thesis Fig. 4.6, 5.4, 5.5): load, query, and build them from sweep results.

One YAML file per leg configuration in ``params/envelopes/`` (``none.yaml``, ``L1.yaml`` ... ``R3.yaml``),
written by ``crawler-gait-sim sweep``. Each holds a polygon per command plane -- ``vx_vy`` (m/s, m/s),
``vx_wz`` (m/s, rad/s), ``vy_wz`` (m/s, rad/s) -- as a list of [a, b] vertices. The polygons are star-shaped
around the origin (built ray by ray from the stable grid points, conservatively: the last stable sample of
each ray), so scaling a command towards zero always ends up inside.

A command (vx, vy, wz) is inside the envelope when each of its three plane projections is inside the plane's
polygon (the sweeps map the three planes, not the full 3-D volume).
"""
import datetime
import warnings
from pathlib import Path
from typing import Dict, Iterable, Optional, Sequence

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

    def scale_into(self, vx: float, vy: float, wz: float, iterations: int = 30):
        """The command scaled towards zero (direction kept) by the least amount that puts it inside."""
        c = np.array([vx, vy, wz], float)
        if not np.all(np.isfinite(c)):
            return 0.0, 0.0, 0.0
        if self.contains(*c):
            return float(c[0]), float(c[1]), float(c[2])
        lo, hi = 0.0, 1.0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if self.contains(*(mid * c)):
                lo = mid
            else:
                hi = mid
        s = lo
        return float(s * c[0]), float(s * c[1]), float(s * c[2])

    def extremes(self) -> dict:
        """Largest feasible speeds along the axes (from the polygons), for summaries and the README."""
        def ray(plane, direction):
            poly = self.polygons[plane]
            d = np.asarray(direction, float)
            lo, hi = 0.0, 10.0
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if points_in_polygon((mid * d)[None], poly)[0]:
                    lo = mid
                else:
                    hi = mid
            return round(lo, 5)
        return {'vx_forward_m_s': ray('vx_vy', (1, 0)), 'vx_backward_m_s': ray('vx_vy', (-1, 0)),
                'vy_left_m_s': ray('vx_vy', (0, 1)), 'vy_right_m_s': ray('vx_vy', (0, -1)),
                'wz_left_rad_s': ray('vx_wz', (0, 1)), 'wz_right_rad_s': ray('vx_wz', (0, -1))}

    def mirrored(self) -> 'VelocityEnvelope':
        """Left/right mirror image (vy -> -vy, wz -> -wz): the envelope of the mirrored leg configuration."""
        flip = {'vx_vy': (1, -1), 'vx_wz': (1, -1), 'vy_wz': (-1, -1)}
        polys = {p: self.polygons[p] * np.array(flip[p]) for p in PLANES}
        lost = tuple(('R' if l[0] == 'L' else 'L') + l[1] for l in self.lost)
        md = dict(self.metadata)
        md['mirrored_from'] = config_name(self.lost)
        return VelocityEnvelope(polys, lost, md)


# ---------------------------------------------------------------------- construction from a stability grid
def star_polygon(a_vals: np.ndarray, b_vals: np.ndarray, stable: np.ndarray, n_rays: int = 72,
                 substeps: int = 4) -> np.ndarray:
    """Star-shaped polygon around the origin from a stability grid stable[ia, ib] on axes a_vals x b_vals.

    Along each ray (angles uniform in axis-normalised coordinates) the radius grows in quarter-cell steps while
    the nearest grid point is stable and inside the grid; the last such sample is the vertex.
    """
    a_vals, b_vals = np.asarray(a_vals, float), np.asarray(b_vals, float)
    sa = max(abs(a_vals).max(), 1e-12)
    sb = max(abs(b_vals).max(), 1e-12)
    da = np.min(np.diff(a_vals)) / sa
    db = np.min(np.diff(b_vals)) / sb
    step = min(da, db) / substeps
    radii = np.arange(0.0, 1.5 + step, step)
    verts = []
    for th in np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False):
        ua, ub = np.cos(th), np.sin(th)
        last = 0.0
        for r in radii:
            a, b = r * ua * sa, r * ub * sb
            if a < a_vals[0] - 1e-12 or a > a_vals[-1] + 1e-12 or b < b_vals[0] - 1e-12 or b > b_vals[-1] + 1e-12:
                break
            ia = int(np.argmin(np.abs(a_vals - a)))
            ib = int(np.argmin(np.abs(b_vals - b)))
            if not stable[ia, ib]:
                break
            last = r
        verts.append((last * ua * sa, last * ub * sb))
    return np.array(verts)


def make_metadata(grid: dict, duration_s: float, dt_s: float, **extra) -> dict:
    md = {'generator': 'crawler-gait-sim sweep', 'date': datetime.date.today().isoformat(),
          'duration_s': float(duration_s), 'dt_s': float(dt_s), 'grid': grid}
    md.update(extra)
    return md
