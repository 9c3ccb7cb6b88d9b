"""The files a calibration writes: the calibrated muscle YAML and the calibrated copy of the
arm file, each with a comment header saying how it was obtained."""

from __future__ import annotations

import datetime
import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import yaml

from ..errors import CalibrationError
from ..lie.so3 import matrix_to_rpy
from .parameters import ARM_PARAMETERS, GEOMETRY_SCALARS, scalars_of

if TYPE_CHECKING:
    from .result import Calibration

__all__ = ["muscle_yaml", "arm_yaml"]


def muscle_yaml(
    cal: Calibration, bags: Sequence[str | Path] = (), command: str = "", date: datetime.date | None = None
) -> str:
    """The calibrated muscle as YAML in the muscle schema, with a comment header saying how
    it was obtained: bags, parameters, held-out errors before/after, date, command."""
    date = date or datetime.date.today()
    m, c, st = cal.muscle, cal.muscle.contraction, cal.muscle.stiffness
    held, train = cal.errors(held_out=True), cal.errors(held_out=False)

    def errs(e: dict) -> str:
        return (
            f"tip error/L {100 * e['nominal_tip_error']:.2f} % -> {100 * e['calibrated_tip_error']:.2f} %, "
            f"tag RMS {1e3 * e['nominal_tag_rms']:.1f} mm -> {1e3 * e['calibrated_tag_rms']:.1f} mm"
        )

    header = [
        f"Calibrated muscle characterization, by cctm-calibrate on {date.isoformat()}.",
        f"Arm {cal.arm.name} ({cal.arm.spec.source or 'inline'}), starting muscle {cal.arm.spec.muscle.name} "
        f"({cal.arm.spec.muscle.source or 'inline'}).",
        "Bags: "
        + (", ".join(str(b) for b in bags) or "(given as data)")
        + f"; {len(cal.steps)} steady steps.",
        _model_line(cal),
        "Fitted (least squares on the tag position residuals, soft_l1), nominal -> calibrated +- 1 sigma:",
        *[
            f"  {n}: {cal.nominal[n]!r} -> {cal.values[n]!r} +- {cal.standard_errors[n]:.3g}"
            + (
                " [kg], the arm's: not in this file, set mass: in the arm file (cctm-calibrate --arm-output)"
                if n in ARM_PARAMETERS
                else " (the rig's geometry: not in this file, in the arm file of --arm-output)"
                if n in GEOMETRY_SCALARS
                else ""
            )
            for n in scalars_of(cal.fit)
        ],
        "length_scale k scales the free-contraction curve, l(p) -> k l(p): the coefficients below are k "
        "times the nominal ones.",
        f"Held out (seed {cal.seed}, share {cal.holdout}): {held['steps']} steps: "
        + (errs(held) if held["steps"] else "none"),
        f"Fitted steps: {train['steps']}: {errs(train)}",
        *[f"Note: {n}" for n in cal.notes],
    ]
    if command:
        header.append(f"Command: {command}")
    doc = {
        "name": m.name,
        "stiffness": {"axial": st.axial, "shear": st.shear, "torsion": st.torsion, "bending": st.bending},
        "axial_stiffness": m.axial_stiffness,
        "contraction": {
            "model": "polynomial",
            "pressure_scale": c.pressure_scale,
            "coefficients": list(c.coefficients),
            "pressure_range": list(c.pressure_range),
            "source": (c.source + "; " if c.source else "")
            + (
                f"lengths scaled by {cal.values['length_scale']!r} (cctm-calibrate)"
                if "length_scale" in cal.fit
                else ""
            ),
        },
    }
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)
    return "".join(f"# {line}\n" for line in header) + body


def _held_line(cal: Calibration) -> str:
    nominal, calibrated, floor, on = cal.judgement()
    return (
        f"Judged on {on}: tag RMS {1e3 * nominal:.1f} mm nominal -> {1e3 * calibrated:.1f} mm calibrated "
        f"(floor, each step's own best twist: {1e3 * floor:.1f} mm)."
    )


