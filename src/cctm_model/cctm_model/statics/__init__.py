"""Loaded statics: the arm under gravity and a tip wrench, a Cosserat-rod balance solved by
multiple shooting (loaded; the residual in _newton, the single shot in _shooting)."""

from .loaded import (
    LoadedSolution,
    interpolate_poses,
    solve_loaded,
)

__all__ = [
    "LoadedSolution",
    "interpolate_poses",
    "solve_loaded",
]
