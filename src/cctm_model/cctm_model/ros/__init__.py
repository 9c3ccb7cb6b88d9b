"""ROS 2 nodes of cctm (thin: messages and parameters in, cctm_model core calls, messages out).

Importing this subpackage imports rclpy; the core ``cctm_model`` never does.
"""
