"""Analytic Jacobians: the SE(3) right Jacobian in closed form, the product-of-exponentials
chain Jacobian, and the arm's tip and backbone Jacobians, each against an independent
construction (the series of the right Jacobian, scipy's expm and logm, central finite
differences)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import ARM_FILES, hat
from scipy.linalg import expm, logm

from cctm_model import ArmModel
from cctm_model.lie.chain import chain_jacobian, chain_pose
from cctm_model.lie.se3 import se3_right_jacobian, so3_right_jacobian, so3_right_jacobian_inverse

H = 10.0  # [Pa] central-difference step of a pressure (pressures are ~1e5 Pa)


def vee(m):
    """The twist [v, w] of a 4x4 se(3) matrix, by hand."""
    return np.array([m[0, 3], m[1, 3], m[2, 3], m[2, 1], m[0, 2], m[1, 0]])


def body_difference(T0, T1):
    """The body twist d with T1 = T0 exp(d^) (scipy logm, not the core's log)."""
    return vee(np.real(logm(np.linalg.solve(T0, T1))))


def ad(xi):
    """ad_xi for twists [v, w], by hand: [[w^, v^], [0, w^]]."""
    out = np.zeros((6, 6))
    out[:3, :3] = hat(np.r_[0, 0, 0, xi[3:]])[:3, :3]
    out[:3, 3:] = hat(np.r_[0, 0, 0, xi[:3]])[:3, :3]
    out[3:, 3:] = out[:3, :3]
    return out


def right_jacobian_series(xi, terms=80):
    """sum_k (-ad_xi)^k / (k + 1)!."""
    J, P = np.zeros((6, 6)), np.eye(6)
    for k in range(terms):
        J += P / math.factorial(k + 1)
        P = P @ (-ad(xi))
    return J


def central_difference(f, p, h=H):
    """Columns (f-body twist of p + h e_i, of p - h e_i) / 2h for a pose-valued f."""
    T = f(p)
    cols = []
    for i in range(p.size):
        e = np.zeros(p.size)
        e[i] = h
        cols.append((body_difference(T, f(p + e)) - body_difference(T, f(p - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def random_pressures(arm, rng, size=None):
    lo, hi = arm.pressure_limits
    shape = (arm.n_actuators,) if size is None else (size, arm.n_actuators)
    return rng.uniform(lo + 2 * H, hi - 2 * H, shape)


# --- lie: the closed forms -------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-4, 3e-3, 0.0999, 0.1001, 0.7, 2.0, 3.1, 4.5, 9.0])
def test_se3_right_jacobian_closed_form_equals_its_series(angle):
    rng = np.random.default_rng(int(angle * 1e4))
    for _ in range(3):
        xi = rng.normal(size=6)
        xi[3:] *= angle / np.linalg.norm(xi[3:])
        np.testing.assert_allclose(se3_right_jacobian(xi), right_jacobian_series(xi), rtol=0, atol=1e-13)


def test_se3_right_jacobian_is_the_derivative_of_exp():
    """exp(xi + eps d) = exp(xi) exp(eps Jr d): against scipy expm/logm."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        xi = rng.normal(size=6) * [0.3, 0.1, 0.1, 1.5, 1.5, 1.5]
        Jr = se3_right_jacobian(xi)
        for d in np.eye(6):
            eps = 1e-6
            fd = (
                body_difference(expm(hat(xi)), expm(hat(xi + eps * d)))
                - body_difference(expm(hat(xi)), expm(hat(xi - eps * d)))
            ) / (2 * eps)
            np.testing.assert_allclose(Jr @ d, fd, atol=1e-8)


def test_se3_right_jacobian_batched_equals_looped():
    rng = np.random.default_rng(4)
    xi = rng.normal(size=(2, 5, 6))
    xi[0, 0, 3:] = 0.0
    xi[0, 1, 3:] *= 1e-3
    batched = se3_right_jacobian(xi)
    assert batched.shape == (2, 5, 6, 6)
    for idx in np.ndindex(2, 5):
        np.testing.assert_allclose(batched[idx], se3_right_jacobian(xi[idx]), rtol=0, atol=1e-15)


def test_so3_right_jacobian_inverse_inverts_it():
    rng = np.random.default_rng(5)
    for angle in (0.0, 1e-6, 0.5, 2.0, 3.1):
        w = rng.normal(size=3)
        w *= angle / np.linalg.norm(w) if angle else 0.0
        np.testing.assert_allclose(
            so3_right_jacobian_inverse(w) @ so3_right_jacobian(w), np.eye(3), atol=1e-12
        )
        np.testing.assert_allclose(
            so3_right_jacobian(w), right_jacobian_series(np.r_[0, 0, 0, w])[3:, 3:], atol=1e-13
        )


# --- the chain of sections ---------------------------------------------------------------


def random_link(rng):
    return expm(hat(rng.normal(size=6) * [0.05, 0.05, 0.05, 0.8, 0.8, 0.8]))


@pytest.mark.parametrize("sections", [1, 2, 3])
def test_chain_jacobian_of_a_hand_built_product_of_exponentials(sections):
    """T(p) = link_1 expm(xi_1(p_1)) link_2 expm(xi_2(p_2)) ..., each xi_i affine in its own
    parameters with a random matrix: the chain Jacobian equals central differences of the
    product built with scipy's expm."""
    rng = np.random.default_rng(10 + sections)
    links = [random_link(rng) for _ in range(sections)]
    sizes = [int(k) for k in rng.integers(1, 4, sections)]
    offsets = [rng.normal(size=6) * [0.2, 0.05, 0.05, 1.0, 1.0, 1.0] for _ in range(sections)]
    maps = [rng.normal(size=(6, n)) * 0.3 for n in sizes]
    splits = np.cumsum(sizes)[:-1]

    def twists(p):
        return [o + M @ q for o, M, q in zip(offsets, maps, np.split(p, splits))]

    def pose(p):
        T = np.eye(4)
        for L, xi in zip(links, twists(p)):
            T = T @ L @ expm(hat(xi))
        return T

    for _ in range(3):
        p = rng.normal(size=sum(sizes))
        J = chain_jacobian(links, twists(p), maps)
        assert J.shape == (6, sum(sizes))
        np.testing.assert_allclose(J, central_difference(pose, p, h=1e-6), atol=2e-8)
        np.testing.assert_allclose(chain_pose(links, twists(p)), pose(p), atol=1e-12)


def test_chain_jacobian_batched_over_leading_axes():
    rng = np.random.default_rng(20)
    links = [random_link(rng), random_link(rng)]
    xs = [rng.normal(size=(4, 6)), rng.normal(size=(4, 6))]
    tjs = [rng.normal(size=(4, 6, 2)), rng.normal(size=(6, 3))]  # the second broadcasts
    J = chain_jacobian(links, xs, tjs)
    assert J.shape == (4, 6, 5)
    for k in range(4):
        np.testing.assert_allclose(
            J[k], chain_jacobian(links, [xs[0][k], xs[1][k]], [tjs[0][k], tjs[1]]), atol=1e-15
        )


def test_chain_jacobian_refuses_mismatched_sections():
    with pytest.raises(ValueError, match="one entry per section"):
        chain_jacobian([np.eye(4)], [np.zeros(6), np.zeros(6)], [np.zeros((6, 1))] * 2)
    with pytest.raises(ValueError, match="at least one section"):
        chain_jacobian([], [], [])
    with pytest.raises(ValueError, match=r"twist_jacobians\[0\]"):
        chain_jacobian([np.eye(4)], [np.zeros(6)], [np.zeros((3, 1))])
    with pytest.raises(ValueError, match=r"links\[0\]"):
        chain_jacobian([np.eye(3)], [np.zeros(6)], [np.zeros((6, 1))])


# --- the arm -------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_tip_jacobian_matches_central_differences(path):
    arm = ArmModel.from_yaml(path)
    rng = np.random.default_rng(30)
    for _ in range(3):
        p = random_pressures(arm, rng)
        J = arm.tip_jacobian(p)
        assert J.shape == (6, arm.n_actuators)
        fd = central_difference(arm.tip_pose_for_pressures, p)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * np.abs(fd).max())


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_backbone_jacobian_matches_central_differences_for_any_s(path):
    arm = ArmModel.from_yaml(path)
    rng = np.random.default_rng(31)
    p = random_pressures(arm, rng)
    for s in (0.0, 0.137, 0.5, 0.8, 1.0):
        J = arm.backbone_jacobian(p, s)
        assert J.shape == (6, arm.n_actuators)
        fd = central_difference(lambda q: arm.backbone_poses(arm.equilibrium_twist(q), s=[s])[0], p)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * max(np.abs(fd).max(), 1e-12))
    np.testing.assert_array_equal(arm.backbone_jacobian(p, 0.0), 0.0)
    np.testing.assert_allclose(arm.backbone_jacobian(p, 1.0), arm.tip_jacobian(p), rtol=1e-14, atol=0)


def test_jacobians_batched_equal_looped():
    arm = ArmModel.from_yaml(ARM_FILES[0].parent / "helical_50mm.yaml")
    rng = np.random.default_rng(32)
    P = random_pressures(arm, rng, size=7)
    s = np.array([0.0, 0.3, 1.0])
    J, Jb = arm.tip_jacobian(P), arm.backbone_jacobian(P, s)
    assert J.shape == (7, 6, 3) and Jb.shape == (7, 3, 6, 3)
    assert arm.backbone_jacobian(P[0], s).shape == (3, 6, 3)
    assert arm.backbone_jacobian(P, 0.3).shape == (7, 6, 3)
    atol = 1e-13 * np.abs(J).max()  # rounding only
    for k in range(7):
        np.testing.assert_allclose(J[k], arm.tip_jacobian(P[k]), rtol=0, atol=atol)
        for j, sj in enumerate(s):
            np.testing.assert_allclose(Jb[k, j], arm.backbone_jacobian(P[k], sj), rtol=0, atol=atol)
    np.testing.assert_allclose(arm.tip_pose_for_pressures(P), arm.tip_pose(arm.equilibrium_twist(P)), atol=0)


def test_twist_jacobian_is_the_contraction_slope_through_the_twist_map():
    arm = ArmModel.from_yaml(ARM_FILES[0].parent / "spatial_50mm.yaml")
    p = np.array([20e3, 150e3, 300e3])
    slope = arm.contraction.slope(p)
    fd = (arm.contraction.length(p + H) - arm.contraction.length(p - H)) / (2 * H)
    np.testing.assert_allclose(slope, fd, rtol=1e-8)
    np.testing.assert_allclose(arm.twist_jacobian(p), arm.twist_map * slope, rtol=1e-15)
    # and the single-section tip Jacobian is the chain of one identity link
    np.testing.assert_allclose(
        arm.tip_jacobian(p),
        chain_jacobian([np.eye(4)], [arm.equilibrium_twist(p)], [arm.twist_jacobian(p)]),
        rtol=0,
        atol=0,
    )


def test_jacobians_refuse_bad_pressures_and_s():
    arm = ArmModel.from_yaml(ARM_FILES[0].parent / "spatial_50mm.yaml")
    for bad in ([np.nan, 0, 0], [0, 0], [-1e5, 0, 0], [1e9, 0, 0]):
        with pytest.raises(ValueError):
            arm.tip_jacobian(bad)
        with pytest.raises(ValueError):
            arm.backbone_jacobian(bad, 0.5)
    for s in (-0.1, 1.1, np.nan, [[0.5]]):
        with pytest.raises(ValueError, match="s must be"):
            arm.backbone_jacobian([0, 0, 0], s)
