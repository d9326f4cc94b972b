"""URDF of the Crawler generated from the model, so the emulator and the kinematics share one geometry.

Per leg: fixed ``<leg>_B`` (leg base frame), fixed ``<leg>_0`` (DH row B->0), revolute ``<leg>_j1`` (protraction),
``<leg>_j2`` (elevation), ``<leg>_j3`` (medial flexion), ``<leg>_j4`` (distal, to be coupled 1:1 to j3 by the
simulator, e.g. a PyBullet JOINT_GEAR constraint), fixed ``<leg>_foot`` at the FK point. Every leg link has a
collision cylinder so leg-obstacle collisions happen, and the foot a sphere. The distal link's cylinder ends at
the foot centre with the foot's radius, so its rim reaches below the foot sphere once the link lies flatter than
about 27 deg (PyBullet's 1 mm hull margin): then the link, not the foot, stands on the ground
(bench/distal_link_contact.py, docs/odometry_misses.md, docs/leg_loss_study.md).
"""
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from .model import LEGS, RobotModel


def _origin(T):
    xyz = T[:3, 3]
    with warnings.catch_warnings():  # gimbal lock is harmless here: any valid rpy of the matrix will do
        warnings.simplefilter('ignore', UserWarning)
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler('xyz')
    return (f'<origin xyz="{xyz[0]:.9f} {xyz[1]:.9f} {xyz[2]:.9f}" '
            f'rpy="{rpy[0]:.9f} {rpy[1]:.9f} {rpy[2]:.9f}"/>')


def _dh_fixed(phi, a, theta_off, d):
    """The constant part of a DH row: RotX(phi) TransX(a) RotZ(theta_off) TransZ(d); the joint turns about z."""
    from .model import _dh
    return _dh(phi, a, theta_off, d)


