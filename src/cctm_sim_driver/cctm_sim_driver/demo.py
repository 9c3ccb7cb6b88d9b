"""`make demo`: the whole simulated suite for one arm, running the paper's sweep.

    python -m cctm_sim_driver.demo [--arm config/arms/helical_50mm.yaml] [--scenario ...]
                                   [--out out/demo] [--positions-only]

Brings up regulator_sim, camera_sim, model_node and inverse_node, commands one muscle at a
time from 0 to p_max, prints a line per step (measured pressures, predicted bending angle and
torsion, predicted vs tag-measured tip), records everything into a bag, evaluates the bag
offline (the twist fitted to the tags' positions and orientations; ``--positions-only`` for the
paper's fit), calibrates the muscle on it (cctm-calibrate, for an arm with a tag layout) and
leaves logs, step table, bag, report (CSV + PNG plots) and calibrated muscle in the output
folder.

Then the tip-target section (``--no-targets`` skips it): the suite is brought up again and
driven through a few tip positions (tips of the unloaded model at three or four pressure
sets, so reachable by the model) sent to inverse_node's ``desired_position``; for each it
prints the tip the camera measures (fit_node's fitted twist) and its distance from the target. Under
the simulated truth (sag, hysteresis, scatter) that distance is the open-loop error of the
unloaded model, of the size of the sweep's tip error.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

from cctm_model import ArmModel

from . import bringup


def write_steps_csv(path: Path, arm_names: list[str], results) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "step",
                *[f"{a}_commanded_Pa" for a in arm_names],
                *[f"{a}_measured_Pa" for a in arm_names],
                "curvature_rad",
                "torsion_rad",
                "model_tip_x_m",
                "model_tip_y_m",
                "model_tip_z_m",
                "tag_tip_x_m",
                "tag_tip_y_m",
                "tag_tip_z_m",
                "tip_error_m",
            ]
        )
        for r in results:
            nan3 = [float("nan")] * 3
            meas = list(r.measured) if r.measured is not None else [float("nan")] * len(arm_names)
            w.writerow(
                [
                    r.label,
                    *r.commanded,
                    *meas,
                    r.curvature,
                    r.torsion,
                    *(r.model_tip if r.model_tip is not None else nan3),
                    *(r.tag_tip if r.tag_tip is not None else nan3),
                    r.tip_error,
                ]
            )
    return path


def target_positions(arm) -> list[list[float]]:
    """Tip positions [m] the unloaded model reaches: each of the first three muscles at 60 %
    of its range alone, and all muscles at 30 % (four for a spatial arm, three for a planar one)."""
    lo, hi = arm.pressure_limits
    sets = []
    for i in range(min(arm.n_actuators, 3)):
        p = np.full(arm.n_actuators, lo)
        p[i] = lo + 0.6 * (hi - lo)
        sets.append(p)
    sets.append(np.full(arm.n_actuators, lo + 0.3 * (hi - lo)))
    return [[float(x) for x in arm.tip_pose_for_pressures(p)[:3, 3]] for p in sets]


def run_targets(args, out: Path) -> int:
    """The tip-target section: bringup with a targets scenario written into ``out``."""
    import yaml

    arm = ArmModel.from_yaml(args.arm)
    scenario = out / "targets.yaml"
    scenario.write_text(
        yaml.safe_dump(
            {
                "name": "tip_targets",
                "targets": [{"hold": 3.0, "position": pos} for pos in target_positions(arm)],
            },
            sort_keys=False,
        )
    )
    print(
        f"demo: tip targets ({scenario}) sent to inverse_node's desired_position; "
        "the camera measures the tip:"
    )
    b_argv = ["--arm", args.arm, "--scenario", str(scenario), "--log-dir", str(out / "logs-targets")]
    if args.params_file:
        b_argv += ["--params-file", args.params_file]
    status, results = bringup.run(bringup.parser().parse_args(b_argv))
    errors = np.array([r.target_error for r in results])
    if np.any(np.isfinite(errors)):
        vented = np.full(arm.n_actuators, arm.pressure_limits[0])
        length = float(np.linalg.norm(arm.equilibrium_twist(vented)[:3]))
        median = np.nanmedian(errors)
        print(
            f"demo: tip targets: camera-measured tip vs target: median {median * 1e3:.1f} mm, "
            f"max {np.nanmax(errors) * 1e3:.1f} mm over {len(results)} targets ({median / length:.1%} "
            f"of the {length:.3f} m arm; open loop: the unloaded model against the simulated truth)"
        )
    return status


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cctm-demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--arm", default="config/arms/helical_50mm.yaml")
    ap.add_argument("--scenario", default="config/scenarios/sweep.yaml")
    ap.add_argument(
        "--params-file",
        default="config/sim_realistic.yaml",
        help="node parameters (default: %(default)s; '' for none)",
    )
    ap.add_argument("--out", default=None, help="output folder (default: out/demo-<arm>-<time>)")
    ap.add_argument("--no-targets", action="store_true", help="skip the tip-target section")
    ap.add_argument(
        "--positions-only",
        action="store_true",
        help="fit the twist to the tag positions only, as the paper does "
        "(default: positions and orientations)",
    )
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    arm_name = Path(args.arm).stem
    out = Path(args.out or f"out/demo-{arm_name}-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    status = run_sweep(args, out, bag)
    if status == 0 and bag.exists():
        steps = evaluate(args, bag, out)
        if ArmModel.from_yaml(args.arm).tags is not None:
            calibrate(args, bag, out, steps)
    if status == 0 and not args.no_targets:
        status = run_targets(args, out)
    print(f"demo: output folder {out}")
    return status


def run_sweep(args, out: Path, bag: Path) -> int:
    """The sweep section: bringup with the scenario, recorded into ``bag``, and its step
    table (steps.csv in ``out``); -> bringup's exit status."""
    b_argv = [
        "--arm",
        args.arm,
        "--scenario",
        args.scenario,
        "--log-dir",
        str(out / "logs"),
        "--record",
        str(bag),
    ]
    if args.params_file:
        b_argv += ["--params-file", args.params_file]
    status, results = bringup.run(bringup.parser().parse_args(b_argv))
    if results:
        names = list(ArmModel.from_yaml(args.arm).actuator_names)
        table = write_steps_csv(out / "steps.csv", names, results)
        errors = np.array([r.tip_error for r in results])
        if np.any(np.isfinite(errors)):
            print(
                f"demo: tip model vs tags: median {np.nanmedian(errors) * 1e3:.1f} mm, "
                f"max {np.nanmax(errors) * 1e3:.1f} mm over {len(results)} steps"
            )
        print(f"demo: step table {table}")
    return status


