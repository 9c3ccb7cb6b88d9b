"""Corrections of an arm's rig geometry: where the base tag, the other tags and the
actuators really sit, as a calibration fits them and as a simulated rig gets them wrong.

A real rig is not built as its arm file says: the base tag's mount is rotated about the arm
axis and off by millimetres, every tag is glued a few degrees off, the muscles are clamped a
few degrees from their nominal angles. :func:`spec_with_geometry` returns the arm
description with such corrections applied; the arm's x axis (the unbent backbone) is the axis
they turn about:

- ``actuator_phase`` [rad]: every actuator's g_oi rotated about the base x axis,
  Rx(phase) g_oi; the tags glued to a muscle ride with it (the base tag too, when it sits on
  a muscle);
- ``actuator_angles`` (n,) [rad]: the same per actuator (a simulated rig's clamping errors);
- ``tag_mount_roll`` [rad]: every non-base tag's mount rolled about its muscle (the actuator
  frame's x axis; the backbone's for a tag on the backbone): offset -> Rx(roll) offset;
- ``tag_mount_errors``: {tag id: (6,) [m, rad] twist e}: that tag's mount moved,
  offset -> exp(e) offset (a simulated rig's gluing errors);
- ``base_mount`` (6,) [rotation vector rx ry rz [rad], translation x y z [m]]: the base tag's
  pose in the base frame moved by C = (R(r), t), g_base -> C g_base, after the rest. rx (the
  roll about the arm axis) is ``base_mount_roll``.

When the camera frame is aligned by the base tag (T = g_base inv(measured)), the true base
frame is C applied to the nominal one: p_true = C p_nominal (:func:`base_mount_correction`).
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from ..lie.se3 import se3_exp, so3_exp
from .arm import ArmSpec

__all__ = ["base_mount_correction", "rotation_about_axis", "spec_with_geometry"]


def rotation_about_axis(angle: float) -> np.ndarray:
    """(4, 4) rotation by ``angle`` [rad] about the arm's axis, the base x axis."""
    g = np.eye(4)
    g[:3, :3] = so3_exp(np.array([float(angle), 0.0, 0.0]))
    return g


def base_mount_correction(base_mount) -> np.ndarray:
    """(4, 4) C = (R(r), t) of a base mount correction (6,) [rx ry rz rad, x y z m]."""
    v = np.asarray(base_mount, dtype=float).reshape(-1)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ValueError(f"base_mount must be 6 finite numbers (rx ry rz [rad], x y z [m]), got {v.tolist()}")
    C = np.eye(4)
    C[:3, :3] = so3_exp(v[:3])
    C[:3, 3] = v[3:]
    return C


def spec_with_geometry(
    spec: ArmSpec,
    *,
    actuator_phase: float = 0.0,
    actuator_angles: Sequence[float] | None = None,
    tag_mount_roll: float = 0.0,
    tag_mount_errors: Mapping[int, Sequence[float]] | None = None,
    base_mount=None,
) -> ArmSpec:
    """``spec`` with its geometry corrected (module doc); single-section arms only
    (ValueError for a chain, for corrections of tags it has not, or for non-finite values)."""
    if spec.chain:
        raise ValueError(f"arm {spec.name!r} has {len(spec.chain)} sections: geometry corrections cover one")
    n = len(spec.actuators)
    angles = np.zeros(n) if actuator_angles is None else np.asarray(actuator_angles, dtype=float).reshape(-1)
    if angles.shape != (n,) or not np.all(np.isfinite(angles)) or not np.isfinite(actuator_phase):
        raise ValueError(f"actuator_angles must be {n} finite numbers [rad], got {angles.tolist()}")
    actuators = tuple(
        dataclasses.replace(a, transform=_frozen(rotation_about_axis(actuator_phase + d) @ a.transform))
        for a, d in zip(spec.actuators, angles)
    )
    out = dataclasses.replace(spec, actuators=actuators)
    layout = spec.tags
    extra = {} if tag_mount_errors is None else dict(tag_mount_errors)
    if layout is None:
        if extra or tag_mount_roll or base_mount is not None:
            raise ValueError(f"arm {spec.name!r} has no tag layout: its tag mounts cannot be corrected")
        return out
    unknown = sorted(set(extra) - set(layout.ids))
    if unknown:
        raise ValueError(f"tag_mount_errors for unknown tag id(s) {unknown} (layout ids: {layout.ids})")
    if base_mount is not None and layout.base is None:
        raise ValueError(f"arm {spec.name!r} has no base tag: its base mount cannot be corrected")
    roll = rotation_about_axis(tag_mount_roll)
    C = None if base_mount is None else base_mount_correction(base_mount)
    markers = []
    for m in layout.markers:
        offset = np.array(m.offset, dtype=float)
        if m.id in extra:
            offset = se3_exp(np.asarray(extra[m.id], dtype=float)) @ offset
        if m.id != layout.base:
            offset = roll @ offset
        elif C is not None:
            g_oi = np.eye(4) if m.actuator is None else actuators[m.actuator].transform
            offset = np.linalg.solve(g_oi, C @ g_oi @ offset)
        markers.append(dataclasses.replace(m, offset=_frozen(offset)))
    return dataclasses.replace(out, tags=dataclasses.replace(layout, markers=tuple(markers)))


def _frozen(g: np.ndarray) -> np.ndarray:
    g = np.array(g, dtype=float)
    g.setflags(write=False)
    return g
