"""Pressures for desired twists (twist) and for desired tip poses or positions (pose), always
inside the pressure limits."""

from .pose import (
    PoseSolution,
    check_target,
    solve_pressures_for_pose,
)
from .twist import (
    PressureSolution,
    bounded_lstsq,
    check_weights,
    normalized_weights,
    solve_pressures,
    solve_pressures_loaded,
)

__all__ = [
    "PoseSolution",
    "PressureSolution",
    "bounded_lstsq",
    "check_target",
    "check_weights",
    "normalized_weights",
    "solve_pressures",
    "solve_pressures_for_pose",
    "solve_pressures_loaded",
]
