"""The arm description: actuators, sections and the tag layout of an arm file, read and
validated into immutable dataclasses (the muscle is :mod:`.muscle`'s).

An arm file lists its actuators (each one's constant transform g_oi from the base curve)
and references one shared muscle characterization, so that every arm design uses the same
contraction model and stiffness ("one characterization for all designs").

(Over 400 lines: every field of an arm file is read and checked here, with a message naming
it.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from ..lie.se3 import axis_angle_to_matrix, rpy_to_matrix
from ._fields import INT32_MAX, NAME_TOKEN, check_keys, mapping, number, read_yaml, vector
from .files import resolve_config
from .muscle import MuscleSpec, load_muscle, muscle_from_dict

__all__ = [
    "ActuatorSpec",
    "TagSpec",
    "TagLayout",
    "SectionSpec",
    "ArmSpec",
    "actuator_transform",
    "tags_from_dict",
    "arm_from_dict",
    "load_arm",
]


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
    section's tip frame (the arm base for the first section) to this section's base frame;
    link_mass [kg], the link's mass (a spacer, a valve block), a point load at this section's
    base in the loaded model (the first section's is carried by the arm base)."""

    name: str
    muscle: MuscleSpec
    actuators: tuple[ActuatorSpec, ...]
    link: np.ndarray
    link_mass: float = 0.0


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


def actuator_transform(a: Mapping, source: str, field: str) -> np.ndarray:
    """g_oi from either the polar form (radius, angle, helix_angle) or the URDF form (xyz, rpy)."""
    polar = {"radius", "angle", "helix_angle"} & set(a)
    general = {"xyz", "rpy"} & set(a)
    if polar and general:
        raise ConfigError(source, field, "give either radius/angle[/helix_angle] or xyz[/rpy], not both")
    g = np.eye(4)
    if polar:
        check_keys(a, {"name", "radius", "angle", "helix_angle"}, {"name", "radius", "angle"}, source, field)
        r = number(a["radius"], source, f"{field}.radius", minimum=0.0)
        th = number(a["angle"], source, f"{field}.angle")
        if abs(th) > 4 * math.pi:
            raise ConfigError(
                source, f"{field}.angle", f"must be in radians (|angle| <= 4 pi), got {th!r}: degrees?"
            )
        radial = np.array([0.0, math.cos(th), math.sin(th)])
        g[:3, 3] = r * radial
        helix = number(a.get("helix_angle", 0.0), source, f"{field}.helix_angle")
        if abs(helix) >= math.pi / 2:
            raise ConfigError(
                source, f"{field}.helix_angle", f"must be in radians with |helix_angle| < pi/2, got {helix!r}"
            )
        if helix:
            g[:3, :3] = axis_angle_to_matrix(radial, helix)
    elif general:
        check_keys(a, {"name", "xyz", "rpy"}, {"name", "xyz"}, source, field)
        g[:3, 3] = vector(a["xyz"], 3, source, f"{field}.xyz")
        rpy = vector(a.get("rpy", [0.0, 0.0, 0.0]), 3, source, f"{field}.rpy")
        g[:3, :3] = rpy_to_matrix([_angle(v, source, f"{field}.rpy[{i}]") for i, v in enumerate(rpy)])
    else:
        raise ConfigError(source, field, "needs a position: radius and angle, or xyz")
    return g


_IDENTITY = np.eye(4)
_IDENTITY.setflags(write=False)


def _angle(value: Any, source: str, field: str) -> float:
    x = number(value, source, field)
    if abs(x) > 4 * math.pi:
        raise ConfigError(source, field, f"must be in radians (|angle| <= 4 pi), got {x!r}: degrees?")
    return x


def _offset(value: Any, source: str, field: str) -> np.ndarray:
    """A mount {xyz: [m], rpy: [rad, URDF convention]} -> (4, 4); rpy defaults to zeros."""
    o = mapping(value, source, field)
    check_keys(o, {"xyz", "rpy"}, {"xyz"}, source, field)
    g = np.eye(4)
    g[:3, 3] = vector(o["xyz"], 3, source, f"{field}.xyz")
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
    d = mapping(d, source, "tags")
    check_keys(d, {"offset", "base", "markers"}, {"markers"}, source, "tags")
    default = _offset(d["offset"], source, "tags.offset") if "offset" in d else None
    markers = d["markers"]
    if not isinstance(markers, list) or not markers:
        raise ConfigError(source, "tags.markers", "must be a non-empty list")
    specs, seen = [], set()
    for k, m in enumerate(markers):
        spec = _marker(
            m, f"tags.markers[{k}]", source, default, seen, actuator_names, actuator_sections, n_sections
        )
        seen.add(spec.id)
        specs.append(spec)
    base = d.get("base")
    if base is not None:
        _check_base(base, specs, seen, source)
    return TagLayout(tuple(specs), base)


