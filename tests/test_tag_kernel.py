"""The compiled tag residual and Jacobian (estimation/_tag_kernel.py) against independent forms:
the residuals against the numpy backbone poses and SO(3) log, the Jacobian against central
differences of those numpy residuals and against the numpy product-of-exponentials Jacobian
(se3_right_jacobians_along, so3_right_jacobian_inverse), on every branch of the kernel's
coefficients: a twist without rotation, rotations s t below and above the series' 0.5, and an
orientation error near pi; and the compiled Levenberg-Marquardt loop against tag_fit's Python one."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.estimation import _tag_kernel, tag_fit
from cctm_model.estimation.levenberg_marquardt import levenberg_marquardt
from cctm_model.estimation.twist_problem import TwistProblem
from cctm_model.kinematics.backbone import backbone_poses
from cctm_model.lie.se3 import se3_exp, se3_right_jacobians_along, skew, so3_log, so3_right_jacobian_inverse

S = np.array([0.0, 0.05, 0.3, 0.62, 0.86, 1.0])


def mounts(rng, n):
    g = se3_exp(np.concatenate([rng.normal(0, 0.02, (n, 3)), rng.normal(0, 0.8, (n, 3))], axis=1))
    return np.ascontiguousarray(g)


def measured(rng, xi, M, noise_rotation=0.2):
    """Tag poses near those of xi: positions 5 mm off, rotations noise_rotation rad off."""
    n = len(M)
    Q = backbone_poses(xi, S) @ M
    Q = Q @ se3_exp(np.concatenate([rng.normal(0, 5e-3, (n, 3)), rng.normal(0, noise_rotation, (n, 3))], 1))
    return Q


def numpy_residual(xi, M, Q, mask, weight, orientations):
    g = backbone_poses(xi, S[mask]) @ M[mask]
    r = g[:, :3, 3] - Q[mask, :3, 3]
    if orientations:
        e = so3_log(np.swapaxes(Q[mask, :3, :3], -1, -2) @ g[:, :3, :3])
        r = np.concatenate([r, weight * e], axis=1)
    return r.reshape(-1)


def numpy_jacobian(xi, M, Q, mask, weight, orientations):
    s = S[mask]
    Jr = se3_right_jacobians_along(xi, s) * s[:, None, None]
    base = backbone_poses(xi, s)
    P = np.zeros((len(s), 3, 6))
    P[:, :, :3] = np.eye(3)
    P[:, :, 3:] = -skew(M[mask, :3, 3])
    J = base[:, :3, :3] @ (P @ Jr)
    if orientations:
        g = base @ M[mask]
        e = so3_log(np.swapaxes(Q[mask, :3, :3], -1, -2) @ g[:, :3, :3])
        rot = weight * so3_right_jacobian_inverse(e) @ (np.swapaxes(M[mask, :3, :3], -1, -2) @ Jr[:, 3:, :])
        J = np.concatenate([J, rot], axis=1)
    return J.reshape(-1, 6)


def kernel(xi, M, Q, mask, weight, orientations):
    m = (6 if orientations else 3) * int(mask.sum())
    r, J = np.empty(m), np.empty((m, 6))
    rows = _tag_kernel.tag_residuals(
        np.asarray(xi, dtype=float), S, M, np.ascontiguousarray(Q[:, :3, 3]),
        np.ascontiguousarray(np.swapaxes(Q[:, :3, :3], -1, -2)), mask, weight, orientations, True, r, J,
    )  # fmt: skip
    assert rows == m
    return r, J


TWISTS = {
    "no rotation": [0.01, 0.02, 0.4, 0.0, 0.0, 0.0],
    "tiny rotation (series)": [0.0, 0.01, 0.4, 1e-7, -3e-8, 2e-7],
    "rotation below 0.5 rad over the arm (series)": [0.02, 0.0, 0.4, 0.3, -0.2, 0.1],
    "rotation of turns (closed forms)": [0.03, -0.01, 0.45, 4.0, -6.0, 9.0],
}


@pytest.mark.parametrize("orientations", [False, True])
@pytest.mark.parametrize("name", list(TWISTS))
def test_the_kernel_equals_the_numpy_forms_and_central_differences(name, orientations):
    rng = np.random.default_rng(sum(map(ord, name)))
    xi = np.array(TWISTS[name])
    M = mounts(rng, S.size)
    Q = measured(rng, xi, M)
    mask = np.array([True, True, False, True, True, True])
    r, J = kernel(xi, M, Q, mask, 0.5, orientations)
    np.testing.assert_allclose(r, numpy_residual(xi, M, Q, mask, 0.5, orientations), rtol=0, atol=1e-12)
    np.testing.assert_allclose(J, numpy_jacobian(xi, M, Q, mask, 0.5, orientations), rtol=0, atol=1e-10)
    h = 1e-6
    fd = np.stack(
        [
            (
                numpy_residual(xi + h * e, M, Q, mask, 0.5, orientations)
                - numpy_residual(xi - h * e, M, Q, mask, 0.5, orientations)
            )
            / (2 * h)
            for e in np.eye(6)
        ],
        axis=1,
    )
    np.testing.assert_allclose(J, fd, rtol=0, atol=2e-8)


def test_an_orientation_error_near_pi_has_the_numpy_logs_axis_and_sign():
    rng = np.random.default_rng(3)
    xi = np.array(TWISTS["rotation of turns (closed forms)"])
    M = mounts(rng, S.size)
    Q = backbone_poses(xi, S) @ M
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for angle in (np.pi - 1e-4, np.pi - 2e-3, np.pi):
        Qa = Q @ se3_exp(np.concatenate([[0.0, 0.0, 0.0], angle * axis]))[None]
        mask = np.ones(S.size, dtype=bool)
        r, _ = kernel(xi, M, Qa, mask, 1.0, True)
        e = r.reshape(-1, 6)[:, 3:]
        # the angle comes from acos of the trace, as in so3_log: at pi a rounding of 1e-16 in
        # the trace is an error of sqrt(2e-16) ~ 1.5e-8 rad, hence 1e-7, not 1e-9
        np.testing.assert_allclose(np.linalg.norm(e, axis=1), angle, rtol=0, atol=1e-7)
        # E = Q_R^T g_R is the rotation by -angle about the axis; at pi the sign is free
        truth = -angle * axis
        sign = 1.0 if angle < np.pi else np.sign(e @ truth)[:, None]
        np.testing.assert_allclose(sign * e, np.broadcast_to(truth, e.shape), rtol=0, atol=1e-7)
        np.testing.assert_allclose(r, numpy_residual(xi, M, Qa, mask, 1.0, True), rtol=0, atol=1e-7)


def test_without_a_jacobian_only_the_residuals_are_written_and_a_mask_picks_rows():
    rng = np.random.default_rng(5)
    xi = np.array(TWISTS["rotation below 0.5 rad over the arm (series)"])
    M = mounts(rng, S.size)
    Q = measured(rng, xi, M)
    q = np.ascontiguousarray(Q[:, :3, 3])
    rt = np.ascontiguousarray(np.swapaxes(Q[:, :3, :3], -1, -2))
    r, J = np.empty(9), np.empty((0, 6))
    mask = np.array([False, True, False, False, True, True])
    assert _tag_kernel.tag_residuals(xi, S, M, q, rt, mask, 0.5, False, False, r, J) == 9
    np.testing.assert_allclose(r, numpy_residual(xi, M, Q, mask, 0.5, False), rtol=0, atol=1e-12)


class _PythonLoop(TwistProblem):
    """The same problem with the Levenberg-Marquardt loop in Python (levenberg_marquardt.py)."""

    levenberg_marquardt = None


@pytest.mark.parametrize("orientations", [False, True])
@pytest.mark.parametrize("scale", [None, 0.01])
def test_the_compiled_levenberg_marquardt_is_the_python_loop(orientations, scale):
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    rng = np.random.default_rng(11)
    ids = list(arm.tags.ids)
    xi = arm.equilibrium_twist([90e3, 40e3, 10e3])
    Q = tag_fit.tag_poses(arm, xi, ids)
    Q[:, :3, 3] += rng.normal(0.0, 0.01, (len(ids), 3))
    Q[3, :3, 3] += 0.08  # an outlier, for the robust loss to weigh down
    k = list(range(len(ids)))
    start = xi + rng.normal(0.0, 0.05, 6)
    out = []
    for cls in (TwistProblem, _PythonLoop):
        problem = cls(arm, k, Q, orientations, 0.5)
        mask = np.ones(len(k), dtype=bool)
        bounds = problem.bounds(mask, [start])
        x, ok, used = levenberg_marquardt(problem, start, mask, scale, bounds, 1e-10)
        out.append((x, ok, problem.last_jacobian, used))
    (x_c, ok_c, last_c, used_c), (x_p, ok_p, last_p, used_p) = out
    assert ok_c and ok_p and used_c == used_p > 0
    np.testing.assert_allclose(x_c, x_p, rtol=0, atol=1e-11)
    np.testing.assert_allclose(last_c[1], last_p[1], rtol=0, atol=1e-11)
    np.testing.assert_allclose(last_c[2], last_p[2], rtol=0, atol=1e-10)


@pytest.mark.parametrize("cls", [TwistProblem, _PythonLoop])
def test_the_levenberg_marquardt_loop_stops_at_its_evaluation_budget(cls):
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    ids = list(arm.tags.ids)
    xi = arm.equilibrium_twist([90e3, 40e3, 10e3])
    problem = cls(arm, list(range(len(ids))), tag_fit.tag_poses(arm, xi, ids), False, 0.5)
    mask = np.ones(len(ids), dtype=bool)
    start = xi + 0.2
    bounds = problem.bounds(mask, [start])
    x, ok, used = levenberg_marquardt(problem, start, mask, None, bounds, 1e-12, evaluations=2)
    assert not ok and used == 2
    assert 0 < problem.rms(x, mask) < problem.rms(start, mask)
    x, ok, used = levenberg_marquardt(problem, start, mask, None, bounds, 1e-12)
    assert ok and 2 < used and problem.rms(x, mask) < 1e-9
