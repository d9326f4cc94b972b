"""crawler_hw_sim: PyBullet hardware emulator of the DLR Crawler (1 kHz joint angles and torques).

Core (no rclpy): ``crawler_hw_sim.emulator.Emulator``, ``parse_command`` / ``command_block`` (the one validation path
of joint_commands), ``make_command``; ``terrain``, ``faults``, ``config`` (parameter table). ROS shell:
``crawler_hw_sim.node`` (executable ``hw_sim``).
"""
from .emulator import Emulator, command_block, make_command, parse_command  # noqa: F401
from .faults import FaultError, parse_fault_command  # noqa: F401

__all__ = ['Emulator', 'command_block', 'make_command', 'parse_command', 'FaultError', 'parse_fault_command']
