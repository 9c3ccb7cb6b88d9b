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

What only makes sense for one section refuses with :class:`MultiSectionError` (a
ValueError) naming what to use instead: ``equilibrium_twist`` and ``twist_from_lengths``
(one twist), ``A``/``D``/``twist_map``, the twist inverse ``solve_pressures``, the loaded
model, and the one-twist tag fits (``fit_tags``; :func:`fit_section_twists` fits all the
section twists jointly instead).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..config.spec import ArmSpec
from ..errors import MultiSectionError
from ..kinematics.backbone import BackboneShape, backbone_poses, backbone_shape
from .single_section import ArmModel, Equilibrium, Section, _arc_parameters

__all__ = [
    "MultiSectionArmModel",
    "MultiSectionError",
    "Section",
    "SectionTagFit",
    "chain_bases",
    "chain_tip",
    "fit_section_twists",
]

_TIP = np.ones(1)
_TIP.setflags(write=False)


def chain_exponentials(twists) -> np.ndarray:
    """exp(xi_k) for twists (..., S, 6) -> (..., S, 4, 4)."""
    X = np.asarray(twists, dtype=float)
    return backbone_poses(X.reshape(-1, 6), _TIP)[:, 0].reshape(X.shape[:-1] + (4, 4))


def chain_bases(links, twists) -> np.ndarray:
    """Base frame of every section in the arm base frame: links (S, 4, 4), twists (..., S, 6)
    -> (..., S, 4, 4), B_0 = L_0 and B_k = B_{k-1} exp(xi_{k-1}) L_k."""
    links = np.asarray(links, dtype=float)
    E = chain_exponentials(twists)
    out = np.empty(E.shape)
    B = np.broadcast_to(links[0], E.shape[:-3] + (4, 4))
    for k in range(links.shape[0]):
        if k:
            B = B @ E[..., k - 1, :, :] @ links[k]
        out[..., k, :, :] = B
    return out


def chain_tip(links, twists) -> np.ndarray:
    """L_0 exp(xi_0) L_1 exp(xi_1) ... exp(xi_{S-1}): links (S, 4, 4), twists (..., S, 6)
    -> (..., 4, 4)."""
    E = chain_exponentials(twists)
    return chain_bases(links, twists)[..., -1, :, :] @ E[..., -1, :, :]