def _pose(g) -> dict:
    """{xyz, rpy} of a (4, 4) transform, as the arm file writes mounts."""
    return {"xyz": [float(x) for x in g[:3, 3]], "rpy": [float(x) for x in matrix_to_rpy(g[:3, :3])]}


def _write_geometry(d: dict, cal: Calibration) -> None:
    """The calibrated arm's actuator transforms and tag mounts into the arm file's dict ``d``
    (actuators in the xyz/rpy form, every marker with its own offset)."""
    spec = cal.calibrated_arm.spec
    d["actuators"] = [{"name": a.name, **_pose(a.transform)} for a in spec.actuators]
    tags = dict(d.get("tags") or {})
    tags.pop("offset", None)  # every marker has its own now
    by_id = {m.id: m for m in spec.tags.markers}
    tags["markers"] = [
        {k: v for k, v in m.items() if k != "offset"} | {"offset": _pose(by_id[m["id"]].offset)}
        for m in tags.get("markers", [])
    ]
    d["tags"] = tags


def _model_line(cal: Calibration) -> str:
    if not cal.loaded:
        return "Model: unloaded (no gravity given; axial_stiffness below is not fitted, the loaded model's)."
    tips = ", ".join(f"{m:g}" for m in sorted(set(cal.tip_masses))) or "-"
    g = ", ".join(f"{x:g}" for x in cal.gravity)
    return (
        f"Model: loaded equilibrium (cctm_model.statics.loaded) under gravity [{g}] m/s^2 in the arm base "
        "frame, "
        f"arm mass {cal.values['mass']:g} kg, tip mass(es) {tips} kg."
    )


def arm_yaml(
    cal: Calibration,
    muscle_path: str | Path,
    arm_path: str | Path,
    command: str = "",
    date: datetime.date | None = None,
) -> str:
    """A copy of the calibration's arm file for ``arm_path``, with the calibrated ``mass``
    and ``muscle:`` pointing at ``muscle_path`` (relative to ``arm_path``'s folder): the arm
    half of a calibration (the muscle file holds the muscle's half). CalibrationError when
    the arm did not come from a file."""
    source = Path(cal.arm.spec.source) if cal.arm.spec.source else None
    if source is None or not source.is_file():
        raise CalibrationError(
            f"arm {cal.arm.name!r} did not come from a file ({cal.arm.spec.source or 'inline'}): cannot "
            "write a calibrated copy of it"
        )
    d = yaml.safe_load(source.read_text())
    d["muscle"] = os.path.relpath(Path(muscle_path).resolve(), Path(arm_path).resolve().parent)
    d["mass"] = float(cal.values["mass"])
    geometry = [n for n in scalars_of(cal.fit) if n in GEOMETRY_SCALARS]
    if geometry:
        _write_geometry(d, cal)
    date = date or datetime.date.today()
    header = [
        f"Calibrated copy of {source}, by cctm-calibrate on {date.isoformat()}: muscle -> {d['muscle']}"
        + (
            f", mass {cal.nominal['mass']!r} -> {cal.values['mass']!r} kg +- "
            f"{cal.standard_errors['mass']:.3g}"
            if "mass" in cal.fit
            else " (mass not fitted)"
        )
        + ".",
        _model_line(cal),
        *(
            [
                "Geometry fitted (the actuators' and tags' mounts below are the calibrated ones): "
                + ", ".join(f"{n} {cal.values[n]:.5g} +- {cal.standard_errors[n]:.2g}" for n in geometry)
            ]
            if geometry
            else []
        ),
        _held_line(cal),
        "The comments of the original file are not kept.",
    ]
    if command:
        header.append(f"Command: {command}")
    body = yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=200)
    return "".join(f"# {line}\n" for line in header) + body
