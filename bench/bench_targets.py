"""Benchmark of the tip-target solve (not a test): time per ``solve_pressures_for_pose``, cold
(no initial pressures) and warm-started (initial = the previous target's solution, along a
path of targets), against issue 11's targets for a 3-muscle arm: under 2 ms cold, under
0.5 ms warm.

    source env.sh && python bench/bench_targets.py [--arm config/arms/spatial_50mm.yaml] [--targets 20]
                                                   [--repeat 5]

The targets are tips of random pressures (reachable); the path moves every pressure by at
most 2 kPa from one target to the next (a setpoint stream at 1 kHz with the slew rates of
the simulated regulators). Pose targets: the twist-inverse start is the exact answer of
the unloaded model, so a cold pose solve is one linear inverse plus a check. Position
targets: three muscles, three equations, solved by iteration. Each figure is the median
over the targets of the best time over ``repeat`` runs (other processes share the CPU), plus
the mean Levenberg-Marquardt iterations; one unreachable target is timed too.
"""

from __future__ import annotations

import numpy as np
from timing import arm_bench_arguments, best_of

COLD_TARGET = 2e-3  # [s] per solve (issue 11, 3 muscles)
WARM_TARGET = 0.5e-3


def timed(solve, targets, initials, repeat):
    times, iterations = [], []
    for target, initial in zip(targets, initials):
        sol = solve(target, initial)
        assert sol.feasible, sol.message
        iterations.append(sol.iterations)
        times.append(best_of(lambda: solve(target, initial), repeat, 5))
    return float(np.median(times)), float(np.mean(iterations))


def main() -> None:
    args, arm = arm_bench_arguments(__doc__, "targets", 20)
    lo, hi = arm.pressure_limits
    rng = np.random.default_rng(0)
    n = arm.n_actuators
    random_p = rng.uniform(lo, hi, (args.targets, n))
    path = np.clip(np.cumsum(rng.uniform(-2e3, 2e3, (args.targets + 1, n)), axis=0) + 0.5 * (lo + hi), lo, hi)
    print(f"arm {arm.name} ({n} muscles), {args.targets} targets, median of best-of-{args.repeat} per target")
    print(f"  {'':40s} {'time':>9s}  {'iterations':>10s}  target  ratio")
    for kind, position_only in (("pose", False), ("position", True)):

        def target_of(p):
            T = arm.tip_pose_for_pressures(p)
            return T[:3, 3] if position_only else T

        def solve(target, initial):
            return arm.solve_pressures_for_pose(target, position_only=position_only, initial=initial)

        cold, it_cold = timed(solve, [target_of(p) for p in random_p], [None] * args.targets, args.repeat)
        # warm: the previous solution of the path starts the next target
        path_targets = [target_of(p) for p in path[1:]]
        previous = [arm.solve_pressures_for_pose(target_of(path[0]), position_only=position_only).pressures]
        for t in path_targets[:-1]:
            previous.append(solve(t, previous[-1]).pressures)
        warm, it_warm = timed(solve, path_targets, previous, args.repeat)
        path_cold, _ = timed(solve, path_targets, [None] * args.targets, args.repeat)
        print(
            f"  {kind + ', cold (random targets)':40s} {cold * 1e3:7.3f} ms  {it_cold:10.1f}  "
            f"{COLD_TARGET * 1e3:4.1f} ms  {cold / COLD_TARGET:.2f}"
        )
        print(f"  {kind + ', cold (path targets)':40s} {path_cold * 1e3:7.3f} ms")
        print(
            f"  {kind + ', warm (path, previous solution)':40s} {warm * 1e3:7.3f} ms  {it_warm:10.1f}  "
            f"{WARM_TARGET * 1e3:4.1f} ms  {warm / WARM_TARGET:.2f}"
            f"   (warm / cold on the path: {warm / path_cold:.2f})"
        )
    far = arm.tip_pose_for_pressures(random_p[0])[:3, 3] + [0.0, 0.1, 0.1]
    sol = arm.solve_pressures_for_pose(far, position_only=True)
    t_far = best_of(lambda: arm.solve_pressures_for_pose(far, position_only=True), args.repeat, 1)
    print(
        f"  {'position, unreachable (10 cm off)':40s} {t_far * 1e3:7.3f} ms  {sol.iterations:10d}  "
        f"({sol.starts} starts, error {sol.position_error * 1e3:.1f} mm)"
    )


if __name__ == "__main__":
    main()
