"""The robot's transform tree for a bag, from the URDF and the recorded joint angles and body pose (ROS-free).

What robot_state_publisher would publish, computed where tf2_msgs cannot be imported (PyPI wheels): the fixed
joints of the URDF once on ``/tf_static``, the revolute joints and the body pose on ``/tf``. Messages are built
with the rosbags type store (tf2_msgs/msg/TFMessage of ROS 2 Jazzy), so the recorder writes them like any other.
With ``robot_description`` in the same bag, Foxglove (and RViz with ``ros2 bag play``) shows the robot walking.
"""
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray
    quat_xyzw: np.ndarray
    axis: np.ndarray


def _floats(text, default):
    return np.array([float(v) for v in (text or default).split()])


class UrdfTree:
    """Joints of a URDF with their origins; ``moving(angles)`` gives the revolute joints' transforms."""

    def __init__(self, urdf_text: str):
        root = ET.fromstring(urdf_text)
        self.joints: List[Joint] = []
        for j in root.iter('joint'):
            origin = j.find('origin')
            xyz = _floats(origin.get('xyz') if origin is not None else None, '0 0 0')
            rpy = _floats(origin.get('rpy') if origin is not None else None, '0 0 0')
            axis = j.find('axis')
            self.joints.append(Joint(j.get('name'), j.get('type'), j.find('parent').get('link'),
                                     j.find('child').get('link'), xyz,
                                     Rotation.from_euler('xyz', rpy).as_quat(),
                                     _floats(axis.get('xyz') if axis is not None else None, '1 0 0')))
        self.fixed = [j for j in self.joints if j.kind == 'fixed']
        self.revolute = [j for j in self.joints if j.kind in ('revolute', 'continuous')]
        self._origin_rot = Rotation.from_quat(np.array([j.quat_xyzw for j in self.revolute])) \
            if self.revolute else None
        self._axes = np.array([j.axis / np.linalg.norm(j.axis) for j in self.revolute])

    def static(self) -> List[Tuple[str, str, np.ndarray, np.ndarray]]:
        """(parent, child, xyz, quat_xyzw) of every fixed joint."""
        return [(j.parent, j.child, j.xyz, j.quat_xyzw) for j in self.fixed]

    def moving(self, angles: Dict[str, float]) -> List[Tuple[str, str, np.ndarray, np.ndarray]]:
        """(parent, child, xyz, quat_xyzw) of every revolute joint at ``angles`` (rad, by joint name). A joint
        missing from ``angles`` takes its coupled joint's angle (the Crawler's distal joint j4 follows the medial
        joint j3 1:1, crawler_description.urdf), else 0."""
        if not self.revolute:
            return []
        q = np.array([angles.get(j.name, angles.get(coupled_joint(j.name), 0.0)) for j in self.revolute])
        quat = (self._origin_rot * Rotation.from_rotvec(self._axes * q[:, None])).as_quat()
        return [(j.parent, j.child, j.xyz, quat[i]) for i, j in enumerate(self.revolute)]


def coupled_joint(name: str) -> str:
    """The joint whose angle a coupled (not measured) joint follows: '<leg>_j4' -> '<leg>_j3'."""
    return name[:-1] + '3' if name.endswith('_j4') else ''


def tf_message(ts, stamp_ns: int, transforms: Sequence[Tuple[str, str, np.ndarray, np.ndarray]]):
    """A rosbags tf2_msgs/msg/TFMessage of (parent, child, xyz, quat_xyzw) at ``stamp_ns``."""
    T = ts.types
    stamp = T['builtin_interfaces/msg/Time'](sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    out = []
    for parent, child, xyz, q in transforms:
        out.append(T['geometry_msgs/msg/TransformStamped'](
            header=T['std_msgs/msg/Header'](stamp=stamp, frame_id=parent), child_frame_id=child,
            transform=T['geometry_msgs/msg/Transform'](
                translation=T['geometry_msgs/msg/Vector3'](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                rotation=T['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                           w=float(q[3])))))
    return T['tf2_msgs/msg/TFMessage'](transforms=out)


def body_transform(odometry_msg) -> Tuple[str, str, np.ndarray, np.ndarray]:
    """(frame_id, child_frame_id, xyz, quat_xyzw) of a nav_msgs/Odometry (rosbags object)."""
    p, o = odometry_msg.pose.pose.position, odometry_msg.pose.pose.orientation
    return (odometry_msg.header.frame_id or 'odom', odometry_msg.child_frame_id or 'base_link',
            np.array([p.x, p.y, p.z]), np.array([o.x, o.y, o.z, o.w]))
