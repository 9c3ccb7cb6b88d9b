"""Benchmark of the loaded equilibrium (not a test): time per solve, cold (first guess from
the loads on the unloaded arm) and warm-started (initial_wrench from a solution at a nearby
load), against the 2 ms target for a 3-muscle arm at num = 50.

    source env.sh && python bench/bench_loaded.py [--arm config/arms/spatial_50mm.yaml] [--num 50]
                                                  [--repeat 5]

Times are the best over ``repeat`` runs (other processes share the CPU). A warm start shoots
the given base wrench once (in Python floats, ~0.4 ms at num = 50, about one Newton
iteration) to make the first trajectory, then iterates like a cold solve; at +5 % load that
is one Newton and one chord step (the iterations printed count both). The comparison with
PyElastica (a dev dependency: the same arm as a Cosserat rod time-stepped to rest; the tips,
times and their ratio per load case) is bench/bench_vs_pyelastica.py, the agreement test
tests/test_loaded_vs_pyelastica.py.
"""

from __future__ import annotations

import numpy as np
from timing import arm_bench_arguments, best_of

TARGET = 2e-3  # [s] per solve (issue 9)


def main() -> None:
    args, arm = arm_bench_arguments(__doc__, "num", 50)
    p = np.linspace(0.0, 200e3, arm.n_actuators)
    gravity = (0.0, 0.0, -9.81)
    tip = np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0])  # [N, N m]

    def solve(tip_wrench, initial_wrench=None):
        return arm.solve_loaded(
            p, gravity=gravity, tip_wrench=tip_wrench, num=args.num, initial_wrench=initial_wrench
        )

    cold = solve(tip)
    nearby = solve(1.05 * tip)
    same = solve(tip, cold.wrenches[0])
    warm = solve(1.05 * tip, cold.wrenches[0])
    assert cold.converged and nearby.converged and warm.converged and same.converged
    t_cold = best_of(lambda: solve(tip), args.repeat, 10)
    t_warm = best_of(lambda: solve(1.05 * tip, cold.wrenches[0]), args.repeat, 10)
    t_same = best_of(lambda: solve(tip, cold.wrenches[0]), args.repeat, 10)
    t_unloaded = best_of(lambda: arm.evaluate(p, num=args.num), args.repeat, 200)
    sag = np.linalg.norm(cold.tip_pose[:3, 3] - arm.tip_pose(arm.equilibrium_twist(p))[:3, 3])
    target = f"target {TARGET * 1e3:.1f} ms: ratio"
    print(
        f"arm {arm.name} ({arm.n_actuators} muscles), num = {args.num}, gravity on {arm.spec.mass} kg "
        f"+ 0.2 N tip force: tip moves {sag * 1e3:.1f} mm"
    )
    print(
        f"  cold solve                  {t_cold * 1e3:8.3f} ms  ({cold.iterations} Newton iterations)  "
        f"{target} {t_cold / TARGET:.2f}"
    )
    print(
        f"  warm, load +5 %             {t_warm * 1e3:8.3f} ms  ({warm.iterations} iterations)  "
        f"{target} {t_warm / TARGET:.2f}"
    )
    print(f"  warm, same load             {t_same * 1e3:8.3f} ms  ({same.iterations} iterations)")
    print(
        f"  unloaded evaluate()         {t_unloaded * 1e3:8.3f} ms  "
        f"(loaded cold / unloaded: {t_cold / t_unloaded:.0f}x)"
    )


if __name__ == "__main__":
    main()
