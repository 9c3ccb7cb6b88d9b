"""Regenerate the sample bags in bags/: one simulated sweep each for a planar, a spatial and
the helical arm, recorded through the live suite (bringup --record).

    make sample-bags        # = python -m cctm_sim_driver.sample_bags --out bags   (from the repo root)
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from cctm_model.contract import CAMERA_TAGS, DIAGNOSTICS, EQUILIBRIUM_STATE, EQUILIBRIUM_TWIST, PRESSURE, SETPOINT

from . import bringup

ARMS = ("planar_50mm", "spatial_50mm", "helical_50mm")
# What the evaluation and replay need; the model node's bulky outputs (backbone, markers) are
# left out to keep the bags small, and its twist and state are kept to compare with replays.
TOPICS = (f"regulators/*/{PRESSURE}", f"regulators/*/{SETPOINT}", CAMERA_TAGS, EQUILIBRIUM_TWIST, EQUILIBRIUM_STATE, DIAGNOSTICS)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="sample_bags", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bags", help="folder of the bags (default: %(default)s)")
    ap.add_argument("--scenario", default="config/scenarios/sample_sweep.yaml")
    ap.add_argument("--params-file", default="config/sim_realistic.yaml")
    ap.add_argument("--arms", nargs="+", default=list(ARMS))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for arm in args.arms:
        bag = out / f"{arm}_sweep"
        if bag.exists():
            shutil.rmtree(bag)
        print(f"sample_bags: recording {bag}", flush=True)
        status, _ = bringup.run(bringup.parser().parse_args([
            "--arm", f"config/arms/{arm}.yaml", "--scenario", args.scenario, "--params-file", args.params_file,
            "--log-dir", f"log/sample_bags/{arm}", "--record", str(bag), "--record-topics", *TOPICS]))
        if status != 0:
            print(f"sample_bags: bringup failed for {arm} (logs in log/sample_bags/{arm})", file=sys.stderr)
            return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
