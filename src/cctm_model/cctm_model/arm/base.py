"""What every arm does, one section or several: the :class:`Arm` base of
:class:`~cctm_model.arm.single_section.ArmModel` and
:class:`~cctm_model.arm.multi_section.MultiSectionArmModel`, and the :class:`Section` record.

The common ground is what is written in pressures: pressures -> free lengths -> section
twists -> poses along the arm, the tip and its Jacobian per Pa, pose targets, tags, the
equilibrium a node publishes (:meth:`Arm.equilibrium`). A twist argument has the shape of
the arm's kind: (6,) for one section, (S, 6) (the section twists) for several.
"""

from __future__ import annotations

import abc
import functools
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..arrays import real_array
from ..config import TagLayout
from ..inverse.pose import PoseSolution, solve_pressures_for_pose
from .equilibrium import ArmEquilibrium, arm_equilibrium

if TYPE_CHECKING:  # annotations only
    from ..config import ArmSpec
    from ..kinematics.backbone import BackboneShape
    from .equilibrium import Equilibrium


@lru_cache(maxsize=32)
def arc_parameters(num: int) -> np.ndarray:
    """Read-only linspace(0, 1, num), shared by every call with the same num (>= 2)."""
    if num < 2:
        raise ValueError(f"num must be >= 2, got {num}")
    s = np.linspace(0.0, 1.0, num)
    s.setflags(write=False)
    return s


def forward_to(func: Callable) -> Callable:
    """A method that is ``func(arm, ...)``: func's signature and docstring, its defaults in
    one place (func's own)."""

    @functools.wraps(func)
    def method(self, *args, **kwargs):
        return func(self, *args, **kwargs)

    return method


@dataclass(frozen=True, eq=False)
class Section:
    """One section of an arm, from the base (``index`` 0).

    name: its name (the arm's name for a single-section arm). model: the section on its own,
    a single-section ArmModel (its actuators, muscle, A, D, equilibrium_twist...). link:
    (4, 4) fixed transform [m] from the previous section's tip frame (the arm base for the
    first) to this section's base frame. start: index of its first actuator in the arm's
    pressure vector.
    """

    name: str
    model: Any  # a single-section ArmModel
    link: np.ndarray
    index: int
    start: int

    @property
    def actuator_names(self) -> list[str]:
        return self.model.actuator_names

    @property
    def n_actuators(self) -> int:
        return self.model.n_actuators

    @property
    def slice(self) -> slice:
        """This section's actuators in the arm's pressure vector."""
        return slice(self.start, self.start + self.model.n_actuators)

    @property
    def muscle(self):
        return self.model.spec.muscle

    @property
    def contraction(self):
        return self.model.contraction

    @property
    def pressure_limits(self) -> tuple[float, float]:
        return self.model.pressure_limits

    @property
    def A(self) -> np.ndarray:
        return self.model.A

    @property
    def D(self) -> np.ndarray:
        return self.model.D

    @property
    def twist_map(self) -> np.ndarray:
        return self.model.twist_map

    def __repr__(self) -> str:
        return f"Section({self.name!r}, index={self.index}, actuators={self.actuator_names})"


