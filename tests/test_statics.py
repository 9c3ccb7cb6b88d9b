"""The loaded equilibrium (cctm_model.statics.loaded) against independent derivations: the unloaded
model, the closed form of a pure tip moment, the Euler-Bernoulli cantilever and the static
balance of the loads, written out here in the base frame."""

import warnings

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS

from cctm_model import ArmModel, RankDeficiencyWarning

G = np.array([0.0, 0.0, -9.81])  # [m/s^2], across the arm (its axis is base +x)


def spatial():
    return ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")


@pytest.mark.parametrize("path", ARM_FILES, ids=[p.stem for p in ARM_FILES])
def test_no_load_is_the_unloaded_model(path):
    arm = ArmModel.from_yaml(path)
    p = np.linspace(0.0, 300e3, arm.n_actuators)
    sol = arm.solve_loaded(p, num=30)  # the arm has a mass, but no gravity: no load
    xi = arm.equilibrium_twist(p)
    assert sol.converged, sol.message
    assert sol.s.shape == (30,) and sol.s[0] == 0.0 and sol.s[-1] == 1.0
    np.testing.assert_allclose(sol.poses, arm.backbone_poses(xi, 30), atol=1e-9)
    np.testing.assert_allclose(sol.strains, np.tile(xi, (30, 1)), atol=1e-9)
    np.testing.assert_allclose(sol.wrenches, 0.0, atol=1e-9)
    np.testing.assert_array_equal(sol.tip_pose, sol.poses[-1])


@pytest.mark.parametrize("pressures", [[0.0, 0.0, 0.0], [200e3, 0.0, 0.0]])
def test_pure_tip_moment_gives_the_closed_form_constant_strain(pressures):
    # m1 sits on +y: inflating it bends the arm about z, the axis of the moment, so the
    # body-frame wrench W = (0, M) stays constant and xi = A^+ (W / k_a + D l) everywhere.
    arm = spatial()
    k_a = arm.spec.muscle.axial_stiffness
    W = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05])  # [N, N m]
    sol = arm.solve_loaded(pressures, tip_wrench=W, num=40)
    assert sol.converged, sol.message
    xi = np.linalg.pinv(arm.A) @ (W / k_a + arm.D @ arm.free_lengths(pressures))
    assert abs(xi[5] - arm.equilibrium_twist(pressures)[5]) > 0.01  # the moment does bend it
    np.testing.assert_allclose(sol.strains, np.tile(xi, (40, 1)), atol=1e-9)
    np.testing.assert_allclose(sol.wrenches, np.tile(W, (40, 1)), atol=1e-9)
    np.testing.assert_allclose(sol.poses, arm.backbone_poses(xi, 40), atol=1e-9)


@pytest.mark.parametrize("axis", [1, 2])
def test_small_tip_force_matches_the_euler_bernoulli_cantilever(axis):
    # Straight arm (equal lengths). Bending about the axis perpendicular to the force, the
    # strain energy per unit s is k_a/2 sum_i [Kbar w^2 + (c . r_i)^2 w^2] (each muscle bends
    # and stretches by -(c . r_i) w): S = n Kbar + sum (c . r_i)^2 [m^2], EI = k_a S L.
    arm = spatial()
    k_a = arm.spec.muscle.axial_stiffness
    L = arm.free_lengths([0.0, 0.0, 0.0])[0]
    r = arm.actuator_transforms[:, :3, 3]
    S = 3 * arm.spec.muscle.stiffness.bending + np.sum(r[:, axis] ** 2)
    EI = k_a * S * L
    F = 0.02  # [N]: deflection ~ 1 % of L, the linear regime
    tip = np.zeros(6)
    tip[axis] = F
    sol = arm.solve_loaded([0.0, 0.0, 0.0], tip_wrench=tip, num=50)
    assert sol.converged, sol.message
    deflection = sol.tip_pose[axis, 3]
    assert deflection == pytest.approx(F * L**3 / (3 * EI), rel=0.01)


