"""The results of the forward model: :class:`Equilibrium` (the unloaded model, batched) and
:class:`ArmEquilibrium` (one set of pressures, loaded or not, any number of sections: what
model_node publishes), :func:`arm_equilibrium`, the one place that chooses the model, and
:class:`EquilibriumTracker`, the same for one set after another under fixed loads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ..arrays import real_array
from ..errors import MultiSectionError, SolverError
from ..kinematics.backbone import BackboneShape, backbone_shape
from ..lie.se3 import matrix_to_quaternion, se3_log_near, so3_exp_quaternion
from ..statics.loaded import LoadedSolution
from ..statics.tracker import LoadedTracker

__all__ = ["ArmEquilibrium", "Equilibrium", "EquilibriumTracker", "arm_equilibrium"]


@dataclass(frozen=True)
class Equilibrium:
    """Everything the unloaded model says about pressures (see ``ArmModel.evaluate``).

    pressures: (n,) gauge pressures [Pa], as given. lengths: (n,) free-contraction lengths [m].
    twist: (6,) equilibrium twist [vx vy vz] [m] and [wx wy wz] [rad] per unit s ((S, 6), the
    section twists, for a multi-section arm). shape: arc length [m], curvature [rad],
    bending-plane angle [rad], torsion [rad], helix radius [m] and pitch [m]. poses:
    (num, 4, 4) g(s) [m] at s = linspace(0, 1, num) (whole-arm s in [0, S] for several
    sections). centerlines: (n, num, 3) actuator centre-line positions [m].
    For (N, n) pressures every field gains a leading axis N (shape fields become (N,) arrays).
    """

    pressures: np.ndarray
    lengths: np.ndarray
    twist: np.ndarray
    shape: BackboneShape
    poses: np.ndarray
    centerlines: np.ndarray

    @property
    def tip_pose(self) -> np.ndarray:
        """(4, 4) pose at the tip [m], the last of ``poses``; (N, 4, 4) for a batch."""
        return self.poses[..., -1, :, :]


@dataclass(frozen=True, eq=False)
class ArmEquilibrium:
    """The equilibrium of one set of pressures (or one measured twist), for any arm.

    pressures, lengths: (n,) gauge [Pa] and free lengths [m] (empty for a measured twist).
    twist: (6,) the whole arm's constant twist: the equilibrium twist of a single-section
    unloaded arm, else the constant twist that reaches ``tip_pose`` (the loaded tip, or the
    tip of the chain of sections), on the branch of the unloaded twist (the sum of the
    section twists for several). section_twists: (S, 6), each section's own (unloaded) twist.
    shape: ``twist``'s shape. tip_pose: (4, 4) [m] in the arm base frame. loaded: True when
    gravity or a tip wrench acted (``solution`` is then the loaded solve). poses, centerlines:
    ``num`` backbone poses (4, 4) [m] and each actuator's (n, num, 3) centre-line [m],
    computed on first use.
    """

    pressures: np.ndarray
    lengths: np.ndarray
    twist: np.ndarray
    section_twists: np.ndarray
    shape: BackboneShape
    tip_pose: np.ndarray
    loaded: bool
    num: int
    solution: LoadedSolution | None = None
    arm: Any = field(default=None, repr=False)
    #: (num, 4, 4) the backbone poses when they are given rather than computed (a fit whose
    #: strain varies along s: :meth:`of_fit`), else None
    given_poses: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def of_twist(cls, arm, twist, num: int = 20) -> "ArmEquilibrium":
        """The state of a single-section arm at a given (e.g. measured) twist (6,)."""
        xi = np.array(real_array(twist, "twist"), dtype=float).reshape(6)
        empty = np.zeros(0)
        return cls(empty, empty, xi, xi[None], backbone_shape(xi), arm.tip_pose(xi), False, num, arm=arm)

    @classmethod
    def of_fit(cls, arm, fit, num: int = 20) -> "ArmEquilibrium":
        """The state of a single-section arm as a tag fit (a TagFit) measured it: its twist
        (the mean strain for a linear one), its own tip and ``num`` poses (for a linear
        strain not those of exp(s twist))."""
        if fit.strain_coefficients is None:
            return cls.of_twist(arm, fit.twist, num)
        xi = np.array(fit.twist, dtype=float).reshape(6)
        empty = np.zeros(0)
        poses = fit.poses(np.linspace(0.0, 1.0, num))
        return cls(
            empty,
            empty,
            xi,
            xi[None],
            backbone_shape(xi),
            fit.tip_pose,
            False,
            num,
            arm=arm,
            given_poses=poses,
        )

    @property
    def tip_is_exp_of_twist(self) -> bool:
        """True when tip_pose is exp(twist) of one unloaded section (its rotation is then
        taken from the twist exactly)."""
        return not self.loaded and len(self.section_twists) == 1 and self.given_poses is None

    @property
    def tip_quaternion(self) -> np.ndarray:
        """(4,) the tip's orientation as a unit quaternion [x, y, z, w]."""
        if self.tip_is_exp_of_twist:
            return so3_exp_quaternion(self.twist[3:])
        return matrix_to_quaternion(self.tip_pose[:3, :3])

    @cached_property
    def poses(self) -> np.ndarray:
        """(num, 4, 4) backbone poses [m]: the loaded solve's nodes, else exp(s xi) at
        s = linspace(0, 1, num) (whole-arm s = linspace(0, S, num) through every section)."""
        if self.given_poses is not None:
            return self.given_poses
        if self.solution is not None:
            # the solve ran on (num - 1) * every + 1 nodes: every `every`-th is a pose
            every = (len(self.solution.poses) - 1) // (self.num - 1)
            return self.solution.poses[::every]
        if len(self.section_twists) > 1:
            return self.arm.backbone_poses(self.section_twists, self.num)
        return self.arm.backbone_poses(self.twist, self.num)

    @cached_property
    def centerlines(self) -> np.ndarray:
        """(n, num, 3) each actuator's centre-line [m], each on its own section."""
        if len(self.section_twists) > 1:
            return self.arm.actuator_centerlines(self.section_twists, self.num)
        return self.arm.centerlines_of(self.poses)


