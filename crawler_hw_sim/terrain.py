"""Terrains of the emulator (flat, step up/down, slope, gravel heightfield, the Fig. 6.12 course) as static
PyBullet bodies.

World frame: z up, the ground under the start position at z = 0 (except gravel, whose mean is 0). ``distance_m``
is measured along +x from the world origin; the robot starts at (start_x_m, start_y_m).

``fig6_12_course``: the mixed course of the thesis' last odometry experiment (sec. 6.3.5, Fig. 6.12): "the robot
walks uphill along a short 15 deg slope, moves sideways, and turns 90 deg to the left on top of a plateau. Then it
crosses a 5 cm edge and walks up a second 15 deg slope onto a second plateau". The thesis gives no dimensions;
``COURSE_FIG6_12`` holds the ones used here (see ``course_layout``). Keys: ``distance_m`` = foot of the first
slope along +x, ``angle_deg`` = both slopes, ``height_m`` = the edge (negative: a drop, as in the thesis, where the
edge is "a downward step"). After the left turn the robot walks along +y: the edge, the second slope and the second
plateau follow one another along +y on top of the first plateau's level.
"""
import math

import numpy as np
import pybullet as p

from .config import SPEC_BY_NAME, TERRAIN_KEYS, TERRAIN_TYPES, check_value


def resolve_terrain(terrain: dict = None, params: dict = None) -> dict:
    """Complete terrain dict {'type', 'height_m', ...}: keys of ``terrain`` over the ``terrain.*`` params.

    Unknown keys raise ValueError naming the key.
    """
    params = params or {}
    out = {k: params.get(f'terrain.{k}', SPEC_BY_NAME[f'terrain.{k}'].default) for k in TERRAIN_KEYS}
    if terrain is not None:
        if not isinstance(terrain, dict):
            raise ValueError(f'terrain must be a dict like {{"type": "flat"}}, got {terrain!r}')
        for k, v in terrain.items():
            if k not in TERRAIN_KEYS:
                raise ValueError(f'unknown terrain key {k!r}; known: {", ".join(TERRAIN_KEYS)}')
            out[k] = v
    for k in TERRAIN_KEYS:
        out[k] = check_value(f'terrain.{k}', out[k])
    if out['type'] not in TERRAIN_TYPES:
        raise ValueError(f'terrain type {out["type"]!r}: expected one of {TERRAIN_TYPES}')
    return out


def _static_box(cid, half, pos, orn=(0, 0, 0, 1), rgba=(0.6, 0.6, 0.55, 1)):
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=cid)
    return p.createMultiBody(0, col, vis, basePosition=pos, baseOrientation=orn, physicsClientId=cid)


def _step_face(cid, h, d, run, size):
    """Slab whose top face is the slanted step face from (d - run, 0) to (d, h) (h < 0: down).

    The slab ends exactly at the upper corner, where its end face (normal to the slope) runs down into the
    upper-level box: no lip and no gap at the upper edge. At the lower corner it continues below the lower level,
    so no gap opens at the foot either (the same trick as the slope terrain).
    """
    a = math.atan2(abs(h), run)
    thick = 0.05
    pre = 0.05
    length = math.hypot(run, h)
    if h > 0:   # upper corner at (d, h); the slab runs downhill along -x from there
        top = np.array([d, 0.0, h])
        e = np.array([-math.cos(a), 0.0, -math.sin(a)])    # from the upper corner down the face
        n = np.array([-math.sin(a), 0.0, math.cos(a)])     # top-face normal
        orn = p.getQuaternionFromEuler((0.0, -a, 0.0))
    else:       # upper corner at (d - run, 0); the slab runs downhill along +x
        top = np.array([d - run, 0.0, 0.0])
        e = np.array([math.cos(a), 0.0, -math.sin(a)])
        n = np.array([math.sin(a), 0.0, math.cos(a)])
        orn = p.getQuaternionFromEuler((0.0, a, 0.0))
    centre = top + e * (length + pre) / 2 - n * thick / 2
    return _static_box(cid, ((length + pre) / 2, size / 2, thick / 2), tuple(centre), orn)


# Fig. 6.12 course dimensions (m): rise of each slope, the first plateau's extent along +x beyond the first slope,
# where the edge lies along +y (from the start), the lower level's length along +y before the second slope, the
# second plateau's length, and the half-width of everything along the axis across the walking direction.
COURSE_FIG6_12 = {'slope_rise_m': 0.08, 'plateau_length_x_m': 1.2, 'edge_y_m': 0.6, 'lower_length_y_m': 0.45,
                  'plateau2_length_y_m': 1.0, 'half_width_m': 1.5}


