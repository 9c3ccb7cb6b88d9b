"""The console entry points of the pure core (cctm-eval, cctm-calibrate, cctm-fit-muscle,
cctm-sweep): argument parsing and printing only; what they compute lives in its layer. The
ROS tools (the nodes, cctm-bag) have their entry points in ``cctm_model.ros``."""
