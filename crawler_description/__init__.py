"""crawler_description: the DLR Crawler robot model (geometry, kinematics, URDF). No ROS imports."""
from .model import LEGS, IKResult, RobotModel, default_model
from .paths import param_file, params_dir, load_ros_params, flatten

JOINTS_PER_LEG = 3
JOINT_NAMES = tuple(f'{leg}_j{j}' for leg in LEGS for j in (1, 2, 3))

__all__ = ['LEGS', 'JOINT_NAMES', 'JOINTS_PER_LEG', 'IKResult', 'RobotModel', 'default_model',
           'param_file', 'params_dir', 'load_ros_params', 'flatten']
