"""Option dataclasses for the bag tools: built from parsed arguments, or from old keywords.

The bag functions (``write_sweep_bag``, ``read_bag_steps``, ``evaluate_bag``, and
``cctm_model.ros.bag``'s ``play`` and ``record``) take their essential inputs and one frozen
options dataclass. ``options_from_args`` is the command lines' one way from an argparse
namespace to such a dataclass; ``resolve_options`` keeps the keyword arguments those functions
took before (one DeprecationWarning naming the options class, the same result).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, TypeVar

__all__ = ["options_from_args", "resolve_options"]

T = TypeVar("T")


def options_from_args(cls: type[T], args: Any, **values) -> T:
    """An options dataclass ``cls`` from an argparse namespace: each field of ``cls`` that
    ``args`` has by the same name, then ``values`` (options whose flag has another name or
    needs converting) over those."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - names)
    if unknown:
        raise TypeError(f"{cls.__name__} has no field {', '.join(unknown)}")
    taken = {name: getattr(args, name) for name in names if hasattr(args, name)}
    return cls(**(taken | values))


def resolve_options(cls: type[T], options: T | None, legacy: dict, function: str) -> T:
    """The options a call of ``function`` gave: ``options`` (default ``cls()``), or, for a
    call with the old keyword arguments ``legacy``, ``cls(**legacy)`` after one
    DeprecationWarning (reported at the caller of ``function``). An unknown keyword is a
    TypeError, as it was; options and old keywords together are a TypeError too."""
    if not legacy:
        return cls() if options is None else options
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(legacy) - names)
    if unknown:
        raise TypeError(f"{function}() got an unexpected keyword argument {unknown[0]!r}")
    if options is not None:
        raise TypeError(f"{function}(): give options= or the keyword arguments {sorted(legacy)}, not both")
    warnings.warn(
        f"{function}() with keyword arguments ({', '.join(sorted(legacy))}) is deprecated: "
        f"pass options={cls.__name__}(...)",
        DeprecationWarning,
        stacklevel=3,  # resolve_options <- function <- its caller
    )
    return cls(**legacy)
