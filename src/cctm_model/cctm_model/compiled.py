"""What the compiled kernels share (statics' loaded solver, estimation's tag fit): numba's
``njit``, or without numba a decorator that leaves the function as plain Python (right, some
100x slower), and the lazy import of a kernel module. Importing this module does not import
numba (about half a second, which no process that never solves a load or fits tags should
pay): ``njit`` does, at the kernel module's import."""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

__all__ = ["COMPILED", "kernel_module", "njit"]

#: numba is installed (it is in the lock file; a notebook may lack it)
COMPILED = importlib.util.find_spec("numba") is not None


def njit(*args, **kwargs):
    """numba.njit with the same arguments, or, without numba, the function unchanged."""
    if COMPILED:
        from numba import njit as numba_njit

        return numba_njit(*args, **kwargs)
    if args and callable(args[0]):
        return args[0]
    return lambda fn: fn


_LOADED: dict[tuple[str, str], ModuleType] = {}


def kernel_module(name: str, package: str) -> ModuleType:
    """The kernel module ``name`` (relative to ``package``), imported at the first call."""
    key = (name, package)
    module = _LOADED.get(key)
    if module is None:
        module = _LOADED[key] = importlib.import_module(name, package)
    return module