def course_layout(spec: dict) -> dict:
    """Key coordinates of the ``fig6_12_course`` terrain: x_top1 (end of slope 1 = start of plateau 1), h1
    (plateau 1), y_edge, h_lower (below the edge), y_slope2, y_top2 (start of plateau 2), h2, x_end, the course's
    extent y_min..y_max across the first slope, and run (horizontal length of each slope)."""
    c = COURSE_FIG6_12
    tan_a = math.tan(math.radians(spec['angle_deg']))
    run = c['slope_rise_m'] / tan_a
    x_top1 = spec['distance_m'] + run
    h1 = c['slope_rise_m']
    h_lower = h1 + spec['height_m']
    y_slope2 = c['edge_y_m'] + c['lower_length_y_m']
    return {'x_top1': x_top1, 'h1': h1, 'y_edge': c['edge_y_m'], 'h_lower': h_lower, 'y_slope2': y_slope2,
            'y_top2': y_slope2 + run, 'h2': h_lower + c['slope_rise_m'],
            'x_end': x_top1 + c['plateau_length_x_m'], 'run': run, 'y_min': -c['half_width_m'],
            'y_max': y_slope2 + run + c['plateau2_length_y_m']}


def _incline(cid, start, axis, a, length, width, pre=0.05, thick=0.05):
    """Thin box whose top face is the plane rising at angle ``a`` along +``axis`` ('x' or 'y') from the point
    ``start`` (its lower edge); it begins ``pre`` before that edge, below the lower level, so no gap or lip forms at
    the kink."""
    if axis == 'x':
        u = np.array([math.cos(a), 0.0, math.sin(a)])
        n = np.array([-math.sin(a), 0.0, math.cos(a)])
        orn = p.getQuaternionFromEuler((0.0, -a, 0.0))
        half = (length / 2, width / 2, thick / 2)
    else:
        u = np.array([0.0, math.cos(a), math.sin(a)])
        n = np.array([0.0, -math.sin(a), math.cos(a)])
        orn = p.getQuaternionFromEuler((a, 0.0, 0.0))
        half = (width / 2, length / 2, thick / 2)
    centre = np.asarray(start, float) - pre * u + (length / 2) * u - (thick / 2) * n
    return _static_box(cid, half, tuple(centre), orn)


def _level(cid, x0, x1, y0, y1, top, bottom=-0.01):
    """Box from ``bottom`` up to the level ``top`` over [x0, x1] x [y0, y1]."""
    return _static_box(cid, ((x1 - x0) / 2, (y1 - y0) / 2, (top - bottom) / 2),
                       ((x0 + x1) / 2, (y0 + y1) / 2, (top + bottom) / 2))


def _plane(cid, z):
    col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    return p.createMultiBody(0, col, -1, basePosition=(0, 0, z), physicsClientId=cid)


