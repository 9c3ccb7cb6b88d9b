"""MultiSectionArmModel (cctm_model.arm.multi_section) on its own: what it does with input it
cannot read. (The multi-section config, twists, products of exponentials and tags are in
test_model_sections.py.)"""

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel


def test_a_multi_section_arm_names_the_input_it_cannot_read():
    """MultiSectionArmModel hands its raw input to _check_last_axis, whose real_array names it."""
    arm = ArmModel.from_yaml(ARMS / "two_section_spatial.yaml")
    with pytest.raises(ValueError, match="^pressures must be an array of real numbers, got a dict"):
        arm.free_lengths({"m1": 1e5})
    with pytest.raises(ValueError, match="^lengths must be real, got complex values"):
        arm.section_twists_from_lengths(np.full(arm.n_actuators, 0.4 + 1j))
