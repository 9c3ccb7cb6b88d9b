"""Arm and muscle descriptions: YAML files -> validated, immutable dataclasses.

An arm file lists its actuators (each one's constant transform g_oi from the base curve)
and references one shared muscle characterization, so that every arm design uses the same
contraction model and stiffness ("one characterization for all designs").
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..errors import ConfigError
from ..kinematics.muscle import ContractionModel, NotMonotonicError
from ..lie.se3 import axis_angle_to_matrix, rpy_to_matrix

__all__ = [
    "ConfigError",
    "Stiffness",
    "MuscleSpec",
    "MUSCLE_PARAMETERS",
    "muscle_parameters",
    "muscle_with_parameters",
    "ActuatorSpec",
    "TagSpec",
    "TagLayout",
    "SectionSpec",
    "ArmSpec",
    "load_arm",
    "arm_from_dict",
    "load_muscle",
    "resolve_config",
    "installed_configs",
    "package_share",
    "NAME_TOKEN",
]

INT32_MAX = 2**31 - 1

#: An actuator name: one ROS name token (ASCII letter first, then ASCII letters, digits and
#: underscores), so that every topic built from it (``regulators/<name>/pressure``) is valid.
NAME_TOKEN = re.compile(r"[A-Za-z][A-Za-z0-9_]*")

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
            f"unknown muscle parameter(s) {', '.join(map(repr, unknown))} (choose from {', '.join(MUSCLE_PARAMETERS)})"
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


@dataclass(frozen=True)
class ActuatorSpec:
    """One actuator: its name and g_oi (4x4), the base-curve -> actuator-frame transform."""

    name: str
    transform: np.ndarray

    @property
    def position(self) -> np.ndarray:
        return self.transform[:3, 3]


@dataclass(frozen=True)
class TagSpec:
    """One fiducial tag glued to the arm.

    id: the detector's tag id (0..INT32_MAX). actuator, actuator_name: index into
    ArmSpec.actuators and its name, or None for a tag on the backbone itself. s: normalised
    arc position in [0, 1]. offset: (4, 4) mount, actuator frame (or backbone frame) -> tag
    frame [m]. Its pose in the arm base frame is exp(s xi) g_oi offset.
    """

    id: int
    actuator: int | None
    actuator_name: str | None
    s: float
    offset: np.ndarray


@dataclass(frozen=True)
class TagLayout:
    """The tags of an arm, in file order; ``base``: id of the tag (at s = 0) that aligns a
    camera frame to the arm base frame, or None."""

    markers: tuple[TagSpec, ...]
    base: int | None = None

    @property
    def ids(self) -> list[int]:
        return [m.id for m in self.markers]

    def index(self, tag_id: int) -> int:
        """Position of tag ``tag_id`` in ``markers``; KeyError naming it when unknown."""
        for k, m in enumerate(self.markers):
            if m.id == tag_id:
                return k
        raise KeyError(f"tag id {tag_id} is not in the layout (ids: {self.ids})")

    def marker(self, tag_id: int) -> TagSpec:
        return self.markers[self.index(tag_id)]

    def __contains__(self, tag_id) -> bool:
        return any(m.id == tag_id for m in self.markers)

    @property
    def base_marker(self) -> TagSpec | None:
        return None if self.base is None else self.marker(self.base)


@dataclass(frozen=True)
class SectionSpec:
    """One section of a multi-section arm: its name, muscle, actuators (g_oi relative to the
    section's own base curve) and link (4, 4), the fixed transform [m] from the previous
    section's tip frame (the arm base for the first section) to this section's base frame."""

    name: str
    muscle: MuscleSpec
    actuators: tuple[ActuatorSpec, ...]
    link: np.ndarray


@dataclass(frozen=True)
class ArmSpec:
    """An arm: its muscle, actuators, tags, and masses for the loaded model: mass [kg] of the
    whole arm, uniform along s, and tip_mass [kg] at s = 1 (both 0 when the file has none:
    the massless arm of the paper).

    chain: the sections of a multi-section arm (``sections:`` in the file, 2 or more), in
    order from the base; empty for the single-section form. For a multi-section arm
    ``actuators`` lists every section's actuators, section by section, and ``muscle`` is the
    first section's (each section's own is in ``chain``); tag ``s`` is then the whole-arm arc
    parameter in [0, S] (see :meth:`sections`)."""

    name: str
    muscle: MuscleSpec
    actuators: tuple[ActuatorSpec, ...]
    source: str = ""
    tags: TagLayout | None = None  # None when the file has no ``tags:`` section
    mass: float = 0.0
    tip_mass: float = 0.0
    chain: tuple[SectionSpec, ...] = ()

    @property
    def sections(self) -> tuple[SectionSpec, ...]:
        """The sections from the base: ``chain``, or for the single-section form the arm
        itself as one section named after the arm, with the identity link."""
        return self.chain or (SectionSpec(self.name, self.muscle, self.actuators, _IDENTITY),)


# --- parsing helpers -------------------------------------------------------------------


def _number(
    value: Any, source: str, field: str, *, minimum: float | None = None, positive: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, field, f"must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(source, field, f"must be finite, got {value!r}")
    if positive and x <= 0:
        raise ConfigError(source, field, f"must be > 0, got {value!r}")
    if minimum is not None and x < minimum:
        raise ConfigError(source, field, f"must be >= {minimum}, got {value!r}")
    return x


def _vector(value: Any, n: int, source: str, field: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(source, field, f"must be a list of {n} numbers, got {value!r}")
    return [_number(v, source, f"{field}[{i}]") for i, v in enumerate(value)]


def _mapping(value: Any, source: str, field: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ConfigError(source, field, f"must be a mapping, got {type(value).__name__}")
    return value


def _check_keys(d: Mapping, allowed: set[str], required: set[str], source: str, field: str):
    unknown = [k for k in d if not (isinstance(k, str) and k in allowed)]  # YAML keys may be any scalar
    if unknown:
        key = min(
            unknown, key=lambda k: (not isinstance(k, str), str(k))
        )  # the first string key, else the first other
        what = (
            "unknown key"
            if isinstance(key, str)
            else f"unknown key {key!r} ({type(key).__name__}: keys are names)"
        )
        raise ConfigError(
            source, f"{field}.{key}" if field else str(key), f"{what} (allowed: {', '.join(sorted(allowed))})"
        )
    for key in sorted(required):
        if key not in d:
            raise ConfigError(source, f"{field}.{key}" if field else key, "required key is missing")


def _read_yaml(path: Path) -> Any:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(str(path), "<file>", f"cannot be read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise ConfigError(
            str(path),
            "<file>",
            f"is not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}, line {line})",
        ) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(str(path), "<file>", f"is not valid YAML: {e}") from None
    return data


# --- muscle ----------------------------------------------------------------------------


def muscle_from_dict(d: Any, source: str = "<inline>") -> MuscleSpec:
    d = _mapping(d, source, "muscle")
    _check_keys(
        d,
        {"name", "stiffness", "axial_stiffness", "contraction", "source", "description"},
        {"stiffness", "contraction"},
        source,
        "",
    )
    st = _mapping(d["stiffness"], source, "stiffness")
    _check_keys(
        st,
        {"axial", "shear", "torsion", "bending"},
        {"axial", "shear", "torsion", "bending"},
        source,
        "stiffness",
    )
    stiffness = Stiffness(
        axial=_number(st["axial"], source, "stiffness.axial", positive=True),
        shear=_number(st["shear"], source, "stiffness.shear", minimum=0.0),
        torsion=_number(st["torsion"], source, "stiffness.torsion", minimum=0.0),
        bending=_number(st["bending"], source, "stiffness.bending", minimum=0.0),
    )
    c = _mapping(d["contraction"], source, "contraction")
    _check_keys(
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
    coeffs = [_number(v, source, f"contraction.coefficients[{i}]") for i, v in enumerate(coeffs)]
    p_range = _vector(c["pressure_range"], 2, source, "contraction.pressure_range")
    if p_range[1] <= p_range[0]:
        raise ConfigError(
            source, "contraction.pressure_range", f"must be [p_min, p_max] with p_max > p_min, got {p_range}"
        )
    scale = _number(c.get("pressure_scale", 1.0), source, "contraction.pressure_scale", positive=True)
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
    k_a = _number(d.get("axial_stiffness", DEFAULT_AXIAL_STIFFNESS), source, "axial_stiffness", positive=True)
    return MuscleSpec(str(d.get("name", "muscle")), contraction, stiffness, source, k_a)


def load_muscle(path: str | Path) -> MuscleSpec:
    """A muscle file: a path, package://<pkg>/<path> or a bare name (see :func:`resolve_config`)."""
    path = resolve_config(path, "muscle")
    return muscle_from_dict(_read_yaml(path), str(path))


