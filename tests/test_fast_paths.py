"""The single-configuration fast paths and the closed-form poses against independent references:
scipy's expm of the hat matrix, numpy's polynomial module, the batched paths, and scipy's BVLS."""

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS, linear_muscle
from scipy.linalg import expm
from scipy.optimize import lsq_linear

from cctm_model import ArmModel, RankDeficiencyWarning, backbone_shape
from cctm_model.inverse.twist import bounded_lstsq
from cctm_model.kinematics.backbone import backbone_poses
from cctm_model.lie.se3 import hat

SHAPE_FIELDS = ("arc_length", "curvature", "bending_plane_angle", "torsion", "helix_radius", "helix_pitch")


def twists_with_rate(rng, rate, n=20):
    """n random twists whose rotation part has norm ``rate`` [rad] exactly (up to rounding)."""
    xi = rng.normal(size=(n, 6)) * [0.4, 0.05, 0.05, 1, 1, 1]
    xi[:, 3:] *= rate / np.linalg.norm(xi[:, 3:], axis=1, keepdims=True)
    return xi


# --- backbone poses -----------------------------------------------------------------------

S_SAMPLES = [
    np.linspace(0, 1, 20),
    np.array([0.0]),
    np.array([1.0]),
    np.array([0.0, 1e-12, 0.5, 1.0, 2.7]),
    np.array([-0.3, 0.4]),
]


# 1e-4 [rad] is where the coefficients switch between their series and closed forms
@pytest.mark.parametrize("rate", [0.0, 1e-12, 1e-9, 1e-5, 9.9e-5, 1e-4, 1.01e-4, 1e-3, 0.3, 1.0, 3.0, 10.0])
def test_poses_match_expm_of_the_hat_matrix(rng, rate):
    for s in S_SAMPLES:
        atol = 2e-15 * (1.0 + rate * np.max(np.abs(s))) ** 3  # expm's own error grows with the rotation
        for xi in twists_with_rate(rng, rate, 10):
            poses = backbone_poses(xi, s)
            assert poses.shape == (s.size, 4, 4)
            for sj, g in zip(s, poses):
                np.testing.assert_allclose(g, expm(hat(sj * xi)), rtol=0, atol=atol)
                np.testing.assert_allclose(g[:3, :3].T @ g[:3, :3], np.eye(3), atol=1e-14)
                np.testing.assert_array_equal(g[3], [0, 0, 0, 1])


@pytest.mark.parametrize("rate", [0.0, 1e-9, 1e-5, 0.8, 5.0, 30.0])
def test_poses_are_a_one_parameter_group(rng, rate):
    """exp((s1 + s2) xi) = exp(s1 xi) exp(s2 xi): an identity, tight also for large rotations."""
    for xi in twists_with_rate(rng, rate, 10):
        s1, s2 = rng.uniform(-1, 1, 2)
        g1, g2, g12 = backbone_poses(xi, np.array([s1, s2, s1 + s2]))
        np.testing.assert_allclose(g1 @ g2, g12, rtol=0, atol=2e-15 * (1 + 2 * rate))


def test_poses_at_s0_are_the_identity_and_zero_rotation_is_a_line(rng):
    for rate in (0.0, 1e-9, 0.7):
        for xi in twists_with_rate(rng, rate, 5):
            np.testing.assert_array_equal(backbone_poses(xi, np.array([0.0]))[0], np.eye(4))
    xi = np.array([0.41, 0.01, -0.02, 0, 0, 0])
    poses = backbone_poses(xi, np.linspace(0, 1, 7))
    for sj, g in zip(np.linspace(0, 1, 7), poses):
        np.testing.assert_array_equal(g[:3, :3], np.eye(3))
        np.testing.assert_allclose(g[:3, 3], sj * xi[:3], rtol=0, atol=1e-17)


def test_batched_poses_equal_single_ones_bit_for_bit(rng):
    s = np.linspace(0, 1, 9)
    xis = np.concatenate([twists_with_rate(rng, r, 6) for r in (0.0, 1e-9, 1e-5, 0.5, 4.0)])
    batched = backbone_poses(xis, s)
    assert batched.shape == (len(xis), 9, 4, 4)
    for xi, g in zip(xis, batched):
        np.testing.assert_array_equal(backbone_poses(xi, s), g)
    nested = backbone_poses(xis.reshape(5, 6, 6), s)
    np.testing.assert_array_equal(nested.reshape(batched.shape), batched)


