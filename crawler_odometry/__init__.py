"""crawler_odometry: leg odometry from joint angles and joint torques (thesis ch. 6), no rclpy at import.

``estimator.LegOdometry`` is the core (stage 1 ``stage1``, stage 2 ``stage2``, stage 3 ``stage3``, contact
``contact``); ``evaluation`` compares it with ground truth; ``node`` is the ROS 2 adapter ``leg_odometry``.
"""
