"""Loaded statics: the arm under gravity and a tip wrench, a Cosserat-rod balance solved by
single shooting of a fourth-order Lie-group scheme (loaded, sections, and tracker: one set after
another; the compiled step in _rkmk4, its Newton in _shooting4; the older midpoint multiple
shooting in _newton and _shooting)."""

from ._shooting4 import warm_up
from .loaded import (
    LoadedSolution,
    interpolate_poses,
    solve_loaded,
)
from .tracker import LoadedTracker

__all__ = [
    "LoadedSolution",
    "LoadedTracker",
    "interpolate_poses",
    "solve_loaded",
    "warm_up",
]
