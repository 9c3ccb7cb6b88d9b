"""solve_loaded's warm start from an earlier solution and its load stepping (continuation)
when Newton fails from its start: a load 20x the one at which the direct solve first fails
converges, balances at every node, and agrees with an independent shooting solution of the
same balance law (scipy DOP853, root on the base wrench)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from helpers import ARMS
from scipy.integrate import solve_ivp
from scipy.optimize import root
from test_statics import balance_error

from cctm_model import ArmModel
from cctm_model.lie.se3 import skew
from cctm_model.statics.loaded import MAX_LOAD_STEPS

PRESSURES = [150e3, 20e3, 60e3]
GRAVITY = np.array([0.0, 9.81, 0.0])  # across the arm


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(ARMS / "helical_50mm.yaml")


def shooting_tip(arm: ArmModel, pressures, gravity, W0_guess) -> tuple[np.ndarray, bool]:
    """The balance law integrated from the base with DOP853 (rtol 1e-11): R' = R hat(w),
    p' = R v, n' = -w x n - R^T M g, m' = -w x m - v x n, xi = A^+ W / k_a + xi0; the base
    wrench found by a root of the tip condition W(1) = [R(1)^T m_tip g, 0]. The tip pose and
    whether the root converged."""
    pinv = np.linalg.pinv(arm.A) / arm.spec.muscle.axial_stiffness
    xi0 = arm.equilibrium_twist(pressures)
    Mg, mg = arm.spec.mass * gravity, arm.spec.tip_mass * gravity

    def rhs(_, y):
        R, W = y[:9].reshape(3, 3), y[12:]
        xi = pinv @ W + xi0
        v, w, n, m = xi[:3], xi[3:], W[:3], W[3:]
        return np.concatenate(
            [(R @ skew(w)).ravel(), R @ v, -np.cross(w, n) - R.T @ Mg, -np.cross(w, m) - np.cross(v, n)]
        )

    def shoot(W0):
        y0 = np.concatenate([np.eye(3).ravel(), np.zeros(3), W0])
        return solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]

    def tip_condition(W0):
        y = shoot(W0)
        return y[12:] - np.concatenate([y[:9].reshape(3, 3).T @ mg, np.zeros(3)])

    found = root(tip_condition, W0_guess, method="hybr", options={"xtol": 1e-12})
    y = shoot(found.x)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = y[:9].reshape(3, 3), y[9:12]
    return T, bool(found.success)


def first_failing_tip_mass(arm) -> float:
    """The tip mass at which the solver of before continuation (the midpoint scheme's direct
    solve, issue 20's "today's solver") first fails."""
    for m in np.arange(0.5, 2.0, 0.05):
        sol = arm.with_masses(tip_mass=m).solve_loaded(
            PRESSURES, gravity=GRAVITY, max_load_steps=0, scheme="midpoint"
        )
        if not sol.converged:
            return float(m)
    raise AssertionError("the direct solve converged up to 2 kg")


def test_twenty_times_the_first_failing_load_converges_by_continuation(arm):
    """At 20x (16 kg at the tip of a 0.3 kg arm, which stretches to twice its length) the rod
    has more than one equilibrium (the stepping passes folds of the solution path, where the
    arm snaps to another): checked there are convergence and balance, at the default nodes.
    The agreement with the shooting reference is checked at 5x."""
    m_fail = first_failing_tip_mass(arm)
    assert 0.5 < m_fail < 1.5  # today's solver: about 0.8 kg at the tip, gravity across the arm
    heavy = arm.with_masses(tip_mass=20 * m_fail)
    direct = heavy.solve_loaded(PRESSURES, gravity=GRAVITY, max_load_steps=0)
    assert not direct.converged
    sol = heavy.solve_loaded(PRESSURES, gravity=GRAVITY)
    assert sol.converged, sol.message
    assert re.match(r"converged by load stepping in \d+ solves", sol.message), sol.message
    # an equilibrium: every node's wrench carries the loads beyond it (to the scheme's order)
    assert balance_error(heavy, sol, GRAVITY, np.zeros(6)) < 1e-3  # trapezoid quadrature
    # the base carries the whole weight (the distributed part to the scheme's quadrature)
    np.testing.assert_allclose(
        np.linalg.norm(sol.wrenches[0, :3]),
        (heavy.spec.mass + heavy.spec.tip_mass) * np.linalg.norm(GRAVITY),
        rtol=1e-3,
    )

    moderate = arm.with_masses(tip_mass=5 * m_fail)
    assert not moderate.solve_loaded(PRESSURES, gravity=GRAVITY, max_load_steps=0).converged
    sol = moderate.solve_loaded(PRESSURES, gravity=GRAVITY)
    assert sol.converged and "load stepping" in sol.message, sol.message
    T, ok = shooting_tip(moderate, PRESSURES, GRAVITY, sol.wrenches[0])
    assert ok
    assert np.linalg.norm(T[:3, 3] - sol.tip_pose[:3, 3]) < 1e-5  # the scheme's h^4 error at num = 50


def test_a_load_beyond_the_budget_says_how_far_it_got(arm):
    sol = arm.with_masses(tip_mass=64.0).solve_loaded(PRESSURES, gravity=GRAVITY)
    assert not sol.converged
    got = re.search(r"load stepping reached ([0-9.]+) % of the load in (\d+) solves", sol.message)
    assert got, sol.message
    assert 0.0 < float(got.group(1)) < 100.0 and int(got.group(2)) == MAX_LOAD_STEPS
    # its poses are that fraction's equilibrium: finite, and not the unloaded arm
    assert np.all(np.isfinite(sol.poses))
    unloaded = arm.tip_pose(arm.equilibrium_twist(PRESSURES))
    assert np.linalg.norm(sol.tip_pose[:3, 3] - unloaded[:3, 3]) > 0.05
    # without stepping, today's direct failure
    direct = arm.with_masses(tip_mass=64.0).solve_loaded(PRESSURES, gravity=GRAVITY, max_load_steps=0)
    assert not direct.converged and "load stepping" not in direct.message


def test_a_warm_start_from_an_earlier_solution(arm):
    light = arm.with_masses(tip_mass=0.3).solve_loaded(PRESSURES, gravity=GRAVITY)
    heavier = arm.with_masses(tip_mass=0.35)
    cold = heavier.solve_loaded(PRESSURES, gravity=GRAVITY)
    warm = heavier.solve_loaded(PRESSURES, gravity=GRAVITY, initial=light)
    assert cold.converged and warm.converged
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.poses, cold.poses, atol=1e-9)
    # from a solution on other nodes: its base wrench
    other = heavier.solve_loaded(PRESSURES, gravity=GRAVITY, num=30, initial=light)
    assert other.converged
    np.testing.assert_allclose(
        other.wrenches[0], heavier.solve_loaded(PRESSURES, gravity=GRAVITY, num=30).wrenches[0], atol=1e-8
    )
    with pytest.raises(ValueError, match="initial must be a LoadedSolution"):
        heavier.solve_loaded(PRESSURES, gravity=GRAVITY, initial=np.zeros(6))


