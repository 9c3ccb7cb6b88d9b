"""The loaded equilibrium of a multi-section arm: sections in series, one rod.

Each section is the rod of :mod:`cctm_model.statics.loaded` with its own law (A_k, D_k,
k_a of its muscle) on its own s in [0, 1]; the arm's ``mass`` is spread uniformly over the
whole arm's s (M / S per section). A link L_k is rigid: the pose moves by it, the wrench is
carried across it (W_k(0) = Ad_L^T W_{k-1}(1) - [R^T m_link g, 0]: moved to the new base
and less the link's weight, ``link_mass`` of the section's entry, a point load at section
k's base). The whole chain is one single shot of the fourth-order scheme from the arm base
(its first section's base, after L_0): the base wrench is the only unknown, so one Newton
solve covers every section and the wrench is continuous through the links by construction.
Load stepping, warm starts and the result are those of a single section (see
:func:`~cctm_model.statics.loaded.solve_loaded`): ``num`` nodes per section.
"""

from __future__ import annotations

import numpy as np

from ..lie.se3 import se3_exp
from . import _shooting4
from .solution import (
    _MAX_ITERATIONS,
    _NULL_TOLERANCE,
    _TOLERANCE,
    MAX_LOAD_STEPS,
    LoadedSolution,
    _null_directions,
    _vector,
    checked_inputs,
    continuation,
)

__all__ = ["solve_sections"]


def solve_sections(
    arm,
    pressures=None,
    *,
    lengths=None,
    gravity=(0.0, 0.0, 0.0),
    tip_wrench=None,
    num: int = 50,
    initial_wrench=None,
    initial: LoadedSolution | None = None,
    max_load_steps: int = MAX_LOAD_STEPS,
) -> LoadedSolution:
    """Static equilibrium of a multi-section ``arm`` (a MultiSectionArmModel) at gauge
    ``pressures`` (n,) [Pa] or free ``lengths`` (n,) [m], all actuators section by section,
    under ``gravity`` (3,) [m/s^2] (arm base frame) and a ``tip_wrench`` (6,) [N, N m] in the
    last section's tip frame; ``num`` >= 2 nodes per section. As solve_loaded otherwise."""
    num, gravity, tip, given, by_lengths = checked_inputs(arm, pressures, lengths, gravity, tip_wrench, num)
    # ValueError for NaN, or pressures out of range
    twists = arm.section_twists_from_lengths(given) if by_lengths else arm.section_twists(given)
    rod = _Rod.of(arm, twists, num)
    start = None
    if initial is not None:
        if not isinstance(initial, LoadedSolution):
            raise ValueError(f"initial must be a LoadedSolution, got {type(initial).__name__}")
        if np.all(np.isfinite(initial.wrenches[0])):
            start = (initial.poses, initial.wrenches, initial.jacobian)
    if start is None and initial_wrench is not None:
        start = (None, _vector(initial_wrench, 6, "initial_wrench")[None], None)

    def solve_at(fraction, start):
        return rod.solve(fraction * gravity, fraction * tip, start)

    first = solve_at(1.0, start)
    if first.converged or int(max_load_steps) <= 0:
        return first
    return continuation(solve_at, int(max_load_steps), first)


