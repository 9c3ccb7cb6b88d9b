"""Inverse model: reachable twists round-trip; nothing ever leaves the pressure limits."""

import inspect
import itertools
import math
import re
import warnings

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS
from scipy.optimize import least_squares, lsq_linear

from cctm_model import ArmModel
from cctm_model.inverse import twist as inverse
from cctm_model.lie.se3 import se3_log_near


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


# ------------------------------------------------------------ the module function
# cctm_model.inverse.twist's own defaults (ArmModel's method passes every argument, so only
# these tests use them), which loads switch the loaded solver on, how far its Gauss-Newton
# iteration converges (against scipy's least_squares on the same loaded cost) and scipy's BVLS
# path beyond the enumeration (against brute force over the active sets). (docs/mutation.md,
# section inverse.)


HANGING = (-9.81, 0.0, 0.0)  # the helical rig hangs down its base x axis
SIDEWAYS = (0.0, 0.0, -9.81)


def _scipy_loaded_optimum(arm, xi, **options):
    """scipy's least_squares on the loaded cost over the free lengths inside the pressure
    limits, from mid-range: the independent reference of the loaded inverse."""
    lo, hi = inverse._length_interval(arm, *arm.pressure_limits)

    def residual(lengths):
        tip = arm.solve_loaded(lengths=lengths, gravity=SIDEWAYS)
        assert tip.converged
        return se3_log_near(tip.tip_pose, xi) - xi

    start = arm.free_lengths(np.full(arm.n_actuators, np.mean(arm.pressure_limits)))
    n = arm.n_actuators
    return least_squares(
        residual,
        start,
        bounds=(np.full(n, lo), np.full(n, hi)),
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        **options,
    )


UNREACHABLE = np.array([0.3, 0.05, -0.02, 0.4, 1.0, -0.8])  # far outside what three muscles reach
WEIGHTS = np.array([1.0, 0.2, 0.5, 0.1, 0.5, 2.0])


def helical():
    return ArmModel.from_yaml(ARMS / "helical_50mm.yaml")


def loaded_twist(arm, p, gravity, tip_wrench=None):
    sol = arm.solve_loaded(p, gravity=gravity, tip_wrench=tip_wrench)
    assert sol.converged, sol.message
    return se3_log_near(sol.tip_pose, arm.equilibrium_twist(p))


def same(a, b):
    np.testing.assert_array_equal(a.pressures, b.pressures)
    np.testing.assert_array_equal(a.twist, b.twist)
    assert a.residual == b.residual and a.feasible == b.feasible and a.message == b.message


def test_the_module_function_without_loads_is_the_unloaded_inverse():
    """Default gravity (0, 0, 0) and no tip wrench: nothing loads the arm."""
    arm = helical()
    xi = arm.equilibrium_twist(np.array([50e3, 120e3, 200e3]))
    same(inverse.solve_pressures_loaded(arm, xi), inverse.solve_pressures(arm, xi))
    # A zero tip wrench given explicitly loads nothing either.
    same(inverse.solve_pressures_loaded(arm, xi, tip_wrench=np.zeros(6)), inverse.solve_pressures(arm, xi))


@pytest.mark.parametrize("scale", [1.0, 1.3])  # reachable, and beyond the reach
def test_the_module_function_defaults_are_the_arm_methods(scale):
    """tolerance 1e-6 and num 50 as documented on ArmModel.solve_pressures_loaded."""
    arm = helical()
    xi = scale * loaded_twist(arm, np.array([60e3, 140e3, 90e3]), HANGING)
    a = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING)
    b = arm.solve_pressures_loaded(xi, gravity=HANGING, tolerance=1e-6, num=50)
    same(a, b)
    assert a.feasible == (scale == 1.0)


