"""crawler_bringup: the operator tools of the Crawler stack.

bringup (start the graph), teleop_keyboard, command_script (YAML timelines on sim time), bag_record / bag_play
(rosbag2 via rosbags, raw CDR), demo (headless run + report), report (plots, error table, PyBullet frames);
batch / scenario: the ROS-free scenario runner.
"""