def balance_error(arm, sol, gravity, tip):
    """Largest mismatch [N, N m about the base origin] at any node between the solution's
    internal wrench and the loads beyond that node, both in the base frame, relative to the
    load scale."""
    P = sol.poses
    R, p = P[:, :3, :3], P[:, :3, 3]
    n = np.einsum("kij,kj->ki", R, sol.wrenches[:, :3])
    m = np.einsum("kij,kj->ki", R, sol.wrenches[:, 3:]) + np.cross(p, n)
    M, m_tip, g = arm.spec.mass, arm.spec.tip_mass, np.asarray(gravity)
    f_tip = R[-1] @ tip[:3] + m_tip * g
    # integral from s to 1 of p(t) x M g dt, trapezoid rule on the nodes
    torque = np.cross(p, M * g)
    h = sol.s[1] - sol.s[0]
    beyond = np.zeros_like(torque)
    beyond[:-1] = np.cumsum((0.5 * h * (torque[1:] + torque[:-1]))[::-1], axis=0)[::-1]
    n_ref = f_tip + np.outer(1.0 - sol.s, M * g)
    m_ref = R[-1] @ tip[3:] + np.cross(p[-1], f_tip) + beyond
    scale = np.abs(n_ref).max() + np.abs(m_ref).max() / np.linalg.norm(p[-1])
    return max(np.abs(n - n_ref).max(), np.abs(m - m_ref).max() / np.linalg.norm(p[-1])) / scale


def test_forces_and_moments_balance_at_every_node():
    # A bent, loaded arm: distributed gravity, a tip mass and a tip wrench, all at once.
    base = spatial()
    arm = ArmModel(type(base.spec)(**{**base.spec.__dict__, "tip_mass": 0.1}))
    tip = np.array([0.3, -0.2, 0.4, 0.01, -0.02, 0.03])
    sol = arm.solve_loaded([250e3, 50e3, 0.0], gravity=G, tip_wrench=tip, num=101)
    assert sol.converged, sol.message
    unloaded = arm.tip_pose(arm.equilibrium_twist([250e3, 50e3, 0.0]))
    assert np.linalg.norm(sol.tip_pose[:3, 3] - unloaded[:3, 3]) > 0.02  # a real deformation
    assert balance_error(arm, sol, G, tip) < 2e-4  # second-order scheme: 4e-5 at num = 101
    # and the check can fail: the unloaded shape with these wrenches does not balance
    wrong = type(sol)(
        sol.s,
        arm.backbone_poses(arm.equilibrium_twist([250e3, 50e3, 0.0]), 101),
        sol.strains,
        sol.wrenches,
        True,
        "",
        0,
    )
    assert balance_error(arm, wrong, G, tip) > 1e-2


def test_gravity_sags_the_arm_towards_gravity():
    arm = spatial()
    sol = arm.solve_loaded([0.0, 0.0, 0.0], gravity=G)
    assert sol.converged, sol.message
    z = sol.poses[:, 2, 3]
    assert z[-1] < -0.01 and np.all(np.diff(z) <= 1e-12)  # monotonic sag, tip lowest


def test_warm_start_reaches_the_same_solution():
    # The warm start shoots the base wrench step by step (single shooting), so this also
    # checks that the multiple-shooting nodes are that scheme's trajectory.
    arm = spatial()
    cold = arm.solve_loaded([100e3, 0.0, 0.0], gravity=G, tip_wrench=[0, 0.2, 0, 0, 0, 0])
    warm = arm.solve_loaded(
        [100e3, 0.0, 0.0], gravity=G, tip_wrench=[0, 0.2, 0, 0, 0, 0], initial_wrench=cold.wrenches[0]
    )
    assert cold.converged and warm.converged and warm.iterations == 0
    np.testing.assert_allclose(warm.poses, cold.poses, atol=1e-9)


def planar_without_bending_stiffness():
    with pytest.warns(RankDeficiencyWarning, match="wy"):
        return ArmModel.from_yaml(ARMS / "planar_50mm.yaml").with_stiffness(bending=0.0)


