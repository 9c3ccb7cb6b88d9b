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


def test_the_old_chain_functions_of_sections_warn_and_agree(two_section_arm):
    """cctm_model.sections.chain_bases / chain_tip (links (S, 4, 4), stacked twists
    (..., S, 6)) are the product of exponentials of lie.chain, batched as before."""
    from cctm_model.arm import multi_section

    arm = two_section_arm
    P = np.stack([np.linspace(0.0, 200e3, arm.n_actuators), np.full(arm.n_actuators, 50e3)])
    X = arm.section_twists(P)  # (2, S, 6)
    with pytest.warns(DeprecationWarning, match="use cctm_model.lie.chain.chain_pose"):
        tips = multi_section.chain_tip(arm.links, X)
    np.testing.assert_allclose(tips, arm.tip_pose_for_pressures(P), atol=1e-14)
    with pytest.warns(DeprecationWarning, match="use cctm_model.lie.chain.chain_bases"):
        bases = multi_section.chain_bases(arm.links, X)
    np.testing.assert_allclose(bases, arm.section_bases(X), atol=1e-14)
    assert bases.shape == (2, arm.n_sections, 4, 4)
