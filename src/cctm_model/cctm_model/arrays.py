"""Array inputs of the core: anything numpy reads as real numbers, else a ValueError that
names the input, the type and the shape (numpy itself raises TypeError for a dict or a
Python complex, and silently drops the imaginary part of a complex array)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["real_array"]

_REAL_KINDS = "biuf"  # bool, signed and unsigned integers, floats


def real_array(value, what: str) -> np.ndarray:
    """``value`` as a float ndarray (no copy for a float array). ValueError naming ``what``,
    the type, and the shape and dtype numpy sees, for a mapping, complex values, strings
    that are not numbers, or ragged nesting."""
    if isinstance(value, (np.ndarray, np.generic)):
        if value.dtype.kind in _REAL_KINDS:
            return np.asarray(value, dtype=float)
    else:
        try:
            return np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            pass
    raise ValueError(describe_bad_array(value, what))


def describe_bad_array(value, what: str) -> str:
    """Why ``value`` is not an array of real numbers, naming ``what``."""
    kind = type(value).__name__
    if isinstance(value, Mapping):
        return (
            f"{what} must be an array of real numbers, got a {kind} (a mapping) with keys {list(value)[:6]!r}"
        )
    try:
        arr = np.asarray(value)
    except ValueError:  # ragged nesting
        return f"{what} must be an array of real numbers of one shape, got a ragged {kind}"
    if arr.dtype.kind == "c":
        return f"{what} must be real, got complex values ({kind} of shape {arr.shape}, dtype {arr.dtype})"
    return f"{what} must be an array of real numbers, got a {kind} of shape {arr.shape} and dtype {arr.dtype}"
