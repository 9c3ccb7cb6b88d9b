"""Every error and warning of the pure core, in one hierarchy.

``CctmError`` is a ``ValueError``: each of them means "this input cannot give that answer",
and code that caught ``ValueError`` before the hierarchy existed still catches them. The
modules that raise them re-export their own (``cctm_model.config.ConfigError`` is this one).
Bag I/O errors (``cctm_model.bag.BagError``) are not values and stay apart.
"""

from __future__ import annotations


class CctmError(ValueError):
    """Base of the core's errors: the message names the input and what is wrong with it."""


class ConfigError(CctmError):
    """A config file is malformed; the message names the file, the field and the problem."""

    def __init__(self, source: str, field: str, problem: str):
        self.source, self.field, self.problem = source, field, problem
        super().__init__(f"{source}: {field}: {problem}")


class NotMonotonicError(CctmError):
    """The contraction polynomial is not strictly monotonic on its pressure range."""


class FitError(CctmError):
    """The tags or points cannot determine a twist (too few, not finite, missing base tag,
    or the solver failed)."""


class MultiSectionError(CctmError):
    """A request that a multi-section arm cannot answer as asked (e.g. one twist for the
    whole arm); the message names what to call instead."""


class CalibrationError(CctmError):
    """The data or the request cannot give a calibration (no tags, no layout, unknown
    parameter names, too few steps, parameters the data cannot tell apart)."""


class SolverError(CctmError):
    """A numerical solve that the request depends on did not converge (e.g. the loaded
    equilibrium at the pressures an inverse solve reached)."""


class RankDeficiencyWarning(UserWarning):
    """A is singular: some twist directions carry no stiffness and are set to zero by A^+."""


class UnknownTagWarning(UserWarning):
    """A capture holds tag ids that are not in the arm's layout; they are ignored."""


__all__ = [
    "CalibrationError",
    "CctmError",
    "ConfigError",
    "FitError",
    "MultiSectionError",
    "NotMonotonicError",
    "RankDeficiencyWarning",
    "SolverError",
    "UnknownTagWarning",
]