def test_a_tip_wrench_alone_switches_the_loaded_solver_on():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    p_true = np.array([90e3, 150e3, 60e3])
    wrench = np.array([0.0, 0.3, -0.2, 0.0, 0.0, 0.0])
    xi = loaded_twist(arm, p_true, (0.0, 0.0, 0.0), wrench)
    sol = inverse.solve_pressures_loaded(arm, xi, tip_wrench=wrench)
    assert "loaded model" in sol.message and sol.feasible, sol.message
    # a cold solve against the inverse's warm-started one: both to the solver's tolerance
    np.testing.assert_allclose(
        loaded_twist(arm, sol.pressures, (0.0, 0.0, 0.0), wrench), sol.twist, rtol=0, atol=1e-8
    )


def test_a_reachable_loaded_target_is_met_to_a_hundredth_of_the_tolerance():
    """The iteration stops once the residual is below 0.01 tolerance (or stalls there)."""
    arm = helical()
    for p_true, tol in ((np.array([60e3, 140e3, 90e3]), 1e-6), (np.array([150e3, 40e3, 110e3]), 1e-4)):
        xi = loaded_twist(arm, p_true, HANGING)
        sol = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING, tolerance=tol)
        assert sol.feasible and sol.residual <= 0.01 * tol, sol.residual
        # Independent: the loaded tip at the answer's pressures.
        np.testing.assert_allclose(loaded_twist(arm, sol.pressures, HANGING), sol.twist, atol=1e-12)