class _Rod:
    """The chain's fixed parts: per section A^+ / k_a, unloaded strain, mass per unit s,
    links and link masses; the nodes' s; the wrench scales."""

    def __init__(self, arm, P, xi0, mass, links, link_mass, tip_mass, num):
        self.arm, self.P, self.xi0, self.mass = arm, P, xi0, mass
        self.links, self.link_mass, self.tip_mass, self.num = links, link_mass, tip_mass, num
        S = P.shape[0]
        self.s = (np.arange(S)[:, None] + np.linspace(0.0, 1.0, num)[None]).reshape(-1)
        L = max(float(np.sum(np.linalg.norm(xi0[:, :3], axis=1))), 1e-6)
        k_a = arm.sections[0].model.spec.muscle.axial_stiffness
        self.L = L
        self.scale = k_a * L * np.array([1.0, 1.0, 1.0, L, L, L])
        self.null = [_null_directions(sec.model) for sec in arm.sections]

    @classmethod
    def of(cls, arm, twists, num) -> _Rod:
        S = arm.n_sections
        P = np.stack([sec.model._A_pinv / sec.model.spec.muscle.axial_stiffness for sec in arm.sections])
        link_mass = np.array([sec_spec.link_mass for sec_spec in arm.spec.chain])
        link_mass[0] = 0.0  # the first link's weight is on the arm base
        return cls(
            arm,
            P,
            np.array(twists, dtype=float),
            arm.spec.mass / S,
            arm.links,
            link_mass,
            arm.spec.tip_mass,
            num,
        )

    @property
    def sections(self) -> int:
        return self.P.shape[0]

    def strains(self, W):
        """Strains (S * num, 6) of the node wrenches W (S * num, 6): each section's law."""
        Ws = W.reshape(self.sections, self.num, 6)
        return (np.einsum("knj,kji->kni", Ws, self.P) + self.xi0[:, None]).reshape(-1, 6)

    def chain(self, gravity, tip) -> _shooting4.Chain:
        S = self.sections
        return _shooting4.Chain(
            base=np.array(self.links[0]),
            P=self.P,
            xi0=self.xi0,
            fg=np.tile(self.mass * gravity, (S, 1)),
            h=np.full(S, 1.0 / (self.num - 1)),
            steps=np.full(S, self.num - 1, dtype=np.int64),
            links=np.array(self.links),  # the arm's are read-only
            link_weight=self.link_mass[:, None] * gravity,
            tip=np.array(tip, dtype=float),
            tip_gravity=self.tip_mass * gravity,
            scale=self.scale,
            rank_deficient=any(n.shape[1] for n in self.null),
        )

    def rigid_wrenches(self, gravity, tip):
        """The node wrenches (S * num, 6) that carry the loads on the unloaded chain (each
        section's weight lumped at its nodes by the trapezoid rule): the first guess, and
        what the check of loads in unresisted directions looks at."""
        S, num = self.sections, self.num
        poses = self.unloaded_poses()
        weights = np.zeros((S, num, 3))
        h = 1.0 / (num - 1)
        lump = np.full(num, h)
        lump[[0, -1]] = 0.5 * h
        weights += (self.mass * lump)[None, :, None] * gravity
        weights[:, 0] += self.link_mass[:, None] * gravity
        weights = weights.reshape(-1, 3)
        R, p = poses[:, :3, :3], poses[:, :3, 3]
        f_tip = R[-1] @ tip[:3] + self.tip_mass * gravity
        m_tip = R[-1] @ tip[3:] + np.cross(p[-1], f_tip)
        # spatial force and moment (about the origin) of everything beyond each node
        f = np.cumsum(weights[::-1], axis=0)[::-1]
        m = np.cumsum(np.cross(p, weights)[::-1], axis=0)[::-1]
        f = np.vstack([f[1:], np.zeros((1, 3))]) + f_tip
        m = np.vstack([m[1:], np.zeros((1, 3))]) + m_tip
        W = np.empty((S * num, 6))
        W[:, :3] = np.einsum("kji,kj->ki", R, f)
        W[:, 3:] = np.einsum("kji,kj->ki", R, m - np.cross(p, f))
        return W

    def unloaded_poses(self):
        """(S * num, 4, 4) the unloaded chain's nodes [m]."""
        t = np.linspace(0.0, 1.0, self.num)
        base, out = self.links[0], []
        for k in range(self.sections):
            if k:
                base = base @ se3_exp(self.xi0[k - 1]) @ self.links[k]
            out.append(base @ se3_exp(t[:, None] * self.xi0[k]))
        return np.concatenate(out)

    def check_constrained(self, W) -> None:
        """ValueError when some section's wrenches need an unresisted direction."""
        Ws = W.reshape(self.sections, self.num, 6)
        load_scale = np.abs(W).max() / self.L + np.abs(W[:, :3]).max() + 1e-300
        for k, null in enumerate(self.null):
            if not null.shape[1]:
                continue
            leak = np.abs(Ws[k] @ null).max() / load_scale
            if leak > _NULL_TOLERANCE:
                sec = self.arm.sections[k]
                raise ValueError(
                    f"arm {self.arm.name!r}, section {sec.name!r}: the loads need a wrench in the "
                    f"unconstrained direction(s) {', '.join(sec.model.unconstrained_directions)}, "
                    f"which it cannot resist (relative size {leak:.3g})"
                )

    def solve(self, gravity, tip, start) -> LoadedSolution:
        chain = self.chain(gravity, tip)
        if start is None or chain.rank_deficient:
            guess = self.rigid_wrenches(gravity, tip)
            self.check_constrained(guess)
        W0, J0 = (guess[0], None) if start is None else (start[1][0], start[2])
        S = self.sections
        try:
            shot, it, J = _shooting4.newton(chain, W0, _TOLERANCE, _MAX_ITERATIONS, J0)
        except _shooting4.Failure as stop:
            if stop.best is None:
                nan = np.full((self.s.size, 6), np.nan)
                poses = np.full((self.s.size, 4, 4), np.nan)
                return LoadedSolution(self.s, poses, nan, nan.copy(), False, str(stop), stop.iterations, S)
            W = stop.best.W
            return LoadedSolution(
                self.s, stop.best.G, self.strains(W), W, False, str(stop), stop.iterations, S
            )
        message = f"converged in {it} iterations"
        return LoadedSolution(self.s, shot.G, self.strains(shot.W), shot.W, True, message, it, S, jacobian=J)
