"""The simulated camera's "truth": the arm as it physically is, and tags sampled on it.

Pure Python (no rclpy), so the offline evaluation and the tests reuse it. By default the
truth is exactly the nominal ArmModel; it can differ the way a real arm does from its model:
- another bending or torsion stiffness, and a scatter of each muscle's free length;
- gravity on the arm's mass: the shape is then the loaded equilibrium
  (:mod:`cctm_model.statics.loaded`), no longer a constant-curvature-and-torsion helix;
- hysteresis of the muscles (static friction in the braid): a play operator on each
  muscle's free length, so the length at a pressure depends on the way it was reached.

The truth is stateful only through the hysteresis (``TruthModel.lengths``); the shape of
given lengths (``TruthModel.shape``) is a pure function of them.

Two ways to see the arm:
- ``capture_tags``: an arm with a tag layout (``tags:`` in its file), seen as a real rig's
  detector sees it: the layout's tags riding on the truth arm, in the camera frame, some of
  them missing, a few of them outliers;
- ``sample_tags``: tags on the backbone at given arc positions, in the arm base frame (arms
  without a layout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cctm_model import ArmModel
from cctm_model.kinematics.backbone import backbone_poses
from cctm_model.lie.se3 import se3_inverse, so3_exp
from cctm_model.statics.loaded import interpolate_poses  # re-exported: the loaded solver's own step, part way

__all__ = [
    "TruthModel",
    "TruthShape",
    "PlayOperator",
    "TagCapture",
    "capture_tags",
    "sample_tags",
    "interpolate_poses",
    "DEFAULT_TAG_ARC_POSITIONS",
]

DEFAULT_TAG_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)


class PlayOperator:
    """Backlash (play) operator of width ``width`` [m] on each of n signals, with memory.

    The output y stays where it is while the input x moves within x - width/2 <= y <=
    x + width/2, and is dragged along at the edge of that band otherwise:
    y <- clip(y, x - width/2, x + width/2). Applied to a muscle's free length it is static
    friction in the braid: a contracting muscle (pressure rising) stops width/2 longer than
    its frictionless length l(p), an extending one (pressure falling) width/2 shorter, so one
    pressure reached rising and falling gives lengths width apart; a reversal smaller than
    width moves nothing. The first input is taken as is (no history yet). width 0: y = x.
    """

    def __init__(self, width: float, n: int):
        width = float(width)
        if not (math.isfinite(width) and width >= 0):
            raise ValueError(f"hysteresis width must be finite and >= 0 m, got {width!r}")
        self.width = width
        self.n = int(n)
        self.state: np.ndarray | None = None

    def __call__(self, x) -> np.ndarray:
        """The output (n,) for the next input (n,), updating the memory."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ValueError(f"play operator input must have shape ({self.n},), got {x.shape}")
        half = 0.5 * self.width
        self.state = x.copy() if self.state is None else np.clip(self.state, x - half, x + half)
        return self.state.copy()


@dataclass(frozen=True)
class TruthShape:
    """The truth arm's backbone at one set of free lengths.

    lengths: (n,) free lengths [m] it was computed for.
    twist: (6,) the constant twist of an unloaded arm (poses exp(s twist)), or None; for a
        multi-section arm (``arm``) the (S, 6) section twists.
    nodes: (num, 4, 4) poses [m] of a loaded arm at s = linspace(0, 1, num), or None.
    base_wrench: (6,) [N, N m] the loaded solution's W(0) (a warm start for the next solve).
    converged: False when the loaded solver did not converge: the shape is then not known
        and ``poses`` refuses. message: the solver's reason (or "unloaded").
    """

    lengths: np.ndarray
    twist: np.ndarray | None = None
    nodes: np.ndarray | None = None
    base_wrench: np.ndarray | None = None
    converged: bool = True
    message: str = "unloaded"
    arm: ArmModel | None = None  # the multi-section arm the section twists are of; None: one section

    @classmethod
    def unloaded(cls, twist) -> "TruthShape":
        """The shape exp(s twist) of a constant twist (6,) (lengths unknown: empty)."""
        return cls(np.zeros(0), twist=np.asarray(twist, dtype=float))

    def poses(self, s) -> np.ndarray:
        """Backbone poses g(s) [m] in the base frame at normalised arc positions s (k,):
        (k, 4, 4) (a multi-section arm: whole-arm s in [0, S]). ValueError for a shape whose
        solve did not converge."""
        if not self.converged:
            raise ValueError(f"the loaded truth shape is unknown: {self.message}")
        s = np.asarray(s, dtype=float).reshape(-1)
        if self.arm is not None:
            return self.arm.backbone_poses(self.twist, s=s)
        if self.twist is not None:
            return backbone_poses(self.twist, s)
        return interpolate_poses(self.nodes, s)


