"""Timing helper shared by the benchmarks (bench/*.py put their own folder on sys.path)."""

from __future__ import annotations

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