def test_an_unreachable_loaded_target_costs_what_scipy_least_squares_finds():
    """Beyond the reach (lengths at their bounds), the bounded Gauss-Newton reaches the
    minimum scipy's trust-region least_squares finds over the same lengths and loaded cost."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    xi = 1.2 * loaded_twist(arm, np.array([100e3, 60e3, 150e3]), SIDEWAYS)
    sol = inverse.solve_pressures_loaded(arm, xi, gravity=SIDEWAYS)
    assert not sol.feasible
    ref = _scipy_loaded_optimum(arm, xi)
    ref_residual = float(np.linalg.norm(ref.fun))
    assert sol.residual <= ref_residual * (1 + 1e-6) + 1e-12, (sol.residual, ref_residual)
    np.testing.assert_allclose(sol.residual, ref_residual, rtol=1e-5)


def brute_force_bounded_lstsq(B, r, lo, hi):
    """The cheapest of all 3^n active sets, each the least squares of its free columns."""
    n = B.shape[1]
    best, best_cost = None, np.inf
    for choice in itertools.product((0, 1, 2), repeat=n):
        x = np.array([0.0 if c == 0 else (lo if c == 1 else hi) for c in choice])
        free = [i for i, c in enumerate(choice) if c == 0]
        if free:
            x[free] = np.linalg.lstsq(B[:, free], r - B @ x, rcond=None)[0]
        x = np.clip(x, lo, hi)
        cost = float(np.sum((B @ x - r) ** 2))
        if cost < best_cost:
            best, best_cost = x, cost
    return best, best_cost


def test_bvls_beyond_the_enumeration_is_the_brute_force_minimum():
    rng = np.random.default_rng(5)
    for _ in range(3):
        B = rng.normal(size=(9, 7))
        r = 3.0 * rng.normal(size=9)
        x = inverse.bounded_lstsq(B, r, -0.5, 0.5)
        ref, ref_cost = brute_force_bounded_lstsq(B, r, -0.5, 0.5)
        assert np.all((x >= -0.5) & (x <= 0.5))
        np.testing.assert_allclose(x, ref, atol=1e-12)
        np.testing.assert_allclose(float(np.sum((B @ x - r) ** 2)), ref_cost, rtol=1e-13)


def test_bvls_overflow_nan_goes_to_the_upper_bound():
    """A request so large that BVLS overflows to NaN: those entries go to hi, where a huge
    positive request puts them anyway. scipy's BVLS warns of the overflow when called alone;
    bounded_lstsq, the public path, does not pass that warning on."""
    B = np.eye(7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x = inverse.bounded_lstsq(B, np.full(7, 1e308), 0.0, 1.0)
    np.testing.assert_array_equal(x, np.ones(7))
    with pytest.warns(RuntimeWarning, match="overflow"):
        x = inverse._scipy_bvls(B, np.full(7, 1e308), 0.0, 1.0)
    np.testing.assert_array_equal(x, np.ones(7))


def test_num_reaches_the_inner_loaded_solves():
    """A target made on a 20-node loaded arm is reached to 1e-8 when solved with num=20
    (the probes and steps at 50 nodes would aim at a slightly different arm)."""
    arm = helical()
    p_true = np.array([60e3, 140e3, 90e3])
    tip = arm.solve_loaded(p_true, gravity=HANGING, num=20)
    xi = se3_log_near(tip.tip_pose, arm.equilibrium_twist(p_true))
    sol = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING, num=20)
    assert sol.feasible and sol.residual <= 1e-8, sol.residual


def test_the_loaded_messages_exactly():
    arm = helical()
    xi = loaded_twist(arm, np.array([60e3, 140e3, 90e3]), HANGING)
    sol = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING)
    assert re.fullmatch(
        r"desired twist reached \(loaded model, [1-9]\d* Gauss-Newton iterations\)", sol.message
    ), sol.message
    with pytest.raises(ValueError) as err:
        inverse.solve_pressures_loaded(
            arm.with_masses(tip_mass=500.0), arm.equilibrium_twist(np.full(3, 1e5)), gravity=SIDEWAYS
        )
    assert str(err.value) == (
        "the loaded equilibrium does not converge at the unloaded solution's pressures (load too large?)"
    )


def test_max_iterations_counts_the_gauss_newton_steps():
    """max_iterations=0 keeps the unloaded answer (0 iterations); 1 takes one step, which
    improves on it without reaching the target to 1e-8 (the default goes on)."""
    arm = helical()
    xi = loaded_twist(arm, np.array([60e3, 140e3, 90e3]), HANGING)
    unloaded = inverse.solve_pressures(arm, xi)
    none = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING, max_iterations=0)
    assert none.message.endswith("(loaded model, 0 Gauss-Newton iterations)"), none.message
    np.testing.assert_array_equal(none.pressures, unloaded.pressures)
    one = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING, max_iterations=1)
    assert "(loaded model, 1 Gauss-Newton iterations)" in one.message, one.message
    assert one.residual < none.residual


BAD_LOADS = [
    (
        "gravity",
        {"x": 0.0, "y": 0.0, "z": -9.81},
        "gravity must be an array of real numbers, got a dict (a mapping)",
    ),
    ("gravity", [0.0, 0.0, -9.81j], "gravity must be real, got complex values"),
    (
        "gravity",
        ["a", "b", "c"],
        "gravity must be an array of real numbers, got a list of shape (3,) and dtype <U1",
    ),
    (
        "gravity",
        [[0.0], [0.0, 0.0]],
        "gravity must be an array of real numbers of one shape, got a ragged list",
    ),
    ("gravity", [0.0, 0.0], "gravity must have shape (3,), got (2,)"),  # zeros, yet not a gravity
    ("gravity", [0.0, 0.0, np.nan], "gravity must be finite"),
    ("tip_wrench", {"fx": 0.0}, "tip_wrench must be an array of real numbers, got a dict (a mapping)"),
    ("tip_wrench", [0.0] * 5 + [1j], "tip_wrench must be real, got complex values"),
    ("tip_wrench", [0.0] * 3, "tip_wrench must have shape (6,), got (3,)"),
    ("tip_wrench", [0.0] * 5 + [np.inf], "tip_wrench must be finite"),
]


@pytest.mark.parametrize("what, value, message", BAD_LOADS)
def test_a_bad_load_is_refused_as_solve_loaded_refuses_it(what, value, message):
    """A dict or complex load is solve_loaded's own ValueError naming the load (not numpy's
    TypeError), and a zero load of the wrong shape ([0, 0]) is refused, not taken as "no
    load"."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    xi = arm.equilibrium_twist(np.array([90e3, 150e3, 60e3]))
    with pytest.raises(ValueError) as err:
        inverse.solve_pressures_loaded(arm, xi, **{what: value})
    assert type(err.value) is ValueError and str(err.value).startswith(message), err.value
    with pytest.raises(ValueError) as forward:  # the same words as the forward loaded solve
        arm.solve_loaded(np.array([90e3, 150e3, 60e3]), **{what: value})
    assert str(forward.value) == str(err.value)


