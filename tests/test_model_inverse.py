"""Inverse model: reachable twists round-trip; nothing ever leaves the pressure limits."""

import numpy as np
import pytest
from helpers import ARM_FILES

from cctm_model import ArmModel


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_round_trip_for_reachable_twists(rng, path):
    arm = ArmModel.from_yaml(path)
    lo, hi = arm.pressure_limits
    for p_true in rng.uniform(lo, hi, size=(20, arm.n_actuators)):
        xi = arm.equilibrium_twist(p_true)
        sol = arm.solve_pressures(xi)
        assert sol.feasible, sol.message
        assert sol.residual < 1e-9
        np.testing.assert_allclose(sol.twist, xi, atol=1e-9)
        # A^+ D has full column rank for the shipped arms, so the pressures are unique
        np.testing.assert_allclose(sol.pressures, p_true, rtol=0, atol=1e-3)  # Pa
        np.testing.assert_allclose(arm.equilibrium_twist(sol.pressures), sol.twist, atol=1e-15)


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_limits_hold_for_unreachable_and_absurd_requests(rng, path):
    arm = ArmModel.from_yaml(path)
    lo, hi = arm.pressure_limits
    requests = list(rng.normal(size=(30, 6)) * 10.0) + [
        np.full(6, 1e12),
        np.full(6, -1e12),
        np.array([0.0, 0, 0, 0, 0, 50.0]),
        np.array([2.0, 0, 0, 0, 0, 0]),  # far longer than any muscle
        np.array([0.01, 0, 0, 0, 0, 0]),  # far shorter
        np.zeros(6),
        np.array([1e308, -1e308, 1e308, 0, 0, 0]),
    ]
    for xi in requests:
        sol = arm.solve_pressures(xi)
        assert np.all(sol.pressures >= lo) and np.all(sol.pressures <= hi), (xi, sol.pressures)
        assert np.all(np.isfinite(sol.pressures))
        if not sol.feasible:
            assert "not reachable" in sol.message
        np.testing.assert_allclose(sol.twist, arm.equilibrium_twist(sol.pressures), atol=1e-12)


def test_unreachable_twist_gives_the_closest_reachable_one():
    arm = ArmModel.from_yaml([p for p in ARM_FILES if p.stem == "planar_50mm"][0])
    # bend further than the arm can: the best is one muscle at p_max, the other at 0
    sol = arm.solve_pressures([0.40, 0, 0, 0, 0, 5.0], weights=[0, 0, 0, 0, 0, 1])
    assert not sol.feasible
    np.testing.assert_allclose(sol.pressures, [arm.pressure_limits[1], 0.0], atol=1e-6)
    assert sol.residual == pytest.approx(5.0 - sol.twist[5], rel=1e-12)
    assert "m1" in sol.message and "m2" in sol.message


def test_weights_select_components():
    arm = ArmModel.from_yaml([p for p in ARM_FILES if p.stem == "spatial_50mm"][0])
    target = arm.equilibrium_twist([100e3, 250e3, 30e3])
    wanted = target.copy()
    wanted[0] += 0.05  # stretch not consistent with the bending
    sol = arm.solve_pressures(wanted, weights=[0, 1, 1, 1, 1, 1])
    assert sol.feasible  # ignoring vx, the bend is reachable exactly
    np.testing.assert_allclose(sol.twist[1:], target[1:], atol=1e-9)


@pytest.mark.parametrize(
    "xi, weights, match",
    [
        ([np.nan, 0, 0, 0, 0, 0], None, "finite"),
        ([0, 0, 0, 0, 0, np.inf], None, "finite"),
        ([0, 0, 0], None, "shape"),
        ([0.4, 0, 0, 0, 0, 0], [1, 1, 1], "6 entries"),
        ([0.4, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, np.nan], "finite"),
        ([0.4, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, -1], ">= 0"),
        ([0.4, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0], "at least one"),
    ],
)
def test_bad_requests_are_errors(xi, weights, match):
    arm = ArmModel.from_yaml(ARM_FILES[0])
    with pytest.raises(ValueError, match=match):
        arm.solve_pressures(xi, weights=weights)


