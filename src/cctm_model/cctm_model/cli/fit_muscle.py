"""`cctm-fit-muscle`: fit the free-contraction polynomial to a calibration CSV and write a
muscle YAML (:mod:`cctm_model.estimation.muscle` does the fit).

    cctm-fit-muscle config/calibration/muscle-free-contraction.csv -o config/muscle.yaml

The CSV has '#' comment lines, then a header ``pressure_<unit>,length_<unit>`` (pressure
units psi, kpa, pa; length units m, cm, mm), gauge pressure.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config import DEFAULT_AXIAL_STIFFNESS, ConfigError, Stiffness, load_muscle
from ..estimation.muscle import fit_free_contraction, fitted_muscle_yaml, read_calibration_csv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cctm-fit-muscle", description=__doc__.split("\n\n")[0])
    ap.add_argument("csv", help="calibration CSV (gauge pressure, free length)")
    ap.add_argument("-o", "--output", help="muscle YAML to write (default: print to stdout)")
    ap.add_argument("--order", type=int, default=5, help="polynomial order (paper: 5)")
    ap.add_argument(
        "--pressure-range", type=float, nargs=2, default=[0.0, 380e3], metavar=("MIN", "MAX"), help="gauge Pa"
    )
    ap.add_argument("--name", default="olin_pam_460mm")
    ap.add_argument(
        "--bending", type=float, help="Kbar_kappa [m^2] (default: keep the output file's, else 1.0e-4)"
    )
    args = ap.parse_args(argv)

    p, l, comments = read_calibration_csv(args.csv)
    stiffness, axial_stiffness = Stiffness(), DEFAULT_AXIAL_STIFFNESS
    if args.output and Path(args.output).exists():
        try:
            existing = load_muscle(args.output)
            stiffness, axial_stiffness = existing.stiffness, existing.axial_stiffness
        except ConfigError as e:
            print(f"warning: ignoring stiffness of {args.output}: {e}", file=sys.stderr)
    if args.bending is not None:
        stiffness = Stiffness(stiffness.axial, stiffness.shear, stiffness.torsion, args.bending)
    fit = fit_free_contraction(p, l, args.order, tuple(args.pressure_range))
    text = fitted_muscle_yaml(
        fit,
        name=args.name,
        stiffness=stiffness,
        axial_stiffness=axial_stiffness,
        source=f"fit to {Path(args.csv).name}; " + " ".join(comments),
        command="cctm-fit-muscle " + " ".join(argv if argv is not None else sys.argv[1:]),
    )
    if args.output:
        Path(args.output).write_text(text)
        print(
            f"wrote {args.output}: rms {fit.rms * 1e3:.3f} mm, max {fit.max_error * 1e3:.3f} mm",
            file=sys.stderr,
        )
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
