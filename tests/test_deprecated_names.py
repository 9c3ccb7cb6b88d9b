"""Names that code outside this repository called and that have since changed keep working,
each with a DeprecationWarning that names the new one (the old module paths: test_moved_modules)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS, MULTI_SECTION_ARM_FILES

from cctm_model import ArmModel


@pytest.mark.parametrize(
    "path", [ARMS / "helical_50mm.yaml", MULTI_SECTION_ARM_FILES[0]], ids=lambda p: p.stem
)
def test_neutral_lengths_is_free_lengths_and_warns(path):
    arm = ArmModel.from_yaml(path)
    p = np.linspace(0.0, 200e3, arm.n_actuators)
    with pytest.warns(DeprecationWarning, match=r"neutral_lengths is deprecated: use free_lengths"):
        old = arm.neutral_lengths(p)
    np.testing.assert_array_equal(old, arm.free_lengths(p))
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="outside"):
        arm.neutral_lengths(np.full(arm.n_actuators, 1e9))
