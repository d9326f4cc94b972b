"""Terrains of the emulator (flat, step up/down, slope, gravel heightfield) as static PyBullet bodies.

World frame: z up, the ground under the start position at z = 0 (except gravel, whose mean is 0). ``distance_m``
is measured along +x from the world origin; the robot starts at (start_x_m, start_y_m).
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
                thick = 0.05
                pre = 0.05 if a > 0 else 0.0   # downhill: an extension would poke up through the flat part
                length = size
                u = np.array([math.cos(a), 0.0, math.sin(a)])       # along the slope
                n = np.array([-math.sin(a), 0.0, math.cos(a)])      # top-face normal
                start = np.array([d, 0.0, 0.0]) - pre * u
                centre = start + (length / 2) * u - (thick / 2) * n
                orn = p.getQuaternionFromEuler((0.0, -a, 0.0))
                self.bodies.append(_static_box(cid, (length / 2, size / 2, thick / 2), tuple(centre), orn))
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
