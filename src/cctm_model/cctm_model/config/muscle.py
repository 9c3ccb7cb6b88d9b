"""The muscle characterization: its stiffness and contraction model, read from a muscle
file, and the parameters a calibration can change."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from ..kinematics.muscle import ContractionModel, NotMonotonicError
from ._fields import check_keys, mapping, number, read_yaml, vector
from .files import resolve_config

__all__ = [
    "DEFAULT_AXIAL_STIFFNESS",
    "Stiffness",
    "MuscleSpec",
    "MUSCLE_PARAMETERS",
    "muscle_parameters",
    "muscle_with_parameters",
    "muscle_from_dict",
    "load_muscle",
]

#: k_a [N/m] of a muscle file without ``axial_stiffness``: the shipped muscle's NOMINAL value.
DEFAULT_AXIAL_STIFFNESS = 400.0


@dataclass(frozen=True)
class Stiffness:
    """Muscle stiffness normalised by K_eps: K = diag(axial, shear, shear, torsion, bending, bending).

    axial, shear: per K_eps (dimensionless ratio); torsion, bending: [m^2] (K_kappa / K_eps).
    """

    axial: float = 1.0
    shear: float = 10.0
    torsion: float = 0.0
    bending: float = 1.0e-4

    @property
    def matrix(self) -> np.ndarray:
        return np.diag([self.axial, self.shear, self.shear, self.torsion, self.bending, self.bending])


@dataclass(frozen=True)
class MuscleSpec:
    """One muscle characterization: contraction model l(p), stiffness K (normalised by the
    axial stiffness) and axial_stiffness k_a [N/m], the tension of one muscle per metre it is
    stretched beyond its free length (the physical scale of K, used by the loaded model)."""

    name: str
    contraction: ContractionModel
    stiffness: Stiffness
    source: str = ""  # where the file came from (path or "<inline>")
    axial_stiffness: float = DEFAULT_AXIAL_STIFFNESS


#: The muscle's parameters that calibration can change: its stiffness entries bending [m^2],
#: shear and torsion (normalised by the axial stiffness), length_scale k of l(p) -> k l(p),
#: and axial_stiffness k_a [N/m], the physical scale of the stiffness (the loaded model's).
MUSCLE_PARAMETERS = ("bending", "shear", "torsion", "length_scale", "axial_stiffness")
_STIFFNESS_PARAMETERS = ("bending", "shear", "torsion")


def muscle_parameters(muscle: MuscleSpec) -> dict[str, float]:
    """The MUSCLE_PARAMETERS of ``muscle`` as it is (length_scale 1)."""
    st = muscle.stiffness
    return {
        "bending": st.bending,
        "shear": st.shear,
        "torsion": st.torsion,
        "length_scale": 1.0,
        "axial_stiffness": muscle.axial_stiffness,
    }


def muscle_with_parameters(
    muscle: MuscleSpec, values: Mapping[str, float], name: str | None = None
) -> MuscleSpec:
    """``muscle`` with the stiffness entries and axial_stiffness of ``values`` replaced and
    its free lengths times ``values['length_scale']`` (the polynomial's coefficients scaled,
    so it stays the muscle schema). ValueError for an unknown name or a value that is not
    finite and > 0 (>= 0 for torsion)."""
    unknown = [k for k in values if k not in MUSCLE_PARAMETERS]
    if unknown:
        raise ValueError(
            f"unknown muscle parameter(s) {', '.join(map(repr, unknown))} (choose from "
            f"{', '.join(MUSCLE_PARAMETERS)})"
        )
    for k, v in values.items():
        if not (math.isfinite(v) and (v >= 0 if k == "torsion" else v > 0)):
            raise ValueError(f"{k} must be finite and {'>= 0' if k == 'torsion' else '> 0'}, got {v!r}")
    stiffness = dataclasses.replace(
        muscle.stiffness, **{k: float(v) for k, v in values.items() if k in _STIFFNESS_PARAMETERS}
    )
    c = muscle.contraction
    k = float(values.get("length_scale", 1.0))
    contraction = (
        c
        if k == 1.0
        else ContractionModel(
            tuple(k * a for a in c.coefficients), c.pressure_range, c.pressure_scale, c.source
        )
    )
    k_a = float(values.get("axial_stiffness", muscle.axial_stiffness))
    return dataclasses.replace(
        muscle, name=name or muscle.name, contraction=contraction, stiffness=stiffness, axial_stiffness=k_a
    )


def muscle_from_dict(d: Any, source: str = "<inline>") -> MuscleSpec:
    d = mapping(d, source, "muscle")
    check_keys(
        d,
        {"name", "stiffness", "axial_stiffness", "contraction", "source", "description"},
        {"stiffness", "contraction"},
        source,
        "",
    )
    st = mapping(d["stiffness"], source, "stiffness")
    check_keys(
        st,
        {"axial", "shear", "torsion", "bending"},
        {"axial", "shear", "torsion", "bending"},
        source,
        "stiffness",
    )
    stiffness = Stiffness(
        axial=number(st["axial"], source, "stiffness.axial", positive=True),
        shear=number(st["shear"], source, "stiffness.shear", minimum=0.0),
        torsion=number(st["torsion"], source, "stiffness.torsion", minimum=0.0),
        bending=number(st["bending"], source, "stiffness.bending", minimum=0.0),
    )
    c = mapping(d["contraction"], source, "contraction")
    check_keys(
        c,
        {"model", "coefficients", "pressure_range", "pressure_scale", "source"},
        {"coefficients", "pressure_range"},
        source,
        "contraction",
    )
    if c.get("model", "polynomial") != "polynomial":
        raise ConfigError(
            source, "contraction.model", f"unknown model {c.get('model')!r} (supported: polynomial)"
        )
    coeffs = c["coefficients"]
    if not isinstance(coeffs, (list, tuple)) or not coeffs:
        raise ConfigError(
            source, "contraction.coefficients", f"must be a non-empty list of numbers, got {coeffs!r}"
        )
    coeffs = [number(v, source, f"contraction.coefficients[{i}]") for i, v in enumerate(coeffs)]
    p_range = vector(c["pressure_range"], 2, source, "contraction.pressure_range")
    if p_range[1] <= p_range[0]:
        raise ConfigError(
            source, "contraction.pressure_range", f"must be [p_min, p_max] with p_max > p_min, got {p_range}"
        )
    scale = number(c.get("pressure_scale", 1.0), source, "contraction.pressure_scale", positive=True)
    try:
        contraction = ContractionModel(tuple(coeffs), tuple(p_range), scale, str(c.get("source", "")))
    except NotMonotonicError as e:
        raise ConfigError(source, "contraction.coefficients", str(e)) from None
    lo, _ = contraction.length_range
    if lo <= 0:
        raise ConfigError(
            source,
            "contraction.coefficients",
            f"free length must stay > 0 m on the pressure range (minimum {lo:.6g} m)",
        )
    k_a = number(d.get("axial_stiffness", DEFAULT_AXIAL_STIFFNESS), source, "axial_stiffness", positive=True)
    return MuscleSpec(str(d.get("name", "muscle")), contraction, stiffness, source, k_a)


def load_muscle(path: str | Path) -> MuscleSpec:
    """A muscle file: a path, package://<pkg>/<path> or a bare name (see :func:`resolve_config`)."""
    path = resolve_config(path, "muscle")
    return muscle_from_dict(read_yaml(path), str(path))
