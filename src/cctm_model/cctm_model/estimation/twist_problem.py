"""The constant-twist tag fit's problem (:class:`TwistProblem`): the residuals of measured
tags against the tags of one twist's backbone, their exact Jacobian and the
Levenberg-Marquardt loop on them, evaluated by the compiled :mod:`._tag_kernel` (imported at
the first problem: importing numba takes about half a second, which no process that never
fits tags should pay)."""

from __future__ import annotations

import numpy as np

from ..compiled import kernel_module
from ..kinematics.backbone import backbone_poses
from .levenberg_marquardt import ITERATIONS
from .tag_residuals import TagResiduals

__all__ = ["TwistProblem", "kernel", "warm_up"]


class TwistProblem(TagResiduals):
    """Residuals of measured tag poses Q (K, 4, 4) in the arm base frame against the tags
    of layout positions ``k`` on the backbone of one constant twist (see TagResiduals); one
    twist's residuals and Jacobian by the compiled :mod:`._tag_kernel`."""

    n_params = 6

    def __init__(self, arm, k: list[int], Q: np.ndarray, orientations: bool, rotation_weight: float):
        super().__init__(arm, k, Q, orientations, rotation_weight)
        # the kernel's arrays: contiguous float64 (another layout would make numba compile again)
        self.s = np.ascontiguousarray(self.s, dtype=float)
        self.mounts = np.ascontiguousarray(self.mounts, dtype=float)
        self.q = np.ascontiguousarray(self.q, dtype=float)
        self.rt = np.ascontiguousarray(self.rt, dtype=float)
        self._all = np.ones(len(k), dtype=bool)
        self._kernel = kernel()

    def _tags(self, xi) -> np.ndarray:
        return backbone_poses(xi, self.s) @ self.mounts

    def _evaluate(self, xi, mask, orientations: bool, jacobian: bool):
        xi = np.ascontiguousarray(xi, dtype=float)
        mask = self._all if mask is None else np.ascontiguousarray(mask, dtype=bool)
        m = (6 if orientations else 3) * int(np.count_nonzero(mask))
        r = np.empty(m)
        J = np.empty((m if jacobian else 0, 6))
        self._kernel.tag_residuals(
            xi,
            self.s,
            self.mounts,
            self.q,
            self.rt,
            mask,
            self.weight,
            bool(orientations),
            bool(jacobian),
            r,
            J,
        )
        return r, J

    def residual(self, x, mask=None) -> np.ndarray:
        """(m,) residuals at x (6,), or (B, m) for x (B, 6); ``mask`` picks tags."""
        x = np.asarray(x, dtype=float)
        if x.ndim > 1:
            return super().residual(x, mask)
        return self._evaluate(x, mask, self.orientations, False)[0]

    def position_residuals(self, x) -> np.ndarray:
        """(K,) |predicted - measured| tag position [m] at x (6,)."""
        r = self._evaluate(x, None, False, False)[0].reshape(-1, 3)
        return np.sqrt((r * r).sum(axis=1))

    def bounds(self, mask, starts) -> tuple[np.ndarray, np.ndarray]:
        # Tags sample the arm at discrete s: a rotation rate of 2 pi / (tag spacing) puts
        # every tag of a straight arm back where it was (aliasing), and on a nearly straight,
        # noisy arm the solver drifts off towards such rates. So |w_i| stays below the
        # Nyquist rate pi / (largest gap in s, from the base at s = 0), widened to contain
        # the starts.
        gaps = np.diff(np.concatenate([[0.0], np.unique(self.s[mask])]))
        w_max = np.maximum(np.pi / gaps.max() * 0.999, 1.5 * np.max(np.abs(np.array(starts)[:, 3:]), axis=0))
        return np.concatenate([np.full(3, -np.inf), -w_max]), np.concatenate([np.full(3, np.inf), w_max])

    def jacobian(self, xi, mask) -> np.ndarray:
        return self.residual_and_jacobian(xi, mask)[1]

    def residual_and_jacobian(self, xi, mask) -> tuple[np.ndarray, np.ndarray]:
        """(m,) the residuals of the tags of ``mask`` at xi (6,) and (m, 6) their exact
        Jacobian (the product of exponentials; :mod:`._tag_kernel` gives the formulas)."""
        return self._evaluate(xi, mask, self.orientations, True)

    def levenberg_marquardt(self, x, mask, scale, bounds, ftol: float, evaluations: int, r, J):
        """:func:`~.levenberg_marquardt.levenberg_marquardt`'s loop, compiled, from x with its residuals r and
        Jacobian J: -> (converged, x, r, J, evaluations used)."""
        converged, x, r, J, used = self._kernel.levenberg_marquardt(
            np.array(x, dtype=float), self.s, self.mounts, self.q, self.rt,
            np.ascontiguousarray(mask, dtype=bool), self.weight, bool(self.orientations),
            -1.0 if scale is None else float(scale), np.asarray(bounds[0], dtype=float),
            np.asarray(bounds[1], dtype=float), float(ftol), ITERATIONS, int(evaluations),
            r.copy(), J.copy(),
        )  # fmt: skip
        return bool(converged), x, r, J, int(used)


def kernel():
    """The compiled module :mod:`._tag_kernel` (the tag fits' and the linear strain's), imported
    at the first use (importing numba takes about half a second, which no process that never
    fits tags should pay)."""
    return kernel_module("._tag_kernel", __package__)


def warm_up() -> None:
    """Load the compiled tag kernel now (from numba's cache that ``make build`` fills)."""
    kernel().warm_up()
