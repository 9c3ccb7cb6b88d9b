"""Helpers shared by the benchmarks (bench/*.py put their own folder on sys.path): the timing,
and the command line of a bench of one arm."""

from __future__ import annotations

import argparse
import time


def best_of(fn, repeat: int, number: int) -> float:
    """Best wall time per call [s] over ``repeat`` runs of ``number`` calls: the least
    disturbed by other processes on a shared machine."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


def arm_bench_arguments(doc: str, count: str, count_default: int, argv=None):
    """The command line of a bench of one arm: --arm (default the spatial arm), ``--<count>``
    (an int, default ``count_default``) and --repeat (default 5), described by the first line
    of ``doc``; -> (the parsed arguments, the ArmModel of --arm)."""
    from cctm_model import ArmModel

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--arm", default="config/arms/spatial_50mm.yaml")
    ap.add_argument(f"--{count}", type=int, default=count_default)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    return args, ArmModel.from_yaml(args.arm)
