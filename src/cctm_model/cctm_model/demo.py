"""`make demo-offline`: every shipped arm swept one muscle at a time, table and PNG (no ROS).

    python -m cctm_model.demo [--arm config/arms/helical_50mm.yaml] [--out out/demo]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .sweep import main as sweep_main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cctm-demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--arm", action="append", help="arm YAML (repeatable; default: all of config/arms/)")
    ap.add_argument("--config-dir", default="config", help="folder holding arms/ (default: ./config)")
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--steps", type=int, default=5)
    args = ap.parse_args(argv)
    paths = args.arm or sorted(str(p) for p in Path(args.config_dir, "arms").glob("*.yaml"))
    if not paths:
        print(f"no arm files found under {args.config_dir}/arms", file=sys.stderr)
        return 2
    return sweep_main([*paths, "--steps", str(args.steps), "--plot", str(Path(args.out) / "backbones.png")])


if __name__ == "__main__":
    sys.exit(main())
