"""Newton single shooting with the fourth-order step of :mod:`._rkmk4`: the solver of
:func:`cctm_model.statics.loaded.solve_loaded` (its default scheme).

The unknown is the base wrench (6 numbers); one compiled shot gives every node's pose and
wrench and the tip residual, and, at about four times the cost, the residual's exact
Jacobian (the scheme's own chain rule). The Jacobian is formed where the iteration starts
(or taken from the solution it is warm-started from) and then kept up to date by Broyden's
rank-one updates, so an iteration is one residual shot and a 6 x 6 solve; a step that does
not reduce the residual's 2-norm is retried with a fresh Jacobian, then halved. The answer
is as exact as the residual (below the tolerance), whatever Jacobian led to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import kernel_module

__all__ = ["Chain", "Shot", "newton"]


@dataclass(frozen=True)
class Chain:
    """The rod to shoot, sections in series from ``base`` (4, 4) [m]: per section P (S, 6, 6)
    A^+ / k_a [1/N], xi0 (S, 6) unloaded strain, fg (S, 3) weight per unit s [N] (base frame),
    h (S,) step, steps (S,) steps (num - 1), links (S, 4, 4) and link_weight (S, 3) [N] of the
    link entering each section (entry 0 unused); the tip wrench tip (6,) [N, N m] (tip frame)
    and tip_gravity (3,) m_tip g [N]; scale (6,) the wrench scales [N, N m]."""

    base: np.ndarray
    P: np.ndarray
    xi0: np.ndarray
    fg: np.ndarray
    h: np.ndarray
    steps: np.ndarray
    links: np.ndarray
    link_weight: np.ndarray
    tip: np.ndarray
    tip_gravity: np.ndarray
    scale: np.ndarray
    rank_deficient: bool = False  # A has unresisted directions: min-norm Newton steps
    nodes: int = 0  # set from steps

    def __post_init__(self):
        # The arrays must be what the compiled code was compiled for (C-contiguous, writable
        # float64, steps int64): anything else would make numba compile again, in the
        # caller's process, for half a minute. Checked here, not converted: the callers
        # build them so (a warm solve at 1 kHz cannot spare the copies).
        for field in ("base", "P", "xi0", "fg", "h", "links", "link_weight", "tip", "tip_gravity", "scale"):
            _check(getattr(self, field), field)
        _check(self.steps, "steps", np.int64)
        object.__setattr__(self, "nodes", int(self.steps.sum()) + self.steps.size)


@dataclass
class Shot:
    """One shot of base wrench W0: nodes G (N, 4, 4), wrenches W (N, 6), the scaled tip
    residual r (6,), its Jacobian J (6, 6) in scaled units when asked for (else None), err =
    max |r| (inf if not finite)."""

    W0: np.ndarray
    G: np.ndarray
    W: np.ndarray
    r: np.ndarray
    J: np.ndarray | None
    err: float


def kernel():
    """The compiled module :mod:`._rkmk4`, imported at the first loaded solve (importing numba
    takes about half a second, which no process that never solves a load should pay)."""
    return kernel_module("._rkmk4", __package__)


def warm_up() -> None:
    """Load the compiled kernel now (from numba's cache that ``make build`` fills)."""
    kernel().warm_up()


_NO_DIRECTIONS = (np.zeros((3, 0)), np.zeros((6, 0)))


def shoot(chain: Chain, W0, jacobian: bool) -> Shot:
    """The nodes, residual and (``jacobian``) Jacobian of one base wrench W0 (6,) [N, N m]."""
    shot, _ = _shoot(chain, W0, 6 if jacobian else 0)
    return shot


def _shoot(chain: Chain, W0, nd: int, dxi0=None):
    """One shot with nd directions: the first min(nd, 6) the scaled base-wrench unknowns, the
    rest the columns of dxi0 (S, 6, nd - 6), changes of the sections' unloaded strain. ->
    (the shot, its J (6, nd) the scaled residual's changes, (dth (3, nd), dp (3, nd)) the tip
    rotation's and position's changes)."""
    N = chain.nodes
    G = np.empty((N, 4, 4))
    W = np.empty((N, 6))
    S = chain.P.shape[0]
    dth, dp = np.zeros((3, nd)), np.zeros((3, nd))
    dW = np.zeros((6, nd))
    dW[:, : min(nd, 6)] = np.diag(chain.scale)[:, : min(nd, 6)]  # one direction per scaled unknown
    dx0 = np.zeros((S, 6, nd))
    if dxi0 is not None:
        dx0[:, :, 6:] = dxi0
    W0 = _arg(W0)
    k = kernel()
    k.shoot(
        W0, chain.base, chain.P, chain.xi0, chain.fg, chain.h, chain.steps, chain.links,
        chain.link_weight, nd, G, W, dth, dW, dx0, dp,
    )  # fmt: skip
    r = np.empty(6)
    J = np.empty((6, nd))
    err = k.tip_residual(G, W, dth, dW, chain.tip, chain.tip_gravity, chain.scale, r, J)
    return Shot(W0, G, W, r, J[:, :6] if nd >= 6 else None, err), (J, dth, dp)


def tip_sensitivity(chain: Chain, W0, dxi0) -> np.ndarray:
    """(6, m) the change of the tip pose at the equilibrium of base wrench W0 (converged)
    per column of dxi0 (S, 6, m), a change of the sections' unloaded strain, the wrench
    moving with it (implicit function: dW0 = -J^-1 dr): body-frame twists [R^T dp, dth]."""
    m = dxi0.shape[2]
    shot, (J, dth, dp) = _shoot(chain, W0, 6 + m, dxi0)
    R = shot.G[-1, :3, :3]
    eta = np.vstack([R.T @ dp, dth])  # (6, 6 + m)
    try:
        dz = -np.linalg.solve(J[:, :6], J[:, 6:])  # scaled base-wrench change per direction
    except np.linalg.LinAlgError:
        dz = -np.linalg.pinv(J[:, :6], rcond=1e-12) @ J[:, 6:]
    return eta[:, 6:] + eta[:, :6] @ dz


def _arg(x, dtype=float):
    """x as the compiled code was compiled for (``make build``): C-contiguous, writable, of
    ``dtype``; any other layout (a read-only array too) would make numba compile again, in
    the caller's process."""
    if type(x) is np.ndarray and x.dtype == dtype and x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.require(x, dtype, ["C", "W"])


def _check(x, name, dtype=np.float64) -> None:
    if not (type(x) is np.ndarray and x.dtype == dtype and x.flags.c_contiguous and x.flags.writeable):
        raise TypeError(f"chain.{name} must be a C-contiguous writable {np.dtype(dtype)} array")


class Failure(Exception):
    """Newton stopped without converging; ``best`` is the best shot (or None)."""

    def __init__(self, message: str, best: Shot | None, iterations: int):
        super().__init__(message)
        self.best, self.iterations = best, iterations


def newton(chain: Chain, W0, tolerance: float, max_iterations: int, J0=None) -> tuple[Shot, int, np.ndarray]:
    """Newton from W0 until the largest relative tip residual is below ``tolerance`` (the
    compiled loop of :func:`._rkmk4.newton`): the converged shot (its J None), the iterations
    taken (each trial shot counts) and the last Jacobian (6, 6) (scaled units), or Failure.
    ``J0``: a Jacobian to start from (an earlier solve's, near this one), else it is computed
    at W0."""
    k = kernel()
    N = chain.nodes
    G = np.empty((N, 4, 4))
    W = np.empty((N, 6))
    J = np.empty((6, 6)) if J0 is None else np.array(J0, dtype=float)
    # (compiled with error_model="numpy": a division by zero gives inf, no warning to silence)
    outcome, it, err, W0_best = k.newton(
        _arg(W0), J, J0 is not None, chain.base, chain.P, chain.xi0, chain.fg, chain.h, chain.steps,
        chain.links, chain.link_weight, chain.tip, chain.tip_gravity, chain.scale,
        chain.rank_deficient, tolerance, max_iterations, G, W,
    )  # fmt: skip
    best = Shot(W0_best, G, W, None, None, err)
    if outcome == k.CONVERGED:
        return best, it, J
    if outcome == k.DIVERGED:
        raise Failure("the shooting diverged (non-finite state) from the first guess", None, 0)
    if outcome == k.SINGULAR:
        raise Failure(f"the linearised system could not be solved after {it} iterations", best, it)
    raise _no_convergence(best, it)


def _no_convergence(best: Shot, it: int) -> Failure:
    return Failure(f"no convergence in {it} Newton iterations (residual {best.err:.3g}, relative)", best, it)
