"""What a calibration can fit: the parameter names, their search bounds, applying fitted
values to an arm, and the identifiability rule of the loaded parameters (the rule itself is
explained in :mod:`cctm_model.calibration.calibrate`'s docstring).

The rig's geometry (:data:`GEOMETRY_PARAMETERS`, corrections of the arm file's mounts, see
:mod:`cctm_model.config.geometry`): ``base_mount_roll`` [rad] rotates the base tag's mount
about the arm axis; ``base_mount`` is the whole correction of that mount, six scalars
(:data:`BASE_MOUNT_COMPONENTS`: the rotation vector rx (= base_mount_roll) ry rz [rad], then
x y z [m]); ``tag_mounts`` [rad] rolls every other tag's mount about its muscle;
``actuator_phase`` [rad] turns every actuator, with the tags on it, about the arm axis. Their
nominal values are 0 (the arm file as written)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ..arm.single_section import ArmModel
from ..config import MUSCLE_PARAMETERS, MuscleSpec, muscle_with_parameters
from ..errors import CalibrationError
from .geometry import (
    BASE_MOUNT_COMPONENTS,
    GEOMETRY_PARAMETERS,
    GEOMETRY_SCALARS,
    arm_with_geometry,
    geometry_of,
    scalars_of,
)

if TYPE_CHECKING:
    from .result import TagStep

__all__ = [
    "PARAMETERS",
    "ARM_PARAMETERS",
    "GEOMETRY_PARAMETERS",
    "BASE_MOUNT_COMPONENTS",
    "GEOMETRY_SCALARS",
    "scalars_of",
    "geometry_of",
    "arm_with_geometry",
    "LOADED_PARAMETERS",
    "DEFAULT_FIT",
    "STIFFNESS_PARAMETERS",
    "BOUNDS",
    "parse_fit",
    "calibrated_muscle",
    "apply_parameters",
    "check_identifiable",
    "checked_gravity",
    "step_tip_masses",
]

#: The arm's parameters that can be fitted (they go to the arm file, not the muscle file).
ARM_PARAMETERS = ("mass",)
#: What can be fitted: the muscle's stiffness entries, the contraction length scale and the
#: axial stiffness k_a [N/m] (config.MUSCLE_PARAMETERS), the arm's mass [kg], and the rig's
#: geometry.
PARAMETERS = MUSCLE_PARAMETERS + ARM_PARAMETERS + GEOMETRY_PARAMETERS
#: The parameters that only the loaded model sees (they need gravity; module doc).
LOADED_PARAMETERS = ("axial_stiffness", "mass")
DEFAULT_FIT = ("bending", "length_scale")
#: The muscle stiffness entries among them.
STIFFNESS_PARAMETERS = ("bending", "shear", "torsion")
#: Search bounds of each parameter (values, SI): wide, but away from a singular A (and from
#: loads a solve cannot carry: k_a >= 10 N/m).
BOUNDS = {
    "bending": (1e-7, 1e-2), "shear": (1e-2, 1e3), "torsion": (0.0, 1e-2), "length_scale": (0.5, 2.0),
    "axial_stiffness": (10.0, 1e5), "mass": (0.0, 50.0),
    # geometry: a quarter turn about the arm axis, a third of a radian otherwise, 5 cm
    "base_mount_roll": (-1.6, 1.6), "base_mount_ry": (-0.35, 0.35), "base_mount_rz": (-0.35, 0.35),
    "base_mount_x": (-0.05, 0.05), "base_mount_y": (-0.05, 0.05), "base_mount_z": (-0.05, 0.05),
    "tag_mounts": (-1.6, 1.6), "actuator_phase": (-1.6, 1.6),
}  # fmt: skip


def parse_fit(text: str | Sequence[str]) -> tuple[str, ...]:
    """'bending,length_scale' (or a sequence of names) -> the names, checked."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise CalibrationError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))} to fit (choose from "
            f"{', '.join(PARAMETERS)})"
        )
    if not names:
        raise CalibrationError(f"no parameter to fit (choose from {', '.join(PARAMETERS)})")
    if len(set(names)) != len(names):
        raise CalibrationError(f"a parameter is named twice in {','.join(names)}")
    if "base_mount" in names and "base_mount_roll" in names:
        raise CalibrationError(
            "base_mount includes base_mount_roll (its rotation about the arm axis): name one"
        )
    return tuple(names)