def narrowed(arm):
    lo, hi = arm.pressure_limits
    return lo + 0.2 * (hi - lo), hi - 0.3 * (hi - lo)  # (76, 266) kPa of (0, 380)


def test_without_loads_weights_tolerance_and_limits_all_reach_the_unloaded_inverse():
    """No load: the answer is solve_pressures' with the same weights, tolerance and limits,
    and it is the optimum of the weighted problem in the narrowed length interval (an
    independent bounded solve, scipy's lsq_linear). The tolerance is set between that
    optimum's residual and 1e-6, so the default tolerance would say "not reachable"."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    lim = narrowed(arm)
    w = WEIGHTS / WEIGHTS.max()
    bounds = sorted(arm.contraction.length_at(p) for p in lim)
    ref = lsq_linear(w[:, None] * arm.twist_map, w * UNREACHABLE, bounds=bounds, method="bvls", tol=1e-14)
    ref_residual = float(np.linalg.norm(w * (arm.twist_from_lengths(ref.x) - UNREACHABLE)))
    tol = 1.5 * ref_residual
    sol = inverse.solve_pressures_loaded(arm, UNREACHABLE, weights=WEIGHTS, tolerance=tol, limits=lim)
    same(sol, inverse.solve_pressures(arm, UNREACHABLE, weights=WEIGHTS, tolerance=tol, limits=lim))
    np.testing.assert_allclose(sol.pressures, arm.contraction.pressure(ref.x), rtol=1e-9)
    np.testing.assert_allclose(sol.residual, ref_residual, rtol=1e-9)
    assert sol.feasible and sol.message == "desired twist reached", sol.message
    # Controls: without the weights, or within the full range, the answer is another one.
    for other in (
        inverse.solve_pressures(arm, UNREACHABLE, tolerance=tol, limits=lim),
        inverse.solve_pressures(arm, UNREACHABLE, weights=WEIGHTS, tolerance=tol),
    ):
        assert np.max(np.abs(other.pressures - sol.pressures)) > 1e3


@pytest.mark.parametrize("gravity", [(0.0, 0.0, 0.0), HANGING, SIDEWAYS])
def test_a_muscle_at_a_narrowed_limit_is_exactly_on_it_and_named(gravity):
    """Found while writing the test above: q(l(p_min)) rounds (76000.00000000004 Pa for
    p_min = 76 kPa), so a muscle at a narrowed limit was a hair inside it and the message did
    not name it. Here m1 and m3 are at the narrowed limits, loaded or not."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    p_min, p_max = narrowed(arm)
    sol = inverse.solve_pressures_loaded(
        arm, UNREACHABLE, weights=WEIGHTS, limits=(p_min, p_max), gravity=gravity
    )
    assert sol.pressures[0] == p_min and sol.pressures[2] == p_max, sol.pressures.tolist()
    assert p_min < sol.pressures[1] < p_max
    assert sol.message.endswith(" (at pressure limit: m1, m3)"), sol.message


def test_bvls_answers_lie_inside_the_bounds_though_scipy_rounds_past_them():
    """scipy's BVLS steps a variable onto its bound as (1 - alpha) x + alpha z, which can end
    an ulp outside; the answer is clipped. The control counts the problems where lsq_linear
    itself returns a value outside, above and below."""
    rng = np.random.default_rng(1)
    over = under = 0
    for _ in range(60):
        m = rng.integers(7, 12)
        B = rng.normal(size=(m, 7))
        r = 3.0 * rng.normal(size=m)
        raw = lsq_linear(B, r, bounds=(np.full(7, -0.5), np.full(7, 0.5)), method="bvls", tol=1e-14).x
        over += bool(np.any(raw > 0.5))
        under += bool(np.any(raw < -0.5))
        for x in (inverse.bounded_lstsq(B, r, -0.5, 0.5), inverse._scipy_bvls(B, r, -0.5, 0.5)):
            assert np.all(x >= -0.5) and np.all(x <= 0.5), x.tolist()
    assert over > 0 and under > 0, (over, under)


