"""arm.equilibrium (cctm_model.arm.equilibrium): the one call that chooses the model for one
set of pressures (single section or several, loaded or not), checked against the parts it is
made of, each computed here on its own: the unloaded twist, the product of exponentials of
the sections, the loaded solve, and the matrix exponential of the twist it reports (expm)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS, MULTI_SECTION_ARM_FILES, hat
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from cctm_model import ArmEquilibrium, ArmModel, MultiSectionError, SolverError

HELICAL = ARMS / "helical_50mm.yaml"


@pytest.fixture(scope="module")
def helical():
    return ArmModel.from_yaml(HELICAL)


@pytest.fixture(scope="module")
def two_sections():
    return ArmModel.from_yaml(MULTI_SECTION_ARM_FILES[0])


def pressures(arm, seed):
    lo, hi = arm.actuator_pressure_limits.T
    return np.random.default_rng(seed).uniform(lo, 0.8 * hi)


def same_rotation(q, R):
    """Quaternion [x y z w] q and rotation matrix R are the same rotation (q up to sign)."""
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-12)


def test_one_unloaded_section_is_the_papers_model(helical):
    p = pressures(helical, 1)
    eq = helical.equilibrium(p, num=7)
    assert isinstance(eq, ArmEquilibrium) and not eq.loaded and eq.solution is None
    np.testing.assert_array_equal(eq.twist, helical.equilibrium_twist(p))
    np.testing.assert_array_equal(eq.section_twists, eq.twist[None])
    np.testing.assert_array_equal(eq.lengths, helical.free_lengths(p))
    np.testing.assert_allclose(eq.tip_pose, expm(hat(eq.twist)), atol=1e-12)
    np.testing.assert_allclose(eq.poses, [expm(s * hat(eq.twist)) for s in np.linspace(0, 1, 7)], atol=1e-12)
    np.testing.assert_allclose(eq.centerlines, helical.actuator_centerlines(eq.twist, 7), atol=1e-15)
    assert eq.shape == helical.shape(eq.twist)
    same_rotation(eq.tip_quaternion, eq.tip_pose[:3, :3])
    assert eq.tip_is_exp_of_twist
    # no load given, or loads of zero: the same unloaded answer
    for zero in ({"gravity": (0.0, 0.0, 0.0)}, {"tip_wrench": np.zeros(6)}):
        np.testing.assert_array_equal(helical.equilibrium(p, num=7, **zero).twist, eq.twist)


def test_several_sections_the_twist_reaches_the_chains_tip(two_sections):
    arm = two_sections
    p = pressures(arm, 2)
    eq = arm.equilibrium(p, num=9)
    X = arm.section_twists(p)
    np.testing.assert_array_equal(eq.section_twists, X)
    # the chain by hand: L_0 exp(xi_0) L_1 exp(xi_1)
    tip = np.eye(4)
    for sec, x in zip(arm.sections, X):
        tip = tip @ sec.link @ expm(hat(x))
    np.testing.assert_allclose(eq.tip_pose, tip, atol=1e-12)
    np.testing.assert_allclose(expm(hat(eq.twist)), tip, atol=1e-10)  # the constant twist through it
    # on the branch of the summed section twists, not the principal log's
    assert np.linalg.norm(eq.twist - X.sum(axis=0)) < np.linalg.norm(X.sum(axis=0))
    np.testing.assert_allclose(eq.poses, arm.backbone_poses(X, 9), atol=1e-15)
    np.testing.assert_allclose(eq.centerlines, arm.actuator_centerlines(X, 9), atol=1e-15)
    assert not eq.tip_is_exp_of_twist
    same_rotation(eq.tip_quaternion, tip[:3, :3])


def test_loaded_it_is_the_loaded_solve_on_enough_nodes(helical):
    arm = helical.with_masses(tip_mass=0.05)
    p = pressures(arm, 3)
    g = (0.0, 9.81, 0.0)
    eq = arm.equilibrium(p, gravity=g, num=11, solver_nodes=50)
    # 11 poses, 5 solver steps apart: the solve ran on 51 nodes
    sol = arm.solve_loaded(p, gravity=g, num=51)
    assert eq.loaded and eq.solution.converged
    np.testing.assert_allclose(eq.tip_pose, sol.tip_pose, atol=1e-13)
    np.testing.assert_allclose(eq.poses, sol.poses[::5], atol=1e-13)
    assert eq.poses.shape == (11, 4, 4)
    np.testing.assert_allclose(expm(hat(eq.twist)), sol.tip_pose, atol=1e-10)
    # the load moved the tip: not the unloaded answer
    assert np.linalg.norm(eq.tip_pose[:3, 3] - arm.tip_pose_for_pressures(p)[:3, 3]) > 1e-3
    same_rotation(eq.tip_quaternion, eq.tip_pose[:3, :3])
    # a tip wrench alone is a load too
    wrench = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    eq_w = arm.equilibrium(p, tip_wrench=wrench, num=11)  # the default: at least 30 nodes, here 31
    np.testing.assert_allclose(
        eq_w.tip_pose, arm.solve_loaded(p, tip_wrench=wrench, num=31).tip_pose, atol=1e-13
    )


def test_a_loaded_solve_that_fails_is_a_solver_error(helical):
    reason = "loaded equilibrium not converged: did not converge: load stepping reached [0-9.]+ % of the load"
    with pytest.raises(SolverError, match=reason):
        helical.equilibrium(np.full(helical.n_actuators, 100e3), gravity=(0.0, 0.0, -1e4))


def test_loads_on_several_sections_are_refused(two_sections):
    with pytest.raises(MultiSectionError, match="2 sections: the loaded model covers single-section arms"):
        two_sections.equilibrium(np.zeros(two_sections.n_actuators), gravity=(0.0, 0.0, -9.81))


@pytest.mark.parametrize(
    "p, num, words",
    [
        (np.zeros((2, 3)), 20, r"shape \(3,\) \(one set\)"),
        ([0.0, np.nan, 0.0], 20, "not finite for actuator"),
        ([0.0, 1e9, 0.0], 20, "outside"),
        ([0.0, 0.0, 0.0], 1, "num must be >= 2"),
    ],
)
def test_bad_requests_are_value_errors(helical, p, num, words):
    with pytest.raises(ValueError, match=words):
        helical.equilibrium(p, num=num)


def test_of_twist_is_the_state_of_a_measured_twist(helical):
    xi = helical.equilibrium_twist(pressures(helical, 4))
    eq = ArmEquilibrium.of_twist(helical, xi, num=5)
    assert eq.pressures.size == eq.lengths.size == 0 and not eq.loaded
    np.testing.assert_allclose(eq.tip_pose, expm(hat(xi)), atol=1e-12)
    np.testing.assert_allclose(eq.poses, helical.backbone_poses(xi, 5), atol=1e-15)