def evaluate(args, bag: Path, out: Path) -> int:
    """The offline evaluation of the recorded bag (cctm-eval), its report in out/report; the
    number of steady steps it found."""
    from cctm_model.bag.evaluate import EvaluateOptions, evaluate_bag
    from cctm_model.bag.report import format_table

    # camera_sim reports tag orientations, and the fit uses them by default: with the
    # helical arm's large rest torsion a slightly bent backbone is a helix a few mm wide,
    # so from positions alone (1 cm tag noise) its curvature is poorly observable.
    fit = "positions" if args.positions_only else "positions and orientations"
    print(
        f"demo: offline evaluation of the recorded bag (median tags per step, twist fitted to their {fit}):"
    )
    options = EvaluateOptions(use_orientations=not args.positions_only)
    ev = evaluate_bag(bag, args.arm, report_dir=out / "report", options=options)
    print(format_table(ev))
    print(f"demo: bag {bag}, report {out / 'report'} ({', '.join(p.name for p in ev.files)})")
    return len(ev.steps)


def calibration_fit(steps: int, holdout: float = 0.3) -> str | None:
    """What the demo calibrates on a recording of ``steps`` steady steps: as much of the base
    tag's mount as cctm-calibrate's rule allows (a few more fitted steps than parameters, after
    the held-out share): the whole mount (6 scalars), its roll, the muscle alone, or None (too
    few steps to calibrate anything)."""
    held = max(1, round(holdout * steps))
    room = steps - held - 2  # parameters the fitted steps can carry
    if room >= 8:
        return "bending,length_scale,base_mount"
    if room >= 3:
        return "bending,length_scale,base_mount_roll"
    return "bending,length_scale" if room >= 2 else None


def calibrate(args, bag: Path, out: Path, steps: int) -> None:
    """What a lab does next with a recording: fit the muscle and the rig's base-tag mount to it
    (cctm-calibrate), judged on held-out steps; the muscle in out/calibrated_muscle.yaml and
    the arm with its calibrated geometry in out/calibrated_arm.yaml, unless the calibration
    did not improve the held-out figure (then it says so, and nothing is written). A short
    recording (``steps`` steady steps) fits less (:func:`calibration_fit`)."""
    from cctm_model.cli.calibrate import REFUSED
    from cctm_model.cli.calibrate import main as calibrate_main

    fit = calibration_fit(steps)
    if fit is None:
        print(f"demo: {steps} steady steps are too few to calibrate anything; no calibration")
        return
    print(f"demo: calibration of {fit} ({steps} steps) on the recorded bag (cctm-calibrate):")
    code = calibrate_main(
        [
            str(bag),
            "--arm",
            args.arm,
            "-o",
            str(out / "calibrated_muscle.yaml"),
            "--arm-output",
            str(out / "calibrated_arm.yaml"),
            "--fit",
            fit,
            "--plots",
            str(out / "report"),
            "--no-progress",
        ]
    )
    if code == REFUSED:
        print("demo: the calibration was refused (it did not lower the held-out tag RMS); nothing written")


if __name__ == "__main__":
    sys.exit(main())
