"""Multi-section arms: several sections of parallel muscles in series.

Each section is an arm of the paper on its own (its actuators, its muscle characterization,
its A, D and A^+ D), with its own equilibrium twist xi_k = A_k^+ D_k l_k; a fixed ``link``
L_k takes the previous section's tip frame (the arm base for the first section) to section
k's base frame. So section k's base frame, in the arm base frame, is

    B_0 = L_0,   B_k = B_{k-1} exp(xi_{k-1}) L_k,

its backbone is B_k exp(s xi_k) for its own s in [0, 1], and the tip is
L_0 exp(xi_0) L_1 exp(xi_1) ... exp(xi_{S-1}).

Conventions of a multi-section arm (S >= 2 sections), for every method of
:class:`MultiSectionArmModel`:
- pressures (and free lengths) are given for all actuators, section by section, in the
  order of ``actuator_names``: (n,) or (N, n), n the total;
- a "twist" argument is the stack of the section twists, (S, 6), or (N, S, 6) for a batch;
- the whole-arm arc parameter s runs over [0, S]: section k (from 0) spans [k, k + 1], at
  its own s - k; an interior integer s = k is section k's base (after link L_k), s = S the
  tip. Tag arc positions in the arm file use it too. ``section_poses`` samples each section
  at its own s in [0, 1] instead.

The arm is composed of its sections, each a single-section ``ArmModel``
(``arm.sections[k].model``); what both kinds do is :class:`~cctm_model.arm.base.Arm`. What
only makes sense for one section (one twist: ``equilibrium_twist``, ``A``, ``D``, the twist
inverse ``solve_pressures``, the loaded inverse, the one-twist ``fit_tags``) is not an
attribute here; asking for it raises :class:`NotForMultiSection` (an AttributeError and a
MultiSectionError) naming what to use instead.

(Over 400 lines: the chain's every forward, pose, Jacobian and tag method, and the deprecated
chain helpers.)
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence

import numpy as np

from ..config import ArmSpec, MuscleSpec, load_muscle
from ..errors import MultiSectionError
from ..estimation.section_fit import SectionTagFit, fit_section_twists
from ..estimation.tag_fit import layout_indices, layout_of
from ..kinematics.backbone import BackboneShape, backbone_poses, backbone_shape
from ..lie import chain
from ..lie.chain import chain_jacobian
from ..statics.loaded import solve_loaded
from .base import Arm, Section, arc_parameters, forward_to
from .equilibrium import Equilibrium

__all__ = [
    "MultiSectionArmModel",
    "MultiSectionError",
    "NotForMultiSection",
    "Section",
    "SectionTagFit",
    "fit_section_twists",
]


def _per_section(X: np.ndarray) -> list[np.ndarray]:
    """Stacked section twists (..., S, 6) -> S twists (..., 6), the chain's argument."""
    return [X[..., k, :] for k in range(X.shape[-2])]


def chain_bases(links, twists) -> np.ndarray:
    """Deprecated: :func:`cctm_model.lie.chain.chain_bases`, which takes one twist per
    section. Here, as before: links (S, 4, 4), twists stacked (..., S, 6) -> (..., S, 4, 4)."""
    warnings.warn(
        "cctm_model.sections.chain_bases is deprecated: use cctm_model.lie.chain.chain_bases",
        DeprecationWarning,
        stacklevel=2,
    )
    return chain.chain_bases(
        list(np.asarray(links, dtype=float)), _per_section(np.asarray(twists, dtype=float))
    )


def chain_tip(links, twists) -> np.ndarray:
    """Deprecated: :func:`cctm_model.lie.chain.chain_pose`, which takes one twist per section.
    Here, as before: links (S, 4, 4), twists stacked (..., S, 6) -> (..., 4, 4)."""
    warnings.warn(
        "cctm_model.sections.chain_tip is deprecated: use cctm_model.lie.chain.chain_pose",
        DeprecationWarning,
        stacklevel=2,
    )
    return chain.chain_pose(
        list(np.asarray(links, dtype=float)), _per_section(np.asarray(twists, dtype=float))
    )


class NotForMultiSection(MultiSectionError, AttributeError):
    """A single-section attribute asked of a multi-section arm; the message says what to use."""


