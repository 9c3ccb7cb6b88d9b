"""Bag tools: record, replay and evaluate rosbag2 bags (mcap storage).

``io`` (reading and writing bags through ``rosbags``, tolerant of truncated or corrupt
files), ``evaluate`` (offline comparison of the model with the recorded measurements) and
``plots`` never import rclpy: evaluation runs with no ROS graph. ``record`` and ``play``
move raw CDR bytes between a bag and a live ROS graph and need rclpy.

    from cctm_model.bag import BagReader, evaluate_bag
    with BagReader("bags/helical_sweep") as bag:
        print(bag.topics, bag.report)
    ev = evaluate_bag("bags/helical_sweep", "config/arms/helical_50mm.yaml", report_dir="out/report")
"""

from .io import BagError, BagMessage, BagReader, BagReadError, BagWarning, BagWriter, ReadReport, TopicInfo, make_typestore

__all__ = [
    "BagError",
    "BagMessage",
    "BagReadError",
    "BagReader",
    "BagWarning",
    "BagWriter",
    "ReadReport",
    "TopicInfo",
    "evaluate_bag",
    "make_typestore",
]


def __getattr__(name):
    # evaluate pulls scipy and the model in: import it only when asked for.
    if name == "evaluate_bag":
        from .evaluate import evaluate_bag

        return evaluate_bag
    raise AttributeError(name)