def test_arm_poses_tip_and_centerlines_single_equal_batched(rng):
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    xis = arm.equilibrium_twist(rng.uniform(*arm.pressure_limits, size=(15, 3)))
    poses, tips, lines = arm.backbone_poses(xis, 20), arm.tip_pose(xis), arm.actuator_centerlines(xis, 20)
    assert lines.shape == (15, 3, 20, 3)
    for k, xi in enumerate(xis):
        np.testing.assert_array_equal(arm.backbone_poses(xi, 20), poses[k])
        np.testing.assert_array_equal(arm.tip_pose(xi), tips[k])
        np.testing.assert_allclose(arm.tip_pose(xi), poses[k, -1], rtol=0, atol=1e-15)  # other BLAS kernel
        np.testing.assert_array_equal(arm.actuator_centerlines(xi, 20), lines[k])
        for i, a in enumerate(arm.spec.actuators):
            np.testing.assert_allclose(lines[k, i], (poses[k] @ a.transform)[:, :3, 3], rtol=0, atol=1e-15)


# --- shape and the forward model ------------------------------------------------------------


def test_single_shape_equals_the_batched_one(rng):
    xis = np.concatenate([twists_with_rate(rng, r, 10) for r in (0.0, 1e-13, 1e-9, 0.5, 3.0)])
    xis[0, :3] = 0.0  # not moving
    xis[1, 1:] = 0.0  # straight along x
    batched = backbone_shape(xis)
    for k, xi in enumerate(xis):
        one = backbone_shape(xi)
        for name in SHAPE_FIELDS:
            value, reference = getattr(one, name), getattr(batched, name)[k]
            assert isinstance(value, float)
            if name == "bending_plane_angle":  # math.atan2 and numpy's arctan2 may differ by an ulp
                assert value == pytest.approx(reference, rel=0, abs=1e-15), name
            else:
                np.testing.assert_array_equal(value, reference, err_msg=name)


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_single_forward_equals_batched(rng, path):
    arm = ArmModel.from_yaml(path)
    p = rng.uniform(*arm.pressure_limits, size=(40, arm.n_actuators))
    p[0] = arm.pressure_limits[0]
    p[1] = arm.pressure_limits[1]
    lengths, twists = arm.free_lengths(p), arm.equilibrium_twist(p)
    for k, row in enumerate(p):
        np.testing.assert_array_equal(arm.free_lengths(row), lengths[k])
        # To a few ulps of the twist's largest component: a batched matmul may sum in another
        # order than the single one (1e-15 absolute was below one ulp for twists past 4 1/m).
        ulps = 4 * np.finfo(float).eps * max(1.0, np.abs(twists[k]).max())
        np.testing.assert_allclose(arm.equilibrium_twist(row), twists[k], rtol=0, atol=ulps)
        np.testing.assert_allclose(arm.twist_from_lengths(lengths[k]), twists[k], rtol=0, atol=ulps)
        np.testing.assert_allclose(arm.equilibrium_twist(list(row)), twists[k], rtol=0, atol=ulps)


def test_contraction_polynomial_is_numpys_bit_for_bit():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    c = arm.contraction
    p = np.linspace(*c.pressure_range, 1001)
    reference = np.polynomial.Polynomial(c.coefficients)(p / c.pressure_scale)
    np.testing.assert_array_equal(c.length(p), reference)
    np.testing.assert_array_equal([c.length_at(x) for x in p.tolist()], reference)
    slope = np.polynomial.Polynomial(c.coefficients).deriv()(p / c.pressure_scale) / c.pressure_scale
    np.testing.assert_array_equal(c.slope(p), slope)


def test_inverse_of_a_few_lengths_equals_the_vectorised_one(rng):
    c = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml").contraction
    lengths = np.concatenate([np.linspace(*c.length_range, 500), rng.uniform(*c.length_range, 500)])
    many = c.pressure(lengths)  # above the per-value size: the vectorised iteration
    for chunk in range(0, lengths.size, 10):
        np.testing.assert_array_equal(c.pressure(lengths[chunk : chunk + 10]), many[chunk : chunk + 10])
    assert isinstance(c.pressure(0.4), np.floating)
    np.testing.assert_allclose(c.length(many), lengths, rtol=0, atol=1e-13)


