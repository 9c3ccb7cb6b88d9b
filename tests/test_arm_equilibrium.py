"""The equilibrium model against closed forms derived by hand (docs/model.md) and symmetries."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS, linear_muscle

from cctm_model import ArmModel, RankDeficiencyWarning, backbone_shape


def planar_arm(d, bending, shear=10.0):
    return ArmModel.from_dict(
        {
            "name": "planar",
            "muscle": linear_muscle(bending=bending, shear=shear),
            "actuators": [{"name": "m1", "xyz": [0, d, 0]}, {"name": "m2", "xyz": [0, -d, 0]}],
        }
    )


def test_planar_closed_form_random(rng):
    for _ in range(200):
        d = rng.uniform(0.005, 0.1)
        kb = rng.uniform(1e-6, 1e-2)
        arm = planar_arm(d, kb, shear=rng.uniform(1, 100))
        l1, l2 = rng.uniform(0.3, 0.5, size=2)
        xi = arm.twist_from_lengths([l1, l2])
        expected = np.zeros(6)
        expected[0] = (l1 + l2) / 2
        expected[5] = d * (l2 - l1) / (2 * kb + 2 * d**2)
        np.testing.assert_allclose(xi, expected, rtol=0, atol=1e-12)


def test_planar_matrices_are_the_corrected_paper_example():
    d, kb = 0.0381, 1.2e-4
    arm = planar_arm(d, kb)
    sel = [0, 1, 5]  # the SE(2) coordinates (lambda, gamma, kappa) of eq. planar_2muscle
    np.testing.assert_allclose(arm.A[np.ix_(sel, sel)], np.diag([2, 20, 2 * kb + 2 * d * d]), atol=1e-15)
    np.testing.assert_allclose(arm.D[sel], [[1, 1], [0, 0], [-d, d]], atol=1e-15)


def test_lengths_shapes_batched_equals_looped(rng):
    for path in ARM_FILES:
        arm = ArmModel.from_yaml(path)
        lo, hi = arm.pressure_limits
        p = rng.uniform(lo, hi, size=(25, arm.n_actuators))
        batched = arm.equilibrium_twist(p)
        assert batched.shape == (25, 6)
        looped = np.array([arm.equilibrium_twist(row) for row in p])
        np.testing.assert_allclose(batched, looped, atol=1e-15)
        assert arm.free_lengths(p).shape == (25, arm.n_actuators)
        poses = arm.backbone_poses(batched, num=7)
        assert poses.shape == (25, 7, 4, 4)
        for k in range(25):
            np.testing.assert_allclose(poses[k], arm.backbone_poses(batched[k], num=7), atol=1e-15)
        np.testing.assert_allclose(
            arm.tip_pose(batched)[3], arm.backbone_poses(batched[3], num=2)[-1], atol=1e-15
        )


def test_equilibrium_minimises_the_elastic_energy():
    """xi* = A^+ D l is where the paper's total energy has zero gradient: check it numerically."""
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    K = arm.spec.muscle.stiffness.matrix
    lengths = np.array([0.40, 0.43, 0.38])

    def energy(xi):
        total = 0.0
        for a, l in zip(arm.spec.actuators, lengths):
            R, p = a.transform[:3, :3], a.transform[:3, 3]
            # actuator twist from the definition g_i(s) = g(s) g_oi: xi_i = g_oi^-1 xi^ g_oi
            w_i = R.T @ xi[3:]
            v_i = R.T @ (xi[:3] + np.cross(xi[3:], p))
            dev = np.concatenate([v_i, w_i]) - np.array([l, 0, 0, 0, 0, 0])
            total += 0.5 * dev @ K @ dev
        return total

    xi = arm.twist_from_lengths(lengths)
    e0 = energy(xi)
    for direction in np.eye(6):
        for h in (1e-4, -1e-4):
            assert energy(xi + h * direction) >= e0 - 1e-15
    from scipy.optimize import minimize

    best = minimize(energy, np.zeros(6), method="BFGS", options={"gtol": 1e-14}).x
    np.testing.assert_allclose(xi, best, atol=1e-6)