class MultiSectionArmModel(ArmModel):
    """An arm of S >= 2 sections in series (see the module docstring for the conventions).

    Made by ``ArmModel(spec)`` (and ``from_yaml``/``from_dict``) for an arm file with
    ``sections:``; ``isinstance(arm, ArmModel)`` holds.
    """

    def __init__(self, spec: ArmSpec):
        if len(spec.chain) < 2:
            raise ValueError(
                f"arm {spec.name!r}: a multi-section arm needs 2 or more sections, got {len(spec.chain)}"
            )
        self.spec = spec
        sections, start = [], 0
        for k, sec in enumerate(spec.chain):
            model = ArmModel(ArmSpec(sec.name, sec.muscle, sec.actuators, spec.source))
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

    def _single_only(self, what: str, instead: str):
        raise MultiSectionError(
            f"arm {self.name!r} has {self.n_sections} sections: {what} is for single-section arms; {instead}"
        )

    @property
    def A(self):
        self._single_only("A", "use arm.sections[k].A")

    @property
    def D(self):
        self._single_only("D", "use arm.sections[k].D")

    @property
    def twist_map(self):
        self._single_only("twist_map", "use arm.sections[k].twist_map")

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

    def twist_from_lengths(self, lengths):
        self._single_only(
            "twist_from_lengths", "use section_twists_from_lengths(lengths) for the (S, 6) section twists"
        )

    def equilibrium_twist(self, p):
        self._single_only(
            "equilibrium_twist (one twist)", "use section_twists(pressures) for the (S, 6) section twists"
        )

    def actuator_twists(self, xi):
        self._single_only("actuator_twists", "use arm.sections[k].model.actuator_twists(xi_k)")

    def _twists(self, xi) -> np.ndarray:
        X = np.asarray(xi, dtype=float)
        S = self.n_sections
        if X.ndim not in (2, 3) or X.shape[-2:] != (S, 6):
            raise ValueError(
                f"arm {self.name!r} has {S} sections: twists must have shape ({S}, 6) or (N, {S}, 6) (one per section), got {X.shape}"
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
        return chain_bases(self._links, self._twists(xi))

    def tip_pose(self, xi) -> np.ndarray:
        """Tip pose L_0 exp(xi_0) L_1 exp(xi_1) ... for section twists (S, 6): (4, 4), or (N, 4, 4)."""
        return chain_tip(self._links, self._twists(xi))

    def section_poses(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Each section's backbone B_k exp(s xi_k) in the arm base frame, at its own s
        (default linspace(0, 1, num)): (S, num, 4, 4), or (N, S, num, 4, 4)."""
        X = self._twists(xi)
        s = _arc_parameters(int(num)) if s is None else np.asarray(s, dtype=float).reshape(-1)
        B = chain_bases(self._links, X)
        local = np.stack([backbone_poses(X[..., k, :], s) for k in range(self.n_sections)], axis=-4)
        return B[..., None, :, :] @ local

    def backbone_arc_samples(self, num: int) -> np.ndarray:
        """linspace(0, S, num), the default whole-arm arc parameters of backbone_poses."""
        return _arc_parameters(int(num)) * self.n_sections

    def _poses_at(self, X: np.ndarray, where: list[tuple[int, float]]) -> np.ndarray:
        """Poses B_k exp(s_k xi_k) at (section, own s) pairs: (..., m, 4, 4)."""
        B = chain_bases(self._links, X)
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
                f"whole-arm arc parameters must lie in [0, {S}] ({S} sections), got {s[(s < 0) | (s > S) | ~np.isfinite(s)].tolist()}"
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

    def centerlines_of(self, poses):
        self._single_only("centerlines_of", "use actuator_centerlines(section_twists)")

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

    def twist_jacobian(self, p):
        self._single_only(
            "twist_jacobian (one twist)",
            "use arm.sections[k].model.twist_jacobian(p[..., arm.sections[k].slice])",
        )

    def _chain_parts(self, p):
        p = self._check_last_axis(p, "pressures")
        X = np.stack([s.model.equilibrium_twist(p[..., s.slice]) for s in self._sections], axis=-2)
        tjs = [s.model.twist_jacobian(p[..., s.slice]) for s in self._sections]
        return p, X, tjs

    def tip_jacobian(self, p) -> np.ndarray:
        """Body-frame tip Jacobian [m/Pa, rad/Pa] over all actuators, section by section:
        (n,) -> (6, n), (N, n) -> (N, 6, n), T(p + dp) ~ T(p) exp((J dp)^)
        (:func:`cctm_model.lie.chain.chain_jacobian` of the links and section twists)."""
        from ..lie.chain import chain_jacobian

        _, X, tjs = self._chain_parts(p)
        return chain_jacobian(list(self._links), [X[..., k, :] for k in range(self.n_sections)], tjs)

    def backbone_jacobian(self, p, s) -> np.ndarray:
        """Body-frame Jacobian of the backbone pose at whole-arm s in [0, S] (see
        backbone_poses): g(s; p + dp) ~ g(s; p) exp((J dp)^); the columns of the sections
        beyond s are zero. A scalar s gives (6, n) ((N, 6, n)); an array of m values (m, 6, n)
        ((N, m, 6, n)). ValueError for s outside [0, S]."""
        from ..lie.chain import chain_jacobian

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
        from ..estimation.tag_fit import _indices, _layout

        layout = _layout(self)
        X = self._twists(xi)
        k = list(range(len(layout.markers))) if ids is None else _indices(layout, np.atleast_1d(ids).tolist())
        return self._poses_at(X, [self._tag_sections[j] for j in k]) @ self._tag_mounts[k]

    def tag_sections(self, ids=None) -> list[tuple[int, float]]:
        """(section, its own s) of each tag id (default: layout order)."""
        from ..estimation.tag_fit import _indices, _layout

        layout = _layout(self)
        k = list(range(len(layout.markers))) if ids is None else _indices(layout, np.atleast_1d(ids).tolist())
        return [self._tag_sections[j] for j in k]

    def fit_tags(self, *args, **kwargs):
        self._single_only(
            "fit_tags (one constant twist)",
            "use fit_section_twists(ids, poses) for all the section twists at once",
        )

    def fit_section_twists(self, ids, poses, **kwargs) -> "SectionTagFit":
        """:func:`fit_section_twists` of this arm."""
        return fit_section_twists(self, ids, poses, **kwargs)

    def estimate_base_transform(self, *args, **kwargs):
        self._single_only("estimate_base_transform", "give the camera -> base transform")

    # --- inverse and loads ---------------------------------------------------------------

    def solve_pressures(self, *args, **kwargs):
        self._single_only(
            "solve_pressures (one desired twist)",
            "solve each section with arm.sections[k].model.solve_pressures",
        )

    def solve_pressures_loaded(self, *args, **kwargs):
        self._single_only("the loaded model", "the loaded model covers single-section arms only")

    def solve_loaded(self, *args, **kwargs):
        self._single_only("the loaded model", "the loaded model covers single-section arms only")

    def _with_sections(self, change) -> "MultiSectionArmModel":
        chain = tuple(dataclasses.replace(sec, muscle=change(sec.muscle)) for sec in self.spec.chain)
        return ArmModel(dataclasses.replace(self.spec, chain=chain, muscle=chain[0].muscle))

    def with_stiffness(self, **changes) -> "MultiSectionArmModel":
        """The same arm with some stiffness entries replaced in EVERY section's muscle."""
        k_a = changes.pop("axial_stiffness", None)

        def change(m):
            if k_a is not None:
                m = dataclasses.replace(m, axial_stiffness=float(k_a))
            return dataclasses.replace(m, stiffness=dataclasses.replace(m.stiffness, **changes))

        return self._with_sections(change)

    def with_muscle(self, muscle) -> "MultiSectionArmModel":
        """The same geometry with another muscle characterization in EVERY section."""
        from ..config.spec import MuscleSpec, load_muscle

        spec = muscle if isinstance(muscle, MuscleSpec) else load_muscle(muscle)
        return self._with_sections(lambda _: spec)

    def __repr__(self) -> str:
        return f"MultiSectionArmModel({self.name!r}, sections={[s.name for s in self._sections]}, actuators={self.actuator_names})"


# --- all section twists from one capture of layout tags ------------------------------------


@dataclass(frozen=True)
class SectionTagFit:
    """The section twists fitted to one capture of tags (see :func:`fit_section_twists`).

    twists: (S, 6) [m, rad per unit s]. ids: the capture's known ids as given. residuals:
    (K,) position residual |predicted - measured| per tag [m] in the order of ids. rms: [m]
    over the tags used. outliers: ids the robust fit rejected; used: ids in the final fit.
    blind_directions: (b, 6 S) unit directions of the stacked twists the tags did not see,
    left at the start's values.
    """

    twists: np.ndarray
    ids: tuple[int, ...]
    residuals: np.ndarray
    rms: float
    outliers: tuple[int, ...]
    used: tuple[int, ...]
    blind_directions: np.ndarray

    @property
    def twist(self) -> np.ndarray:
        """The (S, 6) twists (the name TagFit uses for its one twist)."""
        return self.twists


def fit_section_twists(
    arm: MultiSectionArmModel,
    ids,
    poses,
    *,
    initial=None,
    orientations: bool = False,
    robust: bool = True,
    rotation_weight: float | None = None,
    loss_scale: float | None = None,
    outlier_threshold: float | None = None,
    blind_ratio: float = 1e-7,
    tolerance: float = 1e-12,
    max_evaluations: int = 600,
) -> SectionTagFit:
    """All section twists (S, 6) whose predicted tags (``arm.tag_poses``) best match one
    capture of layout tags, least squares over the 6 S stacked twist components.

    ids: (K,) tag ids; poses: (K, 4, 4) their measured poses [m] in the ARM BASE frame. Ids
    not in the layout are ignored with an UnknownTagWarning. ``initial`` (S, 6) starts the
    search (e.g. ``arm.section_twists(p)``, the model); the other starts are the model at
    rest and every section straight; the best is refined. Positions count [m]; with
    ``orientations`` also each tag's rotation error [rad] times ``rotation_weight`` [m/rad].
    Each section needs at least 2 fitted tags with its own s > 0 (1 with orientations),
    else FitError. ``robust`` as :func:`cctm_model.estimation.tag_fit.fit_tags`: soft_l1 loss of scale
    ``loss_scale`` [m], then the worst tag is dropped while its position residual exceeds
    ``outlier_threshold`` [m] (as long as every section keeps its minimum) and the final
    twists are the plain least-squares optimum over the rest. Directions of the stacked
    twists the tags do not see are put back to the first start's values; the result is
    never worse (RMS over the tags used) than a start.
    """
    from scipy.optimize import least_squares

    from ..estimation.tag_fit import (
        DEFAULT_LOSS_SCALE,
        DEFAULT_OUTLIER_THRESHOLD,
        DEFAULT_ROTATION_WEIGHT,
        FitError,
        _capture_ids,
        _check_poses,
        _known,
        _layout,
        _minimum,
        _robust_cost,
    )  # fmt: skip
    from ..lie.se3 import so3_log

    rotation_weight = DEFAULT_ROTATION_WEIGHT if rotation_weight is None else float(rotation_weight)
    loss_scale = DEFAULT_LOSS_SCALE if loss_scale is None else float(loss_scale)
    outlier_threshold = DEFAULT_OUTLIER_THRESHOLD if outlier_threshold is None else float(outlier_threshold)
    S = arm.n_sections
    layout = _layout(arm, FitError)
    ids = _capture_ids(ids)
    poses = _check_poses(poses, len(ids), "poses")
    rest = arm.section_twists(arm.actuator_pressure_limits[:, 0])
    if initial is not None:
        initial = np.asarray(initial, dtype=float)
        if initial.shape != (S, 6) or not np.all(np.isfinite(initial)):
            raise FitError(f"initial must be {S} finite twists, shape ({S}, 6), got {initial.shape}")
    rows, _ = _known(layout, ids)
    known = [ids[r] for r in rows]
    where = arm.tag_sections(known) if known else []
    sec = np.array([k for k, _ in where], dtype=int)
    local = np.array([t for _, t in where], dtype=float)
    Q = poses[rows]
    q, rt = Q[:, :3, 3], np.swapaxes(Q[:, :3, :3], -1, -2)
    need = _minimum(orientations)
    mask = np.ones(len(rows), dtype=bool)

    def counts(m) -> np.ndarray:
        return np.array([np.count_nonzero(m & (sec == k) & (local > 0)) for k in range(S)])

    short = [arm.sections[k].name for k, c in enumerate(counts(mask)) if c < need]
    if short:
        what = "positions and orientations" if orientations else "positions"
        raise FitError(
            f"section twists from tag {what} need at least {need} known tag(s) with s > 0 on every section; too few on {', '.join(short)} (ids {ids})"
        )

    def predicted(x):
        return arm.tag_poses(x.reshape(x.shape[:-1] + (S, 6)), known)

    def residual(x, m):
        g = predicted(x)
        r = g[..., :3, 3] - q
        if orientations:
            r = np.concatenate([r, rotation_weight * so3_log(rt @ g[..., :3, :3])], axis=-1)
        r = r[..., m, :]
        return r.reshape(r.shape[:-2] + (-1,))

    def jacobian(x, m, h: float = 1e-6):
        steps = h * np.eye(6 * S)
        r = residual(np.concatenate([x + steps, x - steps]), m)
        return ((r[: 6 * S] - r[6 * S :]) / (2 * h)).T

    def position_residuals(x):
        return np.linalg.norm(predicted(x)[:, :3, 3] - q, axis=1)

    def rms(x, m) -> float:
        return float(np.sqrt(np.mean(position_residuals(x)[m] ** 2)))

    straight = np.zeros((S, 6))
    straight[:, 0] = np.linalg.norm(rest[:, :3], axis=1)
    starts = ([] if initial is None else [initial.reshape(-1)]) + [rest.reshape(-1), straight.reshape(-1)]

    def bounds(m):
        # As fit_tags: each section's |w_i| below the Nyquist rate of its tags' spacing in its
        # own s (tags sample the section at discrete s), widened to contain the starts.
        lo, hi = np.full((S, 6), -np.inf), np.full((S, 6), np.inf)
        for k in range(S):
            gaps = np.diff(np.concatenate([[0.0], np.unique(local[m & (sec == k)])]))
            w = np.maximum(
                np.pi / gaps.max() * 0.999,
                1.5 * np.max(np.abs(np.array(starts).reshape(-1, S, 6)[:, k, 3:]), axis=0),
            )
            lo[k, 3:], hi[k, 3:] = -w, w
        return lo.reshape(-1), hi.reshape(-1)

    def solve(x0, m, loss):
        b = bounds(m)
        result = least_squares(
            residual, np.clip(x0, b[0], b[1]), args=(m,), method="trf", jac=jacobian, bounds=b, x_scale="jac", loss=loss,
            f_scale=loss_scale, xtol=tolerance, ftol=tolerance, gtol=tolerance, max_nfev=max_evaluations,
        )  # fmt: skip
        if result.status < 0 or not np.all(np.isfinite(result.x)):
            raise FitError(f"section twist fit failed: {result.message}")
        return result.x

    if robust:
        x = min(
            (solve(x0, mask, "soft_l1") for x0 in starts),
            key=lambda x: _robust_cost(residual(x, mask), loss_scale),
        )
        while True:
            res = np.where(mask, position_residuals(x), -np.inf)
            worst = int(np.argmax(res))
            if res[worst] <= outlier_threshold:
                break
            trial = mask.copy()
            trial[worst] = False
            if np.any(counts(trial) < need):
                break
            mask = trial
            x = solve(x, mask, "soft_l1")
        x = solve(x, mask, "linear")
    else:
        x = min((solve(x0, mask, "linear") for x0 in starts), key=lambda x: rms(x, mask))
    jac = jacobian(x, mask)
    _, sv, vt = np.linalg.svd(jac, full_matrices=True)
    blind = vt[np.concatenate([sv, np.zeros(6 * S - sv.size)]) < blind_ratio * sv[0]]
    if len(blind):
        x = x + blind.T @ (blind @ (starts[0] - x))
    best_start = min(starts, key=lambda x0: rms(x0, mask))
    if rms(best_start, mask) < rms(x, mask):
        x = best_start
    residuals = np.full(len(ids), np.nan)
    residuals[rows] = position_residuals(x)
    return SectionTagFit(
        twists=x.reshape(S, 6),
        ids=tuple(ids),
        residuals=residuals,
        rms=rms(x, mask),
        outliers=tuple(known[j] for j in np.flatnonzero(~mask)),
        used=tuple(known[j] for j in np.flatnonzero(mask)),
        blind_directions=blind,
    )


# ArmModel(spec) of a spec with a chain is one of these (see ArmModel.__new__).
ArmModel._chain_class = MultiSectionArmModel
