"""Benchmark of the loaded equilibrium (not a test): time per solve, cold (first guess from
the loads on the unloaded arm) and warm-started (from the solution at a nearby load), for
the fourth-order scheme (the default, "rkmk4") and the second-order midpoint scheme it
replaced, timed in the same run, with each one's largest node position error against a
converged reference (the rkmk4 solve at 8x the nodes); targets (issue 20) warm <= 0.5 ms and
cold <= 1 ms for a 3-muscle arm at the default num. Also timed: the loaded inverse
(solve_pressures_loaded, what inverse_node's use_loaded_model runs per request; target 100/s).

    source env.sh && python bench/bench_loaded.py [--arm config/arms/spatial_50mm.yaml] [--num 50]
                                                  [--repeat 5]

Times are the best over ``repeat`` runs of 10 solves (other processes share the CPU); the
two schemes are timed interleaved, so a busy moment of the machine hits both. The iterations
printed count the trial shots (rkmk4) or Newton and chord steps (midpoint). The comparison
with PyElastica is bench/bench_vs_pyelastica.py, the agreement test
tests/test_loaded_vs_pyelastica.py.
"""

from __future__ import annotations

import numpy as np
from timing import arm_bench_arguments, best_of

WARM_TARGET, COLD_TARGET = 0.5e-3, 1e-3  # [s] per solve (issue 20)


def main() -> None:
    args, arm = arm_bench_arguments(__doc__, "num", 50)
    arm = arm.with_masses(tip_mass=0.05)
    p = np.linspace(0.0, 200e3, arm.n_actuators)
    gravity = (0.0, 0.0, -9.81)
    tip = np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0])  # [N, N m]

    def solve(scheme, tip_wrench, initial=None, num=args.num):
        return arm.solve_loaded(
            p, gravity=gravity, tip_wrench=tip_wrench, num=num, initial=initial, scheme=scheme
        )

    reference = solve("rkmk4", tip, num=8 * (args.num - 1) + 1)
    ref_nodes = reference.poses[::8, :3, 3]
    sag = np.linalg.norm(reference.tip_pose[:3, 3] - arm.tip_pose(arm.equilibrium_twist(p))[:3, 3])
    print(
        f"arm {arm.name} ({arm.n_actuators} muscles), num = {args.num}, gravity on {arm.spec.mass} kg "
        f"+ {arm.spec.tip_mass} kg tip mass + 0.2 N tip force: the tip moves {sag * 1e3:.1f} mm"
    )
    rows = {}
    for scheme in ("rkmk4", "midpoint"):
        cold = solve(scheme, tip)
        nearby = solve(scheme, 0.95 * tip)
        warm = solve(scheme, tip, nearby)
        assert cold.converged and nearby.converged and warm.converged, (cold.message, warm.message)
        error = np.abs(cold.poses[:, :3, 3] - ref_nodes).max()
        rows[scheme] = [cold, warm, error]
    times = {s: [[], []] for s in rows}
    for _ in range(args.repeat):  # interleaved: a busy moment of the machine hits both schemes
        for scheme, (_cold, _warm, _err) in rows.items():
            nearby = solve(scheme, 0.95 * tip)
            times[scheme][0].append(best_of(lambda s=scheme: solve(s, tip), 1, 10))
            times[scheme][1].append(best_of(lambda s=scheme, n=nearby: solve(s, tip, n), 1, 10))
    t = {s: (min(c), min(w)) for s, (c, w) in times.items()}
    print(f"{'':24}{'cold [ms]':>11}{'warm +5 % [ms]':>16}{'iterations cold/warm':>22}{'max error [m]':>15}")
    for scheme, (cold, warm, error) in rows.items():
        tc, tw = t[scheme]
        print(
            f"  {scheme:22}{tc * 1e3:11.3f}{tw * 1e3:16.3f}{f'{cold.iterations} / {warm.iterations}':>22}"
            f"{error:15.2e}"
        )
    (nc, nw), (oc, ow) = t["rkmk4"], t["midpoint"]
    ratio = rows["rkmk4"][2] / rows["midpoint"][2]
    print(f"  rkmk4 / midpoint: cold {nc / oc:.2f}, warm {nw / ow:.2f}; error {ratio:.1e}")
    print(
        f"  targets: warm <= {WARM_TARGET * 1e3:.1f} ms (ratio {nw / WARM_TARGET:.2f}), "
        f"cold <= {COLD_TARGET * 1e3:.1f} ms (ratio {nc / COLD_TARGET:.2f})"
    )
    # the loaded inverse (inverse_node's use_loaded_model): pressures for a target twist
    targets = [arm.equilibrium_twist(q) for q in np.random.default_rng(0).uniform(20e3, 250e3, (5, 3))]
    per_target = []
    for xi in targets:
        t_target = best_of(lambda x=xi: arm.solve_pressures_loaded(x, gravity=gravity), args.repeat, 1)
        per_target.append(t_target)
    t_inv = float(np.median(per_target))
    print(
        f"  loaded inverse (solve_pressures_loaded, 5 targets, median of their best): {t_inv * 1e3:.2f} ms "
        f"per request: {1.0 / t_inv:.0f} requests/s (target 100/s)"
    )
    t_unloaded = best_of(lambda: arm.evaluate(p, num=args.num), args.repeat, 200)
    print(
        f"  unloaded evaluate()   {t_unloaded * 1e3:8.3f} ms  (rkmk4 cold / unloaded: {nc / t_unloaded:.0f}x)"
    )


if __name__ == "__main__":
    main()