def _cylinder_between(p0, p1, radius):
    """Visual+collision cylinder from p0 to p1 in the link frame."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    v = p1 - p0
    length = float(np.linalg.norm(v))
    z = np.array([0.0, 0.0, 1.0])
    rot, _ = Rotation.align_vectors([v / length], [z])
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = (p0 + p1) / 2
    geom = f'<geometry><cylinder radius="{radius:.4f}" length="{length:.5f}"/></geometry>'
    return (f'<visual>{_origin(T)}{geom}<material name="leg"/></visual>'
            f'<collision>{_origin(T)}{geom}</collision>'), T[:3, 3], length


def _rod_inertial(mass, com, length, radius):
    ixx = max(mass * (3 * radius ** 2 + length ** 2) / 12.0, 1e-6)
    izz = max(mass * radius ** 2 / 2.0, 1e-6)
    return (f'<inertial><origin xyz="{com[0]:.6f} {com[1]:.6f} {com[2]:.6f}" rpy="0 0 0"/>'
            f'<mass value="{mass:.5f}"/>'
            f'<inertia ixx="{ixx:.3e}" ixy="0" ixz="0" iyy="{ixx:.3e}" iyz="0" izz="{izz:.3e}"/></inertial>')


def _tiny_inertial():
    return ('<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/>'
            '<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>')


def urdf_string(model: RobotModel) -> str:
    p = model.params
    bx, by, bz = p['body_size_m']
    jxx, jyy, jzz = p['body_inertia_kgm2']
    r_link = float(p['link_radius_m'])
    r_foot = float(p['foot_radius_m'])
    m1, m2, m3 = model.leg_link_masses
    tmax = model.max_joint_torque
    vmax = np.deg2rad(float(p['max_joint_velocity_dps']))
    out = ['<?xml version="1.0"?>', '<robot name="dlr_crawler">',
           '<material name="body"><color rgba="0.55 0.6 0.65 1"/></material>',
           '<material name="leg"><color rgba="0.85 0.5 0.15 1"/></material>',
           '<link name="base_link">',
           f'<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{model.body_mass:.4f}"/>'
           f'<inertia ixx="{jxx}" ixy="0" ixz="0" iyy="{jyy}" iyz="0" izz="{jzz}"/></inertial>',
           f'<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="{bx} {by} {bz}"/></geometry>'
           '<material name="body"/></visual>',
           f'<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="{bx} {by} {bz}"/></geometry>'
           '</collision>', '</link>']
    l1, l2, l3 = model.l1, model.l2, model.l3
    limits = list(zip(model.q_min, model.q_max))
    for i, leg in enumerate(LEGS):
        T_body_B = np.eye(4)
        T_body_B[:3, :3] = model.R_body_B[i]
        T_body_B[:3, 3] = model.hip_positions[i]
        rows = {
            '0': _dh_fixed(np.pi + model.alpha_leg, 0.0, np.pi / 2, 0.0),
            'j1': _dh_fixed(0.0, 0.0, 0.0, 0.0),
            'j2': _dh_fixed(np.pi / 2, 0.0, 0.0, 0.0),
            'j3': _dh_fixed(0.0, l1, 0.0, 0.0),
            'j4': _dh_fixed(0.0, l2, -np.pi / 2, 0.0),
            'foot': _dh_fixed(-np.pi / 2, 0.0, np.pi, l3),
        }
        out += [f'<link name="{leg}_B">{_tiny_inertial()}</link>',
                f'<joint name="{leg}_base" type="fixed"><parent link="base_link"/><child link="{leg}_B"/>'
                f'{_origin(T_body_B)}</joint>',
                f'<link name="{leg}_0">{_tiny_inertial()}</link>',
                f'<joint name="{leg}_frame0" type="fixed"><parent link="{leg}_B"/><child link="{leg}_0"/>'
                f'{_origin(rows["0"])}</joint>']
        # link1: between j1 and j2 (coincident axes, no length): a small hub
        out.append(f'<link name="{leg}_link1">{_tiny_inertial()}</link>')
        # link2 (proximal, l1 along x), link3 (medial, l2 along x), link4 (distal, l3 towards the foot)
        foot_in_4 = rows['foot'][:3, 3]
        seg = {'link2': ([0, 0, 0], [l1, 0, 0], m1), 'link3': ([0, 0, 0], [l2, 0, 0], m2),
               'link4': ([0, 0, 0], list(foot_in_4), m3)}
        for name, (a, b, m) in seg.items():
            geom, com, length = _cylinder_between(a, b, r_link)
            out.append(f'<link name="{leg}_{name}">{_rod_inertial(m, com, length, r_link)}{geom}</link>')
        parents = {'j1': ('0', 'link1'), 'j2': ('link1', 'link2'), 'j3': ('link2', 'link3'),
                   'j4': ('link3', 'link4')}
        for j, (par, child) in parents.items():
            lo, hi = limits[min(int(j[1]) - 1, 2)]
            eff = tmax[min(int(j[1]) - 1, 2)]
            out.append(f'<joint name="{leg}_{j}" type="revolute"><parent link="{leg}_{par}"/>'
                       f'<child link="{leg}_{child}"/>{_origin(rows[j])}<axis xyz="0 0 1"/>'
                       f'<limit lower="{lo:.6f}" upper="{hi:.6f}" effort="{eff}" velocity="{vmax:.4f}"/>'
                       f'<dynamics damping="0" friction="0"/></joint>')
        out += [f'<link name="{leg}_foot"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.002"/>'
                '<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>'
                f'<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="{r_foot}"/></geometry>'
                '<material name="leg"/></visual>'
                f'<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="{r_foot}"/></geometry>'
                '</collision></link>',
                f'<joint name="{leg}_foot" type="fixed"><parent link="{leg}_link4"/><child link="{leg}_foot"/>'
                f'{_origin(rows["foot"])}</joint>']
    out.append('</robot>')
    return '\n'.join(out)


def write_urdf(model: RobotModel, path) -> str:
    text = urdf_string(model)
    with open(path, 'w') as f:
        f.write(text)
    return str(path)