#: single-section attributes -> what a multi-section arm offers instead
_INSTEAD = {
    "A": "use arm.sections[k].A",
    "D": "use arm.sections[k].D",
    "twist_map": "use arm.sections[k].twist_map",
    "twist_from_lengths": "use section_twists_from_lengths(lengths) for the (S, 6) section twists",
    "equilibrium_twist": "use section_twists(pressures) for the (S, 6) section twists",
    "actuator_twists": "use arm.sections[k].model.actuator_twists(xi_k)",
    "twist_jacobian": "use arm.sections[k].model.twist_jacobian(p[..., arm.sections[k].slice])",
    "centerlines_of": "use actuator_centerlines(section_twists)",
    "fit_tags": "use fit_section_twists(ids, poses) for all the section twists at once",
    "estimate_base_transform": "give the camera -> base transform",
    "solve_pressures": "solve each section with arm.sections[k].model.solve_pressures",
    "solve_pressures_loaded": "the loaded model covers single-section arms only",
}


class MultiSectionArmModel(Arm):
    """An arm of S >= 2 sections in series (see the module docstring for the conventions).

    Made by ``ArmModel.from_yaml`` / ``from_dict`` / ``from_spec`` for an arm file with
    ``sections:``: ``spec`` the whole arm's, ``section_models`` one single-section arm model
    per entry of ``spec.chain``, in order.
    """

    def __init__(self, spec: ArmSpec, section_models: Sequence[Arm]):
        if len(spec.chain) < 2:
            raise ValueError(
                f"arm {spec.name!r}: a multi-section arm needs 2 or more sections, got {len(spec.chain)}"
            )
        if len(section_models) != len(spec.chain):
            raise ValueError(
                f"arm {spec.name!r}: {len(spec.chain)} sections but {len(section_models)} section models"
            )
        self.spec = spec
        sections, start = [], 0
        for k, (sec, model) in enumerate(zip(spec.chain, section_models)):
            link = np.array(sec.link, dtype=float)
            link.setflags(write=False)
            sections.append(Section(sec.name, model, link, k, start))
            start += model.n_actuators
        self._sections = tuple(sections)
        self._links = np.stack([s.link for s in sections])
        self._links.setflags(write=False)
        self._names = [a.name for a in spec.actuators]
        self._single = (len(self._names),)
        self.unconstrained_directions = [
            f"{s.name}: {d}" for s in sections for d in s.model.unconstrained_directions
        ]
        # Section and section-local s of each tag, and its mount relative to that section's backbone.
        self._tag_sections = self._tag_mounts = None
        if spec.tags is not None:
            owner = [k for k, s in enumerate(sections) for _ in range(s.n_actuators)]
            where, mounts = [], []
            for m in spec.tags.markers:
                k = (
                    owner[m.actuator]
                    if m.actuator is not None
                    else min(int(np.floor(m.s)), len(sections) - 1)
                )
                where.append((k, m.s - k))
                g = m.offset if m.actuator is None else spec.actuators[m.actuator].transform @ m.offset
                mounts.append(g)
            self._tag_sections = where
            self._tag_mounts = np.stack(mounts)
            self._tag_mounts.setflags(write=False)

    # --- description -------------------------------------------------------------------

    @property
    def sections(self) -> tuple[Section, ...]:
        return self._sections

    @property
    def n_sections(self) -> int:
        return len(self._sections)

    # Static equilibrium under gravity and a tip wrench, all sections in one solve.
    solve_loaded = forward_to(solve_loaded)

    def __getattr__(self, name: str):
        # only reached for attributes the class does not have
        if name in _INSTEAD:
            raise NotForMultiSection(
                f"arm {self.name!r} has {self.n_sections} sections: {name} is for single-section arms; "
                f"{_INSTEAD[name]}"
            )
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def links(self) -> np.ndarray:
        """(S, 4, 4) the sections' links L_k [m]."""
        return self._links

    @property
    def actuator_transforms(self) -> np.ndarray:
        """(n, 4, 4) g_oi, each relative to its own section's base curve."""
        return np.stack([a.transform for a in self.spec.actuators])

    def _common(self, what: str, values: list):
        first = values[0]
        if all(v == first for v in values[1:]):
            return first
        raise MultiSectionError(
            f"arm {self.name!r}: its sections have different {what}; use arm.sections[k].{what} "
            f"(or actuator_pressure_limits for the limits of each actuator)"
        )

    @property
    def contraction(self):
        """The contraction model shared by every section; MultiSectionError when they differ."""
        return self._common("contraction", [s.contraction for s in self._sections])

    @property
    def pressure_limits(self) -> tuple[float, float]:
        """(p_min, p_max) gauge [Pa] shared by every section; MultiSectionError when they differ."""
        return self._common("pressure_limits", [tuple(s.pressure_limits) for s in self._sections])

    @property
    def actuator_pressure_limits(self) -> np.ndarray:
        """(n, 2) gauge pressure limits [Pa] of each actuator (its section's muscle)."""
        return np.array(
            [s.pressure_limits for s in self._sections for _ in range(s.n_actuators)], dtype=float
        )

    # --- forward model -----------------------------------------------------------------

    def pressure_problems(self, p, tolerance: float = 0.0) -> list[str]:
        """Reasons why gauge pressures p (n,) [Pa] are unusable, each section against its own
        muscle's limits; empty when all are fine."""
        p = np.asarray(p, dtype=float).reshape(-1)
        if p.shape != (self.n_actuators,):
            return [f"expected {self.n_actuators} pressures, got {p.size}"]
        return [msg for s in self._sections for msg in s.model.pressure_problems(p[s.slice], tolerance)]

    def free_lengths(self, p) -> np.ndarray:
        """Gauge pressures [Pa] of all actuators -> free lengths [m]: (n,) or (N, n), each
        section through its own muscle. Non-finite or out-of-range pressures raise ValueError."""
        p = self._check_last_axis(p, "pressures")
        return np.concatenate([s.model.free_lengths(p[..., s.slice]) for s in self._sections], axis=-1)

    def section_twists_from_lengths(self, lengths) -> np.ndarray:
        """Free lengths [m] (n,) or (N, n) -> section twists (S, 6) or (N, S, 6)."""
        lengths = self._check_last_axis(lengths, "lengths")
        return np.stack([s.model.twist_from_lengths(lengths[..., s.slice]) for s in self._sections], axis=-2)

    def section_twists(self, p) -> np.ndarray:
        """Gauge pressures [Pa] (n,) or (N, n) -> equilibrium twist of each section, (S, 6) or
        (N, S, 6): section k's own A_k^+ D_k l_k."""
        p = self._check_last_axis(p, "pressures")
        return np.stack([s.model.equilibrium_twist(p[..., s.slice]) for s in self._sections], axis=-2)

    def _twists(self, xi) -> np.ndarray:
        X = np.asarray(xi, dtype=float)
        S = self.n_sections
        if X.ndim not in (2, 3) or X.shape[-2:] != (S, 6):
            raise ValueError(
                f"arm {self.name!r} has {S} sections: twists must have shape ({S}, 6) or (N, {S}, 6) "
                f"(one per section), got {X.shape}"
            )
        if not np.all(np.isfinite(X)):
            raise ValueError("twists not finite")
        return X

    def evaluate(self, p, num: int = 20) -> Equilibrium:
        """The whole model for gauge pressures p [Pa], (n,) or (N, n): free lengths, the
        section twists (S, 6) as ``twist``, the shape of each section ((S,) fields), ``num``
        whole-arm backbone poses at s = linspace(0, S, num) (the last is the tip) and each
        actuator's centre-line (n, num, 3) on its own section at s = linspace(0, 1, num)."""
        pressures = np.array(p, dtype=float)
        lengths = self.free_lengths(pressures)
        X = self.section_twists_from_lengths(lengths)
        return Equilibrium(
            pressures,
            lengths,
            X,
            backbone_shape(X),
            self.backbone_poses(X, num),
            self.actuator_centerlines(X, num),
        )

    # --- poses -------------------------------------------------------------------------

    def section_bases(self, xi) -> np.ndarray:
        """(S, 4, 4) base frame of each section in the arm base frame, (N, S, 4, 4) for a batch."""
        X = self._twists(xi)
        return chain.chain_bases(self._links, _per_section(X))

    def tip_pose(self, xi) -> np.ndarray:
        """Tip pose L_0 exp(xi_0) L_1 exp(xi_1) ... for section twists (S, 6): (4, 4), or (N, 4, 4)."""
        X = self._twists(xi)
        return chain.chain_pose(self._links, _per_section(X))

    def section_poses(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Each section's backbone B_k exp(s xi_k) in the arm base frame, at its own s
        (default linspace(0, 1, num)): (S, num, 4, 4), or (N, S, num, 4, 4)."""
        X = self._twists(xi)
        s = arc_parameters(int(num)) if s is None else np.asarray(s, dtype=float).reshape(-1)
        B = self.section_bases(X)
        local = np.stack([backbone_poses(X[..., k, :], s) for k in range(self.n_sections)], axis=-4)
        return B[..., None, :, :] @ local

    def backbone_arc_samples(self, num: int) -> np.ndarray:
        """linspace(0, S, num), the default whole-arm arc parameters of backbone_poses."""
        return arc_parameters(int(num)) * self.n_sections

    def _poses_at(self, X: np.ndarray, where: list[tuple[int, float]]) -> np.ndarray:
        """Poses B_k exp(s_k xi_k) at (section, own s) pairs: (..., m, 4, 4)."""
        B = self.section_bases(X)
        out = np.empty(X.shape[:-2] + (len(where), 4, 4))
        for k in range(self.n_sections):
            idx = [j for j, (sec, _) in enumerate(where) if sec == k]
            if idx:
                local = backbone_poses(X[..., k, :], np.array([where[j][1] for j in idx]))
                out[..., idx, :, :] = B[..., k, None, :, :] @ local
        return out

    def whole_arm_arc(self, s) -> list[tuple[int, float]]:
        """Whole-arm arc parameters s in [0, S] -> (section, its own s) pairs; ValueError
        outside [0, S]."""
        s = np.asarray(s, dtype=float).reshape(-1)
        S = self.n_sections
        if not np.all((s >= 0) & (s <= S)):
            raise ValueError(
                f"whole-arm arc parameters must lie in [0, {S}] ({S} sections), "
                f"got {s[(s < 0) | (s > S) | ~np.isfinite(s)].tolist()}"
            )
        k = np.minimum(np.floor(s).astype(int), S - 1)
        return list(zip(k.tolist(), (s - k).tolist()))

    def backbone_poses(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Poses along the whole arm at whole-arm arc parameters s in [0, S] (default
        linspace(0, S, num)): (num, 4, 4), or (N, num, 4, 4) for (N, S, 6) twists."""
        X = self._twists(xi)
        s = self.backbone_arc_samples(num) if s is None else s
        return self._poses_at(X, self.whole_arm_arc(s))

    def actuator_centerlines(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Each actuator's centre-line [m] along its own section, at the section's own s
        (default linspace(0, 1, num)): (n, num, 3), or (N, n, num, 3)."""
        P = self.section_poses(xi, num, s)
        return np.concatenate(
            [sec.model._centerlines(P[..., k, :, :, :]) for k, sec in enumerate(self._sections)], axis=-3
        )

    def shape(self, xi) -> BackboneShape:
        """The shape of each section (curvature, torsion, ... of its own twist): (S,) fields,
        (N, S) for a batch."""
        return backbone_shape(self._twists(xi))

    # --- pressures -> poses (any number of sections; defined on ArmModel too) ---------

    def tip_pose_for_pressures(self, p) -> np.ndarray:
        return self.tip_pose(self.section_twists(p))

    def section_backbone_poses(self, p, num: int = 20, s=None) -> np.ndarray:
        return self.section_poses(self.section_twists(p), num, s)

    def backbone_poses_for_pressures(self, p, num: int = 20, s=None) -> np.ndarray:
        return self.backbone_poses(self.section_twists(p), num, s)

    # --- Jacobians ----------------------------------------------------------------------

    def _chain_parts(self, p):
        p = self._check_last_axis(p, "pressures")
        X = np.stack([s.model.equilibrium_twist(p[..., s.slice]) for s in self._sections], axis=-2)
        tjs = [s.model.twist_jacobian(p[..., s.slice]) for s in self._sections]
        return p, X, tjs

    def tip_jacobian(self, p) -> np.ndarray:
        """Body-frame tip Jacobian [m/Pa, rad/Pa] over all actuators, section by section:
        (n,) -> (6, n), (N, n) -> (N, 6, n), T(p + dp) ~ T(p) exp((J dp)^)
        (:func:`cctm_model.lie.chain.chain_jacobian` of the links and section twists)."""
        _, X, tjs = self._chain_parts(p)
        return chain_jacobian(list(self._links), [X[..., k, :] for k in range(self.n_sections)], tjs)

    def backbone_jacobian(self, p, s) -> np.ndarray:
        """Body-frame Jacobian of the backbone pose at whole-arm s in [0, S] (see
        backbone_poses): g(s; p + dp) ~ g(s; p) exp((J dp)^); the columns of the sections
        beyond s are zero. A scalar s gives (6, n) ((N, 6, n)); an array of m values (m, 6, n)
        ((N, m, 6, n)). ValueError for s outside [0, S]."""
        scalar = np.ndim(s) == 0
        if np.ndim(s) > 1:
            raise ValueError(f"s must be a number or a 1-D array in [0, {self.n_sections}], got {s!r}")
        where = self.whole_arm_arc(s)
        p, X, tjs = self._chain_parts(p)
        out = []
        for k, local in where:
            twists = [X[..., j, :] for j in range(k)] + [local * X[..., k, :]]
            J = chain_jacobian(list(self._links[: k + 1]), twists, tjs[:k] + [local * tjs[k]])
            rest = sum(sec.n_actuators for sec in self._sections[k + 1 :])
            out.append(np.concatenate([J, np.zeros(J.shape[:-1] + (rest,))], axis=-1) if rest else J)
        return out[0] if scalar else np.stack(out, axis=-3)

    # --- tags --------------------------------------------------------------------------

    def tag_poses(self, xi, ids=None) -> np.ndarray:
        """Predicted tag poses B_k exp(s xi_k) g_oi g_offset [m] in the arm base frame for
        section twists (S, 6) -> (K, 4, 4), (N, S, 6) -> (N, K, 4, 4); ``ids`` in the order
        given (default: layout order). ValueError for an unknown id or an arm without tags."""
        layout = layout_of(self)
        X = self._twists(xi)
        k = layout_indices(layout, ids)
        return self._poses_at(X, [self._tag_sections[j] for j in k]) @ self._tag_mounts[k]

    def tag_sections(self, ids=None) -> list[tuple[int, float]]:
        """(section, its own s) of each tag id (default: layout order)."""
        layout = layout_of(self)
        k = layout_indices(layout, ids)
        return [self._tag_sections[j] for j in k]

    # All section twists fitted jointly to one capture of layout tags (base frame).
    fit_section_twists = forward_to(fit_section_twists)

    # --- variants ------------------------------------------------------------------------

    def _with_sections(self, change) -> "MultiSectionArmModel":
        """The arm whose section models are change(model) of each of today's."""
        models = [change(sec.model) for sec in self._sections]
        chain = tuple(
            dataclasses.replace(sec, muscle=m.spec.muscle) for sec, m in zip(self.spec.chain, models)
        )
        return MultiSectionArmModel(
            dataclasses.replace(self.spec, chain=chain, muscle=chain[0].muscle), models
        )

    def with_stiffness(self, **changes) -> "MultiSectionArmModel":
        """The same arm with some stiffness entries replaced in EVERY section's muscle."""
        return self._with_sections(lambda model: model.with_stiffness(**changes))

    def with_muscle(self, muscle) -> "MultiSectionArmModel":
        """The same geometry with another muscle characterization in EVERY section."""
        spec = muscle if isinstance(muscle, MuscleSpec) else load_muscle(muscle)
        return self._with_sections(lambda model: model.with_muscle(spec))

    def with_masses(self, mass: float | None = None, tip_mass: float | None = None) -> "MultiSectionArmModel":
        """The same arm with another mass [kg] (spread over all sections) and/or tip mass [kg]
        (the sections unchanged: masses act in the loaded model only)."""
        changes = {k: float(v) for k, v in (("mass", mass), ("tip_mass", tip_mass)) if v is not None}
        for k, v in changes.items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be finite and >= 0 kg, got {v!r}")
        return MultiSectionArmModel(
            dataclasses.replace(self.spec, **changes), [s.model for s in self._sections]
        )

    def __repr__(self) -> str:
        sections = [s.name for s in self._sections]
        return f"MultiSectionArmModel({self.name!r}, sections={sections}, actuators={self.actuator_names})"
