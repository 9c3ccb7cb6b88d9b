"""The simulated camera's "truth": the arm as it physically is, and tags sampled on it.

Pure Python (no rclpy), so the offline evaluation and the tests reuse it. By default the
truth is exactly the nominal ArmModel; it can differ the way a real arm does from its model:
- another bending or torsion stiffness, and a scatter of each muscle's free length;
- gravity on the arm's mass: the shape is then the loaded equilibrium
  (:mod:`cctm_model.statics.loaded`), no longer a constant-curvature-and-torsion helix;
- hysteresis of the muscles (static friction in the braid): a play operator on each
  muscle's free length, so the length at a pressure depends on the way it was reached;
- a rig built off its drawing: the base tag's mount moved, every tag glued a little off,
  the muscles clamped a little off their nominal angles (:func:`arm_with_rig_errors`,
  :func:`cctm_model.config.spec_with_geometry`).

The truth is stateful only through the hysteresis (``TruthModel.lengths``); the shape of
given lengths (``TruthModel.shape``) is a pure function of them.

Two ways to see the arm:
- ``capture_tags``: an arm with a tag layout (``tags:`` in its file), seen as a real rig's
  detector sees it: the layout's tags riding on the truth arm, in the camera frame, some of
  them missing, a few of them outliers; :class:`TagFaults` adds the faults that last: tags
  occluded for a while, bursts of outliers of one tag at one wrong place;
- ``sample_tags``: tags on the backbone at given arc positions, in the arm base frame (arms
  without a layout).

(Over 400 lines: the truth arm, as built and as loaded, and what a camera sees of it, its
faults included.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cctm_model import ArmModel
from cctm_model.config import spec_with_geometry
from cctm_model.kinematics.backbone import backbone_poses
from cctm_model.kinematics.hysteresis import PlayOperator  # re-exported: it moved into the core
from cctm_model.lie.se3 import se3_inverse, so3_exp

# interpolate_poses re-exported: the loaded solver's own step, part way
from cctm_model.statics.loaded import (
    MAX_LOAD_STEPS,
    interpolate_poses,
)

__all__ = [
    "TruthModel",
    "TruthShape",
    "PlayOperator",
    "TagCapture",
    "TagFaults",
    "arm_with_rig_errors",
    "capture_tags",
    "sample_tags",
    "interpolate_poses",
    "DEFAULT_TAG_ARC_POSITIONS",
]

DEFAULT_TAG_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)


def arm_with_rig_errors(
    arm: ArmModel,
    rng: np.random.Generator,
    *,
    base_mount_error=None,
    tag_mount_error: float = 0.0,
    tag_offset_error: float = 0.0,
    actuator_angle_error: float = 0.0,
) -> ArmModel:
    """``arm`` as a rig built off its drawing really is (``spec_with_geometry``), or ``arm``
    itself when every error is off.

    base_mount_error: None, or (6,) [rx ry rz rad, x y z m]: the base tag's mount moved by
        C = (R(r), t) in the base frame (all zeros: none).
    tag_mount_error [rad], tag_offset_error [m]: 1 sigma per axis of a random rotation and
        translation of every tag's mount but the base tag's, whose own error is
        base_mount_error (a twist [v, w] on its offset).
    actuator_angle_error [rad]: 1 sigma of a random error of each actuator's angle about the
        arm axis.
    The random errors come from ``rng``: n normal draws for the actuators, then (K, 6) for the
    tags in layout order, whatever the sigmas (the same rng state gives the same rig up to
    the sizes). The tag errors apply to an arm with a tag layout only (ignored without one:
    its tags sit on the backbone). ValueError for a multi-section arm with any error on (the
    corrections cover one section) or values that are not finite and >= 0.
    """
    base = None if base_mount_error is None else np.asarray(base_mount_error, dtype=float).reshape(-1)
    if base is not None and (base.shape != (6,) or not np.all(np.isfinite(base))):
        raise ValueError(
            f"base mount error must be 6 finite numbers (rx ry rz rad, x y z m), got {base.tolist()}"
        )
    for name, sigma in (
        ("tag mount error", tag_mount_error),
        ("tag offset error", tag_offset_error),
        ("actuator angle error", actuator_angle_error),
    ):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {sigma!r}")
    layout = arm.tags
    if layout is None:
        base, tag_mount_error, tag_offset_error = None, 0.0, 0.0
    if base is not None and not np.any(base):
        base = None
    if base is None and not (tag_mount_error or tag_offset_error or actuator_angle_error):
        return arm
    if arm.n_sections > 1:
        raise ValueError(
            f"arm {arm.name!r} has {arm.n_sections} sections: the rig geometry errors (base mount, tag "
            "mount and offset, actuator angle) cover single-section arms only"
        )
    angles = rng.normal(size=arm.n_actuators) * actuator_angle_error
    errors = None
    if layout is not None:
        sigma = np.array([tag_offset_error] * 3 + [tag_mount_error] * 3)
        e = rng.normal(size=(len(layout.ids), 6)) * sigma
        if tag_mount_error or tag_offset_error:
            # the base tag's own mount error is base_mount_error (drawn for it all the same)
            errors = {i: e[j] for j, i in enumerate(layout.ids) if i != layout.base}
    if base is not None and layout.base is None:
        raise ValueError(f"arm {arm.name!r} has no base tag: its base mount cannot be moved")
    spec = spec_with_geometry(
        arm.spec,
        actuator_angles=angles if actuator_angle_error else None,
        tag_mount_errors=errors,
        base_mount=base,
    )
    return ArmModel(spec)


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
    base_mount_error, tag_mount_error, tag_offset_error, actuator_angle_error: the rig's
        geometry errors (:func:`arm_with_rig_errors`; single-section arms), the random ones
        drawn from ``np.random.default_rng(geometry_seed)`` (None: a random rig).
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
        *,
        load_steps: int = MAX_LOAD_STEPS,
        base_mount_error=None,
        tag_mount_error: float = 0.0,
        tag_offset_error: float = 0.0,
        actuator_angle_error: float = 0.0,
        geometry_seed=None,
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
        stiff = self.arm
        self.arm = arm_with_rig_errors(
            self.arm,
            np.random.default_rng(geometry_seed),
            base_mount_error=base_mount_error,
            tag_mount_error=tag_mount_error,
            tag_offset_error=tag_offset_error,
            actuator_angle_error=actuator_angle_error,
        )
        self.rig_errors = self.arm is not stiff  # the rig's geometry is off its drawing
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
        self.load_steps = int(load_steps)
        if self.load_steps < 0:
            raise ValueError(f"load_steps must be >= 0, got {load_steps!r}")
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
            lengths=lengths,
            gravity=self.gravity,
            num=self.num,
            initial_wrench=initial_wrench,
            max_load_steps=self.load_steps,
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
            and not self.rig_errors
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


class TagFaults:
    """The detection faults of a rig that last, over time: tags occluded for a while (a hand,
    a cable, the arm itself in the way) and bursts of outliers (a detector locked onto a
    reflection: one tag reported at one wrong place for a while).

    ids: the layout's tag ids; rng: the faults' own random generator. Call :meth:`update`
    with each capture's time, then :meth:`apply` to the capture. Every setting 0: nothing
    happens and rng is not used.

    Occlusions: each tag is hidden for stretches of random (exponential) length of mean
    ``occlusion_duration`` [s], a fraction ``occlusion_probability`` of the time on average
    (a two-state Markov process; the first capture with occlusions on starts in its
    stationary state).
    Bursts: at each capture, with probability ``burst_probability``, one random tag not
    already in a burst is displaced by a random vector of length ``distance`` [m] (camera
    frame), the same in every capture for ``burst_duration`` [s]; its sightings are then
    outliers.
    """

    def __init__(self, ids, rng: np.random.Generator):
        self.ids = [int(i) for i in ids]
        self.rng = rng
        self.hidden_until: dict[int, float] = {}  # occluded tag id -> end [s]
        self.bursts: dict[int, tuple[float, np.ndarray]] = {}  # tag id -> (end [s], displacement (3,) [m])
        self.last_time: float | None = None
        self.occluding = False  # occlusions were on at the last update
        self.occlusions_started = 0
        self.bursts_started = 0

    def update(
        self,
        t: float,
        *,
        occlusion_probability: float = 0.0,
        occlusion_duration: float = 0.0,
        burst_probability: float = 0.0,
        burst_duration: float = 0.0,
        distance: float = 0.0,
    ) -> None:
        """Advance to time ``t`` [s] (a capture): end the faults that are over, start new ones."""
        for name, p in (
            ("occlusion_probability", occlusion_probability),
            ("burst_probability", burst_probability),
        ):
            if not (math.isfinite(p) and 0.0 <= p <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {p!r}")
        for name, x in (
            ("occlusion_duration", occlusion_duration),
            ("burst_duration", burst_duration),
            ("distance", distance),
        ):
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {x!r}")
        dt = 0.0 if self.last_time is None else max(t - self.last_time, 0.0)
        self.last_time = t
        self.hidden_until = {i: end for i, end in self.hidden_until.items() if end > t}
        self.bursts = {i: b for i, b in self.bursts.items() if b[0] > t}
        if occlusion_probability > 0 and occlusion_duration > 0:
            self._occlude(t, dt, not self.occluding, occlusion_probability, occlusion_duration)
            self.occluding = True
        else:
            self.hidden_until.clear()
            self.occluding = False
        if burst_probability > 0 and burst_duration > 0 and distance > 0:
            free = [i for i in self.ids if i not in self.bursts]
            if free and self.rng.random() < burst_probability:
                u = self.rng.normal(size=3)
                tag = free[int(self.rng.integers(len(free)))]
                self.bursts[tag] = (t + burst_duration, distance * u / np.linalg.norm(u))
                self.bursts_started += 1
        else:
            self.bursts.clear()

    def _occlude(self, t: float, dt: float, first: bool, q: float, duration: float) -> None:
        if first:  # the stationary state: hidden with probability q, for the rest of a stretch
            start = np.full(len(self.ids), q)
        else:  # visible stretches of mean duration (1 - q) / q
            start = np.full(len(self.ids), 1.0 if q >= 1.0 else -math.expm1(-dt * q / ((1.0 - q) * duration)))
        draws = self.rng.random(len(self.ids))
        for i, u, p in zip(self.ids, draws, start):
            if i not in self.hidden_until and u < p:
                self.hidden_until[i] = t + float(self.rng.exponential(duration))
                self.occlusions_started += 1

    @property
    def hidden(self) -> set[int]:
        """The ids occluded now."""
        return set(self.hidden_until)

    def apply(self, capture: TagCapture) -> TagCapture:
        """``capture`` without the occluded tags and with the bursting ones displaced (and
        marked outliers)."""
        if not self.hidden_until and not self.bursts:
            return capture
        keep = np.array([int(i) not in self.hidden_until for i in capture.ids], dtype=bool)
        poses, outliers = capture.poses.copy(), capture.outliers.copy()
        for k, i in enumerate(capture.ids.tolist()):
            if i in self.bursts:
                poses[k, :3, 3] += self.bursts[i][1]
                outliers[k] = True
        return TagCapture(capture.ids[keep], poses[keep], capture.true_poses[keep], outliers[keep])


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
