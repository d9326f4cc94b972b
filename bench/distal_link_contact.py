"""Which part of a leg touches the floor while the odometry takes it for a stance foot: a course log replayed
pose by pose in the emulator's PyBullet world (ground truth, for measurement only).

    python bench/distal_link_contact.py DIR/limp_leg_1 --leg L3 [--samples 300] [--params JSON]

For the samples after ``--after-s`` in three classes of the leg (in the fit without ground-truth foot contact,
in the fit with it, neither) it reports the median gap to the floor of the leg's distal link and of its foot
sphere, the distal link's inclination (the estimator's ``contact.flat_distal_links`` angle, ground-truth
attitude) and the foot force f_z from the joint torques. Measured on limp_leg_1 (suite b87), L3 in the fit
without foot contact: distal link -0.01 mm (touching), foot sphere +0.75 mm, link 14 deg below horizontal.
The emulator's URDF cylinders become convex hulls with PyBullet's 1 mm collision margin, so the 8 mm link is
9 mm thick there and its end's rim reaches below the 8 mm foot sphere once the link is flatter than 27 deg.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None):
    import pybullet as p
    from scipy.spatial.transform import Rotation

    from crawler_description.model import LEGS, default_model
    from crawler_hw_sim.emulator import Emulator
    from crawler_odometry.evaluation import run_estimator
    from crawler_odometry.kernel import LegKernel

    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('course', type=Path)
    ap.add_argument('--leg', default='L3', choices=LEGS)
    ap.add_argument('--samples', type=int, default=300, help='per class, drawn at random')
    ap.add_argument('--after-s', type=float, default=5.5, help='only samples after this time (the fault)')
    ap.add_argument('--params', default=None, help='odometry parameter overrides (JSON)')
    a = ap.parse_args(argv)
    log = dict(np.load(a.course / 'log.npz'))
    course = json.loads((a.course / 'course.json').read_text())
    leg = LEGS.index(a.leg)
    run = run_estimator(log, params=json.loads(a.params) if a.params else None)
    t = log['t']
    n = len(t)
    model = default_model()
    emu = Emulator(model=model, terrain=course.get('terrain'))
    emu.reset()
    cid, body = emu.client_id, emu.body
    joint, link = {}, {}
    for i in range(p.getNumJoints(body, physicsClientId=cid)):
        info = p.getJointInfo(body, i, physicsClientId=cid)
        joint[info[1].decode()], link[info[12].decode()] = i, i
    k_drive = float(emu.params['drive_stiffness_nm_per_rad'])
    q = log['position'].reshape(n, 6, 3)
    tau = log['effort'].reshape(n, 6, 3)
    q_link = q - tau / k_drive if k_drive > 0 else q            # the log holds the motor-side angles
    kern = LegKernel(model, None)
    up_body = Rotation.from_quat(log['gt_quaternion_xyzw']).inv().apply([0.0, 0.0, 1.0])   # world up, base_link
    fit, touching = run['contact'][:, leg], log['contact_gt'][:, leg] > 0.5
    after = t > a.after_s
    classes = {'fit, foot off the floor': after & fit & ~touching, 'fit, foot on the floor': after & fit & touching,
               'neither': after & ~fit & ~touching}
    rng = np.random.default_rng(0)

    def gap(k, name):
        p.resetBasePositionAndOrientation(body, log['gt_position'][k], log['gt_quaternion_xyzw'][k],
                                          physicsClientId=cid)
        for li, lg in enumerate(LEGS):
            for j in range(3):
                p.resetJointState(body, joint[f'{lg}_j{j + 1}'], q_link[k, li, j], physicsClientId=cid)
            p.resetJointState(body, joint[f'{lg}_j4'], q_link[k, li, 2], physicsClientId=cid)
        d = [c[8] for tb in emu.terrain.bodies
             for c in p.getClosestPoints(body, tb, 0.02, linkIndexA=link[f'{a.leg}_{name}'], physicsClientId=cid)]
        return min(d, default=0.02)

    print(f'{a.course.name}, leg {a.leg}: {after.sum()} samples after {a.after_s} s')
    for label, mask in classes.items():
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            continue
        ks = rng.choice(idx, size=min(a.samples, len(idx)), replace=False)
        link_gap = np.array([gap(k, 'link4') for k in ks])
        foot_gap = np.array([gap(k, 'foot') for k in ks])
        incl, fz = [], []
        for k in ks:
            kern.compute_arrays(np.ascontiguousarray(q[k]), np.ascontiguousarray(tau[k]))
            fz.append(kern.forces[leg, 2])
            C = q[k, leg, 1] + 2.0 * q[k, leg, 2]
            d0 = np.array([np.cos(q[k, leg, 0]) * np.cos(C), np.sin(q[k, leg, 0]) * np.cos(C), np.sin(C)])
            incl.append(np.degrees(np.arcsin(np.clip(up_body[k] @ (model.geometry.frame0_to_body[leg] @ d0),
                                                     -1.0, 1.0))))
        print(f'  {label:24s} {len(idx):6d} samples ({100 * len(idx) / after.sum():4.1f} %): gap to the floor, '
              f'median: distal link {1e3 * np.median(link_gap):+6.2f} mm (touching {100 * np.mean(link_gap < 1e-4):3.0f} %), '
              f'foot sphere {1e3 * np.median(foot_gap):+6.2f} mm; distal link {np.median(incl):+6.1f} deg to the '
              f'horizontal; f_z {np.median(fz):5.1f} N')
    emu.close()


if __name__ == '__main__':
    main()
