"""`cctm-calibrate`: fit an arm's muscle parameters (mass, rig geometry) to recorded tags and
write a calibrated muscle YAML, and with ``--arm-output`` the calibrated arm file (offline, no
ROS graph). What it computes is :func:`cctm_model.calibration.calibrate`; this module reads
the bags' steps, prints, and refuses (exit 1, nothing written) a calibration that does not
lower the held-out tag RMS, unless ``--force``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..arm.single_section import ArmModel
from ..bag.errors import BagError
from ..bag.evaluate import StepOptions, read_bag_steps
from ..bag.plots import plot_calibration
from ..calibration.calibrate import (
    DEFAULT_FIT,
    GEOMETRY_PARAMETERS,
    PARAMETERS,
    TagStep,
    arm_yaml,
    calibrate,
    muscle_yaml,
    parse_fit,
)
from ..calibration.parameters import scalars_of
from ..calibration.selection import subset_table
from ..errors import CalibrationError, ConfigError
from ..lie.se3 import pose_from_xyz_rpy


def _steps_of_bags(bags, arm_config, args) -> tuple[ArmModel, list[TagStep], list[str]]:
    extrinsic = None if args.extrinsic is None else pose_from_xyz_rpy(args.extrinsic)
    arm = None if arm_config is None else ArmModel.from_yaml(arm_config)
    if arm is not None and arm.tags is None:
        raise CalibrationError(
            f"arm {arm.name!r} ({arm.spec.source}) has no tag layout ('tags:' in its arm file): calibration "
            "needs the tags' mounts"
        )
    steps, notes = [], []
    tip_masses = (
        args.tip_mass * len(bags) if args.tip_mass is not None and len(args.tip_mass) == 1 else args.tip_mass
    )
    for b, bag in enumerate(bags):
        m = read_bag_steps(
            bag,
            arm,
            options=StepOptions(namespace=args.namespace, base_transform=extrinsic, progress=args.progress),
        )
        if arm is None:
            arm = m.arm
            if arm.tags is None:
                raise CalibrationError(
                    f"arm {arm.name!r} ({arm.spec.source}) has no tag layout ('tags:' in its arm file): "
                    "calibration needs the tags' mounts"
                )
        if arm.n_sections > 1:
            raise CalibrationError(
                f"arm {arm.name!r} has {arm.n_sections} sections: cctm-calibrate supports single-section "
                "arms only (cctm-eval evaluates multi-section arms)"
            )
        if not m.recording.has_tags:
            raise CalibrationError(
                f"{bag}: no usable tag observations on {m.recording.tags_topic}: nothing to calibrate against"
            )
        if not m.recording.layout_tags:
            raise BagError(
                f"{bag}: its tags give arc positions (backbone tags); calibration needs tags of the arm's "
                "layout (ids, empty arc_positions)"
            )
        notes += [f"{Path(bag).name}: {n}" for n in m.notes if n.startswith("camera") or "ignored" in n]
        for k, med in enumerate(m.medians):
            if med is not None:
                tip = None if tip_masses is None else tip_masses[b]
                steps.append(
                    TagStep(m.steps[k].pressures, med.ids, med.poses[:, :3, 3], f"{Path(bag).name}#{k}", tip)
                )
    return arm, steps, notes


#: Exit status of a calibration refused because it did not improve the held-out figure.
REFUSED = 1


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        arm, cal = _calibrate(args)
        refused = not cal.improved and not args.force
        out, files = (None, []) if refused else _write(args, cal, argv)
    except (CalibrationError, BagError, ConfigError, ValueError) as exc:
        print(f"cctm-calibrate: error: {exc}", file=sys.stderr)
        return 2
    _report(args, arm, cal, out, files)
    if refused:
        nominal, calibrated, floor, on = cal.judgement()
        what = "nothing was fitted" if not cal.fit else "the calibrated model is not better"
        print(
            f"cctm-calibrate: refused, nothing written: {what} on {on}: tag RMS {1e3 * nominal:.1f} mm "
            f"nominal, {1e3 * calibrated:.1f} mm calibrated (floor {1e3 * floor:.1f} mm). Try: fewer "
            "parameters (--fit bending,length_scale), the rig's geometry (--fit ...,base_mount_roll or "
            "base_mount), more varied steps (every muscle, several levels), or --force to write it anyway",
            file=sys.stderr,
        )
        return REFUSED
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="cctm-calibrate",
        description="Fit muscle parameters to recorded tags and write a calibrated muscle YAML (offline).",
    )
    ap.add_argument(
        "bags",
        nargs="+",
        metavar="BAG",
        help="rosbag2 bag directories (or .mcap files) with pressures and layout tags",
    )
    ap.add_argument(
        "--arm",
        metavar="ARM_YAML",
        help="arm config with a tag layout: a path, package://<pkg>/<path> or an installed arm's name "
        "(default: the one named in the first bag's metadata)",
    )
    ap.add_argument(
        "-o", "--output", required=True, metavar="MUSCLE_YAML", help="calibrated muscle YAML to write"
    )
    ap.add_argument(
        "--fit",
        default=",".join(DEFAULT_FIT),
        help=(
            f"parameters to fit, comma-separated, of {','.join(PARAMETERS)} (default "
            f"{','.join(DEFAULT_FIT)}; axial_stiffness and mass need --gravity; base_mount, "
            "base_mount_roll, tag_mounts and actuator_phase are the rig's geometry, written with "
            "--arm-output). The subsets are compared by cross-validation over the fitted steps and the "
            "best kept"
        ),
    )
    ap.add_argument(
        "--gravity",
        type=float,
        nargs=3,
        metavar=("GX", "GY", "GZ"),
        help=(
            "gravity [m/s^2] in the arm base frame: fit the loaded model (default: none, the unloaded model)"
        ),
    )
    ap.add_argument(
        "--tip-mass",
        type=float,
        nargs="+",
        metavar="KG",
        help=(
            "known tip mass [kg] during the recording, one for all bags or one per bag (default: the arm "
            "file's tip_mass)"
        ),
    )
    ap.add_argument(
        "--arm-output",
        metavar="ARM_YAML",
        help="also write a copy of the arm file with the calibrated mass, geometry (actuators and tag "
        "mounts) and muscle: pointing at the output",
    )
    ap.add_argument(
        "--force",
        action="store_true",
        help="write the files even when the calibrated model does not lower the held-out tag RMS, fit every "
        "parameter asked for and keep those at a search bound",
    )
    ap.add_argument(
        "--holdout",
        type=float,
        default=0.3,
        help="share of the steps held out to report errors on (default 0.3)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the held-out draw (default 0)")
    ap.add_argument("--plots", metavar="DIR", help="write model-vs-measured PNGs, before and after, into DIR")
    ap.add_argument(
        "--namespace", metavar="NS", help="the arm's namespace in the bags (default: the only one)"
    )
    ap.add_argument(
        "--extrinsic",
        type=float,
        nargs=6,
        metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
        help="known camera pose in the arm base frame (default: estimated per bag from the base tag)",
    )
    ap.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    return ap


def _calibrate(args):
    """Read the bags and calibrate: (arm, Calibration)."""
    names = parse_fit(args.fit)
    if args.tip_mass is not None and len(args.tip_mass) not in (1, len(args.bags)):
        raise CalibrationError(
            f"--tip-mass takes one mass for all bags or one per bag ({len(args.bags)}), "
            f"got {len(args.tip_mass)}"
        )
    arm, steps, notes = _steps_of_bags(args.bags, args.arm, args)
    cal = calibrate(
        arm,
        steps,
        names,
        holdout=args.holdout,
        seed=args.seed,
        gravity=args.gravity,
        progress=args.progress,
        base_aligned=args.extrinsic is None,
        select=not args.force,
        force=args.force,
    )
    cal.notes[:0] = notes
    if any(n in GEOMETRY_PARAMETERS for n in cal.fit) and not args.arm_output:
        cal.notes.append("the fitted geometry goes into the arm file: give --arm-output ARM.yaml to write it")
    return arm, cal


def _write(args, cal, argv):
    """Write the YAML file(s) and plots: (the muscle file written, the plot files)."""
    command = "cctm-calibrate " + " ".join(argv if argv is not None else sys.argv[1:])
    text = muscle_yaml(cal, args.bags, command)
    arm_text = None if args.arm_output is None else arm_yaml(cal, args.output, args.arm_output, command)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    if arm_text is not None:
        Path(args.arm_output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.arm_output).write_text(arm_text)
    files = plot_calibration(cal, args.plots) if args.plots else []
    return out, files


def _report(args, arm, cal, out: Path | None, files) -> None:
    """What was fitted, the errors before and after, the notes and the files written."""
    model = (
        "unloaded model"
        if not cal.loaded
        else f"loaded model, gravity [{', '.join(f'{x:g}' for x in cal.gravity)}] m/s^2"
    )
    print(
        f"arm {arm.name}: {len(cal.steps)} steps from {len(args.bags)} bag(s), "
        f"{cal.evaluations} model evaluations ({model})"
    )
    for n in scalars_of(cal.fit):
        print(f"  {n:<15} {cal.nominal[n]:<12.6g} -> {cal.values[n]:.6g} +- {cal.standard_errors[n]:.2g}")
    if "mass" in cal.fit:
        where = (
            f"written into {args.arm_output}"
            if args.arm_output
            else "not in the muscle file: set it in the arm file, or use --arm-output"
        )
        print(f"  arm mass: mass: {cal.values['mass']:.6g}  # [kg], {where}")
    if cal.selection:
        print(f"  subsets compared (cross-validated tag RMS): {subset_table(cal.selection)}")
    for label, held in (("held out", True), ("fitted", False)):
        e = cal.errors(held)
        if e["steps"]:
            print(
                f"  {label:<9} {e['steps']:>3} steps: tag RMS {1e3 * e['nominal_tag_rms']:.1f} -> "
                f"{1e3 * e['calibrated_tag_rms']:.1f} mm (floor {1e3 * e['floor_tag_rms']:.1f} mm), "
                f"tip error/L {100 * e['nominal_tip_error']:.2f} % -> {100 * e['calibrated_tip_error']:.2f} %"
            )
    for n in cal.notes:
        print(f"note: {n}")
    if out is not None:
        print(
            f"wrote {out}"
            + (f" and {args.arm_output}" if args.arm_output else "")
            + (f"; plots: {', '.join(str(f) for f in files)}" if files else "")
        )


if __name__ == "__main__":
    sys.exit(main())
