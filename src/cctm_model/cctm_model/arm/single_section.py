"""The arm of one section, the paper's: the unloaded equilibrium xi* = A^+ D l (eq.
``model_final``), its poses and Jacobians, and the loaded statics, inverse and tag fits
it forwards to (:class:`ArmModel`).

A = sum_i Ad(g_oi)^-T K Ad(g_oi)^-1 and D[:, i] = Ad(g_oi)^-T K e1 depend on the arm's
geometry and muscle stiffness only, so A^+ D is computed once per arm and a forward solve is
one (6 x n) matrix product, batched over any number of configurations.

(Over 400 lines: one class, the paper's model with its poses, Jacobians and the methods that
forward to the other layers.)
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..arrays import real_array
from ..config import ArmSpec, MuscleSpec, arm_from_dict, load_arm, load_muscle
from ..errors import MultiSectionError, RankDeficiencyWarning
from ..estimation import extrinsic, tag_fit
from ..inverse.twist import solve_pressures, solve_pressures_loaded
from ..kinematics.backbone import BackboneShape, backbone_poses, backbone_shape
from ..lie.chain import chain_jacobian
from ..lie.se3 import adjoint_inverse, se3_right_jacobian
from ..statics.loaded import solve_loaded
from .base import Arm, Section, arc_parameters, forward_to
from .equilibrium import Equilibrium
from .multi_section import MultiSectionArmModel

__all__ = ["ArmModel", "Equilibrium", "RankDeficiencyWarning", "Section", "TWIST_COMPONENTS"]

TWIST_COMPONENTS = ("vx", "vy", "vz", "wx", "wy", "wz")

# Eigenvalues of A below this fraction of the largest count as zero (unconstrained directions).
_RANK_TOLERANCE = 1e-10


_TIP = np.ones(1)
_TIP.setflags(write=False)

_IDENTITY_LINK = np.eye(4)
_IDENTITY_LINK.setflags(write=False)


def _within(values: list, lo: float, hi: float) -> bool:
    """All values in [lo, hi] (False for NaN): the fast check of a valid configuration."""
    for x in values:
        if not lo <= x <= hi:
            return False
    return True


def _describe_direction(vec: np.ndarray) -> str:
    vec = vec / vec[np.argmax(np.abs(vec))]
    terms = [(c, n) for c, n in zip(vec, TWIST_COMPONENTS) if abs(c) > 1e-9]
    if len(terms) == 1:
        return terms[0][1]
    return " ".join(f"{'+' if c >= 0 else '-'} {abs(c):.4g} {n}" for c, n in terms).lstrip("+ ")


class ArmModel(Arm):
    """A continuum arm of one section of parallel muscles (the paper's).

    Lengths in metres, gauge pressures in pascals, twists [vx, vy, vz, wx, wy, wz] per unit s.
    ``ArmModel.from_yaml`` / ``from_dict`` / ``from_spec`` give a
    :class:`~cctm_model.arm.multi_section.MultiSectionArmModel` for an arm file with
    ``sections:``; ``ArmModel(spec)`` is this class, of one section only.
    """

    def __init__(self, spec: ArmSpec):
        if getattr(spec, "chain", ()):
            raise MultiSectionError(
                f"arm {spec.name!r} has {len(spec.chain)} sections: ArmModel(spec) is one section; "
                "use ArmModel.from_spec(spec) (or from_yaml/from_dict) for any arm"
            )
        self.spec = spec
        K = spec.muscle.stiffness.matrix
        e1 = np.zeros(6)
        e1[0] = 1.0
        ad_inv = adjoint_inverse(np.stack([a.transform for a in spec.actuators]))  # (n, 6, 6)
        ad_inv_t = np.swapaxes(ad_inv, -1, -2)
        self._A = np.einsum("nij,jk,nkl->il", ad_inv_t, K, ad_inv)
        self._A = 0.5 * (self._A + self._A.T)  # exact symmetry, removes rounding asymmetry
        self._D = np.einsum("nij,j->in", ad_inv_t, K @ e1)
        self._ad_inv = ad_inv
        self._transforms = np.stack([a.transform for a in spec.actuators])
        self._names = [a.name for a in spec.actuators]
        self._single = (len(spec.actuators),)
        eigval, eigvec = np.linalg.eigh(self._A)
        null = eigval <= _RANK_TOLERANCE * max(eigval.max(), 0.0)
        self.unconstrained_directions: list[str] = [
            _describe_direction(eigvec[:, k]) for k in np.flatnonzero(null)
        ]
        # Pseudo-inverse from the eigendecomposition, with the same cut-off as the rank test.
        inv = np.where(null, 0.0, 1.0 / np.where(null, 1.0, eigval))
        self._A_pinv = (eigvec * inv) @ eigvec.T
        # Full rank: a direct solve is more accurate than multiplying by the pseudo-inverse.
        self._twist_map = self._A_pinv @ self._D if null.any() else np.linalg.solve(self._A, self._D)
        self._twist_map_t = self._twist_map.T
        self._offsets = self._transforms[:, :, 3].T.copy()  # (4, n) homogeneous actuator positions [m]
        self._tag_mounts = None if spec.tags is None else tag_fit.tag_mounts(spec.tags, self._transforms)
        for arr in (
            self._A,
            self._D,
            self._A_pinv,
            self._twist_map,
            self._ad_inv,
            self._transforms,
            self._offsets,
        ):
            arr.setflags(write=False)
        if self.unconstrained_directions:
            warnings.warn(
                f"arm {spec.name!r}: A is rank deficient (rank {6 - int(null.sum())} of 6); "
                f"unconstrained direction(s) {', '.join(self.unconstrained_directions)} "
                "are set to zero by the pseudo-inverse",
                RankDeficiencyWarning,
                stacklevel=3,
            )

    # --- construction ------------------------------------------------------------------

    @staticmethod
    def from_spec(spec: ArmSpec) -> Arm:
        """The model of an arm spec: an ArmModel for one section, a MultiSectionArmModel of
        ArmModel sections for a spec with a chain of two or more."""
        if not getattr(spec, "chain", ()):
            return ArmModel(spec)
        models = [ArmModel(ArmSpec(sec.name, sec.muscle, sec.actuators, spec.source)) for sec in spec.chain]
        return MultiSectionArmModel(spec, models)

    @staticmethod
    def from_yaml(path: str | Path) -> Arm:
        """Load config/arms/<arm>.yaml, of one section or several (raises ConfigError naming
        file, field and problem)."""
        return ArmModel.from_spec(load_arm(path))

    @staticmethod
    def from_dict(d: Any, base_dir: str | Path | None = None) -> Arm:
        """Same schema as the YAML file; ``muscle`` may be inline or a path relative to base_dir."""
        return ArmModel.from_spec(arm_from_dict(d, "<dict>", base_dir))

    # --- description -------------------------------------------------------------------

    @property
    def n_actuators(self) -> int:
        return self._single[0]

    @property
    def actuator_transforms(self) -> np.ndarray:
        """(n, 4, 4) g_oi, base curve -> actuator frame."""
        return self._transforms.copy()

    @property
    def contraction(self):
        return self.spec.muscle.contraction

    @property
    def pressure_limits(self) -> tuple[float, float]:
        """(p_min, p_max) gauge pressure [Pa] of every actuator."""
        return self.contraction.pressure_range

    @property
    def A(self) -> np.ndarray:
        """(6, 6) sum_i Ad_oi^-T K Ad_oi^-1 (stiffness normalised by K_eps)."""
        return self._A

    @property
    def D(self) -> np.ndarray:
        """(6, n) columns Ad_oi^-T K e1."""
        return self._D

    @property
    def twist_map(self) -> np.ndarray:
        """(6, n) A^+ D: free lengths [m] -> equilibrium twist."""
        return self._twist_map

    # --- forward model -----------------------------------------------------------------

    def pressure_problems(self, p, tolerance: float = 0.0) -> list[str]:
        """Reasons why gauge pressures p (n,) [Pa] are unusable; empty when all are fine.
        Values within ``tolerance`` [Pa] outside the limits are accepted (sensor noise)."""
        try:
            p = real_array(p, "pressures").reshape(-1)
        except ValueError as e:
            return [str(e)]
        if p.shape != (self.n_actuators,):
            return [f"expected {self.n_actuators} pressures, got {p.size}"]
        lo, hi = self.pressure_limits
        problems = []
        for name, x in zip(self._names, p.tolist()):
            if not np.isfinite(x):
                problems.append(f"{name}: pressure is {x}")
            elif x < lo - tolerance or x > hi + tolerance:
                problems.append(f"{name}: pressure {x:.6g} Pa outside [{lo:.6g}, {hi:.6g}] Pa")
        return problems

    def free_lengths(self, p) -> np.ndarray:
        """Gauge pressures [Pa] -> free-contraction lengths [m]; (n,) or (N, n).
        Non-finite or out-of-range pressures raise ValueError."""
        p = real_array(p, "pressures")
        lo, hi = self.pressure_limits
        if p.shape == self._single:
            values = p.tolist()
            if _within(values, lo, hi):
                length_at = self.contraction.length_at
                return np.array([length_at(x) for x in values])
        p = self._check_last_axis(p, "pressures")
        if np.any(p < lo) or np.any(p > hi):
            bad = sorted({self._names[j] for j in np.argwhere((p < lo) | (p > hi))[:, -1]})
            raise ValueError(f"pressures outside [{lo:.6g}, {hi:.6g}] Pa for actuator(s) {', '.join(bad)}")
        return self.contraction.length(p)

    def twist_from_lengths(self, lengths) -> np.ndarray:
        """Free lengths [m] (n,) or (N, n) -> equilibrium twist (6,) or (N, 6)."""
        lengths = real_array(lengths, "lengths")
        if not (lengths.shape == self._single and all(map(math.isfinite, lengths.tolist()))):
            lengths = self._check_last_axis(lengths, "lengths")
        return lengths @ self._twist_map_t

    def section_twists_from_lengths(self, lengths) -> np.ndarray:
        """Free lengths [m] (n,) or (N, n) -> the one section's twist, (1, 6) or (N, 1, 6)."""
        return self.twist_from_lengths(lengths)[..., None, :]

    def equilibrium_twist(self, p) -> np.ndarray:
        """Gauge pressures [Pa] (n,) or (N, n) -> equilibrium twist (6,) or (N, 6)."""
        return self.free_lengths(p) @ self._twist_map_t  # lengths of valid pressures are finite

    def evaluate(self, p, num: int = 20) -> Equilibrium:
        """The whole model for gauge pressures p [Pa], (n,) or (N, n): free lengths [m], twist,
        shape, ``num`` backbone poses [m] at s = linspace(0, 1, num) (the last is the tip
        pose) and actuator centre-lines [m]. Raises ValueError like :meth:`free_lengths`.
        One call computes each quantity once; the fields equal those of the single methods."""
        pressures = np.array(real_array(p, "pressures"))
        lengths = self.free_lengths(pressures)
        twist = lengths @ self._twist_map_t
        poses = self.backbone_poses(twist, num)
        return Equilibrium(pressures, lengths, twist, backbone_shape(twist), poses, self._centerlines(poses))

    def actuator_twists(self, xi) -> np.ndarray:
        """Each actuator's own twist Ad_oi^-1 xi: (6,) -> (n, 6), (N, 6) -> (N, n, 6)."""
        return np.einsum("nij,...j->...ni", self._ad_inv, real_array(xi, "twist"))

    # --- poses -------------------------------------------------------------------------

    @staticmethod
    def arc_samples(num: int) -> np.ndarray:
        """linspace(0, 1, num), the default arc parameters of the poses (num >= 2)."""
        return arc_parameters(int(num)).copy()

    def backbone_poses(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Poses along the base curve, in the arm's base frame: (num, 4, 4), or (N, num, 4, 4)
        for (N, 6) twists; s defaults to linspace(0, 1, num)."""
        return backbone_poses(real_array(xi, "twist"), arc_parameters(int(num)) if s is None else s)

    def tip_pose(self, xi) -> np.ndarray:
        """Pose at s = 1: (4, 4), or (N, 4, 4)."""
        return backbone_poses(real_array(xi, "twist"), _TIP)[..., 0, :, :]

    def actuator_centerlines(self, xi, num: int = 20, s=None) -> np.ndarray:
        """Positions [m] of each actuator's centre-line g(s) g_oi: (n, num, 3), or (N, n, num, 3)."""
        return self._centerlines(self.backbone_poses(xi, num, s))

    def _centerlines(self, poses: np.ndarray) -> np.ndarray:
        """(..., num, 4, 4) backbone poses -> (..., n, num, 3) R(s) r_i + p(s) [m]."""
        pts = poses[..., :3, :] @ self._offsets  # (..., num, 3, n)
        lead = tuple(range(pts.ndim - 3))
        return pts.transpose(lead + (pts.ndim - 1, pts.ndim - 3, pts.ndim - 2))

    def shape(self, xi) -> BackboneShape:
        """Length-scaled curvature, bending-plane angle, torsion, helix radius and pitch."""
        return backbone_shape(real_array(xi, "twist"))

    def tip_pose_for_pressures(self, p) -> np.ndarray:
        """Tip pose [m] at gauge pressures p [Pa]: (n,) -> (4, 4), (N, n) -> (N, 4, 4)."""
        return self.tip_pose(self.equilibrium_twist(p))

    # --- Jacobians ----------------------------------------------------------------------

    def twist_jacobian(self, p) -> np.ndarray:
        """d xi / d p = A^+ D diag(dl/dp) [m/Pa, rad/Pa] at gauge pressures p [Pa]: (n,) ->
        (6, n), (N, n) -> (N, 6, n). ValueError like :meth:`free_lengths`."""
        p = np.asarray(p, dtype=float)
        self.free_lengths(p)  # the same checks: finite, in range, shape
        return self._twist_map * self.contraction.slope(p)[..., None, :]

    def tip_jacobian(self, p) -> np.ndarray:
        """Body-frame tip Jacobian [m/Pa, rad/Pa] at gauge pressures p [Pa]: (n,) -> (6, n),
        (N, n) -> (N, 6, n), so that T(p + dp) ~ T(p) exp((J dp)^). Analytic: the SE(3)
        right Jacobian of the twist times :meth:`twist_jacobian`
        (:func:`cctm_model.lie.chain.chain_jacobian` of one identity link)."""
        p = np.asarray(p, dtype=float)
        return chain_jacobian([_IDENTITY_LINK], [self.equilibrium_twist(p)], [self.twist_jacobian(p)])

    def backbone_jacobian(self, p, s) -> np.ndarray:
        """Body-frame Jacobian of the backbone pose g(s) = exp(s xi) [m/Pa, rad/Pa] at gauge
        pressures p [Pa], for any s in [0, 1]: g(s; p + dp) ~ g(s; p) exp((J dp)^), J =
        Jr(s xi) s d xi/d p. A scalar s gives (6, n) ((N, 6, n) for (N, n) pressures); an
        array of S values gives (S, 6, n) ((N, S, 6, n)). ValueError for s outside [0, 1]."""
        p = np.asarray(p, dtype=float)
        s_arr = np.asarray(s, dtype=float)
        if s_arr.ndim > 1 or not np.all(np.isfinite(s_arr)) or np.any(s_arr < 0.0) or np.any(s_arr > 1.0):
            raise ValueError(f"s must be a number or a 1-D array in [0, 1], got {s!r}")
        xi = self.equilibrium_twist(p)  # (..., 6)
        tj = self.twist_jacobian(p)  # (..., 6, n)
        if s_arr.ndim == 0:
            return float(s_arr) * (se3_right_jacobian(float(s_arr) * xi) @ tj)
        scaled = xi[..., None, :] * s_arr[:, None]  # (..., S, 6)
        return s_arr[:, None, None] * (se3_right_jacobian(scaled) @ tj[..., None, :, :])

    # --- tags --------------------------------------------------------------------------

    # Predicted tag poses exp(s xi) g_oi g_offset [m] in the arm base frame for a twist (6,).
    tag_poses = forward_to(tag_fit.tag_poses)

    # The twist fitted to one capture of tags (camera or base frame), and the camera -> base
    # transform over many: :mod:`cctm_model.estimation.tag_fit`.
    fit_tags = forward_to(tag_fit.fit_tags)
    estimate_base_transform = forward_to(extrinsic.estimate_base_transform)

    # --- inverse and loads ---------------------------------------------------------------

    # Pressures inside the limits for a desired twist, unloaded or loaded: inverse/twist.py.
    solve_pressures = forward_to(solve_pressures)
    solve_pressures_loaded = forward_to(solve_pressures_loaded)
    # Static equilibrium under gravity and a tip wrench: cctm_model.statics.loaded.
    solve_loaded = forward_to(solve_loaded)

    def with_stiffness(self, **changes) -> "ArmModel":
        """The same arm with some muscle stiffness entries replaced (axial, shear, torsion,
        bending, and axial_stiffness k_a [N/m]), e.g. a "truth" model that differs from the
        nominal one. Masses and tags are kept."""
        muscle = self.spec.muscle
        if "axial_stiffness" in changes:
            muscle = dataclasses.replace(muscle, axial_stiffness=float(changes.pop("axial_stiffness")))
        muscle = dataclasses.replace(muscle, stiffness=dataclasses.replace(muscle.stiffness, **changes))
        return ArmModel(dataclasses.replace(self.spec, muscle=muscle))

    def with_masses(self, mass: float | None = None, tip_mass: float | None = None) -> "ArmModel":
        """The same arm with another mass [kg] (uniform along s) and/or tip mass [kg]."""
        changes = {k: float(v) for k, v in (("mass", mass), ("tip_mass", tip_mass)) if v is not None}
        for k, v in changes.items():
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be finite and >= 0 kg, got {v!r}")
        return ArmModel(dataclasses.replace(self.spec, **changes))

    def centerlines_of(self, poses) -> np.ndarray:
        """Actuator centre-line positions [m] (n, num, 3) along backbone poses (num, 4, 4), e.g.
        a loaded shape's."""
        return self._centerlines(real_array(poses, "poses"))

    def with_muscle(self, muscle) -> "ArmModel":
        """The same arm geometry with another muscle characterization: a MuscleSpec, or the
        path of a muscle YAML (e.g. to compare characterizations on one recording)."""
        spec = muscle if isinstance(muscle, MuscleSpec) else load_muscle(muscle)
        return ArmModel(dataclasses.replace(self.spec, muscle=spec))

    # --- sections (one) -------------------------------------------------------------------

    @property
    def sections(self) -> tuple[Section, ...]:
        """The one section, named after the arm, with the identity link; its model is the
        arm itself."""
        try:
            return self._one_section
        except AttributeError:
            link = np.eye(4)
            link.setflags(write=False)
            self._one_section = (Section(self.name, self, link, 0, 0),)
            return self._one_section

    @property
    def n_sections(self) -> int:
        return 1

    @property
    def links(self) -> np.ndarray:
        """(S, 4, 4) the sections' links [m]: the identity for a single-section arm."""
        return np.eye(4)[None]

    @property
    def actuator_pressure_limits(self) -> np.ndarray:
        """(n, 2) gauge pressure limits [Pa] of each actuator."""
        return np.tile(np.array(self.pressure_limits, dtype=float), (self.n_actuators, 1))

    def section_twists(self, p) -> np.ndarray:
        """Gauge pressures [Pa] (n,) or (N, n) -> equilibrium twist of each section, (S, 6) or
        (N, S, 6); for a single-section arm (1, 6), its equilibrium_twist."""
        return self.equilibrium_twist(p)[..., None, :]

    def section_backbone_poses(self, p, num: int = 20, s=None) -> np.ndarray:
        """Gauge pressures [Pa] -> each section's backbone in the arm base frame at its own s
        (default linspace(0, 1, num)): (S, num, 4, 4), or (N, S, num, 4, 4)."""
        return self.backbone_poses(self.equilibrium_twist(p), num, s)[..., None, :, :, :]

    def backbone_poses_for_pressures(self, p, num: int = 20, s=None) -> np.ndarray:
        """Gauge pressures [Pa] -> poses along the whole arm at whole-arm s in [0, S]
        (default linspace(0, S, num)): (num, 4, 4), or (N, num, 4, 4)."""
        return self.backbone_poses(self.equilibrium_twist(p), num, s)

    def __repr__(self) -> str:
        return f"ArmModel({self.name!r}, actuators={self.actuator_names})"