def test_fast_path_errors_name_the_actuators():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    for bad, match in (
        ([0, np.nan, 0], "not finite .* m2"),
        ([0, 0, 4e5], "outside .* m3"),
        ([-1.0, 0, 0], "outside .* m1"),
    ):
        with pytest.raises(ValueError, match=match):
            arm.free_lengths(bad)
        with pytest.raises(ValueError, match=match):
            arm.evaluate(bad)
    with pytest.raises(ValueError, match="lengths not finite .* m1"):
        arm.twist_from_lengths([np.inf, 0.4, 0.4])
    with pytest.raises(ValueError, match="shape"):
        arm.equilibrium_twist(np.zeros((3, 1)))


def test_evaluate_equals_the_single_methods(rng):
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    for p in rng.uniform(*arm.pressure_limits, size=(10, 3)):
        eq = arm.evaluate(p, num=12)
        xi = arm.equilibrium_twist(p)
        np.testing.assert_array_equal(eq.pressures, p)
        np.testing.assert_array_equal(eq.lengths, arm.free_lengths(p))
        np.testing.assert_array_equal(eq.twist, xi)
        assert eq.shape == arm.shape(xi)
        np.testing.assert_array_equal(eq.poses, arm.backbone_poses(xi, 12))
        np.testing.assert_array_equal(eq.tip_pose, eq.poses[-1])
        np.testing.assert_allclose(eq.tip_pose, arm.tip_pose(xi), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(eq.centerlines, arm.actuator_centerlines(xi, 12))
    batch = rng.uniform(*arm.pressure_limits, size=(4, 3))
    eq = arm.evaluate(batch)
    assert (
        eq.poses.shape == (4, 20, 4, 4)
        and eq.centerlines.shape == (4, 3, 20, 3)
        and eq.tip_pose.shape == (4, 4, 4)
    )
    np.testing.assert_array_equal(eq.shape.curvature, arm.shape(arm.equilibrium_twist(batch)).curvature)


# --- bounded least squares and the inverse --------------------------------------------------


def reference_cost(B, r, lo, hi) -> float:
    x = lsq_linear(
        B, r, bounds=(np.full(B.shape[1], lo), np.full(B.shape[1], hi)), method="bvls", tol=1e-14
    ).x
    return cost(B, r, np.clip(x, lo, hi))


def cost(B, r, x) -> float:
    return float(np.sum((B @ x - r) ** 2))


def duality_gap(B, r, x, lo, hi) -> float:
    """Upper bound on cost(x) - optimal cost for feasible x (convexity: f* >= f(x) + min over
    the box of grad . (y - x)); independent of any solver."""
    g = 2.0 * B.T @ (B @ x - r)
    return float(np.sum(np.where(g > 0, g * (x - lo), g * (x - hi))))


def assert_same_optimum(B, r, lo, hi):
    x = bounded_lstsq(B, r, lo, hi)
    assert np.all(x >= lo) and np.all(x <= hi), x
    mine, ref = cost(B, r, x), reference_cost(B, r, lo, hi)
    scale = np.linalg.norm(r) + np.linalg.norm(B) * max(abs(lo), abs(hi))
    # At least as good as scipy: relative 1e-9, or within the rounding of evaluating the cost
    # (B x and r cancel: the residual carries an error of ~eps * scale).
    rounding = 1e-13 * scale
    assert mine <= ref + max(1e-9 * ref, 2 * rounding * np.sqrt(ref) + rounding**2), (mine, ref)
    # and optimal by its own certificate, up to rounding of the gradient (first order in eps)
    assert duality_gap(B, r, x, lo, hi) <= 1e-9 * mine + 1e-12 * scale * np.linalg.norm(B) * (hi - lo), (
        mine,
        ref,
    )


def random_weights(rng, kind):
    if kind == 0:
        return np.ones(6)
    if kind == 1:
        return rng.uniform(0.01, 10, 6)
    if kind == 2:  # some components ignored
        w = rng.uniform(0, 1, 6) * (rng.uniform(size=6) < 0.5)
        w[rng.integers(6)] = 1.0
        return w
    if kind == 3:  # one component only: rank 1
        w = np.zeros(6)
        w[rng.integers(6)] = 1.0
        return w
    return 10.0 ** rng.uniform(-6, 3, 6)  # badly scaled


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_bounded_lstsq_matches_scipy_bvls_on_the_arms(rng, path):
    arm = ArmModel.from_yaml(path)
    M, c = arm.twist_map, arm.contraction
    for trial in range(150):
        lo, hi = c.length_range
        if trial % 3 == 0:  # narrowed limits
            ends = c.length(np.sort(rng.uniform(*arm.pressure_limits, 2)))
            lo, hi = float(ends.min()), float(ends.max())
        xi = arm.equilibrium_twist(rng.uniform(*arm.pressure_limits, arm.n_actuators))
        if trial % 2 == 0:  # mostly unreachable
            xi = xi + rng.normal(size=6) * 10.0 ** rng.uniform(-8, 1)
        w = random_weights(rng, trial % 5)
        assert_same_optimum(w[:, None] * M, w * xi, lo, hi)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
def test_bounded_lstsq_matches_scipy_bvls_on_random_problems(rng, n):
    for trial in range(60):
        B = rng.normal(size=(6, n)) * 10.0 ** rng.uniform(-2, 2, n)
        if trial % 3 == 1 and n > 1:  # dependent columns
            B[:, -1] = B[:, 0] * rng.normal()
        if trial % 3 == 2:  # zero rows
            B[rng.uniform(size=6) < 0.5] = 0.0
        lo = rng.normal()
        hi = lo + 10.0 ** rng.uniform(-3, 1)
        x_true = rng.uniform(lo, hi, n)
        r = B @ x_true + (0.0 if trial % 4 == 0 else rng.normal(size=6) * 10.0 ** rng.uniform(-6, 2))
        assert_same_optimum(B, r, lo, hi)


def test_bounded_lstsq_beyond_the_enumeration_uses_bvls(rng):
    B = rng.normal(size=(6, 7))
    for _ in range(10):
        assert_same_optimum(B, rng.normal(size=6) * 5, -0.2, 0.3)


def test_zero_bending_stiffness_arm_inverse(rng):
    with pytest.warns(RankDeficiencyWarning):
        arm = ArmModel.from_dict(
            {
                "name": "flat",
                "muscle": linear_muscle(bending=0.0),
                "actuators": [{"name": "m1", "xyz": [0, 0.02, 0]}, {"name": "m2", "xyz": [0, -0.02, 0]}],
            }
        )
    lo, hi = arm.contraction.length_range
    for _ in range(30):
        xi = rng.normal(size=6)
        assert_same_optimum(arm.twist_map, xi, lo, hi)


def reference_solution_residual(arm, xi, w, p_range):
    """Residual of scipy's BVLS lengths, without the round trip through q(l)."""
    ends = arm.contraction.length(np.array(p_range))
    lo, hi = ends.min(), ends.max()
    n = arm.n_actuators
    l = lsq_linear(
        w[:, None] * arm.twist_map, w * xi, bounds=(np.full(n, lo), np.full(n, hi)), method="bvls", tol=1e-14
    ).x
    return float(np.linalg.norm(w * (arm.twist_map @ np.clip(l, lo, hi) - xi)))


@pytest.mark.parametrize("path", ARM_FILES, ids=lambda p: p.stem)
def test_solve_pressures_reaches_scipys_optimum_inside_the_limits(rng, path):
    arm = ArmModel.from_yaml(path)
    for trial in range(60):
        p_range = arm.pressure_limits
        if trial % 3 == 0:
            a, b = np.sort(rng.uniform(*arm.pressure_limits, 2))
            p_range = (float(a), float(max(b, a + 1.0)))
        xi = arm.equilibrium_twist(rng.uniform(*arm.pressure_limits, arm.n_actuators))
        if trial % 2 == 0:
            xi = xi + rng.normal(size=6) * 10.0 ** rng.uniform(-6, 1)
        w = random_weights(rng, trial % 5)
        sol = arm.solve_pressures(xi, weights=w, limits=p_range)
        assert np.all(sol.pressures >= p_range[0]) and np.all(sol.pressures <= p_range[1])
        w = w / w.max()  # the solver's residual is in the weights scaled to a largest of 1
        ref = reference_solution_residual(arm, xi, w, p_range)
        # q(l) rounds the lengths by ~1e-13 m, so the residual moves by about |w M| 1e-13
        slack = 1e-12 * (1.0 + np.linalg.norm(w[:, None] * arm.twist_map))
        assert abs(sol.residual - ref) <= 1e-9 * ref + slack, (sol.residual, ref)
        np.testing.assert_array_equal(sol.twist, arm.equilibrium_twist(sol.pressures))
