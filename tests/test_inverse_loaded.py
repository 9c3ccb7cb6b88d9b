"""Inverse under loads: pressures whose LOADED tip reaches a target, inside the limits.

The checks go through the forward loaded solve (cctm_model.statics.loaded, tested on its own against
closed forms) and the group: a target made from known pressures on the loaded arm is
reached at those pressures; the unloaded inverse misses it by the sag."""

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.arm.single_section import RankDeficiencyWarning
from cctm_model.lie.se3 import se3_exp, se3_log_near

HANGING = (-9.81, 0.0, 0.0)  # the helical rig hangs down its base x axis
SIDEWAYS = (0.0, 0.0, -9.81)


def loaded_tip_twist(arm, p, gravity, tip_wrench=None):
    sol = arm.solve_loaded(p, gravity=gravity, tip_wrench=tip_wrench)
    assert sol.converged, sol.message
    return se3_log_near(sol.tip_pose, arm.equilibrium_twist(p)), sol.tip_pose


@pytest.mark.parametrize(
    "name,gravity", [("helical_50mm", HANGING), ("helical_50mm", SIDEWAYS), ("spatial_50mm", SIDEWAYS)]
)
def test_a_loaded_target_is_reached_at_the_pressures_that_made_it(rng, name, gravity):
    arm = ArmModel.from_yaml(ARMS / f"{name}.yaml")
    lo, hi = arm.pressure_limits
    for p_true in rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), size=(3, arm.n_actuators)):
        xi_target, tip_target = loaded_tip_twist(arm, p_true, gravity)
        sol = arm.solve_pressures_loaded(xi_target, gravity=gravity)
        assert sol.feasible, sol.message
        assert "loaded model" in sol.message
        np.testing.assert_allclose(sol.pressures, p_true, rtol=0, atol=5.0)  # Pa of ~100 kPa
        # The loaded arm at the answer puts its tip on the target (an independent solve).
        check = arm.solve_loaded(sol.pressures, gravity=gravity)
        L = np.linalg.norm(arm.equilibrium_twist(p_true)[:3])
        assert np.linalg.norm(check.tip_pose[:3, 3] - tip_target[:3, 3]) < 1e-6 * L
        np.testing.assert_allclose(se3_exp(sol.twist), tip_target, atol=1e-8)
        # The unloaded inverse of the same target misses it by about the sag.
        naive = arm.solve_pressures(xi_target)
        naive_tip = arm.solve_loaded(naive.pressures, gravity=gravity).tip_pose
        assert np.linalg.norm(naive_tip[:3, 3] - tip_target[:3, 3]) > 1e-3 * L


def test_no_load_is_the_unloaded_inverse():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    xi = arm.equilibrium_twist(np.array([50e3, 120e3, 200e3]))
    a = arm.solve_pressures_loaded(xi)
    b = arm.solve_pressures(xi)
    np.testing.assert_array_equal(a.pressures, b.pressures)
    np.testing.assert_array_equal(a.twist, b.twist)
    assert a.message == b.message


def test_a_tip_wrench_is_compensated_too():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    p_true = np.array([90e3, 150e3, 60e3])
    wrench = np.array([0.0, 0.3, -0.2, 0.0, 0.0, 0.0])  # [N] in the tip frame
    sol_true = arm.solve_loaded(p_true, tip_wrench=wrench)
    xi_target = se3_log_near(sol_true.tip_pose, arm.equilibrium_twist(p_true))
    sol = arm.solve_pressures_loaded(xi_target, tip_wrench=wrench)
    assert sol.feasible, sol.message
    np.testing.assert_allclose(sol.pressures, p_true, atol=5.0)


@pytest.mark.parametrize("name", ["helical_50mm", "spatial_50mm", "planar_50mm"])
def test_pressures_stay_inside_the_limits_whatever_is_asked(rng, name):
    arm = ArmModel.from_yaml(ARMS / f"{name}.yaml")
    lo, hi = arm.pressure_limits
    limits = (lo + 0.2 * (hi - lo), hi - 0.3 * (hi - lo))
    gravity = (-9.81, 0.0, 0.0)  # along the backbone: no arm here has to resist it out of plane
    requests = [rng.normal(size=6) * 2.0 for _ in range(3)] + [np.array([2.0, 0, 0, 0, 0, 0]), np.zeros(6)]
    for xi in requests:
        for lim in (None, limits):
            sol = arm.solve_pressures_loaded(
                xi, gravity=gravity, limits=lim, num=20
            )  # the bounds hold for any num; 20 keeps it cheap
            p_min, p_max = lim or (lo, hi)
            assert np.all(sol.pressures >= p_min) and np.all(sol.pressures <= p_max), (xi, sol.pressures)
            assert not sol.feasible and np.isfinite(sol.residual)
            assert "not reachable" in sol.message


def test_weights_on_what_three_muscles_control_are_reached_exactly():
    """Three muscles cannot cancel the sag in all six components; asked for the three they
    control (extension and the two bending angles, the arm's x backbone axis), the loaded
    inverse reaches them."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    xi = arm.equilibrium_twist(np.array([100e3, 60e3, 150e3]))
    full = arm.solve_pressures_loaded(xi, gravity=SIDEWAYS)
    assert not full.feasible
    weights = np.array([1, 0, 0, 0, 1, 1])
    sol = arm.solve_pressures_loaded(xi, gravity=SIDEWAYS, weights=weights)
    assert sol.feasible, sol.message
    tip_twist, _ = loaded_tip_twist(arm, sol.pressures, SIDEWAYS)
    np.testing.assert_allclose((tip_twist - xi)[weights > 0], 0.0, atol=1e-7)


def test_bad_requests_and_loads_the_arm_cannot_carry_are_errors():
    helical = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    with pytest.raises(ValueError, match="finite"):
        helical.solve_pressures_loaded([np.nan, 0, 0, 0, 0, 0], gravity=HANGING)
    with pytest.raises(ValueError, match="shape"):
        helical.solve_pressures_loaded([0.1, 0, 0], gravity=HANGING)
    with pytest.raises(ValueError, match="weights"):
        helical.solve_pressures_loaded(np.zeros(6), gravity=HANGING, weights=[1, 1])
    # A planar arm whose muscles have no bending stiffness of their own cannot bend out of
    # its x-y plane: gravity along z needs a moment about y it cannot make.
    with pytest.warns(RankDeficiencyWarning, match="wy"):
        planar = ArmModel.from_yaml(ARMS / "planar_50mm.yaml").with_stiffness(bending=0.0)
    xi = planar.equilibrium_twist(np.array([50e3, 100e3]))
    with pytest.raises(ValueError, match="unconstrained direction.*wy"):
        planar.solve_pressures_loaded(xi, gravity=SIDEWAYS)
    assert planar.solve_pressures_loaded(xi, gravity=(0.0, -9.81, 0.0)).pressures.shape == (
        2,
    )  # in plane: fine
    # A load far beyond what the arm carries: a clear error, no pressures.
    with pytest.raises(ValueError, match="does not converge"):
        helical.with_masses(tip_mass=500.0).solve_pressures_loaded(
            helical.equilibrium_twist(np.full(3, 1e5)), gravity=SIDEWAYS
        )
