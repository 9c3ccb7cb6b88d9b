"""Validation of inverse-model requests, shared by cctm_model.inverse and inverse_node (pure Python).

One rule in one place: the node checks its ``default_weights`` parameter with the same
function, and so the same messages, as the solver checks a request's weights.
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_weights"]


def check_weights(weights) -> np.ndarray:
    """The fit weights of [vx vy vz wx wy wz] as a float array (6,) (dimensionless).

    ValueError unless there are exactly 6, each finite and >= 0, and at least one > 0.
    """
    w = np.asarray(weights, dtype=float).reshape(-1)
    if w.size != 6:
        raise ValueError(f"weights must have 6 entries [vx vy vz wx wy wz], got {w.size}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weights must be finite and >= 0, got {w.tolist()}")
    if not np.any(w > 0):
        raise ValueError("at least one weight must be > 0")
    return w
