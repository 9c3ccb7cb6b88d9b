"""What a calibration can fit: the parameter names, their search bounds, applying fitted
values to an arm, and the identifiability rule of the loaded parameters (the rule itself is
explained in :mod:`cctm_model.calibration.calibrate`'s docstring)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ..arm.single_section import ArmModel
from ..config import MUSCLE_PARAMETERS, MuscleSpec, muscle_with_parameters
from ..errors import CalibrationError

if TYPE_CHECKING:
    from .result import TagStep

__all__ = [
    "PARAMETERS",
    "ARM_PARAMETERS",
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
#: axial stiffness k_a [N/m] (config.MUSCLE_PARAMETERS), and the arm's mass [kg].
PARAMETERS = MUSCLE_PARAMETERS + ARM_PARAMETERS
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
    return tuple(names)


def calibrated_muscle(muscle: MuscleSpec, values: Mapping[str, float], name: str | None = None) -> MuscleSpec:
    """config.muscle_with_parameters, its ValueError as a CalibrationError."""
    try:
        return muscle_with_parameters(muscle, values, name)
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


def apply_parameters(arm: ArmModel, values: Mapping[str, float]) -> ArmModel:
    """The same arm with its muscle changed by ``values`` (see :func:`calibrated_muscle`)
    and its mass by ``values['mass']``, e.g. a truth arm for synthetic data:
    ``apply_parameters(arm, {"bending": 1.4e-4, "length_scale": 1.03, "axial_stiffness": 300.0})``."""
    unknown = [k for k in values if k not in PARAMETERS]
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
    return out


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
