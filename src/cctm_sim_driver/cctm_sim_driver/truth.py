"""The simulated camera's "truth": the arm as it physically is, and tags sampled on it.

Pure Python (no rclpy), so the offline evaluation and the tests reuse it. By default the
truth is exactly the nominal ArmModel; it can differ the way a real arm does from its model:
another bending or torsion stiffness, and a scatter of each muscle's free length.
"""

from __future__ import annotations

import math

import numpy as np

from cctm_model import ArmModel
from cctm_model.geometry import backbone_poses
from cctm_model.lie import so3_exp

__all__ = ["TruthModel", "sample_tags", "DEFAULT_TAG_ARC_POSITIONS"]

DEFAULT_TAG_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)


class TruthModel:
    """The physical arm behind the simulated camera.

    nominal_arm: the model the rest of the system uses.
    bending: Kbar_kappa [m^2] of the truth arm; None = the nominal muscle's.
    torsion: torsion stiffness [m^2] of the truth arm (paper: 0); None = the nominal's.
    length_scatter: (n,) relative error of each muscle's free length, l_true = l(p) (1 + s_i);
        None = no scatter.
    """

    def __init__(self, nominal_arm: ArmModel, bending: float | None = None, torsion: float | None = 0.0, length_scatter=None):
        self.nominal_arm = nominal_arm
        stiffness = nominal_arm.spec.muscle.stiffness
        changes = {}
        for name, value, current in (("bending", bending, stiffness.bending), ("torsion", torsion, stiffness.torsion)):
            if value is None:
                continue
            value = float(value)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"truth {name} stiffness must be a finite value >= 0 m^2, got {value!r}")
            if value != current:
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

    def clip_pressures(self, gauge_pressures) -> np.ndarray:
        """Clip gauge pressures [Pa] into the muscle's range: the physical arm stays in it
        whatever the pressure sensors' noise says."""
        lo, hi = self.arm.pressure_limits
        return np.clip(np.asarray(gauge_pressures, dtype=float), lo, hi)

    def free_lengths(self, gauge_pressures) -> np.ndarray:
        """True free lengths [m], (n,) or (N, n); pressures outside the range raise ValueError."""
        return self.arm.free_lengths(gauge_pressures) * (1.0 + self.length_scatter)

    def twist(self, gauge_pressures) -> np.ndarray:
        """True equilibrium twist (6,) or (N, 6) at gauge pressures [Pa] (n,) or (N, n)."""
        return self.arm.twist_from_lengths(self.free_lengths(gauge_pressures))

    @property
    def is_nominal(self) -> bool:
        return self.arm is self.nominal_arm and not np.any(self.length_scatter)


def sample_tags(twist, arc_positions, rng: np.random.Generator, position_noise: float = 0.0, orientation_noise: float = 0.0):
    """Tag poses on the backbone of ``twist`` at normalised arc positions s (k,), as a camera
    locates them. Returns (measured (k, 4, 4), true (k, 4, 4)).

    position_noise: 1-sigma error per axis [m], in the base frame.
    orientation_noise: 1-sigma angle [rad] of a rotation about a uniformly random axis,
        applied in the tag's own frame.
    With zero noise, measured is exactly the true poses and rng is not used.
    """
    s = np.asarray(arc_positions, dtype=float).reshape(-1)
    if not np.all(np.isfinite(s)) or np.any((s < 0) | (s > 1)):
        raise ValueError(f"arc positions must be in [0, 1], got {s.tolist()}")
    for name, sigma in (("position_noise", position_noise), ("orientation_noise", orientation_noise)):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {sigma!r}")
    true = backbone_poses(np.asarray(twist, dtype=float), s)
    measured = true.copy()
    k = s.size
    if orientation_noise > 0:
        axis = rng.normal(size=(k, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        angle = rng.normal(0.0, orientation_noise, size=(k, 1))
        measured[:, :3, :3] = true[:, :3, :3] @ so3_exp(axis * angle)
    if position_noise > 0:
        measured[:, :3, 3] += rng.normal(0.0, position_noise, size=(k, 3))
    return measured, true
