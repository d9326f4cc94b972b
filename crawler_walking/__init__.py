"""crawler_walking: the walking layer of the DLR Crawler (thesis ch. 4 and 5).

Pure-Python cores (no rclpy): gait coordination (``coordination``: Cruse-rule mechanisms 0-3, AEP/PEP circles,
central stop, leg-loss rewiring), leg trajectories (``trajectory``), the coordination network (``network``),
static stability (``stability``), the kinematic gait simulator and sweeps (``gait_sim``, ``sweep``,
console script ``crawler-gait-sim``), velocity envelopes (``envelope``), contact detection and reflexes.
The ROS 2 node (``node``) is a thin adapter around them.
"""
