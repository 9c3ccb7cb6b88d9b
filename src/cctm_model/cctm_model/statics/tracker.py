"""Successive loaded solves of one arm under fixed loads, each started from the last:
:class:`LoadedTracker`, what model_node runs for every pressure set at the regulators' rate.

A warm :func:`~cctm_model.statics.loaded.solve_loaded` spends about as long in Python (input
checks, the problem and its chain rebuilt, the chain's array checks) as in the compiled Newton
it calls. Under fixed loads all of that but the unloaded strain is the same from one set to the
next, so the tracker builds it once and per solve writes the new strain into its chain and
calls the compiled Newton itself, from the last converged base wrench and Jacobian: the very
call a warm ``solve_loaded(..., initial=last)`` makes, so the answers are identical, bit for bit.
When that warm Newton fails (a jump in the pressures, a load the last shape is far from) the
solve is handed to ``solve_loaded`` from its own first guess, with its load stepping.
"""

from __future__ import annotations

import numpy as np

from ..arrays import real_array
from ..errors import MultiSectionError
from . import _shooting4
from .loaded import _chain_of, _Problem, solve_loaded, unloaded_length
from .solution import (
    _MAX_ITERATIONS,
    _TOLERANCE,
    MAX_LOAD_STEPS,
    LoadedSolution,
    _null_directions,
    checked_inputs,
)

__all__ = ["LoadedTracker"]


class LoadedTracker:
    """Loaded equilibria of a single-section ``arm`` (an ArmModel) under ``gravity`` (3,)
    [m/s^2, base frame] and ``tip_wrench`` (6,) [N, N m, tip frame], on ``num`` nodes, for one
    set of pressures (or free lengths) after another, each solve warm-started from the last
    converged one. ``solve`` returns what ``solve_loaded(arm, ..., initial=last)`` returns
    when that warm start converges (else solve_loaded's from its own first guess).
    ValueError for invalid loads or num (when constructed), MultiSectionError for several
    sections."""

    def __init__(
        self,
        arm,
        *,
        gravity=(0.0, 0.0, 0.0),
        tip_wrench=None,
        num: int = 50,
        max_load_steps: int = MAX_LOAD_STEPS,
    ):
        if arm.n_sections > 1:
            raise MultiSectionError(
                f"arm {arm.name!r} has {arm.n_sections} sections: the tracker covers single-section arms"
            )
        self.arm = arm
        lowest = np.full(arm.n_actuators, float(arm.pressure_limits[0]))
        num, gravity, tip, _, _ = checked_inputs(arm, lowest, None, gravity, tip_wrench, num)
        self.num, self.gravity, self.tip_wrench = num, gravity, tip
        self.max_load_steps = int(max_load_steps)
        self._last: LoadedSolution | None = None
        # An arm with unresisted directions checks every load against them from the unloaded
        # shape (solve_loaded does): no fast path for it.
        self._fast = not _null_directions(arm).shape[1]
        # One chain for every solve; only its unloaded strain and wrench scales change.
        problem = _Problem.of(arm, arm.equilibrium_twist(lowest), gravity, tip, num)
        self._problem = problem
        self._chain = _chain_of(problem, False)
        self._k_a = float(arm.spec.muscle.axial_stiffness)

    @property
    def last(self) -> LoadedSolution | None:
        """The last converged solution (the next solve's start), or None."""
        return self._last

    def reset(self) -> None:
        """Forget the last solution: the next solve starts from solve_loaded's first guess."""
        self._last = None

    def solve(self, pressures=None, *, lengths=None) -> LoadedSolution:
        """The equilibrium at gauge ``pressures`` (n,) [Pa] or free ``lengths`` (n,) [m] (one
        of them), from the last converged solution; ValueError for invalid values (NaN,
        pressures out of range), as solve_loaded."""
        if (pressures is None) == (lengths is None):
            raise ValueError("give either pressures or lengths")
        arm = self.arm
        if lengths is None:
            lengths = arm.free_lengths(pressures)  # checks NaN and the range
        else:
            lengths = real_array(lengths, "lengths")
            if lengths.shape != (arm.n_actuators,):
                raise ValueError(f"lengths must have shape ({arm.n_actuators},), got {lengths.shape}")
        xi0 = arm.twist_from_lengths(lengths)  # ValueError for non-finite lengths
        last, solution, initial = self._last, None, None
        if self._fast and last is not None:
            solution = self._warm(xi0, last)  # None: it failed, and solve_loaded starts afresh
        else:
            initial = last  # (an arm with unresisted directions: solve_loaded's own warm start)
        if solution is None:
            solution = solve_loaded(
                arm,
                lengths=lengths,
                gravity=self.gravity,
                tip_wrench=self.tip_wrench,
                num=self.num,
                initial=initial,
                max_load_steps=self.max_load_steps,
            )
        self._last = solution if solution.converged else None
        return solution

    def _warm(self, xi0: np.ndarray, last: LoadedSolution) -> LoadedSolution | None:
        """The compiled Newton from ``last`` at the unloaded strain xi0, as solve_loaded's warm
        start makes it (the same arrays, the same scales), or None when it does not converge."""
        chain = self._chain
        chain.xi0[0] = xi0
        # the wrench scales k_a L, k_a L^2 of _Problem.of, in the same float operations
        L = unloaded_length(xi0)
        k_a = self._k_a
        chain.scale[:3] = k_a * L
        chain.scale[3:] = k_a * L * L
        try:
            shot, it, J = _shooting4.newton(
                chain, last.wrenches[0], _TOLERANCE, _MAX_ITERATIONS, last.jacobian
            )
        except _shooting4.Failure:
            return None
        W = shot.W
        strains = W @ self._problem.pinv + xi0
        return LoadedSolution(
            self._problem.s, shot.G, strains, W, True, f"converged in {it} iterations", it, jacobian=J
        )
