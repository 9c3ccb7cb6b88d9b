#!/usr/bin/env python3
"""Rewrite the build-machine Python paths baked into the ROS 2 Jazzy PyPI wheels.

The CMake export files of the ros-jazzy-* message wheels name the wheel builder's
Python headers (/opt/python/cp311-cp311/...). CMake then refuses to generate any
rosidl package that depends on them. This script rewrites those two paths, only inside
the venv's ``share/`` tree, to this interpreter's include dir and numpy's include dir.

Run it with the venv's python (it must be able to import numpy). Idempotent: a second
run changes nothing. Prints how many files it changed.
"""

from __future__ import annotations

import argparse
import os
import sys
import sysconfig
from pathlib import Path

OLD_NUMPY = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
OLD_PYTHON = "/opt/python/cp311-cp311/include/python3.11"


def replacements() -> list[tuple[bytes, bytes]]:
    import numpy  # noqa: PLC0415  (needs the venv's numpy)

    # The numpy path is the longer one and does not contain the python one, but replace
    # it first anyway so that the order can never matter.
    return [
        (OLD_NUMPY.encode(), numpy.get_include().encode()),
        (OLD_PYTHON.encode(), sysconfig.get_paths()["include"].encode()),
    ]


def fix_tree(share: Path, pairs: list[tuple[bytes, bytes]]) -> tuple[int, int]:
    """Return (files scanned, files changed)."""
    scanned = changed = 0
    olds = [old for old, _ in pairs]
    for root, _dirs, files in os.walk(share):
        for name in files:
            path = Path(root, name)
            if path.is_symlink() or not path.is_file():
                continue
            scanned += 1
            try:
                data = path.read_bytes()
            except OSError:
                continue
            if not any(old in data for old in olds):
                continue
            new = data
            for old, repl in pairs:
                new = new.replace(old, repl)
            if new != data:
                tmp = path.with_name(path.name + ".cctm-tmp")
                tmp.write_bytes(new)
                os.chmod(tmp, path.stat().st_mode & 0o7777)
                os.replace(tmp, path)
                changed += 1
    return scanned, changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--prefix",
        default=sys.prefix,
        help="venv prefix whose share/ tree is fixed (default: this interpreter's sys.prefix)",
    )
    args = parser.parse_args(argv)
    prefix = Path(args.prefix).resolve()
    if prefix == Path(sys.base_prefix).resolve():
        print(f"fix_ros_wheel_paths: refusing to touch a non-venv prefix {prefix}", file=sys.stderr)
        return 2
    share = prefix / "share"
    if not share.is_dir():
        print(f"fix_ros_wheel_paths: no share/ tree under {prefix}", file=sys.stderr)
        return 2
    pairs = replacements()
    for _old, repl in pairs:
        if not Path(repl.decode()).is_dir():
            print(f"fix_ros_wheel_paths: warning: {repl.decode()} does not exist", file=sys.stderr)
    scanned, changed = fix_tree(share, pairs)
    print(f"fix_ros_wheel_paths: changed {changed} file(s) of {scanned} under {share}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
