"""The Levenberg-Marquardt loop of the tag fits' tracking and of their search's first
descent: plain least squares with a secant estimate of the residuals' curvature, or scipy's
soft_l1 robust cost by reweighting, inside box bounds, on an evaluation budget. Any problem
with ``residual_and_jacobian(x, mask)`` works (the linear strain's); the constant twist's
problem runs the same loop compiled (:mod:`._tag_kernel`)."""

from __future__ import annotations

import numpy as np

__all__ = ["ITERATIONS", "levenberg_marquardt", "robust_cost", "secant_update"]

#: outer iterations of one run (each one accepted step)
ITERATIONS = 50


def robust_cost(r: np.ndarray, scale: float) -> float:
    """scipy's soft_l1 cost: sum of 2 scale^2 (sqrt(1 + (r / scale)^2) - 1) / 2."""
    return float(np.sum(scale**2 * (np.sqrt(1.0 + (r / scale) ** 2) - 1.0)))


def levenberg_marquardt(
    problem, x, mask, scale, bounds, ftol: float = 1e-13, evaluations: int = 10 * ITERATIONS
):
    """Levenberg-Marquardt from x on the residuals of ``problem`` (its
    ``residual_and_jacobian(x, mask)``; a problem with a compiled ``levenberg_marquardt`` method
    runs that instead, the same loop) for the tags in ``mask``: the soft_l1 cost
    of ``scale`` [m] (scipy's, by iteratively reweighted least squares: each iteration
    weights the residuals by the loss's slope where they are) or, scale None, plain least
    squares; steps clipped to ``bounds``; until a step gains ``ftol`` of the cost or less, or
    no longer moves x; at most ``evaluations`` of the residuals and Jacobian after x's.
    -> (x, converged, evaluations used); not converged when the iterations or evaluations
    ran out or no step inside the bounds lowers the cost away from a minimum. ``problem.last_jacobian``:
    (x, the residuals and their Jacobian there, the mask), which neither the caller nor a
    run started there computes again.

    Plain least squares adds to J^T J a secant estimate S of the residuals' curvature term
    sum r_i H_i (the structured update of Dennis, Gay and Welsch, NL2SOL's): Gauss-Newton
    alone converges only linearly where the residuals stay large (tag noise against a twist
    the tags barely see), S makes it superlinear; a step that fails drops S."""
    lo, hi = bounds

    def cost_of(r):
        return 0.5 * float(r @ r) if scale is None else robust_cost(r, scale)

    def done(converged: bool):
        problem.last_jacobian = (x, r, J, mask.copy())
        return x, converged, used

    n = np.size(x)
    last = getattr(problem, "last_jacobian", None)
    if last is not None and np.array_equal(last[0], x) and np.array_equal(last[3], mask):
        r, J = last[1], last[2]  # where the previous run stopped: nothing to evaluate again
    else:
        r, J = problem.residual_and_jacobian(x, mask)
    used = 0
    if getattr(problem, "levenberg_marquardt", None) is not None:  # the loop compiled (a constant twist)
        converged, x, r, J, used = problem.levenberg_marquardt(
            x, mask, scale, bounds, ftol, evaluations, r, J
        )
        return done(converged)
    cost = cost_of(r)
    S = np.zeros((n, n))
    lam = 1e-6  # from a nearby start (the previous capture's), Gauss-Newton steps are good
    for _ in range(ITERATIONS):
        if scale is None:
            Jw, rw = J, r
        else:
            w = 1.0 / np.sqrt(np.sqrt(1.0 + (r / scale) ** 2))  # sqrt of the IRLS weight
            Jw, rw = w[:, None] * J, w * r
        A, g = Jw.T @ Jw, Jw.T @ rw
        diag = np.maximum(np.diag(A), 1e-12 * max(float(np.diag(A).max()), 1e-300))
        while True:
            try:
                dx = -np.linalg.solve(A + S + lam * np.diag(diag), g)
            except np.linalg.LinAlgError:
                return done(False)
            x1 = x + dx
            if np.any(x1 < lo) or np.any(x1 > hi):
                S[:] = 0.0
                lam *= 10.0
                if lam > 1e8:
                    return done(False)
                continue
            if used >= evaluations:
                return done(False)
            used += 1
            r1, J1 = problem.residual_and_jacobian(x1, mask)
            cost1 = cost_of(r1)
            if cost1 <= cost:
                break
            S[:] = 0.0
            lam *= 10.0
            if lam > 1e8:  # no decrease along any damped step: x is the minimum
                return done(bool(np.abs(g).max() <= 1e-8 * (1.0 + cost)))
        # converged when the step moves no tag by more than 0.1 nm (J dx: the residuals' change)
        small = np.abs(dx).max() <= 1e-12 * (1.0 + np.abs(x).max()) or np.abs(J @ dx).max() <= 1e-10
        if scale is None:
            S = secant_update(S, dx, J1.T @ r1 - g, (J1 - J).T @ r1)
        x, r, J, gain, cost = x1, r1, J1, cost - cost1, cost1
        lam = max(lam / 10.0, 1e-12)
        if small or gain <= ftol * cost or cost == 0.0:
            return done(True)
    return done(False)


def secant_update(S, s, y, y_sharp):
    """The Dennis-Gay-Welsch update of the curvature estimate S for the step s, the change
    of the gradient y and the change of its Gauss-Newton-free part y_sharp = (J1 - J)^T r1,
    S sized down first (NL2SOL's tau); S unchanged when y^T s <= 0 (no curvature to learn)."""
    ys = float(y @ s)
    if ys <= 0.0:
        return S
    sSs = float(s @ S @ s)
    if sSs != 0.0:
        S = min(1.0, abs(float(s @ y_sharp)) / abs(sSs)) * S
    z = y_sharp - S @ s
    return S + (np.outer(z, y) + np.outer(y, z)) / ys - float(z @ s) * np.outer(y, y) / (ys * ys)