def calibrated_muscle(muscle: MuscleSpec, values: Mapping[str, float], name: str | None = None) -> MuscleSpec:
    """config.muscle_with_parameters, its ValueError as a CalibrationError."""
    try:
        return muscle_with_parameters(muscle, values, name)
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


def apply_parameters(arm: ArmModel, values: Mapping[str, float]) -> ArmModel:
    """The same arm with its muscle changed by ``values`` (see :func:`calibrated_muscle`),
    its mass by ``values['mass']`` and its geometry by the geometry scalars (module doc),
    e.g. a truth arm for synthetic data:
    ``apply_parameters(arm, {"bending": 1.4e-4, "length_scale": 1.03, "base_mount_roll": 0.25})``."""
    unknown = [k for k in values if k not in MUSCLE_PARAMETERS + ARM_PARAMETERS + GEOMETRY_SCALARS]
    if unknown:
        raise CalibrationError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))} (choose from {', '.join(PARAMETERS)})"
        )
    out = arm.with_muscle(
        calibrated_muscle(arm.spec.muscle, {k: v for k, v in values.items() if k in MUSCLE_PARAMETERS})
    )
    if "mass" in values:
        try:
            out = out.with_masses(mass=values["mass"])
        except ValueError as exc:
            raise CalibrationError(str(exc)) from None
    return arm_with_geometry(out, values)


def checked_gravity(gravity) -> np.ndarray | None:
    """(3,) finite gravity [m/s^2], or None for none (or all zero: no load)."""
    if gravity is None:
        return None
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise CalibrationError(
            "gravity must be 3 finite values [m/s^2] in the arm base frame, got "
            f"{np.asarray(gravity).tolist()}"
        )
    return g if np.any(g) else None


def step_tip_masses(arm: ArmModel, steps: Sequence[TagStep]) -> list[float]:
    """The tip mass [kg] of each step: its own, or the arm file's; CalibrationError when
    one is negative or not finite."""
    out = []
    for k, st in enumerate(steps):
        m = arm.spec.tip_mass if st.tip_mass is None else float(st.tip_mass)
        if not (math.isfinite(m) and m >= 0):
            raise CalibrationError(
                f"step {st.label or k}: tip_mass must be finite and >= 0 kg, got {st.tip_mass!r}"
            )
        out.append(m)
    return out


def check_identifiable(arm: ArmModel, fit: Sequence[str], gravity, tip_masses: Sequence[float]) -> None:
    """The identifiability rule of the loaded parameters (module doc) for fitting ``fit`` of
    ``arm`` under ``gravity`` (or None) on steps with these tip masses [kg]; CalibrationError
    saying what to do when they cannot be determined."""
    g = checked_gravity(gravity)
    loaded = [n for n in fit if n in LOADED_PARAMETERS]
    if loaded and g is None:
        raise CalibrationError(
            f"{' and '.join(loaded)} change the arm's shape only under a load: give the gravity in the arm "
            "base frame "
            "(--gravity GX GY GZ [m/s^2], e.g. 9.81 0 0 for an arm hanging down along its base x axis)"
        )
    if (
        "axial_stiffness" in fit
        and "mass" not in fit
        and arm.spec.mass == 0
        and not any(m > 0 for m in tip_masses)
    ):
        raise CalibrationError(
            f"axial_stiffness needs a load to stretch the muscles: arm {arm.name!r} has mass 0 kg and the "
            "steps no tip mass; "
            "set the arm's weighed mass (mass: in the arm file) or record steps with a known tip mass"
        )
    if "axial_stiffness" in fit and "mass" in fit and len(set(tip_masses)) < 2:
        which = f"the same known tip mass ({tip_masses[0]:g} kg)" if tip_masses else "no steps"
        raise CalibrationError(
            "axial_stiffness and mass cannot both be fitted from these steps: the loaded shape depends on "
            "them only through "
            f"mass*g/k_a and tip_mass*g/k_a, and the fitted steps all carry {which}. Fit one of them with "
            "the other measured "
            "(weigh the arm and fit axial_stiffness, or measure k_a, e.g. by hanging known masses from one "
            "muscle, and fit mass), "
            "or record steps with two or more different known tip masses (--tip-mass per bag)"
        )
