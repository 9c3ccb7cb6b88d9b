"""`cctm-eval`: offline evaluation of a bag against the model (no ROS graph needed).

    cctm-eval BAG [--arm ARM_YAML] [--muscle MUSCLE_YAML] [-o REPORT_DIR] [--namespace NS]
              [--extrinsic X Y Z ROLL PITCH YAW] [--base-frame FRAME] [--group-levels]
              [--strain {constant,linear}]

A pressure level visited in several steps (separate trials, e.g. up and down sweeps) is
kept apart by default, each visit its own step; --group-levels pools its visits into one
step. The report says which, and gives the spread between the visits of a level.

--strain linear also fits each step's layout tags with a strain linear in s (xi_0 + s xi_1)
and reports that fit's tip and the model's tip error against it next to the constant
twist's (a real arm under its own weight is no constant twist: its constant fit's tip is
biased).

What it computes is :func:`cctm_model.bag.evaluate.evaluate_bag`.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ..bag.errors import BagError, BagWarning
from ..bag.evaluate import EvaluateOptions, evaluate_bag
from ..bag.options import options_from_args
from ..bag.report import format_table
from ..bag.steps import ARM_BASE_FRAME
from ..config import ConfigError
from ..estimation.tag_fit import STRAIN_MODELS
from ..lie.se3 import pose_from_xyz_rpy
from ..topics import STANDARD_ATMOSPHERE


def build_parser() -> argparse.ArgumentParser:
    """cctm-eval's arguments."""
    ap = argparse.ArgumentParser(
        prog="cctm-eval", description="Evaluate a bag against the model (offline, no ROS graph)."
    )
    ap.add_argument("bag", help="rosbag2 bag directory (or .mcap file)")
    ap.add_argument(
        "--arm",
        metavar="ARM_YAML",
        help="arm config: a path, package://<pkg>/<path> or an installed arm's name "
        "(default: the one named in the bag's metadata)",
    )
    ap.add_argument(
        "--muscle",
        metavar="MUSCLE_YAML",
        help="replace the arm's muscle characterization "
        "(a path, package://... or an installed muscle's name)",
    )
    ap.add_argument(
        "-o", "--output", metavar="REPORT_DIR", help="report folder (default: BAG_report beside the bag)"
    )
    ap.add_argument(
        "--namespace", metavar="NS", help="the arm's namespace in the bag (default: the only one)"
    )
    _add_step_flags(ap)
    _add_fit_flags(ap)
    ap.add_argument("--no-plots", action="store_true", help="CSV and table only")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _add_step_flags(ap: argparse.ArgumentParser) -> None:
    """How pressures become gauge and captures become steady steps."""
    ap.add_argument(
        "--atmospheric-pressure",
        type=float,
        default=STANDARD_ATMOSPHERE,
        metavar="PA",
        help="absolute -> gauge (default 101325 Pa)",
    )
    ap.add_argument(
        "--step-tolerance",
        type=float,
        default=3000.0,
        metavar="PA",
        help="pressure change that starts a new step (default 3000 Pa)",
    )
    ap.add_argument(
        "--min-captures",
        type=int,
        default=3,
        metavar="N",
        help="steps with fewer captures are transients (default 3)",
    )
    ap.add_argument(
        "--group-levels",
        action="store_true",
        help="pool the steps at one pressure level (within --step-tolerance of each other: the "
        "level's visits in separate trials) into one step over all their captures "
        "(default: each visit its own step)",
    )
    ap.add_argument(
        "--min-step-duration",
        type=float,
        default=0.25,
        metavar="S",
        help="shorter steps are transients (default 0.25 s)",
    )


def _add_fit_flags(ap: argparse.ArgumentParser) -> None:
    """What the twist is fitted to, and the frames of the tags."""
    ap.add_argument(
        "--orientations",
        action="store_true",
        help="fit the twist to the tag orientations too (default: positions only, as the paper)",
    )
    ap.add_argument(
        "--extrinsic",
        type=float,
        nargs=6,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="known camera pose in the arm base frame, x y z [m] and URDF roll pitch yaw [rad] "
        "(R = Rz(yaw) Ry(pitch) Rx(roll)), for layout tags in a camera frame "
        "(default: estimated from the base tag)",
    )
    ap.add_argument(
        "--strain",
        choices=STRAIN_MODELS,
        default="constant",
        help="constant: one twist per step (the paper's); linear: also fit a strain xi_0 + s xi_1 "
        "to each step's layout tags and report its tip and the model's tip error against it "
        "next to the constant twist's (single-section arms; default constant)",
    )
    ap.add_argument(
        "--base-frame",
        metavar="FRAME",
        help=f"frame_id of tags already in the arm base frame (default <ns>/{ARM_BASE_FRAME} "
        f"of the arm's namespace, {ARM_BASE_FRAME} at the root)",
    )


def options(args: argparse.Namespace) -> EvaluateOptions:
    """The evaluation's options from cctm-eval's parsed arguments (ValueError on a bad
    extrinsic or option)."""
    extrinsic = None if args.extrinsic is None else pose_from_xyz_rpy(args.extrinsic)
    return options_from_args(
        EvaluateOptions,
        args,
        use_orientations=args.orientations,
        base_transform=extrinsic,
        plots=not args.no_plots,
        progress=not args.no_progress,
    )


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    bag = Path(args.bag)
    out = Path(args.output) if args.output else bag.with_name(bag.name.removesuffix(".mcap") + "_report")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BagWarning)
        try:
            ev = evaluate_bag(bag, args.arm, args.muscle, out, options(args))
        except (BagError, ConfigError, ValueError) as exc:
            print(f"cctm-eval: error: {exc}", file=sys.stderr)
            return 2
    for w in caught:
        if issubclass(w.category, BagWarning):
            print(f"cctm-eval: warning: {w.message}", file=sys.stderr)
    print(format_table(ev))
    print(f"\nreport: {out} ({', '.join(f.name for f in ev.files)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
