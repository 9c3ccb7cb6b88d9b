"""Tip targets: ArmModel.solve_pressures_for_pose reaches targets made from feasible
pressures to 1e-6, gives the closest reachable tip (against a dense grid search of the
pressure box) for unreachable ones, never leaves the limits, and refuses bad targets."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS

from cctm_model import ArmModel
from cctm_model.lie.se3 import so3_exp, so3_log

REACHED = 1e-6  # [m] and [rad]


def arm_of(name):
    return ArmModel.from_yaml(ARMS / f"{name}.yaml")


def inside(sol, lo, hi):
    return bool(np.all(sol.pressures >= lo) and np.all(sol.pressures <= hi))


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_reachable_pose_and_position_targets_are_reached(path):
    arm = ArmModel.from_yaml(path)
    lo, hi = arm.pressure_limits
    rng = np.random.default_rng(1)
    for _ in range(5):
        p = rng.uniform(lo, hi, arm.n_actuators)
        T = arm.tip_pose_for_pressures(p)
        sol = arm.solve_pressures_for_pose(T)
        assert sol.feasible, sol.message
        assert sol.position_error <= REACHED and sol.orientation_error <= REACHED
        assert inside(sol, lo, hi)
        np.testing.assert_allclose(sol.tip_pose, arm.tip_pose_for_pressures(sol.pressures), atol=0)
        np.testing.assert_allclose(sol.tip_pose[:3, 3], T[:3, 3], atol=REACHED)
        sol = arm.solve_pressures_for_pose(T[:3, 3], position_only=True)
        assert sol.feasible, sol.message
        assert sol.position_error <= REACHED and np.isnan(sol.orientation_error)
        np.testing.assert_allclose(sol.tip_pose[:3, 3], T[:3, 3], atol=REACHED)
        assert inside(sol, lo, hi)


@pytest.mark.parametrize("name", ["spatial_50mm", "helical_50mm"])
def test_position_targets_not_started_at_their_own_pressures(name):
    """The twist-inverse start does not hold the answer for a position target; the
    iteration gets there (from the starts or from a poor warm start)."""
    arm = arm_of(name)
    lo, hi = arm.pressure_limits
    rng = np.random.default_rng(2)
    for _ in range(5):
        p = rng.uniform(lo, hi, arm.n_actuators)
        target = arm.tip_pose_for_pressures(p)[:3, 3]
        for initial in (None, np.full(arm.n_actuators, lo), rng.uniform(lo, hi, arm.n_actuators)):
            sol = arm.solve_pressures_for_pose(target, position_only=True, initial=initial)
            assert sol.feasible and sol.position_error <= REACHED, sol.message


def test_a_warm_start_near_the_answer_is_used_first():
    """On the helical arm a position target is not reached by the twist inverse (its rest
    torsion is not an arc), so the caller's initial pressures are the better first start."""
    arm = arm_of("helical_50mm")
    p = np.array([120e3, 40e3, 250e3])
    target = arm.tip_pose_for_pressures(p)[:3, 3]
    at = arm.solve_pressures_for_pose(target, position_only=True, initial=p)
    assert at.feasible and at.iterations == 0 and at.starts == 1
    near = arm.solve_pressures_for_pose(target, position_only=True, initial=p + [3e3, -2e3, 1e3])
    assert near.feasible and near.starts == 1 and 1 <= near.iterations <= 4
    cold = arm.solve_pressures_for_pose(target, position_only=True)
    assert cold.feasible and cold.iterations > near.iterations
    # a pose of the unloaded model: the twist inverse is exact and preferred to a poor guess
    T = arm.tip_pose_for_pressures(p)
    sol = arm.solve_pressures_for_pose(T, initial=np.full(3, 300e3))
    assert sol.feasible and sol.iterations == 0 and sol.starts == 1


def grid_best(arm, target, lo, hi, position_only, steps=41):
    """Smallest residual over a grid of the pressure box (the solver's residual: position
    error, and the rotation angle times the rest length)."""
    axes = [np.linspace(lo, hi, steps)] * arm.n_actuators
    P = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, arm.n_actuators)
    T = arm.tip_pose_for_pressures(P)
    cost = np.sum((T[:, :3, 3] - target[:3, 3]) ** 2, axis=-1)
    if not position_only:
        L = np.linalg.norm(arm.equilibrium_twist(np.full(arm.n_actuators, lo))[:3])
        cost = cost + L**2 * np.sum(so3_log(np.swapaxes(target[:3, :3], -1, -2) @ T[:, :3, :3]) ** 2, axis=-1)
    return float(np.sqrt(cost.min()))


@pytest.mark.parametrize("name", ["planar_50mm", "spatial_50mm", "helical_50mm"])
def test_unreachable_targets_give_the_closest_reachable_tip(name):
    arm = arm_of(name)
    lo, hi = arm.pressure_limits
    L = np.linalg.norm(arm.equilibrium_twist(np.full(arm.n_actuators, lo))[:3])
    rng = np.random.default_rng(3)
    for k in range(4):
        T = arm.tip_pose_for_pressures(rng.uniform(lo, hi, arm.n_actuators))
        far = T.copy()
        far[:3, 3] += rng.normal(size=3) * 0.1  # 10 cm off the reachable tip: out of reach
        far[:3, :3] = far[:3, :3] @ so3_exp(rng.normal(size=3) * 0.2)
        for position_only in (True, False):
            sol = arm.solve_pressures_for_pose(
                far[:3, 3] if position_only else far, position_only=position_only
            )
            assert not sol.feasible and "not reachable" in sol.message
            assert inside(sol, lo, hi)
            achieved = np.hypot(sol.position_error, 0.0 if position_only else L * sol.orientation_error)
            # the grid's best is an upper bound of the optimum; the solver must not be worse
            assert achieved <= grid_best(arm, far, lo, hi, position_only) + 1e-9