@pytest.mark.parametrize("path", [p for p in ARM_FILES if "planar" not in p.name])
def test_symmetric_arm_with_equal_lengths_does_not_bend(path):
    arm = ArmModel.from_yaml(path)
    for p in np.linspace(*arm.pressure_limits, 5):
        xi = arm.equilibrium_twist(np.full(arm.n_actuators, p))
        shape = backbone_shape(xi)
        assert abs(shape.curvature) < 1e-12
        np.testing.assert_allclose(xi[[1, 2, 4, 5]], 0, atol=1e-12)


def test_planar_arm_with_equal_lengths_does_not_bend():
    for path in [p for p in ARM_FILES if "planar" in p.name]:
        arm = ArmModel.from_yaml(path)
        xi = arm.equilibrium_twist([150e3, 150e3])
        np.testing.assert_allclose(xi[1:], 0, atol=1e-12)


def test_rotating_the_layout_rotates_the_bending_plane():
    base = [0.3, 1.4, 3.9]
    quarter = np.pi / 2
    for helix in (0.0, 0.26):

        def arm_at(offset):
            return ArmModel.from_dict(
                {
                    "name": "rot",
                    "muscle": linear_muscle(),
                    "actuators": [
                        {"name": f"m{i}", "radius": 0.03, "angle": a + offset, "helix_angle": helix}
                        for i, a in enumerate(base)
                    ],
                }
            )

        a0, a90 = arm_at(0.0), arm_at(quarter)
        lengths = np.array([0.36, 0.41, 0.44])
        xi0, xi90 = a0.twist_from_lengths(lengths), a90.twist_from_lengths(lengths)
        Rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # +90 deg about the backbone axis
        np.testing.assert_allclose(xi90[:3], Rx @ xi0[:3], atol=1e-12)
        np.testing.assert_allclose(xi90[3:], Rx @ xi0[3:], atol=1e-12)
        s0, s90 = backbone_shape(xi0), backbone_shape(xi90)
        assert s90.curvature == pytest.approx(s0.curvature, abs=1e-12)
        assert np.angle(
            np.exp(1j * (s90.bending_plane_angle - s0.bending_plane_angle - quarter))
        ) == pytest.approx(0, abs=1e-12)


def test_inflated_muscle_bends_the_arm_towards_itself():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    for i, a in enumerate(arm.spec.actuators):
        p = np.zeros(3)
        p[i] = 300e3
        shape = arm.shape(arm.equilibrium_twist(p))
        angle = np.arctan2(a.position[2], a.position[1])
        assert np.angle(np.exp(1j * (shape.bending_plane_angle - angle))) == pytest.approx(0, abs=1e-9)
        assert shape.curvature > 0.5


def test_frenet_curvature_torsion_and_helix_from_derivatives(rng):
    """Shape quantities against the Frenet formulas applied to p'(s) = R v, p'' = R w x v, ..."""
    for xi in rng.normal(size=(50, 6)):
        v, w = xi[:3], xi[3:]
        d1, d2 = v, np.cross(w, v)
        d3 = np.cross(w, d2)  # derivatives of p(s) at s = 0 in the body frame (g' = g hat(xi))
        c12 = np.cross(d1, d2)
        kappa = np.linalg.norm(c12) / np.linalg.norm(d1) ** 3  # per metre of arc
        tau = c12 @ d3 / (c12 @ c12)
        L = np.linalg.norm(v)
        shape = backbone_shape(xi)
        assert shape.arc_length == pytest.approx(L, rel=1e-12)
        assert shape.curvature == pytest.approx(kappa * L, rel=1e-9)
        assert shape.torsion == pytest.approx(tau * L, rel=1e-9)
        assert shape.helix_radius == pytest.approx(kappa / (kappa**2 + tau**2), rel=1e-9)
        assert shape.helix_pitch == pytest.approx(2 * np.pi * tau / (kappa**2 + tau**2), rel=1e-9)
        normal = d2 - (d2 @ d1) / (d1 @ d1) * d1  # principal normal direction at the base
        assert shape.bending_plane_angle == pytest.approx(np.arctan2(normal[2], normal[1]), abs=1e-9)