class TruthModel:
    """The physical arm behind the simulated camera.

    nominal_arm: the model the rest of the system uses.
    bending: Kbar_kappa [m^2] of the truth arm; None = the nominal muscle's.
    torsion: torsion stiffness [m^2] of the truth arm (paper: 0); None = the nominal's.
    length_scatter: (n,) relative error of each muscle's free length, l_true = l(p) (1 + s_i);
        None = no scatter.
    gravity: (3,) [m/s^2] in the arm base frame, acting on the arm file's ``mass`` and
        ``tip_mass``; the shape is then the loaded equilibrium (num nodes).
    hysteresis: width h [m] of the play operator on each muscle's free length (see
        PlayOperator): lengths reached with rising and falling pressure differ by h.
    num: nodes of the loaded solve (>= 2); tags between nodes are interpolated in SE(3).
    With every setting at its default the truth is the nominal model exactly.
    """

    def __init__(
        self,
        nominal_arm: ArmModel,
        bending: float | None = None,
        torsion: float | None = 0.0,
        length_scatter=None,
        gravity=(0.0, 0.0, 0.0),
        hysteresis: float = 0.0,
        num: int = 50,
    ):
        self.nominal_arm = nominal_arm
        stiffnesses = [
            s.muscle.stiffness for s in nominal_arm.sections
        ]  # every section's (one for most arms)
        changes = {}
        for name, value in (("bending", bending), ("torsion", torsion)):
            if value is None:
                continue
            value = float(value)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"truth {name} stiffness must be a finite value >= 0 m^2, got {value!r}")
            if any(value != getattr(st, name) for st in stiffnesses):
                changes[name] = value
        # No change: the nominal arm itself, so the default truth equals the model exactly.
        self.arm = nominal_arm.with_stiffness(**changes) if changes else nominal_arm
        n = nominal_arm.n_actuators
        if length_scatter is None or len(length_scatter) == 0:
            scatter = np.zeros(n)
        else:
            scatter = np.asarray(length_scatter, dtype=float)
            if scatter.shape != (n,):
                raise ValueError(f"length_scatter must have one value per actuator ({n}), got {scatter.size}")
            if not np.all(np.isfinite(scatter)) or np.any(scatter <= -1.0):
                raise ValueError(f"length_scatter must be finite and > -1 (relative), got {scatter.tolist()}")
        self.length_scatter = scatter
        self.length_scatter.setflags(write=False)
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be 3 finite values [m/s^2], got {np.asarray(gravity).tolist()}")
        self.gravity = g
        self.gravity.setflags(write=False)
        self.num = int(num)
        if self.num < 2:
            raise ValueError(f"num must be >= 2, got {num!r}")
        self.play = PlayOperator(hysteresis, n)
        spec = self.arm.spec
        self.chain = self.arm.n_sections > 1
        if self.chain and np.any(g):
            raise ValueError(
                f"arm {self.arm.name!r} has {self.arm.n_sections} sections: no truth gravity "
                "(the loaded model covers single-section arms only)"
            )
        # Gravity on a massless arm changes nothing: the unloaded shape, exactly.
        self.is_loaded = bool(np.any(g) and (spec.mass > 0 or spec.tip_mass > 0))

    @property
    def hysteresis(self) -> float:
        """Play width h [m]."""
        return self.play.width

    def clip_pressures(self, gauge_pressures) -> np.ndarray:
        """Clip gauge pressures [Pa] into the muscle's range: the physical arm stays in it
        whatever the pressure sensors' noise says."""
        lo, hi = self.arm.pressure_limits
        return np.clip(np.asarray(gauge_pressures, dtype=float), lo, hi)

    def free_lengths(self, gauge_pressures) -> np.ndarray:
        """True free lengths [m] without hysteresis, l(p) (1 + s_i): (n,) or (N, n);
        pressures outside the range raise ValueError."""
        return self.arm.free_lengths(gauge_pressures) * (1.0 + self.length_scatter)

    def lengths(self, gauge_pressures) -> np.ndarray:
        """The free lengths (n,) [m] the muscles reach at the next gauge pressures (n,) [Pa]:
        free_lengths through the play operator. Stateful: call it once per new sample of
        the pressures, in time order."""
        return self.play(self.free_lengths(gauge_pressures))

    def twist(self, gauge_pressures) -> np.ndarray:
        """True unloaded equilibrium twist (6,) or (N, 6) at gauge pressures [Pa] (n,) or
        (N, n), without hysteresis or gravity (no memory: batches allowed); for a
        multi-section arm the section twists (S, 6) or (N, S, 6)."""
        if self.chain:
            return self.arm.section_twists_from_lengths(self.free_lengths(gauge_pressures))
        return self.arm.twist_from_lengths(self.free_lengths(gauge_pressures))

    def shape(self, lengths, initial_wrench=None) -> TruthShape:
        """The truth arm's shape at free lengths (n,) [m]: the unloaded helix of the twist
        A^+ D l, or with gravity the loaded equilibrium, warm-started from ``initial_wrench``
        (6,) [N, N m] (a previous shape's base_wrench). A solve that does not converge gives
        converged=False with the solver's reason."""
        lengths = np.asarray(lengths, dtype=float)
        if self.chain:  # the section twists, each section's own A^+ D l
            return TruthShape(
                lengths.copy(), twist=self.arm.section_twists_from_lengths(lengths), arm=self.arm
            )
        twist = self.arm.twist_from_lengths(lengths)
        if not self.is_loaded:
            return TruthShape(lengths.copy(), twist=twist)
        sol = self.arm.solve_loaded(
            lengths=lengths, gravity=self.gravity, num=self.num, initial_wrench=initial_wrench
        )
        return TruthShape(
            lengths.copy(),
            nodes=sol.poses,
            base_wrench=sol.wrenches[0].copy(),
            converged=sol.converged,
            message=sol.message,
        )

    @property
    def is_nominal(self) -> bool:
        return (
            self.arm is self.nominal_arm
            and not np.any(self.length_scatter)
            and not self.is_loaded
            and self.play.width == 0.0
        )