# --- finding config files --------------------------------------------------------------

#: Where the installed share directory of cctm_model keeps each kind of config, by bare name.
CONFIG_DIRS = {"arm": "config/arms", "muscle": "config"}
PACKAGE_PREFIX = "package://"
_OWN_PACKAGE = "cctm_model"


def package_share(package: str) -> Path:
    """share/<package> of an installed ROS package, from the ament index on AMENT_PREFIX_PATH
    (ament_index_python, pure Python: no ROS graph). LookupError saying why when not found."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        raise LookupError("ament_index_python is not installed (it finds installed ROS packages)") from None
    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError:
        pass
    except OSError:  # AMENT_PREFIX_PATH unset
        pass
    where = os.environ.get("AMENT_PREFIX_PATH")
    hint = (
        f"AMENT_PREFIX_PATH={where}"
        if where
        else "AMENT_PREFIX_PATH is not set; source env.sh or install/setup.bash"
    )
    raise LookupError(f"ROS package {package!r} is not installed ({hint})")


def installed_configs(kind: str = "arm") -> list[str]:
    """The bare names of the configs of ``kind`` ("arm" or "muscle") installed with cctm_model
    (share/cctm_model/config/arms/*.yaml, share/cctm_model/config/*.yaml); [] when it is not
    installed."""
    try:
        folder = package_share(_OWN_PACKAGE) / CONFIG_DIRS[kind]
    except LookupError:
        return []
    return sorted(p.stem for p in folder.glob("*.yaml"))


def resolve_config(ref: str | Path, kind: str = "arm", base_dir: str | Path | None = None) -> Path:
    """The file a config reference names. ``ref`` is one of:

    - ``package://<pkg>/<path>``: <path> inside the installed share directory of ROS package
      <pkg>, e.g. package://cctm_model/config/arms/helical_50mm.yaml;
    - a bare name (one name token, no ``/`` and no suffix), e.g. ``helical_50mm``: the config
      of that name installed with cctm_model (share/cctm_model/config/arms/<name>.yaml for an
      arm, share/cctm_model/config/<name>.yaml for a muscle), unless a file of exactly that
      name exists (relative to ``base_dir``);
    - anything else (or a Path): a file path, relative to ``base_dir`` (default: the working
      directory). It is returned as is; reading it reports a missing file.

    ConfigError (source: ``ref``, field ``<file>``) for a package or a named config that is
    not installed.
    """
    if kind not in CONFIG_DIRS:
        raise ValueError(f"kind must be one of {', '.join(CONFIG_DIRS)}, got {kind!r}")
    base = Path(base_dir) if base_dir is not None else None
    if isinstance(ref, Path):
        return ref if base is None or ref.is_absolute() else base / ref
    if not isinstance(ref, str):
        raise ConfigError(
            repr(ref),
            "<file>",
            f"must be a path, package://<package>/<path> or a name, got {type(ref).__name__}",
        )
    if ref.startswith(PACKAGE_PREFIX):
        package, _, inside = ref[len(PACKAGE_PREFIX) :].partition("/")
        if not package or not inside.strip("/"):
            raise ConfigError(ref, "<file>", "must be package://<package>/<path inside its share directory>")
        try:
            path = package_share(package) / inside
        except LookupError as e:
            raise ConfigError(ref, "<file>", str(e)) from None
        if not path.is_file():
            raise ConfigError(ref, "<file>", f"{path} does not exist")
        return path
    path = Path(ref) if base is None or Path(ref).is_absolute() else base / ref
    if NAME_TOKEN.fullmatch(ref) and not path.is_file():
        try:
            folder = package_share(_OWN_PACKAGE) / CONFIG_DIRS[kind]
        except LookupError as e:
            raise ConfigError(
                ref, "<file>", f"no file of this name, and no installed {kind} config: {e}"
            ) from None
        named = folder / f"{ref}.yaml"
        if not named.is_file():
            names = installed_configs(kind)
            raise ConfigError(
                ref,
                "<file>",
                f"no file of this name and no installed {kind} config {ref!r} in {folder} "
                f"(installed: {', '.join(names) or 'none'})",
            )
        return named
    return path


# --- actuators and arm -----------------------------------------------------------------


def actuator_transform(a: Mapping, source: str, field: str) -> np.ndarray:
    """g_oi from either the polar form (radius, angle, helix_angle) or the URDF form (xyz, rpy)."""
    polar = {"radius", "angle", "helix_angle"} & set(a)
    general = {"xyz", "rpy"} & set(a)
    if polar and general:
        raise ConfigError(source, field, "give either radius/angle[/helix_angle] or xyz[/rpy], not both")
    g = np.eye(4)
    if polar:
        _check_keys(a, {"name", "radius", "angle", "helix_angle"}, {"name", "radius", "angle"}, source, field)
        r = _number(a["radius"], source, f"{field}.radius", minimum=0.0)
        th = _number(a["angle"], source, f"{field}.angle")
        if abs(th) > 4 * math.pi:
            raise ConfigError(
                source, f"{field}.angle", f"must be in radians (|angle| <= 4 pi), got {th!r}: degrees?"
            )
        radial = np.array([0.0, math.cos(th), math.sin(th)])
        g[:3, 3] = r * radial
        helix = _number(a.get("helix_angle", 0.0), source, f"{field}.helix_angle")
        if abs(helix) >= math.pi / 2:
            raise ConfigError(
                source, f"{field}.helix_angle", f"must be in radians with |helix_angle| < pi/2, got {helix!r}"
            )
        if helix:
            g[:3, :3] = axis_angle_to_matrix(radial, helix)
    elif general:
        _check_keys(a, {"name", "xyz", "rpy"}, {"name", "xyz"}, source, field)
        g[:3, 3] = _vector(a["xyz"], 3, source, f"{field}.xyz")
        rpy = _vector(a.get("rpy", [0.0, 0.0, 0.0]), 3, source, f"{field}.rpy")
        g[:3, :3] = rpy_to_matrix([_angle(v, source, f"{field}.rpy[{i}]") for i, v in enumerate(rpy)])
    else:
        raise ConfigError(source, field, "needs a position: radius and angle, or xyz")
    return g


_IDENTITY = np.eye(4)
_IDENTITY.setflags(write=False)


def _angle(value: Any, source: str, field: str) -> float:
    x = _number(value, source, field)
    if abs(x) > 4 * math.pi:
        raise ConfigError(source, field, f"must be in radians (|angle| <= 4 pi), got {x!r}: degrees?")
    return x


def _offset(value: Any, source: str, field: str) -> np.ndarray:
    """A mount {xyz: [m], rpy: [rad, URDF convention]} -> (4, 4); rpy defaults to zeros."""
    o = _mapping(value, source, field)
    _check_keys(o, {"xyz", "rpy"}, {"xyz"}, source, field)
    g = np.eye(4)
    g[:3, 3] = _vector(o["xyz"], 3, source, f"{field}.xyz")
    rpy = o.get("rpy", [0.0, 0.0, 0.0])
    if not isinstance(rpy, (list, tuple)) or len(rpy) != 3:
        raise ConfigError(source, f"{field}.rpy", f"must be a list of 3 numbers, got {rpy!r}")
    g[:3, :3] = rpy_to_matrix([_angle(v, source, f"{field}.rpy[{i}]") for i, v in enumerate(rpy)])
    g.setflags(write=False)
    return g


def tags_from_dict(
    d: Any,
    actuator_names: list[str],
    source: str,
    actuator_sections: list[int] | None = None,
    n_sections: int = 1,
) -> TagLayout:
    """Validate the ``tags:`` section of an arm file against its actuator names. For a
    multi-section arm (n_sections S > 1, actuator_sections: the section index of each
    actuator) ``s`` is the whole-arm arc parameter in [0, S], section k (from 0) spanning
    [k, k + 1], and a tag on an actuator must lie within that actuator's section."""
    d = _mapping(d, source, "tags")
    _check_keys(d, {"offset", "base", "markers"}, {"markers"}, source, "tags")
    default = _offset(d["offset"], source, "tags.offset") if "offset" in d else None
    markers = d["markers"]
    if not isinstance(markers, list) or not markers:
        raise ConfigError(source, "tags.markers", "must be a non-empty list")
    specs, seen = [], set()
    for k, m in enumerate(markers):
        field = f"tags.markers[{k}]"
        m = _mapping(m, source, field)
        _check_keys(m, {"id", "actuator", "s", "offset"}, {"id", "s"}, source, field)
        tag_id = m["id"]
        if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id <= INT32_MAX:
            raise ConfigError(
                source,
                f"{field}.id",
                f"must be an integer in [0, {INT32_MAX}] (int32 tag id), got {tag_id!r}",
            )
        if tag_id in seen:
            raise ConfigError(source, f"{field}.id", f"duplicate tag id {tag_id}")
        seen.add(tag_id)
        s = _number(m["s"], source, f"{field}.s")
        if not 0.0 <= s <= n_sections:
            what = (
                "a normalised arc position in [0, 1]"
                if n_sections == 1
                else f"a whole-arm arc position in [0, {n_sections}] ({n_sections} sections)"
            )
            raise ConfigError(source, f"{field}.s", f"must be {what}, got {s!r}")
        name = m.get("actuator")
        index = None
        if name is not None:
            if name not in actuator_names:
                raise ConfigError(
                    source,
                    f"{field}.actuator",
                    f"unknown actuator {name!r} (actuators: {', '.join(actuator_names)})",
                )
            index = actuator_names.index(name)
            if n_sections > 1:
                k = actuator_sections[index]
                if not k <= s <= k + 1:
                    raise ConfigError(
                        source,
                        f"{field}.s",
                        f"actuator {name!r} is in section {k} (from 0), whose whole-arm arc positions are [{k}, {k + 1}]; got {s!r}",
                    )
        if "offset" in m:
            offset = _offset(m["offset"], source, f"{field}.offset")
        else:
            offset = default if default is not None else _IDENTITY
        specs.append(TagSpec(tag_id, index, name, s, offset))
    base = d.get("base")
    if base is not None:
        if base not in seen:
            raise ConfigError(
                source, "tags.base", f"tag id {base!r} is not among the markers (ids: {sorted(seen)})"
            )
        s_base = next(t.s for t in specs if t.id == base)
        if s_base != 0.0:
            # Its base-frame pose must not depend on the twist, or it cannot align the camera.
            raise ConfigError(
                source, "tags.base", f"the base tag {base} must be at s = 0, got s = {s_base!r}"
            )
    return TagLayout(tuple(specs), base)


def _load_muscle_field(m: Any, source: str, field: str, base_dir) -> MuscleSpec:
    if isinstance(m, str):
        try:  # a path relative to the arm file, package://<pkg>/<path> or an installed muscle's name
            path = resolve_config(m, "muscle", base_dir or ".")
        except ConfigError as e:
            raise ConfigError(source, field, e.problem) from None
        if not path.is_file():
            raise ConfigError(source, field, f"file {str(path)!r} does not exist")
        return load_muscle(path)
    if isinstance(m, Mapping):
        return muscle_from_dict(m, f"{source} ({field})")
    raise ConfigError(source, field, f"must be a path or a mapping, got {m!r}")


def _actuators(acts: Any, source: str, field: str, names: set[str]) -> list[ActuatorSpec]:
    """The actuator list at ``field``; ``names``: the names taken so far (unique across the arm)."""
    if not isinstance(acts, list) or not acts:
        raise ConfigError(source, field, "must be a non-empty list")
    actuators = []
    for i, a in enumerate(acts):
        f = f"{field}[{i}]"
        a = _mapping(a, source, f)
        nm = a.get("name")
        if not isinstance(nm, str) or not NAME_TOKEN.fullmatch(nm):
            raise ConfigError(
                source,
                f"{f}.name",
                f"must be a ROS name token, an ASCII letter then ASCII letters, digits or _ "
                f"([A-Za-z][A-Za-z0-9_]*, used in topic names), got {nm!r}",
            )
        if nm in names:
            raise ConfigError(
                source, f"{f}.name", f"duplicate actuator name {nm!r} (names are unique across the arm)"
            )
        names.add(nm)
        actuators.append(ActuatorSpec(nm, actuator_transform(a, source, f)))
    return actuators


def _sections(secs: Any, source: str, base_dir) -> tuple[SectionSpec, ...]:
    """The ``sections:`` list of a multi-section arm (2 or more)."""
    if not isinstance(secs, list) or len(secs) < 2:
        raise ConfigError(
            source,
            "sections",
            "must be a list of 2 or more sections (a one-section arm uses the single-section form: muscle and actuators at the top level)",
        )
    out, names, section_names = [], set(), set()
    for k, sd in enumerate(secs):
        field = f"sections[{k}]"
        sd = _mapping(sd, source, field)
        _check_keys(
            sd,
            {"name", "muscle", "actuators", "link", "description"},
            {"name", "muscle", "actuators"},
            source,
            field,
        )
        nm = sd["name"]
        if not isinstance(nm, str) or not NAME_TOKEN.fullmatch(nm):
            raise ConfigError(
                source, f"{field}.name", f"must be a ROS name token ([A-Za-z][A-Za-z0-9_]*), got {nm!r}"
            )
        if nm in section_names:
            raise ConfigError(source, f"{field}.name", f"duplicate section name {nm!r}")
        section_names.add(nm)
        muscle = _load_muscle_field(sd["muscle"], source, f"{field}.muscle", base_dir)
        actuators = _actuators(sd["actuators"], source, f"{field}.actuators", names)
        link = _offset(sd["link"], source, f"{field}.link") if "link" in sd else _IDENTITY
        out.append(SectionSpec(nm, muscle, tuple(actuators), link))
    return tuple(out)


def arm_from_dict(d: Any, source: str = "<dict>", base_dir: str | Path | None = None) -> ArmSpec:
    """Validate an arm mapping (schema of config/arms/*.yaml). ``muscle`` may be a path
    (relative to ``base_dir``) or an inline mapping with the schema of muscle.yaml; the
    optional ``tags`` section gives the tag layout (ArmSpec.tags, None without one).
    A multi-section arm gives ``sections: [{name, muscle, actuators, link}, ...]`` instead of
    ``muscle`` and ``actuators`` (see ArmSpec and SectionSpec)."""
    d = _mapping(d, source, "arm")
    common = {"name", "tags", "description", "mass", "tip_mass"}
    if "sections" in d:
        for key in ("muscle", "actuators"):
            if key in d:
                raise ConfigError(
                    source,
                    key,
                    "not allowed with sections: (each section gives its own muscle and actuators)",
                )
        _check_keys(d, common | {"sections"}, {"name", "sections"}, source, "")
    else:
        _check_keys(d, common | {"muscle", "actuators"}, {"name", "muscle", "actuators"}, source, "")
    name = d["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(source, "name", f"must be a non-empty string, got {name!r}")
    if "sections" in d:
        chain = _sections(d["sections"], source, base_dir)
        muscle = chain[0].muscle
        actuators = [a for sec in chain for a in sec.actuators]
        actuator_sections = [k for k, sec in enumerate(chain) for _ in sec.actuators]
    else:
        chain = ()
        muscle = _load_muscle_field(d["muscle"], source, "muscle", base_dir)
        actuators = _actuators(d["actuators"], source, "actuators", set())
        actuator_sections = [0] * len(actuators)
    n_sections = max(len(chain), 1)
    tags = (
        tags_from_dict(d["tags"], [a.name for a in actuators], source, actuator_sections, n_sections)
        if "tags" in d
        else None
    )
    mass = _number(d.get("mass", 0.0), source, "mass", minimum=0.0)
    tip_mass = _number(d.get("tip_mass", 0.0), source, "tip_mass", minimum=0.0)
    return ArmSpec(name, muscle, tuple(actuators), source, tags, mass, tip_mass, chain)


def load_arm(path: str | Path) -> ArmSpec:
    """An arm file: a path, package://<pkg>/<path> or a bare arm name such as helical_50mm
    (see :func:`resolve_config`); its ``muscle:`` path is relative to the file."""
    path = resolve_config(path, "arm")
    return arm_from_dict(_read_yaml(path), str(path), path.parent)