class Arm(abc.ABC):
    """An arm of one or more sections of parallel muscles (see the module docstring).

    Pressures are gauge [Pa], for all actuators in the order of ``actuator_names``: (n,) or
    (N, n). Lengths in metres, twists [vx, vy, vz, wx, wy, wz] per unit s.
    """

    spec: "ArmSpec"
    _names: list[str]

    # --- description -------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def actuator_names(self) -> list[str]:
        return list(self._names)

    @property
    def n_actuators(self) -> int:
        return len(self._names)

    @property
    @abc.abstractmethod
    def sections(self) -> tuple[Section, ...]:
        """The sections from the base."""

    @property
    def n_sections(self) -> int:
        return len(self.sections)

    @property
    @abc.abstractmethod
    def links(self) -> np.ndarray:
        """(S, 4, 4) the sections' links [m]."""

    @property
    @abc.abstractmethod
    def actuator_pressure_limits(self) -> np.ndarray:
        """(n, 2) gauge pressure limits [Pa] of each actuator."""

    @property
    def tags(self) -> TagLayout | None:
        """The tag layout of the arm file (``tags:``), or None when it has none; the tag
        methods raise a clear error for an arm without one."""
        return self.spec.tags

    @property
    def tag_mounts(self) -> np.ndarray | None:
        """(K, 4, 4) each tag's mount on its backbone, in layout order (None without a layout)."""
        return self._tag_mounts

    def _check_last_axis(self, x, what: str) -> np.ndarray:
        x = real_array(x, what)
        if x.ndim not in (1, 2) or x.shape[-1] != self.n_actuators:
            raise ValueError(
                f"{what} must have shape ({self.n_actuators},) or (N, {self.n_actuators}), got {x.shape}"
            )
        if not np.all(np.isfinite(x)):
            bad = sorted({self._names[j] for j in np.argwhere(~np.isfinite(x))[:, -1]})
            raise ValueError(f"{what} not finite for actuator(s) {', '.join(bad)}")
        return x

    # --- forward model -----------------------------------------------------------------

    @abc.abstractmethod
    def pressure_problems(self, p, tolerance: float = 0.0) -> list[str]:
        """Reasons why gauge pressures p (n,) [Pa] are unusable; empty when all are fine."""

    @abc.abstractmethod
    def free_lengths(self, p) -> np.ndarray:
        """Gauge pressures [Pa] -> free-contraction lengths [m]; (n,) or (N, n)."""

    def neutral_lengths(self, p) -> np.ndarray:
        """Deprecated name of :meth:`free_lengths` (free-contraction lengths l(p) [m])."""
        warnings.warn(
            f"{type(self).__name__}.neutral_lengths is deprecated: use free_lengths",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.free_lengths(p)

    @abc.abstractmethod
    def section_twists_from_lengths(self, lengths) -> np.ndarray:
        """Free lengths [m] (n,) or (N, n) -> section twists (S, 6) or (N, S, 6)."""

    @abc.abstractmethod
    def section_twists(self, p) -> np.ndarray:
        """Gauge pressures [Pa] (n,) or (N, n) -> section twists (S, 6) or (N, S, 6)."""

    @abc.abstractmethod
    def evaluate(self, p, num: int = 20) -> "Equilibrium":
        """The unloaded model for gauge pressures p [Pa], batched (see the subclass)."""

    def equilibrium(
        self, pressures, *, gravity=None, tip_wrench=None, num: int = 20, solver_nodes: int = 30, initial=None
    ) -> ArmEquilibrium:
        """What the model says of one set of gauge pressures (n,) [Pa], for any arm, loaded
        or not: the whole-arm twist, section twists, shape, tip and ``num`` backbone poses.
        Loaded when gravity (3,) [m/s^2, base frame] or tip_wrench (6,) [N, N m, tip frame]
        is non-zero (``initial``: an earlier loaded solution to warm-start from); see
        :func:`cctm_model.arm.equilibrium.arm_equilibrium`."""
        return arm_equilibrium(
            self,
            pressures,
            gravity=gravity,
            tip_wrench=tip_wrench,
            num=num,
            solver_nodes=solver_nodes,
            initial=initial,
        )

    @abc.abstractmethod
    def shape(self, xi) -> "BackboneShape":
        """Curvature, bending plane, torsion, helix radius and pitch of a twist (per section)."""

    # --- poses -------------------------------------------------------------------------

    @abc.abstractmethod
    def backbone_poses(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Poses [m] along the backbone for a twist of this arm's kind."""

    @abc.abstractmethod
    def tip_pose(self, xi) -> np.ndarray:
        """Tip pose [m] for a twist of this arm's kind: (4, 4), or (N, 4, 4)."""

    @abc.abstractmethod
    def actuator_centerlines(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Each actuator's centre-line positions [m]: (n, num, 3), or (N, n, num, 3)."""

    @abc.abstractmethod
    def tip_pose_for_pressures(self, p) -> np.ndarray:
        """Tip pose [m] at gauge pressures p [Pa]: (n,) -> (4, 4), (N, n) -> (N, 4, 4)."""

    @abc.abstractmethod
    def section_backbone_poses(self, p, num: int = 20, s=None) -> np.ndarray:
        """Each section's backbone in the arm base frame at its own s: (S, num, 4, 4)."""

    @abc.abstractmethod
    def backbone_poses_for_pressures(self, p, num: int = 20, s=None) -> np.ndarray:
        """Poses along the whole arm at whole-arm s in [0, S]: (num, 4, 4), or (N, num, 4, 4)."""

    # --- Jacobians, targets, tags --------------------------------------------------------

    @abc.abstractmethod
    def tip_jacobian(self, p) -> np.ndarray:
        """Body-frame tip Jacobian [m/Pa, rad/Pa]: (n,) -> (6, n), (N, n) -> (N, 6, n)."""

    @abc.abstractmethod
    def backbone_jacobian(self, p, s) -> np.ndarray:
        """Body-frame Jacobian of the backbone pose at s [m/Pa, rad/Pa]."""

    solve_pressures_for_pose = forward_to(solve_pressures_for_pose)

    @abc.abstractmethod
    def tag_poses(self, xi, ids=None) -> np.ndarray:
        """Predicted tag poses [m] in the arm base frame for a twist of this arm's kind."""

    # --- variants ------------------------------------------------------------------------

    @abc.abstractmethod
    def with_stiffness(self, **changes) -> "Arm":
        """The same arm with some muscle stiffness entries replaced."""

    @abc.abstractmethod
    def with_muscle(self, muscle) -> "Arm":
        """The same geometry with another muscle characterization."""

    @abc.abstractmethod
    def with_masses(self, mass: float | None = None, tip_mass: float | None = None) -> "Arm":
        """The same arm with another mass [kg] and/or tip mass [kg]."""


__all__ = ["Arm", "PoseSolution", "Section", "arc_parameters", "forward_to"]
