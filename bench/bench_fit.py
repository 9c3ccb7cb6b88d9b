"""Benchmark of fit_tags on one camera's captures (not a test): cold, warm and tracked, with
the numpy path of before (no compiled kernel) timed in the same run; figures and ratios, no
pass/fail.

    source env.sh && python bench/bench_fit.py [--arm config/arms/helical_50mm.yaml] [--count 40]
        [--noise 0.01] [--repeat 3] [--strain constant|linear]

Captures: the arm's whole tag layout (8 tags on the helical arm) in a camera frame, a slow
pressure walk (5 kPa per capture and muscle, what a 30-60 Hz camera sees of a moving arm),
positions with ``--noise`` [m] per axis. Per capture (the median over the captures of the best
of ``--repeat``):

- cold: fit_tags without a start (the full multi-start search, what one capture alone costs);
- warm: fit_tags with xi0 the previous capture's twist (the full search; fit_node before);
- tracked: fit_tags(track=True) from the previous twist (fit_node now), and how many captures
  the tracking answered (the rest fell back to the search);
- before: the same cold and tracked fits without the compiled kernel (the residuals by numpy's
  backbone_poses, their Jacobian by central differences, the Levenberg-Marquardt loop and the
  search's solves in Python and scipy alone), what fit_tags cost before the kernel (the
  constant strain only).

``--strain linear``: the same rows for fit_tags(strain="linear") (12 coefficients, the Magnus
steps compiled), tracked from the previous fit's coefficients; no numpy rows.

Targets (issue 21): tracked <= 2 ms, cold <= 10 ms for 8 tags.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import best_of  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CAMERA = np.array([[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, -0.2], [0.0, 0.0, 1.0, 0.6], [0.0, 0.0, 0.0, 1.0]])
WARM_TARGET, COLD_TARGET = 2e-3, 10e-3  # [s]


def captures(arm, count: int, noise: float, rng) -> list[tuple[list[int], np.ndarray]]:
    from cctm_model.estimation.tag_fit import tag_poses

    lo, hi = arm.pressure_limits
    ids = list(arm.tags.ids)
    p = rng.uniform(lo, 0.6 * hi, arm.n_actuators)
    out = []
    for _ in range(count):
        p = np.clip(p + rng.normal(0.0, 5e3, p.size), lo, hi)
        Q = np.linalg.inv(CAMERA) @ tag_poses(arm, arm.equilibrium_twist(p), ids)
        Q[:, :3, 3] += rng.normal(0.0, noise, (len(ids), 3))
        out.append((ids, Q))
    return out


def numpy_problem():
    """tag_fit's problem without the compiled kernel: numpy residuals (TagResiduals), central
    differences for the Jacobian (the 12 twists in one batched call), no compiled loop."""
    from cctm_model.estimation import tag_fit
    from cctm_model.estimation.tag_residuals import TagResiduals

    class NumpyProblem(tag_fit.TwistProblem):
        levenberg_marquardt = None
        residual = TagResiduals.residual
        position_residuals = TagResiduals.position_residuals

        def residual_and_jacobian(self, xi, mask, h: float = 1e-6):
            steps = h * np.eye(6)
            r = self.residual(np.concatenate([xi + steps, xi - steps, xi[None]]), mask)
            return r[12], ((r[:6] - r[6:12]) / (2 * h)).T

    return NumpyProblem


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", default=str(ROOT / "config" / "arms" / "helical_50mm.yaml"))
    ap.add_argument("--count", type=int, default=40, help="captures")
    ap.add_argument("--noise", type=float, default=0.01, help="[m] per axis")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--strain", choices=("constant", "linear"), default="constant")
    args = ap.parse_args()
    strain = args.strain
    from cctm_model import ArmModel
    from cctm_model.estimation import tag_fit
    from cctm_model.estimation.tag_fit import fit_tags

    arm = ArmModel.from_yaml(args.arm)
    caps = captures(arm, args.count, args.noise, np.random.default_rng(0))
    previous = [None]
    tracked = []
    for ids, Q in caps:  # the previous twists, as a tracking fit_node has them
        fit = fit_tags(arm, ids, Q, xi0=previous[-1], track=True, strain=strain)
        tracked.append(fit.tracked)
        previous.append(fit.twist if strain == "constant" else fit.strain_coefficients)
    rows = {"cold": [], "warm": [], "tracked": []}
    if strain == "constant":
        rows.update({"cold, numpy (before)": [], "tracked, numpy (before)": []})
    compiled, numpy = tag_fit.TwistProblem, numpy_problem()
    t0 = time.perf_counter()
    for k, (ids, Q) in enumerate(caps[1:], start=1):
        xi0 = previous[k]
        rows["cold"].append(best_of(lambda: fit_tags(arm, ids, Q, strain=strain), args.repeat, 1))
        rows["warm"].append(best_of(lambda: fit_tags(arm, ids, Q, xi0=xi0, strain=strain), args.repeat, 1))
        rows["tracked"].append(
            best_of(lambda: fit_tags(arm, ids, Q, xi0=xi0, track=True, strain=strain), args.repeat, 1)
        )
        if strain == "linear":
            continue
        tag_fit.TwistProblem = numpy
        try:
            rows["cold, numpy (before)"].append(best_of(lambda: fit_tags(arm, ids, Q), args.repeat, 1))
            rows["tracked, numpy (before)"].append(
                best_of(lambda: fit_tags(arm, ids, Q, xi0=xi0, track=True), args.repeat, 1)
            )
        finally:
            tag_fit.TwistProblem = compiled
    print(
        f"fit_tags (strain {strain}), arm {arm.name}: {len(caps[0][0])} tags in a camera frame, "
        f"{args.noise * 1e3:g} mm noise, "
        f"{len(caps) - 1} captures of a pressure walk ({time.perf_counter() - t0:.0f} s)"
    )
    print(f"{'':40s} {'p50 [ms]':>9s} {'p90 [ms]':>9s}")
    for label, t in rows.items():
        t = np.array(t) * 1e3
        print(f"  {label:38s} {np.median(t):9.2f} {np.quantile(t, 0.9):9.2f}")
    med = {k: float(np.median(v)) for k, v in rows.items()}
    against = (
        f"; against numpy: cold {med['cold'] / med['cold, numpy (before)']:.2f}, "
        f"tracked {med['tracked'] / med['tracked, numpy (before)']:.2f}"
        if strain == "constant"
        else ""
    )
    print(
        f"  tracked answered {sum(tracked[1:])} of {len(caps) - 1} captures; tracked / warm "
        f"{med['tracked'] / med['warm']:.2f}{against}"
    )
    print(
        f"  targets (of the constant strain): tracked <= {WARM_TARGET * 1e3:g} ms "
        f"(ratio {med['tracked'] / WARM_TARGET:.2f}), cold <= {COLD_TARGET * 1e3:g} ms "
        f"(ratio {med['cold'] / COLD_TARGET:.2f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