def _acts(load) -> bool:
    return load is not None and any(float(x) != 0.0 for x in np.asarray(load, dtype=float).reshape(-1))


def arm_equilibrium(
    arm, pressures, *, gravity=None, tip_wrench=None, num: int = 20, solver_nodes: int = 30, initial=None
) -> ArmEquilibrium:
    """The equilibrium of ``arm`` at gauge pressures (n,) [Pa]: the unloaded model when
    neither gravity (3,) [m/s^2, base frame] nor tip_wrench (6,) [N, N m, tip frame] acts
    (zero or None), else the loaded statics (single-section arms only: MultiSectionError
    for several), solved on at least ``solver_nodes`` nodes of which ``num`` evenly spaced
    are the poses; ``initial``, an earlier ArmEquilibrium's ``solution`` (e.g. the previous
    set's), warm-starts it. ValueError for bad pressures; SolverError when the loaded solve fails.
    For one set after another under the same loads, :class:`EquilibriumTracker` is faster."""
    num = _checked_num(num)
    p = _one_set(arm, pressures)
    lengths = arm.free_lengths(p)
    X = arm.section_twists_from_lengths(lengths)
    solution = None
    if _acts(gravity) or _acts(tip_wrench):
        _refuse_sections(arm)
        solution = arm.solve_loaded(
            p,
            gravity=(0.0, 0.0, 0.0) if gravity is None else gravity,
            tip_wrench=tip_wrench,
            num=_solver_num(num, solver_nodes),
            initial=initial,
        )
    return _assembled(arm, p, lengths, X, solution, num)