def test_limits_are_always_respected():
    arm = arm_of("helical_50mm")
    limits = (50e3, 200e3)
    rng = np.random.default_rng(4)
    for k in range(8):
        p = rng.uniform(*arm.pressure_limits, 3)  # mostly outside the narrowed limits
        T = arm.tip_pose_for_pressures(p)
        for target, po in ((T, False), (T[:3, 3], True)):
            sol = arm.solve_pressures_for_pose(target, position_only=po, limits=limits, initial=p)
            assert inside(sol, *limits), sol.pressures
            if np.all((p >= limits[0]) & (p <= limits[1])):
                assert sol.feasible
            np.testing.assert_allclose(sol.tip_pose, arm.tip_pose_for_pressures(sol.pressures), atol=0)
    # a target reachable only outside the limits is refused as infeasible, not reached by leaving them
    p = np.array([300e3, 10e3, 10e3])
    sol = arm.solve_pressures_for_pose(arm.tip_pose_for_pressures(p), limits=limits)
    assert not sol.feasible and inside(sol, *limits) and "at pressure limit" in sol.message


def test_weights_and_named_tolerances_decide_feasibility():
    arm = arm_of("spatial_50mm")
    p = np.array([200e3, 50e3, 90e3])
    T = arm.tip_pose_for_pressures(p)
    target = T[:3, 3] + [0.0, 0.0, 0.5]  # z out of reach; x and y reachable
    assert not arm.solve_pressures_for_pose(target, position_only=True).feasible
    sol = arm.solve_pressures_for_pose(target, position_only=True, weights=[1.0, 1.0, 0.0])
    assert sol.feasible, sol.message
    assert abs(sol.tip_pose[0, 3] - target[0]) <= REACHED and abs(sol.tip_pose[1, 3] - target[1]) <= REACHED
    assert sol.position_error > 0.1  # reported in full
    # a slightly rotated pose: out of reach for three muscles, reached within looser tolerances
    turned = T.copy()
    turned[:3, :3] = T[:3, :3] @ so3_exp([0.0, 0.0, 2e-3])
    tight = arm.solve_pressures_for_pose(turned)
    assert not tight.feasible
    loose = arm.solve_pressures_for_pose(turned, position_tolerance=1e-2, orientation_tolerance=1e-2)
    assert loose.feasible and loose.orientation_error <= 1e-2 and loose.position_error <= 1e-2


def test_bad_targets_and_arguments_are_refused():
    arm = arm_of("spatial_50mm")
    T = arm.tip_pose_for_pressures([100e3, 0, 0])
    nan, inf = T.copy(), T.copy()
    nan[0, 3], inf[1, 1] = np.nan, np.inf
    scaled, sheared, bottom, mirrored = T.copy(), T.copy(), T.copy(), T.copy()
    scaled[:3, :3] *= 1.01
    sheared[0, 1] += 0.01
    bottom[3, 0] = 0.1
    mirrored[:3, 0] *= -1
    for bad, match in (
        (nan, "finite"),
        (inf, "finite"),
        (scaled, "not rigid"),
        (sheared, "not rigid"),
        (bottom, "not rigid"),
        (mirrored, "not rigid"),
        (T[:3], "shape"),
        (T[:3, 3], "position_only"),
        ([np.nan, 0, 0], "position_only"),
        ("pose", None),
    ):
        with pytest.raises(ValueError, match=match):
            arm.solve_pressures_for_pose(bad)
    for bad in ([np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [0.1, 0.2], nan, scaled, np.zeros((2, 2))):
        with pytest.raises(ValueError):
            arm.solve_pressures_for_pose(bad, position_only=True)
    for kwargs in (
        {"weights": [1, 1, 1]},
        {"weights": [1] * 5},
        {"weights": [-1, 1, 1, 1, 1, 1]},
        {"weights": [np.nan] * 6},
        {"weights": [0.0] * 6},
        {"limits": (0.0, 1e9)},
        {"limits": (2e5, 1e5)},
        {"initial": [0.0, 0.0]},
        {"initial": [np.nan, 0.0, 0.0]},
        {"position_tolerance": -1.0},
        {"orientation_tolerance": np.nan},
    ):
        with pytest.raises(ValueError):
            arm.solve_pressures_for_pose(T, **kwargs)
    with pytest.raises(ValueError, match="position weight"):
        arm.solve_pressures_for_pose(T[:3, 3], position_only=True, weights=[0, 0, 0])
    # an initial guess outside the limits is clipped into them, not refused
    sol = arm.solve_pressures_for_pose(T, initial=[1e6, -1e6, 0.0])
    assert sol.feasible and inside(sol, *arm.pressure_limits)
