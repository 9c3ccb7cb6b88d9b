"""The ROS 2 side of cctm: the nodes, their runtime and parameters, message conversions,
and the bag tools that talk to a live graph (``ros.bag``).

Only this subpackage uses rclpy; the core ``cctm_model`` (and ``cctm_model.bag``) never does.
"""
