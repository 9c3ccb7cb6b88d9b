"""Bag tools without ROS: read, write and evaluate rosbag2 bags (mcap storage).

- errors: BagError and its kinds, BagWarning, ReadReport (what reading skipped);
- typestore: the ``rosbags`` typestore (Jazzy + cctm_msgs from the ament index);
- reader, recovery: BagReader, tolerant of truncated or corrupt files (recovery scan);
- verify: what `cctm-bag info --verify` finds reading every chunk and record;
- writer: BagWriter;
- steps -> twist_fit -> compare -> report: the offline evaluation, run by ``evaluate``
  (``cctm-eval``); plots for its PNGs; synthetic: sweep bags computed without a simulator;
- options: options_from_args and the deprecated keyword calls of the options dataclasses
  (EvaluateOptions, StepOptions, SweepBagOptions; ros.bag's PlayOptions, RecordOptions).

None of these imports rclpy: evaluation runs with no ROS graph. Recording and playing on a
live graph (``cctm-bag``) are in ``cctm_model.ros.bag``.

    from cctm_model.bag import BagReader, EvaluateOptions, evaluate_bag
    with BagReader("bags/helical_sweep") as bag:
        print(bag.topics, bag.report)
    ev = evaluate_bag("bags/helical_sweep", "config/arms/helical_50mm.yaml", report_dir="out/report",
                      options=EvaluateOptions(use_orientations=True))
"""

from .errors import ActuatorMismatchError, BagError, BagReadError, BagWarning, MissingTopicError, ReadReport
from .reader import BagMessage, BagReader, TopicInfo
from .typestore import make_typestore
from .writer import BagWriter

__all__ = [
    "ActuatorMismatchError",
    "BagError",
    "BagMessage",
    "BagReadError",
    "BagReader",
    "BagWarning",
    "BagWriter",
    "EvaluateOptions",
    "MissingTopicError",
    "ReadReport",
    "StepOptions",
    "TopicInfo",
    "evaluate_bag",
    "make_typestore",
]


def __getattr__(name):
    # evaluate pulls scipy and the model in: import it only when asked for.
    if name in ("evaluate_bag", "EvaluateOptions", "StepOptions"):
        from . import evaluate

        return getattr(evaluate, name)
    raise AttributeError(name)