def test_bvls_is_the_brute_force_minimum_at_any_scale_of_the_problem():
    """Scaling B and r by the same factor keeps the minimiser. scipy's BVLS stops once its
    KKT measure (absolute, in the units of B^T r) is below tol: with its default 1e-10 a
    problem scaled by 1e-6 stops early, the solver's 1e-14 does not."""
    rng = np.random.default_rng(5)
    for _ in range(3):
        B = rng.normal(size=(9, 7))
        r = 3.0 * rng.normal(size=9)
        ref, _ = brute_force_bounded_lstsq(B, r, -0.5, 0.5)
        for scale in (1e-6, 1.0, 1e6):
            np.testing.assert_allclose(
                inverse.bounded_lstsq(scale * B, scale * r, -0.5, 0.5), ref, atol=1e-12
            )


def test_an_unreachable_loaded_target_with_free_lengths_is_solved_to_the_optimal_pressures():
    """Three muscles against six components under a sideways load: the answer has all three
    lengths free, so it is a stationary point of the loaded cost, where the pressures are
    sensitive to the Jacobian's accuracy. Against scipy's least_squares (3-point
    differences, from mid-range) the pressures agree to 1 Pa; with forward differences in
    the Gauss-Newton Jacobian they were 33 Pa off (the residual only 4e-8 relative above)."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    xi = arm.equilibrium_twist(np.array([100e3, 60e3, 150e3]))
    sol = inverse.solve_pressures_loaded(arm, xi, gravity=SIDEWAYS)
    assert not sol.feasible and "at pressure limit" not in sol.message, sol.message
    ref = _scipy_loaded_optimum(arm, xi, jac="3-point", diff_step=1e-6)
    lo, hi = inverse._length_interval(arm, *arm.pressure_limits)
    assert np.all((ref.x > lo) & (ref.x < hi))  # the reference's lengths are free too
    np.testing.assert_allclose(sol.pressures, arm.contraction.pressure(ref.x), rtol=0, atol=1.0)
    assert sol.residual <= float(np.linalg.norm(ref.fun)) * (1 + 1e-12)


def test_a_gauss_newton_step_whose_equilibrium_does_not_converge_is_shortened():
    """A heavy tip under an axial load, far beyond the reach: the full first step goes to
    lengths where the loaded equilibrium, warm-started from the start's base wrench as the
    solver does, does not converge (the control: that step solved here on its own, from a
    central-difference Jacobian and lsq_linear); that trial costs infinity, a shorter one is
    taken, and the answer is the loaded tip at its pressures. Under this load the arm buckles
    and has more than one equilibrium at those pressures (a cold solve finds another): the
    answer is the one of its base_wrench."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml").with_masses(tip_mass=0.6)
    gravity = (-9.81, 0.0, 0.0)
    xi = 1.3 * arm.equilibrium_twist(np.array([245671.0, 135832.0, 327161.0]))
    start = inverse.solve_pressures(arm, xi)
    lo, hi = inverse._length_interval(arm, *arm.pressure_limits)

    def tip(lengths, initial_wrench=None):
        steps = {} if initial_wrench is None else {"max_load_steps": 0}  # as the solver's trials
        sol = arm.solve_loaded(lengths=lengths, gravity=gravity, initial_wrench=initial_wrench, **steps)
        return se3_log_near(sol.tip_pose, xi) if sol.converged else None

    l0, t0 = start.lengths, tip(start.lengths)
    h = 1e-6 * hi
    J = np.column_stack([(tip(l0 + h * e) - tip(l0 - h * e)) / (2 * h) for e in np.eye(arm.n_actuators)])
    full_step = lsq_linear(J, J @ l0 - (t0 - xi), bounds=(lo, hi), method="bvls", tol=1e-14).x
    w0 = arm.solve_loaded(lengths=l0, gravity=gravity).wrenches[0]
    assert tip(full_step, w0) is None  # the control: from the warm start it does not converge

    sol = inverse.solve_pressures_loaded(arm, xi, gravity=gravity)
    assert not sol.feasible and sol.residual < np.linalg.norm(t0 - xi)
    check = arm.solve_loaded(sol.pressures, gravity=gravity, initial_wrench=sol.base_wrench, max_load_steps=0)
    assert check.converged and check.iterations == 0, check.message
    np.testing.assert_allclose(se3_log_near(check.tip_pose, xi), sol.twist, atol=1e-7)


