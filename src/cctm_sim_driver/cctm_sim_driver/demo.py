"""`make demo`: the whole simulated suite for one arm, running the paper's sweep.

    python -m cctm_sim_driver.demo [--arm config/arms/helical_50mm.yaml] [--scenario ...] [--out out/demo]
                                   [--positions-only]

Brings up regulator_sim, camera_sim, model_node and inverse_node, commands one muscle at a
time from 0 to p_max, prints a line per step (measured pressures, predicted bending angle and
torsion, predicted vs tag-measured tip), records everything into a bag, evaluates the bag
offline (the twist fitted to the tags' positions and orientations; ``--positions-only`` for the
paper's fit), calibrates the muscle on it (cctm-calibrate, for an arm with a tag layout) and
leaves logs, step table, bag, report (CSV + PNG plots) and calibrated muscle in the output folder.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

from . import bringup


def write_steps_csv(path: Path, arm_names: list[str], results) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", *[f"{a}_commanded_Pa" for a in arm_names], *[f"{a}_measured_Pa" for a in arm_names],
                    "curvature_rad", "torsion_rad", "model_tip_x_m", "model_tip_y_m", "model_tip_z_m",
                    "tag_tip_x_m", "tag_tip_y_m", "tag_tip_z_m", "tip_error_m"])
        for r in results:
            nan3 = [float("nan")] * 3
            meas = list(r.measured) if r.measured is not None else [float("nan")] * len(arm_names)
            w.writerow([r.label, *r.commanded, *meas, r.curvature, r.torsion,
                        *(r.model_tip if r.model_tip is not None else nan3),
                        *(r.tag_tip if r.tag_tip is not None else nan3), r.tip_error])
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cctm-demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--arm", default="config/arms/helical_50mm.yaml")
    ap.add_argument("--scenario", default="config/scenarios/sweep.yaml")
    ap.add_argument("--params-file", default="config/sim_realistic.yaml", help="node parameters (default: %(default)s; '' for none)")
    ap.add_argument("--out", default=None, help="output folder (default: out/demo-<arm>-<time>)")
    ap.add_argument("--positions-only", action="store_true",
                    help="fit the twist to the tag positions only, as the paper does (default: positions and orientations)")
    args = ap.parse_args(argv)
    arm_name = Path(args.arm).stem
    out = Path(args.out or f"out/demo-{arm_name}-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    b_argv = ["--arm", args.arm, "--scenario", args.scenario, "--log-dir", str(out / "logs"), "--record", str(bag)]
    if args.params_file:
        b_argv += ["--params-file", args.params_file]
    b_args = bringup.parser().parse_args(b_argv)
    status, results = bringup.run(b_args)
    if results:
        names = [n for n in bringup.ArmModel.from_yaml(args.arm).actuator_names]
        table = write_steps_csv(out / "steps.csv", names, results)
        errors = np.array([r.tip_error for r in results])
        if np.any(np.isfinite(errors)):
            print(f"demo: tip model vs tags: median {np.nanmedian(errors) * 1e3:.1f} mm, max {np.nanmax(errors) * 1e3:.1f} mm over {len(results)} steps")
        print(f"demo: step table {table}")
    if status == 0 and bag.exists():
        from cctm_model.bag.evaluate import evaluate_bag
        from cctm_model.bag.report import format_table

        # camera_sim reports tag orientations, and the fit uses them by default: with the
        # helical arm's large rest torsion a slightly bent backbone is a helix a few mm wide,
        # so from positions alone (1 cm tag noise) its curvature is poorly observable.
        fit = "positions" if args.positions_only else "positions and orientations"
        print(f"demo: offline evaluation of the recorded bag (median tags per step, twist fitted to their {fit}):")
        ev = evaluate_bag(bag, args.arm, report_dir=out / "report", use_orientations=not args.positions_only)
        print(format_table(ev))
        print(f"demo: bag {bag}, report {out / 'report'} ({', '.join(p.name for p in ev.files)})")
        if bringup.ArmModel.from_yaml(args.arm).tags is not None:
            from cctm_model.calibrate import main as calibrate_main

            # What a lab does next with a recording: fit the muscle to it, checked on held-out steps.
            print("demo: calibration of the muscle on the recorded bag (cctm-calibrate):")
            calibrate_main([str(bag), "--arm", args.arm, "-o", str(out / "calibrated_muscle.yaml"),
                            "--plots", str(out / "report"), "--no-progress"])
    print(f"demo: output folder {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
