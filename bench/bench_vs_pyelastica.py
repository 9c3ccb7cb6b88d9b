"""Benchmark (not a test): our loaded solve against PyElastica on the same arm and loads, in
one run. Per load case (bench/elastica_rod.py's load_cases, the cases of
tests/test_loaded_vs_pyelastica.py): our time per solve, cold and warm-started (from the
solution at 95 % of the loads), PyElastica's wall time to rest with 50 and 100 elements, the
time ratio, and the tip difference in mm and % of the arm's length L, against the 100-element
rod and against the tip extrapolated from 50 and 100 elements.

    source env.sh && python bench/bench_vs_pyelastica.py [--num 50] [--repeat 5] [--n-elements 50]
                                                         [--no-cold-jit]

PyElastica's times are of the time stepping alone (building the rod and its simulator, a few
ms, excluded), with numba's JIT done beforehand: its cost is printed separately, once from
scratch (a subprocess with an empty NUMBA_CACHE_DIR) and once as the first call in this
process (numba's on-disk cache, written by earlier runs). Times are wall clock on a shared
machine: ours the best of ``repeat``, PyElastica's one run each.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import elastica_rod  # noqa: E402
from timing import best_of  # noqa: E402

_JIT_PROBE = """
import sys, time, warnings
warnings.simplefilter("ignore")
t0 = time.perf_counter()
sys.path.insert(0, {bench!r})
import elastica_rod
cases = elastica_rod.load_cases({arms!r})
arm, p, g, w = cases["gravity + tip mass + tip wrench, bent"]
elastica_rod.settle(arm, p, gravity=g, tip_wrench=w, n_elements=10, max_steps=20, check_every=10)
print(time.perf_counter() - t0)
"""


def jit_from_scratch(arms: Path) -> float:
    """Seconds to import pyelastica and take the first steps with an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run(
            [sys.executable, "-c", _JIT_PROBE.format(bench=str(HERE), arms=str(arms))],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
    return float(out.stdout.strip().splitlines()[-1])


def scaled(g, w, factor):
    return tuple(factor * x for x in g), None if w is None else tuple(factor * x for x in w)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default=str(HERE.parent / "config" / "arms"))
    ap.add_argument("--num", type=int, default=50, help="our nodes")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--n-elements", type=int, default=50, help="PyElastica's coarse rod (the fine one has twice)"
    )
    ap.add_argument("--no-cold-jit", action="store_true", help="skip the from-scratch JIT subprocess")
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # numba / pyelastica deprecation chatter

    cold_jit = None if args.no_cold_jit else jit_from_scratch(Path(args.arms))
    t0 = time.perf_counter()
    cases = elastica_rod.load_cases(args.arms)
    arm, p, g, w = cases["gravity + tip mass + tip wrench, bent"]
    elastica_rod.settle(arm, p, gravity=g, tip_wrench=w, n_elements=10, max_steps=20, check_every=10)
    cached_jit = time.perf_counter() - t0
    print(
        "PyElastica JIT (excluded below): "
        + ("" if cold_jit is None else f"from scratch {cold_jit:.1f} s, ")
        + f"first call with numba's on-disk cache {cached_jit:.2f} s"
    )
    for name, (arm, p, g, w) in cases.items():
        compare(name, arm, p, g, w, args)


def compare(name: str, arm, p, g, w, args) -> None:
    """One load case: our cold and warm solves timed, PyElastica's rods at n and 2n elements,
    the times' ratio and the tips' differences, printed."""
    n1, n2 = args.n_elements, 2 * args.n_elements
    xi0 = arm.equilibrium_twist(p)
    L = float(np.linalg.norm(xi0[:3]))

    def solve(g, w, initial_wrench=None):
        return arm.solve_loaded(p, gravity=g, tip_wrench=w, num=args.num, initial_wrench=initial_wrench)

    sol = solve(g, w)
    near = solve(*scaled(g, w, 0.95))
    warm = solve(g, w, near.wrenches[0])
    assert sol.converged and near.converged and warm.converged
    t_cold = best_of(lambda: solve(g, w), args.repeat, 10)
    t_warm = best_of(lambda: solve(g, w, near.wrenches[0]), args.repeat, 10)
    ref = elastica_rod.reference_tip(arm, p, gravity=g, tip_wrench=w, n_elements=n1)
    ours = sol.tip_pose[:3, 3]
    d_ref = float(np.linalg.norm(ours - ref.tip))
    d_fine = float(np.linalg.norm(ours - ref.fine.tip))
    moved = float(np.linalg.norm(ours - arm.tip_pose(xi0)[:3, 3]))
    f = ref.fine
    print(
        f"\n{name}: arm {arm.name}, p = {np.round(np.asarray(p) / 1e3).astype(int).tolist()} kPa, "
        f"gravity {list(g)} m/s^2 on {arm.spec.mass} kg + tip {arm.spec.tip_mass} kg, tip wrench {w}; "
        f"L = {L * 1e3:.1f} mm, the tip moves {moved * 1e3:.1f} mm"
    )
    print(
        f"  ours, num = {args.num}:  cold {t_cold * 1e3:7.3f} ms ({sol.iterations} it), "
        f"warm {t_warm * 1e3:7.3f} ms ({warm.iterations} it)"
    )
    for r, n in ((ref.coarse, n1), (f, n2)):
        print(
            f"  PyElastica, {n:3d} el.: {r.wall_time:6.2f} s to rest "
            f"({r.steps} steps of {r.rod.dt * 1e6:.1f} us, "
            f"{r.sim_time:.2f} s simulated, {'converged' if r.converged else 'NOT converged'}, "
            f"max speed {r.max_speed:.1e} m/s, max |e - 1| {r.max_strain:.1e})"
        )
    print(
        f"  time ratio PyElastica {n2} el. / ours cold: {f.wall_time / t_cold:,.0f}x; "
        f"both rods (extrapolated tip) / ours cold: {ref.wall_time / t_cold:,.0f}x"
    )
    print(
        f"  tip difference ours - PyElastica extrapolated: {d_ref * 1e3:.2f} mm "
        f"= {100 * d_ref / L:.3f} % of L; "
        f"ours - PyElastica {n2} el.: {d_fine * 1e3:.2f} mm = {100 * d_fine / L:.3f} % of L "
        f"(its first-order error {ref.error * 1e3:.2f} mm = {100 * ref.error / L:.3f} % of L)"
    )


if __name__ == "__main__":
    main()