def test_no_iteration_ends_worse_than_its_start_and_twenty_is_the_default_cap():
    """A heavy tip (0.5 kg) pressing on the arm along its backbone, the target out of reach:
    every Gauss-Newton iteration improves on the one before (none ends worse than its start),
    a cap stops the iteration and says so, and the default cap is 20 (this target stalls at
    the pressure limit after 9)."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml").with_masses(tip_mass=0.5)
    gravity = (-9.81, 0.0, 0.0)
    xi = arm.equilibrium_twist(np.array([150980.0, 151827.0, 15800.0]))
    runs = [inverse.solve_pressures_loaded(arm, xi, gravity=gravity, max_iterations=k) for k in range(8)]
    residuals = [r.residual for r in runs]
    assert all(b < a for a, b in zip(residuals, residuals[1:])), residuals
    assert residuals[-1] < 0.2 * residuals[0]
    assert "(loaded model, 5 Gauss-Newton iterations)" in runs[5].message, runs[5].message
    default = inverse.solve_pressures_loaded(arm, xi, gravity=gravity)
    iterations = int(re.search(r"loaded model, (\d+) Gauss-Newton", default.message).group(1))
    assert 7 < iterations < 20 and default.residual <= residuals[-1], default.message
    assert inspect.signature(inverse.solve_pressures_loaded).parameters["max_iterations"].default == 20


def test_the_loaded_answer_carries_the_free_lengths_of_its_pressures():
    arm = helical()
    xi = loaded_twist(arm, np.array([60e3, 140e3, 90e3]), HANGING)
    sol = inverse.solve_pressures_loaded(arm, xi, gravity=HANGING)
    assert "loaded model" in sol.message
    np.testing.assert_array_equal(sol.lengths, arm.free_lengths(sol.pressures))


def test_weights_of_any_shape_with_six_entries_are_the_flat_six():
    """check_weights flattens: a (6, 1) column or a (2, 3) block of weights is the same
    request as the flat six, to the solver too."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    flat = inverse.solve_pressures(arm, UNREACHABLE, weights=WEIGHTS)
    for shaped in (WEIGHTS.reshape(6, 1), WEIGHTS.reshape(2, 3)):
        assert inverse.check_weights(shaped).shape == (6,)
        same(inverse.solve_pressures(arm, UNREACHABLE, weights=shaped), flat)


def test_a_residual_equal_to_the_tolerance_is_feasible():
    """feasible is residual <= tolerance: at equality too."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    residual = inverse.solve_pressures(arm, UNREACHABLE).residual
    sol = inverse.solve_pressures(arm, UNREACHABLE, tolerance=residual)
    assert sol.residual == residual and sol.feasible and sol.message == "desired twist reached"


def test_the_module_solve_pressures_default_tolerance_is_a_micrometre():
    """ArmModel.solve_pressures passes its tolerance on; the module function's own default is
    1e-6 too: a twist 0.4 away is not reached."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    far = inverse.solve_pressures(arm, UNREACHABLE)
    assert not far.feasible and 0.1 < far.residual < 1.0
    same(far, inverse.solve_pressures(arm, UNREACHABLE, tolerance=1e-6))


@pytest.mark.parametrize("empty", [[], (), np.array([])])
def test_empty_weights_are_the_unit_weights(empty):
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    same(inverse.solve_pressures(arm, UNREACHABLE, weights=empty), inverse.solve_pressures(arm, UNREACHABLE))
    np.testing.assert_array_equal(inverse.normalized_weights(empty), np.ones(6))


