"""Bag tools on a live ROS graph: ``cctm-bag`` record, play and info (cli.py).

record.py and play.py move raw CDR bytes between a bag (``cctm_model.bag``) and the graph,
each in its own short-lived rclpy session (session.py), with their settings in RecordOptions
and PlayOptions; pacing.py times playback (pause, step, /clock) without ROS.
"""