def test_the_tip_length_jacobian_is_the_derivative_of_the_loaded_tip(arm):
    """statics.loaded.tip_length_jacobian (what the loaded inverse uses) against central
    differences of converged solves at lengths +- 1e-4 m (their error: the step's square and
    the solver's tolerance over the step, ~1e-5 here)."""
    from cctm_model.lie.se3 import se3_inverse, se3_log
    from cctm_model.statics.loaded import tip_length_jacobian

    heavy = arm.with_masses(tip_mass=0.1)
    tip = np.array([0.1, 0.0, 0.05, 0.0, 0.01, 0.0])
    lengths = heavy.free_lengths(np.array(PRESSURES))
    sol = heavy.solve_loaded(lengths=lengths, gravity=GRAVITY, tip_wrench=tip)
    J = tip_length_jacobian(heavy, sol, lengths, gravity=GRAVITY, tip_wrench=tip)
    fd = np.empty((6, 3))
    for i, e in enumerate(np.eye(3) * 1e-4):
        a = heavy.solve_loaded(lengths=lengths + e, gravity=GRAVITY, tip_wrench=tip, initial=sol).tip_pose
        b = heavy.solve_loaded(lengths=lengths - e, gravity=GRAVITY, tip_wrench=tip, initial=sol).tip_pose
        fd[:, i] = se3_log(se3_inverse(b) @ a) / 2e-4
    assert np.abs(fd).max() > 1.0  # a tip that moves with the lengths
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-4 * np.abs(fd).max())
    with pytest.raises(ValueError, match="not converged"):
        tip_length_jacobian(heavy, dataclasses.replace(sol, converged=False), lengths, gravity=GRAVITY)
