"""Tags on a backbone whose strain varies linearly along the arm (issue 21, item 5).

The constant-twist model has g(s) = exp(s xi). Here the body-frame strain is
xi(s) = xi_0 + s xi_1 (twists [v, w] per unit s, as in ``docs/model.md``), packed as the
12-vector x = [xi_0, xi_1], and the backbone solves g' = g hat(xi(s)), g(0) = I. There is
no closed form, so :func:`linear_strain_poses` integrates it with the Magnus expansion
(6th order by default, the 4th-order two-point Gauss-Legendre step on request);
:class:`LinearStrainProblem` is the tag residual of ``twist_problem.TwistProblem`` on that
backbone (the same interface, with 12 parameters instead of 6).
"""

from __future__ import annotations

import numpy as np

from .tag_residuals import TagResiduals
from .twist_problem import kernel

__all__ = ["STEPS_PER_UNIT", "linear_strain_poses", "LinearStrainProblem", "mean_twist", "constant_start"]

#: Magnus steps per unit s for each order (the default, 6, and 4). Measured against 4096
#: 4th-order steps (the converged answer, which DOP853 at rtol 1e-12 matches to 1e-12) at
#: s = 1/8 ... 1 for a 0.4 m arm, |w_0| = 6 rad and xi_1 the size of xi_0 (|v_1| = 0.4 m,
#: |w_1| = 6 rad; random directions, the worst pose entry of 200) [m / rad]:
#:   order 4: 16 steps 1.1e-5, 32 7.0e-7, 64 4.4e-8, 128 2.7e-9, 256 1.7e-10 (x 1/16 per halving)
#:   order 6: 16 steps 8.3e-8, 24 7.2e-9, 32 1.3e-9, 48 1.1e-10, 64 2.0e-11 (x 1/64 per halving)
#: so 320 steps of order 4 (about 7e-11) or 64 of order 6 reach the 1e-10 aim; order 6 is ~4x
#: cheaper in a batched (Jacobian) call, its two extra brackets cost less than the steps.
STEPS_PER_UNIT = {4: 320, 6: 64}

_EPS_CUBE_ROOT = np.finfo(float).eps ** (1.0 / 3.0)  # central differences' best relative step


def linear_strain_poses(x, s, steps_per_unit: int | None = None, order: int = 6) -> np.ndarray:
    """Backbone poses g(s) [m] for the strain xi(s) = xi_0 + s xi_1, x = [xi_0, xi_1]:
    (12,) x (num,) -> (num, 4, 4); (..., 12) x (num,) -> (..., num, 4, 4). s >= 0, any order.

    g' = g hat(xi(s)), g(0) = I, by the Magnus expansion on a fixed grid of ``steps_per_unit``
    steps per unit s (default: :data:`STEPS_PER_UNIT` of the order, 1e-10 m / rad), plus one
    partial step from the grid point below each s (so a pose does not depend on which other
    s are asked for); g(a + h) = g(a) exp(Omega) over each step [a, a + h].

    Order 4 (two-point Gauss-Legendre): A1, A2 = xi(a + (1/2 -+ sqrt(3)/6) h),
    Omega = h/2 (A1 + A2) + sqrt(3)/12 h^2 [A1, A2]. The bracket's order is the reverse of the
    textbook's (for Y' = A Y it is [A2, A1]): g' = g A is the transpose of the left form, and
    transposing reverses commutators. For a linear strain [A1, A2] = (sqrt(3)/3) h c with
    c = [xi_0, xi_1], so Omega = h m + h^3/12 c, m = xi(a + h/2) (exact for xi_1 = 0).
    Order 6 adds the h^5 terms of the expansion (Blanes, Casas and Ros 2000, the left form's
    triple brackets with their sign reversed as above; a linear strain has no others):
    - h^5 ([xi_1, c] / 240 + [m, [m, c]] / 720).
    """
    x = np.asarray(x, dtype=float)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if x.shape[-1:] != (12,):
        raise ValueError(f"x must end in 12 numbers [xi_0, xi_1], got shape {x.shape}")
    if s.ndim != 1 or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"s must be a 1-d array of finite values >= 0, got {s!r}")
    if order not in STEPS_PER_UNIT:
        raise ValueError(f"order must be 4 or 6, got {order!r}")
    n = int(STEPS_PER_UNIT[order] if steps_per_unit is None else steps_per_unit)
    # compiled (:mod:`._tag_kernel`): one pass along the grid per x; numpy's batched form of
    # the same steps spent ~3 ms on the 25 strains of one central-difference Jacobian
    X = np.ascontiguousarray(x.reshape(-1, 12))
    out = np.empty((X.shape[0], s.size, 4, 4))
    kernel().linear_strain_poses(X, np.ascontiguousarray(s), n, order == 6, out)
    return out.reshape(x.shape[:-1] + (s.size, 4, 4))


