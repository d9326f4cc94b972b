"""crawler_msgs_py: the interface contract of the Crawler stack (names, QoS, encode/decode, validation).

``crawler_msgs_py.layout`` is plain Python (no rclpy); ``crawler_msgs_py.ros`` adds the ROS messages and QoS.
"""
from .layout import *  # noqa: F401,F403
from .layout import MessageError, Topics, JOINT_NAMES, LEGS, NEIGHBOURS, NEIGHBOUR_PAIRS  # noqa: F401
