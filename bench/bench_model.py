"""Benchmark of the core model (not a test): each figure against its target and against a
baseline measured in the same run.

    source env.sh && python bench/bench_model.py [--arm config/arms/helical_50mm.yaml] [--repeat 7]

Baselines are the previous generic implementations, kept here verbatim in spirit: validation
with np.all/argwhere, numpy.polynomial for l(p), the batched numpy shape code, lie.se3_exp
of s xi (and scipy's expm) for the poses, scipy's lsq_linear (BVLS) with the vectorised
Newton inverse of l(p) for the inverse. Times are the best over ``repeat`` runs (other
processes share the CPU); each run averages many calls.
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.optimize import lsq_linear
from timing import best_of

from cctm_model import ArmModel
from cctm_model.kinematics.backbone import backbone_shape
from cctm_model.lie.se3 import hat, se3_exp


class Baseline:
    """The previous implementation of the per-configuration path, for comparison."""

    def __init__(self, arm: ArmModel):
        self.arm = arm
        c = arm.contraction
        self.poly = np.polynomial.Polynomial(c.coefficients)
        self.scale = c.pressure_scale
        p_grid = np.linspace(*c.pressure_range, 513)
        self.table = (p_grid, self.poly(p_grid / self.scale))

    def check(self, x, what):
        arm = self.arm
        x = np.asarray(x, dtype=float)
        if x.ndim not in (1, 2) or x.shape[-1] != arm.n_actuators:
            raise ValueError(f"{what} has shape {x.shape}")
        if not np.all(np.isfinite(x)):
            bad = sorted({arm.actuator_names[j] for j in np.argwhere(~np.isfinite(x))[:, -1]})
            raise ValueError(f"{what} not finite for actuator(s) {', '.join(bad)}")
        return x

    def free_lengths(self, p):
        p = self.check(p, "pressures")
        lo, hi = self.arm.pressure_limits
        if np.any(p < lo) or np.any(p > hi):
            raise ValueError("pressures outside the range")
        return self.poly(p / self.scale)

    def twist_from_lengths(self, lengths):
        return self.check(lengths, "lengths") @ self.arm.twist_map.T

    def equilibrium_twist(self, p):
        return self.twist_from_lengths(self.free_lengths(p))

    @staticmethod
    def shape(xi):
        # The batched path of geometry.backbone_shape is the previous code, unchanged.
        shape = backbone_shape(np.asarray(xi, dtype=float)[None])
        return tuple(
            float(getattr(shape, f)[0])
            for f in (
                "arc_length",
                "curvature",
                "bending_plane_angle",
                "torsion",
                "helix_radius",
                "helix_pitch",
            )
        )

    @staticmethod
    def poses(xi, s):
        return se3_exp(s[:, None] * xi[None, :])

    def centerlines(self, xi, s):
        g = self.poses(xi, s)
        offsets = np.concatenate(
            [self.arm.actuator_transforms[:, :3, 3], np.ones((self.arm.n_actuators, 1))], axis=1
        )
        return np.einsum("...sij,nj->...nsi", g, offsets)[..., :3]

    def pressure(self, length):
        c = self.arm.contraction
        length = np.asarray(length, dtype=float)
        lo, hi = c.length_range
        length = np.clip(length, lo, hi)
        p_grid, l_grid = self.table
        order = np.argsort(l_grid)
        l_sorted, p_sorted = l_grid[order], p_grid[order]
        idx = np.clip(np.searchsorted(l_sorted, length), 1, len(l_sorted) - 1)
        pa, pb = p_sorted[idx - 1], p_sorted[idx]
        lo_p, hi_p = np.minimum(pa, pb), np.maximum(pa, pb)
        la, lb = l_sorted[idx - 1], l_sorted[idx]
        frac = np.where(lb != la, (length - la) / np.where(lb != la, lb - la, 1.0), 0.0)
        p = pa + frac * (pb - pa)
        slope = self.poly.deriv()
        for _ in range(30):
            f = self.poly(p / self.scale) - length
            d = slope(p / self.scale) / self.scale
            step = np.where(d != 0, f / np.where(d != 0, d, 1.0), 0.0)
            p_new = np.clip(p - step, lo_p, hi_p)
            if np.all(np.abs(p_new - p) <= 1e-13 * self.scale):
                return p_new
            p = p_new
        return p

    def solve_pressures(self, xi_d):
        arm = self.arm
        w = np.ones(6)
        p_min, p_max = arm.pressure_limits
        ends = self.poly(np.array([p_min, p_max]) / self.scale)
        lo, hi = float(ends.min()), float(ends.max())
        n = arm.n_actuators
        res = lsq_linear(
            w[:, None] * arm.twist_map,
            w * xi_d,
            bounds=(np.full(n, lo), np.full(n, hi)),
            method="bvls",
            tol=1e-14,
        )
        pressures = np.clip(self.pressure(np.clip(res.x, lo, hi)), p_min, p_max)
        twist = self.equilibrium_twist(pressures)
        return pressures, float(np.linalg.norm(w * (twist - xi_d)))

    def per_set(self, p):
        lengths = self.free_lengths(p)
        xi = self.twist_from_lengths(lengths)
        return lengths, xi, self.shape(xi), self.poses(xi, np.ones(1))[0]


@dataclass(frozen=True)
class Cases:
    """What the figures are timed on: pressures (200, n) [Pa], p the first of them, its twist
    xi (6,), s (20,) arc positions, the reachable twists of the pressures and unreachable ones."""

    pressures: np.ndarray
    p: np.ndarray
    xi: np.ndarray
    s: np.ndarray
    reachable: np.ndarray
    unreachable: np.ndarray


def cases(arm: ArmModel, rng: np.random.Generator) -> Cases:
    pressures = rng.uniform(*arm.pressure_limits, size=(200, arm.n_actuators))
    reachable = arm.equilibrium_twist(pressures)
    unreachable = reachable + rng.normal(size=reachable.shape) * 0.2
    p = pressures[0]
    return Cases(pressures, p, arm.equilibrium_twist(p), np.linspace(0.0, 1.0, 20), reachable, unreachable)


def check_same(arm: ArmModel, old: Baseline, c: Cases) -> None:
    """The comparisons are only meaningful if both sides compute the same thing."""
    assert np.allclose(old.equilibrium_twist(c.p), c.xi, rtol=0, atol=1e-15)
    assert np.allclose(old.poses(c.xi, c.s), arm.backbone_poses(c.xi, 20), rtol=0, atol=1e-14)
    for target in list(c.reachable[:20]) + list(c.unreachable[:20]):
        ours, ref = arm.solve_pressures(target).residual, old.solve_pressures(target)[1]
        assert ours <= ref * (1 + 1e-9) + 1e-11, (ours, ref)


def timed_rows(arm: ArmModel, old: Baseline, c: Cases, rng: np.random.Generator, rep: int) -> list[tuple]:
    """(what, target [s] or None, ours name, ours [s], baseline name, baseline [s]) per figure."""
    p, xi, s, pressures, reachable, unreachable = c.p, c.xi, c.s, c.pressures, c.reachable, c.unreachable

    def per_set_new():
        lengths = arm.free_lengths(p)
        twist = arm.twist_from_lengths(lengths)
        return lengths, twist, arm.shape(twist), arm.tip_pose(twist)

    def cycle(targets, solve):
        """A call that solves the next of the targets, round and round."""
        it = itertools.cycle(targets)
        return lambda: solve(next(it))

    new_weights = iter(rng.uniform(0.5, 2.0, size=(10**6, 6)))
    weighted = cycle(unreachable, lambda x: arm.solve_pressures(x, weights=next(new_weights)))
    old_all = lambda: (old.per_set(p), old.poses(xi, s), old.centerlines(xi, s))  # noqa: E731
    n = len(pressures)
    return [
        ("forward, one configuration", 4e-6,
         "equilibrium_twist(p)", best_of(lambda: arm.equilibrium_twist(p), rep, 20000),
         "previous generic", best_of(lambda: old.equilibrium_twist(p), rep, 5000)),
        ("backbone, 20 poses", 20e-6,
         "backbone_poses(xi, 20)", best_of(lambda: arm.backbone_poses(xi, 20), rep, 5000),
         "lie.se3_exp(s xi)", best_of(lambda: old.poses(xi, s), rep, 2000)),
        ("backbone, 20 poses", 20e-6,
         "backbone_poses(xi, 20)", best_of(lambda: arm.backbone_poses(xi, 20), rep, 5000),
         "scipy expm", best_of(lambda: [expm(hat(sj * xi)) for sj in s], rep, 50)),
        ("inverse, reachable targets", 100e-6,
         "solve_pressures(xi)", best_of(cycle(reachable, arm.solve_pressures), rep, 1000),
         "lsq_linear + Newton", best_of(cycle(reachable, old.solve_pressures), rep, 200)),
        ("inverse, unreachable targets", 100e-6,
         "solve_pressures(xi)", best_of(cycle(unreachable, arm.solve_pressures), rep, 1000),
         "lsq_linear + Newton", best_of(cycle(unreachable, old.solve_pressures), rep, 200)),
        ("inverse, new weights every call", 100e-6,
         "solve_pressures(xi, w)", best_of(weighted, rep, 500),
         "lsq_linear + Newton", best_of(cycle(unreachable, old.solve_pressures), rep, 200)),
        ("core per set (lengths, twist, shape, tip)", 50e-6,
         "separate calls", best_of(per_set_new, rep, 5000),
         "previous generic", best_of(lambda: old.per_set(p), rep, 2000)),
        ("core per set + 20 poses + centre-lines", 50e-6,
         "evaluate(p)", best_of(lambda: arm.evaluate(p), rep, 5000),
         "previous generic", best_of(old_all, rep, 2000)),
        ("shape of one twist", None,
         "shape(xi)", best_of(lambda: arm.shape(xi), rep, 20000),
         "previous generic", best_of(lambda: old.shape(xi), rep, 5000)),
        ("actuator centre-lines, 20 samples", None,
         "actuator_centerlines", best_of(lambda: arm.actuator_centerlines(xi, 20), rep, 5000),
         "previous generic", best_of(lambda: old.centerlines(xi, s), rep, 2000)),
        ("forward, batch of 200, per configuration", None,
         "equilibrium_twist(P)", best_of(lambda: arm.equilibrium_twist(pressures), rep, 500) / n,
         "Python loop", best_of(lambda: [arm.equilibrium_twist(x) for x in pressures], rep, 20) / n),
    ]  # fmt: skip


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm", default="config/arms/helical_50mm.yaml")
    ap.add_argument("--repeat", type=int, default=7, help="runs per figure; the best counts")
    args = ap.parse_args()
    arm = ArmModel.from_yaml(args.arm)
    old = Baseline(arm)
    rng = np.random.default_rng(0)
    c = cases(arm, rng)
    check_same(arm, old, c)
    rows = timed_rows(arm, old, c, rng, args.repeat)

    print(f"cctm_model benchmark, arm {arm.name} ({arm.n_actuators} muscles), best of {args.repeat}")
    print(
        f"{'what':<42} {'ours':<24} {'time':>10} {'target':>8}    "
        f"{'baseline':<20} {'time':>10} {'speed-up':>8}"
    )
    for what, target, oname, to, bname, tb in rows:
        tgt = f"{target * 1e6:6.0f} us" if target else " " * 9
        mark = "" if target is None else (" ok" if to <= target else " MISSED")
        print(
            f"{what:<42} {oname:<24} {to * 1e6:7.2f} us {tgt}{mark:<4} "
            f"{bname:<20} {tb * 1e6:7.2f} us {tb / to:7.1f}x"
        )


if __name__ == "__main__":
    main()