def test_narrower_limits_are_respected(rng):
    arm = ArmModel.from_yaml([p for p in ARM_FILES if p.stem == "spatial_50mm"][0])
    for xi in list(rng.normal(size=(10, 6))) + [arm.equilibrium_twist([380e3, 0, 0])]:
        sol = arm.solve_pressures(xi, limits=(20e3, 300e3))
        assert np.all(sol.pressures >= 20e3) and np.all(sol.pressures <= 300e3)
    with pytest.raises(ValueError, match="limits"):
        arm.solve_pressures(np.zeros(6), limits=(0, 500e3))


def weighted_miss(arm, pressures, xi, w):
    return float(np.linalg.norm(w * (arm.equilibrium_twist(pressures) - xi)))


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_inverse_is_optimal_under_narrowed_limits(rng, path):
    """Against an independent bounded solve of the same weighted problem (scipy's lsq_linear
    in the lengths that the NARROWED limits reach): never worse, and the pressures agree
    where the optimum is unique."""
    from scipy.optimize import lsq_linear

    arm = ArmModel.from_yaml(path)
    limits = (20e3, 300e3)
    c = arm.contraction
    l_lo, l_hi = sorted((c.length_at(limits[0]), c.length_at(limits[1])))
    lo, hi = arm.pressure_limits
    for k, p_true in enumerate(rng.uniform(lo, hi, size=(40, arm.n_actuators))):
        xi = arm.equilibrium_twist(p_true)
        w = np.ones(6) if k % 2 else rng.uniform(0.2, 3.0, size=6)
        sol = arm.solve_pressures(xi, weights=w, limits=limits)
        ref = lsq_linear(w[:, None] * arm.twist_map, w * xi, bounds=(l_lo, l_hi), method="bvls", tol=1e-15).x
        p_ref = np.clip(c.pressure(ref), *limits)
        assert weighted_miss(arm, sol.pressures, xi, w) <= weighted_miss(arm, p_ref, xi, w) + 1e-10
        np.testing.assert_allclose(sol.pressures, p_ref, rtol=0, atol=50.0)  # Pa: full column rank, unique


def test_inverse_is_optimal_against_brute_force_for_two_muscles():
    arm = ArmModel.from_yaml([p for p in ARM_FILES if p.stem == "planar_50mm"][0])
    limits = (40e3, 250e3)
    grid = np.linspace(*limits, 301)
    P = np.stack(np.meshgrid(grid, grid, indexing="ij"), axis=-1).reshape(-1, 2)
    twists = arm.equilibrium_twist(P)
    for xi in [
        arm.equilibrium_twist([300e3, 10e3]),
        arm.equilibrium_twist([200e3, 100e3]) + 0.01,
        np.array([0.38, 0.0, 0.0, 0.0, 0.0, -2.0]),
    ]:
        sol = arm.solve_pressures(xi, limits=limits)
        brute = np.min(np.linalg.norm(twists - xi, axis=1))
        assert weighted_miss(arm, sol.pressures, xi, np.ones(6)) <= brute + 1e-12
        assert np.all(sol.pressures >= limits[0]) and np.all(sol.pressures <= limits[1])


def test_with_stiffness_changes_only_the_stiffness():
    arm = ArmModel.from_yaml([p for p in ARM_FILES if p.stem == "planar_50mm"][0])
    stiff = arm.with_stiffness(bending=5e-4)
    d = 0.0254
    xi = stiff.twist_from_lengths([0.40, 0.43])
    assert xi[5] == pytest.approx(d * 0.03 / (2 * 5e-4 + 2 * d * d), rel=1e-12)
    assert arm.spec.muscle.stiffness.bending != 5e-4
