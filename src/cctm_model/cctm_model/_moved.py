"""The module paths of cctm_model before its layers became subpackages, kept importable.

``import cctm_model.fitting`` (or ``from cctm_model import fitting``) still works and gives the
module that now holds that code (``cctm_model.estimation.tag_fit``), with a DeprecationWarning
naming the new path. Code outside this repository imported these paths; nothing inside does.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings

#: old module (under cctm_model) -> the module that holds its code now
MOVED = {
    "jacobian": "lie.chain",
    "contract": "topics",
    "contraction": "kinematics.muscle",
    "geometry": "kinematics.backbone",
    "loaded": "statics.loaded",
    "targets": "inverse.pose",
    "fitting": "estimation",  # tag_fit, extrinsic and backbone_fit: the package has them all
    "fit_muscle": "estimation.muscle",
    "model": "arm.single_section",
    "sections": "arm.multi_section",
    "sweep": "arm.sweep",
    "pressure_set": "policy.pressure_set",
    "setpoint_ramp": "policy.setpoint_ramp",
    "rate_limit": "policy.rate_limit",
    "calibrate": "calibration.calibrate",
}


#: old modules that were also a console entry point: their ``main`` is now the cli module's
MAINS = {
    "calibrate": "cli.calibrate",
    "fit_muscle": "cli.fit_muscle",
    "sweep": "cli.sweep",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str, main: str | None = None):
        self.target, self.main = target, main

    def create_module(self, spec):
        warnings.warn(
            f"{spec.name} is deprecated: import {self.target} instead",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(self.target)
        if self.main is None:
            return module
        # The library's names from the module that holds them now, and main from the cli
        # module (a console entry point's parsing and printing sit above the library's layer).
        proxy = types.ModuleType(spec.name, module.__doc__)
        proxy.main = importlib.import_module(self.main).main
        proxy.__getattr__ = lambda name: getattr(module, name)
        return proxy

    def exec_module(self, module):
        pass  # the target module is already executed


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        package, _, leaf = fullname.rpartition(".")
        if package != __package__ or leaf not in MOVED:
            return None
        main = MAINS.get(leaf)
        loader = _Alias(f"{package}.{MOVED[leaf]}", None if main is None else f"{package}.{main}")
        return importlib.machinery.ModuleSpec(fullname, loader)


def install() -> None:
    """Put the finder last on sys.meta_path (once): real modules are always found first."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
