"""Regenerate the sample bags in bags/: one simulated sweep each for a planar, a spatial and
the helical arm, recorded through the live suite (bringup --record).

They hold what the evaluation and replay need, plus model_node's viewer topics (backbone,
markers, tip), throttled to VISUALIZATION_RATE, so that a bag opened in Foxglove (display
frame ``arm_base``) shows the arm.

    make sample-bags        # = python -m cctm_sim_driver.sample_bags --out bags   (from the repo root)
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import yaml

from cctm_model.topics import (
    CAMERA_TAGS,
    DIAGNOSTICS,
    EQUILIBRIUM_BACKBONE,
    EQUILIBRIUM_MARKERS,
    EQUILIBRIUM_STATE,
    EQUILIBRIUM_TIP,
    EQUILIBRIUM_TWIST,
    PRESSURE,
    SETPOINT,
)

from . import bringup

ARMS = ("planar_50mm", "spatial_50mm", "helical_50mm")
# What the evaluation and replay need, model_node's twist and state to compare with replays,
# and its viewer topics for Foxglove / RViz.
TOPICS = (
    f"regulators/*/{PRESSURE}",
    f"regulators/*/{SETPOINT}",
    CAMERA_TAGS,
    EQUILIBRIUM_TWIST,
    EQUILIBRIUM_STATE,
    EQUILIBRIUM_BACKBONE,
    EQUILIBRIUM_MARKERS,
    EQUILIBRIUM_TIP,
    DIAGNOSTICS,
)
#: [Hz] model_node's visualization_rate while recording: enough to watch, and the bags stay small.
VISUALIZATION_RATE = 10.0
#: The sample bags' truth is sim_realistic's without its gravity and hysteresis (bags/README.md):
#: a model error of the paper's size to find (stiffer bending, some torsion stiffness, length
#: scatter, tag noise, dropout, outliers). Hanging under gravity, the unloaded model is off by
#: up to a quarter of the length on the spatial arm at full pressure, which cctm-eval (unloaded)
#: cannot tell from a wrong muscle; the demo shows that case.
SAMPLE_OVERRIDES = {
    "model_node": {"ros__parameters": {"visualization_rate": VISUALIZATION_RATE}},
    "camera_sim": {"ros__parameters": {"truth_gravity": [0.0, 0.0, 0.0], "truth_hysteresis": 0.0}},
}


def _merge(into: dict, more: dict) -> dict:
    for k, v in more.items():
        into[k] = _merge(dict(into.get(k) or {}), v) if isinstance(v, dict) else v
    return into


def throttled_params(params_file: Path, arm_config: Path, folder: Path) -> Path:
    """One parameters file: ``params_file``, its overlay for the arm (as bringup reads them)
    and SAMPLE_OVERRIDES; written into ``folder``."""
    merged: dict = {}
    for path in bringup.arm_params_files(params_file, arm_config):
        _merge(merged, yaml.safe_load(path.read_text()) or {})
    _merge(merged, SAMPLE_OVERRIDES)
    out = folder / f"{arm_config.stem}_params.yaml"
    out.write_text(yaml.safe_dump(merged, sort_keys=False))
    return out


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
        arm_config = Path(f"config/arms/{arm}.yaml")
        with tempfile.TemporaryDirectory(prefix="sample_bags_") as tmp:
            params_file = throttled_params(Path(args.params_file), arm_config, Path(tmp))
            status, _ = bringup.run(
                bringup.parser().parse_args(
                    [
                        "--arm",
                        str(arm_config),
                        "--scenario",
                        args.scenario,
                        "--params-file",
                        str(params_file),
                        "--log-dir",
                        f"log/sample_bags/{arm}",
                        "--record",
                        str(bag),
                        "--record-topics",
                        *TOPICS,
                    ]
                )
            )
        if status != 0:
            print(f"sample_bags: bringup failed for {arm} (logs in log/sample_bags/{arm})", file=sys.stderr)
            return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