class EquilibriumTracker:
    """:func:`arm_equilibrium` of one set of pressures after another under fixed loads
    (``gravity`` (3,) [m/s^2], ``tip_wrench`` (6,) [N, N m], None or zero for none), each
    loaded solve started from the last converged one (a
    :class:`~cctm_model.statics.tracker.LoadedTracker`, set up once): what model_node computes
    per set. ``equilibrium(p)`` gives what ``arm_equilibrium(arm, p, ..., initial=last)`` gives;
    ValueError for bad loads or num, MultiSectionError for loads on several sections."""

    def __init__(self, arm, *, gravity=None, tip_wrench=None, num: int = 20, solver_nodes: int = 30):
        self.arm = arm
        self.num = _checked_num(num)
        self.loaded = _acts(gravity) or _acts(tip_wrench)
        self._loads = None
        if self.loaded:
            _refuse_sections(arm)
            self._loads = LoadedTracker(
                arm,
                gravity=(0.0, 0.0, 0.0) if gravity is None else gravity,
                tip_wrench=tip_wrench,
                num=_solver_num(self.num, solver_nodes),
            )

    def reset(self) -> None:
        """Forget the last solution (the next loaded solve starts cold)."""
        if self._loads is not None:
            self._loads.reset()

    def equilibrium(self, pressures) -> ArmEquilibrium:
        """The equilibrium at gauge pressures (n,) [Pa]; ValueError for bad pressures,
        SolverError when the loaded solve fails (the next one then starts cold)."""
        if self._loads is None:
            return arm_equilibrium(self.arm, pressures, num=self.num)
        arm = self.arm
        p = _one_set(arm, pressures)
        lengths = arm.free_lengths(p)
        X = arm.section_twists_from_lengths(lengths)
        return _assembled(arm, p, lengths, X, self._loads.solve(lengths=lengths), self.num)


def _checked_num(num) -> int:
    num = int(num)
    if num < 2:
        raise ValueError(f"num must be >= 2, got {num}")
    return num


def _one_set(arm, pressures) -> np.ndarray:
    p = np.array(real_array(pressures, "pressures"), dtype=float)
    if p.shape != (arm.n_actuators,):
        raise ValueError(f"pressures must have shape ({arm.n_actuators},) (one set), got {p.shape}")
    return p


def _refuse_sections(arm) -> None:
    if arm.n_sections > 1:
        raise MultiSectionError(
            f"arm {arm.name!r} has {arm.n_sections} sections: the loaded model covers "
            "single-section arms only"
        )


def _solver_num(num: int, solver_nodes: int) -> int:
    """The nodes of the loaded solve: ``num`` poses evenly among at least ``solver_nodes``
    (30: within ~5 um of the converged shape on the shipped arms, the scheme being fourth
    order)."""
    every = max(1, math.ceil((solver_nodes - 1) / (num - 1)))
    return (num - 1) * every + 1


def _assembled(arm, p, lengths, X, solution, num: int) -> ArmEquilibrium:
    """The ArmEquilibrium of pressures p with free lengths and section twists X, loaded when
    ``solution`` (a LoadedSolution) is given; SolverError when it did not converge."""
    if solution is not None:
        if not solution.converged:
            raise SolverError(f"loaded equilibrium not converged: {solution.message}")
        tip = solution.tip_pose
        # The constant twist through the loaded tip, on the branch of the unloaded twist (the
        # helical arm turns more than half a turn, beyond se3_log's principal branch).
        xi = se3_log_near(tip, X[0])
    elif arm.n_sections > 1:
        tip = arm.tip_pose(X)
        xi = se3_log_near(tip, X.sum(axis=0))
    else:
        xi = X[0]
        tip = arm.tip_pose(xi)
    if not all(map(math.isfinite, xi.tolist())):
        raise ValueError(f"non-finite twist {xi.tolist()}")
    return ArmEquilibrium(
        p,
        lengths,
        xi,
        X,
        backbone_shape(xi),
        tip,
        solution is not None,
        num,
        solution=solution,
        arm=arm,
    )
