"""Shared builders for the tests (no fixtures with hidden state)."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
ARMS = CONFIG / "arms"
ARM_FILES = sorted(ARMS.glob("*.yaml"))


def linear_muscle(bending=1e-4, shear=10.0, torsion=0.0, p_max=380e3):
    """An inline muscle: l(p) = 0.45 - 0.1 p / p_max (strictly decreasing)."""
    return {
        "name": "test_muscle",
        "stiffness": {"axial": 1.0, "shear": shear, "torsion": torsion, "bending": bending},
        "contraction": {"coefficients": [0.45, -0.1], "pressure_scale": p_max, "pressure_range": [0.0, p_max]},
    }
