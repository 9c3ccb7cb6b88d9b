"""Checked fields of a config file: numbers, vectors, mappings and their keys, and reading a
YAML file, each error a ConfigError naming the file and the field."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..errors import ConfigError

__all__ = ["INT32_MAX", "NAME_TOKEN", "number", "vector", "mapping", "check_keys", "read_yaml"]

INT32_MAX = 2**31 - 1

#: An actuator name: one ROS name token (ASCII letter first, then ASCII letters, digits and
#: underscores), so that every topic built from it (``regulators/<name>/pressure``) is valid.
NAME_TOKEN = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def number(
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


def vector(value: Any, n: int, source: str, field: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(source, field, f"must be a list of {n} numbers, got {value!r}")
    return [number(v, source, f"{field}[{i}]") for i, v in enumerate(value)]


def mapping(value: Any, source: str, field: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ConfigError(source, field, f"must be a mapping, got {type(value).__name__}")
    return value


def check_keys(d: Mapping, allowed: set[str], required: set[str], source: str, field: str):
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


def read_yaml(path: Path) -> Any:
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