def _as_shape(shape) -> TruthShape:
    return shape if isinstance(shape, TruthShape) else TruthShape.unloaded(shape)


def sample_tags(
    shape,
    arc_positions,
    rng: np.random.Generator,
    position_noise: float = 0.0,
    orientation_noise: float = 0.0,
):
    """Tag poses on the backbone of ``shape`` (a TruthShape, or a constant twist (6,)) at
    normalised arc positions s (k,), as a camera locates them. Returns (measured (k, 4, 4),
    true (k, 4, 4)).

    position_noise: 1-sigma error per axis [m], in the base frame.
    orientation_noise: 1-sigma angle [rad] of a rotation about a uniformly random axis,
        applied in the tag's own frame.
    With zero noise, measured is exactly the true poses and rng is not used.
    """
    s = np.asarray(arc_positions, dtype=float).reshape(-1)
    if not np.all(np.isfinite(s)) or np.any((s < 0) | (s > 1)):
        raise ValueError(f"arc positions must be in [0, 1], got {s.tolist()}")
    _check_noise(position_noise, orientation_noise)
    true = _as_shape(shape).poses(s)
    return _add_noise(true, rng, position_noise, orientation_noise), true


@dataclass(frozen=True)
class TagCapture:
    """One capture of an arm's tag layout, as a detector reports it.

    ids: (k,) int ids of the tags seen, in layout order (k = 0 .. K).
    poses: (k, 4, 4) their measured poses [m] in the camera frame.
    true_poses: (k, 4, 4) where they really are, camera frame [m].
    outliers: (k,) bool, which of the seen tags are outliers.
    """

    ids: np.ndarray
    poses: np.ndarray
    true_poses: np.ndarray
    outliers: np.ndarray


