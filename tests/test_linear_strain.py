"""Tags on a backbone of linearly varying strain xi(s) = xi_0 + s xi_1: the Magnus
integration against the constant-twist closed form and against DOP853, its convergence
order, and the tag residual (the constant-twist one at xi_1 = 0, its Jacobian, a fit that
recovers a known linear strain)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS
from helpers import hat as hand_hat
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from cctm_model import ArmModel
from cctm_model.estimation.linear_strain import (
    LinearStrainProblem,
    constant_start,
    linear_strain_poses,
    mean_twist,
)
from cctm_model.estimation.twist_problem import TwistProblem
from cctm_model.kinematics.backbone import backbone_poses

S = np.array([0.9, 0.0, 0.125, 0.5, 1.0, 0.2693, 0.5738, 0.855, 0.3])  # unsorted, with 0 and 1


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(ARMS / "helical_50mm.yaml")


def unit(rng) -> np.ndarray:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def strains(count: int, seed: int = 0) -> list[np.ndarray]:
    """Random linear strains of a 0.4 m arm, |w_0| = 6 rad, xi_1 as large as xi_0 (|v_1| =
    0.4 m, |w_1| = 6 rad), random directions: the envelope the step count was chosen for."""
    rng = np.random.default_rng(seed)
    return [
        np.concatenate([[0.4, 0, 0] + 0.02 * unit(rng), 6 * unit(rng), 0.4 * unit(rng), 6 * unit(rng)])
        for _ in range(count)
    ]


def dop853(x, s) -> np.ndarray:
    """(num, 4, 4) g(s) of g' = g hat(xi_0 + s xi_1), g(0) = I, by scipy's DOP853."""

    def f(t, y):
        return (y.reshape(4, 4) @ hand_hat(x[:6] + t * x[6:])).ravel()

    order = np.argsort(s)
    sol = solve_ivp(f, (0.0, s.max()), np.eye(4).ravel(), "DOP853", t_eval=s[order], rtol=1e-12, atol=1e-14)
    out = np.empty((s.size, 4, 4))
    out[order] = sol.y.T.reshape(-1, 4, 4)
    return out


@pytest.mark.parametrize("order", [6, 4])
def test_a_constant_strain_is_the_closed_form(order):
    for x in strains(5, seed=1):
        x[6:] = 0.0
        np.testing.assert_allclose(
            linear_strain_poses(x, S, order=order), backbone_poses(x[:6], S), rtol=0, atol=1e-12
        )
    straight = np.array([0.4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(linear_strain_poses(straight, S), backbone_poses(straight[:6], S), atol=1e-15)


@pytest.mark.parametrize("order", [6, 4])
def test_a_linear_strain_matches_dop853(order):
    xs = strains(3, seed=2)
    big = np.concatenate([[0.4, 0.05, -0.03], [-6.0, 1.0, 2.0], [-0.3, 0.1, 0.2], [5.0, -4.0, 3.0]])
    for x in xs + [big]:
        np.testing.assert_allclose(linear_strain_poses(x, S, order=order), dop853(x, S), rtol=0, atol=1e-10)


def test_the_magnus_steps_converge_at_their_order():
    """Error ratios per halving of the step: 2^4 = 16 for order 4 (which also checks the sign
    of the bracket: the wrong one leaves an h^2 error), 2^6 = 64 for order 6."""
    s = np.linspace(0, 1, 9)[1:]
    for x in strains(3, seed=3):
        ref = linear_strain_poses(x, s, 4096, order=4)
        for order, steps, expected in [(4, (16, 32, 64, 128), 16.0), (6, (8, 16, 32), 64.0)]:
            err = [np.abs(linear_strain_poses(x, s, n, order) - ref).max() for n in steps]
            ratios = np.array(err[:-1]) / np.array(err[1:])
            assert np.all((ratios > 0.75 * expected) & (ratios < 1.3 * expected)), (order, ratios)


def test_the_default_steps_are_within_1e_10_of_the_converged_answer():
    s = np.linspace(0, 1, 9)[1:]
    for x in strains(20, seed=4):
        ref = linear_strain_poses(x, s, 4096, order=4)
        for order in (6, 4):
            assert np.abs(linear_strain_poses(x, s, order=order) - ref).max() < 1e-10


def test_poses_batch_and_do_not_depend_on_the_other_arc_positions():
    xs = np.stack(strains(3, seed=5))
    batch = linear_strain_poses(xs.reshape(3, 1, 12), S)
    assert batch.shape == (3, 1, S.size, 4, 4)
    for j, x in enumerate(xs):
        np.testing.assert_allclose(batch[j, 0], linear_strain_poses(x, S), rtol=0, atol=1e-15)
        for i, s in enumerate(S):
            np.testing.assert_allclose(linear_strain_poses(x, [s])[0], batch[j, 0, i], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(linear_strain_poses(xs[0], [0.0])[0], np.eye(4))
    with pytest.raises(ValueError):
        linear_strain_poses(xs[0], [-0.1])
    with pytest.raises(ValueError):
        linear_strain_poses(xs[0, :6], S)


def test_mean_twist_and_constant_start():
    xi = np.arange(6.0)
    x = constant_start(xi)
    np.testing.assert_array_equal(x, np.concatenate([xi, np.zeros(6)]))
    np.testing.assert_array_equal(mean_twist(x), xi)
    np.testing.assert_array_equal(mean_twist(np.concatenate([xi, 2 * xi])), 2 * xi)
    assert constant_start(np.ones((4, 6))).shape == (4, 12)


def problems(arm, x, orientations: bool):
    """(LinearStrainProblem, TwistProblem) of the whole layout measured at strain x (noiseless)."""
    k = list(range(len(arm.tags.ids)))
    s = np.array([m.s for m in arm.tags.markers])
    Q = linear_strain_poses(x, s) @ arm.tag_mounts
    return LinearStrainProblem(arm, k, Q, orientations, 0.5), TwistProblem(arm, k, Q, orientations, 0.5)


def true_strain(arm) -> np.ndarray:
    """A linear strain of the helical arm: the model's twist at mid pressures, its bending and
    torsion changing by a third along the arm and the length by 5 %."""
    xi = arm.equilibrium_twist([150e3, 20e3, 60e3])
    return np.concatenate([xi, 0.05 * xi[:3] + [0.0, 0.01, -0.01], 0.33 * xi[3:] + [0.4, -0.3, 0.5]])


@pytest.mark.parametrize("orientations", [False, True])
def test_at_zero_xi_1_the_residuals_are_the_constant_twists(arm, orientations):
    rng = np.random.default_rng(6)
    linear, constant = problems(arm, true_strain(arm), orientations)
    mask = np.ones(len(arm.tags.ids), dtype=bool)
    mask[[2, 7]] = False
    for xi in [arm.equilibrium_twist([150e3, 20e3, 60e3]) + rng.normal(0.0, 0.1, 6) for _ in range(3)]:
        x = constant_start(xi)
        np.testing.assert_allclose(linear.residual(x), constant.residual(xi), rtol=0, atol=1e-12)
        np.testing.assert_allclose(linear.residual(x, mask), constant.residual(xi, mask), rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            linear.position_residuals(x), constant.position_residuals(xi), rtol=0, atol=1e-12
        )
        assert abs(linear.rms(x, mask) - constant.rms(xi, mask)) < 1e-12
        np.testing.assert_allclose(
            linear.tag_positions(x, mask), constant.tag_positions(xi, mask), rtol=0, atol=1e-12
        )
        # xi_0's columns of the Jacobian are the constant twist's exact ones
        np.testing.assert_allclose(
            linear.jacobian(x, mask)[:, :6], constant.jacobian(xi, mask), rtol=0, atol=1e-8
        )
    # batches: (B, 12) -> (B, m), (B, n, 3)
    X = np.stack([constant_start(xi), true_strain(arm)])
    R = linear.residual(X, mask)
    assert R.shape == (2, (6 if orientations else 3) * mask.sum())
    np.testing.assert_allclose(R[1], linear.residual(X[1], mask), rtol=0, atol=1e-15)
    assert linear.tag_positions(X, mask).shape == (2, mask.sum(), 3)


@pytest.mark.parametrize("orientations", [False, True])
def test_the_jacobian_is_the_residuals_derivative(arm, orientations):
    """Against a 4th-order (five-point) central difference of another step."""
    x = true_strain(arm)
    linear, _ = problems(arm, x + np.random.default_rng(7).normal(0.0, 0.05, 12), orientations)
    mask = np.ones(len(arm.tags.ids), dtype=bool)
    mask[1] = False
    J = linear.jacobian(x, mask)
    h = 1e-3
    fd = []
    for e in h * np.eye(12):
        r = [linear.residual(x + c * e, mask) for c in (2, 1, -1, -2)]
        fd.append((-r[0] + 8 * r[1] - 8 * r[2] + r[3]) / (12 * h))
    fd = np.array(fd).T
    assert J.shape == fd.shape == ((6 if orientations else 3) * 7, 12)
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8 * np.abs(fd).max())
    r, J2 = linear.residual_and_jacobian(x, mask)
    np.testing.assert_allclose(r, linear.residual(x, mask), rtol=0, atol=1e-15)
    np.testing.assert_allclose(J2, J, rtol=0, atol=1e-12)


@pytest.mark.parametrize("orientations", [False, True])
def test_a_fit_recovers_a_known_linear_strain(arm, orientations):
    """Noiseless tags of the helical layout (8 tags at 4 arc positions, 6 of them off the
    base), from the constant strain of the true xi_0."""
    x_true = true_strain(arm)
    linear, _ = problems(arm, x_true, orientations)
    mask = np.ones(len(arm.tags.ids), dtype=bool)
    x0 = constant_start(x_true[:6])
    assert np.linalg.matrix_rank(linear.jacobian(x_true, mask), tol=1e-8) == 12
    bounds = linear.bounds(mask, [x0])
    assert np.all(bounds[0] < x_true) and np.all(x_true < bounds[1])
    fit = least_squares(
        linear.residual, x0, args=(mask,), jac=linear.jacobian, bounds=bounds, method="trf", x_scale="jac",
        xtol=1e-15, ftol=1e-15, gtol=1e-15,
    )  # fmt: skip
    np.testing.assert_allclose(fit.x, x_true, rtol=0, atol=1e-8)
    assert linear.rms(fit.x, mask) < 1e-10


def test_bounds_are_the_constant_twists_nyquist_box(arm):
    linear, constant = problems(arm, true_strain(arm), False)
    mask = np.ones(len(arm.tags.ids), dtype=bool)
    xi = arm.equilibrium_twist([150e3, 20e3, 60e3])
    lo, hi = linear.bounds(mask, [constant_start(xi)])
    clo, chi = constant.bounds(mask, [xi])
    np.testing.assert_array_equal(hi[:6], chi)
    np.testing.assert_array_equal(lo[:6], clo)
    np.testing.assert_array_equal(hi[9:], 2 * chi[3:])
    assert np.all(np.isinf(hi[6:9])) and np.all(lo == -hi)
    # 6-vector starts are read as constant strains; large starts widen the box
    np.testing.assert_array_equal(linear.bounds(mask, [xi])[1], hi)
    wide = np.concatenate([xi, [0, 0, 0, 100.0, 0, 0]])
    assert linear.bounds(mask, [wide])[1][9] == 150.0
    assert LinearStrainProblem.n_params == 12


def _numpy_linear_strain_poses(x, s, n, order):
    """The batched numpy form of the same Magnus steps (linear_strain.py before it was
    compiled): every step's exponential in one se3_exp call, the grid by a running product."""
    from cctm_model.lie.se3 import se3_exp

    def bracket(a, b):
        va, wa, vb, wb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
        return np.concatenate([np.cross(wa, vb) + np.cross(va, wb), np.cross(wa, wb)], axis=-1)

    xi0, xi1 = x[None, :6], x[None, 6:]
    h = 1.0 / n
    k = np.floor(s * n).astype(int)
    rest = s - k * h
    full = int(k.max())
    lengths = np.concatenate([np.full(full, h), rest])[:, None]
    mids = np.concatenate([(np.arange(full) + 0.5) * h, k * h + 0.5 * rest])[:, None]
    m = xi0 + mids * xi1
    c = bracket(xi0, xi1)
    omega = lengths * m + (lengths**3 / 12.0) * c
    if order == 6:
        omega -= lengths**5 * (bracket(xi1, c) / 240.0 + bracket(m, bracket(m, c)) / 720.0)
    E = se3_exp(omega)
    grid = [np.eye(4)]
    for j in range(full):
        grid.append(grid[-1] @ E[j])
    return np.stack([grid[kk] @ E[full + i] for i, kk in enumerate(k)])


@pytest.mark.parametrize("order", [4, 6])
def test_the_compiled_steps_are_the_numpy_steps(order):
    rng = np.random.default_rng(order)
    s = np.array([0.0, 0.2693, 0.5738, 0.855, 1.0, 0.5])
    for _ in range(5):
        x = np.concatenate([[0.0, 0.0, 0.4], rng.normal(0, 3, 3), rng.normal(0, 0.2, 3), rng.normal(0, 3, 3)])
        np.testing.assert_allclose(
            linear_strain_poses(x, s, 32, order),
            _numpy_linear_strain_poses(x, s, 32, order),
            rtol=0,
            atol=1e-13,
        )
