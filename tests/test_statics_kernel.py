"""The compiled step of the loaded solver (statics/_rkmk4.py through _shooting4): its Newton
Jacobian is the exact derivative of the discrete shot (checked against central differences of
the shot itself, to ~1e-9), the arrays it is handed are what it was compiled for (anything
else is refused, not silently recompiled), and a bad scheme name is a ValueError."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.statics import _shooting4, loaded, warm_up


@pytest.fixture(scope="module")
def problem():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml").with_masses(tip_mass=0.1)
    gravity = np.array([0.0, 9.81, 0.0])
    tip = np.array([0.1, 0.0, 0.05, 0.0, 0.01, 0.0])
    p = np.array([150e3, 20e3, 60e3])
    sol = arm.solve_loaded(p, gravity=gravity, tip_wrench=tip)
    assert sol.converged
    prob = loaded._Problem.of(arm, arm.equilibrium_twist(p), gravity, tip, 50)
    return arm, sol, loaded._chain_of(prob, False)


def test_the_newton_jacobian_is_the_derivative_of_the_shot(problem):
    _arm, sol, chain = problem
    W0 = sol.wrenches[0] * 1.01  # off the solution: a residual that is not zero
    J = _shooting4.shoot(chain, W0, True).J
    fd = np.empty((6, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = 1e-6 * chain.scale[j]
        fd[:, j] = (
            _shooting4.shoot(chain, W0 + d, False).r - _shooting4.shoot(chain, W0 - d, False).r
        ) / 2e-6
    assert np.abs(J).max() > 0.1
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8 * np.abs(J).max())


def test_the_shot_of_the_solution_is_its_nodes(problem):
    _arm, sol, chain = problem
    shot = _shooting4.shoot(chain, sol.wrenches[0], False)
    np.testing.assert_array_equal(shot.G, sol.poses)
    np.testing.assert_array_equal(shot.W, sol.wrenches)
    assert shot.err < 1e-10


def test_arrays_it_was_not_compiled_for_are_refused(problem):
    _arm, _sol, chain = problem
    frozen = chain.links.copy()
    frozen.setflags(write=False)
    with pytest.raises(TypeError, match="chain.links must be a C-contiguous writable float64"):
        dataclasses.replace(chain, links=frozen)
    with pytest.raises(TypeError, match="chain.steps must be a C-contiguous writable int64"):
        dataclasses.replace(chain, steps=chain.steps.astype(np.int32))
    with pytest.raises(TypeError, match="chain.P"):
        dataclasses.replace(chain, P=np.asfortranarray(np.tile(chain.P[0], (1, 1, 1)).transpose(0, 2, 1)))


def test_a_read_only_wrench_or_load_is_taken(problem):
    arm, sol, _chain = problem
    w = sol.wrenches[0].copy()
    g = np.array([0.0, 9.81, 0.0])
    w.setflags(write=False)
    g.setflags(write=False)
    again = arm.solve_loaded(np.array([150e3, 20e3, 60e3]), gravity=g, tip_wrench=[0.1, 0, 0.05, 0, 0.01, 0],
                             initial_wrench=w)  # fmt: skip
    assert again.converged and again.iterations == 0


def test_a_bad_scheme_is_a_value_error_and_warm_up_runs(problem):
    arm, _sol, _chain = problem
    with pytest.raises(ValueError, match="scheme must be one of rkmk4, midpoint"):
        arm.solve_loaded([0.0, 0.0, 0.0], gravity=(0, 0, -9.81), scheme="rk45")
    warm_up()  # loads the compiled kernel (from numba's cache after make build)