def _marker(
    m: Any, field: str, source: str, default, seen: set[int], actuator_names, actuator_sections, n_sections
):
    """One marker of ``tags.markers`` as a TagSpec: its id (a new int32), arc position s,
    actuator (one of ``actuator_names``, within its section on a multi-section arm) and
    offset (its own, else the layout's ``default``, else the identity)."""
    m = mapping(m, source, field)
    check_keys(m, {"id", "actuator", "s", "offset"}, {"id", "s"}, source, field)
    tag_id = m["id"]
    if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id <= INT32_MAX:
        raise ConfigError(
            source,
            f"{field}.id",
            f"must be an integer in [0, {INT32_MAX}] (int32 tag id), got {tag_id!r}",
        )
    if tag_id in seen:
        raise ConfigError(source, f"{field}.id", f"duplicate tag id {tag_id}")
    s = number(m["s"], source, f"{field}.s")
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
                    f"actuator {name!r} is in section {k} (from 0), whose whole-arm arc positions are "
                    f"[{k}, {k + 1}]; got {s!r}",
                )
    if "offset" in m:
        offset = _offset(m["offset"], source, f"{field}.offset")
    else:
        offset = default if default is not None else _IDENTITY
    return TagSpec(tag_id, index, name, s, offset)


def _check_base(base, specs, seen: set[int], source: str) -> None:
    """ConfigError unless the base tag is one of the markers, at s = 0."""
    if base not in seen:
        raise ConfigError(
            source, "tags.base", f"tag id {base!r} is not among the markers (ids: {sorted(seen)})"
        )
    s_base = next(t.s for t in specs if t.id == base)
    if s_base != 0.0:
        # Its base-frame pose must not depend on the twist, or it cannot align the camera.
        raise ConfigError(source, "tags.base", f"the base tag {base} must be at s = 0, got s = {s_base!r}")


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
        a = mapping(a, source, f)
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
            "must be a list of 2 or more sections (a one-section arm uses the single-section form: muscle "
            "and actuators at the top level)",
        )
    out, names, section_names = [], set(), set()
    for k, sd in enumerate(secs):
        field = f"sections[{k}]"
        sd = mapping(sd, source, field)
        check_keys(
            sd,
            {"name", "muscle", "actuators", "link", "link_mass", "description"},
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
        link_mass = number(sd.get("link_mass", 0.0), source, f"{field}.link_mass", minimum=0.0)
        out.append(SectionSpec(nm, muscle, tuple(actuators), link, link_mass))
    return tuple(out)


def arm_from_dict(d: Any, source: str = "<dict>", base_dir: str | Path | None = None) -> ArmSpec:
    """Validate an arm mapping (schema of config/arms/*.yaml). ``muscle`` may be a path
    (relative to ``base_dir``) or an inline mapping with the schema of muscle.yaml; the
    optional ``tags`` section gives the tag layout (ArmSpec.tags, None without one).
    A multi-section arm gives ``sections: [{name, muscle, actuators, link}, ...]`` instead of
    ``muscle`` and ``actuators`` (see ArmSpec and SectionSpec)."""
    d = mapping(d, source, "arm")
    common = {"name", "tags", "description", "mass", "tip_mass"}
    if "sections" in d:
        for key in ("muscle", "actuators"):
            if key in d:
                raise ConfigError(
                    source,
                    key,
                    "not allowed with sections: (each section gives its own muscle and actuators)",
                )
        check_keys(d, common | {"sections"}, {"name", "sections"}, source, "")
    else:
        check_keys(d, common | {"muscle", "actuators"}, {"name", "muscle", "actuators"}, source, "")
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
    mass = number(d.get("mass", 0.0), source, "mass", minimum=0.0)
    tip_mass = number(d.get("tip_mass", 0.0), source, "tip_mass", minimum=0.0)
    return ArmSpec(name, muscle, tuple(actuators), source, tags, mass, tip_mass, chain)


def load_arm(path: str | Path) -> ArmSpec:
    """An arm file: a path, package://<pkg>/<path> or a bare arm name such as helical_50mm
    (see :func:`resolve_config`); its ``muscle:`` path is relative to the file."""
    path = resolve_config(path, "arm")
    return arm_from_dict(read_yaml(path), str(path), path.parent)