@pytest.mark.parametrize(
    "weights, message",
    [
        ([2.0], "weights must have 6 entries [vx vy vz wx wy wz], got 1"),
        ({}, "weights must be an array of real numbers, got a dict (a mapping) with keys []"),
    ],
)
def test_one_weight_or_an_empty_mapping_is_no_default(weights, message):
    """Only None or an empty sequence mean the unit weights: a single weight or an empty
    dict is refused as check_weights refuses it."""
    with pytest.raises(ValueError) as err:
        inverse.normalized_weights(weights)
    assert str(err.value) == message


@pytest.mark.parametrize(
    "limits",
    [
        (100e3, 100e3),
        (math.nan, 200e3),
        (100e3, math.nan),
        (200e3, 100e3),
        (-1.0, 200e3),
        (100e3, 380001.0),
        (-math.inf, 200e3),
    ],
)
def test_bad_limits_are_refused_with_the_range_they_must_lie_in(limits):
    """p_min < p_max strictly (equal limits leave no range), both finite, inside the
    muscle's (0, 380) kPa; the message gives that range and the request."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    with pytest.raises(ValueError) as err:
        inverse.solve_pressures(arm, np.zeros(6), limits=limits)
    assert str(err.value) == f"limits must satisfy 0 <= p_min < p_max <= 380000 Pa, got {limits}"


def test_integer_and_boolean_matrices_are_solved_as_floats():
    """bounded_lstsq memoises its pseudo-inverses by the matrix's bytes, read back as floats:
    an integer matrix must be converted first, not reinterpreted."""
    B = np.array([[2, 0, 1], [0, 1, 0], [1, 0, 3], [0, 2, 1]])
    r = np.array([1, -2, 3, 1])
    expected = inverse.bounded_lstsq(B.astype(float), r.astype(float), -0.5, 0.5)
    np.testing.assert_array_equal(inverse.bounded_lstsq(B, r, -0.5, 0.5), expected)
    ref, _ = brute_force_bounded_lstsq(B.astype(float), r.astype(float), -0.5, 0.5)
    np.testing.assert_allclose(expected, ref, atol=1e-12)
    eye = np.eye(3, dtype=bool)
    np.testing.assert_array_equal(inverse.bounded_lstsq(eye, [0.2, -0.3, 0.9], -0.5, 0.5), [0.2, -0.3, 0.5])


def test_the_pseudo_inverses_of_rank_deficient_column_subsets_whatever_the_memory_held():
    """The masked column subsets have exact zero singular values, whose reciprocals must be
    0. A division without an initialised output leaves them as whatever the memory held: 50
    freed arrays of the same shape full of nonzero values make that memory reused."""
    B = np.random.default_rng(0).normal(size=(6, 3))
    masked = B * inverse._column_subsets(3)[:, None, :]
    for _ in range(20):
        garbage = [np.full((8, 3), 7.0 + i) for i in range(50)]
        del garbage
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            pinvs = inverse._pinv(masked)
        np.testing.assert_allclose(pinvs, np.linalg.pinv(masked), atol=1e-12)


@pytest.mark.parametrize(
    "request_", [np.full(6, 1e300), np.full(6, -1.7e308), np.array([1.7e308, -1.7e308] * 3)]
)
def test_absurd_requests_are_solved_without_numpy_warnings(request_):
    """Costs that overflow (inf, then inf - inf) are expected for absurd requests and go to
    BVLS; they must not reach the caller as RuntimeWarnings (a node would log them each
    time). The pressures are at the limits, in the request's direction."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = inverse.solve_pressures(arm, request_)
        x = inverse.bounded_lstsq(np.random.default_rng(0).normal(size=(6, 3)), request_, -0.5, 0.5)
    assert set(sol.pressures.tolist()) <= {0.0, 380000.0} and not sol.feasible
    assert set(x.tolist()) <= {-0.5, 0.5}