def test_rank_deficient_arm_rejects_loads_it_cannot_resist():
    arm = planar_without_bending_stiffness()
    with pytest.raises(ValueError, match="unconstrained direction.*wy"):
        arm.solve_loaded([100e3, 0.0], tip_wrench=[0, 0, 0.1, 0, 0, 0])  # out of plane: bends about y
    with pytest.raises(ValueError, match="wy"):
        arm.solve_loaded([100e3, 0.0], gravity=G)  # G is out of the arm's x-y plane


def test_rank_deficient_arm_takes_in_plane_loads():
    arm = planar_without_bending_stiffness()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = arm.solve_loaded([100e3, 0.0], gravity=(0.0, -9.81, 0.0), tip_wrench=[0.1, 0.2, 0, 0, 0, 0.01])
    assert sol.converged, sol.message
    assert sol.poses.shape == (50, 4, 4)
    np.testing.assert_allclose(sol.poses[:, 2, 3], 0.0, atol=1e-12)  # stays in its plane
    np.testing.assert_allclose(sol.strains[:, [2, 3, 4]], 0.0, atol=1e-12)
    unloaded = arm.tip_pose(arm.equilibrium_twist([100e3, 0.0]))
    assert sol.tip_pose[1, 3] < unloaded[1, 3] - 0.005  # sags towards -y


def test_huge_load_reports_non_convergence_without_raising():
    arm = spatial()
    sol = arm.solve_loaded([0.0, 0.0, 0.0], tip_wrench=[0, 1e5, 0, 0, 0, 0])
    assert not sol.converged
    assert "converge" in sol.message or "diverged" in sol.message, sol.message
    assert sol.poses.shape == (50, 4, 4) and sol.strains.shape == (50, 6) and sol.wrenches.shape == (50, 6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pressures": [np.nan, 0.0, 0.0]}, "not finite"),
        ({"pressures": [0.0, 0.0]}, "shape"),
        ({"pressures": [500e3, 0.0, 0.0]}, "outside"),
        ({"gravity": (0.0, np.nan, 0.0)}, "gravity"),
        ({"gravity": (0.0, -9.81)}, "gravity"),
        ({"tip_wrench": [0.0, 1.0, 0.0]}, "tip_wrench"),
        ({"tip_wrench": [0.0, np.inf, 0.0, 0.0, 0.0, 0.0]}, "tip_wrench"),
        ({"num": 1}, "num"),
        ({"initial_wrench": [0.0] * 5}, "initial_wrench"),
    ],
)
def test_invalid_inputs_raise(kwargs, match):
    args = {"pressures": [0.0, 0.0, 0.0], **kwargs}
    with pytest.raises(ValueError, match=match):
        spatial().solve_loaded(args.pop("pressures"), **args)


def test_a_gravity_no_arm_holds_is_reported_not_raised():
    """1e6 m/s^2 on the arm's mass: converged=False with a reason (the node relies on it)."""
    from helpers import ARMS

    from cctm_model import ArmModel

    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    sol = arm.solve_loaded([150e3, 20e3, 60e3], gravity=(0.0, 0.0, -1.0e6))
    assert not sol.converged and sol.message


def test_lengths_drive_the_solve_like_the_pressures_that_give_them():
    from helpers import ARMS

    from cctm_model import ArmModel

    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    p = np.array([120e3, 40e3, 250e3])
    a = arm.solve_loaded(p, gravity=(0.0, 0.0, -9.81))
    b = arm.solve_loaded(lengths=arm.free_lengths(p), gravity=(0.0, 0.0, -9.81))
    np.testing.assert_allclose(b.poses, a.poses, atol=1e-12)
    with pytest.raises(ValueError, match="either pressures or lengths"):
        arm.solve_loaded(p, lengths=arm.free_lengths(p))
    with pytest.raises(ValueError, match="lengths must have shape"):
        arm.solve_loaded(lengths=[0.4, 0.4])
