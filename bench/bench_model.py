"""Benchmark of the core model (not a test): figures and ratios against baselines measured in
the same run.

    source env.sh && python bench/bench_model.py [--arm config/arms/helical_50mm.yaml] [-n 20000]

Baselines: (1) rebuilding A and D and solving A xi = D l from scratch for every configuration
(what a naive implementation of eq. model_final does) against the precomputed A^+ D; (2) a
Python loop over configurations against one batched call; (3) scipy.linalg.expm against the
closed-form SE(3) exponential for the backbone poses.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.linalg import expm

from cctm_model import ArmModel
from cctm_model.lie import adjoint_inverse, hat


def best_of(fn, repeat=5, number=1) -> float:
    """Best wall time per call [s] over ``repeat`` runs of ``number`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


def naive_twist(arm: ArmModel, lengths: np.ndarray) -> np.ndarray:
    K = arm.spec.muscle.stiffness.matrix
    A = np.zeros((6, 6))
    D = np.zeros((6, arm.n_actuators))
    for i, a in enumerate(arm.spec.actuators):
        Ai = adjoint_inverse(a.transform)
        A += Ai.T @ K @ Ai
        D[:, i] = Ai.T @ K[:, 0]
    return np.linalg.pinv(A) @ D @ lengths


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm", default="config/arms/helical_50mm.yaml")
    ap.add_argument("-n", type=int, default=20000, help="configurations in the batch")
    args = ap.parse_args()
    arm = ArmModel.from_yaml(args.arm)
    rng = np.random.default_rng(0)
    p = rng.uniform(*arm.pressure_limits, size=(args.n, arm.n_actuators))
    l = arm.free_lengths(p)
    rows = []

    t_naive = best_of(lambda: naive_twist(arm, l[0]), number=200)
    t_fast = best_of(lambda: arm.twist_from_lengths(l[0]), number=2000)
    assert np.allclose(naive_twist(arm, l[0]), arm.twist_from_lengths(l[0]), atol=1e-12)
    rows.append(("forward, one configuration", "rebuild A, D + pinv", t_naive, "precomputed A^+ D", t_fast))

    sub = l[:2000]
    t_loop = best_of(lambda: [arm.twist_from_lengths(x) for x in sub], repeat=3) / len(sub)
    t_batch = best_of(lambda: arm.twist_from_lengths(l), repeat=5) / len(l)
    rows.append((f"forward from lengths, per config (N={args.n})", "Python loop", t_loop, "batched", t_batch))

    t_loop_p = best_of(lambda: [arm.equilibrium_twist(x) for x in p[:2000]], repeat=3) / 2000
    t_batch_p = best_of(lambda: arm.equilibrium_twist(p), repeat=5) / len(p)
    rows.append((f"forward from pressures, per config (N={args.n})", "Python loop", t_loop_p, "batched", t_batch_p))

    xi = arm.twist_from_lengths(l[0])
    s = np.linspace(0, 1, 20)
    t_expm = best_of(lambda: [expm(hat(si * xi)) for si in s], number=20)
    t_closed = best_of(lambda: arm.backbone_poses(xi, 20), number=200)
    rows.append(("backbone, 20 poses", "scipy expm", t_expm, "closed-form exp", t_closed))

    targets = arm.twist_from_lengths(l[:200])
    t_inv = best_of(lambda: [arm.solve_pressures(x) for x in targets], repeat=3) / len(targets)
    rows.append(("inverse (BVLS + q(l)), per request", "-", float("nan"), "solve_pressures", t_inv))

    print(f"cctm_model benchmark, arm {arm.name} ({arm.n_actuators} muscles)")
    print(f"{'what':<44} {'baseline':<22} {'time':>10}   {'ours':<18} {'time':>10}  {'speed-up':>8}")
    for what, bname, tb, oname, to in rows:
        ratio = f"{tb / to:8.1f}x" if np.isfinite(tb) else "        "
        tb_s = f"{tb * 1e6:8.2f} us" if np.isfinite(tb) else " " * 11
        print(f"{what:<44} {bname:<22} {tb_s}   {oname:<18} {to * 1e6:8.3f} us {ratio}")


if __name__ == "__main__":
    main()
