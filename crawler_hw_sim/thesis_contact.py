"""The thesis' contact model (sec. 3.5) in PyBullet: only the feet touch the ground, and a stance foot outside the
friction cone slides with the first-order velocity of eq. 3.23 instead of Coulomb sliding.

Sec. 3.5 (simplified dynamics model): at touch-down "the coordinates of the contact point are stored"; the foot
stays there until "the normal component of the reaction force ... is smaller than zero" (lift-off); "if the
tangential leg force is larger than the friction force, a sliding-velocity vector is computed according to (3.23).
This velocity vector is integrated and the resulting position increment is added to the coordinates of the ground
contact point":

    v_slip = v_slip_nom (|f_t| - mu |f_n|) / |f_t|^2 f_t        (eq. 3.23, v_slip_nom = 1 m/s, mu = 0.8, App. A)

Here (``contact_model: thesis``):

* the terrain collides with the foot spheres only (collision filter off between every other robot link and each
  terrain body): legs and body pass through step edges as the thesis' massless-leg model does;
* the foot-terrain contact is frictionless (it carries the normal load), and a point-to-point constraint holds the
  foot centre at the stored contact point (it carries the tangential load, and a part of the normal load);
* each step the leg force on the ground (minus the constraint force plus the contact normal force) is split into
  f_n along the contact normal and f_t; outside the cone the contact point moves by v_slip dt (eq. 3.23, f_t the
  tangential leg force on the ground, so the foot slides the way the leg pushes);
* the contact point is released (lift-off) when the total normal force pulls (f_n < 0) or the foot sphere no
  longer touches the terrain (it slid off an edge); a new one is stored at the next touch-down.

``contact_model: feet_only`` applies the first point alone (Coulomb friction kept), to tell the effects of the
two assumptions apart.

What PyBullet does not allow: the legs keep their link masses (a massless link is a fixed base in Bullet), and
during the slip the excess tangential force is not cut to mu f_n within the step: the leg springs relax it as the
contact point moves (at v_slip_nom = 1 m/s within a few ms).
"""
import numpy as np
import pybullet as p


def feet_only_collision(cid, body, foot_links, terrain_bodies):
    """Collision filter off between every robot link but the feet and each terrain body (sec. 3.5: only the feet
    touch the ground)."""
    n_links = p.getNumJoints(body, physicsClientId=cid)
    for tb in terrain_bodies:
        for link in range(-1, n_links):
            if link not in foot_links:
                p.setCollisionFilterPair(tb, body, -1, link, 0, physicsClientId=cid)


class SlipLawContacts:
    """Feet-only collision and the eq. 3.23 slip law for the feet of one robot body (see the module docstring).

    ``step()`` after every ``stepSimulation``: stores, moves and releases the contact points. ``anchored`` (6,)
    bool tells which feet are held; ``slip_speed_mps`` (6,) the last slip speed of each.
    """

    def __init__(self, cid, body, foot_links, terrain_bodies, mu, v_slip_nom_mps, dt_s):
        self.cid, self.body, self.feet = cid, body, list(foot_links)
        self.terrain = set(terrain_bodies)
        self.mu, self.v_nom, self.dt = float(mu), float(v_slip_nom_mps), float(dt_s)
        feet_only_collision(cid, body, self.feet, self.terrain)
        for f in self.feet:     # the contact carries the normal load only; the constraint the tangential
            p.changeDynamics(body, f, lateralFriction=0.0, physicsClientId=cid)
        self._link_to_leg = {f: i for i, f in enumerate(self.feet)}
        self.constraint = [None] * len(self.feet)
        self.anchor = np.zeros((len(self.feet), 3))
        self.slip_speed_mps = np.zeros(len(self.feet))
        self.slip_events = 0

    @property
    def anchored(self) -> np.ndarray:
        return np.array([c is not None for c in self.constraint])

    def _contacts(self):
        """Per foot: (summed normal force on the foot, mean contact normal on the foot) or None."""
        out = [None] * len(self.feet)
        for c in p.getContactPoints(bodyA=self.body, physicsClientId=self.cid):
            i = self._link_to_leg.get(c[3])
            if i is None or c[2] not in self.terrain:
                continue
            n = np.asarray(c[7], float)        # contactNormalOnB: from the terrain (B) towards the foot (A)
            fn = float(c[9])
            if out[i] is None:
                out[i] = [fn, n * max(fn, 1e-9)]
            else:
                out[i][0] += fn
                out[i][1] += n * max(fn, 1e-9)
        for i, o in enumerate(out):
            if o is not None:
                nn = np.linalg.norm(o[1])
                o[1] = o[1] / nn if nn > 0 else np.array([0.0, 0.0, 1.0])
        return out

    def step(self):
        contacts = self._contacts()
        pos = None
        for i, link in enumerate(self.feet):
            c = self.constraint[i]
            touch = contacts[i]
            if c is None:
                self.slip_speed_mps[i] = 0.0
                if touch is not None and touch[0] > 0.0:       # touch-down: store the contact point
                    if pos is None:
                        pos = [s[4] for s in p.getLinkStates(self.body, self.feet, physicsClientId=self.cid)]
                    self.anchor[i] = pos[i]
                    self.constraint[i] = p.createConstraint(
                        self.body, link, -1, -1, p.JOINT_POINT2POINT, (0, 0, 0), (0, 0, 0), tuple(pos[i]),
                        physicsClientId=self.cid)
                    p.changeConstraint(self.constraint[i], maxForce=1e4, physicsClientId=self.cid)
                continue
            # getConstraintState: the constraint's force with the sign that makes it minus the force on the foot
            # (measured: a standing robot reads -z), i.e. the force the foot exerts on the contact point
            f_con = np.asarray(p.getConstraintState(c, physicsClientId=self.cid)[:3], float)
            if touch is None:
                self._release(i)
                continue
            fn_contact, n = touch
            f_leg = f_con - fn_contact * n      # leg force on the ground (constraint part + contact part)
            fn = -float(f_leg @ n)              # normal load the ground carries (> 0: pressing)
            if fn < 0.0:                        # lift-off: the ground would pull on the leg
                self._release(i)
                continue
            ft = f_leg + fn * n                 # tangential part of the leg force on the ground
            ft_norm = float(np.linalg.norm(ft))
            excess = ft_norm - self.mu * fn
            if excess > 0.0 and ft_norm > 1e-9:
                v = self.v_nom * excess / ft_norm ** 2 * ft      # eq. 3.23
                self.anchor[i] += v * self.dt
                self.slip_speed_mps[i] = float(np.linalg.norm(v))
                self.slip_events += 1
                p.changeConstraint(c, jointChildPivot=tuple(self.anchor[i]), maxForce=1e4,
                                   physicsClientId=self.cid)
            else:
                self.slip_speed_mps[i] = 0.0

    def _release(self, i):
        p.removeConstraint(self.constraint[i], physicsClientId=self.cid)
        self.constraint[i] = None
        self.slip_speed_mps[i] = 0.0