def mean_twist(x) -> np.ndarray:
    """(..., 12) -> (..., 6): the strain's mean over s in [0, 1], xi_0 + xi_1 / 2 [m, rad per
    unit s] (what a constant-twist caller keeps as the twist; the tip pose is not exp of it)."""
    x = np.asarray(x, dtype=float)
    return x[..., :6] + 0.5 * x[..., 6:]


def constant_start(xi) -> np.ndarray:
    """(..., 6) -> (..., 12): the constant strain xi as a linear one, [xi, 0]."""
    xi = np.asarray(xi, dtype=float)
    return np.concatenate([xi, np.zeros_like(xi)], axis=-1)


class LinearStrainProblem(TagResiduals):
    """Residuals of measured tag poses Q (K, 4, 4) in the arm base frame against the tags of
    layout positions ``k`` on the backbone of x = [xi_0, xi_1] (12,) (see TagResiduals):
    ``twist_problem.TwistProblem``'s interface, with 12 parameters; residual and tag_positions also take
    a batch x (B, 12)."""

    n_params = 12

    def _tags(self, x) -> np.ndarray:
        """(..., K, 4, 4) every tag's pose at x (..., 12); always all tags, so that a masked
        call sees the very same poses as an unmasked one."""
        return linear_strain_poses(x, self.s) @ self.mounts

    def bounds(self, mask, starts) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (12,) box for x; ``starts`` (n, 12), or constant twists (n, 6).

        As ``_Problem.bounds``: tags sample the arm at discrete s, so a rotation rate beyond
        the Nyquist rate W = pi / (largest gap in s) aliases. |w_0| <= W as there, and
        |w_1| <= 2 W: the smallest box that holds every linear rate w(s) = w_0 + s w_1 staying
        within +-W at both ends (e.g. -W at the base to +W at the tip needs w_1 = 2 W). Each
        bound is widened to 1.5 times the starts' largest value, as there; v is free.
        """
        starts = np.atleast_2d(np.asarray(starts, dtype=float))
        if starts.shape[-1] == 6:
            starts = constant_start(starts)
        gaps = np.diff(np.concatenate([[0.0], np.unique(self.s[mask])]))
        nyquist = np.pi / gaps.max() * 0.999
        w0 = np.maximum(nyquist, 1.5 * np.max(np.abs(starts[:, 3:6]), axis=0))
        w1 = np.maximum(2.0 * w0, 1.5 * np.max(np.abs(starts[:, 9:12]), axis=0))
        free = np.full(3, np.inf)
        upper = np.concatenate([free, w0, free, w1])
        return -upper, upper

    def jacobian(self, x, mask) -> np.ndarray:
        """(m, 12) the residual's Jacobian by central differences, all 24 evaluations in one
        batched call; steps eps^(1/3) (1 + |x_j|), which balance truncation against rounding
        (about 1e-11 of the largest entry)."""
        return self._differences(x, mask, centre=False)[1]

    def residual_and_jacobian(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        """(m,) the residuals of the tags of ``mask`` at x (12,) and (m, 12) their Jacobian
        (:meth:`jacobian`'s), from one batched call of 25 evaluations."""
        return self._differences(x, mask, centre=True)

    def _differences(self, x, mask, centre: bool):
        x = np.asarray(x, dtype=float)
        step = _EPS_CUBE_ROOT * (1.0 + np.abs(x))
        D = np.diag(step)
        points = [x[None], x + D, x - D] if centre else [x + D, x - D]
        r = self.residual(np.concatenate(points), mask)
        r0, r = (r[0], r[1:]) if centre else (None, r)
        return r0, ((r[:12] - r[12:]) / (2.0 * step[:, None])).T