class Terrain:
    """Builds the bodies in the physics client ``cid``; ``height_at(x, y)`` gives the ground height.

    ``friction`` is the contact friction coefficient the robot's links carry (the emulator sets them to it);
    the terrain surfaces are frictionless multipliers (1.0) so that every contact has exactly that coefficient.
    """

    def __init__(self, cid: int, spec: dict, friction: float):
        self.spec = dict(spec)
        self.bodies = []
        t = spec['type']
        size = spec['size_m']
        d = spec['distance_m']
        self._hf = None
        if t == 'flat':
            self.bodies.append(_plane(cid, 0.0))
        elif t == 'step':
            h = spec['height_m']
            # The upper level is a box; the lower level is the plane. Step up: upper level beyond the edge;
            # step down: upper level (z = 0) up to the edge, plane at z = h beyond it. A slanted face (angle
            # < 90 deg) spans the run |h| / tan(angle) before distance_m and is its own slab (see _step_face).
            self.bodies.append(_plane(cid, min(0.0, h)))
            if abs(h) > 1e-6:
                run = self.face_run_m()
                top = max(0.0, h)
                half = (size / 2, size / 2, abs(h) / 2)
                cx = d + size / 2 if h > 0 else d - run - size / 2
                self.bodies.append(_static_box(cid, half, (cx, 0.0, top - abs(h) / 2)))
                if run > 0.0:
                    self.bodies.append(_step_face(cid, h, d, run, size))
        elif t == 'slope':
            a = math.radians(spec['angle_deg'])
            self.bodies.append(_plane(cid, 0.0))
            if abs(a) > 1e-6:
                # A long thin box whose top face is the inclined plane through the edge (d, 0, 0). It starts a
                # little before the edge, below z = 0, so no gap or lip forms at the kink.
                pre = 0.05 if a > 0 else 0.0   # downhill: an extension would poke up through the flat part
                self.bodies.append(_incline(cid, (d, 0.0, 0.0), 'x', a, size, size, pre=pre))
                if a < 0:   # downhill: the plane must not cover the slope beyond the edge
                    p.removeBody(self.bodies.pop(0), physicsClientId=cid)
                    self.bodies.insert(0, _static_box(cid, (size / 2, size / 2, 0.05),
                                                      (d - size / 2, 0.0, -0.05)))
        elif t == 'gravel':
            cell = spec['cell_size_m']
            n = int(round(size / cell)) | 1          # odd: a cell centre at the origin
            rng = np.random.default_rng(int(spec['seed']))
            amp = spec['amplitude_m']
            heights = rng.uniform(-amp, amp, size=(n, n))
            self._hf = (heights, cell, n)
            col = p.createCollisionShape(p.GEOM_HEIGHTFIELD, meshScale=[cell, cell, 1.0],
                                         heightfieldTextureScaling=(n - 1) / 2,
                                         heightfieldData=heights.ravel(order='C').tolist(),
                                         numHeightfieldRows=n, numHeightfieldColumns=n, physicsClientId=cid)
            # PyBullet centres the heightfield vertically on (min + max) / 2: shift it back to the true heights.
            z0 = (heights.max() + heights.min()) / 2
            body = p.createMultiBody(0, col, -1, basePosition=(0, 0, z0), physicsClientId=cid)
            p.changeVisualShape(body, -1, rgbaColor=(0.55, 0.5, 0.45, 1), physicsClientId=cid)
            self.bodies.append(body)
        elif t == 'fig6_12_course':
            c = course_layout(spec)
            a = math.radians(spec['angle_deg'])
            self.bodies.append(_plane(cid, 0.0))
            # slope 1 along +x, across the whole course (y_min..y_max)
            self.bodies.append(_incline(cid, (d, (c['y_min'] + c['y_max']) / 2, 0.0), 'x', a,
                                        c['run'] / math.cos(a) + 0.05, c['y_max'] - c['y_min']))
            self.bodies.append(_level(cid, c['x_top1'], c['x_end'], c['y_min'], c['y_edge'], c['h1']))
            # beyond the edge (+y): the lower level, slope 2 along +y, plateau 2
            self.bodies.append(_level(cid, c['x_top1'], c['x_end'], c['y_edge'], c['y_slope2'] + 0.05,
                                      c['h_lower']))
            self.bodies.append(_incline(cid, ((c['x_top1'] + c['x_end']) / 2, c['y_slope2'], c['h_lower']), 'y',
                                        a, c['run'] / math.cos(a) + 0.05, c['x_end'] - c['x_top1']))
            self.bodies.append(_level(cid, c['x_top1'], c['x_end'], c['y_top2'], c['y_max'], c['h2']))
        else:  # resolve_terrain guards this
            raise ValueError(f'unknown terrain type {t!r}')
        # Bullet combines the coefficients of two touching bodies as their PRODUCT. The emulator gives the
        # robot's links the contact friction of robot.yaml (``friction``, thesis mu = 0.8); a terrain with the same
        # value made every contact mu^2 = 0.64 (feet slid on a 35 deg face that mu = 0.8 holds). The terrain
        # surfaces are 1.0, so each foot contact has exactly ``friction``.
        self.friction = float(friction)
        for b in self.bodies:
            p.changeDynamics(b, -1, lateralFriction=1.0, physicsClientId=cid)

    def face_run_m(self) -> float:
        """Horizontal length of the step face (0 for a vertical face or another terrain)."""
        s = self.spec
        if s['type'] != 'step' or abs(s['height_m']) <= 1e-6 or s['face_angle_deg'] >= 90.0 - 1e-9:
            return 0.0
        return abs(s['height_m']) / math.tan(math.radians(s['face_angle_deg']))

    def height_at(self, x: float, y: float) -> float:
        """Ground height below (x, y) (nearest heightfield vertex for gravel)."""
        s = self.spec
        t = s['type']
        if t == 'step':
            h, d = s['height_m'], s['distance_m']
            run = self.face_run_m()
            if run > 0.0 and d - run <= x < d:
                return h * (x - (d - run)) / run
            return h if x >= d else 0.0
        if t == 'slope':
            return math.tan(math.radians(s['angle_deg'])) * max(0.0, x - s['distance_m'])
        if t == 'fig6_12_course':
            c = course_layout(s)
            tan_a = math.tan(math.radians(s['angle_deg']))
            if x >= c['x_end'] or not c['y_min'] <= y < c['y_max']:
                return 0.0
            if x < c['x_top1']:
                return tan_a * max(0.0, x - s['distance_m'])
            if y < c['y_edge']:
                return c['h1']
            if y >= c['y_top2']:
                return c['h2']
            return c['h_lower'] + tan_a * max(0.0, y - c['y_slope2'])
        if t == 'gravel':
            heights, cell, n = self._hf
            # heightfield row index runs along y, column along x, centred on the origin
            i = int(round(y / cell + (n - 1) / 2))
            j = int(round(x / cell + (n - 1) / 2))
            if 0 <= i < n and 0 <= j < n:
                return float(heights[i, j])
            return 0.0
        return 0.0

    def max_height_near(self, x: float, y: float, radius: float) -> float:
        """Highest ground point within ``radius`` of (x, y) (spawn clearance)."""
        pts = [(x + dx, y + dy) for dx in (-radius, 0.0, radius) for dy in (-radius, 0.0, radius)]
        h = max(self.height_at(px, py) for px, py in pts)
        if self.spec['type'] == 'gravel':
            h = max(h, float(self.spec['amplitude_m']))
        return h


def course_completed(spec: dict, position) -> bool:
    """``fig6_12_course``: the body centre ``position`` (x, y, z) is on the second plateau, 0.2 m beyond the top of
    the second slope (the whole robot, hind feet ~0.17 m behind the centre, is up)."""
    c = course_layout(resolve_terrain(spec))
    x, y = float(position[0]), float(position[1])
    return bool(c['x_top1'] <= x < c['x_end'] and y > c['y_top2'] + 0.2)