def capture_tags(
    arm: ArmModel,
    shape,
    camera_pose: np.ndarray,
    rng: np.random.Generator,
    *,
    position_noise: float = 0.0,
    orientation_noise: float = 0.0,
    dropout_probability: float = 0.0,
    outlier_probability: float = 0.0,
    outlier_distance: float = 0.0,
) -> TagCapture:
    """The tags of ``arm``'s layout on ``shape``, as a camera at ``camera_pose`` detects them.

    arm: the arm the tags ride on (the truth arm; its layout is the nominal one).
    shape: the backbone, a TruthShape or a constant twist (6,); a tag at arc position s on
        actuator i sits at g(s) g_oi g_offset.
    camera_pose: (4, 4) T_base_camera, the camera in the arm base frame; a tag's reported pose
        is inv(T_base_camera) @ its pose in the base frame.
    position_noise: 1-sigma error per axis [m], in the camera frame.
    orientation_noise: 1-sigma angle [rad] about a uniformly random axis, in the tag frame.
    dropout_probability: chance that a tag, the base tag included, is missing from the capture.
    outlier_probability: chance that a tag is an outlier: its position (after the noise) is
        displaced by ``outlier_distance`` [m] in a uniformly random direction.
    With every setting 0 the poses are exact and rng is not used. ValueError for an arm
    without a layout or a setting out of range.
    """
    _check_noise(position_noise, orientation_noise)
    _check_faults(dropout_probability, outlier_probability, outlier_distance)
    T = _rigid_transform(camera_pose)
    if arm.tags is None:
        raise ValueError(f"arm {arm.name!r} has no tag layout (no 'tags:' section in its arm file)")
    ids = np.array(arm.tags.ids, dtype=np.int64)
    true = se3_inverse(T) @ _layout_poses(arm, _as_shape(shape))
    k = ids.size
    # Each draw only when its setting is on, so that zero settings use no randomness.
    seen = rng.random(k) >= dropout_probability if dropout_probability > 0 else np.ones(k, dtype=bool)
    outliers = rng.random(k) < outlier_probability if outlier_probability > 0 else np.zeros(k, dtype=bool)
    measured = _add_noise(true, rng, position_noise, orientation_noise)
    if outlier_distance > 0 and np.any(outliers):
        direction = rng.normal(size=(int(outliers.sum()), 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        measured[outliers, :3, 3] += outlier_distance * direction
    return TagCapture(ids[seen], measured[seen], true[seen], outliers[seen])


def _check_faults(dropout_probability: float, outlier_probability: float, outlier_distance: float) -> None:
    for name, p in (
        ("dropout_probability", dropout_probability),
        ("outlier_probability", outlier_probability),
    ):
        if not (math.isfinite(p) and 0.0 <= p <= 1.0):
            raise ValueError(f"{name} must be in [0, 1], got {p!r}")
    if not (math.isfinite(outlier_distance) and outlier_distance >= 0):
        raise ValueError(f"outlier_distance must be finite and >= 0 m, got {outlier_distance!r}")


def _rigid_transform(camera_pose) -> np.ndarray:
    """camera_pose as a (4, 4) array; ValueError unless it is a rigid transform."""
    T = np.asarray(camera_pose, dtype=float)
    if (
        T.shape != (4, 4)
        or not np.all(np.isfinite(T))
        or not np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
        or np.linalg.det(T[:3, :3]) <= 0
    ):
        raise ValueError("camera_pose must be a (4, 4) rigid transform (T_base_camera)")
    return T


def _layout_poses(arm: ArmModel, shape: TruthShape) -> np.ndarray:
    """The true poses (K, 4, 4) [m] of the layout's tags on ``shape``, in the arm base frame."""
    if shape.arm is not None:
        # A multi-section arm: each tag rides on its actuator's section (a tag at s = 1 on the
        # lower section is at that section's tip, before the link).
        if not shape.converged:
            raise ValueError(f"the truth shape is unknown: {shape.message}")
        return shape.arm.tag_poses(shape.twist)
    s = np.array([m.s for m in arm.tags.markers])
    return shape.poses(s) @ arm.tag_mounts


def _check_noise(position_noise: float, orientation_noise: float) -> None:
    for name, sigma in (("position_noise", position_noise), ("orientation_noise", orientation_noise)):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {sigma!r}")


def _add_noise(
    true: np.ndarray, rng: np.random.Generator, position_noise: float, orientation_noise: float
) -> np.ndarray:
    """A copy of poses (k, 4, 4) with position noise per axis [m] in their own reference frame
    and a rotation error [rad] about a random axis in each tag's frame."""
    measured = true.copy()
    k = true.shape[0]
    if orientation_noise > 0:
        axis = rng.normal(size=(k, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        angle = rng.normal(0.0, orientation_noise, size=(k, 1))
        measured[:, :3, :3] = true[:, :3, :3] @ so3_exp(axis * angle)
    if position_noise > 0:
        measured[:, :3, 3] += rng.normal(0.0, position_noise, size=(k, 3))
    return measured
