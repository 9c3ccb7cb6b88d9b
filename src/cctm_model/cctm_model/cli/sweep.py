"""`cctm-sweep`: offline one-muscle-at-a-time pressure sweep of every arm, a table and a PNG
(no ROS graph). The sweep itself is :mod:`cctm_model.arm.sweep`.

    cctm-sweep config/arms/helical_50mm.yaml --steps 5 --plot out/helical.png
    python -m cctm_model.cli.sweep ...
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..arm.single_section import ArmModel
from ..arm.sweep import format_table, plot_backbones, sweep_table
from ..config import ConfigError, installed_configs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="cctm-sweep", description="Offline one-muscle-at-a-time pressure sweep: table and PNG (no ROS)."
    )
    ap.add_argument(
        "arms",
        nargs="*",
        help=(
            "arm YAML files, package://<pkg>/<path> or installed arms' names (default: every arm in "
            "<config-dir>/arms/)"
        ),
    )
    ap.add_argument(
        "--config-dir",
        help="folder holding arms/ (default: ./config, else the arms installed with cctm_model)",
    )
    ap.add_argument("--steps", type=int, default=5, help="pressure steps per muscle")
    ap.add_argument("--plot", help="write a PNG of the backbones here")
    args = ap.parse_args(argv)
    folder = Path(args.config_dir or "config")
    if args.arms:
        paths = args.arms
    elif args.config_dir is None and not (folder / "arms").is_dir():
        paths = installed_configs("arm")  # bare names: share/cctm_model/config/arms/<name>.yaml
    else:
        paths = sorted(str(p) for p in (folder / "arms").glob("*.yaml"))
    if not paths:
        print(
            f"cctm-sweep: error: no arm files found under {folder}/arms"
            + ("" if args.config_dir else " nor installed with cctm_model"),
            file=sys.stderr,
        )
        return 2
    try:
        models = [ArmModel.from_yaml(a) for a in paths]
    except ConfigError as exc:
        print(f"cctm-sweep: error: {exc}", file=sys.stderr)
        return 2
    for arm in models:
        print(format_table(arm, sweep_table(arm, args.steps)))
        print()
    if args.plot:
        print(f"wrote {plot_backbones(models, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