def test_helix_pitch_is_the_advance_per_turn():
    xi = np.array([0.4, 0.02, -0.01, 2.0, 0.7, -0.3])
    shape = backbone_shape(xi)
    w = xi[3:]
    turn = 2 * np.pi / np.linalg.norm(w)
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    g = arm.backbone_poses(xi, s=np.array([0.0, turn]))[-1]
    np.testing.assert_allclose(g[:3, :3], np.eye(3), atol=1e-12)  # a full turn
    assert g[:3, 3] @ (w / np.linalg.norm(w)) == pytest.approx(shape.helix_pitch, rel=1e-12)
    # the base point is helix_radius from the screw axis, which passes through w x v / |w|^2
    q = np.cross(w, xi[:3]) / (w @ w)
    assert np.linalg.norm(q) == pytest.approx(shape.helix_radius, rel=1e-12)


def test_straight_backbone_has_undefined_helix():
    shape = backbone_shape(np.array([0.44, 0, 0, 0, 0, 0]))
    assert shape.curvature == 0 and shape.torsion == 0 and shape.bending_plane_angle == 0
    assert np.isnan(shape.helix_radius) and np.isnan(shape.helix_pitch)


def test_helical_arm_twists_and_bends():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    shape = arm.shape(arm.equilibrium_twist([380e3, 0, 0]))
    assert abs(shape.torsion) > 0.1 and shape.curvature > 0.1
    assert np.isfinite(shape.helix_radius) and np.isfinite(shape.helix_pitch)


def test_actuator_centerlines_follow_the_cross_section():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    xi = arm.equilibrium_twist([200e3, 50e3, 0])
    lines = arm.actuator_centerlines(xi, num=9)
    poses = arm.backbone_poses(xi, num=9)
    assert lines.shape == (3, 9, 3)
    for i, a in enumerate(arm.spec.actuators):
        for k in range(9):
            np.testing.assert_allclose(lines[i, k], (poses[k] @ a.transform)[:3, 3], atol=1e-15)
    # each actuator's own twist integrates to its own centre-line: g(s) g_oi = g_oi exp(s xi_i)
    from cctm_model.lie.se3 import se3_exp

    twists = arm.actuator_twists(xi)
    for i, a in enumerate(arm.spec.actuators):
        np.testing.assert_allclose((poses[-1] @ a.transform), a.transform @ se3_exp(twists[i]), atol=1e-12)


def test_zero_bending_stiffness_is_rank_deficient_and_says_which_direction():
    with pytest.warns(RankDeficiencyWarning, match=r"unconstrained direction\(s\) wy"):
        arm = planar_arm(0.0254, bending=0.0)
    assert arm.unconstrained_directions == ["wy"]
    xi = arm.twist_from_lengths([0.40, 0.42])
    assert xi[4] == 0.0  # pseudo-inverse sets the free direction to zero
    # the constrained part still satisfies the closed form (K_kappa = 0)
    assert xi[5] == pytest.approx(0.0254 * (0.42 - 0.40) / (2 * 0.0254**2), rel=1e-12)


def test_shipped_arms_are_full_rank():
    for path in ARM_FILES:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            arm = ArmModel.from_yaml(path)
        assert arm.unconstrained_directions == []
        assert np.linalg.matrix_rank(arm.A) == 6


def test_pressure_checks():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    with pytest.raises(ValueError, match="m2"):
        arm.equilibrium_twist([0, np.nan, 0])
    with pytest.raises(ValueError, match="outside"):
        arm.equilibrium_twist([0, 0, 400e3])
    with pytest.raises(ValueError, match="shape"):
        arm.equilibrium_twist([0, 0])
    assert arm.pressure_problems([0, 1e5, 2e5]) == []
    assert arm.pressure_problems([-50.0, 1e5, 2e5], tolerance=100.0) == []
    problems = arm.pressure_problems([-500.0, np.inf, 2e5], tolerance=100.0)
    assert len(problems) == 2 and problems[0].startswith("m1") and problems[1].startswith("m2")


def test_core_does_not_import_rclpy():
    """Every module of cctm_model outside ros/ imports without rclpy (the one-way import graph)."""
    code = (
        "import importlib, pkgutil, sys, cctm_model\n"
        "names = [m.name for m in pkgutil.walk_packages(cctm_model.__path__, 'cctm_model.') if not "
        "m.name.startswith('cctm_model.ros')]\n"
        "assert len(names) > 10, names\n"
        "for n in names: importlib.import_module(n)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py', "
        "'cctm_model.ros'))\n"
        "assert not bad, f'imported: {bad}'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
