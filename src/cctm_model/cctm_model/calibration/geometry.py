"""The rig's geometry as calibration parameters: the ``--fit`` words, the scalars they stand
for, and the arm they make (:func:`cctm_model.config.spec_with_geometry` underneath)."""

from __future__ import annotations

from typing import Mapping, Sequence

from ..arm.single_section import ArmModel
from ..config import spec_with_geometry
from ..errors import CalibrationError

__all__ = [
    "GEOMETRY_PARAMETERS",
    "BASE_MOUNT_COMPONENTS",
    "GEOMETRY_SCALARS",
    "scalars_of",
    "geometry_of",
    "arm_with_geometry",
]

#: The rig's geometry (module doc): names for ``--fit``.
GEOMETRY_PARAMETERS = ("base_mount", "base_mount_roll", "tag_mounts", "actuator_phase")
#: The six scalars of ``base_mount``: rotation vector [rad], translation [m].
BASE_MOUNT_COMPONENTS = (
    "base_mount_roll", "base_mount_ry", "base_mount_rz", "base_mount_x", "base_mount_y", "base_mount_z",
)  # fmt: skip
#: Every scalar of the geometry, as keys of a calibration's values (nominal 0).
GEOMETRY_SCALARS = BASE_MOUNT_COMPONENTS + ("tag_mounts", "actuator_phase")


def scalars_of(names: Sequence[str]) -> tuple[str, ...]:
    """The scalar values fitted for the parameter names: base_mount's six components, the
    others themselves."""
    out: list[str] = []
    for n in names:
        out += list(BASE_MOUNT_COMPONENTS) if n == "base_mount" else [n]
    return tuple(out)


def geometry_of(values: Mapping[str, float]) -> dict:
    """spec_with_geometry's keyword arguments for the geometry scalars in ``values``."""
    g = {k: float(values.get(k, 0.0)) for k in GEOMETRY_SCALARS}
    mount = [g[k] for k in BASE_MOUNT_COMPONENTS]
    return {
        "actuator_phase": g["actuator_phase"],
        "tag_mount_roll": g["tag_mounts"],
        "base_mount": mount if any(mount) else None,
    }


def arm_with_geometry(arm: ArmModel, values: Mapping[str, float]) -> ArmModel:
    """``arm`` with the geometry scalars in ``values`` applied (``arm`` itself when all are 0)."""
    kwargs = geometry_of(values)
    if not (kwargs["actuator_phase"] or kwargs["tag_mount_roll"] or kwargs["base_mount"] is not None):
        return arm
    try:
        return ArmModel(spec_with_geometry(arm.spec, **kwargs))
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None
